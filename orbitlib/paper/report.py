"""The reproduction report: what orbitlib computes for every printed number of the registry, and two verdicts.

The providers (:mod:`orbitlib.paper.providers`) compute the quantity behind each registry entry
(:mod:`orbitlib.paper.registry`) with orbitlib, under the setting the paper states and, where the errata page found
one, under the setting that reproduces the printed number (:class:`~orbitlib.paper.providers.Computed`). :func:`build_report` joins them into :class:`ReportRow`: the stated-setting ``status``
(``match`` if ``|computed - printed| <= tolerance``, the printed precision; ``differs``; ``not-yet``) and the
``reproduced`` verdict (``as stated``, ``under E<k>``, ``unexplained``; :func:`orbitlib.paper.registry.reproduced_verdict`)
with the tolerance of the number's group. :func:`write_report` writes ``reproduction.csv``, the Markdown fragments of
the book's reproducibility page and the figure of the relative deviations (:func:`figure_deviations`).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InvalidSettingsError
from .providers import PROVIDERS, Computed, group_key
from .registry import STATUSES, PaperValue, load_registry, load_tolerances, reproduced_verdict, tolerance_for, \
    unit_of, verdict, within

__all__ = ["ReportRow", "build_report", "write_report", "summary", "reproduced_summary", "group_summary",
           "figure_deviations", "md_escape", "REPORT_COLUMNS"]

REPORT_COLUMNS = ["id", "group", "quantity", "paper_value", "computed_value", "rel_error", "tolerance", "status",
                  "reproducing_value", "reproducing_rel_error", "reproduced", "reproduced_tolerance", "tolerance_basis",
                  "note"]


@dataclass(frozen=True)
class ReportRow:
    """A registry entry joined with what orbitlib computed for it and both verdicts."""

    id: str
    group: str
    quantity: str
    paper_value: float
    computed_value: float | None
    rel_error: float | None
    tolerance: float
    status: str
    reproducing_value: float | None
    reproducing_rel_error: float | None
    reproduced: str
    reproduced_tolerance: float
    tolerance_basis: str
    note: str

    @property
    def reproducing_deviation(self) -> float | None:
        """Relative deviation under the setting that decides ``reproduced`` (stated if ``as stated``)."""
        return self.rel_error if self.reproduced == "as stated" else self.reproducing_rel_error

    @property
    def tolerance_used(self) -> float | None:
        """``|value - printed| / reproduced_tolerance`` under the setting that decides ``reproduced`` (<= 1: within)."""
        v = self.computed_value if self.reproduced == "as stated" else self.reproducing_value
        return None if v is None else abs(v - self.paper_value) / self.reproduced_tolerance

    def as_csv(self) -> dict:
        """Row for the CSV writer.

        Returns
        -------
        dict
            One string per column of ``REPORT_COLUMNS`` (numbers as ``repr``, empty for ``None``).
        """
        fmt = lambda v: "" if v is None else repr(float(v))  # noqa: E731
        return {"id": self.id, "group": self.group, "quantity": self.quantity, "paper_value": repr(self.paper_value),
                "computed_value": fmt(self.computed_value), "rel_error": fmt(self.rel_error),
                "tolerance": repr(self.tolerance), "status": self.status,
                "reproducing_value": fmt(self.reproducing_value), "reproducing_rel_error": fmt(self.reproducing_rel_error),
                "reproduced": self.reproduced, "reproduced_tolerance": repr(self.reproduced_tolerance),
                "tolerance_basis": self.tolerance_basis, "note": self.note}


def _as_computed(value) -> Computed:
    return value if isinstance(value, Computed) else Computed(value[0], value[1])


def _unit_ok(registry: list[PaperValue], computed: dict, attr: str) -> dict[str, bool]:
    """Per unit (a number, or a whole curve): does the value ``attr`` of every member lie within its group tolerance?"""
    tols = load_tolerances()
    ok: dict[str, bool] = {}
    for r in registry:
        tol = tolerance_for(r, tols)
        c = computed.get(r.id)
        v = getattr(c, attr) if c is not None else None
        unit = unit_of(r, tol)
        ok[unit] = ok.get(unit, True) and within(r.paper_value, v, tol.absolute(r))
    return ok


def build_report(registry: list[PaperValue] | None = None, providers=None) -> list[ReportRow]:
    """Join the registry with every provider's values (rows without a provider are ``not-yet`` and ``unexplained``).

    Parameters
    ----------
    registry : list of PaperValue, optional
        The printed numbers (default :func:`~orbitlib.paper.registry.load_registry`).
    providers : dict, optional
        Group key -> function of the registry returning ``{id: Computed or (value, note)}`` (default
        :data:`~orbitlib.paper.providers.PROVIDERS`); a provider runs only if some registry id's first component
        (:func:`~orbitlib.paper.providers.group_key`) is exactly its key, and returns ids of that group only.

    Returns
    -------
    list of ReportRow
        One row per registry entry, in registry order, with both verdicts.

    Raises
    ------
    InvalidSettingsError
        If no group tolerance covers a registry entry (:func:`~orbitlib.paper.registry.tolerance_for`), or a provider
        returns an id of another group.
    """
    registry = registry if registry is not None else load_registry()
    providers = PROVIDERS if providers is None else providers
    computed: dict[str, Computed] = {}
    for key, fn in providers.items():
        if any(group_key(r.id) == key for r in registry):
            got = fn(registry)
            stray = sorted(k for k in got if group_key(k) != key)
            if stray:
                raise InvalidSettingsError(f"the provider of group {key!r} returned ids of other groups: {stray[:3]}")
            computed.update({k: _as_computed(v) for k, v in got.items()})
    stated_ok, reproducing_ok = _unit_ok(registry, computed, "value"), _unit_ok(registry, computed, "reproducing")
    tols = load_tolerances()
    rows = []
    for r in registry:
        c = computed.get(r.id, Computed(None, "no provider computes this number",
                                        tried="nothing yet: no provider computes this number"))
        status, rel = verdict(r.paper_value, c.value, r.tolerance)
        tol = tolerance_for(r, tols)
        unit = unit_of(r, tol)
        rep = reproduced_verdict(stated_ok[unit], reproducing_ok[unit], c.erratum)
        rrel = None if c.reproducing is None else verdict(r.paper_value, c.reproducing, r.tolerance)[1]
        note = c.note
        if rep == "unexplained":
            note += "; unexplained, tried: " + (c.tried or "the stated setting" + (f" and {c.erratum}" if c.erratum else ""))
        elif rep == "as stated" and status == "match" and tol.unit == "curve":
            note += "; the whole curve is within the tolerance under the stated setting"
        if status == "match" and rep != "as stated":
            note += ("; the stated value lies within the printed precision here, but the stated setting does not "
                     "reproduce the " + ("curve as a whole" if tol.unit == "curve" else "number"))
        rows.append(ReportRow(r.id, r.group, r.quantity, r.paper_value, c.value, rel, r.tolerance, status,
                              c.reproducing, rrel, rep, tol.absolute(r), tol.describe(), note))
    return rows


def md_escape(text: str) -> str:
    """Backslash-escape every ASCII punctuation character so that Markdown shows ``text`` literally.

    Parameters
    ----------
    text : str
        Plain text.

    Returns
    -------
    str
        ``text`` with a backslash before each ASCII punctuation character.
    """
    return "".join("\\" + ch if (ch.isascii() and not ch.isalnum() and not ch.isspace()) else ch for ch in text)


def _num(v: float | None) -> str:
    return "" if v is None else f"{v:.6g}"


def summary(rows: list[ReportRow]) -> dict[str, int]:
    """Count of rows per stated-setting status.

    Parameters
    ----------
    rows : list of ReportRow
        The report (:func:`build_report`).

    Returns
    -------
    dict
        ``{status: count}`` for every status of ``STATUSES`` (:mod:`orbitlib.paper.registry`).
    """
    return {s: sum(r.status == s for r in rows) for s in STATUSES}


def _kind(verdict_text: str) -> str:
    return "under E" if verdict_text.startswith("under ") else verdict_text


def reproduced_summary(rows: list[ReportRow]) -> dict[str, int]:
    """Count of rows per ``reproduced`` verdict: ``as stated``, each ``under E<k>``, ``unexplained``.

    Parameters
    ----------
    rows : list of ReportRow
        The report (:func:`build_report`).

    Returns
    -------
    dict
        ``{verdict: count}``: ``as stated`` first, the ``under E<k>`` verdicts sorted, ``unexplained`` last.
    """
    keys = ["as stated"] + sorted({r.reproduced for r in rows if r.reproduced.startswith("under ")}) + ["unexplained"]
    return {k: sum(r.reproduced == k for r in rows) for k in keys}


def group_summary(rows: list[ReportRow]) -> list[dict]:
    """Per group, in registry order: the three counts, the errata entries, the tolerance and the worst deviation.

    Parameters
    ----------
    rows : list of ReportRow
        The report (:func:`build_report`).

    Returns
    -------
    list of dict
        One dict per group: ``group``, ``numbers``, the counts ``as stated``, ``under E``, ``unexplained`` and
        ``stated match``, ``errata`` (comma-separated), ``tolerance`` (in words), ``max deviation`` (relative, under
        the deciding setting) and, where computable, ``max tolerance used``.
    """
    out: dict[str, dict] = {}
    for r in rows:
        g = out.setdefault(r.group, {"group": r.group, "as stated": 0, "under E": 0, "unexplained": 0,
                                     "errata": set(), "tolerance": {}, "stated match": 0,
                                     "max deviation": 0.0, "numbers": 0})
        g["tolerance"].setdefault(r.tolerance_basis, set()).add(r.id.rsplit(".", 1)[-1])
        g[_kind(r.reproduced)] += 1
        g["numbers"] += 1
        g["stated match"] += r.status == "match"
        if r.reproduced.startswith("under "):
            g["errata"].add(r.reproduced.split()[1])
        if r.reproducing_deviation is not None:
            g["max deviation"] = max(g["max deviation"], r.reproducing_deviation)
        if r.tolerance_used is not None:
            g["max tolerance used"] = max(g.get("max tolerance used", 0.0), r.tolerance_used)
    for g in out.values():
        g["errata"] = ", ".join(sorted(g["errata"]))
        tols = g["tolerance"]
        g["tolerance"] = (next(iter(tols)) if len(tols) == 1 else
                          "; ".join(f"{', '.join(sorted(q))}: {t}" for t, q in tols.items()))
    return list(out.values())


def figure_deviations(rows: list[ReportRow]):
    """Relative deviation ``|computed / printed - 1|`` of every number per group: stated vs reproducing setting.

    Open grey circles: the stated setting; filled: the setting that decides ``reproduced`` (stated for ``as stated``,
    the errata entry's otherwise); crosses: unexplained. Numbers whose printed value is 0 are left out.

    Parameters
    ----------
    rows : list of ReportRow
        The report (:func:`build_report`).

    Returns
    -------
    matplotlib.figure.Figure
        The figure, one column of points per group (log scale).
    """
    from .style import OKABE_ITO
    from .style import pyplot as _plt

    plt = _plt()
    groups = [g["group"] for g in group_summary(rows)]
    fig, ax = plt.subplots(figsize=(10.0, 4.4), constrained_layout=True)
    rng = np.random.default_rng(0)
    floor = 1e-16
    for k, g in enumerate(groups):
        rs = [r for r in rows if r.group == g and r.paper_value != 0]
        jit = rng.uniform(-0.18, 0.18, len(rs))
        st = [max(floor, r.rel_error) if r.rel_error is not None else np.nan for r in rs]
        rp = [max(floor, r.reproducing_deviation) if r.reproducing_deviation is not None else np.nan for r in rs]
        ax.scatter(k - 0.2 + jit, st, s=14, facecolors="none", edgecolors="0.55", lw=0.8,
                   label="stated setting" if k == 0 else None)
        colours = [OKABE_ITO[2] if r.reproduced == "as stated" else (OKABE_ITO[0] if r.reproduced.startswith("under")
                                                                     else OKABE_ITO[1]) for r in rs]
        marks = [r.reproduced == "unexplained" for r in rs]
        ax.scatter(np.array(k + 0.2 + jit)[~np.array(marks, bool)], np.array(rp)[~np.array(marks, bool)], s=12,
                   c=np.array(colours)[~np.array(marks, bool)] if rs else None)
        if any(marks):
            ax.scatter(np.array(k + 0.2 + jit)[np.array(marks)], np.array(rp)[np.array(marks)], marker="x",
                       color=OKABE_ITO[1], s=20)
    ax.scatter([], [], s=12, c=OKABE_ITO[2], label="reproduced as stated")
    ax.scatter([], [], s=12, c=OKABE_ITO[0], label="reproduced under an errata setting")
    ax.scatter([], [], marker="x", color=OKABE_ITO[1], label="unexplained")
    ax.set_yscale("log")
    ax.set_xticks(range(len(groups)), [g.replace(" (", "\n(") for g in groups], rotation=35, ha="right", fontsize=7)
    ax.set_ylabel("|computed / printed - 1|")
    ax.set_title("Every printed number: stated setting (left, open) and reproducing setting (right, filled)",
                 fontsize=9)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return fig


def _summary_lines(rows: list[ReportRow]) -> list[str]:
    rep = reproduced_summary(rows)
    n_e = sum(v for k, v in rep.items() if k.startswith("under "))
    under = ", ".join(f"{v} {k}" for k, v in rep.items() if k.startswith("under "))
    lines = [f"**{len(rows)} printed numbers: {rep['as stated']} reproduced as stated, {n_e} under an errata setting "
             f"({under}), {rep['unexplained']} unexplained.**", "",
             "| group | numbers | as stated | under E&lt;k&gt; | errata | unexplained | tolerance | max. rel. deviation "
             "| max. deviation / tolerance |",
             "|---|---:|---:|---:|---|---:|---|---:|---:|"]
    for g in group_summary(rows):
        lines.append(f"| {g['group']} | {g['numbers']} | {g['as stated']} | {g['under E']} | {g['errata']} | "
                     f"{g['unexplained']} | {g['tolerance']} | {g['max deviation']:.1e} | "
                     f"{g.get('max tolerance used', float('nan')):.2f} |")
    counts = summary(rows)
    lines += ["", f"Judged on the stated setting alone, with the printed precision: {counts['match']} match, "
                  f"{counts['differs']} differ, {counts['not-yet']} not yet computed."]
    return lines


def write_report(out_dir: Path, rows: list[ReportRow] | None = None) -> Path:
    """Write ``reproduction.csv``, the Markdown fragments and ``figures/reproduction_deviations.png`` into ``out_dir``.

    The Markdown fragments are ``reproduction_summary.md`` (the counts per group) and ``reproduction_rows.md`` (a
    list-table of every row).

    Parameters
    ----------
    out_dir : path-like
        The folder (created if missing).
    rows : list of ReportRow, optional
        The report (default :func:`build_report`, which computes every provider).

    Returns
    -------
    pathlib.Path
        The path of ``reproduction.csv``.
    """
    from .style import pyplot as _plt

    rows = rows if rows is not None else build_report()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "reproduction.csv"
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=REPORT_COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow(r.as_csv())
    (out_dir / "reproduction_summary.md").write_text("\n".join(_summary_lines(rows)) + "\n")
    fig = figure_deviations(rows)
    (out_dir / "figures").mkdir(exist_ok=True)
    fig.savefig(out_dir / "figures" / "reproduction_deviations.png", dpi=130)
    _plt().close(fig)
    table = ["```{list-table}", ":header-rows: 1", ":class: reproduction-table", ""]
    table.append("* - " + "\n  - ".join(["id", "quantity", "printed", "stated setting", "rel. error", "status",
                                          "reproducing setting", "rel. error", "reproduced", "tolerance", "note"]))
    for r in rows:
        cells = [md_escape(r.id), md_escape(r.quantity), _num(r.paper_value), _num(r.computed_value),
                 "" if r.rel_error is None else f"{r.rel_error:.1e}", r.status, _num(r.reproducing_value),
                 "" if r.reproducing_rel_error is None else f"{r.reproducing_rel_error:.1e}", r.reproduced,
                 md_escape(r.tolerance_basis), md_escape(r.note)]
        table.append("* - " + "\n  - ".join(c if c else " " for c in cells))
    table.append("```")
    (out_dir / "reproduction_rows.md").write_text("\n".join(table) + "\n")
    return path
