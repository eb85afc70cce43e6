"""The reproduction report: what orbitlib computes for every printed number of the registry, and two verdicts.

*Providers* compute the quantity behind each registry entry (:mod:`orbitlib.paper.registry`) with orbitlib, under the
setting the paper states and, where the errata page found one, under the setting that reproduces the printed
number (:class:`Computed`). :func:`build_report` joins them into :class:`ReportRow`: the stated-setting ``status``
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

from .registry import STATUSES, PaperValue, load_registry, load_tolerances, reproduced_verdict, tolerance_for, \
    unit_of, verdict, within

__all__ = ["ReportRow", "Computed", "build_report", "write_report", "summary", "reproduced_summary",
           "group_summary", "figure_deviations", "md_escape", "PROVIDERS", "REPORT_COLUMNS"]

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


# --- providers ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Computed:
    """What a provider computed for one printed number.

    Attributes
    ----------
    value : float or None
        Under the setting the paper states.
    note : str
        How it was computed, and what is left over.
    reproducing : float or None
        Under the setting of the errata entry ``erratum`` (``None``: no such setting, or the same as stated).
    erratum : str or None
        ``"E3"``, ``"E6"``, ``"E7"``: the errata entry that documents the reproducing setting.
    tried : str
        For a number no setting reproduces: what was tried.
    """

    value: float | None
    note: str
    reproducing: float | None = None
    erratum: str | None = None
    tried: str = ""


Provided = dict[str, "Computed | tuple[float, str]"]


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
    from .tables import setup

    P_e3 = setup("t2").reproducing.riccati(0.0)
    for i in range(2):
        for j in range(2):
            out[f"sat.P.{i}{j}"] = Computed(
                float(P[i, j]), f"stated setting Q = diag(1/10, 0), R = 1 (PRE solver = scipy ARE to "
                                f"{np.max(np.abs(P - P_are)):.1e})" + best + f"; E3 setting (PRE solver): {P_e3[i, j]:.5g}",
                reproducing=float(P_e3[i, j]), erratum="E3")
    return out


def _rel(v: float, paper: float) -> float:
    return abs(v - paper) / abs(paper)


#: What is left over where the reproducing setting of Tables 1-2 misses the printed precision (the research behind
#: the errata page; each number in a note is computed, the text says what was tried).
_RESIDUE = {
    ("t1", "J_nonlinear", ""): "not identified: inputs held on the knot grid cost the far rows' fast initial transient "
                               "slightly more or less than the paper, and near the orbit no single cost factor fits "
                               "all rows (tried: continuous inputs, trapezoidal, explicit and implicit Euler, "
                               "midpoint, Heun, RK4 with knot-point costs, collocation in transverse coordinates, "
                               "1000 or 1001 knots)",
    ("t1", "J_linear", ""): "no single parameter fits all rows (tried: gain x 1.001, phase +1 mrad, hold time "
                            "0.0101 s, P + 0.001, hold 10/1000 s, continuous and ode45 integration); not identified",
    ("t2", "J_nonlinear", ""): "the printed optima scatter about the certified optimum at the printed states by more "
                               "than their precision (tried: inputs held on 1000 knots over 20 s, the rounding boxes "
                               "of the states); consistent with an inaccurate optimiser, not identified",
    ("t2", "J_linear", ""): "ode45's step sequence, hence its error, changes within the rounding box of the printed "
                            "state",
    ("t2", "ratio", ""): "follows from J_nonlinear and J_linear",
    ("t1", "ratio", ""): "follows from J_nonlinear and J_linear",
}


def _residue(table: str, q: str, v: float, paper: float, band: float) -> str:
    rel = v / paper - 1
    if abs(v - paper) <= band:
        return f"E setting within the printed precision (rel. {rel:+.1e})"
    return f"residue {rel:+.1e} beyond the printed precision {band / abs(paper):.0e}: {_RESIDUE[(table, q, '')]}"


def _table_note(table: str, q: str, st, rp, paper: float, band: float) -> str:
    key = {"J_nonlinear": "J_opt", "J_linear": "J_linear", "ratio": "ratio"}[q]
    parts = []
    if q == "J_nonlinear" and table == "t2":
        parts.append(f"stated: infinite-horizon optimum certified at T = {st['horizon_certified']:g} s to "
                     f"{st['truncation_bound']:.0e} (the 10-s value with the terminal cost, {st['J_opt_terminal_10s']:.6g}, "
                     f"is {st['J_opt_terminal_10s'] / st['J_opt'] - 1:+.1e} off)")
        parts.append(f"E7: certified at T = {rp['horizon_certified']:g} s to {rp['truncation_bound']:.0e}")
    elif q == "J_nonlinear":
        parts.append("stated: Hermite-Simpson, multi-start " + ("verified" if st["verified"] else "NOT verified"))
        if st["distinct_optima"]:
            parts.append("distinct local optima " + ", ".join(f"{c:.6g}" for c in st["local_optima"]))
    elif q == "J_linear" and table == "t2":
        lo, hi = rp["J_linear_rounding_range"]
        parts.append(f"E7 ode45 + trapz {rp['J_linear']:.6g} (the exact integral is {rp['J_linear_exact']:.6g}, "
                     f"{rp['J_linear_exact'] / paper - 1:+.1e}: the printed value carries ode45's error); over the "
                     f"rounding box of the printed state ode45 gives {lo:.6g} to {hi:.6g}")
    elif q == "ratio" and table == "t1" and st["distinct_optima"]:
        parts.append(f"the printed J_nonlinear is a non-global local optimum: the corrected ratio (global optimum "
                     f"over J_linear) is {st['ratio_global']:.4f} under the stated setting and "
                     f"{rp['ratio_global']:.4f} under E6")
    if not (q == "J_linear" and table == "t2"):
        parts.append(f"E setting gives {rp[key]:.6g}")
    parts.append(_residue(table, q, rp[key], paper, band))
    return "; ".join(parts)


def _provide_table(table: str, reg: list[PaperValue]) -> Provided:
    from .tables import compute_table, setup

    out: Provided = {}
    keys = {"J_nonlinear": "J_opt", "J_linear": "J_linear", "ratio": "ratio"}
    by_id = {r.id: r for r in reg}
    frames = compute_table(table, progress=False)
    st, rp = frames["stated"], frames["reproducing"]
    erratum = setup(table).reproducing.erratum
    for row in st.index:
        for q, key in keys.items():
            entry = by_id[f"{table}.r{row:02d}.{q}"]
            note = _table_note(table, q, st.loc[row], rp.loc[row], entry.paper_value, entry.tolerance)
            out[entry.id] = Computed(float(st.loc[row, key]), note, float(rp.loc[row, key]), erratum)
    return out


def _provide_table1(reg: list[PaperValue]) -> Provided:
    return _provide_table("t1", reg)


def _provide_table2(reg: list[PaperValue]) -> Provided:
    return _provide_table("t2", reg)


def _provide_fig5(reg: list[PaperValue]) -> Provided:
    from .trajectories import satellite_fig5_curves

    out: Provided = {}
    st, rp = satellite_fig5_curves("stated"), satellite_fig5_curves("reproducing")
    for r in reg:
        if not r.id.startswith("fig5."):
            continue
        kind = r.id.split(".")[1]
        v = float(np.interp(r.t, st["t"], st[kind]))
        vr = float(np.interp(r.t, rp["t"], rp[kind]))
        out[r.id] = Computed(v, f"stated weights from Table 2 row {st['row']}'s state; E7 weights Q = diag(1/5, 0), R = 1/4 "
                                f"give {vr:.5g} (deviation {abs(vr - r.paper_value):.1e})", vr, "E7")
    return out


#: The providers, each computing the rows whose id starts with its prefix (a function of the registry).
PROVIDERS: dict = {
    "ms.": _provide_mass_spring,
    "sat.": _provide_satellite,
    "t1.": _provide_table1,
    "t2.": _provide_table2,
    "fig5.": _provide_fig5,
}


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
        Id prefix -> function of the registry returning ``{id: Computed or (value, note)}`` (default
        :data:`PROVIDERS`); a provider runs only if some registry id starts with its prefix.

    Returns
    -------
    list of ReportRow
        One row per registry entry, in registry order, with both verdicts.

    Raises
    ------
    InvalidSettingsError
        If no group tolerance covers a registry entry (:func:`~orbitlib.paper.registry.tolerance_for`).
    """
    registry = registry if registry is not None else load_registry()
    providers = PROVIDERS if providers is None else providers
    computed: dict[str, Computed] = {}
    for prefix, fn in providers.items():
        if any(r.id.startswith(prefix) for r in registry):
            computed.update({k: _as_computed(v) for k, v in fn(registry).items()})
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
