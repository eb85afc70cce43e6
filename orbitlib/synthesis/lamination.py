"""The lamination L (Proposition 3) by a generalised stable manifold method, and the HJE solution V on it.

``L = union over x0 of L(x0)``, ``L(x0) = W^ss(x0, 0)``: the states whose Hamiltonian trajectory converges to the
trajectory ``(x0 + t, 0)`` on Gamma_0. Near Gamma_0 the fibre ``L(x0)`` is tangent to ``N^s`` (the stable-manifold theorem of Appendix B (`thm:stable_manifold_NHIM_appx`)), so
points ``q(theta, v) = (theta, 0) + F(theta) (eps_i v_i)`` on a small ellipse in a periodic Floquet frame ``F`` of
``N^s`` (:func:`~orbitlib.synthesis.nhim.stable_floquet_frame`) lie on ``L`` up to ``O(eps^2)``; integrating ``X_H`` *backward* in time from
them sweeps out ``L``, because the flow maps fibres to fibres. ``L`` is parametrised by ``(theta, v, s)`` with
``s`` the (reparametrised) backward time; along each trajectory the cost-to-go is
``V = 1/2 xa^T P xa (start) + int_0^s L ds`` (``dV/dt = -L`` forward), so ``V`` is computed with ``L`` itself.

Checks returned with the result: ``H = 0`` on ``L``; the Lagrangian property ``omega|L = 0`` from the tangent
vectors of the parametrisation; ``dV = p dx`` along the parametrisation (``p = dV/dx``); projectability
``det dx/d(params) != 0``, whose first sign change along each trajectory bounds the computed region.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from .continuation import invariant_circle
from ..errors import InvalidSettingsError, LaminationError
from ..tools.interrupt import interruptible
from ..core.hamiltonian import HamiltonianSystem
from ..core.integrate import cvodes_integrator
from .nhim import nhim_splitting, stable_floquet_frame

__all__ = ["Lamination", "LaminationSettings", "LaminationRegion", "STOP_REASONS", "compute_lamination"]


@dataclass(frozen=True)
class Lamination:
    """Samples of ``L`` on the grid ``(theta_i, v_j, s_k)`` with the cost-to-go and the accuracy checks.

    Attributes
    ----------
    hamiltonian : HamiltonianSystem
        The Hamiltonian system whose flow sweeps out ``L``.
    theta, directions, s : numpy.ndarray
        The grid: base phases on Gamma_0 (increasing; equispaced unless seeded adaptively,
        :attr:`LaminationSettings.adapt`), starting directions in ``N^s`` and backward times along each trajectory.
    q : numpy.ndarray
        ``(N_theta, N_v, N_s, 2n)`` states ``(x, p)``; ``NaN`` after a trajectory stopped (blow-up or exit).
    V : numpy.ndarray
        ``(N_theta, N_v, N_s)`` cost-to-go along ``L``.
    valid : numpy.ndarray
        ``(N_theta, N_v, N_s)``: inside the computed region (before the first sample along the trajectory where an
        accuracy check fails or the projection's Jacobian changes sign).
    epsilon : float
        Amplitude of the start on the linear fibre.
    max_H, max_omega, max_dV_mismatch : float
        ``max |H|`` on the valid samples; ``max |omega(Q_a, Q_b)| / (|Q_a| |Q_b|)`` over pairs of tangent vectors;
        ``max |dV/dtheta - p . dx/dtheta| / (|p| |dx/dtheta|)``.
    boundary_s : numpy.ndarray
        ``(N_theta, N_v)``: the backward time at which the valid part of each trajectory ends.
    omega : numpy.ndarray
        ``(N_theta, N_v, N_s)``: the largest ``|omega(Q_a, Q_b)| / (|Q_a| |Q_b|)`` at each valid sample (``NaN``
        outside the region), whose maximum is ``max_omega``.
    stop_reason : numpy.ndarray
        ``(N_theta, N_v)`` codes into :data:`STOP_REASONS`: why each trajectory's part of the region ends.
    refinements : int
        How often the sampling was refined or extended (see :func:`compute_lamination`).
    dq_dtheta : numpy.ndarray
        ``(N_theta, N_v, N_s, 2n)``: the exact tangent ``dq/dtheta`` along the base phase (variational equation),
        used for Hermite interpolation across trajectories.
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
    stop_reason: np.ndarray = field(repr=False, default=None)
    refinements: int = 0
    dq_dtheta: np.ndarray = field(repr=False, default=None)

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
        """``(x, p, V)`` of the valid samples as flat arrays.

        Returns
        -------
        tuple of numpy.ndarray
            ``x`` and ``p`` of shape ``(N, n)`` and ``V`` of shape ``(N,)``.
        """
        m = self.valid
        q = self.q[m]
        return q[:, :self.n], q[:, self.n:], self.V[m]

    def region(self) -> "LaminationRegion":
        """Where the computed region of ``L`` ends and why (per starting direction).

        Returns
        -------
        LaminationRegion
            The largest ``|xa|`` reached by each trajectory and the reason its part of the region ends.
        """
        xa = np.linalg.norm(np.where(self.valid[..., None], self.q[..., 1:self.n], np.nan), axis=-1)
        with np.errstate(all="ignore"):
            reach = np.nanmax(np.where(self.valid, xa, np.nan), axis=2)
        return LaminationRegion(reach=reach, reasons=self.stop_reason, directions=self.directions,
                                theta=self.theta)


#: Why a trajectory's part of the computed region of ``L`` ends (codes of :attr:`Lamination.stop_reason`).
STOP_REASONS = ("the requested extent (radius, s_max)", "the coordinates' domain (singular or non-unique moving coordinates)",
                "blow-up or integration failure", "a fold of L (projectability lost, Lemma 7)",
                "accuracy (|H| or dV = p dx beyond tol: the sampling no longer resolves L)",
                "the box of xa given in the settings")


@dataclass(frozen=True, kw_only=True)
class LaminationRegion:
    """The extent of the computed region of ``L`` and the reasons it ends.

    Attributes
    ----------
    reach : numpy.ndarray
        ``(N_theta, N_v)``: the largest ``|xa|`` of the valid samples along each trajectory.
    reasons : numpy.ndarray
        ``(N_theta, N_v)`` codes into :data:`STOP_REASONS`.
    directions : numpy.ndarray
        The starting directions in ``N^s`` (``n = 2``: ``+1`` and ``-1``).
    theta : numpy.ndarray
        The base phases.
    """

    reach: np.ndarray = field(repr=False)
    reasons: np.ndarray = field(repr=False)
    directions: np.ndarray = field(repr=False)
    theta: np.ndarray = field(repr=False)

    def boundary_reason(self) -> str:
        """The most frequent reason the region ends (over all trajectories), with its share.

        Returns
        -------
        str
            The reason from :data:`STOP_REASONS` and its percentage of the trajectories.
        """
        counts = np.bincount(self.reasons.ravel(), minlength=len(STOP_REASONS))
        code = int(np.argmax(counts))
        return f"{STOP_REASONS[code]} ({100 * counts[code] / counts.sum():.0f} % of the trajectories)"

    def summary(self) -> dict:
        """JSON-ready: per direction the smallest, median and largest ``|xa|`` reached, and the reasons' counts.

        Returns
        -------
        dict
            ``{"directions": [...], "boundary_reason": str}``.
        """
        out = []
        for j, d in enumerate(self.directions):
            r = self.reach[:, j]
            counts = np.bincount(self.reasons[:, j], minlength=len(STOP_REASONS))
            out.append({"direction": [float(v) for v in np.atleast_1d(d)],
                        "xa_reach_min": float(np.nanmin(r)), "xa_reach_median": float(np.nanmedian(r)),
                        "xa_reach_max": float(np.nanmax(r)),
                        "reasons": {STOP_REASONS[c]: int(counts[c]) for c in np.flatnonzero(counts)}})
        return {"directions": out, "boundary_reason": self.boundary_reason()}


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
    method : str
        CVODES' method: ``"adams"`` (the Hamiltonian flow is not stiff) or ``"bdf"``.
    adapt : int
        Levels of adaptive seeding in ``theta`` (0: the ``phases`` seeds only). The backward flow stretches the start
        ellipse very unevenly, so uniform seeds leave parts of ``L`` unsampled. At each level, between two
        neighbouring seeds whose trajectories drift apart (somewhere along ``s``, in ``x0`` by more than twice the base
        spacing ``T / phases`` or in ``|xa|`` or its direction by more than twice that relative amount), a seed is
        added halfway, on a grid of ``phases * 2**adapt`` phases; at most ``max_seeds`` seeds in all, the largest
        drifts first.
    max_seeds : int or None
        Bound on the number of seeds in ``theta`` with ``adapt`` (default ``8 * phases``).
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
    method: str = "adams"
    adapt: int = 0
    max_seeds: int | None = None


def compute_lamination(ham: HamiltonianSystem, riccati, settings: LaminationSettings | None = None, *,
                       domain: ca.Function | None = None, domain_check=None, refine: int = 2, seed_frame=None,
                       **overrides) -> Lamination:
    """Sweep out ``L`` backward in time from the linear stable fibres ``N^s`` of Gamma_0 (Proposition 3).

    The region of ``L`` ends, along each trajectory, for a reason that is recorded (:data:`STOP_REASONS`): the end of
    the sweep, the coordinates' domain (``domain``, or the box of the settings), a blow-up, a fold of ``L``
    (the projection ``L -> x`` stops being a local diffeomorphism, Lemma 7) or accuracy. Where most trajectories
    stop for accuracy (an under-resolved sheet), the sampling is refined (phases and samples doubled); where they end
    with the sweep before reaching ``settings.radius``, the sweep goes twice as far; at most ``refine`` times.

    Parameters
    ----------
    ham : HamiltonianSystem
        ``H`` and ``X_H`` of eq. (7) [hamiltoniansys].
    riccati : PeriodicRiccatiSolution
        The stabilizing PRE solution (the starting value ``V = 1/2 xa^T P xa``).
    settings : LaminationSettings, optional
        The sampling (default ``LaminationSettings()``).
    domain : casadi.Function, optional
        ``c(x)``, positive where the transverse coordinates are valid and 1 on the orbit (e.g.
        :meth:`orbitlib.core.system.TransverseSystem.coordinate_domain_fn`); trajectories halt where it falls to
        ``0.05``.
    domain_check : callable, optional
        ``x (rows) -> bool array``: samples where it is false are outside the coordinates' domain (e.g. a state whose
        nearest point on the orbit is not its own foot point, :meth:`orbitlib.core.frame.MovingFrame.in_domain`).
    refine : int, optional
        At most this many refinements or extensions of the sweep.
    seed_frame : callable, optional
        ``E -> E'``, applied to the Floquet frame of ``N^s`` (``phases x 2n x (n-1)``) before the start points are
        placed: a *negative control* of the checks (a seed that is not isotropic, e.g. tilted towards ``N^u``, must
        show ``omega != 0``). None (the default) seeds on ``N^s`` itself.
    **overrides
        Fields of :class:`LaminationSettings` that replace those of ``settings`` (e.g. ``phases=128``).

    Returns
    -------
    Lamination
        The samples of ``L`` with ``V``, the accuracy checks and the stop reasons.

    Raises
    ------
    LaminationError
        A negative stable multiplier, or the sweep leaves its region at once.
    InvalidSettingsError
        An override that is not a field of :class:`LaminationSettings`.
    """
    settings = _settings(settings, overrides)
    s_max = settings.s_max
    splittings: dict = {}  # phases -> the NHIM splitting of Gamma_0 at those phases (shared by the sweeps)
    raw = None  # the last sweep's trajectories, continued when the sweep is extended
    for level in range(max(0, int(refine)) + 1):
        lam, traj = _sweep(ham, riccati, replace(settings, s_max=s_max), domain, domain_check, splittings, raw,
                           seed_frame)
        lam = replace(lam, refinements=level)
        if level == refine:
            break
        if np.mean(lam.stop_reason == 4) > 0.25:  # under-resolved: more phases and samples
            settings = replace(settings, phases=2 * settings.phases, s_samples=2 * settings.s_samples - 1)
            raw = None
        elif np.mean(lam.stop_reason == 0) > 0.5 and np.nanquantile(lam.region().reach, 0.25) < settings.radius:
            s_max = 2 * lam.s[-1]  # the sweep ended before the requested radius: sweep twice as far, continuing
            settings = replace(settings, s_samples=2 * settings.s_samples - 1)  # the trajectories (same spacing)
            raw = (lam.s, *traj)
        else:
            break
    reach = lam.valid.sum(axis=2)  # valid samples per trajectory (the start counts as one)
    if np.median(reach) < 3:
        raise LaminationError(
            f"the lamination sweep left its region at once on most trajectories (median {np.median(reach):.0f} valid "
            f"samples of {settings.s_samples}; {lam.region().boundary_reason()}): loosen tol={settings.tol:g}, refine "
            "the sampling (s_samples, phases, directions) or widen the box (xa_lower, xa_upper)")
    return lam


def _directions(k: int, count: int) -> np.ndarray:
    """Starting directions in ``N^s``: ``+-1`` (k = 1), equispaced angles (k = 2), a deterministic design (k > 2)."""
    if k == 1:
        return np.array([[1.0], [-1.0]])
    if k == 2:
        ang = np.linspace(0, 2 * np.pi, count, endpoint=False)
        return np.stack([np.cos(ang), np.sin(ang)], axis=1)
    dirs = np.random.default_rng(0).normal(size=(count, k))
    return dirs / np.linalg.norm(dirs, axis=1, keepdims=True)


def _sweep(ham: HamiltonianSystem, riccati, settings: LaminationSettings, domain, domain_check,
           splittings: dict | None = None, previous: tuple | None = None,
           seed_frame=None) -> tuple[Lamination, np.ndarray]:
    """One sweep of ``L`` with the sampling of ``settings`` (see :func:`compute_lamination`).

    Returns the lamination and ``(trajectories, seeds)``: the raw trajectories (``seeds x directions x s_samples x
    state``, before the region is cut) and their seeds' indices on the grid of ``phases * 2**adapt`` phases.
    ``previous = (s, trajectories, seeds)`` of a shorter sweep on a prefix of this sweep's grid: its trajectories
    are continued from their last samples instead of integrated again (the reparametrised flow is autonomous).
    ``splittings`` caches the NHIM splitting of Gamma_0 per number of phases.
    """
    n, k, T = ham.n, ham.n - 1, ham.period
    radius, tol = settings.radius, settings.tol
    splittings = {} if splittings is None else splittings
    adapt = max(int(settings.adapt), 0)
    fine = settings.phases * 2 ** adapt  # the grid of phases that adaptive seeds are taken from
    sp, E, mu, Lam = _stable_frame(ham, splittings, fine, seed_frame)
    epsilon, s_max = _epsilon_and_s_max(settings, mu, T)
    theta_fine = sp.times[:-1]
    dirs = _directions(k, settings.directions)
    semi = radius * (epsilon / radius) ** (mu / mu.min()) if mu.size == k else np.full(k, epsilon)
    s_samples = 1 + 4 * ((settings.s_samples - 1 + 3) // 4)
    s_grid = np.linspace(0.0, s_max, s_samples)
    lo, hi = _xa_box(settings, k)
    width = 1e-2 * max(radius, 1e-12)
    p = 2 if k == 2 else 1  # tangents integrated along: theta (and the direction angle for n = 3)
    dim = (2 * n + 1) * (1 + p)
    m0, idx = _continued_prefix(previous, s_grid, len(dirs))
    if m0:  # continue the previous trajectories from their last samples
        traj_old = previous[1]
        integ = _sweep_integrator(ham, lo, hi, radius, width, domain, p, s_grid[m0 - 1:] - s_grid[m0 - 1], settings)
        out = _integrate(integ, traj_old[:, :, -1, :].reshape(-1, dim), settings.threads)
        traj = np.concatenate([traj_old, out.reshape(traj_old.shape[0], len(dirs), -1, dim)], axis=2)
    else:
        integ = _sweep_integrator(ham, lo, hi, radius, width, domain, p, s_grid, settings)

        def seeds(where: np.ndarray) -> np.ndarray:
            flat = _start_points(ham, riccati, theta_fine[where], dirs, semi, E[where], Lam, p).reshape(-1, dim)
            out = _integrate(integ, flat, settings.threads)
            return np.concatenate([flat[:, None, :], out], axis=1).reshape(len(where), len(dirs), -1, dim)

        idx, traj = _adaptive_seeds(seeds, settings, adapt, fine, T, n, radius)
    theta = theta_fine[idx]
    raw = traj.copy()
    m = 2 * n + 1
    NQ, NV = traj[..., :2 * n].copy(), traj[..., 2 * n].copy()
    tangents = [traj[..., m * (j + 1):m * (j + 2)] for j in range(p)]  # (dq, dV) along each parameter
    codes = _stop_codes(traj, NQ, n, lo, hi, width, radius, domain, domain_check)
    cut = np.cumsum(codes > 0, axis=-1) > 0
    NQ[cut], NV[cut] = np.nan, np.nan
    for tg in tangents:
        tg[cut] = np.nan
    return _checks(ham, theta, dirs, s_grid, NQ, NV, epsilon, tol, codes, tangents), (raw, idx)


def _stable_frame(ham: HamiltonianSystem, splittings: dict, fine: int, seed_frame):
    """The NHIM splitting of Gamma_0 on ``fine`` phases (cached in ``splittings``) and its Floquet frame of ``N^s``.

    Returns ``(splitting, E, mu, Lam)``: the frame ``E`` (``seed_frame`` applied), its exponents and their matrix.
    """
    if fine not in splittings:
        splittings[fine] = nhim_splitting(ham, invariant_circle(ham, 0.0), segments=fine)
    sp = splittings[fine]
    frame = stable_floquet_frame(sp)
    E, mu, Lam = frame.F, frame.mu, frame.Lam
    if seed_frame is not None:
        E = np.asarray(seed_frame(E), dtype=float)
    return sp, E, mu, Lam


def _epsilon_and_s_max(settings: LaminationSettings, mu: np.ndarray, T: float) -> tuple[float, float]:
    """The start's amplitude ``epsilon`` on the linear fibre and the backward time ``s_max`` to reach the radius."""
    radius = settings.radius
    epsilon = settings.epsilon
    if epsilon is None:  # 1e-5, unless the fastest direction's semi-axis would then fall below 1e-9
        epsilon = min(radius, max(1e-5, radius * (1e-9 / radius) ** (mu.min() / mu.max())))
    s_max = settings.s_max
    if s_max is None:
        s_max = np.log(radius / epsilon) / max(float(np.min(mu)), 1e-3 / T)
    return epsilon, s_max


def _xa_box(settings: LaminationSettings, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The box ``xa_lower <= xa <= xa_upper`` of the settings (``-inf``/``inf`` for no bound)."""
    lo = np.full(k, -np.inf) if settings.xa_lower is None else \
        np.array([-np.inf if v is None else v for v in settings.xa_lower], float)
    hi = np.full(k, np.inf) if settings.xa_upper is None else \
        np.array([np.inf if v is None else v for v in settings.xa_upper], float)
    return lo, hi


def _continued_prefix(previous: tuple | None, s_grid: np.ndarray, directions: int) -> tuple[int, np.ndarray | None]:
    """``(m0, seeds)``: the samples of ``previous`` on a prefix of ``s_grid`` and their seeds, or ``(0, None)``."""
    m0, idx = 0, None
    if previous is not None:
        s_old, traj_old, idx_old = previous
        m0 = len(s_old)
        if not (1 < m0 < len(s_grid) and traj_old.shape[1] == directions
                and np.allclose(s_old, s_grid[:m0], rtol=1e-12, atol=0.0)):
            m0 = 0  # not a prefix of this grid: integrate from the start
        else:
            idx = idx_old
    return m0, idx


def _adaptive_seeds(seeds, settings: LaminationSettings, adapt: int, fine: int, T: float, n: int,
                    radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Seeds on every ``2**adapt``-th fine phase, then ``adapt`` rounds of midpoints where neighbours drift apart.

    ``seeds(where)`` integrates the trajectories of the fine phases ``where``; returns the sorted seed indices and
    their trajectories.
    """
    idx = np.arange(0, fine, 2 ** adapt)
    traj = seeds(idx)
    budget = (8 * settings.phases if settings.max_seeds is None else int(settings.max_seeds)) - len(idx)
    for level in range(adapt):
        new = _seeds_to_add(traj[..., :2 * n], idx, 2 ** (adapt - level - 1), fine, T, T / settings.phases,
                            RADIUS_CAP * radius, budget)
        if new.size == 0:
            break
        budget -= new.size
        order = np.argsort(np.r_[idx, new])
        idx, traj = np.r_[idx, new][order], np.concatenate([traj, seeds(new)])[order]
    return idx, traj


def _stop_codes(traj: np.ndarray, NQ: np.ndarray, n: int, lo: np.ndarray, hi: np.ndarray, width: float,
                radius: float, domain, domain_check) -> np.ndarray:
    """Per sample, why it is outside (0: inside; 7 radius cap, 6 box layer, 2 domain, 3 blow-up; the last wins)."""
    # outside: the boundary layer of the box or of the domain, after a failed integration, or (domain_check) a state
    # whose moving coordinates are not its own
    xa_all = NQ[..., 1:n]
    margin = np.minimum(np.min(xa_all - lo, axis=-1), np.min(hi - xa_all, axis=-1))
    blown = ~np.all(np.isfinite(traj), axis=-1) | (np.abs(NQ).max(axis=-1) > 1e8)
    off_domain = np.zeros_like(blown)
    finite = ~blown
    if domain is not None and finite.any():
        c = np.full(blown.shape, np.nan)
        c[finite] = np.array(domain.map(int(finite.sum()))(NQ[finite][:, :n].T), dtype=float).ravel()
        off_domain |= finite & (c < DOMAIN_FLOOR + 0.03)
    if domain_check is not None and finite.any():
        ok = np.ones(blown.shape, bool)
        ok[finite] = np.asarray(domain_check(NQ[finite][:, :n]), dtype=bool)
        off_domain |= ~ok
    codes = np.zeros(blown.shape, np.int8)  # per sample: why it is outside (0: it is not)
    codes[np.linalg.norm(xa_all, axis=-1) > 0.9 * RADIUS_CAP * radius] = 7
    codes[margin < 0.6 * width] = 6
    codes[off_domain] = 2
    codes[blown] = 3
    return codes


def _integrate(integ: ca.Function, flat: np.ndarray, threads: int) -> np.ndarray:
    """The sweep's integrator from each row of ``flat``: ``(rows, samples - 1, dim)`` (Ctrl-C stops it)."""
    mapped = integ.map(flat.shape[0], "thread", max(int(threads), 1))
    with interruptible():
        out = np.array(mapped(x0=flat.T)["xf"], dtype=float)  # (dim, rows * (samples - 1))
    return out.reshape(flat.shape[1], flat.shape[0], -1).transpose(1, 2, 0)


def _seeds_to_add(q: np.ndarray, idx: np.ndarray, step: int, fine: int, period: float, h0: float, cap: float,
                  budget: int) -> np.ndarray:
    """Fine-grid indices halfway between neighbouring seeds (``idx``, sorted, spacing ``2 step``) whose trajectories
    ``q`` (``seeds x directions x samples x 2n``) drift apart: in ``x0`` by more than ``2 h0``, or in ``|xa|`` or its
    direction by more than ``2 h0`` relative, at some sample where both have ``|xa| < cap``. At most ``budget``, the
    largest drifts first."""
    n = q.shape[-1] // 2
    nxt = np.roll(np.arange(len(idx)), -1)
    gap = np.mod(idx[nxt] - idx, fine)
    a, b = q, q[nxt]
    d0 = np.abs(np.mod(b[..., 0] - a[..., 0] + 0.5 * period, period) - 0.5 * period)  # wrapped
    ra, rb = np.linalg.norm(a[..., 1:n], axis=-1), np.linalg.norm(b[..., 1:n], axis=-1)
    big = np.maximum(ra, rb)
    with np.errstate(all="ignore"):
        dr = np.abs(rb - ra) / big
        da = np.linalg.norm(a[..., 1:n] / ra[..., None] - b[..., 1:n] / rb[..., None], axis=-1)
        drift = np.fmax(d0, np.fmax(dr, da)) / h0
    drift[~(np.isfinite(drift) & (big < cap))] = 0.0
    worst = drift.reshape(len(idx), -1).max(axis=1)
    want = np.flatnonzero((gap == 2 * step) & (worst > 2.0))
    want = want[np.argsort(-worst[want])][:max(budget, 0)]
    return np.sort(np.mod(idx[want] + step, fine))


def _sweep_integrator(ham, lo, hi, radius, width, domain, p: int, s_grid, settings) -> ca.Function:
    """CVODES for ``(q, V)`` backward along ``X_H`` with the time reparametrisation ``phi`` (box, domain, infinity),
    together with the exact tangent vectors ``(dq, dV)`` along ``p`` parameters (the variational equation)."""
    n = ham.n
    problem = ham.problem
    q, Vs = ca.SX.sym("q", 2 * n), ca.SX.sym("V")
    ub = ham.ubar_fn(q)
    Lexpr = 0.5 * ca.mtimes([q[1:n].T, problem.Q_expr(q[0]), q[1:n]]) + ca.mtimes([ub.T, ca.DM(problem.R), ub])
    phi = _box_factor(q, n, lo, hi, 1e3 * max(radius, 1.0), width)
    if domain is not None:  # halt where the coordinates degenerate (c -> DOMAIN_FLOOR), as at a face of the box
        phi = phi * ca.tanh(ca.fmax(domain(q[:n]) - DOMAIN_FLOOR, 0.0) / 0.02) ** 2
    cap = RADIUS_CAP * radius  # and at the requested extent: sampling effort goes where it was asked for
    phi = phi * ca.tanh(ca.fmax(cap - ca.norm_2(q[1:n]), 0.0) / (0.05 * cap)) ** 2
    XH = ham.vector_field_fn(q)
    state, rhs = [q, Vs], [-phi * XH, phi * Lexpr]
    for j in range(p):
        dq, dV = ca.SX.sym(f"dq{j}", 2 * n), ca.SX.sym(f"dV{j}")
        dphi = ca.dot(ca.gradient(phi, q), dq)
        state += [dq, dV]
        rhs += [-(phi * ca.jtimes(XH, q, dq) + XH * dphi), phi * ca.dot(ca.gradient(Lexpr, q), dq) + Lexpr * dphi]
    return cvodes_integrator("backward", {"x": ca.vertcat(*state), "ode": ca.cse(ca.vertcat(*rhs))}, 0.0, s_grid[1:],
                             rtol=settings.rtol, method=settings.method, max_num_steps=50000, error_on_fail=False)


def _start_points(ham, riccati, theta, dirs, semi, E, Lam, p: int) -> np.ndarray:
    """``(q, V)`` on the linear fibres, ``q = (theta, 0) + E(theta) (semi v)``, ``V = 1/2 xa^T P xa``, and their exact
    derivatives along ``theta`` (``E' = calH E - E Lambda``) and, for ``p = 2``, along the direction angle."""
    from ..core.linearization import linearize

    n = ham.n
    lin = linearize(ham)
    Pt, dPt = riccati(theta), riccati.derivative(theta)
    out = np.empty((len(theta), len(dirs), (2 * n + 1) * (1 + p)))
    for i, th in enumerate(theta):
        dE = lin.calH(th) @ E[i] - E[i] @ Lam
        for j, v in enumerate(dirs):
            w = semi * v
            q0 = np.r_[th, np.zeros(2 * n - 1)] + E[i] @ w
            xa = q0[1:n]
            dq_th = np.r_[1.0, np.zeros(2 * n - 1)] + dE @ w
            parts = [q0, [0.5 * xa @ Pt[i] @ xa], dq_th, [xa @ Pt[i] @ dq_th[1:n] + 0.5 * xa @ dPt[i] @ xa]]
            if p == 2:
                dq_phi = E[i] @ (semi * np.array([-v[1], v[0]]))
                parts += [dq_phi, [xa @ Pt[i] @ dq_phi[1:n]]]
            out[i, j] = np.concatenate(parts)
    return out


#: Where the coordinates' domain function ``c(x)`` (1 on the orbit) is considered to end.
DOMAIN_FLOOR = 0.05
#: Trajectories halt at ``|xa| = RADIUS_CAP * radius`` (the requested extent).
RADIUS_CAP = 2.0


def _settings(settings, overrides: dict) -> "LaminationSettings":
    from dataclasses import fields, replace

    settings = settings if settings is not None else LaminationSettings()
    unknown = sorted(set(overrides) - {f.name for f in fields(LaminationSettings)})
    if unknown:
        raise InvalidSettingsError(f"compute_lamination: unknown setting(s) {unknown}; the fields of "
                                   f"LaminationSettings are {[f.name for f in fields(LaminationSettings)]}")
    seqs = {k: (tuple(v) if isinstance(v, (list, np.ndarray)) else v) for k, v in overrides.items()}
    return replace(settings, **seqs)


def _checks(ham, theta, dirs, s_grid, NQ, NV, epsilon, tol, codes, param_tangents) -> Lamination:
    n = ham.n
    finite = np.all(np.isfinite(NQ), axis=-1)
    # tangent vectors: d/dtheta and (n = 3) d/dangle integrated exactly along each trajectory, d/ds = -X_H
    Qth, dV_th = param_tangents[0][..., :2 * n], param_tangents[0][..., 2 * n]
    # X_H and H at every finite sample, in one pass each
    flat, ok = NQ.reshape(-1, 2 * n), finite.reshape(-1)
    XH = np.full_like(flat, np.nan)
    Hv = np.full(flat.shape[0], np.nan)
    if ok.any():
        XH[ok] = np.array(ham.vector_field_fn.map(int(ok.sum()))(flat[ok].T), dtype=float).T
        Hv[ok] = np.array(ham.H_fn.map(int(ok.sum()))(flat[ok].T), dtype=float).ravel()
    Hv = Hv.reshape(finite.shape)
    Qs = -XH.reshape(NQ.shape)
    tangents = [Qth, Qs] + [t[..., :2 * n] for t in param_tangents[1:]]
    # Jacobian determinant of the projection (x-components), sign changes bound the region
    Jx = np.stack([t[..., :n] for t in tangents[:n]], axis=-1) if len(tangents) >= n else None
    det = np.linalg.det(np.nan_to_num(Jx)) if Jx is not None else np.ones(finite.shape)
    # pointwise accuracy: |H| small and dV = p dx along theta (which also fails where theta under-resolves the sheet)
    pnorm = np.linalg.norm(NQ[..., n:], axis=-1)

    def mismatch(dV, Qa):  # |dV - p . dx| / (|p| |dx|) along one parameter direction
        return np.abs(dV - np.sum(NQ[..., n:] * Qa[..., :n], -1)) / np.maximum(
            pnorm * np.linalg.norm(Qa[..., :n], axis=-1), 1e-300)

    mis = mismatch(dV_th, Qth)
    for t in param_tangents[1:]:  # also along the direction angle
        mis = np.fmax(mis, mismatch(t[..., 2 * n], t[..., :2 * n]))
    Lscale = np.maximum(np.abs(NV), 1e-300)
    accurate = finite & (np.abs(Hv) <= tol * np.maximum(1.0, Lscale)) & ((mis <= tol) | (pnorm < 1e-8))
    valid = np.zeros_like(finite)
    boundary = np.full(finite.shape[:2], s_grid[-1])
    reasons = np.zeros(finite.shape[:2], np.int8)
    for i in range(finite.shape[0]):
        for j in range(finite.shape[1]):
            d = det[i, j]
            good = accurate[i, j]
            ref = np.sign(d[1]) if good[1] else 0.0
            fold = (np.sign(d) != ref) & good
            stop = np.where(~good | fold)[0]
            stop = stop[stop > 0]
            end = stop[0] if stop.size else len(s_grid)
            valid[i, j, :end] = True
            boundary[i, j] = s_grid[end - 1]
            if end < len(s_grid):  # the reason at the first sample outside (see STOP_REASONS)
                c = int(codes[i, j, end])
                reasons[i, j] = {7: 0, 6: 5, 2: 1, 3: 2}.get(c, 3 if fold[end] else 4)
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
                      np.where(valid, om_all, np.nan), reasons, 0, np.where(valid[..., None], Qth, np.nan))
