"""The compass gait in closed loop with the hybrid Riccati feedback (orbitlib.control.hybrid_loop): phase-indexed
transverse coordinates, every impact located and reset, and a walker that recovers where the passive one does not."""

import numpy as np
import pytest

import orbitlib as ol
from orbitlib.control.hybrid_loop import hybrid_linear_feedback, simulate_hybrid_feedback
from orbitlib.examples import walkers


@pytest.fixture(scope="module")
def controlled():
    gait = walkers.compass_gait()
    orbit = ol.find_hybrid_orbit(gait, [-0.22, 0.32, 1.1, 0.38], 0.73)
    ric = ol.hybrid_riccati(ol.hybrid_transverse(orbit, ol.QuadraticCost(10 * np.eye(3), [[0.1]])))
    return gait, orbit, hybrid_linear_feedback(ric)


def test_on_the_orbit_the_coordinates_are_its_phase_and_zero(controlled):
    """gamma(t) has phase t and xa = 0, so u = 0 on the gait; a state off it has xa = Z(t)^T (z - gamma(t)) with
    gamma'(t) orthogonal to z - gamma(t)."""
    _, orbit, fb = controlled
    for t in (0.0, 0.3 * orbit.period, 0.9 * orbit.period):
        z = orbit.sample([t])[0]
        phase, xa = fb.coordinates(z)
        assert abs(phase - t) < 1e-8 and np.abs(xa).max() < 1e-8 and np.abs(fb(z)).max() < 1e-6
    z = orbit.sample([0.4 * orbit.period])[0] + np.array([0.01, -0.02, 0.03, 0.01])
    phase, xa = fb.coordinates(z)
    c, dc = fb.functions["orth"](z, phase)
    assert abs(float(c)) < 1e-10 and float(dc) < 0  # a minimum of the distance, not a maximum


def test_the_controlled_walker_recovers_where_the_passive_one_wanders_off(controlled):
    """From a 5 % perturbation of the post-impact state the controlled walker is back on its gait (1e-3) within 8
    steps; the passive walker, from the same state, ends on another motion (more than 0.1 away after 12 steps).
    Every step is an impact located and reset (no missed or duplicated impacts: the step times increase by about
    one period)."""
    gait, orbit, fb = controlled
    d = np.random.default_rng(1).normal(size=4)
    z_start = orbit.z0 + 0.05 * np.linalg.norm(orbit.z0) * d / np.linalg.norm(d)
    fallen = lambda z: abs(z[0]) > 1.2  # noqa: E731
    ctrl = simulate_hybrid_feedback(gait, fb, z_start, 12, fallen=fallen, rtol=1e-8)
    free = simulate_hybrid_feedback(gait, None, z_start, 12, gait=fb, fallen=fallen, rtol=1e-8)
    assert ctrl.steps == 12 and not ctrl.fell and ctrl.distances[8] < 1e-3  # measured 3e-7 after 8 steps
    assert np.all(np.abs(np.diff(ctrl.impact_times) / orbit.period - 1) < 0.2)
    assert free.distances[-1] > 0.1 or free.fell  # measured 1.59


def test_the_transverse_reset_map_linearizes_to_pi_and_matches_a_simulated_impact(controlled):
    """The nonlinear transverse reset map xa- -> (s-, s+, xa+): its Jacobian at 0 is the transverse jump Pi
    (measured 1e-10); at a heel strike located by the closed-loop simulation (scipy's event location, not the map's
    rootfinders), the phases and xa+ of the projected states agree with the map to 1e-8; and its second-order Taylor
    polynomial (CasADi's derivatives through the rootfinders) leaves a third-order remainder (halving xa- divides it
    by about 8)."""
    import casadi as ca

    from orbitlib.control.hybrid_loop import transverse_reset, transverse_reset_map

    gait, orbit, fb = controlled
    F = transverse_reset_map(fb)
    x = ca.MX.sym("x", 3)
    xa_plus = F(x)[2]
    J = np.array(ca.Function("J", [x], [ca.jacobian(xa_plus, x)])(np.zeros(3)))
    assert np.abs(J - fb.riccati.transverse.jump).max() < 1e-8
    z_start = orbit.z0 + np.array([0.01, -0.01, 0.03, 0.02])
    loop = simulate_hybrid_feedback(gait, None, z_start, 1, gait=fb, rtol=1e-12)
    z_minus = loop.flights[0][1][-1]
    s_minus, xa_minus = fb.coordinates(z_minus)
    s_plus, xa_after = fb.coordinates(gait.reset_state(z_minus))
    r = transverse_reset(fb, xa_minus)
    assert abs(r.s_minus - s_minus) < 1e-8 and abs(r.s_plus - s_plus) < 1e-8
    assert np.abs(r.xa_plus - xa_after).max() < 1e-8
    hess = [np.array(ca.Function("H", [x], [ca.hessian(xa_plus[i], x)[0]])(np.zeros(3))) for i in range(3)]
    direction = np.array([0.6, -0.7, 0.4])
    remainders = []
    for eps in (1e-2, 5e-3):
        d = eps * direction
        taylor = J @ d + 0.5 * np.array([d @ H @ d for H in hess])
        remainders.append(np.abs(transverse_reset(fb, d).xa_plus - taylor).max())
    assert 6 < remainders[0] / remainders[1] < 10, remainders
