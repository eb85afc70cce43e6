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
    c, _ = fb.functions["orth"](z, phase)
    assert abs(float(c)) < 1e-10 and phase == fb.phase(z)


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
