"""Tables 1 and 2 of the paper regenerated as CSV: printed values beside computed ones (Section 6).

Each table lists the initial state, the printed ``J_nonlinear``, ``J_linear`` and their ratio, the computed
values and the relative errors. Computed columns stay empty until the examples stage computes them; the
reproduction report (:mod:`orbitlib.reproduction`) carries the same numbers with their status.
"""

from __future__ import annotations

import csv
import re
from pathlib import Path

from .reproduction import build_report, load_registry

__all__ = ["write_tables", "TABLES"]

#: table id prefix -> (file name, caption)
TABLES = {
    "t1": ("table1_mass_spring.csv", "Table 1: mass-spring energy control"),
    "t2": ("table2_satellite.csv", "Table 2: satellite orbit transfer"),
}

_STATE = re.compile(r"x\(0\) = \(([-0-9.e]+), ([-0-9.e]+)\)")


def write_tables(out_dir: Path, rows=None) -> list[Path]:
    """Write both tables into ``out_dir``; returns their paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    reg = {r.id: r for r in load_registry()}
    report = {r.id: r for r in (rows if rows is not None else build_report())}
    paths = []
    for prefix, (fname, _caption) in TABLES.items():
        ids = sorted({i.split(".")[1] for i in reg if i.startswith(prefix + ".")})
        path = out_dir / fname
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["row", "x1(0)", "x2(0)", "J_nonlinear_paper", "J_nonlinear", "rel_error_nonlinear",
                        "J_linear_paper", "J_linear", "rel_error_linear", "ratio_paper", "ratio", "status"])
            for rid in ids:
                cells = {k: report[f"{prefix}.{rid}.{k}"] for k in ("J_nonlinear", "J_linear", "ratio")}
                m = _STATE.search(reg[f"{prefix}.{rid}.J_linear"].quantity)
                fmt = lambda v: "" if v is None else f"{v:.6g}"  # noqa: E731
                status = "/".join(sorted({c.status for c in cells.values()}))
                w.writerow([rid, m.group(1), m.group(2)] + sum(
                    ([f"{c.paper_value:.4f}", fmt(c.computed_value), fmt(c.rel_error)] for c in cells.values()), [])
                    + [status])
        paths.append(path)
    return paths
