"""Beyond the paper, end to end: Gamma(e), the NHIM, the lamination L, the HJE check and the nonlinear feedback.

For each case of :data:`CASES` (both paper examples and a 3-state system the paper does not treat)
:func:`analyse_case` runs the pipeline of Sections 3-5 and returns a :class:`CaseResult`: a JSON-ready
``summary`` (what ``book/_generated/cases/<case>.json`` holds) and arrays for the figures.

1. Proposition 2: the family Gamma(e) of invariant circles on ``H = e`` and its return time ``tau(e)``,
   continued from ``e = 0`` until the requested range or the continuation's own limit;
2. Theorems 1–2 and Lemmas 5, 7: the splitting ``T + N^s + N^u`` along Gamma_0 and along the extreme
   members of the family, the rate ``a`` and the constants of ineq. (18) [nhim_estimates];
3. Proposition 3: the lamination L by the stable-manifold method, with ``max |H|``, ``max |omega|_L|`` and
   ``dV = p dx``;
4. Theorem 3: the HJE residual of the interpolated ``V`` on a grid of the region, the feedback's evaluation time,
   and the closed-loop costs from states in the region: nonlinear feedback vs collocation optimum (multi-start)
   vs the linear PRE feedback.

Results are cached on disk (:mod:`orbitlib.tools.cache`), keyed by the case and by orbitlib's code.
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
from ..control.collocation import OCPSettings
from ..synthesis.lamination import LaminationSettings
from ..tools.cache import cached_call, code_version, is_cached

__all__ = ["CaseSettings", "CheckGrid", "CaseObjects", "CaseResult", "CASES", "build_case", "analyse_case",
           "write_cases"]


@dataclass(frozen=True, kw_only=True)
class CheckGrid:
    """The grid on which the HJE residual is checked: ``phases`` equispaced ``x0`` times the ``xa`` axes."""

    phases: int
    xa: tuple

    def points(self, period: float) -> np.ndarray:
        """All grid points ``(x0, xa)``, one per row.

        Parameters
        ----------
        period : float
            The period ``T``: the ``phases`` values of ``x0`` are equispaced on ``[0, T)``.

        Returns
        -------
        numpy.ndarray
            Shape ``(phases * prod(len(a) for a in xa), 1 + len(xa))``.
        """
        axes = [np.linspace(0.0, period, self.phases, endpoint=False)] + [np.asarray(a, float) for a in self.xa]
        mesh = np.meshgrid(*axes, indexing="ij")
        return np.column_stack([m.ravel() for m in mesh])


@dataclass(frozen=True, kw_only=True)
class CaseSettings:
    """One system's run of Sections 3-5: the problem and every setting of its computations (shown by ``repr``).

    Attributes
    ----------
    key, title : str
        Name and a description.
    problem : callable
        Builds the :class:`~orbitlib.core.problem.OrbitalProblem`.
    e_max, e_step : float
        Continuation of ``Gamma(e)`` to ``|e| = e_max`` with initial step ``e_step`` (Proposition 2).
    lamination : LaminationSettings
        The sampling of ``L`` (Proposition 3).
    cost_states : tuple
        Initial states ``x`` (transverse coordinates) of the cost comparison (Theorem 3).
    ocp : OCPSettings
        How the collocation optimum is computed.
    sim_horizon : float
        Horizon of the nonlinear feedback's closed loop.
    grid : CheckGrid
        Where the HJE residual is checked.
    """

    key: str
    title: str
    problem: Callable = field(repr=False)
    e_max: float
    e_step: float
    lamination: LaminationSettings
    cost_states: tuple
    ocp: OCPSettings
    sim_horizon: float
    grid: CheckGrid = field(repr=False)


def _ocp(horizon: float) -> OCPSettings:
    return OCPSettings(scheme="hermite-simpson", knots=600, horizon=horizon, screen_scheme=None)


#: The cases run by :func:`analyse_case`: both paper examples and a 3-state system the paper does not treat.
CASES: dict[str, CaseSettings] = {
    "mass-spring": CaseSettings(
        key="mass-spring", title="Mass-spring (Sec. 6.1, model derived from the stated coordinates)",
        problem=lambda: systems.mass_spring_problem("derived"), e_max=1.0, e_step=0.1,
        lamination=LaminationSettings(phases=128, s_max=15.0, s_samples=201, radius=30.0, xa_lower=(-0.95,),
                                      xa_upper=(60.0,)),
        cost_states=((0.5, 0.3), (2.5, -0.3), (4.0, 0.8), (1.0, 2.0)), ocp=_ocp(10.0), sim_horizon=20.0,
        grid=CheckGrid(phases=24, xa=(tuple(np.linspace(-0.6, 3.0, 19)),))),
    "satellite": CaseSettings(
        key="satellite", title="Satellite (Sec. 6.2, printed model, stated Q and R)",
        problem=systems.satellite_problem, e_max=0.1, e_step=0.01,
        lamination=LaminationSettings(phases=64, directions=32, s_samples=121),
        # the last three far enough out that the linear feedback is 5-10 % above the optimum
        cost_states=((0.5, 0.03, 0.03), (1.0, -0.05, 0.02), (2.0, 0.1, -0.05), (3.0, -0.1, -0.1), (0.0, 0.2, 0.0),
                     (1.0, -0.25, 0.15), (0.5, 0.3, 0.3), (2.0, -0.3, 0.1)),
        ocp=_ocp(30.0), sim_horizon=80.0, grid=CheckGrid(phases=12, xa=(tuple(np.linspace(-0.25, 0.25, 9)),) * 2)),
    "hopf3": CaseSettings(
        key="hopf3", title="Hopf oscillator + open-loop unstable third direction (n = 3, not in the paper)",
        problem=examples.hopf3_problem, e_max=0.5, e_step=0.05,
        lamination=LaminationSettings(phases=64, directions=32, s_samples=121),
        cost_states=((0.0, 0.1, 0.1), (1.0, -0.1, 0.1), (2.0, 0.2, -0.2), (3.0, 0.15, 0.1)), ocp=_ocp(10.0),
        sim_horizon=20.0, grid=CheckGrid(phases=12, xa=(tuple(np.linspace(-0.2, 0.2, 9)),) * 2)),
}


@dataclass(frozen=True)
class CaseResult:
    """``summary``: JSON-ready numbers; ``data``: arrays for the figures (circles of the family, growth, samples)."""

    case: str
    summary: dict
    data: dict = field(repr=False)


@dataclass(frozen=True, kw_only=True)
class CaseObjects:
    """The live objects of a case (in memory): problem, ``H``, PRE solution, lamination ``L``, feedback, timings."""

    settings: CaseSettings = field(repr=False)
    problem: object = field(repr=False)
    hamiltonian: object = field(repr=False)
    riccati: object = field(repr=False)
    lamination: object = field(repr=False)
    feedback: object = field(repr=False)
    time_lamination: float
    time_feedback_build: float


def _case(key: str) -> CaseSettings:
    if key not in CASES:
        raise KeyError(f"unknown case {key!r}; choose one of {sorted(CASES)}")
    return CASES[key]


@lru_cache(maxsize=None)
def build_case(key: str) -> CaseObjects:
    """The live objects of ``CASES[key]``: problem, Hamiltonian system, PRE solution, lamination L and feedback.

    Loaded from the disk cache when computed before (by any process; they pickle), so notebooks and tests that need
    the same case's lamination share one computation.
    """
    parts = cached_call(_build, key, code_version(__name__))
    return CaseObjects(settings=_case(key), **parts)


def _build(key: str, version: str) -> dict:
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
    lam = compute_lamination(ham, ric, c.lamination)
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
            "stable_p0_component_max": sp.p0_component_of_stable(),
            "stablesubspace_projection_min_sigma": float(sp.projectability().min())}


def _costs(c: CaseSettings, objs: CaseObjects) -> list[dict]:
    from ..control.costs import compare_costs
    from ..control.plant import Plant

    plant = Plant.from_transverse(objs.problem)
    rows = []
    for x0 in c.cost_states:
        cmp = compare_costs(plant, objs.riccati, x0, settings=c.ocp, feedback=objs.feedback,
                            feedback_horizon=c.sim_horizon)
        rows.append({"x0": list(x0), "inside_region": bool(objs.feedback.inside(np.asarray(x0, float))),
                     **{k: v for k, v in cmp.as_dict().items() if k not in ("z0", "x0")}})
    return rows


def _analyse(key: str, version: str) -> dict:
    from ..synthesis.continuation import continue_family, normal_multipliers
    from ..synthesis.feedback import hje_residual
    from ..synthesis.nhim import nhim_splitting

    c = _case(key)
    objs = build_case(key)
    ham, lam, fb = objs.hamiltonian, objs.lamination, objs.feedback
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
    grid = c.grid.points(T)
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
                       "region": lam.region().summary()["directions"],
                       "boundary_reason": lam.region().boundary_reason(), "refinements": lam.refinements,
                       "valid_fraction": float(lam.valid.mean()), "samples": int(lam.valid.sum()),
                       "epsilon": lam.epsilon, "xa_min": x[:, 1:].min(axis=0).tolist(),
                       "xa_max": x[:, 1:].max(axis=0).tolist(), "V_max": float(V.max()),
                       "seconds": objs.time_lamination},
        "hje_residual": {**hje, "grid_points": int(grid.shape[0]), "tol": fb.tol, "atol": fb.atol},
        "feedback": {"seconds_to_build": objs.time_feedback_build, "evaluation_ms": 1e3 * t_eval,
                     "region_radius_quantiles": dict(zip(("min", "q10", "median", "q90", "max"), np.quantile(
                         fb.delta * np.expm1(fb.w_limit), [0, 0.1, 0.5, 0.9, 1.0]).tolist()))},
        "costs": _costs(c, objs),
    }
    data = {"circles": circles,
            "growth": {k: {kk: np.asarray(vv).tolist() for kk, vv in v.growth.items()} for k, v in splits.items()},
            "samples": {"x": x, "p": p, "V": V}, "grid": grid, "grid_relative_residual": rel}
    return {"summary": summary, "data": data}


def analyse_case(key: str) -> CaseResult:
    """Run (or load from the disk cache) Sections 3-5 of the paper end to end for ``CASES[key]``.

    Parameters
    ----------
    key : str
        A key of :data:`CASES` (``"mass-spring"``, ``"satellite"``, ``"hopf3"``).

    Returns
    -------
    CaseResult
        The JSON-ready ``summary`` and the arrays of the figures.

    Raises
    ------
    KeyError
        For an unknown ``key``.
    """
    out = cached_call(_analyse, key, code_version(__name__))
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
    """Write ``<out_dir>/<case>.json`` (the summaries) for every case; cases run in parallel (joblib processes).

    Parameters
    ----------
    out_dir : path-like
        The folder (created if missing).
    keys : iterable of str, optional
        The cases (default every key of :data:`CASES`).
    n_jobs : int, optional
        Worker processes.
    progress : bool, optional
        Show a progress bar.

    Returns
    -------
    list of pathlib.Path
        The JSON files written, in the order of ``keys``.
    """
    from ..tools.parallel import parallel_map

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    keys = list(keys or CASES)
    version = code_version(__name__)
    summaries = parallel_map(_summary, [(k,) for k in keys], n_jobs=n_jobs, desc="Sections 3-5 per case",
                             progress=progress, in_process=lambda k: is_cached(_analyse, k, version))  # stored: here
    paths = []
    for key, summary in zip(keys, summaries):
        path = out_dir / f"{key}.json"
        path.write_text(json.dumps(_jsonable(summary), indent=1) + "\n")
        paths.append(path)
    return paths
