"""The reproduction report: what orbitlib computes for every printed number of the registry, and the verdict.

*Providers* compute the quantity behind each registry entry (:mod:`orbitlib.paper.registry`) with orbitlib;
:func:`build_report` joins the two into rows ``id, quantity, paper_value, computed_value, rel_error, tolerance,
status, note`` with ``status`` one of ``match`` (``|computed - printed| <= tolerance``), ``differs`` or
``not-yet`` (no provider computes it yet). :func:`write_report` writes ``reproduction.csv`` and the Markdown
fragments of the book's reproducibility page.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .registry import STATUSES, PaperValue, load_registry, verdict

__all__ = ["ReportRow", "build_report", "write_report", "summary", "md_escape", "PROVIDERS", "REPORT_COLUMNS"]

REPORT_COLUMNS = ["id", "quantity", "paper_value", "computed_value", "rel_error", "tolerance", "status", "note"]


@dataclass(frozen=True)
class ReportRow:
    """A registry entry joined with what orbitlib computed for it."""

    id: str
    quantity: str
    paper_value: float
    computed_value: float | None
    rel_error: float | None
    tolerance: float
    status: str
    note: str

    def as_csv(self) -> dict:
        """Row for the CSV writer."""
        fmt = lambda v: "" if v is None else repr(float(v))  # noqa: E731
        return {"id": self.id, "quantity": self.quantity, "paper_value": repr(self.paper_value),
                "computed_value": fmt(self.computed_value), "rel_error": fmt(self.rel_error),
                "tolerance": repr(self.tolerance), "status": self.status, "note": self.note}


# --- providers ---------------------------------------------------------------------------------------------
Provided = dict[str, tuple[float, str]]


def _fit_coefficient(values: np.ndarray, basis: np.ndarray) -> tuple[float, float]:
    if np.allclose(basis, 1.0):
        c = float(np.mean(values))
    else:
        c = float(values @ basis / (basis @ basis))
    return c, float(np.max(np.abs(values - c * basis)))


def _provide_mass_spring(reg: list[PaperValue]) -> Provided:
    from .errata import mass_spring_model_comparison
    from .systems import mass_spring_problem
    from ..core.hamiltonian import hamiltonian_system
    from ..core.hypotheses import controllability_gramian
    from ..core.linearization import linearize
    from ..core.monodromy import monodromy

    lin = linearize(hamiltonian_system(mass_spring_problem("printed")))
    t = np.linspace(0.0, 2 * np.pi, 97, endpoint=False)
    H = np.stack([lin.calH(tj) for tj in t])
    bases = {"02": np.cos(t) ** 2, "03": np.sin(t) * np.cos(t), "12": np.sin(t) * np.cos(t), "13": np.sin(t) ** 2,
             "31": np.ones_like(t)}
    out: Provided = {}
    for ij, b in bases.items():
        c, res = _fit_coefficient(H[:, int(ij[0]), int(ij[1])], b)
        out[f"ms.calH.{ij}"] = (c, f"model as printed; max |calH_ij(t) - c b(t)| = {res:.1e}")
    mask = np.ones((4, 4), bool)
    for ij in bases:
        mask[int(ij[0]), int(ij[1])] = False
    out["ms.calH.zeros"] = (float(np.max(np.abs(H[:, mask]))), "model as printed")
    blocks = [lin.blocks(tj) for tj in t]
    out["ms.Abar"] = (float(max(abs(b.A[0, 0]) for b in blocks)), "max |A(t)|, model as printed")
    out["ms.Q"] = (float(blocks[0].Q[0, 0]), "model as printed")
    c, res = _fit_coefficient(np.array([b.Rbar[0, 0] for b in blocks]), np.sin(t) ** 2)
    out["ms.Rbar"] = (c, f"max residual of the fit {res:.1e}")
    lq = lin.periodic_lq()
    out["ms.gramian"] = (float(controllability_gramian(lq, 0.0, 2 * np.pi)[0, 0]),
                         "W_c(0, 2 pi) by the Lyapunov ODE (orbitlib.core.hypotheses.controllability_gramian)")
    mono = monodromy(lin)
    cmp = mass_spring_model_comparison()
    other = (f"derived from the stated coordinates instead: multipliers {cmp['derived']['unstable']:.5g}, "
             f"{cmp['derived']['stable']:.5g}; Hale frame: {cmp['hale']['unstable']:.5g}, {cmp['hale']['stable']:.5g}")
    for i in range(4):
        for j in range(4):
            out[f"ms.monodromy.{i}{j}"] = (float(mono.full[i, j]), "model as printed (segment-wise CVODES, rtol 1e-12)")
    out["ms.eig.large"] = (float(mono.multipliers.unstable[0].real), "model as printed; " + other)
    out["ms.eig.small"] = (float(mono.multipliers.stable[0].real),
                           f"as 1/large (direct: {mono.multipliers.stable_direct[0].real:.8g}); model as printed")
    out["ms.eig.trivial"] = (mono.trivial_multiplier_error, "max |mu - 1| of the two trivial multipliers")
    return out


def _provide_satellite(reg: list[PaperValue]) -> Provided:
    import casadi as ca
    import scipy.linalg as sla

    from .errata import satellite_riccati_candidates
    from .systems import satellite_derived, satellite_problem
    from ..core.hamiltonian import hamiltonian_system
    from ..core.linearization import linearize
    from ..core.riccati import solve_periodic_riccati

    out: Provided = {}
    lin = linearize(hamiltonian_system(satellite_problem("printed")))
    lin_d = linearize(hamiltonian_system(satellite_problem("derived")))
    t = np.linspace(0.0, 2 * np.pi, 33, endpoint=False)
    H = np.stack([lin.calH(tj) for tj in t])
    Hd = np.stack([lin_d.calH(tj) for tj in t])
    same = float(np.max(np.abs(H - Hd)))
    printed = {r.id: r for r in reg if r.id.startswith("sat.calH.") and r.id != "sat.calH.zeros"}
    mask = np.ones((6, 6), bool)
    for pid in printed:
        i, j = int(pid[-2]), int(pid[-1])
        mask[i, j] = False
        out[pid] = (float(H[0, i, j]), f"model as printed (derived from the polar model differs by {same:.1e}); "
                                       f"variation over t {np.ptp(H[:, i, j]):.1e}")
    out["sat.calH.zeros"] = (float(np.max(np.abs(H[:, mask]))), "model as printed")
    b = lin.blocks(0.0)
    out["sat.Abar.01"] = (float(b.A[0, 1]), "")
    out["sat.Abar.10"] = (float(b.A[1, 0]), "")
    out["sat.Rbar.11"] = (float(b.Rbar[1, 1]), "")
    out["sat.Q.00"] = (float(b.Q[0, 0]), "")
    # Taylor coefficients of f0, f2 of the model derived from the polar equations
    sys_d = satellite_derived()
    x = ca.SX.sym("x", 3)
    F = sys_d.drift_fn(x)
    x1 = x[1]
    f0 = F[0] - 1
    f2 = F[2] + x1  # x2' = -x1 + f2(x1)
    taylor = ca.Function("taylor", [x], [ca.jacobian(f0, x1), ca.hessian(f0, x1)[0], ca.hessian(f2, x1)[0]])
    c1, h0, h2 = (float(v) for v in taylor([0.0, 0.0, 0.0]))
    out["sat.f0.c1"] = (c1, "derived from the polar model by automatic differentiation")
    out["sat.f0.c2"] = (0.5 * h0, "derived from the polar model by automatic differentiation")
    out["sat.f2.c2"] = (0.5 * h2, "derived from the polar model by automatic differentiation")
    # P: periodic Riccati solver vs scipy's ARE; which setting reproduces the printed P
    sol = solve_periodic_riccati(lin.periodic_lq())
    P = sol(0.0)
    A = b.A
    P_are = sla.solve_continuous_are(A, np.array([[0.0], [1.0]]), b.Q, np.array([[2.0]]))
    P_printed = np.array([[next(r.paper_value for r in reg if r.id == f"sat.P.{i}{j}") for j in range(2)]
                          for i in range(2)])
    cands = satellite_riccati_candidates(P_printed)
    tol = next(r.tolerance for r in reg if r.id == "sat.P.00")
    hits = [c for c in cands if c.max_abs_deviation <= tol]
    best = ("; reproduced within the printed digits by " + " or ".join(c.description for c in hits)
            if hits else f"; no scaled setting reproduces it (best: {cands[0].description}, "
                         f"max dev {cands[0].max_abs_deviation:.3g})")
    for i in range(2):
        for j in range(2):
            out[f"sat.P.{i}{j}"] = (float(P[i, j]), f"stated setting Q = diag(1/10, 0), R = 1 (PRE solver = scipy ARE to "
                                                    f"{np.max(np.abs(P - P_are)):.1e})" + best)
    return out


def _provide_tables(reg: list[PaperValue]) -> Provided:
    from .tables import compute_table

    out: Provided = {}
    keys = {"J_nonlinear": "J_opt", "J_linear": "J_linear", "ratio": "ratio"}
    for table in ("t1", "t2"):
        frames = compute_table(table, progress=False)
        st, rp = frames["stated"], frames["reproducing"]
        for row in st.index:
            for q, key in keys.items():
                rid = f"{table}.r{row:02d}.{q}"
                paper = next(r.paper_value for r in reg if r.id == rid)
                v, vr = float(st.loc[row, key]), float(rp.loc[row, key])
                note = (f"stated setting ({'infinite horizon, ' if q != 'J_linear' else ''}multi-start "
                        f"{'verified' if st.loc[row, 'verified'] else 'NOT verified'}); reproducing setting "
                        f"gives {vr:.6g} (rel. error {abs(vr - paper) / abs(paper):.1e})")
                if q == "J_nonlinear" and st.loc[row, "distinct_optima"]:
                    note += "; distinct local optima " + ", ".join(f"{c:.6g}" for c in st.loc[row, "local_optima"])
                out[rid] = (v, note)
    return out


def _provide_fig6(reg: list[PaperValue]) -> Provided:
    from .trajectories import satellite_fig6_curves

    out: Provided = {}
    st, rp = satellite_fig6_curves("stated"), satellite_fig6_curves("reproducing")
    for r in reg:
        if not r.id.startswith("fig6."):
            continue
        kind = r.id.split(".")[1]
        v = float(np.interp(r.t, st["t"], st[kind]))
        vr = float(np.interp(r.t, rp["t"], rp[kind]))
        out[r.id] = (v, f"stated weights from Table 2 row 7's state; reproducing weights Q = diag(1/5, 0), R = 1/4 "
                        f"give {vr:.5g} (deviation {abs(vr - r.paper_value):.1e})")
    return out


#: The providers, each computing the rows whose id starts with its prefix (a function of the registry).
PROVIDERS: dict = {
    "ms.": _provide_mass_spring,
    "sat.": _provide_satellite,
    "t": _provide_tables,  # t1.* and t2.*
    "fig6.": _provide_fig6,
}


def build_report(registry: list[PaperValue] | None = None, providers=None) -> list[ReportRow]:
    """Join the registry with every provider's values (rows without a provider are ``not-yet``)."""
    registry = registry if registry is not None else load_registry()
    providers = PROVIDERS if providers is None else providers
    computed: Provided = {}
    for prefix, fn in providers.items():
        if any(r.id.startswith(prefix) for r in registry):
            computed.update(fn(registry))
    rows = []
    for r in registry:
        value, note = computed.get(r.id, (None, "no provider computes this number"))
        status, rel = verdict(r.paper_value, value, r.tolerance)
        rows.append(ReportRow(r.id, r.quantity, r.paper_value, value, rel, r.tolerance, status, note))
    return rows


def md_escape(text: str) -> str:
    """Backslash-escape every ASCII punctuation character so that Markdown shows ``text`` literally."""
    return "".join("\\" + ch if (ch.isascii() and not ch.isalnum() and not ch.isspace()) else ch for ch in text)


def _num(v: float | None) -> str:
    return "" if v is None else f"{v:.6g}"


def summary(rows: list[ReportRow]) -> dict[str, int]:
    """Count of rows per status."""
    return {s: sum(r.status == s for r in rows) for s in STATUSES}


def write_report(out_dir: Path, rows: list[ReportRow] | None = None) -> Path:
    """Write ``reproduction.csv`` and the Markdown summary ``reproduction_summary.md`` into ``out_dir``."""
    rows = rows if rows is not None else build_report()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "reproduction.csv"
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=REPORT_COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow(r.as_csv())
    reg = {p.id: p for p in load_registry()}
    counts = summary(rows)
    groups: dict[str, dict[str, int]] = {}
    for r in rows:
        g = groups.setdefault(reg[r.id].group if r.id in reg else "other", {s: 0 for s in STATUSES})
        g[r.status] += 1
    lines = [f"**{len(rows)} printed numbers**: {counts['match']} match, {counts['differs']} differ, "
             f"{counts['not-yet']} not yet computed.", "",
             "| group | match | differs | not-yet |", "|---|---:|---:|---:|"]
    for g, c in groups.items():
        lines.append(f"| {g} | {c['match']} | {c['differs']} | {c['not-yet']} |")
    differs = [r for r in rows if r.status == "differs"]
    if differs:
        lines += ["", "Where the computation and the paper part (the notes name the setting that reproduces the printed "
                  "value; the errata page explains each):", "",
                  "| group | rows that differ | max rel. error | example note |", "|---|---:|---:|---|"]
        by_group: dict[str, list[ReportRow]] = {}
        for r in differs:
            by_group.setdefault(reg[r.id].group if r.id in reg else "other", []).append(r)
        for g, rs in by_group.items():
            worst = max(rs, key=lambda r: r.rel_error or 0.0)
            lines.append(f"| {g} | {len(rs)} | {worst.rel_error:.1e} | {md_escape(worst.id)}: {md_escape(worst.note)} |")
    (out_dir / "reproduction_summary.md").write_text("\n".join(lines) + "\n")
    table = ["```{list-table}", ":header-rows: 1", ":class: reproduction-table", ""]
    table.append("* - " + "\n  - ".join(["id", "quantity", "printed", "computed", "rel. error", "tolerance",
                                          "status", "note"]))
    for r in rows:
        cells = [md_escape(r.id), md_escape(r.quantity), _num(r.paper_value), _num(r.computed_value),
                 "" if r.rel_error is None else f"{r.rel_error:.1e}", f"{r.tolerance:.1e}", r.status,
                 md_escape(r.note)]
        table.append("* - " + "\n  - ".join(c if c else " " for c in cells))
    table.append("```")
    (out_dir / "reproduction_rows.md").write_text("\n".join(table) + "\n")
    return path
