"""The value function across impacts (orbitlib.synthesis.hybrid_series): the jump condition order by order, the HJE
and the jump of V against their orders in |xa|, the linear part of the jump against the saltation matrix's, and the
series feedback's closed-loop cost against the certified multi-phase optimum on the rimless wheel (n = 2) and the
compass gait (n = 4) from four states each."""

from dataclasses import replace

import numpy as np
import pytest

import orbitlib as ol
from orbitlib.control.hybrid_collocation import certified_hybrid_optimum
from orbitlib.control.hybrid_loop import simulate_hybrid_feedback
from orbitlib.errors import InvalidSettingsError, SeriesInputError, UnitCircleMultiplierError
from orbitlib.examples import walkers
from orbitlib.synthesis.hybrid_series import solve_hybrid_series

#: Unit directions of the compass gait's starts (post-impact state + distance * direction).
CG_STARTS = ((0.01, (0.214244, 0.509361, 0.204854, -0.80789)), (0.01, (0.705903, 0.348037, -0.41866, 0.453096)),
             (0.01, (0.505994, 0.40823, 0.039448, 0.75879)), (0.02, (0.004897, -0.16577, 0.778354, 0.605525)))
#: The rimless wheel's starts: offsets of its post-impact state (angle, rate).
WHEEL_STARTS = ((0.0, 1e-2), (0.0, 2e-2), (0.0, -1e-2), (0.0, -2e-2))


@pytest.mark.parametrize("case", ["wheel", "gait"])
def test_the_certificate_holds_order_by_order(case, wheel, gait):
    """The HJE's Taylor coefficients between the nodes vanish to 1e-8 relative at every degree (measured 3e-9 on the
    wheel, 2e-11 on the compass gait: the integrator's noise, differentiated); the jump condition's to 1e-10 at degree 2
    (the Riccati jump against the saltation matrix's Pi, two independent routes: measured 5e-11 and 2e-11) and to
    1e-12 at degrees 3 and 4 (linear solves: measured 1e-15 and 2e-13)."""
    sol = {"wheel": wheel, "gait": gait}[case][-1]
    cert = sol.certificate
    assert max(cert.order_residuals) < 1e-8 and cert.tail_ratio < 1e-9
    assert cert.jump_residuals[0] < 1e-10 and max(cert.jump_residuals[1:]) < 1e-12
    assert cert.passed(1e-8)


@pytest.mark.parametrize("case", ["wheel", "gait"])
def test_the_jump_s_linear_part_is_the_saltation_jump(case, wheel, gait):
    """The coefficient of V_j(0, xa+) at degree j in the jump's Taylor matrices, computed by automatic differentiation
    through the Newton iterations on the guard and the orthogonality condition, is C_j(Pi) with Pi = Z(0+)^T Xi Z(T-)
    from the saltation matrix, to 1e-8 relative, for j = 2..4."""
    sol = {"wheel": wheel, "gait": gait}[case][-1]
    Ep, _, pairs = sol.jump
    basis, Pi = sol.basis, sol.riccati.transverse.jump
    for j in range(2, 5):
        lead = [p for p, (kk, i) in enumerate(pairs) if kk == 0 and basis.degrees[i] == j]
        C = basis.induced(Pi[None], j)[0]
        assert np.abs(Ep[basis.slice(j)][:, lead] - C).max() < 1e-8 * np.abs(C).max()


def test_hje_and_jump_of_v_fall_like_the_next_degree(wheel):
    """On the rimless wheel, for d = 2, 3, 4: the HJE residual H(x, dV/dx) at phases over the whole (continued) flight
    and the jump V(s+, xa+) - V(s-, xa-) of the nonlinear reset map, both computed from the system itself, fall like
    |xa|^(d+1): fitted slopes >= d + 0.7 (measured 3.0/3.2, 4.0/4.1, 4.9/5.2)."""
    _, orbit, ric, _, _ = wheel
    radii = np.array([1e-2, 2e-2, 4e-2])
    phases = np.linspace(-0.1, 1.1, 13) * orbit.period
    for d in (2, 3, 4):
        sol = solve_hybrid_series(ric, d)
        jump = [abs(sol.nonlinear_jump([r])[3]) for r in radii]
        hje = [max(abs(sol.hje_residual(s, [r])[0]) for s in phases) for r in radii]
        for values in (jump, hje):
            assert np.polyfit(np.log(radii), np.log(values), 1)[0] >= d + 0.7


def test_a_reset_that_forgets_a_direction_has_a_series_too():
    """The simplest walker's singular Pi (massless legs): the jump condition needs no inverse of Pi, and the series is
    certified (order and jump residuals below 1e-9)."""
    th, dth = 0.2, -0.2
    c2 = np.cos(2 * th)
    orbit = ol.find_hybrid_orbit(walkers.simplest_walker(), [th, 2 * th, dth, c2 * (1 - c2) * dth], 3.8)
    tr = ol.hybrid_transverse(orbit, ol.QuadraticCost(np.eye(3), [[1.0]]))
    assert tr.hamiltonian_monodromy is None
    sol = solve_hybrid_series(ol.hybrid_riccati(tr), 3)
    assert sol.certificate.passed(1e-9)


def _cost_table(system, fb, sol, starts):
    rows = []
    for z in starts:
        lin = simulate_hybrid_feedback(system, fb, z, 60, converged=1e-9, rtol=1e-10)
        nl = simulate_hybrid_feedback(system, sol, z, 60, gait=fb, converged=1e-9, rtol=1e-10)
        opt = certified_hybrid_optimum(system, fb, z)
        rows.append((lin, nl, opt))
    return rows


@pytest.mark.parametrize("case", ["wheel", "gait"])
def test_the_series_feedback_recovers_the_optimum_where_the_linear_one_misses_it(case, wheel, gait):
    """From four states each, where the linear feedback is measurably suboptimal (J_linear /
    J_optimal - 1 >= 1e-3; measured 2.7e-3..1.1e-2 on the wheel, 1.9e-3..1.7e-2 on the compass gait), the series
    feedback of degree 4 costs less than the linear one, is within 1e-3 of the certified optimum (bound <= 1e-5) and
    recovers at least 90 % of the gap (measured >= 99.6 %); every closed loop returns to the gait, with its impacts
    located (the same number for both feedbacks)."""
    system, orbit, _, fb, sol = {"wheel": wheel, "gait": gait}[case]
    if case == "wheel":
        starts = [orbit.z0 + np.array(v) for v in WHEEL_STARTS]
    else:
        starts = [orbit.z0 + d * np.array(v) / np.linalg.norm(v) for d, v in CG_STARTS]
    for lin, nl, opt in _cost_table(system, fb, sol, starts):
        assert opt.bound <= 1e-5 and not lin.fell and not nl.fell
        assert lin.distances[-1] < 1e-8 and nl.distances[-1] < 1e-8 and nl.steps >= 5
        assert lin.cost / opt.value - 1 >= 1e-3
        assert nl.cost < lin.cost and abs(nl.cost / opt.value - 1) <= 1e-3
        assert (lin.cost - nl.cost) / (lin.cost - opt.value) >= 0.9


def test_bad_arguments_get_typed_errors(wheel):
    """A degree outside [2, 8], too few nodes, a non-stabilizing Riccati solution (a closed-loop multiplier on the unit
    circle) and a non-Riccati argument are refused with typed errors that say what to pass."""
    ric = wheel[2]
    for degree in (1, 9, 2.5):
        with pytest.raises(SeriesInputError, match="degree"):
            solve_hybrid_series(ric, degree)
    with pytest.raises(InvalidSettingsError, match="nodes"):
        solve_hybrid_series(ric, 3, nodes=4)
    with pytest.raises(UnitCircleMultiplierError, match="stabilizing"):
        solve_hybrid_series(replace(ric, closed_loop_multipliers=np.array([1.0 + 0j])), 3)
    with pytest.raises(InvalidSettingsError):
        solve_hybrid_series(ric.transverse, 3)


def test_unresolved_coefficients_and_phases_outside_the_interval_are_refused(wheel):
    """A series whose Chebyshev tail stays above tail_tol (degree 6 capped at 96 nodes: measured 1.7e-8) raises
    SeriesAccuracyError instead of returning; a phase outside the continued flight (5 T, NaN) raises OutsideTubeError in
    every numeric evaluation; a series of another Riccati solution is refused as the feedback of a gait's closed
    loop."""
    from orbitlib.errors import OutsideTubeError, SeriesAccuracyError

    system, orbit, ric, fb, sol = wheel
    with pytest.raises(SeriesAccuracyError, match="not resolved"):
        solve_hybrid_series(ric, 6, nodes=96, max_nodes=96)
    with pytest.raises(InvalidSettingsError):
        solve_hybrid_series(ric, 3, tail_tol=-1.0)
    for s in (5 * orbit.period, float("nan")):
        for call in (lambda: sol.value(s, [0.01]), lambda: sol.gradient(s, [0.01]),
                     lambda: sol.hje_residual(s, [0.01]), lambda: sol.input(orbit.z0, s)):
            with pytest.raises(OutsideTubeError, match="interval"):
                call()
    other = solve_hybrid_series(ol.hybrid_riccati(ol.hybrid_transverse(orbit, ol.QuadraticCost([[2.0]], [[1.0]]))), 3)
    with pytest.raises(InvalidSettingsError, match="another hybrid Riccati"):
        simulate_hybrid_feedback(system, other, orbit.z0 + np.array([0.0, 1e-2]), 5, gait=fb)


def test_the_lie_series_of_the_orbit_and_its_frame(gait):
    """flow_taylor's coefficients against the model: gamma' = f, gamma'' / 2 = Df f / 2, Z' = Hale's transport
    (eq. (3) [def_trafo_Hale]) at the impact's pre-state, to rounding."""
    import casadi as ca

    from orbitlib.core.hybrid_riccati import hale_transport
    from orbitlib.synthesis.hybrid_series import flow_taylor

    system, orbit, ric, _, _ = gait
    z, Z = orbit.impact.z_minus, ric.transverse.frames[-1]
    g, Zk = flow_taylor(system.flow, z, Z, 3)
    f = system.flow.drift(z)
    assert np.abs(g[0] - z).max() == 0 and np.abs(g[1] - f).max() < 1e-14 * np.abs(f).max()
    Df = np.array(system.flow.drift_jacobian_fn(z))
    assert np.abs(g[2] - 0.5 * Df @ f).max() < 1e-12 * np.abs(Df @ f).max()
    zs, Zs = ca.SX.sym("z", 4), ca.SX.sym("Z", 4, 3)
    dZ = np.array(ca.Function("dZ", [zs, Zs], [hale_transport(system.flow, zs, Zs, np.eye(1))[1]])(z, Z))
    assert np.abs(Zk[1] - dZ).max() < 1e-12 * np.abs(dZ).max()


def test_the_state_s_own_phase_and_the_series_feedback_of_the_state(gait):
    """The series' phase of a state (Newton on the foot-point condition from the nearest of 512 points) agrees with
    the linear feedback's phase (B-splines of other samples, an independent interpolation) to 1e-8 T (measured
    2.4e-10 T) at states over the continued flight, xa = Z(s)^T (z - gamma(s)) reconstructs z, and feedback(z) is
    input(z, phase(z)). The series' quadratic part is the hybrid Riccati solution's P at its samples on the flight
    (to 1e-7 relative, measured 8e-10) and its gain the linear feedback's K (to 1e-6, measured 9e-10). Far from the
    orbit: OutsideTubeError, not a phase."""
    from orbitlib.errors import OutsideTubeError

    _, orbit, ric, fb, sol = gait
    T = orbit.period
    rng = np.random.default_rng(3)
    for s0 in np.linspace(-0.08, 1.08, 12) * T:
        d = rng.normal(size=3)
        z = sol.gamma(s0) + sol.frames(s0) @ (0.02 * d / np.linalg.norm(d))
        s, xa = sol.coordinates(z)
        assert abs(s - s0) < 1e-3 * T and abs(s - fb.phase(z)) < 1e-8 * T
        assert np.abs(sol.gamma(s) + sol.frames(s) @ xa - z).max() < 1e-10
        assert np.array_equal(sol.feedback(z), sol.input(z, s))
    for i in range(0, len(ric.times), 25):
        t = float(ric.times[i])
        assert np.abs(sol.quadratic(t) - ric.P[i]).max() < 1e-7 * np.abs(ric.P[i]).max()
        assert np.abs(sol.linear_gain(t) - np.array(fb.functions["K"](t))).max() < 1e-6 * np.abs(sol.linear_gain(t)).max()
    with pytest.raises(OutsideTubeError, match="no phase"):
        sol.phase(orbit.z0 + 10.0)
