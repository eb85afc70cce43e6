"""The lamination L (Proposition 3) by a generalised stable manifold method, and the HJE solution V on it.

``L = union over x0 of L(x0)``, ``L(x0) = W^ss(x0, 0)``: the states whose Hamiltonian trajectory converges to the
trajectory ``(x0 + t, 0)`` on Gamma_0. Near Gamma_0 the fibre ``L(x0)`` is tangent to ``N^s`` (the stable-manifold theorem of Appendix B (`thm:stable_manifold_NHIM_appx`)), so
points ``q(theta, v) = (theta, 0) + F(theta) (eps_i v_i)`` on a small ellipse in a periodic Floquet frame ``F`` of
``N^s`` (``_stable_floquet_frame``) lie on ``L`` up to ``O(eps^2)``; integrating ``X_H`` *backward* in time from
them sweeps out ``L``, because the flow maps fibres to fibres. ``L`` is parametrised by ``(theta, v, s)`` with
``s`` the (reparametrised) backward time; along each trajectory the cost-to-go is
``V = 1/2 xa^T P xa (start) + int_0^s L ds`` (``dV/dt = -L`` forward), so ``V`` is computed with ``L`` itself.

Checks returned with the result: ``H = 0`` on ``L``; the Lagrangian property ``omega|L = 0`` from the tangent
vectors of the parametrisation; ``dV = p dx`` along the parametrisation (``p = dV/dx``); projectability
``det dx/d(params) != 0``, whose first sign change along each trajectory bounds the computed region.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.linalg as sla

from .continuation import invariant_circle
from ..errors import InvalidSettingsError, LaminationError
from ..tools.interrupt import interruptible
from ..core.hamiltonian import HamiltonianSystem
from ..core.integrate import _options
from .nhim import nhim_splitting

__all__ = ["Lamination", "LaminationSettings", "compute_lamination"]


def _dtheta(arr: np.ndarray, period: float, axis: int = 0) -> np.ndarray:
    """Periodic derivative along ``axis``: spectral (FFT) on every ring of samples that is finite all the way round,
    fourth-order central differences on the others (so that NaN stays local)."""
    N = arr.shape[axis]
    h = period / N
    r = lambda m: np.roll(arr, -m, axis=axis)  # noqa: E731
    fd = (8 * (r(1) - r(-1)) - (r(2) - r(-2))) / (12 * h)
    whole = np.all(np.isfinite(arr), axis=axis, keepdims=True)
    k = np.fft.fftfreq(N, d=h) * 2 * np.pi
    if N % 2 == 0:
        k[N // 2] = 0.0  # the Nyquist mode has no well-defined derivative
    shape = [1] * arr.ndim
    shape[axis] = N
    spec = np.real(np.fft.ifft(1j * k.reshape(shape) * np.fft.fft(np.where(whole, arr, 0.0), axis=axis), axis=axis))
    return np.where(whole, spec, fd)


@dataclass(frozen=True)
class Lamination:
    """Samples of ``L`` on the grid ``(theta_i, v_j, s_k)`` with the cost-to-go and the accuracy checks.

    Attributes
    ----------
    q:
        ``(N_theta, N_v, N_s, 2n)`` states ``(x, p)``; ``NaN`` after a trajectory stopped (blow-up or exit).
    V:
        ``(N_theta, N_v, N_s)`` cost-to-go along ``L``.
    valid:
        ``(N_theta, N_v, N_s)``: inside the computed region (before the first sample along the trajectory where an
        accuracy check fails or the projection's Jacobian changes sign).
    max_H, max_omega, max_dV_mismatch:
        ``max |H|`` on the valid samples; ``max |omega(Q_a, Q_b)| / (|Q_a| |Q_b|)`` over pairs of tangent vectors;
        ``max |dV/dtheta - p . dx/dtheta| / (|p| |dx/dtheta|)``.
    omega:
        ``(N_theta, N_v, N_s)``: the largest ``|omega(Q_a, Q_b)| / (|Q_a| |Q_b|)`` at each valid sample (``NaN``
        outside the region), whose maximum is ``max_omega``.
    """

    hamiltonian: HamiltonianSystem = field(repr=False)
    theta: np.ndarray = field(repr=False)
    directions: np.ndarray = field(repr=False)
    s: np.ndarray = field(repr=False)
    q: np.ndarray = field(repr=False)
    V: np.ndarray = field(repr=False)
    valid: np.ndarray = field(repr=False)
    epsilon: float
    max_H: float
    max_dV_mismatch: float
    boundary_s: np.ndarray = field(repr=False)
    omega: np.ndarray = field(repr=False)

    @property
    def n(self) -> int:
        """``n``."""
        return self.hamiltonian.n

    @property
    def period(self) -> float:
        """``T``."""
        return self.hamiltonian.period

    @property
    def max_omega(self) -> float:
        """``max |omega(Q_a, Q_b)| / (|Q_a| |Q_b|)`` over the valid samples (Proposition 3: zero on ``L``)."""
        return float(np.nanmax(self.omega)) if self.valid.any() else np.nan

    def samples(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x, p, V)`` of the valid samples as flat arrays."""
        m = self.valid
        q = self.q[m]
        return q[:, :self.n], q[:, self.n:], self.V[m]


def _stable_floquet_frame(sp, T: float):
    """A periodic Floquet frame of ``N^s`` along Gamma_0: ``F(theta) = DPhi(theta, T) B W exp(Lambda (T - theta))``.

    ``B W`` brings the monodromy restricted to ``N^s`` at phase 0 to its real normal form ``exp(Lambda T)``
    (diagonal for real multipliers, ``rho`` times a rotation for a complex pair), so ``F`` is ``T``-periodic and in
    the coordinates ``w`` of ``F`` the linearized flow is ``w' = Lambda w``: ``|w|`` (complex pair) or
    ``sum w_i^2 / eps_i^2`` (real rates) grows strictly along every backward trajectory. Starting the lamination on
    such a level set makes ``(theta, phi, s)`` a regular parametrisation (an orthonormal basis of ``N^s`` in general
    does not: its Euclidean norm need not grow monotonically, and the start curves then fold). Returns ``F`` at the
    ``N`` phases and the decay rates ``mu_i > 0`` (equal for a complex pair).
    """
    B0 = sp.T_s[-1]  # basis of N^s at phase 0 (= tau): the monodromy from phase 0 is sp.monodromy_at_zero
    k = B0.shape[1]
    Ls = B0.T @ sp.monodromy_at_zero @ B0
    lam, vec = np.linalg.eig(Ls)
    if np.any(np.abs(np.imag(lam)) > 1e-12 * np.abs(lam)):
        if k != 2:
            raise LaminationError("complex stable multipliers are supported for n = 3 (N^s of dimension 2)")
        w = vec[:, np.argmax(np.imag(lam))]
        W = np.column_stack([np.real(w), np.imag(w)])
        rho, alpha = np.abs(lam).max(), np.abs(np.angle(lam)).max()
        Lam = (np.log(rho) * np.eye(2) + alpha * np.array([[0.0, 1.0], [-1.0, 0.0]])) / T
        mu = np.full(2, -np.log(rho) / T)
    else:
        lam, vec = np.real(lam), np.real(vec)
        if np.any(lam <= 0):
            raise LaminationError(f"stable multipliers {lam} include a negative one: its fibre turns over once per "
                                  "period and the lamination is periodic only over two periods (not supported)")
        order = np.argsort(-lam)  # slowest (largest multiplier) first
        lam, W = lam[order], vec[:, order]
        Lam = np.diag(np.log(lam)) / T
        mu = -np.log(lam) / T
    norms = np.linalg.norm(B0 @ W, axis=0)  # a common scale for a complex pair (it must commute with Lambda)
    W = W / (norms if np.allclose(Lam, np.diag(np.diag(Lam))) else np.max(norms))
    mats = sp.segment_matrices
    N = len(mats)
    h = T / N
    F = np.empty((N, B0.shape[0], k))
    # transported *backward* from theta = T, where the frame is M B W = B W exp(Lambda T): N^s expands backward in
    # time, so errors in the other directions die out (forward, the fastest stable column would be swamped)
    Y = B0 @ W @ sla.expm(Lam * T)
    for j in range(N - 1, -1, -1):
        Y = np.linalg.solve(mats[j], Y)
        F[j] = Y @ sla.expm(-Lam * (j * h))
    return F, mu


def _box_factor(q, n: int, lo: np.ndarray, hi: np.ndarray, scale: float, width: float):
    """Time reparametrisation ``phi(q) in (0, 1]``: 1 well inside the box ``lo < xa < hi`` and for moderate ``|(xa,
    p)|``, tending to 0 at the box's faces and at infinity, so that no trajectory leaves the box or blows up.
    Orbits (and ``V`` along them, ``dV/ds = phi L``) are unchanged by it; only the parameter ``s`` is no longer time.
    """
    phi = 1.0 / (1.0 + (ca.sumsqr(q[1:]) / scale**2) ** 2)
    for i in range(n - 1):
        for bound, sgn in ((lo[i], 1.0), (hi[i], -1.0)):
            if np.isfinite(bound):
                d = ca.fmax(sgn * (q[1 + i] - bound), 0.0)
                phi = phi * ca.tanh(d / width) ** 2
    return phi


@dataclass(frozen=True, kw_only=True)
class LaminationSettings:
    """How :func:`compute_lamination` samples ``L`` (hashable: a cache key, and shown in full by its ``repr``).

    Attributes
    ----------
    phases : int
        Number of base phases ``theta`` on Gamma_0 (equispaced over one period).
    directions : int
        Number of starting directions in ``N^s`` (``n = 2``: always the two of ``+-``; ``n = 3``: equispaced
        angles ``phi`` on a rate-adapted ellipse; larger ``n``: a deterministic spherical design).
    s_max : float or None
        Backward (reparametrised) time; default: long enough for the slowest stable direction to grow from
        ``epsilon`` to ``radius``.
    radius : float
        The size that the default ``s_max`` aims at.
    s_samples : int
        Samples along each trajectory.
    epsilon : float or None
        Amplitude of the start on the linear fibre along the slowest stable direction (default ``1e-5``, larger
        when the rates differ so much that the fastest semi-axis below would fall under ``1e-9``). For ``n >= 3``
        with distinct stable rates ``mu_1 < mu_2 < ...`` the start ellipse has semi-axes
        ``radius (epsilon / radius)^(mu_i / mu_1)`` along the Floquet directions, so that every direction needs the
        same backward time to reach ``radius`` and the trajectories fan out evenly.
    xa_lower, xa_upper : tuple or None
        A box for ``xa`` (``n - 1`` bounds, ``None`` for none), e.g. where the coordinates or the model are
        singular; trajectories are slowed down to a halt at its faces (``_box_factor``).
    rtol : float
        CVODES tolerance.
    tol : float
        Accuracy that bounds the computed region: along each trajectory the region ends at the first sample where
        ``|H| > tol``, ``dV = p dx`` fails by more than ``tol`` (relative; this also catches an under-resolved
        sheet), the projection's Jacobian changes sign (projectability lost) or the box is reached.
    threads : int
        Trajectories are integrated in one CasADi ``map`` over this many threads.
    """

    phases: int = 256
    directions: int = 8
    s_max: float | None = None
    radius: float = 1.0
    s_samples: int = 241
    epsilon: float | None = None
    xa_lower: tuple | None = None
    xa_upper: tuple | None = None
    rtol: float = 1e-12
    tol: float = 1e-4
    threads: int = 2


def compute_lamination(ham: HamiltonianSystem, riccati, settings: LaminationSettings | None = None,
                       **overrides) -> Lamination:
    """Sweep out ``L`` backward in time from the linear stable fibres ``N^s`` of Gamma_0 (Proposition 3).

    Parameters
    ----------
    ham : HamiltonianSystem
        ``H`` and ``X_H`` of eq. (hamiltoniansys).
    riccati : PeriodicRiccatiSolution
        The stabilizing PRE solution (the starting value ``V = 1/2 xa^T P xa``).
    settings : LaminationSettings, optional
        The sampling (default ``LaminationSettings()``).
    **overrides
        Fields of :class:`LaminationSettings` that replace those of ``settings`` (e.g. ``phases=128``).

    Returns
    -------
    Lamination
        The samples of ``L`` with ``V`` and the accuracy checks.

    Raises
    ------
    LaminationError
        A negative stable multiplier, or the sweep leaves its region at once.
    InvalidSettingsError
        An override that is not a field of :class:`LaminationSettings`.
    """
    settings = _settings(settings, overrides)
    phases, directions, s_max, radius = settings.phases, settings.directions, settings.s_max, settings.radius
    s_samples, epsilon, rtol, tol, threads = (settings.s_samples, settings.epsilon, settings.rtol, settings.tol,
                                              settings.threads)
    xa_lower, xa_upper = settings.xa_lower, settings.xa_upper
    n = ham.n
    k = n - 1
    T = ham.period
    sp = nhim_splitting(ham, invariant_circle(ham, 0.0), segments=phases)
    E, mu = _stable_floquet_frame(sp, T)
    if epsilon is None:  # 1e-5, unless the fastest direction's semi-axis would then fall below 1e-9
        epsilon = min(radius, max(1e-5, radius * (1e-9 / radius) ** (mu.min() / mu.max())))
    if s_max is None:
        s_max = np.log(radius / epsilon) / max(float(np.min(mu)), 1e-3 / T)
    theta = sp.times[:-1]
    if k == 1:
        dirs = np.array([[1.0], [-1.0]])
    elif k == 2:
        ang = np.linspace(0, 2 * np.pi, directions, endpoint=False)
        dirs = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    else:
        rng = np.random.default_rng(0)
        dirs = rng.normal(size=(directions, k))
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    semi = radius * (epsilon / radius) ** (mu / mu.min()) if mu.size == k else np.full(k, epsilon)
    s_samples = 1 + 4 * ((s_samples - 1 + 3) // 4)
    s_grid = np.linspace(0.0, s_max, s_samples)
    lo = np.full(k, -np.inf) if xa_lower is None else np.array([-np.inf if v is None else v for v in xa_lower], float)
    hi = np.full(k, np.inf) if xa_upper is None else np.array([np.inf if v is None else v for v in xa_upper], float)
    q = ca.SX.sym("q", 2 * n)
    Vs = ca.SX.sym("V")
    problem = ham.problem
    ub = ham.ubar_fn(q)
    Lexpr = 0.5 * ca.mtimes([q[1:n].T, problem.Q_expr(q[0]), q[1:n]]) + ca.mtimes([ub.T, ca.DM(problem.R), ub])
    width = 1e-2 * max(radius, 1e-12)
    phi = _box_factor(q, n, lo, hi, 1e3 * max(radius, 1.0), width)
    ode = ca.vertcat(-phi * ham.vector_field_fn(q), phi * Lexpr)
    opts = dict(_options(rtol, rtol * 1e-2), max_num_steps=50000, error_on_fail=False)
    integ = ca.integrator("backward", "cvodes", {"x": ca.vertcat(q, Vs), "ode": ode}, 0.0, s_grid[1:], opts)
    Pt = riccati(theta)  # (N_theta, k, k)
    starts = np.empty((len(theta), len(dirs), 2 * n + 1))
    for i in range(len(theta)):
        for j, v in enumerate(dirs):
            q0 = np.r_[theta[i], np.zeros(2 * n - 1)] + E[i] @ (semi * v)
            xa = q0[1:n]
            starts[i, j] = np.r_[q0, 0.5 * xa @ Pt[i] @ xa]
    flat = starts.reshape(-1, 2 * n + 1)
    mapped = integ.map(flat.shape[0], "thread", max(int(threads), 1))
    with interruptible():
        out = np.array(mapped(x0=flat.T)["xf"], dtype=float)  # (2n + 1, N_traj * (s_samples - 1))
    out = out.reshape(2 * n + 1, flat.shape[0], s_samples - 1).transpose(1, 2, 0)
    traj = np.concatenate([flat[:, None, :], out], axis=1).reshape(len(theta), len(dirs), s_samples, 2 * n + 1)
    NQ, NV = traj[..., :-1].copy(), traj[..., -1].copy()
    # samples in the boundary layer of the box (phi < 1/2) or after a failed integration are outside the region
    xa_all = NQ[..., 1:n]
    margin = np.minimum(np.min(xa_all - lo, axis=-1), np.min(hi - xa_all, axis=-1))
    bad = ~np.all(np.isfinite(traj), axis=-1) | (margin < 0.6 * width) | (np.abs(NQ).max(axis=-1) > 1e8)
    cut = np.cumsum(bad, axis=-1) > 0
    NQ[cut], NV[cut] = np.nan, np.nan
    lam = _checks(ham, theta, dirs, s_grid, NQ, NV, epsilon, tol)
    reach = lam.valid.sum(axis=2)  # valid samples per trajectory (the start counts as one)
    if np.median(reach) < 3:
        raise LaminationError(
            f"the lamination sweep left its region at once on most trajectories (median {np.median(reach):.0f} valid "
            f"samples of {s_samples}): loosen tol={tol:g}, refine the sampling (s_samples, phases, directions) or "
            "widen the box (xa_lower, xa_upper)")
    return lam


def _settings(settings, overrides: dict) -> "LaminationSettings":
    from dataclasses import fields, replace

    settings = settings if settings is not None else LaminationSettings()
    unknown = sorted(set(overrides) - {f.name for f in fields(LaminationSettings)})
    if unknown:
        raise InvalidSettingsError(f"compute_lamination: unknown setting(s) {unknown}; the fields of "
                                   f"LaminationSettings are {[f.name for f in fields(LaminationSettings)]}")
    seqs = {k: (tuple(v) if isinstance(v, (list, np.ndarray)) else v) for k, v in overrides.items()}
    return replace(settings, **seqs)


def _checks(ham, theta, dirs, s_grid, NQ, NV, epsilon, tol) -> Lamination:
    n = ham.n
    T = ham.period
    finite = np.all(np.isfinite(NQ), axis=-1)
    # tangent vectors: d/dtheta, d/ds = -X_H, d/dv (n >= 3: periodic in the direction angle). x0 - theta is
    # periodic in theta (L(theta + T) = L(theta) shifted by T in x0), so it is differentiated and 1 added back.
    per = NQ.copy()
    per[..., 0] -= theta[:, None, None]
    Qth = _dtheta(per, T)
    Qth[..., 0] += 1.0
    # X_H and H at every finite sample, in one pass each
    flat, ok = NQ.reshape(-1, 2 * n), finite.reshape(-1)
    XH = np.full_like(flat, np.nan)
    Hv = np.full(flat.shape[0], np.nan)
    if ok.any():
        XH[ok] = np.array(ham.vector_field_fn.map(int(ok.sum()))(flat[ok].T), dtype=float).T
        Hv[ok] = np.array(ham.H_fn.map(int(ok.sum()))(flat[ok].T), dtype=float).ravel()
    Hv = Hv.reshape(finite.shape)
    Qs = -XH.reshape(NQ.shape)
    tangents = [Qth, Qs]
    if n >= 3 and dirs.shape[1] == 2:
        tangents.append(_dtheta(NQ, 2 * np.pi, axis=1))
    # Jacobian determinant of the projection (x-components), sign changes bound the region
    Jx = np.stack([t[..., :n] for t in tangents[:n]], axis=-1) if len(tangents) >= n else None
    det = np.linalg.det(np.nan_to_num(Jx)) if Jx is not None else np.ones(finite.shape)
    # pointwise accuracy: |H| small and dV = p dx along theta (which also fails where theta under-resolves the sheet)
    pnorm = np.linalg.norm(NQ[..., n:], axis=-1)

    def mismatch(dV, Qa):  # |dV - p . dx| / (|p| |dx|) along one parameter direction
        return np.abs(dV - np.sum(NQ[..., n:] * Qa[..., :n], -1)) / np.maximum(
            pnorm * np.linalg.norm(Qa[..., :n], axis=-1), 1e-300)

    mis = mismatch(_dtheta(NV, T), Qth)
    if len(tangents) == 3:  # also along the direction angle: catches an under-resolved fan of directions
        mis = np.fmax(mis, mismatch(_dtheta(NV, 2 * np.pi, axis=1), tangents[2]))
    Lscale = np.maximum(np.abs(NV), 1e-300)
    accurate = finite & (np.abs(Hv) <= tol * np.maximum(1.0, Lscale)) & ((mis <= tol) | (pnorm < 1e-8))
    valid = np.zeros_like(finite)
    boundary = np.full(finite.shape[:2], s_grid[-1])
    for i in range(finite.shape[0]):
        for j in range(finite.shape[1]):
            d = det[i, j]
            good = accurate[i, j]
            ref = np.sign(d[1]) if good[1] else 0.0
            stop = np.where(~good | (np.sign(d) != ref))[0]
            stop = stop[stop > 0]
            end = stop[0] if stop.size else len(s_grid)
            valid[i, j, :end] = True
            boundary[i, j] = s_grid[end - 1]
    max_H = float(np.nanmax(np.abs(Hv[valid]))) if valid.any() else np.nan
    # omega between tangent vectors
    def omega(a, b):
        return np.sum(a[..., :n] * b[..., n:], -1) - np.sum(a[..., n:] * b[..., :n], -1)

    om_all = np.zeros(finite.shape)  # per sample: the largest |omega| over pairs of tangent vectors
    for ia in range(len(tangents)):
        for ib in range(ia + 1, len(tangents)):
            a, b = tangents[ia], tangents[ib]
            w = np.abs(omega(a, b)) / np.maximum(np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1), 1e-300)
            om_all = np.fmax(om_all, w)
    inner = valid.copy()
    inner[:, :, 0] = False  # the starting points carry the O(eps) error of the linear fibre
    max_dV = float(np.nanmax(mis[inner])) if inner.any() else np.nan
    return Lamination(ham, theta, dirs, s_grid, NQ, NV, valid, float(epsilon), max_H, max_dV, boundary,
                      np.where(valid, om_all, np.nan))
