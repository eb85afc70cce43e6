"""Hybrid periodic orbits (orbitlib.core.hybrid, orbitlib.core.hybrid_riccati): the orbit with its impact, the
saltation matrix, the multipliers three ways, the transverse jump and the hybrid periodic Riccati equation, on the
rimless wheel (closed forms) and the compass gait (an independent scipy computation, /work/shared/notes/hybrid.md),
and the typed errors of bad guards and resets."""

import casadi as ca
import numpy as np
import pytest

from orbitlib.core.hybrid import (HybridSystem, find_hybrid_orbit, poincare_multipliers, saltation_matrix,
                                  simulate_impacts)
from orbitlib.core.hybrid_riccati import hybrid_riccati, hybrid_transverse
from orbitlib.core.problem import QuadraticCost
from orbitlib.core.system import ControlSystem
from orbitlib.errors import GrazingImpactError, ImpactError, SingularResetError, ZenoError
from orbitlib.examples import walkers

#: The compass gait's passive gait (Goswami et al. 1998 parameters, Drake's sign convention), from an independent
#: scipy computation (DOP853 at 1e-12, finite-difference Poincare map), printed to six digits.
CG_STATE = np.array([-0.218669, 0.323389, 1.092384, 0.377374])
CG_PERIOD = 0.734346
CG_MULTIPLIERS = np.array([-0.199726 - 0.544476j, -0.199726 + 0.544476j, 0.131573])


@pytest.fixture(scope="module")
def wheel():
    ref = walkers.rimless_wheel_reference()
    return find_hybrid_orbit(walkers.rimless_wheel(), [ref.post_impact_state[0], 1.2], 0.5), ref


@pytest.fixture(scope="module")
def gait():
    return find_hybrid_orbit(walkers.compass_gait(), [-0.22, 0.32, 1.1, 0.38], 0.73)


def test_rimless_wheel_against_its_closed_forms(wheel):
    """The post-impact rate cot(2a) sqrt(4 (g/l) sin a sin slope), the multiplier cos^2(2a) = 1/2 and the period
    (an elliptic integral), all to 1e-9; Xi f- = f+ exactly."""
    orbit, ref = wheel
    assert abs(orbit.z0[1] - ref.rate) < 1e-9  # measured 5e-11
    assert abs(orbit.z0[0] - ref.post_impact_state[0]) < 1e-12
    assert abs(orbit.period - ref.period) < 1e-9  # measured 4e-13
    assert abs(orbit.floquet_multipliers[0] - 1) < 1e-9 and abs(orbit.floquet_multipliers[1] - ref.multiplier) < 1e-9
    imp = orbit.impact
    f_minus, f_plus = (orbit.system.flow.drift(z) for z in (imp.z_minus, imp.z_plus))
    assert np.abs(imp.saltation @ f_minus - f_plus).max() < 1e-14 and imp.guard_speed < 0


def test_compass_gait_against_an_independent_computation(gait):
    """The passive gait's post-impact state, period and multipliers to 1e-5 (the references carry six digits)."""
    assert np.abs(gait.z0 - CG_STATE).max() < 1e-5  # measured 4.4e-7
    assert abs(gait.period - CG_PERIOD) < 1e-5  # measured 3.9e-7
    assert np.abs(gait.floquet_multipliers[1:] - CG_MULTIPLIERS).max() < 1e-5  # measured 3.8e-7
    assert gait.trivial_multiplier_error < 1e-9 and gait.closure_error < 1e-10


@pytest.mark.parametrize("case", ["wheel", "gait"])
def test_multipliers_three_ways(case, wheel, gait):
    """Eigenvalues of Xi Phi, a finite-difference Poincare map and the transverse product Pi Phi_a agree to 1e-7."""
    orbit = wheel[0] if case == "wheel" else gait
    k = orbit.system.n - 1
    tr = hybrid_transverse(orbit, QuadraticCost(np.eye(k), [[1.0]]))
    mono = orbit.floquet_multipliers[1:]
    assert np.abs(poincare_multipliers(orbit) - mono).max() < 1e-7  # measured 1.7e-8 (wheel), 3e-9 (gait)
    assert np.abs(tr.transverse_multipliers - mono).max() < 1e-8  # measured 1.5e-9 (the frame's drift, wheel)


@pytest.mark.parametrize("case", ["wheel", "gait"])
def test_hybrid_riccati_with_its_jump(case, wheel, gait):
    """The stabilizing P(t) of the hybrid PRE: the jump P(T-) = Pi^T P(0+) Pi and symmetry at rounding level, the
    backward sweep's P(0+) within 1e-8, closed-loop multipliers inside the unit circle and equal to the Hamiltonian
    monodromy's stable ones; the Hamiltonian jump is symplectic and its multipliers come in reciprocal pairs."""
    orbit = wheel[0] if case == "wheel" else gait
    k = orbit.system.n - 1
    tr = hybrid_transverse(orbit, QuadraticCost(np.eye(k), [[1.0]]))
    ric = hybrid_riccati(tr)
    assert ric.jump_residual < 1e-10 and ric.symmetry_error < 1e-10 and ric.sweep_difference < 1e-8
    assert np.all(np.linalg.eigvalsh(ric.P) > 0)
    assert np.abs(ric.closed_loop_multipliers).max() < 1
    lam = tr.hamiltonian_multipliers
    assert np.allclose(np.sort(np.abs(lam[-k:])), np.sort(np.abs(ric.closed_loop_multipliers)), rtol=1e-8)
    assert np.allclose(np.abs(lam[:k]) * np.abs(lam[::-1][:k]), 1.0, rtol=1e-8)  # reciprocal pairs
    assert tr.symplecticity_error < 1e-10


def _pendulum(guard, reset):
    flow = ControlSystem(lambda z: [z[1], 9.81 * ca.sin(z[0])], lambda z: [[0.0], [1.0]], 2, 1)
    return HybridSystem(flow, guard, reset)


def test_bad_guards_and_resets_get_typed_errors():
    """A guard never reached (the message names the time), a reset that lands where guard <= 0, a grazing impact, a
    start where guard <= 0 and a rank-deficient reset each get their typed error."""
    a, s = np.pi / 8, 0.08
    never = _pendulum(lambda z: 10.0 + z[0] ** 2, lambda z: [z[0] - 2 * a, z[1]])
    with pytest.raises(ImpactError, match=r"within t = 5"):
        find_hybrid_orbit(never, [s - a, 1.0], 0.5)
    stuck = _pendulum(lambda z: s + a - z[0], lambda z: [z[0], 0.5 * z[1]])  # no shift: lands on the guard
    with pytest.raises(ImpactError, match="impact again at once"):
        simulate_impacts(stuck, [s - a, 1.0], 1, 5.0)
    with pytest.raises(ImpactError, match="lies where guard"):
        simulate_impacts(stuck, [s + a + 0.1, 1.0], 1, 5.0)
    circle = HybridSystem(ControlSystem(lambda z: [z[1], -z[0]], lambda z: [[0.0], [1.0]], 2, 1),
                          lambda z: 1 - z[0] ** 2 - z[1] ** 2, lambda z: [0.5 * z[0], 0.5 * z[1]])
    with pytest.raises(GrazingImpactError, match="grazing"):
        saltation_matrix(circle, [1.0, 0.0])
    dead = _pendulum(lambda z: s + a - z[0], lambda z: [z[0] - 2 * a, 1.2 + 0 * z[1]])  # the rate is forgotten
    orbit = find_hybrid_orbit(dead, [s - a, 1.2], 0.5)
    assert abs(orbit.floquet_multipliers[1]) < 1e-12
    tr = hybrid_transverse(orbit, QuadraticCost([[1.0]], [[1.0]]))
    assert "singular" in tr.singular_jump and tr.hamiltonian_monodromy is None
    with pytest.raises(SingularResetError, match="singular"):
        tr.hamiltonian_multipliers


def test_impacts_that_accumulate_are_zeno():
    """A ball bouncing with restitution 0.3: the flight times shrink geometrically, a ZenoError (not a hang)."""
    ball = HybridSystem(ControlSystem(lambda z: [z[1], -9.81], lambda z: [[0.0], [1.0]], 2, 1),
                        lambda z: z[0], lambda z: [z[0], -0.3 * z[1]])
    with pytest.raises(ZenoError, match="accumulate"):
        simulate_impacts(ball, [1.0, 0.0], 40, 5.0)


def test_simplest_walker_and_its_rank_deficient_reset():
    """Garcia et al.'s simplest walker at slope 0.009: the fixed point (0.20031090049483, -0.19983247291764) to
    1e-9; its multipliers by the monodromy and by the finite-difference Poincare map agree to 1e-7 and give
    -0.1900998 +- 0.5575988i (an independent scipy computation; a comment in Garcia's code says -0.19121 +- 0.55633i,
    1e-3 away), with a zero multiplier from the massless legs; the singular transverse jump has no Hamiltonian
    monodromy (a typed error), but the hybrid Riccati equation is solved by the backward sweep: certified, and the
    limit of the invertible route as the jump's smallest singular value eps -> 0 (measured |P - P_eps| / |P| =
    4.2e-3 at eps = 1e-3 and 4.2e-4 at 1e-4: first order in eps)."""
    th, dth = 0.2, -0.2
    c = np.cos(2 * th)
    orbit = find_hybrid_orbit(walkers.simplest_walker(), [th, 2 * th, dth, c * (1 - c) * dth], 3.8)
    assert abs(orbit.z0[0] - 0.20031090049483) < 1e-9 and abs(orbit.z0[2] + 0.19983247291764) < 1e-9  # 5e-11, 9e-11
    mono = orbit.floquet_multipliers[1:]
    assert np.abs(mono[:2] - np.array([-0.1900998 - 0.5575988j, -0.1900998 + 0.5575988j])).max() < 1e-6
    assert abs(mono[2]) < 1e-10
    assert np.abs(poincare_multipliers(orbit) - mono).max() < 1e-7  # measured 6.3e-8
    tr = hybrid_transverse(orbit, QuadraticCost(np.eye(3), [[1.0]]))
    with pytest.raises(SingularResetError, match="singular"):
        tr.hamiltonian_multipliers
    ric = hybrid_riccati(tr)
    assert ric.jump_residual < 1e-10 and ric.sweep_difference < 1e-8  # measured 1.6e-11, 3.9e-11
    assert np.abs(ric.closed_loop_multipliers).max() < 0.2  # measured 0.138 (passive: 0.59)
    U, S, Vt = np.linalg.svd(tr.jump)
    gaps = []
    for eps in (1e-3, 1e-4):  # an invertible jump eps away: the stable-subspace route of the Hamiltonian monodromy
        Pi = U @ np.diag(np.r_[S[:-1], eps]) @ Vt
        M_H = np.block([[Pi, np.zeros((3, 3))], [np.zeros((3, 3)), np.linalg.inv(Pi).T]]) @ tr.hamiltonian_transitions[-1]
        lam, V = np.linalg.eig(M_H)
        stable = V[:, np.abs(lam) < 1]
        P_eps = np.real(stable[3:] @ np.linalg.inv(stable[:3]))
        gaps.append(np.abs(P_eps - ric.P[0]).max() / np.abs(ric.P[0]).max())
    assert gaps[1] < 1e-3 and 5 < gaps[0] / gaps[1] < 20, gaps


def test_dr_in_place_of_the_saltation_matrix_is_caught(monkeypatch):
    """The classic bug, the reset's Jacobian DR used as the impact's variational map: the monodromy no longer maps
    f(z0) to itself, and find_hybrid_orbit refuses the orbit (its own check would catch a wrong saltation matrix)."""
    import orbitlib.core.hybrid as hybrid
    from orbitlib.errors import MultiplierAccuracyError

    real = hybrid.saltation_matrix

    def dr_only(system, z_minus):
        imp = real(system, z_minus)
        return hybrid.Impact(imp.time, imp.z_minus, imp.z_plus, imp.guard_speed, imp.transversality,
                             np.array(system.reset_jacobian_fn(imp.z_minus), dtype=float))

    monkeypatch.setattr(hybrid, "saltation_matrix", dr_only)
    with pytest.raises(MultiplierAccuracyError, match="does not map f"):
        find_hybrid_orbit(walkers.compass_gait(), [-0.22, 0.32, 1.1, 0.38], 0.73)


def test_zero_state_weight_on_a_passively_stable_gait_gives_p_zero():
    """Q = 0 on the rimless wheel (passively stable): the stabilizing solution is P = 0, certified with zero
    residuals (not NaN), the closed loop being the passive step map."""
    ref = walkers.rimless_wheel_reference()
    orbit = find_hybrid_orbit(walkers.rimless_wheel(), [ref.post_impact_state[0], 1.2], 0.5)
    ric = hybrid_riccati(hybrid_transverse(orbit, QuadraticCost([[0.0]], [[1.0]])))
    assert np.abs(ric.P).max() < 1e-12 and ric.jump_residual == 0.0 and np.isfinite(ric.sweep_difference)
    assert abs(ric.closed_loop_multipliers[0] - ref.multiplier) < 1e-9


def test_zero_state_weight_on_the_compass_gait_and_the_whole_flight_both_ways(gait):
    """Q = 0 on the compass gait (n = 4, passively stable): P = 0 up to rounding (the sweep's rounding noise is not
    mistaken for a relative change), the closed loop is the passive step map. With Q = I the subspace carried
    forward and the Riccati equation integrated backward agree over the whole flight to 1e-8 (measured 1.7e-9)."""
    zero = hybrid_riccati(hybrid_transverse(gait, QuadraticCost(np.zeros((3, 3)), [[1.0]])))
    assert np.abs(zero.P).max() < 1e-12
    assert np.abs(zero.closed_loop_multipliers - gait.floquet_multipliers[1:]).max() < 1e-8
    ric = hybrid_riccati(hybrid_transverse(gait, QuadraticCost(np.eye(3), [[1.0]])))
    assert 0 < ric.flight_difference < 1e-8


def test_a_period_guess_of_several_flights_is_noted_as_a_cover(gait):
    """A period guess of about 2 T (two steps) finds the same one-impact gait and says it read the guess as the
    2-impact cover; a guess that is no multiple gets a note too, and a close guess none."""
    system = walkers.compass_gait()
    assert gait.cover_note == ""
    double = find_hybrid_orbit(system, [-0.22, 0.32, 1.1, 0.38], 1.47)
    assert abs(double.period - gait.period) < 1e-10 and "2-impact cover" in double.cover_note
    odd = find_hybrid_orbit(system, [-0.22, 0.32, 1.1, 0.38], 0.36)
    assert abs(odd.period - gait.period) < 1e-10 and "first impact" in odd.cover_note


def test_stiff_weights_take_the_backward_sweep(gait):
    """Q = 1e4 I on the compass gait: the stable subspace carried forward loses accuracy (its P(t) is far from the
    backward sweep's), so hybrid_riccati takes the sweep route, certified. Its closed-loop multipliers come from the
    closed loop's transition integrated backward: on Q = I they agree with the subspace route's to 1e-8, and with
    Q = 1e4 the nonlinear walker under the feedback contracts per step by the largest of them (0.146)."""
    from orbitlib.control.hybrid_loop import hybrid_linear_feedback, simulate_hybrid_feedback
    from orbitlib.core import hybrid_riccati as hr

    easy = hybrid_transverse(gait, QuadraticCost(np.eye(3), [[1.0]]))
    subspace, swept = hr._subspace_route(easy, np.eye(3), np.eye(1), hr.DEFAULT_RTOL, 2000, 1e-10)
    sweep = hr._sweep_route(easy, np.eye(3), np.eye(1), hr.DEFAULT_RTOL, 2000, 1e-10, "backward sweep", swept)
    assert subspace.certified and sweep.certified
    assert np.abs(sweep.closed_loop_multipliers - subspace.closed_loop_multipliers).max() < 1e-8
    assert np.abs(sweep.P - subspace.P).max() < 1e-8 * np.abs(subspace.P).max()
    ric = hybrid_riccati(hybrid_transverse(gait, QuadraticCost(1e4 * np.eye(3), [[1.0]])))
    assert ric.route == "backward sweep (stiff weights)" and ric.flight_difference > 1e-3
    assert ric.jump_residual < 1e-9 and ric.sweep_difference < 1e-8
    rho = float(np.abs(ric.closed_loop_multipliers).max())
    loop = simulate_hybrid_feedback(walkers.compass_gait(), hybrid_linear_feedback(ric),
                                    gait.z0 + np.array([0.005, -0.005, 0.02, 0.01]), 6, rtol=1e-8)
    ratios = loop.distances[3:] / loop.distances[2:-1]
    assert np.all(np.abs(ratios / rho - 1) < 0.1), (ratios, rho)  # measured 0.146 per step


def test_the_continued_solution_is_the_flight_s_own_and_keeps_the_jump(gait):
    """continued_solution on [-0.1 T, 1.1 T]: on the flight P equals the certified hybrid Riccati solution to 1e-8
    relative (it is refined to the sweep's fixed point); its samples at 0 and T satisfy the jump P(T-) = Pi^T P(0+) Pi
    to 1e-11 relative (measured 3e-14); gamma(0) is z(0+) exactly and gamma(T) is z(T-) to 1e-9; beyond the ends P
    satisfies the Riccati equation (eq. (11) [p1Riccati]) of the flow continued: a centred difference of the samples
    matches its right-hand side to 1e-6 relative."""
    from orbitlib.core.hybrid_riccati import constant_weights, continued_solution, hale_transport

    ric = hybrid_riccati(hybrid_transverse(gait, QuadraticCost(np.eye(3), [[1.0]])))
    T, Pi = gait.period, ric.transverse.jump
    gamma, Z, P = continued_solution(ric, np.r_[ric.times, -0.1 * T, 1.1 * T, 1.05 * T - 1e-4, 1.05 * T + 1e-4])
    scale = np.abs(ric.P).max()
    assert np.abs(P[:len(ric.times)] - ric.P).max() < 1e-8 * scale
    assert np.abs(P[len(ric.times) - 1] - Pi.T @ P[0] @ Pi).max() < 1e-11 * scale
    assert np.abs(gamma[0] - gait.z0).max() == 0 and np.abs(gamma[len(ric.times) - 1] - gait.impact.z_minus).max() < 1e-9
    assert np.abs(np.swapaxes(Z, 1, 2) @ Z - np.eye(3)).max() < 1e-9
    Q, R = constant_weights(ric.transverse.cost, 3, 1)
    z, Zs = ca.SX.sym("z", 4), ca.SX.sym("Z", 4, 3)
    _, _, A, Rbar = hale_transport(gait.system.flow, z, Zs, R)
    AR = ca.Function("AR", [z, Zs], [A, Rbar])
    A_m, Rbar_m = (np.array(v) for v in AR(0.5 * (gamma[-1] + gamma[-2]), 0.5 * (Z[-1] + Z[-2])))
    Pm = 0.5 * (P[-1] + P[-2])
    dP = (P[-1] - P[-2]) / 2e-4
    rhs = -(A_m.T @ Pm + Pm @ A_m - Pm @ Rbar_m @ Pm + Q)
    assert np.abs(dP - rhs).max() < 1e-6 * np.abs(rhs).max()


def test_the_continued_solution_keeps_the_jump_when_the_closed_loop_contracts_slowly():
    """A closed loop that contracts slowly per step (the walled Van der Pol oscillator with e = 0.9, R = 100: |mu| =
    0.90, so the backward sweep contracts by 0.80 per period): the refinement of P(0+) runs until the geometric tail
    is at rounding, not until two changes look alike; the continued samples keep the jump to 1e-13 relative
    (measured 3e-15; the refinement stopped after 2 sweeps at 3.5e-11 before)."""
    from orbitlib.core.hybrid_riccati import continued_solution
    from orbitlib.examples.impact_oscillator import walled_vdp

    orbit = find_hybrid_orbit(walled_vdp(restitution=0.9), [-1.0, 1.0], 2.0)
    ric = hybrid_riccati(hybrid_transverse(orbit, QuadraticCost([[1.0]], [[100.0]])))
    assert np.abs(ric.closed_loop_multipliers).max() > 0.85
    _, _, P = continued_solution(ric, [0.0, orbit.period])
    Pi = ric.transverse.jump
    assert np.abs(P[1] - Pi.T @ P[0] @ Pi).max() < 1e-13 * np.abs(P).max()
