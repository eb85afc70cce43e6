"""Closed loops of hybrid systems: the linear feedback of the hybrid periodic Riccati equation on the nonlinear walker,
with every impact located and reset.

The feedback uses phase-indexed transverse coordinates (not the time since the last impact, which drifts when a
perturbed walker strikes early or late): the phase ``t`` of a state ``z`` is the root of ``gamma'(t)^T (z -
gamma(t)) = 0`` near the closest sample of the orbit, continued past both ends of the flight
(:func:`~orbitlib.core.hybrid_riccati.extended_frames`), ``xa = Z(t)^T (z - gamma(t))``, and

    u = -1/2 R^-1 B(t)^T P(t) xa,   B(t) = Z(t)^T g(gamma(t))

(the linear PRE feedback of eq. (11) [p1Riccati] with the hybrid jump of :mod:`orbitlib.core.hybrid_riccati`).
:func:`simulate_hybrid_feedback` integrates ``z' = f(z) + g(z) u(z)`` (DOP853), stops at each downward zero of the
guard (scipy's event location refined to the integrator's tolerance), applies the reset and counts the steps, and
records the post-impact states' distance to the gait.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

from ..core.checks import finite_vector, positive_float, positive_int, require_instance
from ..core.hybrid import HybridSystem
from ..core.hybrid_riccati import HybridRiccati, constant_weights, extended_frames
from ..errors import InvalidSettingsError, OutsideTubeError

__all__ = ["HybridLinearFeedback", "hybrid_linear_feedback", "TransverseReset", "transverse_reset_map",
           "transverse_reset", "HybridClosedLoop", "simulate_hybrid_feedback"]


def _spline(name: str, times: np.ndarray, samples: np.ndarray) -> ca.Function:
    """A cubic B-spline interpolant ``s -> samples(s)`` (flattened per sample, row-major), differentiable in ``s``."""
    return ca.interpolant(name, "bspline", [times], np.asarray(samples, dtype=float).reshape(len(times), -1).ravel())


def _phase_functions(times, gamma, frames, P, R_inv, input_matrix: ca.Function, period: float) -> dict:
    """The phase-indexed coordinates as CasADi functions of ``(z, s)`` (module text), shared by the closed loops and
    the optimal control problem (:mod:`orbitlib.control.hybrid_collocation`), so both measure the same cost.

    ``orth(z, s) = (c, dc/ds)`` with ``c = gamma'(s)^T (z - gamma(s))``; ``tube(z, s) = (dc/ds) / |gamma'(s)|^2``
    (-1 on the orbit; it reaches 0 where the phase stops being a local minimum of the distance, at the tube's
    edge); ``xa(z, s) = Z(s)^T (z - gamma(s))`` and its inverse ``state(s, xa) = gamma(s) + Z(s) xa``; ``P(s)``
    and the gain ``K(s) = 1/2 R^-1 (Z(s)^T g(gamma(s)))^T P(s)``. ``gamma`` and ``Z`` are cubic B-splines of the
    extended samples (601 by default over ``1.5 T``), with ``s`` clamped to their range (a B-spline is 0 beyond
    it; clamped, ``dc/ds = 0`` there and the tube test fails instead); ``P`` is a cubic B-spline of its samples on
    the flight only, at ``s`` clamped to ``[0, T]`` (it is held beyond the ends, and a spline through that kink
    would ring).
    """
    n, k = gamma.shape[1], frames.shape[2]
    z, s = ca.SX.sym("z", n), ca.SX.sym("s")
    s_in = ca.fmin(ca.fmax(s, float(times[0])), float(times[-1]))
    g = _spline("gamma", times, gamma)(s_in)
    dg = ca.jacobian(g, s)
    c = ca.dot(dg, z - g)
    Z = ca.reshape(_spline("Z", times, frames)(s_in), k, n).T  # row-major samples: Z^T row by row
    # the samples of the flight (with a rounding margin: the grid's 0 and T may be off by an ulp; P was sampled at
    # the times clipped to [0, T]) and s clamped to their range, where the spline is defined
    flight = (times >= -1e-9 * period) & (times <= (1 + 1e-9) * period)
    t_flight = times[flight]
    Ps = ca.reshape(_spline("P", t_flight, P[flight])(ca.fmin(ca.fmax(s, float(t_flight[0])), float(t_flight[-1]))),
                    k, k).T
    Ks = 0.5 * ca.mtimes([ca.DM(R_inv), ca.mtimes(Z.T, input_matrix(g)).T, Ps])
    xa = ca.mtimes(Z.T, z - g)
    dc = ca.jacobian(c, s)
    xa_sym = ca.SX.sym("xa", k)
    return {"orth": ca.Function("orth", [z, s], [c, dc]),
            "state": ca.Function("state", [s, xa_sym], [g + ca.mtimes(Z, xa_sym)]),
            "tube": ca.Function("tube", [z, s], [dc / ca.dot(dg, dg)]),
            "xa": ca.Function("xa", [z, s], [xa]),
            "P": ca.Function("P", [s], [Ps]),
            "K": ca.Function("K", [s], [Ks])}


@dataclass(frozen=True)
class HybridLinearFeedback:
    """``u(z) = -1/2 R^-1 B(t)^T P(t) xa`` in phase-indexed transverse coordinates (module text).

    Attributes
    ----------
    riccati : HybridRiccati
        The hybrid Riccati solution it comes from.
    times : numpy.ndarray
        The extended phase samples ``[-margin T, (1 + margin) T]``.
    gamma, frames, P, gains : numpy.ndarray
        The orbit, Hale's frame, ``P`` and the gain ``K(t) = 1/2 R^-1 B(t)^T P(t)`` at ``times``.
    functions : dict
        The CasADi functions of the coordinates (``orth``, ``tube``, ``xa``, ``state``, ``P``, ``K``): cubic B-splines
        of the samples.
    """

    riccati: HybridRiccati = field(repr=False)
    times: np.ndarray = field(repr=False)
    gamma: np.ndarray = field(repr=False)
    frames: np.ndarray = field(repr=False)
    P: np.ndarray = field(repr=False)
    gains: np.ndarray = field(repr=False)
    functions: dict = field(repr=False)

    def phase(self, z) -> float:
        """The phase ``t`` of the state ``z``: Newton on ``gamma'(t)^T (z - gamma(t)) = 0`` from the closest sample,
        at most 8 steps, clipped to the extended interval.

        Parameters
        ----------
        z : array_like
            A state near the orbit.

        Returns
        -------
        float
            The phase.
        """
        z = np.asarray(z, dtype=float)
        i = int(np.argmin(np.sum((self.gamma - z) ** 2, axis=1)))
        t = float(self.times[i])
        lo, hi = float(self.times[0]), float(self.times[-1])
        for _ in range(8):
            c, dc = (float(v) for v in self.functions["orth"](z, t))
            if not (np.isfinite(c) and np.isfinite(dc) and dc < 0):  # far from the orbit: keep the last phase
                break
            step = c / dc
            t = min(max(t - step, lo), hi)
            if abs(step) < 1e-13 * (hi - lo):
                break
        return t

    def coordinates(self, z) -> tuple[float, np.ndarray]:
        """The phase ``t`` (:meth:`phase`) and ``xa = Z(t)^T (z - gamma(t))`` of the state ``z``.

        Parameters
        ----------
        z : array_like
            A state near the orbit.

        Returns
        -------
        tuple
            ``(t, xa)``.
        """
        t = self.phase(z)
        return t, np.array(self.functions["xa"](np.asarray(z, dtype=float), t)).reshape(-1)

    def value(self, t: float, xa) -> float:
        """``V_lin = 1/2 xa^T P(t) xa``, the linear value function at the phase ``t``.

        Parameters
        ----------
        t : float
            The phase.
        xa : array_like
            The transverse coordinates.

        Returns
        -------
        float
            ``V_lin``.
        """
        xa = np.asarray(xa, dtype=float)
        return float(0.5 * xa @ np.array(self.functions["P"](t)) @ xa)

    def input(self, t: float, xa) -> np.ndarray:
        """``u = -K(t) xa`` at the phase ``t`` (:meth:`coordinates` gives ``t`` and ``xa`` of a state).

        Parameters
        ----------
        t : float
            The phase.
        xa : array_like
            The transverse coordinates.

        Returns
        -------
        numpy.ndarray
            ``u``, shape ``(m,)``.
        """
        return -np.array(self.functions["K"](t)) @ np.asarray(xa, dtype=float)

    def __call__(self, z) -> np.ndarray:
        """The input ``u(z)``.

        Parameters
        ----------
        z : array_like
            The state.

        Returns
        -------
        numpy.ndarray
            ``u``, shape ``(m,)``.
        """
        return self.input(*self.coordinates(z))


def hybrid_linear_feedback(riccati: HybridRiccati) -> HybridLinearFeedback:
    """The linear feedback of the hybrid periodic Riccati solution, in phase-indexed transverse coordinates.

    Parameters
    ----------
    riccati : HybridRiccati
        :func:`~orbitlib.core.hybrid_riccati.hybrid_riccati`'s solution.

    Returns
    -------
    HybridLinearFeedback
        ``u(z)``.
    """
    require_instance(riccati, HybridRiccati, "riccati", "hybrid_linear_feedback")
    system = riccati.transverse.orbit.system.flow
    t, gamma, frames, P = extended_frames(riccati)
    R_inv = np.linalg.inv(riccati.transverse.cost.R_array())
    B = np.stack([Z.T @ system.input_matrix(g) for Z, g in zip(frames, gamma)])
    gains = 0.5 * np.einsum("uv,nkv,nkl->nul", R_inv, B, P)
    functions = _phase_functions(t, gamma, frames, P, R_inv, system.functions[1], riccati.transverse.orbit.period)
    return HybridLinearFeedback(riccati, t, gamma, frames, P, gains, functions)


def transverse_reset_map(feedback: HybridLinearFeedback) -> ca.Function:
    """The nonlinear transverse reset map ``xa- -> (s-, s+, xa+)`` in the phase-indexed coordinates, as a CasADi
    function with derivatives of every order (the implicit function theorem through two Newton rootfinders).

    A state ``z- = gamma(s) + Z(s) xa-`` meets the guard at the phase ``s-``, the root of ``guard(gamma(s) + Z(s)
    xa-) = 0`` near ``T`` (a perturbed walker strikes early or late: the impact-time shift is ``s- - T``); it is
    reset to ``z+ = reset(z-)``, whose phase ``s+`` is the root of the orthogonality condition near ``0``, and
    ``xa+ = Z(s+)^T (z+ - gamma(s+))``. Its Jacobian at ``xa- = 0`` is the transverse jump ``Pi = Z(0+)^T Xi Z(T-)``
    (the saltation matrix's ``f+`` term is annihilated by ``Z(0+)^T``); its higher derivatives are the Taylor
    coefficients the value function's jump condition needs.

    Parameters
    ----------
    feedback : HybridLinearFeedback
        Whose coordinates (:func:`hybrid_linear_feedback`) and hybrid system are used.

    Returns
    -------
    casadi.Function
        ``transverse_reset(xa-) -> (s-, s+, xa+)``.
    """
    require_instance(feedback, HybridLinearFeedback, "feedback", "transverse_reset_map")
    orbit = feedback.riccati.transverse.orbit
    system, k, fns = orbit.system, orbit.system.n - 1, feedback.functions
    guard, reset = system.functions
    s, xa, zp = ca.SX.sym("s"), ca.SX.sym("xa", k), ca.SX.sym("zp", system.n)
    opts = {"abstol": 1e-14, "max_iter": 30, "error_on_fail": True}
    on_guard = ca.rootfinder("impact_phase", "newton", {"x": s, "p": xa, "g": guard(fns["state"](s, xa))}, opts)
    after = ca.rootfinder("post_impact_phase", "newton", {"x": s, "p": zp, "g": fns["orth"](zp, s)[0]}, opts)
    xa_m = ca.MX.sym("xa_minus", k)
    s_m = on_guard(orbit.period, xa_m)
    z_p = reset(fns["state"](s_m, xa_m))
    s_p = after(0.0, z_p)
    return ca.Function("transverse_reset", [xa_m], [s_m, s_p, fns["xa"](z_p, s_p)])


@dataclass(frozen=True)
class TransverseReset:
    """One impact in the phase-indexed coordinates (:func:`transverse_reset`).

    Attributes
    ----------
    s_minus, s_plus : float
        The phases just before (near ``T``) and just after (near ``0``) the impact.
    xa_plus : numpy.ndarray
        ``xa`` just after it.
    """

    s_minus: float
    s_plus: float
    xa_plus: np.ndarray


def transverse_reset(feedback: HybridLinearFeedback, xa_minus) -> TransverseReset:
    """The nonlinear transverse reset map at ``xa_minus`` (:func:`transverse_reset_map`).

    Parameters
    ----------
    feedback : HybridLinearFeedback
        Whose coordinates and hybrid system are used.
    xa_minus : array_like
        ``xa`` of the state at the impact, shape ``(n - 1,)``.

    Returns
    -------
    TransverseReset
        The phases before and after the impact and ``xa+``.

    Raises
    ------
    OutsideTubeError
        A Newton rootfinder failed: the state does not meet the guard near ``T``, or its reset has no phase near
        ``0`` (too far from the orbit).
    """
    require_instance(feedback, HybridLinearFeedback, "feedback", "transverse_reset")
    k = feedback.riccati.transverse.orbit.system.n - 1
    xa = finite_vector(xa_minus, k, "xa_minus", "transverse_reset")
    try:
        s_m, s_p, xa_p = transverse_reset_map(feedback)(xa)
    except RuntimeError as exc:
        raise OutsideTubeError(f"the transverse reset map has no root at |xa-| = {np.linalg.norm(xa):.3g}: the "
                               "state does not meet the guard near the orbit's impact, or its reset has no phase "
                               "near 0; it is too far from the orbit") from exc
    return TransverseReset(float(s_m), float(s_p), np.array(xa_p, dtype=float).reshape(-1))


@dataclass(frozen=True)
class HybridClosedLoop:
    """A simulated hybrid closed loop, step by step.

    Attributes
    ----------
    steps : int
        Impacts reached.
    impact_times : numpy.ndarray
        The time of each impact from the start.
    post_impact_states : numpy.ndarray
        ``z(0+)`` after each impact, shape ``(steps, n)``.
    distances : numpy.ndarray
        ``|z(0+) - z0|`` of the gait after each impact (the start's distance first).
    cost : float
        ``int 1/2 xa^T Q xa + u^T R u dt`` over the simulated time, the last (partial) flight included when the walker
        fell or missed an impact (``xa`` in the phase-indexed coordinates).
    fell : str
        Empty if every step was completed, otherwise why the walker did not (no impact in time, a fall, an
        integration that failed).
    flights : tuple
        ``(t, z)`` of each flight at the integrator's steps, ``t`` from the flight's start (the last one ends at its
        impact): a dense enough record for plots and for the initial guess of
        :mod:`orbitlib.control.hybrid_collocation`.
    """

    steps: int
    impact_times: np.ndarray = field(repr=False)
    post_impact_states: np.ndarray = field(repr=False)
    distances: np.ndarray
    cost: float
    fell: str = ""
    flights: tuple = field(default=(), repr=False)


def _compiled_rhs(system: HybridSystem, gait: HybridLinearFeedback, Q, R, mode: str, feedback=None) -> ca.Function:
    """``(z, s0, u_given) -> (s, c, dc, (z', running cost))``: four Newton steps for the phase from ``s0`` (clipped to
    the extended interval), then the input (``mode``: ``"gait"`` its feedback, ``"passive"`` 0, ``"given"``
    ``u_given``, ``"casadi"`` ``feedback.casadi_input(z, s)``) and the flow, in one compiled call. The caller checks
    ``c`` and ``dc`` and falls back to :meth:`HybridLinearFeedback.coordinates` where Newton did not converge."""
    n, fns = system.n, gait.functions
    z, s, u_given = ca.SX.sym("z", n), ca.SX.sym("s0"), ca.SX.sym("u", system.m)
    lo, hi = float(gait.times[0]), float(gait.times[-1])
    phase = s
    for _ in range(4):
        c, dc = fns["orth"](z, phase)
        phase = ca.fmin(ca.fmax(phase - c / dc, lo), hi)
    c, dc = fns["orth"](z, phase)
    xa = fns["xa"](z, phase)
    u = {"gait": lambda: -ca.mtimes(fns["K"](phase), xa), "passive": lambda: ca.DM.zeros(system.m),
         "given": lambda: u_given, "casadi": lambda: feedback.casadi_input(z, phase)}[mode]()
    drift, input_matrix = system.flow.functions
    dy = ca.vertcat(drift(z) + ca.mtimes(input_matrix(z), u), 0.5 * ca.mtimes([xa.T, Q, xa]) + ca.mtimes([u.T, R, u]))
    return ca.Function("hybrid_loop_rhs", [z, s, u_given], [phase, c, dc, dy])


def _closed_loop_rhs(system: HybridSystem, feedback, gait: HybridLinearFeedback, given=None):
    """``(t, (z, J)) -> (z', running cost)``: one compiled call where the input is the gait's feedback, zero (the
    passive walker, ``feedback`` None), ``given(t)`` (an open-loop input) or a feedback of the state and the phase
    with a ``casadi_input(z, s)`` method (the nonlinear series feedback,
    :class:`~orbitlib.synthesis.hybrid_series.HybridSeriesSolution`), and Newton for the phase converged; the Python
    coordinates otherwise."""
    n, m = system.n, system.m
    Q, R = constant_weights(gait.riccati.transverse.cost, n - 1, m)
    phased = hasattr(feedback, "casadi_input")
    mode = ("given" if given is not None else "gait" if feedback is gait else "passive" if feedback is None else
            "casadi" if phased else "")
    compiled = _compiled_rhs(system, gait, Q, R, mode, feedback) if mode else None
    lo, hi = feedback.interval if phased else (-np.inf, np.inf)

    def inside(phase: float) -> None:
        """:class:`~orbitlib.errors.OutsideTubeError` where the phase leaves the phased feedback's interval (its
        compiled form would clamp the phase and give an input of another point of the orbit)."""
        if not lo <= phase <= hi:
            raise OutsideTubeError(f"the state's phase {phase:.6g} lies outside the series feedback's interval "
                                   f"[{lo:.6g}, {hi:.6g}]: it strikes later or lands earlier than the series reaches "
                                   "(too far from the orbit)")

    def rhs(t, y):
        u_given = np.asarray(given(t), dtype=float).reshape(m) if given is not None else np.zeros(m)
        if compiled is not None:  # Newton from the closest sample, as HybridLinearFeedback.phase does
            start = gait.times[int(np.argmin(np.sum((gait.gamma - y[:n]) ** 2, axis=1)))]
            phase, c, dc, dy = compiled(y[:n], start, u_given)
            if float(dc) < 0 and abs(float(c)) <= 1e-12 * max(1.0, float(np.linalg.norm(y[:n]))):
                inside(float(phase))
                return np.array(dy).reshape(-1)
        t_phase, xa = gait.coordinates(y[:n])  # once per evaluation: the feedback of the gait uses the same coordinates
        inside(t_phase)
        u = (u_given if given is not None else gait.input(t_phase, xa) if feedback is gait else
             np.array(feedback.casadi_input(y[:n], t_phase), dtype=float).reshape(-1) if phased else
             feedback(y[:n]) if feedback is not None else np.zeros(m))
        dz = system.flow.drift(y[:n]) + system.flow.input_matrix(y[:n]) @ u
        return np.r_[dz, 0.5 * xa @ Q @ xa + u @ R @ u]

    return rhs


def _events(system: HybridSystem, fallen) -> list:
    """scipy's terminal events: the guard's downward zero, and the fall (if ``fallen`` is given)."""
    def hit(_t, y):
        return system.guard_value(y[:system.n])

    hit.terminal, hit.direction = True, -1
    events = [hit]
    if fallen is not None:
        def fall(_t, y):
            return -1.0 if fallen(y[:system.n]) else 1.0

        fall.terminal = True
        events.append(fall)
    return events


def simulate_hybrid_feedback(system: HybridSystem, feedback, z_start, steps: int, *, gait=None,
                             max_flight: float | None = None, rtol: float = 1e-10,
                             fallen=None, converged: float | None = None, inputs=None) -> HybridClosedLoop:
    """``z' = f(z) + g(z) u(z)`` through ``steps`` impacts, each located (a downward zero of the guard) and reset.

    Parameters
    ----------
    system : HybridSystem
        The plant (it may differ from the one the feedback was designed for, e.g. another slope).
    feedback : HybridLinearFeedback or orbitlib.synthesis.hybrid_series.HybridSeriesSolution or callable or None
        The feedback: the linear one; one of the state and the phase with a ``casadi_input(z, s) -> u`` method (the
        nonlinear series feedback, with the phase of ``gait``'s coordinates; it must belong to the same hybrid Riccati
        solution as ``gait``); a function ``z -> u``; or ``None`` (the passive walker, ``u = 0``; the cost then counts
        ``xa`` only).
    z_start : array_like
        The start (``guard > 0``).
    steps : int
        Impacts to simulate.
    gait : HybridLinearFeedback, optional
        Whose orbit measures the distances and the cost (default ``feedback``; required when ``feedback`` is None).
    max_flight : float, optional
        The longest flight searched for each impact (default three times the gait's period).
    rtol : float, optional
        DOP853's relative tolerance.
    fallen : callable, optional
        ``z -> bool``: the walker has fallen (the simulation stops with ``fell`` set).
    converged : float, optional
        Stop early once a post-impact state is this close to the gait's ``z0`` (the cost's tail beyond is of the
        order of its square).
    inputs : sequence of callable, optional
        Open-loop inputs in place of ``feedback``: step ``j`` applies ``inputs[j](t)``, ``t`` the time since the
        step's (actual) impact; ``steps`` is at most ``len(inputs)``.

    Returns
    -------
    HybridClosedLoop
        The steps, their post-impact states and distances, the cost and whether (and why) the walker stopped.

    Raises
    ------
    InvalidSettingsError
        Bad arguments.
    """
    require_instance(system, HybridSystem, "system", "simulate_hybrid_feedback")
    steps = positive_int(steps, "steps", "simulate_hybrid_feedback")
    gait = gait if gait is not None else feedback
    if not isinstance(gait, HybridLinearFeedback):
        raise InvalidSettingsError("simulate_hybrid_feedback needs a HybridLinearFeedback as feedback or gait")
    z = z_first = finite_vector(z_start, system.n, "z_start", "simulate_hybrid_feedback")
    orbit = gait.riccati.transverse.orbit
    max_flight = positive_float(max_flight if max_flight is not None else 3 * orbit.period, "max_flight",
                                "simulate_hybrid_feedback")
    n = system.n
    if inputs is not None:
        inputs = tuple(inputs)
        steps = min(steps, len(inputs))
        if not all(callable(u) for u in inputs):
            raise InvalidSettingsError("simulate_hybrid_feedback: inputs must be functions of the time since the impact")
    if hasattr(feedback, "casadi_input") and getattr(feedback, "riccati", None) is not gait.riccati:
        raise InvalidSettingsError("simulate_hybrid_feedback: the series feedback belongs to another hybrid Riccati "
                                   "solution than gait (other weights or another orbit); build both from the same one")
    rhs = _closed_loop_rhs(system, feedback, gait) if inputs is None else None
    events = _events(system, fallen)
    # the cost's absolute tolerance on the scale of the start's cost (a start near the gait costs |xa|^2, far below
    # 1); floored, or a start on the orbit (cost 0 so far) would ask for steps the integrator cannot take
    xa_first = gait.coordinates(z_first)[1]
    atol = np.r_[np.full(n, rtol * 1e-2), rtol * 1e-2 * max(float(xa_first @ xa_first), 1e-12)]
    t0, J, times, posts, flights, reason = 0.0, 0.0, [], [], [], ""
    for step in range(steps):
        step_rhs = rhs if inputs is None else _closed_loop_rhs(system, None, gait, inputs[step])
        try:
            sol = solve_ivp(step_rhs, (0.0, max_flight), np.r_[z, 0.0], method="DOP853", rtol=rtol, atol=atol,
                            events=events)
        except OutsideTubeError as exc:
            reason = f"the closed loop left the feedback's coordinates after step {len(posts)}: {exc}"
            break
        if sol.status == -1 or not np.all(np.isfinite(sol.y[:, -1])):
            reason = f"the closed loop could not be integrated after step {len(posts)}: {sol.message}"
            break
        J += float(sol.y[n, -1])
        flights.append((sol.t, sol.y[:n].T))
        if fallen is not None and sol.t_events[1].size:
            reason = f"fell at t = {t0 + sol.t_events[1][0]:.4g}"
            break
        if not sol.t_events[0].size:
            reason = f"no impact within {max_flight:.3g} after step {len(posts)}"
            break
        z_minus = sol.y_events[0][0][:n]
        z = system.reset_state(z_minus)
        t0 += float(sol.t_events[0][0])
        times.append(t0)
        posts.append(z)
        if converged is not None and np.linalg.norm(z - orbit.z0) <= converged:
            break
    posts_arr = np.array(posts).reshape(-1, n)
    dist = np.r_[np.linalg.norm(z_first - orbit.z0), np.linalg.norm(posts_arr - orbit.z0, axis=1)]
    return HybridClosedLoop(len(posts), np.array(times), posts_arr, dist, J, reason, tuple(flights))
