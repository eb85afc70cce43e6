"""Beyond the paper: the family Gamma(e), the NHIM splitting, the lamination L, V, the HJE and the feedback."""

import numpy as np
import pytest

import orbitlib as ol
from orbitlib.paper import systems
from orbitlib.paper.cases import CASES, analyse_case, build_case
from orbitlib.control.collocation import DirectCollocation, multistart
from orbitlib.synthesis.continuation import continue_family, hyperbolicity_gap, invariant_circle
from orbitlib.errors import OutsideRegionError
from orbitlib.synthesis.feedback import _PeriodicCubicGrid, hje_residual
from orbitlib.control.simulate import simulate_state_feedback
from orbitlib.synthesis.lamination import LaminationError, _box_factor
from orbitlib.synthesis.nhim import (circle_transition_matrices, nhim_splitting, splitting_from_segments,
                                     stable_floquet_frame)
from orbitlib.control.plant import Plant
from perturbation import assert_tolerance_above_noise, spread_under_perturbation


@pytest.fixture(scope="module")
def ms():
    problem = systems.mass_spring_problem("derived")
    ham = ol.hamiltonian_system(problem)
    ric = ol.solve_periodic_riccati(ol.linearize(ham).periodic_lq())
    return problem, ham, ric


@pytest.fixture(scope="module")
def ms_lamination(ms):
    objs = build_case("mass-spring")  # phases=128, s_max=15, s_samples=201, 0.95 < 1 + x1 < 61
    return objs.lamination, objs.feedback


def test_family_of_invariant_circles(ms):
    """Proposition 2: Gamma(e) on H = e with return time tau(e), tau(0) = T, through a smooth branch."""
    problem, ham, _ = ms
    fam = continue_family(ham, 0.3, step=0.1)
    assert "reached e = 0.3" in fam.stop_reason and "reached e = -0.3" in fam.stop_reason
    c0 = fam.circle(0.0)
    assert abs(c0.tau - 2 * np.pi) < 1e-10 and np.allclose(c0.q0, 0.0)
    for c in fam.circles:
        assert abs(ham.H(c.q0) - c.e) < 1e-9  # on the level set H = e
        end = ham.flow(c.q0, [0.0, c.tau])[-1]
        assert abs(end[0] - 2 * np.pi) < 1e-7 and np.allclose(end[1:], c.q0[1:], atol=1e-7)  # closes after tau(e)
        assert hyperbolicity_gap(c.monodromy) > 0.5
    assert np.all(np.diff(fam.tau) > 0)  # tau increases with e on this branch


def test_satellite_family_loses_normal_hyperbolicity_for_positive_e():
    ham = ol.hamiltonian_system(systems.satellite_problem())
    fam = continue_family(ham, 0.2, step=0.02)
    assert "normal hyperbolicity lost" in fam.stop_reason and "reached e = -0.2" in fam.stop_reason
    assert 0.005 < fam.e.max() < 0.1


def test_nhim_splitting_along_gamma0(ms):
    """Theorem 1 and Lemmas 5–7 on Gamma_0: splitting, rates, p0 = 0 on N^s, projectability."""
    problem, ham, ric = ms
    sp = nhim_splitting(ham, invariant_circle(ham, 0.0), segments=64)
    mono = ol.monodromy(ol.linearize(ham))
    assert np.allclose(sp.multipliers_stable, mono.multipliers.stable, rtol=1e-6)
    assert np.allclose(sp.multipliers_unstable, mono.multipliers.unstable, rtol=1e-6)
    assert np.allclose(sp.multipliers_center, 1.0, atol=1e-6)
    assert sp.a < 0.01 and sp.closure < 1e-10
    assert sp.p0_component_of_stable() < 1e-10  # Lemma 5
    assert sp.projectability().min() > 0.1  # Lemma 7: N^s projects onto the xa-space
    # the growth estimates of ineq. (18) [nhim_estimates]
    k = sp.growth["k"]
    assert k[-1] == 200  # a window long enough for a non-normal transient
    assert np.all(sp.growth["log10_stable"] <= np.log10(sp.C_s) + k * np.log10(sp.a) + 1e-9)
    assert np.all(sp.growth["center"] <= sp.C_c * (1 + k) * (1 + 1e-9))
    # the NHIM definition's products (ineq. (II.2) [nhim_contraction_appdx]) for rho = 0..3 decay exponentially
    # (the centre grows only linearly)
    for rho in range(4):
        stable, unstable = sp.rho_products(rho)
        assert stable[-1] - stable[100] < 100 * 0.5 * np.log10(sp.a) and unstable[-1] - unstable[100] < 0
    assert 0.3 < sp.stable_unstable_angle() <= np.pi / 2


def test_a_normally_elliptic_circle_has_no_splitting():
    """Past the satellite's Krein collision (e = 0.022) the normal multipliers lie on the unit circle: a typed error,
    not a = 0 and C = 0."""
    from orbitlib.paper import systems

    ham = ol.hamiltonian_system(systems.satellite_problem())
    circle = invariant_circle(ham, 0.022, guess=invariant_circle(ham, 0.015))
    with pytest.raises(ol.UnitCircleMultiplierError, match="normally elliptic"):
        nhim_splitting(ham, circle, segments=16)


def test_power_norms_without_underflow_and_the_transient_of_a_non_normal_rate():
    """log10 |L^k| by normalised products agrees with matrix_power where that does not underflow, and follows a fast
    rate (0.003^200 = 1e-505) where it does; a non-normal restriction (0.97 with a large coupling) peaks after
    dozens of periods, which the default window of 200 powers sees."""
    from orbitlib.synthesis.nhim import _log10_power_norms

    L = np.array([[0.97, 5.0], [0.0, 0.96]])
    ref = np.array([np.log10(np.linalg.norm(np.linalg.matrix_power(L, k), 2)) for k in range(201)])
    got = _log10_power_norms(L, 200)
    assert np.max(np.abs(got - ref)) < 1e-12
    assert 20 < int(np.argmax(got)) < 60 and got.max() > 1.5  # peaks at k = 28, |L^28| = 54
    fast = _log10_power_norms(np.array([[0.003]]), 200)
    assert np.isclose(fast[-1], 200 * np.log10(0.003), rtol=1e-12)


def test_nhim_splitting_is_invariant_off_gamma0(ms):
    problem, ham, _ = ms
    c = invariant_circle(ham, 0.2)
    sp = nhim_splitting(ham, c, segments=32)
    from orbitlib.synthesis.nhim import circle_transition_matrices

    _, _, mats = circle_transition_matrices(ham, c, 32)
    M = np.eye(4)
    for P in mats:
        M = P @ M
    for B in (sp.T_s[0], sp.T_u[0], sp.T_c[0]):
        L = np.linalg.lstsq(B, M @ B, rcond=None)[0]
        assert np.allclose(M @ B, B @ L, atol=1e-7 * np.abs(M).max())


def test_lamination_checks(ms_lamination):
    """Proposition 3: H = 0 on L, omega|L = 0, dV = p dx, projectable region."""
    lam, _ = ms_lamination
    x, p, V = lam.samples()
    assert lam.max_H < 1e-6 * max(1.0, V.max()) and lam.max_omega < 1e-3 and lam.max_dV_mismatch <= 1e-4
    assert np.all(V >= -1e-14)
    assert x[:, 1].min() < -0.5 and x[:, 1].max() > 1.0  # the region reaches well beyond the linear regime
    near = (np.abs(x[:, 1]) < 2e-3) & (np.abs(x[:, 1]) > 1e-4)
    assert near.any()
    lam_ric = ol.solve_periodic_riccati(ol.linearize(lam.hamiltonian).periodic_lq())
    V_lin = 0.5 * lam_ric(x[near, 0])[:, 0, 0] * x[near, 1] ** 2  # V = 1/2 P x1^2 + O(x1^3) near the orbit
    assert np.max(np.abs(V[near] / V_lin - 1)) < 1e-2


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


def test_the_feedback_at_table_1s_states_reaches_the_optimum_where_it_is_defined():
    """The nonlinear feedback from Table 1's printed states: on every row it can run, its closed-loop cost is the
    optimum (measured <= 1.3e-5), never above the linear controller's; every other row says why it has no cost."""
    from orbitlib.paper.table_feedback import table_feedback

    res = table_feedback("t1")
    ran = [r for r in res.rows if r.J_feedback is not None]
    assert len(ran) >= 8
    for r in ran:
        assert abs(r.feedback_vs_optimal) < 1e-4, r
        assert r.J_feedback <= r.J_linear * (1 + 1e-9), r
    for r in res.rows:
        if r.J_feedback is None:
            assert r.reason, r
            if r.left_at is not None:  # left the region later, or started outside it
                assert r.left_time > 0 or r.reach < np.linalg.norm(r.x[1:]), r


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


def test_box_factor_freezes_trajectories_at_the_faces():
    """The time reparametrisation of the backward sweep: 1 inside, 0 on the faces of the box."""
    import casadi as ca

    q = ca.SX.sym("q", 4)
    fn = ca.Function("phi", [q], [_box_factor(q, 2, np.array([-1.0]), np.array([2.0]), 1e3, 1e-2)])
    assert abs(float(fn([0, 0.5, 0, 0])) - 1.0) < 1e-12
    assert float(fn([0, -1.0, 0, 0])) == 0.0 and float(fn([0, 2.0, 0, 0])) == 0.0
    assert 0.0 < float(fn([0, 1.995, 0, 0])) < 0.3


def test_negative_stable_multiplier_is_refused():
    """A fibre that turns over once per period (negative multiplier) gets a clear error, not a wrong L."""

    class FakeSplitting:  # N^s spanned by e_1 with multiplier -0.5 (one segment flips it, the other halves it)
        tau = 2 * np.pi
        T_s = np.array([np.eye(4)[:, :1]] * 3)
        segment_matrices = np.array([np.diag([-1.0, 1.0, 1.0, -1.0]), np.diag([0.5, 1.0, 1.0, 2.0])])

    with pytest.raises(LaminationError, match="negative"):
        stable_floquet_frame(FakeSplitting())


def _frame_checks(ham, circle, mats, times, points):
    """The frame's periodicity (one more segment past the last phase), its rates and F(0) from given segments."""
    from scipy.linalg import expm

    fr = stable_floquet_frame(splitting_from_segments(circle, times, points, mats))
    F_T = mats[-1] @ fr.F[-1] @ expm(-fr.Lam * (circle.tau / len(fr.F)))  # theta = T
    return np.r_[np.abs(F_T - fr.F[0]).max() / np.abs(fr.F[0]).max(), fr.mu, fr.F[0].ravel()]


@pytest.mark.parametrize("case", ["satellite", "hopf3"])
def test_floquet_frame_of_the_stable_fibres_is_periodic(case):
    """The start ring of the sweep: F(theta + h) = DPhi_j F(theta) exp(-Lambda h) closes after one period to 1e-10
    (complex pair: satellite; distinct real rates 2 and ~0.8: hopf3), with rates that agree with the PRE's
    closed-loop multipliers and N^s = graph(P) at every phase. The tolerances stand >= 10x above the spread under
    1e-14 perturbations of the segment matrices (the noise of another machine's rounding)."""
    ham = ol.hamiltonian_system(CASES[case].problem())  # H alone: the case's lamination is not needed
    T, n = ham.period, ham.n
    circle = invariant_circle(ham, 0.0)
    times, points, mats = circle_transition_matrices(ham, circle, 64)
    fr = stable_floquet_frame(splitting_from_segments(circle, times, points, mats))
    spread = spread_under_perturbation(lambda m: _frame_checks(ham, circle, m, times, points), (mats,), draws=4)
    k = len(fr.mu)
    periodicity, mu = spread.base[0], spread.base[1:1 + k]
    assert_tolerance_above_noise(1e-10, spread.absolute, what="frame periodicity, rates and F(0)")
    assert periodicity < 1e-10 and fr.equation_error < 1e-10
    # the rates against an independent computation: the PRE's closed-loop multipliers exp(-mu T) (and 2 in closed
    # form for hopf3's uncontrolled radial direction, r' = r - r^3 at r = 1)
    ric = ol.solve_periodic_riccati(ol.linearize(ham).periodic_lq())
    cl = np.sort(np.abs(ric.closed_loop_multipliers))[::-1]
    assert np.allclose(np.exp(-mu * T), cl, rtol=3e-8)  # two integrations: 3.7e-9 apart (hopf3)
    if case == "hopf3":  # to the segment matrices' integration accuracy (CVODES rtol 1e-11 over 2 pi: ~5e-10)
        assert abs(mu[1] - 2.0) < 1e-8
    # N^s is the graph of the stabilizing P(t): pa = P(theta) xa along every column, at every phase
    xa, pa = fr.F[:, 1:n, :], fr.F[:, n + 1:, :]
    P = ric(times[:-1])
    assert np.max(np.abs(pa - P @ xa)) < 1e-9 * np.max(np.abs(fr.F))  # measured 2.5e-11 (hopf3)
    assert np.max(np.abs(fr.F[:, n, :])) < 1e-10  # Lemma 5: p0 = 0 on N^s


@pytest.mark.parametrize("case", sorted(CASES))
def test_beyond_the_paper_end_to_end(case):
    """Issue acceptance for both paper examples and a 3-state system: tau(e), NHIM rates, L with max|omega|,
    the HJE residual and the closed-loop costs (nonlinear feedback vs collocation optimum vs linear PRE feedback)."""
    s = analyse_case(case).summary
    T = s["period"]
    fam = s["continuation"]["family"]
    e = np.array([f["e"] for f in fam])
    assert e.min() < 0 < e.max() and np.all(np.diff(e) > 0)
    assert abs(fam[int(np.argmin(np.abs(e)))]["tau"] - T) < 1e-9  # tau(0) = T (Gamma_0 itself)
    # consistency: the Newton tolerance is 1e-10; the residuals sit at the shooting's noise floor (<= 3e-11 under
    # rounding-level perturbations), so the bound stands 10x above it
    assert max(f["residual"] for f in fam) <= 3e-10
    assert all(min(abs(np.array(f["normal_multipliers_abs"]) - 1)) > 1e-3 for f in fam)  # hyperbolic members
    if case == "satellite":  # the continuation finds its own limit for e > 0
        assert "normal hyperbolicity lost" in s["continuation"]["stop_reason"]
    g0 = s["nhim"]["gamma0"]
    assert 0 < g0["a"] < 1 and g0["closure_angle"] < 1e-8
    assert g0["stable_p0_component_max"] < 1e-8 and g0["stablesubspace_projection_min_sigma"] > 0.05
    for name in ("e_min", "e_max"):
        assert s["nhim"][name]["a"] < 1
    lam = s["lamination"]
    assert lam["max_H"] < 1e-6 * max(1.0, lam["V_max"]) and lam["max_omega"] < 1e-2
    assert lam["valid_fraction"] > 0.4 and "accuracy" not in lam["boundary_reason"]  # L ends for a located reason
    hje = s["hje_residual"]
    assert hje["coverage"] > 0.5 and hje["max_excess"] <= 1.5
    for row in s["costs"]:
        assert row["inside_region"] and row["J_optimal_verified"]
        assert abs(row["feedback_vs_optimal"]) < 1e-2  # within 1 % of the collocation optimum
        assert row["J_nonlinear_feedback"] <= row["J_linear"] * (1 + 1e-6)


def test_an_extended_sweep_continues_its_trajectories():
    """L's sweep that ends before the requested radius is extended by continuing its trajectories from their last
    samples (the reparametrised flow is autonomous): the same samples as one sweep over the whole grid."""
    from dataclasses import replace

    from orbitlib.synthesis.lamination import _sweep, compute_lamination

    c = CASES["mass-spring"]
    ham = ol.hamiltonian_system(c.problem())
    ric = ol.solve_periodic_riccati(ol.linearize(ham).periodic_lq())
    lam = compute_lamination(ham, ric, c.lamination)
    assert lam.refinements == 1 and lam.s[-1] > 1.9 * c.lamination.s_max  # it was extended once
    ref, _ = _sweep(ham, ric, replace(c.lamination, s_max=lam.s[-1], s_samples=lam.q.shape[2]), None, None)
    assert np.array_equal(np.isfinite(lam.V), np.isfinite(ref.V))
    both = np.isfinite(lam.V)
    assert np.max(np.abs(lam.V[both] - ref.V[both])) <= 1e-9 * np.max(ref.V[both])
    assert np.max(np.abs(lam.q[both] - ref.q[both])) <= 1e-9


def test_seeds_are_added_where_neighbouring_trajectories_drift_apart():
    """The adaptive seeding's rule on made-up trajectories: a midpoint between neighbours whose x0 or |xa| drift apart
    by more than twice the base spacing, none where they stay together or beyond the cap, the largest first."""
    from orbitlib.synthesis.lamination import _seeds_to_add

    T, phases, fine = 2 * np.pi, 64, 256  # seeds every 4 fine phases, a midpoint is 2 fine phases on
    h0 = T / phases
    idx = np.arange(0, fine, 4)
    s = np.linspace(0, 1, 5)
    q = np.zeros((len(idx), 1, len(s), 4))
    q[..., 0] = (idx * T / fine)[:, None, None]
    q[..., 1] = 0.1 + s  # all at the same |xa|: no drift
    q[3, 0, :, 0] += 3 * h0 * s  # seed 3 runs away in x0 from seeds 2 and 4
    q[6, 0, :, 1] *= 1 + s  # seed 6 grows faster than its neighbours (by half at the end: 5 h0)
    got = _seeds_to_add(q, idx, 2, fine, T, h0, cap=10.0, budget=10)
    assert set(got) == {idx[2] + 2, idx[3] + 2, idx[5] + 2, idx[6] + 2}
    assert len(_seeds_to_add(q, idx, 2, fine, T, h0, cap=10.0, budget=1)) == 1
    assert _seeds_to_add(q, idx, 2, fine, T, h0, cap=0.05, budget=10).size == 0  # all beyond the cap
    assert _seeds_to_add(q, idx, 1, fine, T, h0, cap=10.0, budget=10).size == 0  # no interval of that spacing


def test_adaptive_seeding_reaches_farther_where_the_sweep_stretches(ms):
    """Table 1's mass-spring at radius 100: the backward flow stretches the seeds' ring where the input has little
    authority (x0 near 0 and pi); adaptive seeds in theta extend the feedback's region there, and L's checks hold on
    the added trajectories."""
    from orbitlib.synthesis.feedback import lamination_feedback
    from orbitlib.synthesis.lamination import LaminationSettings, compute_lamination

    problem, ham, ric = ms
    base = LaminationSettings(phases=64, s_samples=201, radius=100.0)
    reach = {}
    for adapt in (0, 3):
        lam = compute_lamination(ham, ric, base, adapt=adapt, max_seeds=256)
        assert np.all(np.diff(lam.theta) > 0) and lam.theta.size == (64 if adapt == 0 else 256)
        # measured: max_H 2e-8 / 4e-8, max_omega 1e-10 / 2e-7 (the added seeds are where the flow stretches most)
        assert lam.max_H < 1e-6 and lam.max_omega < 1e-5 and lam.max_dV_mismatch < 1e-4, lam
        reach[adapt] = lamination_feedback(lam, ric).reach([0.0, 1.0])
    assert reach[3] > 1.5 * reach[0], reach
