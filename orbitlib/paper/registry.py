"""The reproduction registry: every number the paper prints, with its location and a tolerance.

``orbitlib/paper/data/paper_values.csv`` lists each printed number once (id, group, where in the paper, what it
is, the printed value and a tolerance, by default half a unit of the last printed digit). The printed values are
*references* that computed values are compared against (:mod:`orbitlib.paper.report`); no computation reads one
as a result.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from importlib import resources

import numpy as np

__all__ = ["PaperValue", "load_registry", "verdict", "paper_fig6_data", "STATUSES"]

STATUSES = ("match", "differs", "not-yet")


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
    """Read ``orbitlib/paper/data/paper_values.csv``."""
    text = resources.files("orbitlib.paper").joinpath("data/paper_values.csv").read_text()
    out = []
    for r in csv.DictReader(text.splitlines()):
        out.append(PaperValue(r["id"], r["group"], r["location"], r["quantity"], float(r["paper_value"]),
                              float(r["tolerance"]), float(r["t"]) if r["t"] else None, r["note"]))
    return out


def verdict(paper: float, computed: float | None, tolerance: float) -> tuple[str, float | None]:
    """``(status, relative error)`` of a computed value against a printed one."""
    if computed is None or not math.isfinite(computed):
        return "not-yet", None
    err = abs(computed - paper)
    rel = err / abs(paper) if paper != 0 else err
    return ("match" if err <= tolerance else "differs"), rel



def paper_fig6_data() -> dict:
    """The data points of Fig. 6 that the paper's LaTeX embeds (from the registry): ``{"linear": (t, u), ...}``."""
    out = {"linear": [], "nonlinear": []}
    for r in load_registry():
        if r.id.startswith("fig6."):
            out[r.id.split(".")[1]].append((r.t, r.paper_value))
    return {k: np.array(v) for k, v in out.items()}
