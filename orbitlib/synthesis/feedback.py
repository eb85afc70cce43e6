"""The nonlinear optimal feedback of Theorem 3, ``u(x) = ubar(x, xi(x))``, from the computed lamination L.

On ``L = {p = xi(x)}`` (Proposition 3) the costate is a function of the state; :class:`LaminationFeedback`
interpolates it from the samples of :class:`~orbitlib.synthesis.lamination.Lamination` (periodic in ``x0``; the linear part
``(1/2 xa^T P' xa, P xa)`` is subtracted before interpolating, so the interpolant carries only the nonlinear
correction), and raises :class:`~orbitlib.errors.OutsideRegionError` outside the computed region. The closed loop of any such feedback
is simulated by :func:`orbitlib.control.simulate.simulate_state_feedback`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import partial

import numpy as np

from ..errors import OutsideRegionError
from .lamination import Lamination

__all__ = ["LaminationFeedback", "lamination_feedback", "hje_residual"]


def _squash(xa: np.ndarray, delta: float) -> np.ndarray:
    """Radial log transform of ``xa`` (equalises the geometric spread of the samples for the triangulation)."""
    r = np.linalg.norm(xa, axis=-1, keepdims=True)
    return xa / np.maximum(r, 1e-300) * np.log1p(r / delta)


def _linear_costate_at(riccati, x: np.ndarray) -> np.ndarray:
    """:func:`_linear_costate` at one state ``x`` (shape ``(n,)``), from one evaluation of ``P`` and ``P'``."""
    P, dP = riccati.interpolant.value_and_derivative(float(x[0]))
    xa = x[1:]
    return np.r_[0.5 * xa @ dP @ xa, P @ xa]


def _linear_costate(riccati, x) -> np.ndarray:
    """The costate of the linear part ``V = 1/2 xa^T P(x0) xa``: ``(p0, pa) = (1/2 xa^T P'(x0) xa, P(x0) xa)`` (rows)."""
    x = np.atleast_2d(x)
    P, dP = riccati(x[:, 0]), riccati.derivative(x[:, 0])
    xa = x[:, 1:]
    return np.column_stack([0.5 * np.einsum("ni,nij,nj->n", xa, dP, xa), np.einsum("nij,nj->ni", P, xa)])


def _cubic_weights(t: float) -> np.ndarray:
    """Lagrange weights of the nodes ``-1, 0, 1, 2`` at ``t`` (cubic interpolation, exact for cubics)."""
    return np.array([-t * (t - 1) * (t - 2) / 6, (t + 1) * (t - 1) * (t - 2) / 2, -(t + 1) * t * (t - 2) / 2,
                     (t + 1) * t * (t - 1) / 6])


@dataclass(frozen=True)
class _PeriodicCubicGrid:
    """Tensor-product cubic interpolation of ``values[i, j, k, :]`` on ``x0_i = i T / N0`` (periodic), the angle
    ``alpha_j = 2 pi j / Na`` (periodic) and ``w_k`` (uniform): fourth-order accurate, 64 nodes per evaluation."""

    values: np.ndarray
    period: float
    w_grid: np.ndarray

    def __call__(self, x0: float, alpha: float, w: float) -> np.ndarray:
        N0, Na, Nw, _ = self.values.shape
        offs = np.arange(-1, 3)
        s0 = np.mod(x0, self.period) / self.period * N0
        i0 = int(np.floor(s0))
        sa = np.mod(alpha, 2 * np.pi) / (2 * np.pi) * Na
        ia = int(np.floor(sa))
        sw = (w - self.w_grid[0]) / (self.w_grid[1] - self.w_grid[0])
        iw = int(np.clip(np.floor(sw), 1, Nw - 3))
        sub = self.values[np.ix_((i0 + offs) % N0, (ia + offs) % Na, iw + offs)]
        return np.einsum("i,j,k,ijkn->n", _cubic_weights(s0 - i0), _cubic_weights(sa - ia), _cubic_weights(sw - iw),
                         sub)


@dataclass
class LaminationFeedback:
    """``u(x) = -1/2 R^{-1} G(x)^T xi(x)`` with ``xi`` interpolated on the lamination (Theorem 3).

    The costate correction is resampled on a structured grid ``(x0, direction, w)`` with ``xa = d r(w)``,
    ``r = delta (e^w - 1)`` (dense near the orbit), where evaluation is fast; the grid points whose HJE residual
    exceeds ``atol + tol * scale`` (``scale`` the size of the HJE's terms, see ``_relative_residual``) cut each
    ray ``(x0, d)``, and the region of the feedback is the star-shaped set inside
    those cuts. Outside it :class:`~orbitlib.errors.OutsideRegionError` is raised.

    Attributes
    ----------
    lamination : Lamination
        The sampled lamination ``L``.
    riccati : PeriodicRiccatiSolution
        The periodic Riccati solution of the linear part ``p = P(x0) xa``.
    delta : float
        Scale of the radial grid ``r = delta (e^w - 1)``.
    x0_grid, dirs, w_grid : numpy.ndarray
        The grid's phases, directions in the ``xa``-space and radial coordinates.
    splines : list
        Interpolants of the costate correction on the grid.
    w_limit : numpy.ndarray
        ``(phases, directions)``: the certified extent of each ray in ``w``.
    samples : int
        Number of valid lamination samples the feedback was built from.
    tol, atol : float
        Relative and absolute HJE-residual tolerances of the certified region.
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
    atol: float = 0.0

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
        """Whether ``x`` lies in the certified region of the feedback.

        Parameters
        ----------
        x : array_like
            Transverse state ``(x0, xa)``, shape ``(n,)``.

        Returns
        -------
        bool
            True inside the region.
        """
        x = np.asarray(x, dtype=float)
        return self._inside_at(*self._locate(x))

    def reach(self, x) -> float:
        """How far the region extends along the ray of ``x``: the largest ``|xa|`` at its phase and direction.

        Parameters
        ----------
        x : array_like
            Transverse state ``(x0, xa)``, shape ``(n,)``; only its phase and the direction of ``xa`` matter.

        Returns
        -------
        float
            ``|xa|`` of the region's boundary on that ray (``x`` is inside iff ``|xa|`` is at most this).
        """
        x0, j, frac, _ = self._locate(np.asarray(x, dtype=float))
        return float(self.delta * np.expm1(self._w_limit_at(x0, j)))

    def _w_limit_at(self, x0: float, j: int) -> float:
        """The region's extent in ``w`` at phase ``x0`` between direction ``j`` and the next (the smallest of the four
        surrounding grid rays)."""
        h = self.x0_grid[1] - self.x0_grid[0]
        i = int(np.floor(x0 / h)) % (len(self.x0_grid) - 1)
        js = [j] if self.dirs.shape[1] == 1 else [j, (j + 1) % len(self.dirs)]
        return min(self.w_limit[ii % (len(self.x0_grid) - 1), jj] for ii in (i, i + 1) for jj in js)

    def _inside_at(self, x0: float, j: int, frac: float, w: float) -> bool:
        """:meth:`inside` at a state already located (:meth:`_locate`)."""
        return w <= self._w_limit_at(x0, j)

    def costate(self, x) -> np.ndarray:
        """``xi(x)`` (``p`` on L above ``x``).

        Parameters
        ----------
        x : array_like
            Transverse state ``(x0, xa)``, shape ``(n,)``.

        Returns
        -------
        numpy.ndarray
            The costate, shape ``(n,)``.

        Raises
        ------
        OutsideRegionError
            ``x`` is outside the certified region.
        """
        x = np.asarray(x, dtype=float).reshape(-1)
        x0, j, frac, w = self._locate(x)
        if not self._inside_at(x0, j, frac, w):
            raise OutsideRegionError(f"state {np.array2string(x, precision=4)} lies outside the region where the "
                                     "lamination L was computed and its HJE residual passed the check; extend it (s_max, "
                                     "bounds) or use the linear feedback")
        if self.dirs.shape[1] == 1:
            corr = np.array([sp.ev(x0, w) for sp in self.splines[j]])
        else:
            corr = self.splines(x0, (j + frac) * 2 * np.pi / len(self.dirs), w)
        return _linear_costate_at(self.riccati, x) + corr

    def __call__(self, x) -> np.ndarray:
        """``u(x) = ubar(x, xi(x))``."""
        x = np.asarray(x, dtype=float).reshape(-1)
        p = self.costate(x)
        return np.array(self.lamination.hamiltonian.ubar_fn(np.r_[x, p]), dtype=float).reshape(-1)

    def hje_residual(self, x) -> np.ndarray:
        """``H(x, xi(x))`` at states ``x`` (rows): zero where ``V`` solves the HJE (eq. (6) [HJE_newCordinate]).

        Parameters
        ----------
        x : array_like
            Transverse states, shape ``(N, n)`` or ``(n,)``.

        Returns
        -------
        numpy.ndarray
            One residual per state, shape ``(N,)``.

        Raises
        ------
        OutsideRegionError
            A state is outside the certified region.
        """
        x = np.atleast_2d(np.asarray(x, dtype=float))
        p = np.vstack([self.costate(v) for v in x])
        ham = self.lamination.hamiltonian
        return np.array(ham.H_fn.map(x.shape[0])(np.hstack([x, p]).T), dtype=float).ravel()


def _hje_scale(ham):
    """CasADi ``q -> (|H|, scale)`` with ``scale = |p0| + |p_a^T F_a| + |p0 (F_0 - 1)| + 1/2 xa^T Q xa + u^T R u``, the
    size of the terms of the HJE (eq. (6) [HJE_newCordinate]) that must cancel."""
    import casadi as ca

    n = ham.n
    qs = ca.SX.sym("q", 2 * n)
    x, p = qs[:n], qs[n:]
    problem = ham.problem
    F = problem.system.drift_fn(x)
    u = ham.ubar_fn(qs)
    scale = ca.fabs(p[0]) + ca.fabs(ca.dot(p[1:], F[1:])) + ca.fabs(p[0] * (F[0] - 1)) \
        + 0.5 * ca.mtimes([x[1:].T, problem.Q_expr(x[0]), x[1:]]) + ca.mtimes([u.T, ca.DM(problem.R), u])
    return ca.Function("hje_scale", [qs], [ca.fabs(ham.H_fn(qs)), scale])


def _hje_terms(ham, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(|H|, scale)`` at the rows ``q = (x, p)`` (:func:`_hje_scale`), in one evaluation."""
    H, scale = (np.array(v, dtype=float).ravel() for v in _hje_scale(ham).map(q.shape[0])(q.T))
    return H, scale


def _relative_residual(ham, q: np.ndarray) -> np.ndarray:
    """``|H| / scale`` for rows ``q = (x, p)``."""
    H, scale = _hje_terms(ham, q)
    return H / (scale + 1e-300)


def _residual_excess(ham, q: np.ndarray, tol: float, atol: float) -> np.ndarray:
    """``|H| / (atol + tol * scale)``: at most 1 where the HJE residual is within tolerance."""
    H, scale = _hje_terms(ham, q)
    return H / (atol + tol * scale + 1e-300)


def _slices_at_phases(lam: Lamination, x0_grid: np.ndarray):
    """The lamination's samples re-cut at fixed ``x0``: for every trajectory index ``(direction j, sample k)`` the
    ring over base phases ``theta`` is interpolated (cubic, in ``x0``, periodic with the shift ``x0 -> x0 + T``) at
    each ``x0*`` of ``x0_grid``. Returns ``q`` of shape ``(len(x0_grid), N_dir, N_s, 2n)`` (``NaN`` where the ring has
    a gap around ``x0*``)."""
    from scipy.interpolate import CubicHermiteSpline, CubicSpline

    T = lam.period
    q = np.where(lam.valid[..., None], lam.q, np.nan)
    dq = lam.dq_dtheta
    Nth, Nd, Ns, d = q.shape
    out = np.full((len(x0_grid), Nd, Ns, d), np.nan)
    for j in range(Nd):
        for k in range(Ns):
            ring = q[:, j, k]
            ok = np.all(np.isfinite(ring), axis=1)
            if ok.sum() < 8:
                continue
            idx = np.flatnonzero(ok)
            x0 = ring[idx, 0]
            vals = ring[idx].copy()
            vals[:, 0] = 0.0
            order = np.argsort(x0)
            x0, vals, idx = x0[order], vals[order], idx[order]
            ext_x0 = np.r_[x0[-3:] - T * np.ceil((x0[-1] - x0[0]) / T), x0, x0[:3] + T * np.ceil((x0[-1] - x0[0]) / T)]
            if np.any(np.diff(ext_x0) <= 0):
                continue  # not a graph over x0 (projectability lost along theta)
            ext_vals = np.vstack([vals[-3:], vals, vals[:3]])
            ext_idx = np.r_[idx[-3:], idx, idx[:3]]
            if dq is not None and np.all(np.isfinite(dq[ext_idx, j, k])):
                # exact slopes along the ring: dq/dx0 = (dq/dtheta) / (dx0/dtheta); Hermite cubic, O(h^4)
                slope = dq[ext_idx, j, k] / dq[ext_idx, j, k, :1]
                slope[:, 0] = 0.0
                spline = CubicHermiteSpline(ext_x0, ext_vals, slope, axis=0)
            else:
                spline = CubicSpline(ext_x0, ext_vals, axis=0)
            targets = x0[0] + np.mod(x0_grid - x0[0], T)
            pos = np.searchsorted(ext_x0, targets)
            gap = (np.mod(ext_idx[pos] - ext_idx[pos - 1], Nth) != 1)  # a missing base phase between the neighbours
            res = spline(targets)
            res[:, 0] = x0_grid
            res[gap] = np.nan
            out[:, j, k] = res
    return out


def _invert_slice(sl: np.ndarray, s_grid: np.ndarray, corr: np.ndarray, targets: np.ndarray, delta: float):
    """On one slice ``x0 = const`` of L (``sl``: ``(N_dir, N_s, 2n)`` on the parameter grid ``(phi_j, s_k)``), find
    the parameters of each target ``xa`` by Newton's method on bicubic splines of ``xa(phi, s)`` (periodic in ``phi``)
    and return the splined costate correction there (``NaN`` where Newton fails or lands beyond the valid samples)."""
    from scipy.interpolate import RectBivariateSpline
    from scipy.spatial import cKDTree

    Nd, Ns, _ = sl.shape
    n = corr.shape[-1]
    finite = np.all(np.isfinite(sl), axis=-1)
    kmax = np.array([np.argmin(np.r_[f, False]) - 1 for f in finite])  # last index of the contiguous valid run
    if np.any(kmax < 3):
        return np.full((targets.shape[0], n), np.nan)
    X = sl[..., 1:n].copy()
    C = corr.copy()
    for j in range(Nd):  # constant continuation past the valid run (flagged below, keeps the splines finite)
        X[j, kmax[j] + 1:], C[j, kmax[j] + 1:] = X[j, kmax[j]], C[j, kmax[j]]
    dphi = 2 * np.pi / Nd
    wrap = 3
    phi = dphi * np.arange(-wrap, Nd + wrap)
    ext = lambda a: np.concatenate([a[-wrap:], a, a[:wrap]], axis=0)  # noqa: E731
    Xs = [RectBivariateSpline(phi, s_grid, ext(X[..., c]), kx=3, ky=3, s=0) for c in range(n - 1)]
    Cs = [RectBivariateSpline(phi, s_grid, ext(C[..., c]), kx=3, ky=3, s=0) for c in range(n)]
    # initial guess: the nearest valid sample (log-squashed coordinates)
    J_idx, K_idx = np.nonzero(np.arange(Ns)[None, :] <= kmax[:, None])
    tree = cKDTree(_squash(X[J_idx, K_idx], delta))
    _, nearest = tree.query(_squash(targets, delta))
    ph, ss = J_idx[nearest] * dphi, s_grid[K_idx[nearest]].astype(float)
    ds_max = 4 * (s_grid[1] - s_grid[0])
    scale = np.linalg.norm(targets, axis=1) + 1e-300
    active = np.ones(targets.shape[0], bool)  # a point leaves once its Newton step is below 1e-14 of the grid step
    for _ in range(40):
        if not active.any():
            break
        pa, sa = ph[active], ss[active]
        r = np.stack([sp.ev(pa, sa) for sp in Xs], axis=1) - targets[active]
        a, b = Xs[0].ev(pa, sa, dx=1), Xs[0].ev(pa, sa, dy=1)
        c, d = Xs[1].ev(pa, sa, dx=1), Xs[1].ev(pa, sa, dy=1)
        det = a * d - b * c
        det = np.where(np.abs(det) > 1e-300, det, 1e-300)
        dph = -(d * r[:, 0] - b * r[:, 1]) / det
        dss = -(-c * r[:, 0] + a * r[:, 1]) / det
        dph, dss = np.clip(dph, -dphi, dphi), np.clip(dss, -ds_max, ds_max)
        ph[active], ss[active] = np.mod(pa + dph, 2 * np.pi), np.clip(sa + dss, s_grid[0], s_grid[-1])
        active[active] = (np.abs(dph) > 1e-14 * dphi) | (np.abs(dss) > 1e-14 * ds_max)
    r = np.stack([sp.ev(ph, ss) for sp in Xs], axis=1) - targets
    ok = np.linalg.norm(r, axis=1) <= 1e-8 * np.maximum(scale, 1e-3)
    jl = np.floor(ph / dphi).astype(int) % Nd
    s_lim = s_grid[np.minimum(kmax[jl], kmax[(jl + 1) % Nd])]
    ok &= ss <= s_lim
    out = np.stack([sp.ev(ph, ss) for sp in Cs], axis=1)
    out[~ok] = np.nan
    return out


def _resample_slices(lam: Lamination, x0_grid, dirs, w_grid, delta, linear) -> np.ndarray:
    """Costate correction on the structured grid ``(x0, direction, w)`` for ``n = 3``: the samples re-cut at each
    ``x0`` (:func:`_slices_at_phases`) form a structured ``(phi, s)`` grid of the ``xa``-plane, inverted there by
    Newton's method on bicubic splines (:func:`_invert_slice`)."""
    n = lam.n
    sl = _slices_at_phases(lam, x0_grid)
    R = delta * np.expm1(w_grid)
    XA = (dirs[:, None, :] * R[None, :, None]).reshape(-1, n - 1)
    C = np.full((len(x0_grid), len(dirs), len(w_grid), n), np.nan)
    for i in range(len(x0_grid)):
        pts = sl[i]
        corr = np.full(pts.shape[:2] + (n,), np.nan)
        fin = np.all(np.isfinite(pts), axis=-1)
        corr[fin] = pts[fin][:, n:] - linear(pts[fin][:, :n])
        C[i] = _invert_slice(pts, lam.s, corr, XA, delta).reshape(len(dirs), len(w_grid), n)
    return C


def _resample_curves(lam: Lamination, x0_grid, dirs, w_grid, delta, linear) -> np.ndarray:
    """Costate correction on the structured grid ``(x0, direction, w)`` for ``n = 2``: at each ``x0`` the re-cut
    samples (:func:`_slices_at_phases`) form one curve ``s -> (xa, p)`` per direction; along its part where ``|xa|``
    grows strictly (the sheet is a graph over ``xa`` there), the correction is a cubic spline in ``|xa|``."""
    from scipy.interpolate import CubicSpline

    n = lam.n
    sl = _slices_at_phases(lam, x0_grid)
    R = delta * np.expm1(w_grid)
    C = np.full((len(x0_grid), len(dirs), len(w_grid), n), np.nan)
    for i in range(len(x0_grid)):
        for j, d in enumerate(dirs):
            curve = sl[i, j]
            fin = np.all(np.isfinite(curve), axis=1)
            end = int(np.argmin(np.r_[fin, False]))  # the contiguous valid run from the start
            r = curve[:end, 1] * d[0]
            grow = int(np.argmin(np.r_[np.diff(r) > 0, False])) + 1 if end > 1 else end
            if grow < 4:
                continue
            corr = curve[:grow, n:] - linear(curve[:grow, :n])
            inside = (R >= r[0]) & (R <= r[grow - 1])
            C[i, j, inside] = CubicSpline(r[:grow], corr, axis=0)(R[inside])
    return C


def lamination_feedback(lam: Lamination, riccati, *, delta: float = 1e-3, phases: int | None = None,
                        radii: int | None = None, angles: int = 32, tol: float = 1e-2,
                        atol: float = 1e-6) -> LaminationFeedback:
    """Build the interpolated feedback from the valid samples of ``lam`` and certify its region by the HJE residual.

    Parameters
    ----------
    lam : Lamination
        The sampled lamination ``L`` (``n = 2`` or ``n = 3``).
    riccati : PeriodicRiccatiSolution
        The periodic Riccati solution of the linear part.
    delta : float, optional
        Scale of the radial grid ``r = delta (e^w - 1)``.
    phases : int or None, optional
        Grid phases (None: 129 for ``n = 2``, 33 for ``n = 3``).
    radii : int or None, optional
        Radial grid points (None: 240 for ``n = 2``, 100 for ``n = 3``).
    angles : int, optional
        Directions in the ``xa``-plane for ``n = 3``.
    tol : float, optional
        Relative HJE-residual tolerance of the certified region.
    atol : float, optional
        Absolute HJE-residual tolerance.

    Returns
    -------
    LaminationFeedback
        The feedback with its certified region.

    Raises
    ------
    NotImplementedError
        ``n > 3``.
    """
    from scipy.interpolate import RectBivariateSpline

    x, p, _ = lam.samples()
    n, T = lam.n, lam.period
    k = n - 1
    phases = phases or (129 if k == 1 else 33)
    radii = radii or (240 if k == 1 else 100)

    linear = partial(_linear_costate, riccati)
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
    if k == 1:
        Cg = _resample_curves(lam, x0_grid, dirs, w_grid, delta, linear).reshape(-1, n)
    elif k == 2:
        Cg = _resample_slices(lam, x0_grid, dirs, w_grid, delta, linear).reshape(-1, n)
    else:
        raise NotImplementedError("the interpolated feedback is implemented for n = 2 and n = 3")
    # inside the innermost samples (the O(eps) start of the fibres) the linear costate is exact to O(r^2)
    near = R.reshape(-1) <= 10 * lam.epsilon
    Cg[near] = 0.0
    finite = np.all(np.isfinite(Cg), axis=1)
    Pg = linear(Xg) + np.nan_to_num(Cg)
    excess = np.full(Xg.shape[0], np.inf)
    excess[finite] = _residual_excess(lam.hamiltonian, np.hstack([Xg[finite], Pg[finite]]), tol, atol)
    ok = ((finite & (excess <= 1.0)) | near).reshape(X0.shape)
    # the certified region along every ray (x0, d): up to the first failing grid point
    first_bad = np.where(~ok, np.arange(len(w_grid))[None, None, :], len(w_grid)).min(axis=2)
    w_limit = w_grid[np.maximum(first_bad - 1, 0)]
    C = Cg.reshape(*X0.shape, n)
    # outside the samples continue each ray's correction by its last finite value (smoother than zeros)
    fin3 = np.all(np.isfinite(C), axis=-1)
    last = np.maximum.accumulate(np.where(fin3, np.arange(len(w_grid))[None, None, :], 0), axis=2)
    C = np.nan_to_num(np.take_along_axis(C, last[..., None], axis=2))
    if k == 1:
        splines = [[RectBivariateSpline(x0_grid, w_grid, C[:, j, :, c], kx=3, ky=3) for c in range(n)]
                   for j in range(2)]
    else:
        splines = _PeriodicCubicGrid(C[:-1], T, w_grid)  # x0_grid's last node repeats the first
    return LaminationFeedback(lam, riccati, delta, x0_grid, dirs, w_grid, splines, w_limit, int(x.shape[0]), tol, atol)


def hje_residual(fb: LaminationFeedback, x_grid: np.ndarray, *, per_point: bool = False) -> dict:
    """HJE residual ``H(x, xi(x))`` (eq. (6) [HJE_newCordinate]) on the grid points inside the certified region.

    Reports the max and RMS, absolute and relative to the size of the HJE's terms, ``max_excess = max |H| / (atol +
    tol * scale)`` (at most 1 on the certified grid, near 1 between its nodes), and the fraction of the grid inside the
    region.

    Parameters
    ----------
    fb : LaminationFeedback
        The feedback.
    x_grid : numpy.ndarray
        Transverse states, shape ``(N, n)``.
    per_point : bool, optional
        Also return ``relative_per_point``: ``|H| / scale`` at every grid point (``NaN`` outside the region).

    Returns
    -------
    dict
        ``max``, ``rms``, ``max_relative``, ``max_excess``, ``points``, ``coverage`` (and ``relative_per_point``).
    """
    pts = np.atleast_2d(x_grid)
    inside = np.array([fb.inside(x) for x in pts])
    rel_all = np.full(len(pts), np.nan)
    if not inside.any():
        out = {"max": np.nan, "rms": np.nan, "max_relative": np.nan, "max_excess": np.nan, "points": 0,
               "coverage": 0.0}
    else:
        X = pts[inside]
        P = np.vstack([fb.costate(x) for x in X])
        H, scale = _hje_terms(fb.lamination.hamiltonian, np.hstack([X, P]))
        rel = H / (scale + 1e-300)
        rel_all[inside] = rel
        excess = H / (fb.atol + fb.tol * scale + 1e-300)
        off = np.linalg.norm(X[:, 1:], axis=1) > 10 * fb.lamination.epsilon  # on the orbit itself H = 0 = its scale
        out = {"max": float(np.max(H)), "rms": float(np.sqrt(np.mean(H**2))),
               "max_relative": float(rel[off].max()) if off.any() else 0.0, "max_excess": float(excess.max()),
               "points": int(X.shape[0]), "coverage": float(inside.mean())}
    if per_point:
        out["relative_per_point"] = rel_all
    return out
