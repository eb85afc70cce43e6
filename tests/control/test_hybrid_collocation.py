"""The optimal cost of a hybrid orbit (orbitlib.control.hybrid_collocation): multi-phase collocation with free impact
times on the rimless wheel with an ankle torque, checked by replaying its input on the plant (every impact found
where the transcription put it), against the feasible linear closed loop (never cheaper), and by how the linear
feedback's suboptimality scales with the distance to the gait (quadratically: J_linear - J_optimal = O(|xa|^4))."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicSpline

import orbitlib as ol
from orbitlib.control.hybrid_collocation import HybridCollocation, certified_hybrid_optimum
from orbitlib.control.hybrid_loop import hybrid_linear_feedback, simulate_hybrid_feedback
from orbitlib.errors import InvalidSettingsError
from orbitlib.examples import walkers


@pytest.fixture(scope="module")
def wheel():
    system, ref = walkers.rimless_wheel(), walkers.rimless_wheel_reference()
    orbit = ol.find_hybrid_orbit(system, [ref.post_impact_state[0], 1.2], 0.5)
    fb = hybrid_linear_feedback(ol.hybrid_riccati(ol.hybrid_transverse(orbit, ol.QuadraticCost([[1.0]], [[1.0]]))))
    return system, orbit, fb


def _start(orbit, d):
    return orbit.z0 + np.array([0.0, d])


def test_the_optimum_replayed_on_the_plant_impacts_where_the_transcription_says(wheel):
    """The optimal input of each step (a cubic spline through its knots), applied open loop to the wheel from the
    optimum's post-impact states, meets the guard at the optimum's step durations (to 1e-6 of a period: no impact
    missed, added or moved) and accumulates the optimum's running cost (to 1e-5)."""
    system, orbit, fb = wheel
    z = _start(orbit, 0.02)
    ocp = HybridCollocation(system, fb, 3, knots=81)
    sol = ocp.solve(z, ocp.guess_from_loop(simulate_hybrid_feedback(system, fb, z, 3, rtol=1e-10)))
    Q, R = 1.0, 1.0
    hit = lambda t, y: system.guard_value(y[:2])  # noqa: E731
    hit.terminal, hit.direction = True, -1
    running = 0.0
    for k in range(sol.steps):
        t_knots = np.linspace(0.0, sol.durations[k], sol.knots)
        u = CubicSpline(t_knots, sol.u[k][:, 0])

        def rhs(t, y, u=u):
            xa = fb.coordinates(y[:2])[1]
            return np.r_[system.flow.rhs(y[:2], [float(u(t))]), 0.5 * Q * xa @ xa + R * float(u(t)) ** 2]

        start = sol.z[k][0]
        out = solve_ivp(rhs, (0.0, 2 * sol.durations[k]), np.r_[start, 0.0], method="DOP853", rtol=1e-11,
                        atol=1e-13, events=hit)
        assert out.t_events[0].size == 1
        assert abs(out.t_events[0][0] - sol.durations[k]) < 1e-6 * orbit.period
        assert np.abs(out.y_events[0][0][:2] - sol.z[k][-1]).max() < 1e-6
        running += out.y_events[0][0][2]
        if k + 1 < sol.steps:
            assert np.abs(system.reset_state(sol.z[k][-1]) - sol.z[k + 1][0]).max() < 1e-10
    assert abs(running / (sol.cost - sol.terminal_cost) - 1) < 1e-5


def test_certified_optimum_is_below_the_linear_closed_loop_and_the_gap_is_quadratic(wheel):
    """J_optimal's error bound is below 1e-5, it is never above the feasible J_linear, and the linear feedback's relative
    suboptimality J_linear / J_optimal - 1 grows like |xa|^2 (the feedback is right to first order, so the gap is of
    fourth order in the cost): the ratio of the gaps at d = 2e-2 and 1e-2 is 4 (measured 4.15; 3 to 5 allowed)."""
    system, orbit, fb = wheel
    gaps = []
    for d in (1e-2, 2e-2):
        z = _start(orbit, d)
        lin = simulate_hybrid_feedback(system, fb, z, 60, converged=1e-9, rtol=1e-10)
        opt = certified_hybrid_optimum(system, fb, z, steps=(4, 8), knots=(41, 81, 161))
        # U_K is the cost of the optimum's input replayed on the wheel (then the linear loop): a control the plant
        # can apply, above the optimum to its bound and below the linear feedback's cost
        assert opt.bound <= 1e-5 and opt.value * (1 - opt.bound) <= opt.upper <= lin.cost
        gaps.append(lin.cost / opt.value - 1)
    assert gaps[0] > 1e-4, gaps  # measured 2.7e-3 at 1e-2
    assert 3 < gaps[1] / gaps[0] < 5, gaps


def test_bad_settings_are_refused(wheel):
    system, orbit, fb = wheel
    with pytest.raises(InvalidSettingsError, match="steps"):
        certified_hybrid_optimum(system, fb, orbit.z0 + 0.01, steps=(8, 4))
    with pytest.raises(InvalidSettingsError, match="knots"):
        certified_hybrid_optimum(system, fb, orbit.z0 + 0.01, knots=(41,))
    with pytest.raises(InvalidSettingsError):
        HybridCollocation(system, "feedback", 3)


def test_the_linear_closed_loops_cost_tends_to_the_quadratic_value(wheel):
    """Near the gait J_linear = V_lin (1 + O(|xa|)), V_lin = 1/2 xa^T P xa: an independent check of P through the
    nonlinear closed loop (relative gaps measured 7e-2 at 1e-2 and 7e-4 at 1e-4)."""
    system, orbit, fb = wheel
    gaps = []
    for d in (1e-2, 1e-4):
        z = _start(orbit, d)
        lin = simulate_hybrid_feedback(system, fb, z, 60, converged=1e-9, rtol=1e-10)
        t, xa = fb.coordinates(z)
        gaps.append(abs(lin.cost / fb.value(t, xa) - 1))
    assert gaps[1] < 3e-3 and gaps[1] < gaps[0] / 30, gaps
