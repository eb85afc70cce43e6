"""Hybrid control systems with impacts and their periodic orbits (the outlook of Beck & Sakamoto, Section 7).

A hybrid system flows by ``z' = f(z) + g(z) u`` (eq. (1) [controlSys]) while ``guard(z) > 0``; where ``guard``
falls to 0 (with ``Dguard f < 0``) the state jumps, ``z+ = reset(z-)``. A hybrid periodic orbit of the unforced
system has one impact per period here (a k-impact orbit is the same orbit of the k-th iterate, see
:func:`find_hybrid_orbit`): it starts just after the impact at ``z0 = z(0+)``, flows for the time ``T`` to the guard
and is reset to ``z0``.

* :class:`HybridSystem`: the flow, the guard and the reset, compiled from CasADi expressions;
* :func:`find_hybrid_orbit`: Newton on ``(z0, T)`` with the impact time as an unknown of the shooting, so no
  integrator's event detection enters the orbit's accuracy;
* :func:`saltation_matrix`: ``Xi = DR + (f+ - DR f-) Dguard / (Dguard f-)`` from the expressions (Aizerman &
  Gantmacher 1958; Kong, Payne, Zhu & Johnson, Proc. IEEE 112(6), 2024), the exact identity ``Xi f- = f+``;
* :class:`HybridOrbit` with the monodromy ``M = Xi Phi(T-, 0+)``, whose eigenvalues are the trivial 1
  (eigenvector ``f+``) and the multipliers of the Poincare map.

Conventions (:mod:`orbitlib.core.conventions`): physical time; the phase ``x0`` runs from ``0+`` just after the
impact to ``T-`` just before the next one.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property, partial
from typing import Callable

import casadi as ca
import numpy as np

from ..errors import (GrazingImpactError, ImpactError, IntegrationError, InvalidSystemError, MultiplierAccuracyError,
                      OrbitNotClosedError, ZenoError)
from ..tools.interrupt import interruptible
from .checks import finite_vector, positive_float, positive_int, require_instance
from .expressions import as_column, compile_state_functions
from .integrate import DEFAULT_RTOL, checked, cvodes_integrator, failure_reason, integrate
from .newton import damped_newton
from .orbit import flow_map
from .periodic_qr import ordered_product
from .system import ControlSystem

__all__ = ["HybridSystem", "Impact", "HybridOrbit", "saltation_matrix", "simulate_impacts", "find_hybrid_orbit",
           "poincare_multipliers", "multiplier_distance", "complement_basis"]

#: The guard must be reached within this many guessed periods (a bounded search for the impact).
MAX_FLIGHT_PERIODS = 10.0
#: An impact whose transversality ``|Dguard f-| / (|Dguard| |f-|)`` is below this grazes the guard.
GRAZING_TOL = 1e-6


@dataclass(frozen=True)
class HybridSystem:
    """``z' = f(z) + g(z) u`` while ``guard(z) > 0``, and ``z+ = reset(z-)`` where ``guard(z-) = 0``.

    Attributes
    ----------
    flow : ControlSystem
        The continuous dynamics (eq. (1) [controlSys]).
    guard : callable
        ``guard(z)`` returning one expression (arithmetic and casadi functions): positive during the flow, 0 at
        the impact, crossed downwards (``Dguard(z) f(z) < 0``).
    reset : callable
        ``reset(z)`` returning ``n`` expressions: the state just after the impact from the state just before.
    name : str
        A label used in reports.

    Raises
    ------
    InvalidSystemError
        ``flow`` is not a :class:`~orbitlib.core.system.ControlSystem`, ``guard`` or ``reset`` is not callable, of
        the wrong size, not evaluable on CasADi symbols or NaN everywhere.
    """

    flow: ControlSystem
    guard: Callable
    reset: Callable
    name: str = "hybrid system"

    def __post_init__(self):
        if not isinstance(self.flow, ControlSystem):
            raise InvalidSystemError(f"flow must be a ControlSystem, got {type(self.flow).__name__}")
        for name in ("guard", "reset"):
            if not callable(getattr(self, name)):
                raise InvalidSystemError(f"{name} must be a function of z, got {type(getattr(self, name)).__name__}")
        _ = self.functions

    @property
    def n(self) -> int:
        """State dimension."""
        return self.flow.n

    @property
    def m(self) -> int:
        """Input dimension."""
        return self.flow.m

    @cached_property
    def functions(self) -> tuple[ca.Function, ca.Function]:
        """Compiled CasADi functions ``(guard, reset)`` of the state."""
        return compile_state_functions(self.n, {"guard(z)": lambda z: as_column(self.guard(z), 1, "guard(z)"),
                                                "reset(z)": lambda z: as_column(self.reset(z), self.n, "reset(z)")},
                                       "casadi.sin, casadi.fmax, ...")

    @cached_property
    def guard_gradient_fn(self) -> ca.Function:
        """``z -> Dguard(z)`` (``1 x n``)."""
        z = ca.SX.sym("z", self.n)
        return ca.Function("Dguard", [z], [ca.jacobian(self.functions[0](z), z)])

    @cached_property
    def reset_jacobian_fn(self) -> ca.Function:
        """``z -> DR(z)`` (``n x n``)."""
        z = ca.SX.sym("z", self.n)
        return ca.Function("DR", [z], [ca.jacobian(self.functions[1](z), z)])

    def guard_value(self, z) -> float:
        """``guard(z)``.

        Parameters
        ----------
        z : array_like
            State, shape ``(n,)``.

        Returns
        -------
        float
            The guard's value (positive during the flow).
        """
        return float(self.functions[0](np.asarray(z, dtype=float)))

    def reset_state(self, z) -> np.ndarray:
        """``reset(z)`` as a numpy vector.

        Parameters
        ----------
        z : array_like
            The state just before the impact, shape ``(n,)``.

        Returns
        -------
        numpy.ndarray
            The state just after it.
        """
        return np.array(self.functions[1](np.asarray(z, dtype=float)), dtype=float).reshape(-1)


@dataclass(frozen=True)
class Impact:
    """One impact: the states just before and after it, the guard's speed and the saltation matrix.

    Attributes
    ----------
    time : float
        The time of the impact (the flight time from the previous one).
    z_minus, z_plus : numpy.ndarray
        The states just before and just after it (``z_plus = reset(z_minus)``).
    guard_speed : float
        ``Dguard(z-) f(z-)`` (negative: the guard is crossed downwards).
    transversality : float
        ``|Dguard f-| / (|Dguard| |f-|)``, the cosine of the angle between the flow and the guard's normal
        (small: a grazing impact).
    saltation : numpy.ndarray
        ``Xi`` (:func:`saltation_matrix`).
    """

    time: float
    z_minus: np.ndarray
    z_plus: np.ndarray
    guard_speed: float
    transversality: float
    saltation: np.ndarray = field(repr=False)


def saltation_matrix(system: HybridSystem, z_minus) -> Impact:
    """The saltation matrix ``Xi = DR + (f+ - DR f-) Dguard / (Dguard f-)`` of the impact at ``z_minus``.

    ``f-`` and ``f+`` are the unforced vector field before and after the reset, ``DR`` the reset's Jacobian and
    ``Dguard`` the guard's gradient, all from the expressions (no finite differences, no differentiation through an
    event). ``Xi f- = f+`` exactly; ``Xi`` maps a perturbation just before the impact to the one just after it,
    the impact-time shift included (Aizerman & Gantmacher 1958; Kong, Payne, Zhu & Johnson 2024).

    Parameters
    ----------
    system : HybridSystem
        The hybrid system.
    z_minus : array_like
        The state just before the impact (on the guard).

    Returns
    -------
    Impact
        The impact with ``Xi``, its guard speed and transversality (``time`` is 0).

    Raises
    ------
    GrazingImpactError
        The flow does not cross the guard downwards, or its transversality is below ``GRAZING_TOL``.
    """
    require_instance(system, HybridSystem, "system", "saltation_matrix")
    zm = finite_vector(z_minus, system.n, "z_minus", "saltation_matrix")
    zp = system.reset_state(zm)
    f_minus, f_plus = system.flow.drift(zm), system.flow.drift(zp)
    DR = np.array(system.reset_jacobian_fn(zm), dtype=float)
    Dh = np.array(system.guard_gradient_fn(zm), dtype=float).reshape(-1)
    speed = float(Dh @ f_minus)
    cosine = abs(speed) / max(np.linalg.norm(Dh) * np.linalg.norm(f_minus), 1e-300)
    if not (speed < 0 and cosine >= GRAZING_TOL):
        raise GrazingImpactError(
            f"the flow meets the guard at z = {np.array2string(zm, precision=5)} with Dguard f = {speed:.3e} "
            f"(|cos| = {cosine:.1e} between the flow and the guard's normal): a grazing impact (or one crossed "
            "upwards), where the saltation matrix is unbounded; move the orbit or the guard")
    Xi = DR + np.outer(f_plus - DR @ f_minus, Dh) / speed
    return Impact(0.0, zm, zp, speed, float(cosine), Xi)


def _evaluate(fn, what: str, *args) -> list[np.ndarray]:
    """``fn(*args)`` as float arrays: a CVODES failure an :class:`~orbitlib.errors.IntegrationError` that says what
    was integrated, non-finite values too, and Ctrl-C inside CVODES a ``KeyboardInterrupt``."""
    try:
        with interruptible():
            out = fn(*args)
    except RuntimeError as exc:
        raise IntegrationError(f"{what}: {failure_reason(exc)}") from exc
    return [checked(o, what) for o in (out if isinstance(out, (list, tuple)) else [out])]


def _guard_samples(system: HybridSystem, z: np.ndarray, span: float, grid_points: int, rtol: float):
    """``(times, states, guard values)`` of the unforced flow from ``z`` on a uniform grid over ``[0, span]``."""
    times = np.linspace(0.0, span, grid_points + 1)
    states = integrate(system.flow.functions[0], z, times, rtol=rtol)
    return times, states, np.array([system.guard_value(v) for v in states])


def _refine_crossing(system: HybridSystem, phi, z_lo: np.ndarray, width: float, h_lo: float,
                     h_hi: float) -> tuple[float, np.ndarray]:
    """The flight time ``tau`` in ``(0, width]`` from ``z_lo`` (guard ``h_lo > 0``) to the guard (``h_hi <= 0`` at
    ``width``): a safeguarded Newton iteration on ``guard(phi_tau(z_lo)) = 0``, at most 60 steps. ``phi`` is the flow
    without sensitivities (``_flow_value``): only states are needed, the speed across the guard is ``f``'s."""
    lo, hi = 0.0, width
    tau = width * h_lo / (h_lo - h_hi)  # secant start
    for _ in range(60):
        zt = _evaluate(phi, "the flow to the impact", z_lo, tau)[0].reshape(-1)
        ht = system.guard_value(zt)
        if ht > 0:
            lo = tau
        else:
            hi = tau
        if abs(ht) <= 1e-15 * max(1.0, abs(h_lo)) or hi - lo <= 1e-15 * max(1.0, width):
            return tau, zt
        speed = float(np.array(system.guard_gradient_fn(zt)).reshape(-1) @ system.flow.drift(zt))
        step = tau - ht / speed if speed < 0 else 0.5 * (lo + hi)
        tau = step if lo < step < hi else 0.5 * (lo + hi)
    return tau, _evaluate(phi, "the flow to the impact", z_lo, tau)[0].reshape(-1)


def _first_crossing(system: HybridSystem, z, max_time: float, grid_points: int, rtol: float):
    """``(t, z(t-))`` where the flow from ``z`` first reaches the guard, or ``None`` within ``max_time``.

    The guard is sampled on a grid and its first sign change refined by Newton on the flight time, so the impact's
    accuracy is CVODES' and not an event detector's. A start on the guard (just after a reset) whose next impact
    falls inside the first grid interval is resolved on a finer grid of that interval (at most 8 times).
    """
    span, t0 = max_time, 0.0
    for _ in range(8):
        times, states, h = _guard_samples(system, z, span, grid_points, rtol)
        below = np.flatnonzero(h[1:] <= 0.0) + 1
        if below.size == 0:
            return None
        k = int(below[0])
        on_guard = k == 1 and h[0] <= 1e-12 * max(1.0, float(np.abs(h).max()))
        if not on_guard:
            tau, z_minus = _refine_crossing(system, _flow_value(system, rtol), states[k - 1],
                                            times[k] - times[k - 1], h[k - 1], h[k])
            return float(t0 + times[k - 1] + tau), z_minus
        span = times[1]  # the start is on the guard and the next impact within the first interval: zoom
    raise ZenoError(f"the flow from z = {np.array2string(z, precision=5)} meets the guard again within "
                    f"{span:.1e} of its start: impacts accumulate (Zeno behaviour), or the reset leaves the state on "
                    "the guard")


#: A state this close to the guard (relative to ``max(1, |z|)``) counts as on it: a reset that lands there is in the
#: flow's domain if the flow leaves the guard. The shooting closes a stiff orbit (a smooth contact) only to ~1e-11.
ON_GUARD = 1e-9


def _in_flow_domain(system: HybridSystem, z: np.ndarray) -> bool:
    """``guard(z) > 0``, or ``z`` on the guard (to ``ON_GUARD`` relative) with the flow leaving it."""
    h = system.guard_value(z)
    leaving = float(np.array(system.guard_gradient_fn(z)).reshape(-1) @ system.flow.drift(z))
    scale = max(1.0, float(np.abs(z).max()))
    return h > ON_GUARD * scale or (h > -ON_GUARD * scale and leaving > 0)


def _check_reset_lands_in_flow(system: HybridSystem, impact: Impact) -> None:
    """Raise :class:`~orbitlib.errors.ImpactError` if the reset lands where ``guard <= 0`` and the flow stays there."""
    z_plus = impact.z_plus
    if _in_flow_domain(system, z_plus):
        return
    raise ImpactError(f"the reset lands at z+ = {np.array2string(z_plus, precision=5)} where guard(z+) = "
                      f"{system.guard_value(z_plus):.3e} <= 0 (and the flow does not leave the guard there): it would impact again at "
                      "once; check the reset map and the guard's sign (positive during the flow)")


def simulate_impacts(system: HybridSystem, z_start, impacts: int, max_flight: float, *, grid_points: int = 400,
                     rtol: float = DEFAULT_RTOL) -> tuple[Impact, ...]:
    """The unforced hybrid flow from ``z_start`` through ``impacts`` impacts, each located and reset.

    Parameters
    ----------
    system : HybridSystem
        The hybrid system.
    z_start : array_like
        The start, where ``guard > 0``.
    impacts : int
        How many impacts to simulate.
    max_flight : float
        The longest flight time searched for each impact.
    grid_points : int, optional
        Samples of the guard per flight (a sign change between two is refined to CVODES' accuracy).
    rtol : float, optional
        CVODES' relative tolerance.

    Returns
    -------
    tuple of Impact
        The impacts in order, each with its flight time from the previous one.

    Raises
    ------
    ImpactError
        The start lies where ``guard <= 0``, the guard is not reached within ``max_flight``, or a reset lands where
        ``guard <= 0``.
    GrazingImpactError
        An impact grazes the guard.
    ZenoError
        The flight times shrink geometrically (three in a row below half the previous, the last below 1e-3 of the
        first): impacts accumulate.
    """
    require_instance(system, HybridSystem, "system", "simulate_impacts")
    z = finite_vector(z_start, system.n, "z_start", "simulate_impacts")
    impacts = positive_int(impacts, "impacts", "simulate_impacts")
    max_flight = positive_float(max_flight, "max_flight", "simulate_impacts")
    if not _in_flow_domain(system, z):
        raise ImpactError(f"the start z = {np.array2string(z, precision=5)} lies where guard(z) = "
                          f"{system.guard_value(z):.3e} <= 0 (and the flow does not leave the guard there); start just "
                          "after an impact, where the guard is positive or the flow leaves it")
    out: list[Impact] = []
    for k in range(impacts):
        hit = _first_crossing(system, z, max_flight, grid_points, rtol)
        if hit is None:
            raise ImpactError(f"impact {k + 1}: the flow from z = {np.array2string(z, precision=5)} does not reach "
                              f"the guard within t = {max_flight:.4g}; check the guard's sign, or give a start and a "
                              "period guess closer to a gait")
        impact = replace(saltation_matrix(system, hit[1]), time=hit[0])
        _check_reset_lands_in_flow(system, impact)
        out.append(impact)
        times = [i.time for i in out]
        if len(times) >= 4 and all(times[-j] < 0.5 * times[-j - 1] for j in (1, 2, 3)) and \
                times[-1] < 1e-3 * times[0]:
            raise ZenoError(f"impacts accumulate: flight times {', '.join(f'{t:.2e}' for t in times[-4:])} shrink "
                            "geometrically (Zeno behaviour); the hybrid flow has no periodic orbit here")
        z = impact.z_plus
    return tuple(out)



@dataclass(frozen=True)
class HybridOrbit:
    """A periodic orbit of the unforced hybrid flow with one impact per period.

    It starts just after the impact at ``z0 = z(0+)``, flows for ``period`` to ``z(T-)`` on the guard and is reset
    to ``z0``. The monodromy ``M = Xi Phi(T-, 0+)`` maps a perturbation just after one impact to the one just after
    the next; its eigenvalues are the trivial 1 (eigenvector ``f(z0)``) and the Poincare map's multipliers.

    Attributes
    ----------
    system : HybridSystem
        The hybrid system.
    period : float
        The flight time ``T`` from impact to impact.
    nodes : numpy.ndarray
        The shooting nodes ``z(j T / K)``, ``j = 0..K-1``, shape ``(K, n)``; ``nodes[0] = z(0+)``.
    impact : Impact
        The impact at ``T`` (``z_minus = z(T-)``, ``z_plus = z0``, the saltation matrix).
    flow_monodromy : numpy.ndarray
        ``Phi(T-, 0+)``, the flow's variational matrix over the flight.
    monodromy : numpy.ndarray
        ``Xi Phi(T-, 0+)``.
    floquet_multipliers : numpy.ndarray
        Its eigenvalues, the trivial one first, the others by decreasing modulus.
    closure_error : float
        The shooting residual (2-norm).
    newton_iterations : int
        Newton steps of the shooting.
    cover_note : str
        Non-empty when ``period_guess`` was far from the flight time: about ``k T`` (``k >= 2``: the guess counted
        the k-impact cover of this one-impact orbit), or no multiple of it (the flight time came from the flow's
        first impact).
    """

    system: HybridSystem = field(repr=False)
    period: float
    nodes: np.ndarray = field(repr=False)
    impact: Impact = field(repr=False)
    flow_monodromy: np.ndarray = field(repr=False)
    monodromy: np.ndarray = field(repr=False)
    floquet_multipliers: np.ndarray
    closure_error: float
    newton_iterations: int
    cover_note: str = field(default="", repr=False)

    @property
    def z0(self) -> np.ndarray:
        """``z(0+)``, the state just after the impact."""
        return self.nodes[0]

    @property
    def trivial_multiplier_error(self) -> float:
        """``|M f(z0) - f(z0)| / |f(z0)|``: how far the flow direction is from the eigenvector of 1."""
        f0 = self.system.flow.drift(self.z0)
        return float(np.linalg.norm(self.monodromy @ f0 - f0) / np.linalg.norm(f0))

    def sample(self, times) -> np.ndarray:
        """The orbit's states at ``times`` in ``[0, T]`` (CVODES from the nearest shooting node before each).

        Parameters
        ----------
        times : array_like
            Times in ``[0, period]`` (``period`` gives ``z(T-)``).

        Returns
        -------
        numpy.ndarray
            Shape ``(len(times), n)``.

        Raises
        ------
        InvalidSettingsError
            A time outside ``[0, period]``.
        """
        t = np.atleast_1d(np.asarray(times, dtype=float))
        if not np.all(np.isfinite(t)) or t.min() < 0 or t.max() > self.period * (1 + 1e-12):
            from ..errors import InvalidSettingsError

            raise InvalidSettingsError(f"times must lie in [0, T] = [0, {self.period:.6g}]")
        K = len(self.nodes)
        h = self.period / K
        seg = np.minimum((t // h).astype(int), K - 1)
        out = np.empty((t.size, self.system.n))
        for j in np.unique(seg):  # one integration per segment, over all of its times
            sel = np.flatnonzero(seg == j)
            tau, back = np.unique(np.r_[0.0, t[sel] - j * h], return_inverse=True)
            states = (integrate(self.system.flow.functions[0], self.nodes[j], np.maximum(tau, 0.0), rtol=DEFAULT_RTOL)
                      if len(tau) > 1 else self.nodes[j][None, :])
            out[sel] = states[back[1:]]
        return out


def _shooting_residual(w: np.ndarray, *, phi: ca.Function, system: HybridSystem, K: int) -> tuple:
    """Residual and Jacobian of the hybrid shooting: ``phi_{T/K}(Z_j) - Z_{j+1}`` along the flight,
    ``reset(phi_{T/K}(Z_{K-1})) - Z_0`` and ``guard(phi_{T/K}(Z_{K-1})) = 0`` (the impact time ``T`` an unknown)."""
    n = system.n
    Z, T = w[:-1].reshape(K, n), w[-1]
    r = np.empty(K * n + 1)
    J = np.zeros((K * n + 1, K * n + 1))
    for j in range(K):
        zj, dz, dh = (np.array(o, dtype=float) for o in phi(Z[j], T / K))
        zj = zj.reshape(-1)
        rows = slice(j * n, (j + 1) * n)
        if j < K - 1:
            r[rows] = zj - Z[j + 1]
            J[rows, j * n:(j + 1) * n] = dz
            J[rows, (j + 1) * n:(j + 2) * n] -= np.eye(n)
            J[rows, -1] = dh.reshape(-1) / K
        else:
            DR = np.array(system.reset_jacobian_fn(zj), dtype=float)
            Dh = np.array(system.guard_gradient_fn(zj), dtype=float).reshape(-1)
            r[rows] = system.reset_state(zj) - Z[0]
            J[rows, j * n:(j + 1) * n] = DR @ dz
            J[rows, :n] -= np.eye(n)
            J[rows, -1] = DR @ dh.reshape(-1) / K
            r[-1] = system.guard_value(zj)
            J[-1, j * n:(j + 1) * n] = Dh @ dz
            J[-1, -1] = Dh @ dh.reshape(-1) / K
    return r, J


def _check_no_earlier_crossing(orbit_nodes: np.ndarray, T: float, system: HybridSystem, rtol: float,
                               per_segment: int = 40) -> None:
    """Raise :class:`~orbitlib.errors.ImpactError` if the guard falls to 0 during the flight, before the impact."""
    K = len(orbit_nodes)
    h = T / K
    grid = np.linspace(0.0, h, per_segment + 1)
    for j in range(K):
        states = integrate(system.flow.functions[0], orbit_nodes[j], grid, rtol=rtol)[1:]
        last = per_segment - 1 if j == K - 1 else per_segment  # the flight's end is the impact itself
        for i in range(last):
            g = system.guard_value(states[i])
            if g <= 0:
                t = j * h + grid[i + 1]
                raise ImpactError(f"the orbit's flow crosses the guard at t = {t:.6g} (guard = {g:.3e}) before its "
                                  f"impact at T = {T:.6g}: the hybrid flow would impact there first; the shooting "
                                  "found a path through the guard (give a better guess, or a guard that is positive "
                                  "along the whole step)")


def _multipliers(M: np.ndarray, f0: np.ndarray) -> np.ndarray:
    """Eigenvalues of ``M``, the one whose eigenvector is closest to ``f0`` first, the rest by decreasing modulus."""
    lam, V = np.linalg.eig(M)
    align = np.abs((V.conj().T @ f0)) / (np.linalg.norm(V, axis=0) * np.linalg.norm(f0))
    i0 = int(np.argmax(align - np.abs(lam - 1.0)))
    rest = np.delete(lam, i0)
    rest = rest[np.lexsort((rest.imag, -np.abs(rest)))]
    return np.r_[lam[i0], rest]


def find_hybrid_orbit(system: HybridSystem, z_guess, period_guess: float, *, segments: int = 8,
                      tol: float = 1e-11, max_iter: int = 60, rtol: float = DEFAULT_RTOL,
                      multiplier_tol: float = 1e-6) -> HybridOrbit:
    """The hybrid periodic orbit with one impact per period near ``z_guess`` (the state just after an impact).

    Multiple shooting over the flight with ``segments`` nodes, the flight time ``T`` an unknown: ``K n + 1``
    equations (continuity along the flight, ``reset(z(T-)) = z(0+)``, ``guard(z(T-)) = 0``) in ``K n + 1``
    unknowns, solved by a bounded damped Newton iteration. The guess is first flowed to its impact (located on a
    grid of the guard and refined by Newton on the flight time), which sets the guessed ``T``. The orbit is
    returned only if the flow stays where ``guard > 0`` before the impact, the impact is transversal and the
    trivial multiplier's eigenvector is ``f(z0)`` to ``1e-6``. An orbit with k impacts per period is a fixed point
    of the k-th iterate of the step map: search it from a state after one impact with ``period_guess`` the first
    flight.

    Parameters
    ----------
    system : HybridSystem
        The hybrid system (its unforced flow).
    z_guess : array_like
        A state near the orbit just after an impact (``guard > 0``).
    period_guess : float
        The guessed flight time to the next impact; the impact is searched up to ``MAX_FLIGHT_PERIODS`` times it.
    segments : int, optional
        Shooting segments ``K`` along the flight.
    tol : float, optional
        Newton's tolerance on the residual (scaled by ``max(1, max |z|)``).
    max_iter : int, optional
        At most this many Newton steps.
    rtol : float, optional
        CVODES' relative tolerance.
    multiplier_tol : float, optional
        The largest accepted ``|M f(z0) - f(z0)| / |f(z0)|`` (the trivial multiplier's eigenvector). A stiff flow (a
        smooth contact of duration ``~eps``) makes the variational equations lose accuracy: measured 1.5e-6 at
        ``eps = 3e-4`` and 2e-5 at ``1e-4`` (rtol 1e-12) on the walled Van der Pol oscillator.

    Returns
    -------
    HybridOrbit
        The orbit, its impact (saltation matrix, guard speed) and the monodromy with its multipliers.

    Raises
    ------
    ImpactError
        The guess lies where ``guard <= 0``, its flow does not reach the guard in time, the reset lands where
        ``guard <= 0``, or the shooting's orbit crosses the guard before its impact.
    GrazingImpactError
        The orbit's impact is tangential to the guard.
    OrbitNotClosedError
        Newton did not close the orbit (the message gives the residual).
    MultiplierAccuracyError
        The trivial multiplier's eigenvector is not the flow direction.
    InvalidSettingsError
        Non-finite or non-positive arguments.
    """
    require_instance(system, HybridSystem, "system", "find_hybrid_orbit")
    z = finite_vector(z_guess, system.n, "z_guess", "find_hybrid_orbit")
    T_guess = positive_float(period_guess, "period_guess", "find_hybrid_orbit")
    K = positive_int(segments, "segments", "find_hybrid_orbit")
    tol, rtol = positive_float(tol, "tol", "find_hybrid_orbit"), positive_float(rtol, "rtol", "find_hybrid_orbit")
    first = simulate_impacts(system, z, 1, MAX_FLIGHT_PERIODS * T_guess, rtol=rtol)[0]
    T0 = first.time
    phi = flow_map(system.flow, rtol)
    nodes = [z]
    for _ in range(K - 1):
        nodes.append(_evaluate(phi, "the shooting's initial nodes", nodes[-1], T0 / K)[0].reshape(-1))
    w0 = np.r_[np.concatenate(nodes), T0]
    size = max(1.0, float(np.abs(w0[:-1]).max()))
    res = damped_newton(partial(_shooting_residual, phi=phi, system=system, K=K), w0, tol=tol * size,
                        max_iter=max_iter, admissible=lambda w: w[-1] > 0)
    closure = float(np.linalg.norm(res.residual))
    if not res.converged:
        raise OrbitNotClosedError(f"the hybrid shooting did not close the orbit from z_guess = "
                                  f"{np.array2string(z, precision=4)} ({res.reason} after {res.iterations} Newton "
                                  f"steps, residual {closure:.2e}); start closer to the gait or give a better period "
                                  "guess", closure)
    Z, T = res.x[:-1].reshape(K, system.n), float(res.x[-1])
    factors = [_evaluate(phi, "the orbit's variational matrices", Z[j], T / K)[1] for j in range(K)]
    z_minus = _evaluate(phi, "the orbit's last segment", Z[-1], T / K)[0].reshape(-1)
    impact = replace(saltation_matrix(system, z_minus), time=T)
    _check_reset_lands_in_flow(system, impact)
    _check_no_earlier_crossing(Z, T, system, rtol)
    Phi = ordered_product(np.stack(factors))
    M = impact.saltation @ Phi
    orbit = HybridOrbit(system, T, Z, impact, Phi, M, _multipliers(M, system.flow.drift(Z[0])), closure,
                        res.iterations, _cover_note(T_guess, T))
    if orbit.trivial_multiplier_error > positive_float(multiplier_tol, "multiplier_tol", "find_hybrid_orbit"):
        raise MultiplierAccuracyError(f"the hybrid monodromy does not map f(z0) to itself (error "
                                      f"{orbit.trivial_multiplier_error:.1e} > {multiplier_tol:g}): the shooting or the "
                                      "saltation matrix is inaccurate; use more segments or a tighter rtol")
    return orbit


def _cover_note(T_guess: float, T: float) -> str:
    """Why the orbit's flight time ``T`` differs from ``T_guess`` by more than 25 % (empty otherwise)."""
    ratio = T_guess / T
    if abs(ratio - 1) <= 0.25:
        return ""
    k = round(ratio)
    if k >= 2 and abs(ratio - k) <= 0.1 * k:
        return (f"period_guess = {T_guess:.6g} is about {k} T: the orbit found has one impact per period (T = {T:.10g}); "
                f"the guess counted its {k}-impact cover. A gait whose steps differ (a fixed point of the {k}-th "
                "iterate of the step map only) is not searched by this one-impact shooting")
    return (f"period_guess = {T_guess:.6g} is not the flight time: the flow's first impact gave T = {T:.10g} "
            f"({ratio:.3g} times the guess)")


def _flow_value(system: HybridSystem, rtol: float) -> ca.Function:
    """``(z, h) -> phi_h(z)``, the unforced flow without sensitivities (``d phi / dh = f(phi)``)."""
    z, h = ca.SX.sym("z", system.n), ca.SX.sym("h")
    f_fn, _ = system.flow.functions
    integ = cvodes_integrator("flow_value", {"x": z, "p": h, "ode": h * f_fn(z)}, 0.0, 1.0, rtol=rtol)
    zm, hm = ca.MX.sym("z", system.n), ca.MX.sym("h")
    return ca.Function("phi_value", [zm, hm], [integ(x0=zm, p=hm)["xf"]])


def _newton_time(value, tau: float, scale: float, what: str) -> float:
    """The root of ``value(tau) -> (c, dc/dtau)`` near ``tau`` (at most 30 Newton steps, to ``1e-12 scale``), or
    :class:`~orbitlib.errors.IntegrationError` if the derivative vanishes or the iteration does not converge."""
    for _ in range(30):
        c, dc = value(tau)
        if not (np.isfinite(c) and np.isfinite(dc) and dc != 0):
            raise IntegrationError(f"{what}: Newton on the flight time met c = {c:.3e}, dc/dt = {dc:.3e} at t = "
                                   f"{tau:.6g} (a perturbed state that grazes the guard or the section)")
        step = c / dc
        tau -= step
        if abs(step) <= 1e-12 * scale:
            return tau
    raise IntegrationError(f"{what}: Newton on the flight time did not converge in 30 steps (last step {step:.1e})")


def _step_to_section(system: HybridSystem, z: np.ndarray, z0: np.ndarray, normal: np.ndarray, phi, T: float) -> \
        np.ndarray:
    """From ``z`` near the orbit before an impact: flow to the guard, reset, and flow to the section
    ``normal . (z - z0) = 0`` (Newton on both flight times)."""
    f = system.flow.drift
    flow = lambda y, t: np.array(phi(y, t), dtype=float).reshape(-1)  # noqa: E731

    def at_guard(tau):
        zt = flow(z, tau)
        return system.guard_value(zt), float(np.array(system.guard_gradient_fn(zt)).reshape(-1) @ f(zt))

    tau = _newton_time(at_guard, T, T, "the perturbed state's impact")
    zp = system.reset_state(flow(z, tau))

    def on_section(sigma):
        zs = flow(zp, sigma) if sigma != 0 else zp
        return float(normal @ (zs - z0)), float(normal @ f(zs))

    sigma = _newton_time(on_section, 0.0, T, "the return to the Poincare section")
    return flow(zp, sigma) if sigma != 0 else zp


def complement_basis(v) -> np.ndarray:
    """An orthonormal basis of the orthogonal complement of ``v``, right-handed with ``v``: the transverse plane of
    Hale's frame at a point of the orbit (eq. (3) [def_trafo_Hale]) and of the Poincare section.

    Parameters
    ----------
    v : array_like
        A nonzero vector (the flow ``f(z)``), shape ``(n,)``.

    Returns
    -------
    numpy.ndarray
        ``n x (n-1)``, orthonormal columns orthogonal to ``v``, ``det [v/|v|, basis] = +1``.
    """
    v = np.asarray(v, dtype=float)
    e = v / np.linalg.norm(v)
    basis = np.linalg.svd(e[None, :])[2][1:].T
    if np.linalg.det(np.column_stack([e, basis])) < 0:
        basis[:, -1] *= -1
    return basis


def _fd_multipliers(system: HybridSystem, z0: np.ndarray, T: float, h: float, phi) -> np.ndarray:
    """The Poincare map's multipliers by the fourth-order central stencil of step ``h`` (truncation ~ ``h^4``,
    rounding and CVODES noise ~ ``1e-11 / h``)."""
    f0 = system.flow.drift(z0)
    normal = f0 / np.linalg.norm(f0)
    basis = complement_basis(f0)

    def step_map(d):
        try:
            with interruptible():  # Ctrl-C inside CVODES stays a KeyboardInterrupt
                return basis.T @ (_step_to_section(system, z0 + d, z0, normal, phi, T) - z0)
        except RuntimeError as exc:
            raise IntegrationError(f"the finite-difference Poincare map could not be integrated from a state "
                                   f"{np.linalg.norm(d):.1e} off the orbit: {failure_reason(exc)}") from exc

    k = system.n - 1
    J = np.empty((k, k))
    for i in range(k):
        e = h * basis[:, i]
        J[:, i] = (8 * (step_map(e) - step_map(-e)) - (step_map(2 * e) - step_map(-2 * e))) / (12 * h)
    lam = np.linalg.eigvals(J)
    return lam[np.lexsort((lam.imag, -np.abs(lam)))]


def poincare_multipliers(orbit: HybridOrbit, step: float = 3e-4, rtol: float = DEFAULT_RTOL) -> np.ndarray:
    """The Poincare map's multipliers by central finite differences: an independent check of the monodromy's.

    The section passes through ``z0`` orthogonally to ``f(z0)``; a perturbed state on it is flowed to the guard,
    reset and flowed back onto the section (Newton on both flight times), and the ``(n - 1) x (n - 1)`` Jacobian of
    this map in an orthonormal basis of the section is differenced by the fourth-order central stencil. The step
    trades the stencil's ``h^4`` truncation against the map's noise (about ``1e-11 / h``), and a strongly nonlinear
    map (the simplest walker's massless swing leg) needs a smaller step than a mild one: the multipliers are computed
    at ``step``, ``step / 5`` and ``step / 25``, and those at the larger step of the two consecutive steps that agree
    best are returned. Their eigenvalues are the non-trivial Floquet multipliers of ``HybridOrbit.monodromy``
    (measured 1.7e-8 apart on the rimless wheel, 3e-9 on the compass gait, 6e-8 on the simplest walker).

    Parameters
    ----------
    orbit : HybridOrbit
        The orbit.
    step : float, optional
        The largest finite-difference step (relative to ``max(1, |z0|)``).
    rtol : float, optional
        CVODES' relative tolerance of the perturbed flights.

    Returns
    -------
    numpy.ndarray
        The ``n - 1`` multipliers, by decreasing modulus.

    Raises
    ------
    IntegrationError
        A perturbed state's flow could not be integrated (a step too large for the map).
    """
    require_instance(orbit, HybridOrbit, "orbit", "poincare_multipliers")
    step = positive_float(step, "step", "poincare_multipliers")
    system, z0 = orbit.system, orbit.z0
    phi = _flow_value(system, positive_float(rtol, "rtol", "poincare_multipliers"))
    h = step * max(1.0, float(np.abs(z0).max()))
    results = [_fd_multipliers(system, z0, orbit.period, h / 5 ** j, phi) for j in range(3)]
    gaps = [float(np.abs(results[j] - results[j + 1]).max()) for j in range(2)]
    return results[int(np.argmin(gaps))]


def multiplier_distance(a, b, *, relative: bool = False) -> float:
    """The largest distance between two sets of multipliers paired by a minimum-cost matching (not by their sorted
    order, which swaps near-equal moduli).

    Parameters
    ----------
    a, b : array_like
        Two sets of the same size (complex).
    relative : bool, optional
        Divide each pair's distance by the modulus of its ``a`` (the relative accuracy of small multipliers, which
        the absolute distance hides).

    Returns
    -------
    float
        ``max_i |a_i - b_pi(i)|`` (``/ |a_i|`` if ``relative``) for the optimal pairing ``pi``.
    """
    from scipy.optimize import linear_sum_assignment

    a, b = np.asarray(a, dtype=complex).reshape(-1), np.asarray(b, dtype=complex).reshape(-1)
    if not a.size:
        return 0.0
    cost = np.abs(a[:, None] - b[None, :])
    rows, cols = linear_sum_assignment(cost)
    d = cost[rows, cols]
    return float((d / np.maximum(np.abs(a[rows]), np.finfo(float).tiny)).max() if relative else d.max())
