"""Periodic orbit ``S = {gamma(x0)}`` of the unforced system (eq. (2) [p-orbitParameterization]), by multiple shooting.

Unknowns are ``K`` points ``z_0..z_{K-1}`` on the orbit and the period ``T``; the conditions are that the
flow over ``T/K`` maps each point to the next (cyclically) and the phase condition
``f(z_ref)^T (z_0 - z_ref) = 0`` (a Poincare section through the guess). A damped Newton iteration with
Jacobians from CVODES sensitivities solves them. ``gamma`` is returned as a trigonometric interpolant in
physical time, ``gamma(0) = z_0``, with its Floquet multipliers.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import partial

import casadi as ca
import numpy as np

from ..errors import (IntegrationError, InvalidSettingsError, InvalidSystemError, NonIsolatedOrbitError,
                      OrbitIsEquilibriumError, OrbitNotClosedError)
from .fourier import PeriodicInterpolant, uniform_nodes
from .integrate import DEFAULT_RTOL, cvodes_integrator, failure_reason, integrate, segment_map
from .newton import damped_newton
from .checks import finite_vector, nonnegative_float, positive_float, positive_int, require_instance
from .periodic_qr import product_eigenvalues
from .system import ControlSystem

__all__ = ["PeriodicOrbit", "find_periodic_orbit", "orbit_from_function", "flow_map"]


@dataclass(frozen=True)
class PeriodicOrbit:
    """A periodic orbit of ``z' = f(z)``, parametrised by time: ``gamma(x0 + T) = gamma(x0)``, ``gamma' = f(gamma)``.

    Attributes
    ----------
    system : ControlSystem
        The system whose unforced flow has the orbit.
    period : float
        Physical period ``T``.
    gamma : PeriodicInterpolant
        Trigonometric interpolant of ``gamma`` (values and derivatives).
    floquet_multipliers : numpy.ndarray
        The ``n`` eigenvalues of the monodromy ``D phi_T(gamma(0))``, the trivial one (``~1``) first (periodic QR
        over the shooting segments: accurate also when they span many decades).
    closure_error : float
        The shooting residual: how far the flow over each segment misses the next node (2-norm over all).
    interpolation_error : float
        ``max |gamma'(t) - f(gamma(t))| / max |f|`` at off-node times (accuracy of the interpolant).
    newton_iterations : int
        Newton steps of the shooting.
    cover_note : str
        Non-empty when the guess converged to a multiple cover and the prime period was found instead, or when the
        orbit was found from the cycle the flow from the guess falls onto (the guess did not close, or its period was
        far from the flow's return time).
    """

    system: ControlSystem = field(repr=False)
    period: float
    gamma: PeriodicInterpolant = field(repr=False)
    floquet_multipliers: np.ndarray
    closure_error: float
    interpolation_error: float
    newton_iterations: int
    cover_note: str = ""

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


def flow_map(system: ControlSystem, rtol: float) -> ca.Function:
    """``(z, h) -> (phi_h(z), D_z phi_h(z), d phi_h(z) / dh)``: the unforced flow over a duration ``h`` and its
    derivatives (CVODES in normalised time ``s`` in ``[0, 1]``, ``z' = h f(z)``).

    ``D_z phi_h`` comes from CVODES' forward sensitivities; ``d phi_h / dh = f(phi_h(z))`` is the vector field at the
    end point (the flow's own identity), not a second sensitivity run through ``ca.jacobian``. On the Stuart-Landau
    ring (``benchmarks/run.py``, both sides timed alike) one evaluation is 1.2-1.4 times faster at n = 4 and about
    1.05 times at n = 32, the whole :func:`~orbitlib.core.orbit.find_periodic_orbit` 1.27 and 1.03-1.14 times; the two
    columns differ by 5e-12, the sensitivity's error.

    Parameters
    ----------
    system : ControlSystem
        The system (its drift ``f``).
    rtol : float
        CVODES' relative tolerance.

    Returns
    -------
    casadi.Function
        ``(z, h) -> (phi, D_z phi, d phi / dh)``.
    """
    n = system.n
    z = ca.SX.sym("z", n)
    h = ca.SX.sym("h")
    f_fn, _ = system.functions
    integ = cvodes_integrator("orbit_flow", {"x": z, "p": h, "ode": h * f_fn(z)}, 0.0, 1.0, rtol=rtol)
    zm = ca.MX.sym("z", n)
    hm = ca.MX.sym("h")
    out = integ(x0=zm, p=hm)["xf"]
    return ca.Function("phi", [zm, hm], [out, ca.jacobian(out, zm), f_fn(out)])


def _segment_factors(phi: ca.Function, Z: np.ndarray, T: float, *, max_cond: float = 1e2,
                     max_depth: int = 10, first: np.ndarray | None = None) -> np.ndarray:
    """The monodromy's factors over the shooting segments, each split in halves until it is well conditioned.

    On a strongly attracting (stiff) cycle one segment can contract a direction by ``1e-18`` or more; its variational
    matrix then loses that direction below the sensitivities' absolute accuracy (a computed singular value of exactly
    0), and with it the Floquet multiplier. Halving a segment until its condition number is at most ``max_cond``
    (at most ``max_depth`` times) keeps every factor's smallest singular value resolved (a cycle of rate 30: the
    multiplier ``exp(-60 pi)`` to 8e-9 with ``max_cond = 1e2``, 2e-6 with ``1e6``, 0.4 % unsplit), and the periodic QR
    (:func:`orbitlib.core.periodic_qr.product_eigenvalues`) multiplies them without forming the product.
    ``first`` holds the unsplit segments' matrices when already computed (the shooting's last Jacobian).
    """
    out = []

    def add(z: np.ndarray, h: float, depth: int, J: np.ndarray | None = None) -> None:
        J = np.array(phi(z, h)[1], dtype=float) if J is None else J
        if depth < max_depth and not np.linalg.cond(J) <= max_cond:
            z_mid, J_half = (np.array(v, dtype=float) for v in phi(z, h / 2)[:2])  # one call for both halves' starts
            add(z, h / 2, depth + 1, J_half)
            add(z_mid.reshape(-1), h / 2, depth + 1)
        else:
            out.append(J)

    K = Z.shape[0]
    for j in range(K):
        add(Z[j], T / K, 0, None if first is None else first[j])
    return np.stack(out)


#: CVODES' step budget per segment for the backward run of :func:`find_periodic_orbit`'s first guess once the forward run
#: has given one. Backward in time an attracting orbit repels, and CVODES may grind through its default budget before it
#: fails: 5.4 s at n = 32 and 8.7 s at n = 64 on the Stuart-Landau ring, against 5 ms forward. A whole period takes a
#: few hundred to 2441 steps on the gallery's systems (Van der Pol at mu = 10), in either direction.
BACKWARD_PROBE_STEPS = 10000


def _initial_segments(system: ControlSystem, z_guess: np.ndarray, period: float, K: int, rtol: float) -> np.ndarray:
    """Segment start points from the flow through ``z_guess``, forward or backward in time, whichever returns closer to
    ``z_guess`` after the guessed period (forward for an attracting orbit, backward for a repelling one); the backward
    run gets :data:`BACKWARD_PROBE_STEPS` per segment when the forward one gave a candidate."""
    f_fn = system.functions[0]
    grid = np.linspace(0, period, K + 1)
    size = 1e3 * max(1.0, float(np.max(np.abs(z_guess))))
    errors, candidates = [], []
    for sign in (1.0, -1.0):
        budget = BACKWARD_PROBE_STEPS if candidates else None
        try:
            traj = integrate(lambda z, s=sign: s * f_fn(z), z_guess, grid, rtol=rtol, max_num_steps=budget)
        except IntegrationError as exc:
            errors.append(str(exc).splitlines()[0])
            continue
        if np.max(np.abs(traj)) < size:
            candidates.append((float(np.linalg.norm(traj[-1] - traj[0])), traj if sign > 0 else traj[::-1]))
        else:
            errors.append("the trajectory diverged")
    if candidates:
        return min(candidates, key=lambda c: c[0])[1]
    raise OrbitNotClosedError("the flow through z_guess could not be integrated over the guessed period, forward or "
                              f"backward in time ({'; '.join(errors)}); start closer to the orbit")


def _validated_guess(system: ControlSystem, z_guess, period_guess) -> tuple[np.ndarray, float]:
    if isinstance(period_guess, (bool, np.bool_)):
        raise InvalidSettingsError(f"period_guess must be a positive finite number, got {period_guess!r}")
    try:
        z = np.asarray(z_guess, dtype=float).reshape(-1)
        T = float(period_guess)
    except (TypeError, ValueError) as exc:
        raise InvalidSettingsError(f"z_guess must be {system.n} numbers and period_guess a number ({exc})") from exc
    if z.size != system.n:
        raise InvalidSystemError(f"z_guess must have n = {system.n} entries, got {z.size}")
    if not np.all(np.isfinite(z)):
        raise InvalidSystemError(f"z_guess must be finite, got {z}")
    if not (np.isfinite(T) and T > 0):
        raise InvalidSettingsError(f"period_guess must be a positive finite number, got {period_guess!r}")
    return z, T


def _condition_function(system: ControlSystem, condition) -> ca.Function | None:
    if condition is None:
        return None
    z = ca.SX.sym("z", system.n)
    try:
        value = condition(z)
        c = ca.vertcat(*value) if isinstance(value, (list, tuple)) else ca.vertcat(value)
    except Exception as exc:
        raise InvalidSystemError(f"condition(z) could not be evaluated on CasADi symbols: {exc}") from exc
    if c.shape[1] != 1 or c.shape[0] < 1:
        raise InvalidSystemError(f"condition(z) must return one or more expressions (a column), got shape {c.shape}")
    return ca.Function("condition", [z], [c, ca.jacobian(c, z)])


def section_returns(system: ControlSystem, z_start, horizon: float, *, rtol: float = DEFAULT_RTOL,
                    returns: int = 4, chunk: int = 2000, max_chunks: int = 50) -> tuple[np.ndarray, np.ndarray]:
    """Times and states where the flow from ``z_start`` returns to its Poincare section near ``z_start``.

    The section is the hyperplane ``f(z_start)^T (z - z_start) = 0``, crossed in the flow's direction, within half the
    trajectory's extent of ``z_start`` (so that a non-convex orbit's other crossings are not counted). The flow is
    sampled at a step set by its own time scale (``0.05 / |Df(z_start)|``, at most ``horizon / 200``), in chunks of
    ``chunk`` steps, until ``returns`` returns are found, the horizon is reached or ``max_chunks`` chunks are used;
    the return times are located by linear interpolation and the states integrated to them.

    Parameters
    ----------
    system : ControlSystem
        The system (its unforced flow).
    z_start : array_like
        The start, off any equilibrium.
    horizon : float
        The longest time integrated.
    rtol : float, optional
        CVODES relative tolerance.
    returns : int, optional
        Stop after this many returns.
    chunk, max_chunks : int, optional
        Steps per integration and the bound on their number.

    Returns
    -------
    tuple of numpy.ndarray
        ``(times, states)`` of the returns, shapes ``(k,)`` and ``(k, n)``.

    Raises
    ------
    IntegrationError
        The flow could not be integrated.
    """
    z_start = np.asarray(z_start, dtype=float).reshape(-1)
    f_fn = system.functions[0]
    f0 = system.drift(z_start)
    dt = min(horizon / 200, 0.05 * _time_scale(system, z_start))
    ts, Zs, t0, zc = [np.zeros(1)], [z_start[None]], 0.0, z_start
    found = 0
    for _ in range(max_chunks):
        t = t0 + dt * np.arange(chunk + 1)
        Z = integrate(lambda v: f_fn(v), zc, t - t0, rtol=rtol)
        ts.append(t[1:])
        Zs.append(Z[1:])
        t0, zc = float(t[-1]), Z[-1]
        s = (Z - z_start) @ f0
        found += int(np.count_nonzero((s[:-1] < 0) & (s[1:] >= 0)))
        if found >= returns or t0 >= horizon:
            break
    t, Z = np.concatenate(ts), np.concatenate(Zs)
    s = (Z - z_start) @ f0
    extent = float(np.ptp(Z, axis=0).max())
    idx = np.flatnonzero((s[:-1] < 0) & (s[1:] >= 0))
    idx = idx[np.linalg.norm(Z[idx] - z_start, axis=1) < 0.5 * max(extent, 1e-300)]
    times = t[idx] + (t[idx + 1] - t[idx]) * (-s[idx]) / (s[idx + 1] - s[idx])
    if times.size == 0:
        return times, np.empty((0, system.n))
    states = np.stack([integrate(lambda v: f_fn(v), Z[i], [0.0, tr - t[i]], rtol=rtol)[-1] if tr > t[i] else Z[i]
                       for i, tr in zip(idx, times)])
    return times, states


def _time_scale(system: ControlSystem, z: np.ndarray) -> float:
    """``1 / |Df(z)|``: the flow's own time scale at ``z``."""
    J = np.array(system.drift_jacobian_fn(z), dtype=float)
    return 1.0 / max(float(np.linalg.norm(J, 2)), 1e-300)


def _retry_from_the_cycle(system: ControlSystem, z_guess: np.ndarray, period_guess: float, rtol: float):
    """After a failed shooting: the flow's own return time and a start on the cycle it falls onto, or ``None``.

    Integrates up to six returns to the section (at most ``60 period_guess``) from the guess (an attracting cycle
    draws the state onto itself) and reads the period off the last two; ``None`` when the returns do not settle.
    """
    try:
        times, states = section_returns(system, z_guess, 60.0 * period_guess, rtol=rtol, returns=6)
    except IntegrationError:
        return None
    if times.size < 3:
        return None
    T = float(times[-1] - times[-2])
    if not (np.isfinite(T) and T > 0) or abs(T - float(times[-2] - times[-3])) > 1e-3 * T:
        return None  # the returns have not settled: no attracting cycle here
    return states[-1], T


def _dense(system: ControlSystem, Z: np.ndarray, T: float, per_segment: int, rtol: float) -> tuple:
    """The orbit at ``per_segment`` times in every shooting segment, each integrated from its node."""
    K = Z.shape[0]
    h = T / K
    local = np.linspace(0.0, h, per_segment, endpoint=False)
    f_fn = system.functions[0]
    pts = np.concatenate([integrate(lambda z: f_fn(z), Z[j], np.r_[local, h], rtol=rtol)[:-1] for j in range(K)])
    return np.concatenate([j * h + local for j in range(K)]), pts


def _cover_multiplicity(system: ControlSystem, Z: np.ndarray, T: float, rtol: float) -> int:
    """``k > 1`` if the shooting solution is the ``k``-fold cover of an orbit of period ``T / k`` (its first return to
    ``Z[0]`` comes at ``T / k``), else 1.

    Candidates come from the near returns to ``Z[0]`` on a dense sampling (``k`` = the nearest integers to ``T /
    t_return``: the sampling resolves ``t_return`` only to a step, so for a large ``k`` the ratio is not near an
    integer); each candidate is certified by integrating to ``T / k`` and checking the return to ``Z[0]``.
    """
    t, pts = _dense(system, Z, T, 128, rtol)
    d = np.linalg.norm(pts - Z[0], axis=1)
    amplitude = float(np.ptp(pts, axis=0).max())
    near = np.flatnonzero((d[1:-1] <= d[:-2]) & (d[1:-1] <= d[2:]) & (d[1:-1] < 0.25 * amplitude)) + 1
    h = T / Z.shape[0]
    step = t[1] - t[0]
    tried: set[int] = set()
    for i in near[:8]:
        ratio = T / t[i]
        for k in sorted({int(np.floor(ratio)), int(np.ceil(ratio)), int(round(T / (t[i] + step))),
                         int(round(T / max(t[i] - step, step)))}):
            if k < 2 or k in tried:
                continue
            tried.add(k)
            j = min(int((T / k) // h), Z.shape[0] - 1)  # the node just before T / k
            dt = T / k - j * h
            z_back = integrate(lambda z: system.functions[0](z), Z[j], [0.0, dt], rtol=rtol)[-1] if dt > 0 else Z[j]
            if np.linalg.norm(z_back - Z[0]) < 1e-6 * amplitude:
                return k
    return 1


def find_periodic_orbit(system: ControlSystem, z_guess, period_guess: float, *, segments: int = 8,
                        tol: float = 1e-10, max_iter: int = 40, rtol: float = DEFAULT_RTOL,
                        transient_periods: float = 0.0, samples: int | None = None,
                        condition=None) -> PeriodicOrbit:
    """Find the periodic orbit of ``z' = f(z)`` near ``z_guess`` with period near ``period_guess``.

    Multiple shooting over ``segments`` pieces of the period with a damped Newton iteration
    (:func:`orbitlib.core.newton.damped_newton`). The result is checked: it is not an equilibrium, it is isolated
    (the trivial Floquet multiplier 1 is simple, unless ``condition`` selects a member of a family), and if the
    iteration converged to a ``k``-fold cover of an orbit, the orbit with its prime period is returned (and
    ``cover_note`` says so).

    Parameters
    ----------
    system : ControlSystem
        The system; only ``f`` is used (the unforced dynamics).
    z_guess : array_like
        A state near the orbit.
    period_guess : float
        A guess of the period.
    segments : int, optional
        Number of shooting segments ``K`` (more for strongly unstable orbits).
    tol : float, optional
        Newton tolerance on the shooting residual (relative to the orbit's size).
    max_iter : int, optional
        Bound on the Newton steps.
    rtol : float, optional
        CVODES relative tolerance.
    transient_periods : float, optional
        Integrate this many guessed periods first (useful to fall onto a stable limit cycle).
    samples : int, optional
        Number of samples (odd) of ``gamma`` for its interpolant; chosen adaptively if ``None``.
    condition : callable, optional
        ``c(z)`` (CasADi-compatible, one expression or a list of them): the orbit must satisfy ``c(gamma(0)) = 0``.
        Orbits of a conservative system come in families; conditions such as ``energy(z) - E`` (and, with further
        first integrals or symmetries, one condition for each) select one.

    Returns
    -------
    PeriodicOrbit
        ``gamma`` as a trigonometric interpolant, its period and Floquet multipliers.

    Raises
    ------
    InvalidSystemError, InvalidSettingsError
        ``z_guess`` or ``period_guess`` is malformed (wrong size, NaN, a period that is not positive); or ``f`` or ``g``
        is not finite on the orbit, or ``f`` on the flow from the guess (the message names the state).
    OrbitNotClosedError
        Newton did not close the orbit (the error says by how much).
    OrbitIsEquilibriumError
        The iteration converged to a point with ``f(z) = 0``.
    NonIsolatedOrbitError
        The orbit belongs to a continuous family (the multiplier 1 is not simple): give a ``condition`` or use
        :func:`orbit_from_function`.
    """
    where = "find_periodic_orbit"
    require_instance(system, ControlSystem, "system", where, InvalidSystemError)
    z_guess, period_guess = _validated_guess(system, z_guess, period_guess)
    segments, max_iter = positive_int(segments, "segments", where), positive_int(max_iter, "max_iter", where)
    tol, rtol = positive_float(tol, "tol", where), positive_float(rtol, "rtol", where)
    transient_periods = nonnegative_float(transient_periods, "transient_periods", where)
    if samples is not None:
        samples = positive_int(samples, "samples", where, minimum=3)
    try:
        orbit = _search(system, z_guess, period_guess, condition, transient_periods, rtol,
                        lambda z, T, transient: _shoot(system, z, T, segments, tol, max_iter, rtol, transient, samples,
                                                       condition))
    except (OrbitNotClosedError, OrbitIsEquilibriumError) as exc:
        undefined = _first_undefined_on_path(system, z_guess, period_guess)
        if undefined:
            raise InvalidSystemError(undefined) from exc
        raise
    undefined = _first_undefined_on_orbit(system, orbit.gamma)
    if undefined:
        raise InvalidSystemError(undefined)
    return orbit


def _search(system: ControlSystem, z_guess: np.ndarray, period_guess: float, condition, transient_periods: float,
            rtol: float, shoot) -> PeriodicOrbit:
    """The orbit from the guess, or from the cycle the flow falls onto when the guess's period is far off or shooting
    from the guess does not close (``shoot(z, T, transient)`` does one multiple shooting)."""
    if condition is None and period_guess > 1e3 * _time_scale(system, z_guess):
        # a period of more than a thousand of the flow's own time scales: shooting over it is slow and ill-posed;
        # the flow's return time to its section (if it settles) is the better guess
        retry = _retry_from_the_cycle(system, z_guess, period_guess, rtol)
        if retry is not None and not 0.5 < retry[1] / period_guess < 2.0:
            return _noted(shoot(*retry, 0.0), f"the period guess {period_guess:g} is far from the return time "
                          f"{retry[1]:.6g} of the flow from z_guess to its section; the orbit was found from there")
    try:
        return shoot(z_guess, period_guess, transient_periods)
    except (OrbitNotClosedError, OrbitIsEquilibriumError) as first:
        if condition is not None or getattr(first, "at_the_guess", False):
            raise
        retry = _retry_from_the_cycle(system, z_guess, period_guess, rtol)
        if retry is None:
            raise
        z_cycle, T_flow = retry
        try:
            orbit = shoot(z_cycle, T_flow, 0.0)
        except (OrbitNotClosedError, OrbitIsEquilibriumError):
            err = type(first)(f"{first}. The flow from z_guess falls onto a cycle that returns to its section after "
                              f"T = {T_flow:.6g}, but shooting did not close it either: use more segments")
            err.__dict__.update(first.__dict__)
            raise err from first
        return _noted(orbit, f"shooting from the guess (period {period_guess:g}) did not close; the flow from "
                      f"z_guess falls onto a cycle with return time {T_flow:.6g}, and the orbit was found from there")


def _first_undefined_on_orbit(system: ControlSystem, gamma: PeriodicInterpolant) -> str:
    """Where ``f`` or ``g`` is not finite (or ``g`` has a pole between samples) on the orbit: a sentence, or ``""``.

    Sampled at eight points per harmonic of ``gamma`` (at least 512, at most 16384): a pole of ``g`` hit between
    samples shows as a value more than ``1e8`` times the median of ``|g|`` on the orbit.
    """
    T = gamma.period
    t = np.linspace(0.0, T, int(min(max(8 * gamma.modes + 1, 512), 16384)), endpoint=False)
    Zs = gamma(t)
    f_fn, g_fn = system.functions
    F = np.array(f_fn.map(t.size)(Zs.T), dtype=float).T
    # the map puts the n x m blocks side by side: column j + m * sample
    G = np.moveaxis(np.array(g_fn.map(t.size)(Zs.T), dtype=float).reshape(system.n, system.m, t.size, order="F"), 2, 0)
    for name, vals in (("f", F.reshape(t.size, -1)), ("g", G.reshape(t.size, -1))):
        bad = np.flatnonzero(~np.all(np.isfinite(vals), axis=1))
        if bad.size:
            j = int(bad[0])
            return (f"{name}(z) is not finite at z = {np.array2string(Zs[j], precision=6)} on the orbit (phase x0 = "
                    f"{t[j]:.6g} of T = {T:.6g}): the model is singular there, and so are the moving coordinates "
                    "and the optimal control problem along the orbit")
    size = np.abs(G.reshape(t.size, -1)).max(axis=1)
    median = float(np.median(size))
    if median > 0 and size.max() > 1e8 * median:
        j = int(np.argmax(size))
        return (f"g(z) is nearly singular at z = {np.array2string(Zs[j], precision=6)} on the orbit (phase x0 = "
                f"{t[j]:.6g}): |g| = {size[j]:.3g}, {size[j] / median:.2g} times its median on the orbit (a pole of g "
                "on or next to the orbit)")
    return ""


def _first_undefined_on_path(system: ControlSystem, z_guess: np.ndarray, period: float, steps: int = 2000) -> str:
    """Where ``f`` stops being finite along the flow from ``z_guess`` over ``period`` (fixed-step RK4 probe, only a
    diagnosis for a failed shooting): a sentence, or ``""``."""
    f_fn = system.functions[0]
    h = period / steps
    z = np.array(z_guess, dtype=float)

    def f(x):
        return np.array(f_fn(x), dtype=float).reshape(-1)

    for k in range(steps):
        stages, slopes = [z], [f(z)]
        for c in (0.5, 0.5, 1.0):
            stages.append(z + c * h * slopes[-1])
            slopes.append(f(stages[-1]))
        for zz, ff in zip(stages, slopes):
            if np.all(np.isfinite(zz)) and not np.all(np.isfinite(ff)):
                return (f"f(z) is not finite at z = {np.array2string(zz, precision=6)}, which the flow from z_guess "
                        f"reaches near t = {k * h:.4g}: the model is not defined there (a square root or logarithm of "
                        "a negative number, a division by zero?); define f on the whole region the orbit passes "
                        "through")
        z_next = z + h / 6 * (slopes[0] + 2 * slopes[1] + 2 * slopes[2] + slopes[3])
        if not np.all(np.isfinite(z_next)):
            return ""  # the probe itself diverged (a stiff flow): no conclusion
        z = z_next
    return ""


def _noted(orbit: PeriodicOrbit, note: str) -> PeriodicOrbit:
    """``orbit`` with ``note`` prepended to its ``cover_note``."""
    return replace(orbit, cover_note="; ".join(v for v in (note, orbit.cover_note) if v))


def _shoot(system: ControlSystem, z_guess: np.ndarray, period_guess: float, segments: int, tol: float,
           max_iter: int, rtol: float, transient_periods: float, samples: int | None, condition) -> PeriodicOrbit:
    """The multiple shooting of :func:`find_periodic_orbit` from validated settings (see there)."""
    n = system.n
    cond_fn = _condition_function(system, condition)
    f_ref = _checked_start(system, z_guess, cond_fn)
    K = max(1, int(segments))
    z_guess, f_ref, phi = _after_transient(system, z_guess, period_guess, transient_periods, rtol, f_ref)
    guess = _initial_segments(system, z_guess, period_guess, K, rtol)
    w = np.r_[guess[:K].reshape(-1), period_guess]
    z_ref = z_guess.copy()
    size = max(1.0, float(np.max(np.abs(guess))))
    extra = 1 + (cond_fn.size1_out(0) if cond_fn is not None else 0)
    residual = partial(_closure_residual, phi=segment_map(phi, K, n), f_ref=f_ref, z_ref=z_ref, cond_fn=cond_fn, K=K,
                       n=n, extra=extra)
    try:
        sol = damped_newton(residual, w, tol=tol * size, max_iter=max_iter, admissible=lambda v: v[-1] > 0)
    except (RuntimeError, IntegrationError) as exc:
        raise OrbitNotClosedError(f"shooting failed while integrating from the guess: {failure_reason(exc)}; start "
                                  "closer to the orbit or check the model near it") from exc
    w, r, it = sol.x, sol.residual, sol.iterations
    closure = float(np.linalg.norm(r))
    T = float(w[-1])
    Z = w[:-1].reshape(K, n)
    _diagnose_failure(system, phi, Z, T, closure, it, sol.reason, guess, z_guess, period_guess, size, tol, rtol,
                      cond_fn)
    mu = _isolated_multipliers(phi, Z, T, cond_fn, sol.extra)
    cover = _cover_multiplicity(system, Z, T, rtol)
    if cover > 1:  # a k-fold cover: the prime period is T / k
        prime = find_periodic_orbit(system, Z[0], T / cover, segments=segments, tol=tol, max_iter=max_iter,
                                    rtol=rtol, samples=samples, condition=condition)
        note = (f"the guess (period {period_guess:g}) converged to the {cover}-fold cover of the orbit (period "
                f"{T:.6g}); the orbit with its prime period {prime.period:.6g} is returned")
        return PeriodicOrbit(system, prime.period, prime.gamma, prime.floquet_multipliers, prime.closure_error,
                             prime.interpolation_error, prime.newton_iterations, note)
    gamma, interp_err, T_ref = _checked_sample(system, Z, T, rtol, samples, cond_fn, closure)
    return PeriodicOrbit(system, T_ref, gamma, mu, closure, interp_err, it)


def _checked_start(system: ControlSystem, z_guess: np.ndarray, cond_fn: ca.Function | None) -> np.ndarray:
    """``f(z_guess)``, after checking that the condition is finite at ``z_guess`` and ``z_guess`` is no equilibrium."""
    where = "find_periodic_orbit"
    if cond_fn is not None and not all(np.all(np.isfinite(np.array(v, dtype=float))) for v in cond_fn(z_guess)):
        raise InvalidSettingsError(f"{where}: condition(z) or its derivative is not finite at z_guess = "
                                   f"{np.array2string(z_guess, precision=4)}; give a condition defined there")
    f_ref = system.drift(z_guess)
    if np.linalg.norm(f_ref) < 1e-12 * max(1.0, np.linalg.norm(z_guess)):
        exc = OrbitIsEquilibriumError(f"z_guess = {z_guess} is an equilibrium (f(z_guess) = 0); start on the orbit")
        exc.at_the_guess = True  # nothing to retry from
        raise exc
    return f_ref


def _after_transient(system: ControlSystem, z_guess: np.ndarray, period_guess: float, transient_periods: float,
                     rtol: float, f_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray, ca.Function]:
    """The start ``z_guess`` and ``f(z_guess)`` after the transient, and the flow function ``(z, h) -> phi_h(z)``."""
    try:
        if transient_periods > 0:
            z_guess = integrate(lambda z: system.functions[0](z), z_guess,
                                [0.0, transient_periods * period_guess], rtol=rtol)[-1]
            f_ref = system.drift(z_guess)
        phi = flow_map(system, rtol)
    except IntegrationError as exc:
        raise OrbitNotClosedError(f"the flow from z_guess could not be integrated over the transient: {exc}") from exc
    return z_guess, f_ref, phi


def _closure_residual(w: np.ndarray, *, phi: ca.Function, f_ref: np.ndarray, z_ref: np.ndarray,
                      cond_fn: ca.Function | None, K: int, n: int, extra: int
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Residual and Jacobian of the shooting: ``phi_{T/K}(z_j) - z_{j+1}`` (cyclic), the phase condition, ``c(z_0)``;
    ``phi`` is the flow map mapped over the ``K`` segments (:func:`~orbitlib.core.integrate.segment_map`). The segments'
    variational matrices ``D phi`` come third."""
    Z = w[:-1].reshape(K, n)
    T = w[-1]
    r = np.empty(K * n + extra)
    Jac = np.zeros((K * n + extra, K * n + 1))
    ends, jac, dhs = (np.array(o, dtype=float) for o in phi(Z.T, np.full((1, K), T / K)))
    blocks = jac.reshape(n, K, n).transpose(1, 0, 2)  # segment j's n x n matrix is columns j n .. (j + 1) n
    for j in range(K):
        nxt = (j + 1) % K
        r[j * n:(j + 1) * n] = ends[:, j] - Z[nxt]
        Jac[j * n:(j + 1) * n, j * n:(j + 1) * n] += blocks[j]
        Jac[j * n:(j + 1) * n, nxt * n:(nxt + 1) * n] -= np.eye(n)
        Jac[j * n:(j + 1) * n, -1] = dhs[:, j] / K
    r[K * n] = f_ref @ (Z[0] - z_ref)
    Jac[K * n, :n] = f_ref
    if cond_fn is not None:
        c, dc = (np.array(v, dtype=float) for v in cond_fn(Z[0]))
        nc = cond_fn.size1_out(0)
        r[K * n + 1:], Jac[K * n + 1:, :n] = c.reshape(-1), dc.reshape(nc, n)
    return r, Jac, blocks


def _diagnose_failure(system: ControlSystem, phi: ca.Function, Z: np.ndarray, T: float, closure: float, it: int,
                      reason: str, guess: np.ndarray, z_guess: np.ndarray, period_guess: float, size: float,
                      tol: float, rtol: float, cond_fn: ca.Function | None) -> None:
    """Raise the typed error of a shooting that did not close, collapsed to an equilibrium or a period that shrank.

    ``NonIsolatedOrbitError`` for a conservative flow, ``OrbitNotClosedError`` for a residual that stayed large or a
    period that shrank to a fixed point of the flow, ``OrbitIsEquilibriumError`` for nodes on an equilibrium; returns
    nothing when the shooting solution ``(Z, T)`` is a closed, moving orbit.
    """
    amplitude, guess_amplitude = float(np.ptp(Z, axis=0).max()), float(np.ptp(guess, axis=0).max())
    collapsed = amplitude < 1e-6 * max(guess_amplitude, 1e-300) or amplitude < 1e-6 * size
    failed = not np.isfinite(closure) or closure > max(tol * size, 1e-8 * size)
    moved = guess_amplitude > 1e-3 * size  # over a tiny guessed period every flow map is near the identity
    if (collapsed or failed) and cond_fn is None and moved and _conservative(phi, z_guess, period_guess):
        raise NonIsolatedOrbitError(
            f"no isolated periodic orbit near z_guess = {np.array2string(z_guess, precision=4)}: the flow's "
            "multipliers over the guessed period all lie on the unit circle (a conservative system), whose orbits "
            "come in continuous families that shooting cannot single out. Select one with "
            "find_periodic_orbit(..., condition=lambda z: <first integral>(z) - <value>) or give it in closed form "
            "with orbitlib.core.orbit.orbit_from_function")
    if failed:
        raise OrbitNotClosedError(
            f"no periodic orbit found near z_guess = {np.array2string(z_guess, precision=4)} with period near "
            f"{period_guess:g}: after {it} Newton steps ({reason}) the orbit still misses closing by "
            f"{closure:.3g} (improve the guess, use more segments, or a transient to fall onto a stable cycle)",
            closure)
    speeds = [np.linalg.norm(system.drift(z)) for z in Z]
    moving = min(speeds) > 1e-8 * size  # the flow moves at every node
    if collapsed and moving and T >= 1e-3 * period_guess:
        # the nodes coincide on a moving state: T / K is a period, the nodes alias a cover (K divides k); the dense
        # orbit tells a cover from a period that shrank to a fixed point of the flow
        collapsed = float(np.ptp(_dense(system, Z, T, 32, rtol)[1], axis=0).max()) < 1e-6 * size
    if T < 1e-3 * period_guess or (collapsed and moving):
        raise OrbitNotClosedError(f"no periodic orbit with a period near {period_guess:g}: the shooting's period "
                                  f"shrank to {T:.3g} (a fixed point of the flow over no time); improve the guess",
                                  closure)
    if collapsed or min(speeds) < 1e-8 * size:
        raise OrbitIsEquilibriumError(
            f"shooting converged to an equilibrium near {np.array2string(Z[0], precision=4)} (|f| = "
            f"{min(speeds):.2g}, amplitude {amplitude:.2g} from {guess_amplitude:.2g}); start closer to the periodic "
            "orbit")


def _isolated_multipliers(phi: ca.Function, Z: np.ndarray, T: float, cond_fn: ca.Function | None,
                          first: np.ndarray | None = None) -> np.ndarray:
    """The Floquet multipliers (eigenvalues of the monodromy), checked for a simple multiplier 1 without a condition;
    ``first``: the segments' variational matrices at ``(Z, T)`` when already computed."""
    factors = _segment_factors(phi, Z, T, first=first)
    mu = _floquet(factors)
    unit = int(np.sum(np.abs(mu - 1.0) < 1e-6))
    if cond_fn is None and unit > 1:
        raise NonIsolatedOrbitError(
            f"the orbit through {np.array2string(Z[0], precision=4)} (period {T:.6g}) is not isolated: its Floquet "
            f"multiplier 1 has multiplicity {unit} ({np.array2string(mu, precision=6)}), so it belongs to a continuous "
            "family of orbits (a conservative system?) and shooting cannot single one out. Select a member with "
            "find_periodic_orbit(..., condition=lambda z: <first integral>(z) - <value>) or give it in closed form "
            "with orbitlib.core.orbit.orbit_from_function", mu)
    return mu


def _checked_sample(system: ControlSystem, Z: np.ndarray, T: float, rtol: float, samples: int | None,
                    cond_fn: ca.Function | None, closure: float):
    """``(gamma, interpolation error, period)`` of ``_sample_orbit``, raising if its period moved from ``T``."""
    try:
        gamma, interp_err, T_ref = _sample_orbit(system, Z, T, rtol, samples, cond_fn)
    except (IntegrationError, np.linalg.LinAlgError, ValueError) as exc:
        raise OrbitNotClosedError(f"the orbit (period {T:.10g}) could not be sampled accurately ({exc}); use more "
                                  "segments or samples", closure) from exc
    if not (np.isfinite(T_ref) and abs(T_ref - T) <= 1e-6 * T):
        raise OrbitNotClosedError(f"the orbit's Fourier refinement moved the period from {T:.10g} to {T_ref:.10g}: "
                                  "it could not be sampled accurately (use more segments or samples)", closure)
    return gamma, interp_err, T_ref


def _conservative(phi: ca.Function, z: np.ndarray, T: float, tol: float = 1e-6) -> bool:
    """Whether every multiplier of the flow map over ``T`` from ``z`` lies on the unit circle (volume- and, in the
    plane, area-preserving flows: orbits in families)."""
    try:
        J = np.array(phi(z, T)[1], dtype=float)
    except RuntimeError:
        return False
    if not np.all(np.isfinite(J)):
        return False
    moduli = np.abs(np.linalg.eigvals(J))
    return bool(np.all(moduli > 0) and np.all(np.abs(np.log(moduli)) < tol))


def _floquet(factors: np.ndarray) -> np.ndarray:
    """Floquet multipliers from the segment Jacobians (periodic QR: exact at any spread), the trivial one first."""
    mu = product_eigenvalues(factors).values
    return mu[np.argsort(np.abs(mu - 1.0))]


def spectral_differentiation_matrix(count: int) -> np.ndarray:
    """Fourier differentiation matrix on ``count`` (odd) equispaced nodes of ``[0, 2 pi)`` (Trefethen, ch. 3)."""
    j = np.arange(count)
    diff = j[:, None] - j[None, :]
    with np.errstate(divide="ignore"):
        D = 0.5 * (-1.0) ** diff / np.sin(np.pi * diff / count)
    D[diff == 0] = 0.0
    return D


def _refine_spectral(system: ControlSystem, samples: np.ndarray, T: float, z_ref: np.ndarray, f_ref: np.ndarray,
                     max_iter: int = 8, cond_fn: ca.Function | None = None) -> tuple[np.ndarray, float]:
    """Newton on the Fourier collocation equations ``(2 pi / T) D gamma = f(gamma)`` plus the phase condition.

    The interpolant through the refined samples satisfies ``gamma' = f(gamma)`` exactly at the nodes, so its
    accuracy is set by the Fourier truncation alone (not by the integrator's noise). The conditions ``c(gamma(0))
    = 0`` that select a member of a family (``cond_fn``) are kept, so the refinement cannot slide along the family.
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
        if cond_fn is not None:
            c, dc = (np.array(v, dtype=float) for v in cond_fn(g[0]))
            r = np.concatenate([r, c.reshape(-1)])
        if np.max(np.abs(r)) < 1e-13 * max(1.0, np.max(np.abs(fv))):
            break
        Jac = np.zeros((r.size, N * n + 1))
        Jac[:N * n, :N * n] = w * np.kron(D, np.eye(n))
        for i in range(N):
            Jac[i * n:(i + 1) * n, i * n:(i + 1) * n] -= Jv[i]
        Jac[:N * n, -1] = (-(2 * np.pi / T**2) * (D @ g)).reshape(-1)
        Jac[N * n, :n] = f_ref
        if cond_fn is not None:
            Jac[N * n + 1:, :n] = dc.reshape(-1, n)
        # least squares: for an orbit in a continuous family (not isolated) the Jacobian is singular
        try:
            step = np.linalg.solve(Jac, -r) if Jac.shape[0] == Jac.shape[1] else np.linalg.lstsq(Jac, -r, rcond=None)[0]
        except np.linalg.LinAlgError:
            step = np.linalg.lstsq(Jac, -r, rcond=None)[0]
        if not np.all(np.isfinite(step)):
            return g, float("nan")
        g = g + step[:-1].reshape(N, n)
        T = T + step[-1]
    return g, float(T)


MAX_SAMPLES = 4200  # the bound on the samples of an orbit's interpolant (the last doubling reaches 2000-4100)


def _sample_orbit(system: ControlSystem, Z: np.ndarray, T: float, rtol: float, samples: int | None,
                  cond_fn: ca.Function | None = None):
    """Trigonometric interpolant of the orbit through the shooting nodes ``Z``, refined by Fourier collocation.

    Each sample is integrated from the shooting node just before it (never over more than one segment), so a
    repelling or saddle-type orbit is sampled as accurately as an attracting one. The number of samples doubles
    until the top quarter of the harmonics is negligible (or ``samples`` is given); at each count the samples are
    refined by Fourier collocation, kept only where that converges (an unresolved grid can throw it off).
    """
    f_fn = system.functions[0]
    z0 = Z[0]
    f_ref = system.drift(z0)
    K = Z.shape[0]
    h = T / K
    count = samples or 33
    while True:
        count += 1 - count % 2
        t = uniform_nodes(T, count)
        seg = np.minimum((t / h).astype(int), K - 1)
        traj = np.empty((count, system.n))
        for j in range(K):
            idx = np.flatnonzero(seg == j)
            if idx.size:
                local = t[idx] - j * h
                times = np.r_[0.0, local[local > 0]]  # the node itself is the first output of the integration
                out = integrate(lambda z: f_fn(z), Z[j], times, rtol=rtol) if times.size > 1 else Z[j][None]
                traj[idx] = out[1:] if local[0] > 0 else out
        refined, T_ref = _refine_spectral(system, traj, T, z0, f_ref, cond_fn=cond_fn)
        converged = bool(np.isfinite(T_ref) and abs(T_ref - T) <= 1e-6 * T)
        # an under-resolved grid (a relaxation oscillation on 33 nodes) can throw the refinement off: then the
        # integrated samples stand, the shooting's period is kept, and the grid is refined
        gamma = PeriodicInterpolant.from_samples(refined, T_ref) if converged else \
            PeriodicInterpolant.from_samples(traj, T)
        if samples is not None or (converged and gamma.tail_ratio() < 1e-13) or 2 * count + 1 > MAX_SAMPLES:
            break
        count = 2 * count + 1
    T_ref = T_ref if converged else float("nan")
    mid = uniform_nodes(T, count) + 0.5 * T / count
    g = gamma(mid)
    fg = np.stack([system.drift(v) for v in g])
    err = float(np.max(np.abs(gamma(mid, derivative=1) - fg)) / max(1e-300, np.max(np.abs(fg))))
    return gamma, err, T_ref


def orbit_from_function(system: ControlSystem, gamma, period: float, *, samples: int = 65, tol: float = 1e-9,
                        rtol: float = DEFAULT_RTOL) -> PeriodicOrbit:
    """A known orbit ``gamma(t)`` (numpy callable, period ``period``) checked against ``z' = f(z)``.

    For orbits that shooting cannot isolate (members of a continuous family, e.g. the mass-spring's energy
    levels).

    Parameters
    ----------
    system : ControlSystem
        The system.
    gamma : callable
        ``gamma(t)`` returning the ``n`` coordinates of the orbit at the time ``t`` (floats).
    period : float
        The period ``T``.
    samples : int, optional
        Number of interpolation nodes (made odd).
    tol : float, optional
        Tolerance on the closure error and on ``max |gamma' - f(gamma)| / max |f|``.
    rtol : float, optional
        Relative tolerance of the monodromy integration.

    Returns
    -------
    PeriodicOrbit
        The orbit with its Floquet multipliers.

    Raises
    ------
    InvalidSystemError
        ``gamma(t)`` does not return ``n`` finite numbers.
    InvalidSettingsError
        ``period``, ``samples``, ``tol`` or ``rtol`` is not a positive number (``samples`` an integer >= 3).
    OrbitNotClosedError
        ``gamma`` is not periodic or ``gamma' != f(gamma)``.
    IntegrationError
        The variational equation could not be integrated.
    """
    where = "orbit_from_function"
    require_instance(system, ControlSystem, "system", where, InvalidSystemError)
    period, tol, rtol = (positive_float(v, k, where) for v, k in ((period, "period"), (tol, "tol"), (rtol, "rtol")))
    samples = positive_int(samples, "samples", where, minimum=3)
    samples += 1 - samples % 2
    t = uniform_nodes(period, samples)
    pts = np.stack([finite_vector(gamma(tj), system.n, f"gamma({tj:.4g})", where, InvalidSystemError) for tj in t])
    closure = float(np.linalg.norm(np.asarray(gamma(period), dtype=float).reshape(-1) - pts[0]))
    interp = PeriodicInterpolant.from_samples(pts, period)
    mid = t + 0.5 * period / samples
    fg = np.stack([system.drift(v) for v in interp(mid)])
    err = float(np.max(np.abs(interp(mid, derivative=1) - fg)) / max(1e-300, np.max(np.abs(fg))))
    if closure > tol * max(1.0, np.max(np.abs(pts))) or err > tol:
        raise OrbitNotClosedError(f"gamma is not a periodic orbit of f with period {period:g}: closure error "
                                  f"{closure:.3g}, max |gamma' - f(gamma)| / max|f| = {err:.3g}", closure)
    undefined = _first_undefined_on_orbit(system, interp)  # before the monodromy is integrated through it
    if undefined:
        raise InvalidSystemError(undefined)
    tsym = ca.SX.sym("t")
    A_t = ca.Function("A_t", [tsym], [system.drift_jacobian_fn(interp.casadi(tsym))])
    from .integrate import segment_transition_matrices

    mono = segment_transition_matrices(A_t, period, 16, rtol=rtol).monodromy()
    mu = np.linalg.eigvals(mono)
    mu = mu[np.argsort(np.abs(mu - 1.0))]
    return PeriodicOrbit(system, float(period), interp, mu, closure, err, 0)
