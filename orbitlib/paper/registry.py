"""The reproduction registry: every number the paper prints, with its location and tolerances.

``orbitlib/paper/data/paper_values.csv`` lists each printed number once (id, group, where in the paper, what it
is, the printed value and a tolerance, by default half a unit of the last printed digit). The printed values are
*references* that computed values are compared against (:mod:`orbitlib.paper.report`); no computation reads one
as a result.

Two verdicts per number:

* the *stated-setting* status (:func:`verdict`): ``match`` if the value computed under the setting the paper
  states lies within the printed precision, else ``differs``;
* the ``reproduced`` verdict (:func:`reproduced_verdict`): ``as stated``, ``under E<k>`` (the errata entry whose
  setting reproduces it) or ``unexplained``, judged with the tolerance of the number's group
  (``orbitlib/paper/data/reproduction_tolerances.csv``, :class:`ReproductionTolerance`): the printed precision where
  the setting is fully known, a stated looser one where the paper's discretisation can only be inferred. A plotted
  curve is reproduced by a setting only as a whole: a curve computed with other weights that happens to cross the
  printed one at a few points does not reproduce those points.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from fnmatch import fnmatchcase
from importlib import resources

import numpy as np

from ..errors import InvalidSettingsError

__all__ = ["PaperValue", "ReproductionTolerance", "load_registry", "load_tolerances", "tolerance_for", "verdict",
           "reproduced_verdict", "within", "unit_of", "paper_fig5_data", "STATUSES", "REPRODUCED"]

STATUSES = ("match", "differs", "not-yet")
#: The kinds of ``reproduced`` verdict (``under E<k>`` names the errata entry).
REPRODUCED = ("as stated", "under E", "unexplained")


@dataclass(frozen=True)
class PaperValue:
    """One printed number: ``id``, group, location in the paper, what it is, value, absolute tolerance."""

    id: str
    group: str
    location: str
    quantity: str
    paper_value: float
    tolerance: float
    t: float | None
    note: str



def load_registry() -> list[PaperValue]:
    """Read ``orbitlib/paper/data/paper_values.csv``.

    Returns
    -------
    list of PaperValue
        Every printed number, in the order of the file.
    """
    text = resources.files("orbitlib.paper").joinpath("data/paper_values.csv").read_text()
    out = []
    for r in csv.DictReader(text.splitlines()):
        out.append(PaperValue(r["id"], r["group"], r["location"], r["quantity"], float(r["paper_value"]),
                              float(r["tolerance"]), float(r["t"]) if r["t"] else None, r["note"]))
    return out


@dataclass(frozen=True)
class ReproductionTolerance:
    """The tolerance of the ``reproduced`` verdict for the registry ids matching ``ids`` (a glob).

    ``kind`` is ``"printed"`` (the registry's own tolerance, the printed precision) or ``"relative"`` (``value``
    relative to the printed number); ``unit`` is ``"number"`` or ``"curve"`` (all points of a curve, the ids up to
    their last dot, are judged together); ``reason`` says why this tolerance.
    """

    ids: str
    kind: str
    value: float | None
    unit: str
    reason: str

    def absolute(self, entry: PaperValue) -> float:
        """The absolute tolerance for ``entry``.

        Parameters
        ----------
        entry : PaperValue
            A registry entry matched by the glob ``ids``.

        Returns
        -------
        float
            The entry's own tolerance (``kind`` ``"printed"``) or ``value * |paper_value|`` (``"relative"``).
        """
        if self.kind == "printed":
            return entry.tolerance
        return self.value * abs(entry.paper_value)

    def describe(self) -> str:
        """``"printed precision"`` or ``"1e-04 relative"``.

        Returns
        -------
        str
            The tolerance in words, for the report's ``tolerance_basis`` column.
        """
        return "printed precision" if self.kind == "printed" else f"{self.value:.0e} relative"


def load_tolerances() -> list[ReproductionTolerance]:
    """Read ``orbitlib/paper/data/reproduction_tolerances.csv`` (first matching glob wins).

    Returns
    -------
    list of ReproductionTolerance
        The rows, in the order of the file.

    Raises
    ------
    InvalidSettingsError
        A row with a ``kind`` other than ``printed``/``relative`` or a ``unit`` other than ``number``/``curve``.
    """
    text = resources.files("orbitlib.paper").joinpath("data/reproduction_tolerances.csv").read_text()
    out = []
    for r in csv.DictReader(text.splitlines()):
        if r["kind"] not in ("printed", "relative") or r["unit"] not in ("number", "curve"):
            raise InvalidSettingsError(f"reproduction_tolerances.csv: bad row {r}")
        out.append(ReproductionTolerance(r["ids"], r["kind"], float(r["value"]) if r["value"] else None, r["unit"],
                                         r["reason"]))
    return out


def tolerance_for(entry: PaperValue, tolerances: list[ReproductionTolerance]) -> ReproductionTolerance:
    """The group tolerance of a registry entry (:class:`~orbitlib.errors.InvalidSettingsError` if none matches).

    Parameters
    ----------
    entry : PaperValue
        The registry entry.
    tolerances : list of ReproductionTolerance
        The candidates (:func:`load_tolerances`), tried in order.

    Returns
    -------
    ReproductionTolerance
        The first whose glob ``ids`` matches ``entry.id``.

    Raises
    ------
    InvalidSettingsError
        If no glob matches.
    """
    for tol in tolerances:
        if fnmatchcase(entry.id, tol.ids):
            return tol
    raise InvalidSettingsError(f"no reproduction tolerance covers {entry.id!r}")


def unit_of(entry: PaperValue, tol: ReproductionTolerance) -> str:
    """The unit judged as a whole: the id itself, or for a curve the id up to its last dot (``fig5.linear``).

    Parameters
    ----------
    entry : PaperValue
        The registry entry.
    tol : ReproductionTolerance
        Its group tolerance (:func:`tolerance_for`), whose ``unit`` is ``"number"`` or ``"curve"``.

    Returns
    -------
    str
        The id of the unit.
    """
    return entry.id.rsplit(".", 1)[0] if tol.unit == "curve" else entry.id


def within(paper: float, computed: float | None, absolute_tolerance: float) -> bool:
    """``|computed - paper| <= absolute_tolerance`` (``False`` for a missing or non-finite value).

    Parameters
    ----------
    paper : float
        The printed value.
    computed : float or None
        The computed value (``None``: not computed).
    absolute_tolerance : float
        The allowed absolute deviation.

    Returns
    -------
    bool
        Whether ``computed`` is finite and within the tolerance.
    """
    return computed is not None and math.isfinite(computed) and abs(computed - paper) <= absolute_tolerance


def reproduced_verdict(stated_ok: bool, reproducing_ok: bool, erratum: str | None) -> str:
    """``as stated`` / ``under E<k>`` / ``unexplained`` from whether each setting reproduces the number's unit.

    Parameters
    ----------
    stated_ok : bool
        The stated setting reproduces the unit within its group tolerance.
    reproducing_ok : bool
        The reproducing setting does.
    erratum : str or None
        The errata entry of the reproducing setting (``"E7"``), ``None`` if there is none.

    Returns
    -------
    str
        ``"as stated"`` if ``stated_ok``, else ``"under <erratum>"`` if ``reproducing_ok`` and an erratum is given,
        else ``"unexplained"``.
    """
    if stated_ok:
        return "as stated"
    if reproducing_ok and erratum:
        return f"under {erratum}"
    return "unexplained"


def verdict(paper: float, computed: float | None, tolerance: float) -> tuple[str, float | None]:
    """``(status, relative error)`` of a computed value against a printed one.

    Parameters
    ----------
    paper : float
        The printed value.
    computed : float or None
        The computed value (``None`` or non-finite: not computed).
    tolerance : float
        The absolute tolerance of ``match``.

    Returns
    -------
    tuple
        ``(status, rel)``: ``status`` one of ``STATUSES`` (``"not-yet"`` without a finite value) and ``rel`` the
        relative error (the absolute one for ``paper == 0``; ``None`` with ``"not-yet"``).
    """
    if computed is None or not math.isfinite(computed):
        return "not-yet", None
    err = abs(computed - paper)
    rel = err / abs(paper) if paper != 0 else err
    return ("match" if err <= tolerance else "differs"), rel



def paper_fig5_data() -> dict:
    """The data points of Fig. 5 that the paper's LaTeX embeds (from the registry): ``{"linear": (t, u), ...}``.

    Returns
    -------
    dict
        ``"linear"`` and ``"nonlinear"``: numpy.ndarray of rows ``(t, u)``, in registry order.
    """
    out = {"linear": [], "nonlinear": []}
    for r in load_registry():
        if r.id.startswith("fig5."):
            out[r.id.split(".")[1]].append((r.t, r.paper_value))
    return {k: np.array(v) for k, v in out.items()}
