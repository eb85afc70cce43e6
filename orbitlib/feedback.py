"""The nonlinear optimal feedback of Theorem 5.5, ``u(x) = ubar(x, xi(x))``, from the computed lamination L.

On ``L = {p = xi(x)}`` (Proposition 5.4) the costate is a function of the state; :class:`LaminationFeedback`
interpolates it from the samples of :class:`~orbitlib.lamination.Lamination` (periodic in ``x0``; the linear part
``(1/2 xa^T P' xa, P xa)`` is subtracted before interpolating, so the interpolant carries only the nonlinear
correction), and raises :class:`OutsideRegionError` outside the computed region. :func:`simulate_state_feedback`
runs any numpy feedback law in closed loop on the transverse system with the cost eq. (cost_new_coordinates).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy.integrate import solve_ivp
from scipy.interpolate import CloughTocher2DInterpolator, LinearNDInterpolator

from .errors import OrbitlibError
from .lamination import Lamination
from .simulate import ClosedLoopResult

__all__ = ["OutsideRegionError", "LaminationFeedback", "lamination_feedback", "simulate_state_feedback",
           "hje_residual"]


class OutsideRegionError(OrbitlibError, ValueError):
    """The state lies outside the region where the lamination L was computed (the feedback is not defined there)."""


def _squash(xa: np.ndarray, delta: float) -> np.ndarray:
    """Radial log transform of ``xa`` (equalises the geometric spread of the samples for the triangulation)."""
    r = np.linalg.norm(xa, axis=-1, keepdims=True)
    return xa / np.maximum(r, 1e-300) * np.log1p(r / delta)


@dataclass
class LaminationFeedback:
    """``u(x) = -1/2 R^{-1} G(x)^T xi(x)`` with ``xi`` interpolated on the lamination (Theorem 5.5).

    The costate correction is resampled on a structured grid ``(x0, direction, w)`` with ``xa = d r(w)``,
    ``r = delta (e^w - 1)`` (dense near the orbit), where evaluation is fast; the grid points whose HJE residual
    exceeds ``tol`` (relative) cut each ray ``(x0, d)``, and the region of the feedback is the star-shaped set inside
    those cuts. Outside it :class:`OutsideRegionError` is raised.
    """

    lamination: Lamination = field(repr=False)
    riccati: object = field(repr=False)
    delta: float
    x0_grid: np.ndarray = field(repr=False)
    dirs: np.ndarray = field(repr=False)
    w_grid: np.ndarray = field(repr=False)
    splines: list = field(repr=False)
    w_limit: np.ndarray = field(repr=False)
    samples: int
    tol: float

    def _linear_costate(self, x: np.ndarray) -> np.ndarray:
        x = np.atleast_2d(x)
        P = self.riccati(x[:, 0])
        dP = self.riccati.derivative(x[:, 0])
        xa = x[:, 1:]
        pa = np.einsum("nij,nj->ni", P, xa)
        p0 = 0.5 * np.einsum("ni,nij,nj->n", xa, dP, xa)
        return np.column_stack([p0, pa])

    def _locate(self, x: np.ndarray):
        T = self.lamination.period
        x0 = np.mod(x[0], T)
        xa = x[1:]
        r = float(np.linalg.norm(xa))
        w = np.log1p(r / self.delta)
        if r == 0:
            return x0, 0, 0.0, 0.0
        if self.dirs.shape[1] == 1:
            j, frac = (0 if xa[0] >= 0 else 1), 0.0
        else:
            ang = np.arctan2(xa[1], xa[0]) % (2 * np.pi)
            pos = ang / (2 * np.pi / len(self.dirs))
            j, frac = int(np.floor(pos)) % len(self.dirs), pos - np.floor(pos)
        return x0, j, frac, w

    def inside(self, x) -> bool:
        """Whether ``x`` lies in the certified region of the feedback."""
        x = np.asarray(x, dtype=float)
        x0, j, frac, w = self._locate(x)
        h = self.x0_grid[1] - self.x0_grid[0]
        i = int(np.floor(x0 / h)) % (len(self.x0_grid) - 1)
        js = [j] if self.dirs.shape[1] == 1 else [j, (j + 1) % len(self.dirs)]
        lim = min(self.w_limit[ii % (len(self.x0_grid) - 1), jj] for ii in (i, i + 1) for jj in js)
        return w <= lim

    def costate(self, x) -> np.ndarray:
        """``xi(x)`` (``p`` on L above ``x``); raises :class:`OutsideRegionError` outside the certified region."""
        x = np.asarray(x, dtype=float).reshape(-1)
        if not self.inside(x):
            raise OutsideRegionError(f"state {np.array2string(x, precision=4)} lies outside the region where the "
                                     "lamination L was computed and the HJE residual certified; extend it (s_max, "
                                     "bounds) or use the linear feedback")
        x0, j, frac, w = self._locate(x)
        if self.dirs.shape[1] == 1:
            corr = np.array([sp.ev(x0, w) for sp in self.splines[j]])
        else:
            corr = self.splines(np.array([[x0, (j + frac) * 2 * np.pi / len(self.dirs), w]]))[0]
        return self._linear_costate(x)[0] + corr

    def __call__(self, x) -> np.ndarray:
        """``u(x) = ubar(x, xi(x))``."""
        x = np.asarray(x, dtype=float).reshape(-1)
        p = self.costate(x)
        return np.array(self.lamination.hamiltonian.ubar_fn(np.r_[x, p]), dtype=float).reshape(-1)

    def hje_residual(self, x) -> np.ndarray:
        """``H(x, xi(x))`` at states ``x`` (rows): zero where ``V`` solves the HJE (eq. HJE_newCordinate)."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        p = np.vstack([self.costate(v) for v in x])
        ham = self.lamination.hamiltonian
        return np.array(ham.H_fn.map(x.shape[0])(np.hstack([x, p]).T), dtype=float).ravel()


def _relative_residual(ham, q: np.ndarray) -> np.ndarray:
    """``|H| / (|p0| + |p_a^T F_a| + |1/2 xa^T Q xa| + u^T R u)`` for rows ``q = (x, p)`` (scale of the HJE's terms)."""
    import casadi as ca

    n = ham.n
    qs = ca.SX.sym("q", 2 * n)
    x, p = qs[:n], qs[n:]
    problem = ham.problem
    F = problem.system.drift_fn(x)
    u = ham.ubar_fn(qs)
    scale = ca.fabs(p[0]) + ca.fabs(ca.dot(p[1:], F[1:])) + ca.fabs(p[0] * (F[0] - 1)) \
        + 0.5 * ca.mtimes([x[1:].T, problem.Q_expr(x[0]), x[1:]]) + ca.mtimes([u.T, ca.DM(problem.R), u])
    fn = ca.Function("rel", [qs], [ca.fabs(ham.H_fn(qs)) / (scale + 1e-300)])
    return np.array(fn.map(q.shape[0])(q.T), dtype=float).ravel()


def lamination_feedback(lam: Lamination, riccati, *, delta: float = 1e-3, phases: int | None = None,
                        radii: int | None = None, angles: int = 16, tol: float = 1e-3) -> LaminationFeedback:
    """Build the interpolated feedback from the valid samples of ``lam`` and certify its region by the HJE residual."""
    from scipy.interpolate import RectBivariateSpline, RegularGridInterpolator

    x, p, _ = lam.samples()
    n, T = lam.n, lam.period
    k = n - 1
    phases = phases or (129 if k == 1 else 33)
    radii = radii or (240 if k == 1 else 100)

    def linear(xx):
        P, dP = riccati(xx[:, 0]), riccati.derivative(xx[:, 0])
        xa = xx[:, 1:]
        return np.column_stack([0.5 * np.einsum("ni,nij,nj->n", xa, dP, xa), np.einsum("nij,nj->ni", P, xa)])

    corr = p - linear(x)
    coords = np.column_stack([np.mod(x[:, 0], T), _squash(x[:, 1:], delta)])
    pts = np.vstack([coords + np.r_[sh * T, np.zeros(k)] for sh in (-1, 0, 1)])
    vals = np.vstack([corr] * 3)
    keep = (pts[:, 0] > -0.1 * T) & (pts[:, 0] < 1.1 * T)
    scattered = (CloughTocher2DInterpolator if n == 2 else LinearNDInterpolator)(pts[keep], vals[keep])
    r_max = float(np.max(np.linalg.norm(x[:, 1:], axis=1)))
    x0_grid = np.linspace(0.0, T, phases)
    w_grid = np.linspace(0.0, np.log1p(r_max / delta), radii)
    dirs = np.array([[1.0], [-1.0]]) if k == 1 else np.stack(
        [np.cos(np.linspace(0, 2 * np.pi, angles, endpoint=False)), np.sin(np.linspace(0, 2 * np.pi, angles,
                                                                                        endpoint=False))], 1)
    X0, J, W = np.meshgrid(x0_grid, np.arange(len(dirs)), w_grid, indexing="ij")
    R = delta * np.expm1(W)
    XA = dirs[J] * R[..., None]
    Xg = np.concatenate([X0[..., None], XA], axis=-1).reshape(-1, n)
    Cg = scattered(np.column_stack([Xg[:, 0], _squash(Xg[:, 1:], delta)]))
    # inside the innermost samples (the O(eps) start of the fibres) the linear costate is exact to O(r^2)
    near = R.reshape(-1) <= 10 * lam.epsilon
    Cg[near] = 0.0
    finite = np.all(np.isfinite(Cg), axis=1)
    Pg = linear(Xg) + np.nan_to_num(Cg)
    rel = np.full(Xg.shape[0], np.inf)
    rel[finite] = _relative_residual(lam.hamiltonian, np.hstack([Xg[finite], Pg[finite]]))
    ok = ((finite & (rel <= tol)) | near).reshape(X0.shape)
    # the certified region along every ray (x0, d): up to the first failing grid point
    first_bad = np.where(~ok, np.arange(len(w_grid))[None, None, :], len(w_grid)).min(axis=2)
    w_limit = w_grid[np.maximum(first_bad - 1, 0)]
    C = np.nan_to_num(Cg).reshape(*X0.shape, n)
    if k == 1:
        splines = [[RectBivariateSpline(x0_grid, w_grid, C[:, j, :, c], kx=3, ky=3) for c in range(n)]
                   for j in range(2)]
    else:
        ang = np.linspace(0, 2 * np.pi, angles + 1)
        Cw = np.concatenate([C, C[:, :1]], axis=1)
        splines = RegularGridInterpolator((x0_grid, ang, w_grid), Cw, method="linear", bounds_error=False,
                                          fill_value=None)
    return LaminationFeedback(lam, riccati, delta, x0_grid, dirs, w_grid, splines, w_limit, int(x.shape[0]), tol)


def simulate_state_feedback(problem, feedback: Callable, x_init, horizon: float, *, samples: int = 1001,
                            rtol: float = 1e-8) -> ClosedLoopResult:
    """``x' = F(x) + G(x) u(x)`` on the transverse system of ``problem`` with a numpy feedback ``u(x)``, and its cost."""
    sys = problem.system
    n = problem.n

    def rhs(t, y):
        x = y[:n]
        u = feedback(x)
        return np.r_[sys.rhs(x, u), problem.stage_cost(x, u)]

    t_eval = np.linspace(0.0, horizon, samples)
    t0 = time.perf_counter()
    sol = solve_ivp(rhs, [0.0, horizon], np.r_[np.asarray(x_init, float), 0.0], t_eval=t_eval, rtol=rtol,
                    atol=rtol * 1e-3, method="DOP853")
    if not sol.success:
        raise OrbitlibError(f"closed-loop simulation failed: {sol.message}")
    x = sol.y[:n].T
    u = np.array([feedback(v) for v in x])
    res = ClosedLoopResult(sol.t, x, x, u, sol.y[n], float(horizon), None)
    object.__setattr__(res, "wall_time", time.perf_counter() - t0)
    return res


def hje_residual(fb: LaminationFeedback, x_grid: np.ndarray) -> dict:
    """HJE residual ``H(x, xi(x))`` on the grid points inside the certified region: max and RMS, absolute and
    relative to the size of the HJE's terms, and the fraction of the grid inside the region."""
    pts = np.atleast_2d(x_grid)
    inside = np.array([fb.inside(x) for x in pts])
    if not inside.any():
        return {"max": np.nan, "rms": np.nan, "max_relative": np.nan, "points": 0, "coverage": 0.0}
    X = pts[inside]
    P = np.vstack([fb.costate(x) for x in X])
    ham = fb.lamination.hamiltonian
    H = np.array(ham.H_fn.map(X.shape[0])(np.hstack([X, P]).T), dtype=float).ravel()
    rel = _relative_residual(ham, np.hstack([X, P]))
    off = np.linalg.norm(X[:, 1:], axis=1) > 10 * fb.lamination.epsilon  # on the orbit itself H = 0 = its scale
    return {"max": float(np.max(np.abs(H))), "rms": float(np.sqrt(np.mean(H**2))),
            "max_relative": float(rel[off].max()) if off.any() else 0.0, "points": int(X.shape[0]),
            "coverage": float(inside.mean())}
