"""Cost-ratio maps ``J_opt / J_linear`` over a grid of initial states around each example's orbit (beyond the tables).

Each grid point solves the optimal control problem (Hermite-Simpson collocation, 250 knots, 10 s, PRE terminal cost,
started from the linear closed loop and from free motion) and simulates the linear PRE controller until its cost
has converged. Points run in parallel (:func:`orbitlib.tools.parallel.parallel_map`): local processes by default, or a
``dask.distributed`` cluster with ``backend="dask"`` / ``scheduler=ADDRESS`` / ``$ORBITLIB_DASK_SCHEDULER``. Whole
maps are cached on disk (:mod:`orbitlib.tools.cache`), so a book rebuild does not recompute them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..control.collocation import OCPSettings
from ..tools.cache import cached_call, code_version

__all__ = ["CostRatioMap", "cost_ratio_map", "default_grid"]


@dataclass(frozen=True)
class CostRatioMap:
    """``J_opt / J_linear`` over a grid of initial states (:func:`cost_ratio_map`); every array has the grid's shape.

    Attributes
    ----------
    example, setting : str
        The example (``"mass-spring"``, ``"satellite"``) and the setting (``"stated"``, ``"reproducing"``).
    a, b : numpy.ndarray
        The printed-state coordinates of the points (:func:`default_grid`).
    J_opt : numpy.ndarray
        The optimal cost (``NaN`` where no optimum converged).
    J_linear : numpy.ndarray
        The linear PRE feedback's cost (``inf`` where it did not converge).
    ratio : numpy.ndarray
        ``J_opt / J_linear``.
    """

    example: str
    setting: str
    a: np.ndarray = field(repr=False)
    b: np.ndarray = field(repr=False)
    J_opt: np.ndarray = field(repr=False)
    J_linear: np.ndarray = field(repr=False)
    ratio: np.ndarray = field(repr=False)


def default_grid(example: str) -> tuple[np.ndarray, np.ndarray]:
    """The grid of printed-state coordinates ``(a, b)`` of a map: ``z`` (mass-spring), ``(x1, x2)`` (satellite).

    Parameters
    ----------
    example : str
        ``"mass-spring"`` (12 radii from 0.3 to 10.5 times 20 angles) or ``"satellite"`` (12 x 13 points).

    Returns
    -------
    tuple of numpy.ndarray
        ``(A, B)``: the two coordinates of the points, each of the grid's shape.

    Raises
    ------
    ValueError
        For an unknown ``example``.
    """
    if example == "mass-spring":
        r = np.geomspace(0.3, 10.5, 12)
        th = np.linspace(-np.pi, np.pi, 20, endpoint=False)
        R, TH = np.meshgrid(r, th, indexing="ij")
        return R * np.cos(TH), R * np.sin(TH)
    if example == "satellite":
        return np.meshgrid(np.linspace(-0.4, 4.2, 12), np.linspace(-4.2, 4.2, 13), indexing="ij")
    raise ValueError(f"unknown example {example!r}")


#: The optimal control problem of every map point: Hermite-Simpson, 250 knots, 10 s, PRE terminal cost, started from
#: the linear closed loop and from free motion.
MAP_OCP = OCPSettings(scheme="hermite-simpson", knots=250, horizon=10.0, max_iter=100, screen_scheme=None,
                      guesses=("linear closed loop", "free motion"))


def _point(example: str, setting: str, a: float, b: float) -> tuple[float, float]:
    from ..control.costs import compare_costs
    from .tables import setup

    S = getattr(setup({"mass-spring": "t1", "satellite": "t2"}[example]), setting)
    s0 = np.array([a, b]) if example == "mass-spring" else S.plant.state_from_x([0.0, a, b])
    cmp = compare_costs(S.plant, S.riccati, s0, settings=MAP_OCP)
    return (np.nan if cmp.J_optimal is None else cmp.J_optimal), (np.inf if cmp.J_linear is None else cmp.J_linear)


def _map(example: str, setting: str, A: np.ndarray, B: np.ndarray, n_jobs: int, backend: str | None,
         scheduler: str | None, progress: bool, version: str) -> CostRatioMap:
    from ..tools.parallel import parallel_map

    pts = [(example, setting, float(a), float(b)) for a, b in zip(A.ravel(), B.ravel())]
    res = parallel_map(_point, pts, n_jobs=n_jobs, backend=backend, scheduler=scheduler, desc=f"cost map {example}",
                       progress=progress)
    J = np.array(res).reshape(*A.shape, 2)
    return CostRatioMap(example, setting, A, B, J[..., 0], J[..., 1], J[..., 0] / J[..., 1])


def cost_ratio_map(example: str, setting: str = "stated", grid=None, *, n_jobs: int = 2, backend: str | None = None,
                   scheduler: str | None = None, progress: bool = True) -> CostRatioMap:
    """``J_opt / J_linear`` over ``grid`` (default :func:`default_grid`); cached on disk.

    Parameters
    ----------
    example : str
        ``"mass-spring"`` or ``"satellite"``.
    setting : str, optional
        ``"stated"`` or ``"reproducing"`` (:func:`orbitlib.paper.tables.setup`).
    grid : tuple of numpy.ndarray, optional
        ``(A, B)``: the printed-state coordinates of the points.
    n_jobs : int, optional
        Worker processes.
    backend, scheduler : str, optional
        A process-based joblib backend or a dask scheduler (:func:`orbitlib.tools.parallel.parallel_map`); the
        result does not depend on them.
    progress : bool, optional
        Show a progress bar.

    Returns
    -------
    CostRatioMap
        ``a``, ``b``, ``J_opt`` (``NaN`` where no optimum converged), ``J_linear``, ``ratio``.
    """
    A, B = grid if grid is not None else default_grid(example)
    return cached_call(_map, example, setting, np.asarray(A), np.asarray(B), n_jobs, backend, scheduler, progress,
                       code_version(__name__), ignore=("n_jobs", "backend", "scheduler", "progress"))
