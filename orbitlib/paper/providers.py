"""The providers of the reproduction report: orbitlib's value for every printed number of the registry.

A provider is a function of the registry (:mod:`orbitlib.paper.registry`) that computes the quantities behind one
group of entries (the mass-spring's ``calH``, monodromy and multipliers of Section 6.1; the satellite's blocks,
Taylor coefficients and ``P`` of Section 6.2; Tables 1 and 2; the curves of Fig. 5) under the setting the paper
states and, where the errata page found one, under the setting that reproduces the printed number
(:class:`Computed`). :data:`PROVIDERS` maps each group's key, the exact first component of its ids, to its provider;
:func:`orbitlib.paper.report.build_report` joins the values with the registry and gives the verdicts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .registry import PaperValue

__all__ = ["Computed", "PROVIDERS", "group_key"]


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
        v = float(np.interp(r.t, st.t, st.input(kind)))
        vr = float(np.interp(r.t, rp.t, rp.input(kind)))
        out[r.id] = Computed(v, f"stated weights from Table 2 row {st.row}'s state; E7 weights Q = diag(1/5, 0), R = 1/4 "
                                f"give {vr:.5g} (deviation {abs(vr - r.paper_value):.1e})", vr, "E7")
    return out


#: The providers by registry group. ``PROVIDERS[key]`` computes the rows whose id's first component is exactly ``key``
#: (``"t1"`` for ``t1.r01.J_linear``, see :func:`group_key`).
PROVIDERS: dict = {
    "ms": _provide_mass_spring,
    "sat": _provide_satellite,
    "t1": _provide_table1,
    "t2": _provide_table2,
    "fig5": _provide_fig5,
}


def group_key(entry_id: str) -> str:
    """The provider key of a registry id: its first dot-separated component (``"t1"`` for ``"t1.r01.J_linear"``).

    Parameters
    ----------
    entry_id : str
        A registry id (:class:`~orbitlib.paper.registry.PaperValue`).

    Returns
    -------
    str
        The part before the first ``"."``.
    """
    return entry_id.split(".", 1)[0]
