"""The periodic Riccati solver (Proposition I.1) against scipy's ARE, exact periodic solutions and invariants."""

import casadi as ca
import numpy as np
import pytest
import scipy.linalg as sla
from hypothesis import given, settings, strategies as st
from scipy.integrate import solve_ivp

import orbitlib as ol
from orbitlib.paper import systems
from orbitlib.errors import NotStabilizableError, UnitCircleMultiplierError
from orbitlib.core.riccati import PeriodicLQ, solve_periodic_riccati, solve_periodic_riccati_backward


def test_satellite_periodic_solution_equals_scipy_are(sat_lin):
    """The LTI case (Section 6.2): P = solution of A^T P + P A - P Rbar P + Q = 0, Rbar = B (2R)^{-1} B^T."""
    sol = solve_periodic_riccati(sat_lin.periodic_lq())
    b = sat_lin.blocks(0.0)
    P_are = sla.solve_continuous_are(b.A, np.array([[0.0], [1.0]]), b.Q, np.array([[2.0]]))
    for t in np.linspace(0, 2 * np.pi, 9):
        assert np.max(np.abs(sol(t) - P_are)) < 1e-10
    assert np.all(np.abs(sol.closed_loop_multipliers) < 1)


def test_mass_spring_solution_certificate_and_closed_loop(ms_lin):
    lq = ms_lin.periodic_lq()
    sol = solve_periodic_riccati(lq)
    # the solver refines until its residual is below tol = 1e-9 (or raises); rounding-level changes of Q, R move the
    # residual between 1.4e-11 and 1.4e-10 (CVODES' step sequence), so the bounds stand above that
    assert sol.residual < 2e-9 and sol.periodicity_error < 1e-12
    t = np.linspace(0, 2 * np.pi, 50)
    assert np.max(sol.residual_at(t)) < 2e-9  # between the nodes: measured spread 6.9e-11
    assert np.allclose(sol(0.0), sol(2 * np.pi), atol=1e-12)
    # closed-loop multiplier = the stable multiplier of M_Ham (proof of Proposition 1) ...
    assert np.allclose(sol.closed_loop_multipliers, sol.multipliers.stable, rtol=1e-7)
    # ... and = the monodromy of A - Rbar P integrated independently
    f = lambda s, x: ((np.array(lq.A(s)) - np.array(lq.Rbar(s)) @ sol(s)) @ x.reshape(1, 1)).ravel()  # noqa: E731
    mu = solve_ivp(f, [0, 2 * np.pi], [1.0], rtol=1e-12, atol=1e-14, method="DOP853").y[0, -1]
    assert np.isclose(mu, sol.closed_loop_multipliers[0].real, rtol=1e-7)
    # the linear PRE feedback gain K = 1/2 R^{-1} ga^T P
    assert np.isclose(sol.gain(0.7)[0, 0], 0.5 * np.sin(0.7) * sol(0.7)[0, 0], rtol=1e-12)


def _rotation(t):
    return ca.vertcat(ca.horzcat(ca.cos(t), -ca.sin(t)), ca.horzcat(ca.sin(t), ca.cos(t)))


def test_exact_periodic_solution_from_a_lyapunov_transformation():
    """x = L(t) y with L(t) a 2 pi-periodic rotation turns an LTI problem into a periodic one with P_y = L^T P0 L."""
    A0 = np.array([[0.3, 1.0], [-0.5, -0.2]])
    B0 = np.array([[0.0], [1.0]])
    Q0 = np.diag([1.0, 0.5])
    R = np.array([[0.7]])
    P0 = sla.solve_continuous_are(A0, B0, Q0, 2 * R)
    Ldot = lambda t: ca.vertcat(ca.horzcat(-ca.sin(t), -ca.cos(t)), ca.horzcat(ca.cos(t), -ca.sin(t)))  # noqa: E731
    A = lambda t: ca.mtimes(_rotation(t).T, ca.mtimes(ca.DM(A0), _rotation(t)) - Ldot(t))  # noqa: E731
    B = lambda t: ca.mtimes(_rotation(t).T, ca.DM(B0))  # noqa: E731
    Q = lambda t: ca.mtimes([_rotation(t).T, ca.DM(Q0), _rotation(t)])  # noqa: E731
    sol = solve_periodic_riccati(PeriodicLQ.from_callables(A, B, Q, R, 2 * np.pi))
    for t in np.linspace(0, 2 * np.pi, 17):
        L = np.array(_rotation(t))
        assert np.max(np.abs(sol(t) - L.T @ P0 @ L)) < 1e-9
    cl = np.sort(np.abs(sol.closed_loop_multipliers))
    lti = np.sort(np.abs(np.exp(2 * np.pi * np.linalg.eigvals(A0 - B0 @ np.linalg.solve(2 * R, B0.T) @ P0))))
    assert np.allclose(cl, lti, rtol=1e-7)


@st.composite
def periodic_problems(draw):
    k = draw(st.integers(1, 3))
    m = draw(st.integers(1, k))
    seed = draw(st.integers(0, 2**31 - 1))
    period = draw(st.floats(0.5, 8.0))
    rng = np.random.default_rng(seed)
    A0, A1, A2 = (rng.normal(size=(k, k)) for _ in range(3))
    B0 = rng.normal(size=(k, m)) + np.eye(k, m)
    B1 = 0.3 * rng.normal(size=(k, m))
    C = rng.normal(size=(k, k))
    Q0 = C @ C.T + 0.1 * np.eye(k)
    w = 2 * np.pi / period
    A = lambda t: ca.DM(A0) + ca.DM(0.5 * A1) * ca.cos(w * t) + ca.DM(0.5 * A2) * ca.sin(w * t)  # noqa: E731
    B = lambda t: ca.DM(B0) + ca.DM(B1) * ca.sin(w * t)  # noqa: E731
    Q = lambda t: ca.DM(Q0) * (1 + 0.5 * ca.cos(w * t))  # noqa: E731
    return PeriodicLQ.from_callables(A, B, Q, np.eye(m), period)


@settings(max_examples=20)
@given(periodic_problems())
def test_property_random_stabilizable_periodic_systems(lq):
    report = ol.check_hypotheses(lq)
    if not report.stabilizable or report.hamiltonian_unit_circle:
        return  # the hypothesis test is about stabilizable problems
    sol = solve_periodic_riccati(lq, tol=1e-9)
    assert sol.residual < 1e-8
    assert np.all(np.abs(sol.closed_loop_multipliers) < 1.0)
    t = np.linspace(0, lq.period, 13)
    P = sol(t)
    assert np.allclose(P, np.swapaxes(P, 1, 2), atol=1e-12)
    assert np.min(np.linalg.eigvalsh(P)) > -1e-9 * max(1.0, np.max(np.abs(P)))


def test_backward_integration_baseline_agrees(ms_lin):
    lq = ms_lin.periodic_lq()
    a = solve_periodic_riccati(lq)
    b = solve_periodic_riccati_backward(lq)
    t = np.linspace(0, 2 * np.pi, 21)
    assert np.max(np.abs(a(t) - b(t))) < 1e-8
    assert b.residual < 1e-8


def test_multipliers_on_the_unit_circle_raise(sat_lin):
    """Q = 0 on the undamped satellite: the monodromy of Ham has multipliers 1 (Theorem I.1 fails)."""
    lq = ol.linearize(ol.hamiltonian_system(systems.satellite_problem().with_cost(Q=np.zeros((2, 2))))).periodic_lq()
    with pytest.raises(UnitCircleMultiplierError, match="unit circle"):
        solve_periodic_riccati(lq)


def test_unstabilizable_pair_raises():
    lq = PeriodicLQ.from_callables(np.diag([0.5, -1.0]), np.array([[0.0], [1.0]]), np.eye(2), [[1.0]], 2.0)
    with pytest.raises(NotStabilizableError, match="not stabilizable"):
        solve_periodic_riccati(lq)


def test_normalised_convention_keeps_P_and_the_multipliers(ms_lin):
    """P_1(s) = P(T s) and equal multipliers in the paper's period-1 normalisation (orbitlib.core.conventions)."""
    problem = systems.mass_spring_problem()
    norm = problem.normalised()
    assert norm.period == 1.0
    lin1 = ol.linearize(ol.hamiltonian_system(norm))
    P = solve_periodic_riccati(ms_lin.periodic_lq())
    P1 = solve_periodic_riccati(lin1.periodic_lq())
    for s in np.linspace(0, 1, 7):
        assert np.allclose(P1(s), P(2 * np.pi * s), atol=1e-9)
    assert np.allclose(P1.multipliers.unstable, P.multipliers.unstable, rtol=1e-8)


def _numpy_sweep(segments, P_end):
    """The backward sweep written as the plain loop: pull [I; P] back by each inverse, P = Y X^{-1}, symmetrize."""
    k = P_end.shape[0]
    P, out = P_end, [P_end]
    for Phi in segments[::-1]:
        XY = np.linalg.solve(Phi, np.vstack([np.eye(k), P]))
        P = np.linalg.solve(XY[:k].T, XY[k:].T).T
        P = 0.5 * (P + P.T)
        out.append(P)
    return np.array(out[::-1])


@pytest.mark.parametrize("k", [1, 2, 3, 5])  # compiled with a closed-form solve up to k = 2, numpy's LU beyond
def test_the_compiled_backward_sweep_equals_the_plain_loop(k):
    """Hamiltonian-like segments (exponentials of small random Hamiltonian matrices) and a symmetric end value."""
    from orbitlib.core.integrate import TransitionMatrices
    from orbitlib.core.riccati import _sweep

    rng = np.random.default_rng(k)
    N = 9
    J = np.block([[np.zeros((k, k)), np.eye(k)], [-np.eye(k), np.zeros((k, k))]])
    segs = []
    for _ in range(N):
        S = rng.normal(size=(2 * k, 2 * k))
        segs.append(sla.expm(0.2 * J @ (S + S.T)))
    tm = TransitionMatrices(np.linspace(0.0, 1.0, N + 1), np.array(segs))
    P_end = np.eye(k) + 0.1 * np.ones((k, k))
    P, asym = _sweep(tm, P_end)
    ref = _numpy_sweep(tm.segments, P_end)
    assert P.shape == (N + 1, k, k) and np.max(np.abs(P - ref)) < 1e-12 * np.max(np.abs(ref))
    assert asym < 1e-12  # the flow of a Hamiltonian matrix keeps [I; P] Lagrangian: P stays symmetric


def test_a_singular_graph_in_the_sweep_is_a_typed_error():
    from orbitlib.core.integrate import TransitionMatrices
    from orbitlib.core.riccati import _sweep
    from orbitlib.errors import RiccatiAccuracyError

    for k in (1, 2, 5):  # the compiled loop and the Python one; first a good sweep of the same shape
        swap = np.block([[np.zeros((k, k)), np.eye(k)], [np.eye(k), np.zeros((k, k))]])  # [I; P] -> [P; I]: X = P
        tm = TransitionMatrices(np.array([0.0, 1.0]), swap[None])
        good, _ = _sweep(tm, 2 * np.eye(k))
        assert np.allclose(good[0], 0.5 * np.eye(k))
        with pytest.raises(RiccatiAccuracyError, match="singular X"):
            _sweep(tm, np.zeros((k, k)))
