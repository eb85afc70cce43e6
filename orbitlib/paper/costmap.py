"""Cost-ratio maps ``J_opt / J_linear`` over a grid of initial states around each example's orbit (beyond the tables).

Each grid point solves the optimal control problem (Hermite-Simpson collocation, 250 knots, 10 s, PRE terminal cost,
started from the linear closed loop and from free motion) and simulates the linear PRE controller until its cost
has converged. Points run in parallel through joblib: local processes by default; pass ``backend='dask'`` (with
``dask.distributed``'s joblib integration registered) or ``'ray'`` to run the same sweep on a cluster. Whole
maps are cached on disk (:mod:`orbitlib.cache`), so a book rebuild does not recompute them.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ..tools.cache import code_version, memory

__all__ = ["cost_ratio_map", "default_grid"]


def default_grid(example: str) -> tuple[np.ndarray, np.ndarray]:
    """The grid of printed-state coordinates ``(a, b)`` of a map: ``z`` (mass-spring), ``(x1, x2)`` (satellite)."""
    if example == "mass-spring":
        r = np.geomspace(0.3, 10.5, 12)
        th = np.linspace(-np.pi, np.pi, 20, endpoint=False)
        R, TH = np.meshgrid(r, th, indexing="ij")
        return R * np.cos(TH), R * np.sin(TH)
    if example == "satellite":
        return np.meshgrid(np.linspace(-0.4, 4.2, 12), np.linspace(-4.2, 4.2, 13), indexing="ij")
    raise ValueError(f"unknown example {example!r}")


@lru_cache(maxsize=None)
def _ocp(example: str, setting: str):
    from ..control.collocation import DirectCollocation
    from .tables import setup

    S = setup({"mass-spring": "t1", "satellite": "t2"}[example])[setting]
    return S, DirectCollocation(S["plant"], scheme="hermite-simpson", knots=250, horizon=10.0, terminal=S["riccati"],
                                max_iter=100)


def _point(example: str, setting: str, a: float, b: float) -> tuple[float, float]:
    from ..control.collocation import initial_guesses
    from ..errors import IntegrationError, IpoptError
    from ..control.simulate import converged_linear_cost

    S, ocp = _ocp(example, setting)
    plant, ric = S["plant"], S["riccati"]
    s0 = np.array([a, b]) if example == "mass-spring" else plant.state_from_x([0.0, a, b])
    guesses = initial_guesses(ocp, s0, ric)
    best = np.inf
    for label in ("linear closed loop", "free motion"):
        if label in guesses:
            try:
                best = min(best, ocp.solve(s0, guesses[label], label=label).cost)
            except IpoptError:
                pass
    try:
        lin = converged_linear_cost(plant, ric, s0).cost
    except IntegrationError:
        lin = np.inf
    return (best if np.isfinite(best) else np.nan), lin


def _map(example: str, setting: str, A: np.ndarray, B: np.ndarray, n_jobs: int, backend: str | None,
         progress: bool, version: str) -> dict:
    from ..tools.parallel import parallel_map

    pts = [(example, setting, float(a), float(b)) for a, b in zip(A.ravel(), B.ravel())]
    res = parallel_map(_point, pts, n_jobs=n_jobs, backend=backend, desc=f"cost map {example}", progress=progress)
    J = np.array(res).reshape(*A.shape, 2)
    return {"a": A, "b": B, "J_opt": J[..., 0], "J_linear": J[..., 1], "ratio": J[..., 0] / J[..., 1],
            "example": example, "setting": setting}


def cost_ratio_map(example: str, setting: str = "stated", grid=None, *, n_jobs: int = 2, backend: str | None = None,
                   progress: bool = True) -> dict:
    """``J_opt / J_linear`` over ``grid`` (default :func:`default_grid`); cached on disk with the code version.

    ``backend`` is any process-based joblib backend (:func:`orbitlib.parallel.parallel_map`).
    """
    A, B = grid if grid is not None else default_grid(example)
    cached = memory().cache(_map, ignore=["n_jobs", "backend", "progress"])
    return cached(example, setting, np.asarray(A), np.asarray(B), n_jobs, backend, progress, code_version())
