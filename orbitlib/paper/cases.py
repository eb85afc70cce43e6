"""Beyond the paper, end to end: Gamma(e), the NHIM, the lamination L, the HJE check and the nonlinear feedback.

For each case of :data:`CASES` (both paper examples and a 3-state system the paper does not treat)
:func:`analyse_case` runs the pipeline of Sections 3-5 and returns a :class:`CaseResult`: a JSON-ready
``summary`` (what ``book/_generated/cases/<case>.json`` holds) and arrays for the figures.

1. Proposition 3.3: the family Gamma(e) of invariant circles on ``H = e`` and its return time ``tau(e)``,
   continued from ``e = 0`` until the requested range or the continuation's own limit;
2. Theorems 4.1-4.2 and Lemmas 5.1, 5.3: the splitting ``T + N^s + N^u`` along Gamma_0 and along the extreme
   members of the family, the rate ``a`` and the constants of ineq. (nhim_estimates);
3. Proposition 5.4: the lamination L by the stable-manifold method, with ``max |H|``, ``max |omega|_L|`` and
   ``dV = p dx``;
4. Theorem 5.5: the HJE residual of the interpolated ``V`` on a grid of the region, the feedback's evaluation time,
   and the closed-loop costs from states in the region: nonlinear feedback vs collocation optimum (multi-start)
   vs the linear PRE feedback.

Results are cached on disk (:mod:`orbitlib.cache`), keyed by the case and by orbitlib's code.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Callable

import numpy as np

from .. import examples
from . import systems
from ..tools.cache import code_version, memory

__all__ = ["CaseSettings", "CaseResult", "CASES", "build_case", "analyse_case", "write_cases"]


@dataclass(frozen=True)
class CaseSettings:
    """The settings of one system's run: problem, continuation range, lamination options, states for the costs."""

    key: str
    title: str
    problem: Callable = field(repr=False)
    e_max: float
    e_step: float
    lamination: dict = field(repr=False)
    cost_states: tuple = field(repr=False)
    ocp_horizon: float
    sim_horizon: float
    grid: dict = field(repr=False)


#: The cases run by :func:`analyse_case`: both paper examples and a 3-state system the paper does not treat.
CASES: dict[str, CaseSettings] = {
    "mass-spring": CaseSettings(
        "mass-spring", "Mass-spring (Sec. 6.1, model derived from the stated coordinates)",
        lambda: systems.mass_spring_problem("derived"), 1.0, 0.1,
        dict(phases=128, s_max=15.0, s_samples=201, xa_lower=[-0.95], xa_upper=[60.0]),
        ((0.5, 0.3), (2.5, -0.3), (4.0, 0.8), (1.0, 2.0)), 10.0, 20.0,
        dict(xa=[np.linspace(-0.6, 3.0, 19)], phases=24)),
    "satellite": CaseSettings(
        "satellite", "Satellite (Sec. 6.2, printed model, stated Q and R)", systems.satellite_problem, 0.1, 0.01,
        dict(phases=64, directions=32, s_samples=121),
        ((0.5, 0.03, 0.03), (1.0, -0.05, 0.02), (2.0, 0.1, -0.05), (3.0, -0.1, -0.1), (0.0, 0.2, 0.0)), 30.0, 80.0,
        dict(xa=[np.linspace(-0.25, 0.25, 9)] * 2, phases=12)),
    "hopf3": CaseSettings(
        "hopf3", "Hopf oscillator + open-loop unstable third direction (n = 3, not in the paper)",
        examples.hopf3_problem, 0.5, 0.05, dict(phases=64, directions=32, s_samples=121),
        ((0.0, 0.1, 0.1), (1.0, -0.1, 0.1), (2.0, 0.2, -0.2), (3.0, 0.15, 0.1)), 10.0, 20.0,
        dict(xa=[np.linspace(-0.2, 0.2, 9)] * 2, phases=12)),
}


@dataclass(frozen=True)
class CaseResult:
    """``summary``: JSON-ready numbers; ``data``: arrays for the figures (circles of the family, growth, samples)."""

    case: str
    summary: dict
    data: dict = field(repr=False)


def _case(key: str) -> CaseSettings:
    if key not in CASES:
        raise KeyError(f"unknown case {key!r}; choose one of {sorted(CASES)}")
    return CASES[key]


@lru_cache(maxsize=None)
def build_case(key: str) -> dict:
    """The live objects of a case: problem, Hamiltonian system, PRE solution, lamination L and feedback (in memory)."""
    from ..core.hamiltonian import hamiltonian_system
    from ..core.linearization import linearize
    from ..core.riccati import solve_periodic_riccati
    from ..synthesis.feedback import lamination_feedback
    from ..synthesis.lamination import compute_lamination

    c = _case(key)
    problem = c.problem()
    ham = hamiltonian_system(problem)
    ric = solve_periodic_riccati(linearize(ham).periodic_lq())
    t0 = time.perf_counter()
    lam = compute_lamination(ham, ric, **c.lamination)
    t_lam = time.perf_counter() - t0
    t0 = time.perf_counter()
    fb = lamination_feedback(lam, ric)
    return {"problem": problem, "hamiltonian": ham, "riccati": ric, "lamination": lam, "feedback": fb,
            "time_lamination": t_lam, "time_feedback_build": time.perf_counter() - t0}


def _nhim_summary(sp) -> dict:
    return {"e": sp.e, "tau": sp.tau, "a": sp.a, "C_s": sp.C_s, "C_u": sp.C_u, "C_c": sp.C_c,
            "stable_multipliers_abs": np.abs(sp.multipliers_stable).tolist(),
            "unstable_multipliers_abs": np.abs(sp.multipliers_unstable).tolist(),
            "closure_angle": sp.closure, "continuity": sp.continuity,
            "lemma_5_1_max_p0_component": sp.p0_component_of_stable(),
            "lemma_5_3_min_projectability": float(sp.projectability().min())}


def _grid(c: CaseSettings, period: float) -> np.ndarray:
    axes = [np.linspace(0.0, period, c.grid["phases"], endpoint=False)] + list(c.grid["xa"])
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.column_stack([m.ravel() for m in mesh])


def _costs(c: CaseSettings, objs: dict) -> list[dict]:
    from ..control.collocation import DirectCollocation, multistart
    from ..errors import OrbitlibError
    from ..control.simulate import simulate_state_feedback
    from ..control.plant import Plant
    from ..control.simulate import converged_linear_cost

    problem, ric, fb = objs["problem"], objs["riccati"], objs["feedback"]
    plant = Plant.from_transverse(problem)
    ocp = DirectCollocation(plant, scheme="hermite-simpson", knots=600, horizon=c.ocp_horizon, terminal=ric)
    rows = []
    for x0 in c.cost_states:
        x0 = np.asarray(x0, dtype=float)
        row: dict = {"x0": x0.tolist(), "inside_region": bool(fb.inside(x0))}
        row["J_linear"] = converged_linear_cost(plant, ric, x0).cost
        ms = multistart(ocp, x0, ric)
        row.update(J_optimal=ms.best.cost, J_optimal_verified=bool(ms.verified))
        try:
            row["J_nonlinear_feedback"] = simulate_state_feedback(problem, fb, x0, c.sim_horizon).cost
        except OrbitlibError as exc:
            row.update(J_nonlinear_feedback=None, J_nonlinear_feedback_error=" ".join(str(exc).split()))
        if row["J_nonlinear_feedback"] is not None:
            row["feedback_vs_optimal"] = row["J_nonlinear_feedback"] / row["J_optimal"] - 1.0
        row["linear_vs_optimal"] = row["J_linear"] / row["J_optimal"] - 1.0
        rows.append(row)
    return rows


def _analyse(key: str, version: str) -> dict:
    from ..synthesis.continuation import continue_family, normal_multipliers
    from ..synthesis.feedback import hje_residual
    from ..synthesis.nhim import nhim_splitting

    c = _case(key)
    objs = build_case(key)
    ham, lam, fb = objs["hamiltonian"], objs["lamination"], objs["feedback"]
    T = ham.period
    t0 = time.perf_counter()
    fam = continue_family(ham, c.e_max, step=c.e_step)
    t_cont = time.perf_counter() - t0
    circles = []
    for circ in fam.circles:
        pts = ham.flow(circ.q0, np.linspace(0.0, circ.tau, 97), rtol=1e-11)
        circles.append({"e": circ.e, "tau": circ.tau, "points": pts})
    splits = {"gamma0": nhim_splitting(ham, fam.circle(0.0), segments=64)}
    for name, circ in (("e_min", fam.circles[0]), ("e_max", fam.circles[-1])):
        splits[name] = nhim_splitting(ham, circ, segments=64)
    grid = _grid(c, T)
    hje = hje_residual(fb, grid, per_point=True)
    rel = hje.pop("relative_per_point")
    inside = grid[np.isfinite(rel)]
    t0 = time.perf_counter()
    for x in inside[:200]:
        fb(x)
    t_eval = (time.perf_counter() - t0) / max(min(len(inside), 200), 1)
    x, p, V = lam.samples()
    summary = {
        "case": key, "title": c.title, "n": ham.n, "period": T, "code_version": version,
        "continuation": {"family": [{"e": ci.e, "tau": ci.tau, "residual": ci.residual,
                                     "normal_multipliers_abs": np.sort(np.abs(normal_multipliers(ci.monodromy))).tolist()}
                                    for ci in fam.circles],
                         "e_range": [float(fam.e.min()), float(fam.e.max())], "stop_reason": fam.stop_reason,
                         "seconds": t_cont},
        "nhim": {k: _nhim_summary(v) for k, v in splits.items()},
        "lamination": {"max_H": lam.max_H, "max_omega": lam.max_omega, "max_dV_mismatch": lam.max_dV_mismatch,
                       "valid_fraction": float(lam.valid.mean()), "samples": int(lam.valid.sum()),
                       "epsilon": lam.epsilon, "xa_min": x[:, 1:].min(axis=0).tolist(),
                       "xa_max": x[:, 1:].max(axis=0).tolist(), "V_max": float(V.max()),
                       "seconds": objs["time_lamination"]},
        "hje_residual": {**hje, "grid_points": int(grid.shape[0]), "tol": fb.tol, "atol": fb.atol},
        "feedback": {"seconds_to_build": objs["time_feedback_build"], "evaluation_ms": 1e3 * t_eval,
                     "region_radius_quantiles": dict(zip(("min", "q10", "median", "q90", "max"), np.quantile(
                         fb.delta * np.expm1(fb.w_limit), [0, 0.1, 0.5, 0.9, 1.0]).tolist()))},
        "costs": _costs(c, objs),
    }
    data = {"circles": circles,
            "growth": {k: {kk: np.asarray(vv).tolist() for kk, vv in v.growth.items()} for k, v in splits.items()},
            "samples": {"x": x, "p": p, "V": V}, "grid": grid, "grid_relative_residual": rel}
    return {"summary": summary, "data": data}


def analyse_case(key: str) -> CaseResult:
    """Run (or load from the disk cache) Sections 3-5 of the paper end to end for ``CASES[key]``."""
    out = memory().cache(_analyse)(key, code_version())
    return CaseResult(key, out["summary"], out["data"])


def _jsonable(obj):
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        return None if not np.isfinite(obj) else float(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    return obj


def _summary(key: str) -> dict:
    return analyse_case(key).summary


def write_cases(out_dir: Path, keys=None, *, n_jobs: int = 2, progress: bool = True) -> list[Path]:
    """Write ``<out_dir>/<case>.json`` (the summaries) for every case; cases run in parallel (joblib processes)."""
    from ..tools.parallel import parallel_map

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    keys = list(keys or CASES)
    summaries = parallel_map(_summary, [(k,) for k in keys], n_jobs=n_jobs, desc="Sections 3-5 per case",
                             progress=progress)
    paths = []
    for key, summary in zip(keys, summaries):
        path = out_dir / f"{key}.json"
        path.write_text(json.dumps(_jsonable(summary), indent=1) + "\n")
        paths.append(path)
    return paths
