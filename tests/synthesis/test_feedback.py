"""Theorem 3: the feedback interpolated from L, against the collocation optimum inside its region, its region's
boundary in a closed loop, the HJE residual and the interpolant's order."""

import numpy as np
import pytest

from orbitlib.control.collocation import DirectCollocation, multistart
from orbitlib.control.plant import Plant
from orbitlib.control.simulate import simulate_state_feedback
from orbitlib.errors import OutsideRegionError
from orbitlib.synthesis.feedback import _PeriodicCubicGrid, hje_residual


def test_feedback_matches_the_optimum_inside_its_region(ms, ms_lamination):
    problem, ham, ric = ms
    lam, fb = ms_lamination
    plant = Plant.from_transverse(problem)
    ocp = DirectCollocation(plant, scheme="hermite-simpson", knots=600, horizon=10.0, terminal=ric)
    for x0 in (np.array([0.5, 0.3]), np.array([2.5, -0.3]), np.array([4.0, 0.8])):
        assert fb.inside(x0)
        J_fb = simulate_state_feedback(problem, fb, x0, 20.0).cost
        J_opt = multistart(ocp, x0, ric).best.cost
        assert J_fb >= J_opt * (1 - 1e-3)
        assert J_fb <= J_opt * 1.01, (x0, J_fb, J_opt)
    with pytest.raises(OutsideRegionError, match="outside the region"):
        fb(np.array([0.0, 200.0]))


def test_a_closed_loop_that_leaves_the_region_says_where_and_when(ms, ms_lamination):
    """The feedback's OutsideRegionError reaches the caller as itself (not as a malformed feedback), with the state
    and the time where it was raised; the reach along a ray is the region's boundary on it."""
    problem, _, _ = ms
    _, fb = ms_lamination
    x_out = np.array([0.3, 1.2 * fb.reach([0.3, 1.0])])
    assert not fb.inside(x_out) and fb.inside([0.3, 0.9 * fb.reach([0.3, 1.0])])
    with pytest.raises(OutsideRegionError) as start:
        simulate_state_feedback(problem, fb, x_out, 5.0)
    assert np.allclose(start.value.state, x_out) and start.value.time == 0.0

    def pushed_out(x):  # the lamination feedback, but pushing x1 away from the orbit: it must leave the region
        return -fb(x) + 3.0 * np.sign(x[1])

    with pytest.raises(OutsideRegionError) as later:
        simulate_state_feedback(problem, pushed_out, np.array([0.3, 0.5]), 50.0)
    x_left, t_left = later.value.state, later.value.time
    assert t_left > 0 and not fb.inside(x_left) and abs(x_left[1]) > 0.5


def test_hje_residual_inside_the_certified_region(ms_lamination):
    lam, fb = ms_lamination
    X0, X1 = np.meshgrid(np.linspace(0, 2 * np.pi, 24), np.linspace(-0.6, 3.0, 20))
    res = hje_residual(fb, np.column_stack([X0.ravel(), X1.ravel()]))
    # certified at the interpolation nodes: |H| <= atol + tol * scale; between them within 50 % of that
    assert res["coverage"] > 0.5 and res["max_excess"] <= 1.5 and res["max_relative"] <= 1.5 * fb.tol


def test_periodic_cubic_grid_is_fourth_order():
    """The n = 3 feedback's interpolant: periodic in x0 and the angle, error falling like h^4 on a smooth function."""
    f = lambda x0, a, w: np.sin(x0) * np.cos(2 * a) * w**2 + np.cos(a + x0)  # noqa: E731
    rng = np.random.default_rng(1)
    pts = rng.uniform([0, 0, 0.2], [2 * np.pi, 2 * np.pi, 1.8], size=(50, 3))
    errs = []
    for N in (16, 32):
        w = np.linspace(0.0, 2.0, N + 1)
        X0, A, W = np.meshgrid(np.arange(N) * 2 * np.pi / N, np.arange(N) * 2 * np.pi / N, w, indexing="ij")
        grid = _PeriodicCubicGrid(f(X0, A, W)[..., None], 2 * np.pi, w)
        errs.append(max(abs(grid(*p)[0] - f(*p)) for p in pts))
        assert abs(grid(2 * np.pi + 0.3, -0.2, 1.0)[0] - f(0.3, -0.2, 1.0)) < 10 * errs[-1]  # periodic in both
    assert errs[1] < errs[0] / 8 and errs[1] < 5e-3  # linear interpolation would give a ratio of 4
