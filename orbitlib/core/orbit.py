"""Periodic orbit ``S = {gamma(x0)}`` of the unforced system (eq. p-orbitParameterization), by multiple shooting.

Unknowns are ``K`` points ``z_0..z_{K-1}`` on the orbit and the period ``T``; the conditions are that the
flow over ``T/K`` maps each point to the next (cyclically) and the phase condition
``f(z_ref)^T (z_0 - z_ref) = 0`` (a Poincare section through the guess). A damped Newton iteration with
Jacobians from CVODES sensitivities solves them. ``gamma`` is returned as a trigonometric interpolant in
physical time, ``gamma(0) = z_0``, with its Floquet multipliers.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..errors import IntegrationError, OrbitIsEquilibriumError, OrbitNotClosedError
from .fourier import PeriodicInterpolant, uniform_nodes
from .integrate import DEFAULT_RTOL, _options, integrate
from .newton import damped_newton
from .system import ControlSystem

__all__ = ["PeriodicOrbit", "find_periodic_orbit", "orbit_from_function"]


@dataclass(frozen=True)
class PeriodicOrbit:
    """A periodic orbit of ``z' = f(z)``, parametrised by time: ``gamma(x0 + T) = gamma(x0)``, ``gamma' = f(gamma)``.

    Attributes
    ----------
    period:
        Physical period ``T``.
    gamma:
        Trigonometric interpolant of ``gamma`` (values and derivatives).
    floquet_multipliers:
        The ``n`` eigenvalues of the monodromy ``D phi_T(gamma(0))``, the trivial one (``~1``) first.
    closure_error:
        ``|phi_T(gamma(0)) - gamma(0)|``.
    interpolation_error:
        ``max |gamma'(t) - f(gamma(t))| / max |f|`` at off-node times (accuracy of the interpolant).
    """

    system: ControlSystem = field(repr=False)
    period: float
    gamma: PeriodicInterpolant = field(repr=False)
    floquet_multipliers: np.ndarray
    closure_error: float
    interpolation_error: float
    newton_iterations: int

    @property
    def z0(self) -> np.ndarray:
        """``gamma(0)``."""
        return self.gamma(0.0)

    def __call__(self, x0) -> np.ndarray:
        """``gamma(x0)``."""
        return self.gamma(x0)

    @property
    def trivial_multiplier_error(self) -> float:
        """``|mu_0 - 1|`` for the trivial Floquet multiplier (along the flow)."""
        return float(abs(self.floquet_multipliers[0] - 1.0))


def _flow_function(system: ControlSystem, rtol: float) -> ca.Function:
    """``(z, h) -> phi_h(z)``: the unforced flow over duration ``h`` (normalised time in [0, 1])."""
    n = system.n
    z = ca.SX.sym("z", n)
    h = ca.SX.sym("h")
    f_fn, _ = system.functions
    integ = ca.integrator("orbit_flow", "cvodes", {"x": z, "p": h, "ode": h * f_fn(z)}, 0.0, 1.0, _options(rtol, None))
    zm = ca.MX.sym("z", n)
    hm = ca.MX.sym("h")
    out = integ(x0=zm, p=hm)["xf"]
    return ca.Function("phi", [zm, hm], [out, ca.jacobian(out, zm), ca.jacobian(out, hm)])


def _initial_segments(system: ControlSystem, z_guess: np.ndarray, period: float, K: int, rtol: float) -> np.ndarray:
    """Segment start points from the flow through ``z_guess``: forward, or backward in time for a repelling orbit."""
    f_fn = system.functions[0]
    grid = np.linspace(0, period, K + 1)
    size = 1e3 * max(1.0, float(np.max(np.abs(z_guess))))
    errors = []
    for sign in (1.0, -1.0):
        try:
            traj = integrate(lambda z, s=sign: s * f_fn(z), z_guess, grid, rtol=rtol)
        except IntegrationError as exc:
            errors.append(str(exc).splitlines()[0])
            continue
        if np.max(np.abs(traj)) < size:
            return traj if sign > 0 else traj[::-1]
        errors.append("the trajectory diverged")
    raise OrbitNotClosedError("the flow through z_guess could not be integrated over the guessed period, forward or "
                              f"backward in time ({'; '.join(errors)}); start closer to the orbit")


def find_periodic_orbit(system: ControlSystem, z_guess, period_guess: float, *, segments: int = 8,
                        tol: float = 1e-10, max_iter: int = 40, rtol: float = DEFAULT_RTOL,
                        transient_periods: float = 0.0, samples: int | None = None) -> PeriodicOrbit:
    """Find the periodic orbit of ``z' = f(z)`` near ``z_guess`` with period near ``period_guess``.

    Parameters
    ----------
    segments:
        Number of shooting segments ``K`` (more for strongly unstable orbits).
    tol:
        Newton tolerance on the shooting residual (relative to the orbit's size).
    transient_periods:
        Integrate this many guessed periods first (useful to fall onto a stable limit cycle).
    samples:
        Number of samples (odd) of ``gamma`` for its interpolant; chosen adaptively if ``None``.

    Raises
    ------
    OrbitNotClosedError
        Newton did not close the orbit (the error says by how much).
    OrbitIsEquilibriumError
        The iteration converged to a point with ``f(z) = 0``.
    """
    n = system.n
    z_guess = np.asarray(z_guess, dtype=float).reshape(-1)
    if z_guess.size != n:
        raise ValueError(f"z_guess must have {n} entries, got {z_guess.size}")
    if not (np.isfinite(period_guess) and period_guess > 0):
        raise ValueError(f"period_guess must be a positive number, got {period_guess}")
    f_ref = system.drift(z_guess)
    if np.linalg.norm(f_ref) < 1e-12 * max(1.0, np.linalg.norm(z_guess)):
        raise OrbitIsEquilibriumError(f"z_guess = {z_guess} is an equilibrium (f(z_guess) = 0); start on the orbit")
    try:
        if transient_periods > 0:
            z_guess = integrate(lambda z: system.functions[0](z), z_guess,
                                [0.0, transient_periods * period_guess], rtol=rtol)[-1]
            f_ref = system.drift(z_guess)
        K = max(1, int(segments))
        phi = _flow_function(system, rtol)
    except IntegrationError as exc:
        raise OrbitNotClosedError(f"the flow from z_guess could not be integrated over the transient: {exc}") from exc
    guess = _initial_segments(system, z_guess, period_guess, K, rtol)
    w = np.r_[guess[:K].reshape(-1), period_guess]
    z_ref = z_guess.copy()
    size = max(1.0, float(np.max(np.abs(guess))))

    def residual(w):
        Z = w[:-1].reshape(K, n)
        T = w[-1]
        r = np.empty(K * n + 1)
        Jac = np.zeros((K * n + 1, K * n + 1))
        for j in range(K):
            out = phi(Z[j], T / K)
            zj, dz, dh = (np.array(o, dtype=float) for o in out)
            nxt = (j + 1) % K
            r[j * n:(j + 1) * n] = zj.reshape(-1) - Z[nxt]
            Jac[j * n:(j + 1) * n, j * n:(j + 1) * n] += dz
            Jac[j * n:(j + 1) * n, nxt * n:(nxt + 1) * n] -= np.eye(n)
            Jac[j * n:(j + 1) * n, -1] = dh.reshape(-1) / K
        r[-1] = f_ref @ (Z[0] - z_ref)
        Jac[-1, :n] = f_ref
        return r, Jac

    try:
        sol = damped_newton(residual, w, tol=tol * size, max_iter=max_iter, admissible=lambda v: v[-1] > 0)
    except (RuntimeError, IntegrationError) as exc:
        raise OrbitNotClosedError(f"shooting failed while integrating: {exc}") from exc
    w, r, it = sol.x, sol.residual, sol.iterations
    closure = float(np.linalg.norm(r))
    T = float(w[-1])
    Z = w[:-1].reshape(K, n)
    if not np.isfinite(closure) or closure > max(tol * size, 1e-8 * size):
        raise OrbitNotClosedError(
            f"no periodic orbit found near z_guess = {np.array2string(z_guess, precision=4)} with period near "
            f"{period_guess:g}: after {it} Newton steps the orbit still misses closing by {closure:.3g} "
            "(improve the guess, use more segments, or a transient to fall onto a stable cycle)", closure)
    speeds = [np.linalg.norm(system.drift(z)) for z in Z]
    if min(speeds) < 1e-8 * size or np.ptp(Z, axis=0).max() < 1e-8 * size:
        raise OrbitIsEquilibriumError(
            f"shooting converged to an equilibrium near {Z[0]} (|f| = {min(speeds):.2g}); start closer to the periodic "
            "orbit. If the orbit belongs to a continuous family (a conservative oscillator), it is not isolated and "
            "shooting cannot single it out: build it with orbitlib.core.orbit.orbit_from_function")
    # monodromy and samples
    mono = np.eye(n)
    for j in range(K):
        mono = np.array(phi(Z[j], T / K)[1], dtype=float) @ mono
    mu = np.linalg.eigvals(mono)
    mu = mu[np.argsort(np.abs(mu - 1.0))]
    gamma, interp_err, T = _sample_orbit(system, Z[0], T, rtol, samples)
    end = integrate(lambda z: system.functions[0](z), Z[0], [0.0, T], rtol=rtol)[-1]
    return PeriodicOrbit(system, T, gamma, mu, float(np.linalg.norm(end - Z[0])), interp_err, it)


def spectral_differentiation_matrix(count: int) -> np.ndarray:
    """Fourier differentiation matrix on ``count`` (odd) equispaced nodes of ``[0, 2 pi)`` (Trefethen, ch. 3)."""
    j = np.arange(count)
    diff = j[:, None] - j[None, :]
    with np.errstate(divide="ignore"):
        D = 0.5 * (-1.0) ** diff / np.sin(np.pi * diff / count)
    D[diff == 0] = 0.0
    return D


def _refine_spectral(system: ControlSystem, samples: np.ndarray, T: float, z_ref: np.ndarray, f_ref: np.ndarray,
                     max_iter: int = 8) -> tuple[np.ndarray, float]:
    """Newton on the Fourier collocation equations ``(2 pi / T) D gamma = f(gamma)`` plus the phase condition.

    The interpolant through the refined samples satisfies ``gamma' = f(gamma)`` exactly at the nodes, so its
    accuracy is set by the Fourier truncation alone (not by the integrator's noise).
    """
    N, n = samples.shape
    D = spectral_differentiation_matrix(N)
    z = ca.SX.sym("z", n)
    f_fn = system.functions[0]
    jac = ca.Function("Df", [z], [f_fn(z), ca.jacobian(f_fn(z), z)]).map(N)
    g = samples.copy()
    # shift the phase condition to the first node
    for _ in range(max_iter):
        fv, Jv = (np.array(v, dtype=float) for v in jac(g.T))
        fv = fv.T  # (N, n)
        Jv = Jv.reshape(n, N, n).transpose(1, 0, 2)  # (N, n, n)
        w = 2 * np.pi / T
        r = np.concatenate([(w * (D @ g) - fv).reshape(-1), [f_ref @ (g[0] - z_ref)]])
        if np.max(np.abs(r)) < 1e-13 * max(1.0, np.max(np.abs(fv))):
            break
        Jac = np.zeros((N * n + 1, N * n + 1))
        Jac[:N * n, :N * n] = w * np.kron(D, np.eye(n))
        for i in range(N):
            Jac[i * n:(i + 1) * n, i * n:(i + 1) * n] -= Jv[i]
        Jac[:N * n, -1] = (-(2 * np.pi / T**2) * (D @ g)).reshape(-1)
        Jac[-1, :n] = f_ref
        # least squares: for an orbit in a continuous family (not isolated) the Jacobian is singular
        step = np.linalg.lstsq(Jac, -r, rcond=None)[0]
        g = g + step[:-1].reshape(N, n)
        T = T + step[-1]
    return g, float(T)


def _sample_orbit(system: ControlSystem, z0: np.ndarray, T: float, rtol: float, samples: int | None):
    """Trigonometric interpolant of the orbit through ``z0``, refined by Fourier collocation, with its error.

    The number of samples doubles until the top quarter of the harmonics is negligible (or ``samples`` is given).
    """
    f_fn = system.functions[0]
    f_ref = system.drift(z0)
    count = samples or 33
    while True:
        count += 1 - count % 2
        t = uniform_nodes(T, count)
        traj = integrate(lambda z: f_fn(z), z0, np.r_[t, T], rtol=rtol)[:-1]
        traj, T = _refine_spectral(system, traj, T, z0, f_ref)
        gamma = PeriodicInterpolant.from_samples(traj, T)
        if samples is not None or gamma.tail_ratio() < 1e-13 or count > 2000:
            break
        count = 2 * count + 1
    mid = uniform_nodes(T, count) + 0.5 * T / count
    g = gamma(mid)
    fg = np.stack([system.drift(v) for v in g])
    err = float(np.max(np.abs(gamma(mid, derivative=1) - fg)) / max(1e-300, np.max(np.abs(fg))))
    return gamma, err, T


def orbit_from_function(system: ControlSystem, gamma, period: float, *, samples: int = 65, tol: float = 1e-9,
                        rtol: float = DEFAULT_RTOL) -> PeriodicOrbit:
    """A known orbit ``gamma(t)`` (numpy callable, period ``period``) checked against ``z' = f(z)``.

    For orbits that shooting cannot isolate (members of a continuous family, e.g. the mass-spring's energy
    levels). Raises :class:`~orbitlib.errors.OrbitNotClosedError` if ``gamma`` is not periodic or ``gamma' != f(gamma)``.
    """
    samples += 1 - samples % 2
    t = uniform_nodes(period, samples)
    pts = np.stack([np.asarray(gamma(tj), dtype=float).reshape(-1) for tj in t])
    if pts.shape[1] != system.n:
        raise ValueError(f"gamma(t) must have {system.n} entries, got {pts.shape[1]}")
    closure = float(np.linalg.norm(np.asarray(gamma(period), dtype=float).reshape(-1) - pts[0]))
    interp = PeriodicInterpolant.from_samples(pts, period)
    mid = t + 0.5 * period / samples
    fg = np.stack([system.drift(v) for v in interp(mid)])
    err = float(np.max(np.abs(interp(mid, derivative=1) - fg)) / max(1e-300, np.max(np.abs(fg))))
    if closure > tol * max(1.0, np.max(np.abs(pts))) or err > tol:
        raise OrbitNotClosedError(f"gamma is not a periodic orbit of f with period {period:g}: closure error "
                                  f"{closure:.3g}, max |gamma' - f(gamma)| / max|f| = {err:.3g}", closure)
    z = ca.SX.sym("z", system.n)
    f_fn = system.functions[0]
    jac = ca.Function("Df", [z], [ca.jacobian(f_fn(z), z)])
    lin = ca.Function("A", [z], [jac(z)])
    tsym = ca.SX.sym("t")
    A_t = ca.Function("A_t", [tsym], [lin(interp.casadi(tsym))])
    from .integrate import segment_transition_matrices

    mono = segment_transition_matrices(A_t, period, 16, rtol=rtol).monodromy()
    mu = np.linalg.eigvals(mono)
    mu = mu[np.argsort(np.abs(mu - 1.0))]
    return PeriodicOrbit(system, float(period), interp, mu, closure, err, 0)
