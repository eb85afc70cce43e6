"""Closed-loop simulation of a feedback law on a plant, with the cost eq. (5) [cost_new_coordinates] accumulated.

The linear PRE controller ``u = -K(x0) xa``, ``K = 1/2 R^{-1} ga^T P`` (the linear counterpart of Theorem 3),
runs continuously or as a sampled-data controller (zero-order hold). The cost is integrated as an extra state, by
CVODES (the holds of a sampled-data loop by RK4 with step doubling); :func:`converged_linear_cost` doubles the
horizon until the tail of the cost is negligible.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

from ..errors import IntegrationError, InvalidSettingsError, OrbitlibError, OutsideRegionError
from ..core.checks import finite_vector, positive_float, positive_int
from ..core.integrate import checked, cvodes_integrator, failure_reason
from ..tools.interrupt import interruptible
from .plant import Plant

__all__ = ["ClosedLoopResult", "simulate_feedback", "closed_loop_simulator", "simulate_linear_feedback",
           "converged_linear_cost",
           "converged_feedback_cost", "simulate_state_feedback"]


@dataclass(frozen=True)
class ClosedLoopResult:
    """A closed-loop trajectory: times, plant states ``s``, transverse ``x``, inputs ``u`` and the cost ``J(t)``.

    Attributes
    ----------
    t : numpy.ndarray
        Output times, shape ``(N,)``.
    s, x : numpy.ndarray
        Plant states and their transverse coordinates, shape ``(N, n)``.
    u : numpy.ndarray
        Inputs, shape ``(N, m)``.
    cost_history : numpy.ndarray
        Accumulated cost ``J(t)``, shape ``(N,)``.
    horizon : float
        Length of the simulation.
    sample_time : float
        Hold time of a sampled-data loop; None for a continuous one.
    """

    t: np.ndarray = field(repr=False)
    s: np.ndarray = field(repr=False)
    x: np.ndarray = field(repr=False)
    u: np.ndarray = field(repr=False)
    cost_history: np.ndarray = field(repr=False)
    horizon: float
    sample_time: float | None

    @property
    def cost(self) -> float:
        """``J`` over the horizon."""
        return float(self.cost_history[-1])

    @property
    def final_distance(self) -> float:
        """``|xa|`` at the end of the horizon."""
        return float(np.linalg.norm(self.x[-1, 1:]))

    def tail(self, fraction: float = 0.5) -> float:
        """Cost accumulated over the last ``fraction`` of the horizon (small when the cost has converged).

        Parameters
        ----------
        fraction : float, optional
            Fraction of the horizon, counted from its end.

        Returns
        -------
        float
            ``J(horizon) - J((1 - fraction) horizon)``.
        """
        k = min(int(np.searchsorted(self.t, self.t[0] + (1 - fraction) * (self.t[-1] - self.t[0]) - 1e-12 *
                                    max(1.0, abs(self.t[-1])))), len(self.t) - 1)
        return float(self.cost_history[-1] - self.cost_history[k])

    def continued(self, later: "ClosedLoopResult") -> "ClosedLoopResult":
        """This loop followed by ``later``, a loop started from this one's last state (its times and cost shifted).

        Parameters
        ----------
        later : ClosedLoopResult
            The continuation (``later.s[0]`` equal to ``self.s[-1]``).

        Returns
        -------
        ClosedLoopResult
            The joined loop over ``self.horizon + later.horizon``.
        """
        return ClosedLoopResult(np.r_[self.t, later.t[1:] + self.t[-1]], np.vstack([self.s, later.s[1:]]),
                                np.vstack([self.x, later.x[1:]]), np.vstack([self.u, later.u[1:]]),
                                np.r_[self.cost_history, later.cost_history[1:] + self.cost_history[-1]],
                                self.horizon + later.horizon, self.sample_time)


def simulate_feedback(plant: Plant, feedback: Callable, s0, horizon: float, *, sample_time: float | None = None,
                      samples: int = 2001, rtol: float = 1e-10) -> ClosedLoopResult:
    """Simulate ``s' = F(s) + G(s) u`` under ``u = feedback(s)`` (a CasADi expression of the symbol ``s``).

    With ``sample_time`` the input is computed at ``t_k = k * sample_time`` and held (zero-order hold). Each hold is
    then integrated by the classical Runge-Kutta method with substeps doubled until two results agree to ``rtol``
    (``orbitlib.control.simulate.RK4_SUBSTEPS``); where they never do (a stiff or fast loop, or holds long for
    the dynamics), by CVODES at ``rtol``, one integration per hold (whose errors add up over the holds).

    Parameters
    ----------
    plant : Plant
        The plant and its cost.
    feedback : callable
        ``feedback(s)`` returning the ``m`` inputs as a CasADi expression of the state symbol.
    s0 : array_like
        Initial plant state, shape ``(n,)``.
    horizon : float
        Length of the simulation.
    sample_time : float or None, optional
        Hold time of a sampled-data loop; None for a continuous loop.
    samples : int, optional
        Number of output times of a continuous loop.
    rtol : float, optional
        CVODES relative tolerance; of a sampled-data loop, the agreement the RK4 step doubling must reach.

    Returns
    -------
    ClosedLoopResult
        The trajectory and its cost.

    Raises
    ------
    IntegrationError
        The closed loop could not be integrated (the feedback may not stabilise from ``s0``).
    OutsideTubeError
        The trajectory leaves the tube of the transverse coordinates (:meth:`~orbitlib.core.system.TransverseSystem.check_in_tube`).
    InvalidSettingsError
        ``s0`` is not ``n`` finite numbers, ``horizon``, ``samples``, ``sample_time``, ``rtol`` are not positive,
        or the horizon is shorter than half a sample.
    """
    n, m = plant.n, plant.m
    where = "simulate_feedback"
    s0 = finite_vector(s0, n, "s0", where)
    horizon, rtol = positive_float(horizon, "horizon", where), positive_float(rtol, "rtol", where)
    samples = positive_int(samples, "samples", where, minimum=2)
    if sample_time is not None:
        sample_time = positive_float(sample_time, "sample_time", where)
    if sample_time is None:
        return closed_loop_simulator(plant, feedback, samples=samples, rtol=rtol)(s0, horizon)
    steps = int(round(horizon / sample_time))
    if steps < 1:
        raise InvalidSettingsError(f"{where}: the horizon {horizon:g} is shorter than half the sample time "
                                   f"{sample_time:g}; give a horizon of at least one sample")
    ode, u_fn = _held_functions(plant, feedback)
    y0 = np.r_[s0, 0.0]
    held = _held_by_rk4(ode, u_fn, y0, steps, sample_time, rtol)
    if held is None:  # not certified by step doubling (a stiff or fast loop): CVODES, adaptive
        held = _held_by_cvodes(ode, u_fn, y0, steps, sample_time, rtol)
    traj, us = held
    uu = np.vstack([us, us[-1:]])
    t = np.arange(steps + 1) * sample_time
    X = plant.to_x(traj[:, :n])
    plant.problem.system.check_in_tube(X, t)
    return ClosedLoopResult(t, traj[:, :n], X, uu, traj[:, -1], float(horizon), sample_time)


#: Substeps per hold interval of the classical Runge-Kutta method: doubled from the first up to the last until two
#: successive results agree (``_held_by_rk4``); beyond 64, CVODES per hold costs about as much.
RK4_SUBSTEPS = (4, 8, 16, 32, 64)


def _held_functions(plant: Plant, feedback: Callable) -> tuple[ca.Function, ca.Function]:
    """``(s, u) -> (F(s) + G(s) u, L(s, u))`` and ``s -> feedback(s)``: what the holds of a sampled-data loop
    integrate (:func:`_held_by_rk4`, :func:`_held_by_cvodes`)."""
    s, up = ca.SX.sym("s", plant.n), ca.SX.sym("u", plant.m)
    ode = ca.Function("zoh_ode", [s, up], [ca.vertcat(plant.rhs_fn(s, up), plant.stage_cost_expr(s, up))])
    return ode, ca.Function("u", [s], [feedback(s)])


def _held_run(ode: ca.Function, u_fn: ca.Function, steps: int, sample_time: float, substeps: int) -> ca.Function:
    """``y_0 -> (y_1..y_N, u_0..u_{N-1})``: the sampled-data loop with ``substeps`` RK4 steps per hold interval, all
    intervals in one mapped call; ``y = (s, J)``, the cost of each interval integrated from 0 and summed after."""
    n1 = ode.size1_out(0)
    n = n1 - 1
    w, u = ca.SX.sym("w", n1), ca.SX.sym("u", ode.size1_in(1))
    h = sample_time / substeps
    k1 = ode(w[:n], u)
    k2 = ode(w[:n] + h / 2 * k1[:n], u)
    k3 = ode(w[:n] + h / 2 * k2[:n], u)
    k4 = ode(w[:n] + h * k3[:n], u)
    rk4 = ca.Function("rk4", [w, u], [w + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)]).fold(substeps)
    y = ca.MX.sym("y", n1)
    u_k = u_fn(y[:n])
    end = rk4(ca.vertcat(y[:n], 0), u_k)
    return ca.Function("zoh_rk4", [y], [ca.vertcat(end[:n], y[n] + end[n]), u_k]).mapaccum("zoh_rk4_run", steps)


def _held_by_rk4(ode, u_fn, y0: np.ndarray, steps: int, sample_time: float, rtol: float):
    """The sampled-data loop by RK4 with the substeps doubled (:data:`RK4_SUBSTEPS`) until two results agree to
    ``rtol``: every state and the running cost within ``rtol * (scale + 1e-2)`` of the coarser result at every
    sample, ``scale`` the component's largest magnitude along the loop (``1e-2 * rtol`` is CVODES' absolute
    tolerance here). Returns the finer result as ``(trajectory (N + 1, n + 1), inputs (N, m))``; ``None`` if no two
    agree. A level with non-finite values (RK4 unstable at that step) goes on to the next.

    Each hold is smooth (the input is constant), so the error falls 16-fold per doubling and the accepted result is
    about ``rtol / 16`` from the exact one. On Table 1's E6 loops (1998 holds of 10/999 s over 20 s): 4 and 8
    substeps agree (30-60 ms), and the cost is within 3e-11 of CVODES at ``rtol = 1e-13``, where CVODES at ``1e-10``
    took 240 ms and was 5e-8 off (it carried the cost through the 1998 restarts)."""
    prev = None
    with interruptible():
        for k in RK4_SUBSTEPS:
            ys, us = (np.array(v, dtype=float) for v in _held_run(ode, u_fn, steps, sample_time, k)(y0))
            if not (np.all(np.isfinite(ys)) and np.all(np.isfinite(us))):
                prev = None
                continue
            traj = np.vstack([y0, ys.T])
            if prev is not None:
                bound = rtol * (np.max(np.abs(traj), axis=0) + 1e-2)
                if np.all(np.abs(traj - prev) <= bound):
                    return traj, us.T
            prev = traj
    return None


def _held_by_cvodes(ode, u_fn, y0: np.ndarray, steps: int, sample_time: float, rtol: float):
    """The sampled-data loop by CVODES at ``rtol``, one integration per hold (each interval's cost from 0), all in one
    mapped call; a failure is reported with the start of the first hold that fails."""
    n, m = ode.size1_in(0), ode.size1_in(1)
    s, up, Jv = ca.SX.sym("s", n), ca.SX.sym("u", m), ca.SX.sym("J")
    integ = cvodes_integrator("zoh", {"x": ca.vertcat(s, Jv), "p": up, "ode": ode(s, up)}, 0.0, sample_time,
                              rtol=rtol)
    y = ca.MX.sym("y", n + 1)
    u_k = u_fn(y[:n])
    end = integ(x0=ca.vertcat(y[:n], 0), p=u_k)["xf"]
    run = ca.Function("zoh_step", [y], [ca.vertcat(end[:n], y[n] + end[n]), u_k]).mapaccum("zoh_run", steps)
    try:
        with interruptible():
            ys, us = run(y0)
    except RuntimeError as exc:
        t_fail = _first_failed_hold(integ, u_fn, y0, steps, sample_time)
        raise IntegrationError(f"sampled-data closed loop failed at t = {t_fail:.3g}: "
                               f"{failure_reason(exc)}") from exc
    return np.vstack([y0, checked(ys, "sampled-data closed loop").T]), np.array(us, dtype=float).T


def closed_loop_simulator(plant: Plant, feedback: Callable, *, samples: int = 2001,
                          rtol: float = 1e-10) -> Callable:
    """The continuous closed loop ``s' = F(s) + G(s) u(s)`` with the cost eq. (5) [cost_new_coordinates], built once,
    to simulate from many states and horizons.

    The loop is integrated in the normalized time ``tau = t / horizon`` with the horizon as CVODES' parameter, so one
    integrator serves every horizon (:func:`converged_feedback_cost` doubles it; a map of costs over initial states
    starts it from each). :func:`simulate_feedback` without ``sample_time`` is ``closed_loop_simulator(plant,
    feedback, samples=samples, rtol=rtol)(s0, horizon)``.

    Parameters
    ----------
    plant : Plant
        The plant and its cost.
    feedback : callable
        ``feedback(s)`` returning the ``m`` inputs as a CasADi expression of the state symbol (called once, here).
    samples : int, optional
        Number of output times, equally spaced over the horizon.
    rtol : float, optional
        CVODES relative tolerance.

    Returns
    -------
    callable
        ``(s0, horizon) -> ClosedLoopResult``, raising as :func:`simulate_feedback` does.

    Raises
    ------
    InvalidSettingsError
        ``samples`` or ``rtol`` is not positive.
    """
    where = "closed_loop_simulator"
    n = plant.n
    rtol = positive_float(rtol, "rtol", where)
    samples = positive_int(samples, "samples", where, minimum=2)
    s, Jv, T = ca.SX.sym("s", n), ca.SX.sym("J"), ca.SX.sym("T")
    u = feedback(s)
    ode = T * ca.vertcat(plant.rhs_fn(s, u), plant.stage_cost_expr(s, u))
    tau = np.linspace(0.0, 1.0, samples)
    integ = cvodes_integrator("closed_loop", {"x": ca.vertcat(s, Jv), "p": T, "ode": ode}, 0.0, tau[1:], rtol=rtol)
    u_fn = ca.Function("u", [s], [u]).map(samples)

    def simulate(s0, horizon: float) -> ClosedLoopResult:
        s0 = finite_vector(s0, n, "s0", where)
        horizon = positive_float(horizon, "horizon", where)
        try:
            with interruptible():
                out = checked(integ(x0=np.r_[s0, 0.0], p=horizon)["xf"], "closed loop").T
        except RuntimeError as exc:
            raise IntegrationError("closed-loop simulation failed (the feedback may not stabilise from here): "
                                   f"{failure_reason(exc)}") from exc
        traj = np.vstack([np.r_[s0, 0.0], out])
        t = horizon * tau
        uu = np.array(u_fn(traj[:, :n].T), dtype=float).T
        X = plant.to_x(traj[:, :n])
        plant.problem.system.check_in_tube(X, t)
        return ClosedLoopResult(t, traj[:, :n], X, uu, traj[:, -1], float(horizon), None)

    return simulate


def _first_failed_hold(integ: ca.Function, u_fn: ca.Function, y0: np.ndarray, steps: int, sample_time: float) -> float:
    """The start of the first hold interval whose integration fails, by stepping through them one by one as the
    one-call loop does (each hold's cost from 0; run only after that loop has failed, to say where)."""
    y = y0
    with interruptible():
        for k in range(steps):
            try:
                end = np.array(integ(x0=np.r_[y[:-1], 0.0], p=u_fn(y[:-1]))["xf"], dtype=float).reshape(-1)
            except RuntimeError:
                return k * sample_time
            y = np.r_[end[:-1], y[-1] + end[-1]]
            if not np.all(np.isfinite(y)):
                return k * sample_time
    return steps * sample_time


def simulate_linear_feedback(plant: Plant, riccati, s0, horizon: float, **kwargs) -> ClosedLoopResult:
    """The linear PRE controller ``u = -1/2 R^{-1} ga(x0)^T P(x0) xa`` (Section 6) in closed loop on ``plant``.

    Parameters
    ----------
    plant : Plant
        The plant and its cost.
    riccati : PeriodicRiccatiSolution
        The periodic Riccati solution ``P`` of the plant's problem.
    s0 : array_like
        Initial plant state, shape ``(n,)``.
    horizon : float
        Length of the simulation.
    **kwargs
        Passed to :func:`simulate_feedback` (``sample_time``, ``samples``, ``rtol``).

    Returns
    -------
    ClosedLoopResult
        The trajectory and its cost.

    Raises
    ------
    IntegrationError
        The closed loop could not be integrated.
    """
    return simulate_feedback(plant, lambda s: plant.feedback_expr(s, riccati), s0, horizon, **kwargs)


def converged_feedback_cost(plant: Plant, feedback: Callable, s0, *, horizon: float = 10.0,
                            max_horizon: float = 1280.0, rel_tol: float = 1e-9, **kwargs) -> ClosedLoopResult:
    """The infinite-horizon cost of ``u = feedback(s)``, by doubling the horizon until the cost has converged.

    The horizon doubles until the cost of its second half is below ``rel_tol`` of the total (or ``max_horizon`` is
    reached; the result's ``tail()`` says how far it converged). The loop is autonomous, so each doubling continues
    the simulation from the last state instead of starting again (a sampled-data loop starts again).

    Parameters
    ----------
    plant : Plant
        The plant and its cost.
    feedback : callable
        ``feedback(s)`` returning the inputs as a CasADi expression of the state symbol.
    s0 : array_like
        Initial plant state, shape ``(n,)``.
    horizon : float, optional
        First horizon.
    max_horizon : float, optional
        Longest horizon.
    rel_tol : float, optional
        Relative cost of the second half of the horizon that counts as converged.
    **kwargs
        Passed to :func:`simulate_feedback`.

    Returns
    -------
    ClosedLoopResult
        The closed loop over the last horizon tried.

    Raises
    ------
    IntegrationError
        The closed loop could not be integrated.
    InvalidSettingsError
        A state, horizon, ``samples``, ``rtol`` or ``sample_time`` that :func:`simulate_feedback` refuses.
    TypeError
        A keyword argument :func:`simulate_feedback` does not take.
    """
    sampled = kwargs.get("sample_time") is not None
    if not sampled:  # one integrator for every horizon (a keyword it does not take is its TypeError)
        run = closed_loop_simulator(plant, feedback, **{k: v for k, v in kwargs.items() if k != "sample_time"})
    res = simulate_feedback(plant, feedback, s0, horizon, **kwargs) if sampled else run(s0, horizon)
    while res.tail() > rel_tol * max(1e-300, res.cost) and 2 * horizon <= max_horizon:
        if not sampled:
            res = res.continued(run(res.s[-1], horizon))
        else:
            res = simulate_feedback(plant, feedback, s0, 2 * horizon, **kwargs)
        horizon *= 2
    return res


def converged_linear_cost(plant: Plant, riccati, s0, **kwargs) -> ClosedLoopResult:
    """The infinite-horizon cost of the linear PRE controller (:func:`converged_feedback_cost` of its closed loop).

    Parameters
    ----------
    plant : Plant
        The plant and its cost.
    riccati : PeriodicRiccatiSolution
        The periodic Riccati solution ``P`` of the plant's problem.
    s0 : array_like
        Initial plant state, shape ``(n,)``.
    **kwargs
        Passed to :func:`converged_feedback_cost`.

    Returns
    -------
    ClosedLoopResult
        The closed loop over the last horizon tried.

    Raises
    ------
    IntegrationError
        The closed loop could not be integrated.
    """
    return converged_feedback_cost(plant, lambda s: plant.feedback_expr(s, riccati), s0, **kwargs)


def _feedback_at(feedback: Callable, x: np.ndarray, t: float):
    """``feedback(x)``; an :class:`~orbitlib.errors.OutsideRegionError` carries the state (``state``) and the time
    (``time``, of the integrator's stage near the trajectory) where the closed loop left the feedback's region."""
    try:
        return feedback(x)
    except OutsideRegionError as exc:
        if getattr(exc, "state", None) is None:
            exc.state, exc.time = np.array(x, dtype=float), float(t)
        raise


def simulate_state_feedback(problem, feedback: Callable, x_init, horizon: float, *, samples: int = 1001,
                            rtol: float = 1e-8) -> ClosedLoopResult:
    """``x' = F(x) + G(x) u(x)`` on the transverse system of ``problem`` with a numpy feedback ``u(x)``, and its cost.

    Parameters
    ----------
    problem : OrbitalProblem
        The problem in transverse coordinates.
    feedback : callable
        ``u(x)`` returning the ``m`` inputs (numpy) at the transverse state ``x``.
    x_init : array_like
        Initial transverse state, shape ``(n,)``.
    horizon : float
        Length of the simulation.
    samples : int, optional
        Number of output times.
    rtol : float, optional
        Relative tolerance of the DOP853 integrator.

    Returns
    -------
    ClosedLoopResult
        The trajectory (``s = x``) and its cost; its ``wall_time`` attribute holds the seconds taken.

    Raises
    ------
    IntegrationError
        The integrator failed.
    OutsideTubeError
        The trajectory leaves the tube of the transverse coordinates (:meth:`~orbitlib.core.system.TransverseSystem.check_in_tube`).
    OutsideRegionError
        Raised by ``feedback`` (e.g. a :class:`~orbitlib.synthesis.feedback.LaminationFeedback` outside its region),
        with the state and the time where it was raised as its ``state`` and ``time`` attributes.
    InvalidSettingsError
        ``x_init`` is not ``n`` finite numbers, ``horizon``, ``samples`` or ``rtol`` are not positive, or
        ``feedback`` does not return ``m`` finite inputs at ``x_init``.
    """
    sys = problem.system
    n = problem.n
    where = "simulate_state_feedback"
    x_init = finite_vector(x_init, n, "x_init", where)
    horizon, rtol = positive_float(horizon, "horizon", where), positive_float(rtol, "rtol", where)
    samples = positive_int(samples, "samples", where, minimum=2)
    sys.check_in_tube(x_init[None], np.zeros(1))
    try:
        u0 = np.asarray(_feedback_at(feedback, x_init, 0.0), dtype=float).reshape(-1)
    except OrbitlibError:
        raise  # the feedback's own typed error (e.g. OutsideRegionError), not a malformed feedback
    except (TypeError, ValueError) as exc:
        raise InvalidSettingsError(f"{where}: feedback(x) must return {problem.m} numbers, got {exc}") from exc
    if u0.size != problem.m or not np.all(np.isfinite(u0)):
        raise InvalidSettingsError(f"{where}: feedback(x_init) must return {problem.m} finite inputs, got {u0}")

    def rhs(t, y):
        x = y[:n]
        u = _feedback_at(feedback, x, t)
        return np.r_[sys.rhs(x, u), problem.stage_cost(x, u)]

    t_eval = np.linspace(0.0, horizon, samples)
    t0 = time.perf_counter()
    sol = solve_ivp(rhs, [0.0, horizon], np.r_[x_init, 0.0], t_eval=t_eval, rtol=rtol,
                    atol=rtol * 1e-3, method="DOP853")
    if not sol.success:
        raise IntegrationError(f"closed-loop simulation failed: {sol.message}")
    x = sol.y[:n].T
    sys.check_in_tube(x, sol.t)
    u = np.array([feedback(v) for v in x])
    res = ClosedLoopResult(sol.t, x, x, u, sol.y[n], float(horizon), None)
    object.__setattr__(res, "wall_time", time.perf_counter() - t0)
    return res
