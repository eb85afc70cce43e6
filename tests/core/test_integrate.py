"""Transition matrices: the batched Gauss-Legendre method against closed forms, against CVODES, and its order."""

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, strategies as st
import scipy.linalg as sla

import orbitlib as ol
from orbitlib.core.floquet import segment_symplecticity_error
from orbitlib.core.integrate import gauss_transition_matrices, segment_transition_matrices
from orbitlib.errors import IntegrationError


def _function(expr_of_t, name="M"):
    t = ca.SX.sym("t")
    return ca.Function(name, [t], [expr_of_t(t)])


def test_a_constant_matrix_gives_the_matrix_exponential_on_every_segment():
    """y' = M y with a fixed non-normal M (eigenvalues 0.5 and -1.3, a shear): each segment matrix is expm(M h_j),
    on equal segments and on uneven nodes."""
    M = np.array([[0.5, 4.0, 0.0], [0.0, -1.3, 1.0], [0.2, 0.0, 0.1]])
    fn = _function(lambda t: ca.DM(M) + 0 * t)
    for nodes in (None, np.array([0.0, 0.1, 0.35, 1.2, 2.0])):
        tm = gauss_transition_matrices(fn, 2.0, 4, nodes=nodes)
        for j in range(4):
            ref = sla.expm(M * (tm.nodes[j + 1] - tm.nodes[j]))
            assert np.max(np.abs(tm.segments[j] - ref)) < 1e-12 * np.max(np.abs(ref))


def test_the_method_has_order_eight():
    """y' = cos(t) y, y = exp(sin t): at a loose rtol (1e-2) every segment is accepted after its first step doubling,
    with the same number of steps at both sizes, and halving the segments divides the largest segment's error by
    about 2^9 (the local error of an order-8 method): more than 2^8. At the default rtol (1e-12) each segment
    reaches the rtol's level."""
    fn = _function(lambda t: ca.cos(t))
    errors = []
    for N in (4, 8):
        tm = gauss_transition_matrices(fn, 2.0, N, rtol=1e-2)
        assert tm.segments.shape == (N, 1, 1)
        exact = np.exp(np.sin(tm.nodes[1:]) - np.sin(tm.nodes[:-1]))
        errors.append(np.max(np.abs(tm.segments[:, 0, 0] - exact)))
    assert errors[0] > 1e-13 and errors[0] / errors[1] > 2 ** 8, errors
    tm = gauss_transition_matrices(fn, 2.0, 4)
    exact = np.exp(np.sin(tm.nodes[1:]) - np.sin(tm.nodes[:-1]))
    assert np.max(np.abs(tm.segments[:, 0, 0] / exact - 1)) < 3e-12


def test_hamiltonian_segments_match_cvodes_and_are_symplectic(hopf3):
    """Ham(t) of the 3-state system: the segment matrices equal CVODES' at rtol 1e-13 to 1e-11 relative; each is
    symplectic to rounding (the Gauss-Legendre method is a symplectic Runge-Kutta method)."""
    lq = hopf3["lin"].periodic_lq()
    gauss = gauss_transition_matrices(lq.Ham_fn, lq.period, 33)
    ref = segment_transition_matrices(lq.Ham_fn, lq.period, 33, rtol=1e-13)
    assert np.max(np.abs(gauss.segments - ref.segments)) < 1e-11 * np.max(np.abs(ref.segments))
    assert segment_symplecticity_error(gauss) < 1e-14


def test_bad_coefficients_and_nodes_are_refused():
    with pytest.raises(IntegrationError, match="not finite"):
        gauss_transition_matrices(_function(lambda t: ca.log(t - 1.0)), 2.0, 4)
    with pytest.raises(IntegrationError, match="max_steps"):
        gauss_transition_matrices(_function(lambda t: 1e6 + 0 * t), 1.0, 4, max_steps=64)
    with pytest.raises(ValueError, match="increasing"):
        gauss_transition_matrices(_function(lambda t: t), 1.0, 2, nodes=[0.0, 0.7, 0.5])
    with pytest.raises(ValueError, match="segments"):
        gauss_transition_matrices(_function(lambda t: t), 1.0, 0)


def test_the_riccati_solution_is_the_same_by_either_integrator(monkeypatch, hopf3):
    """The PRE solved with the Gauss-Legendre segments (the default for 2k <= GAUSS_MAX_DIM) and with CVODES: the
    same P at the nodes to 1e-10 relative, both certified."""
    from orbitlib.core import integrate

    lq = hopf3["lin"].periodic_lq()
    calls = []
    original = integrate.segment_transition_matrices
    monkeypatch.setattr(integrate, "segment_transition_matrices", lambda *a, **k: calls.append(1) or original(*a, **k))
    gauss = ol.solve_periodic_riccati(lq)
    assert not calls  # Gauss-Legendre only
    monkeypatch.setattr(integrate, "GAUSS_MAX_DIM", 0)
    cvodes = ol.solve_periodic_riccati(lq)
    assert calls  # CVODES this time
    assert gauss.segments == cvodes.segments
    assert np.max(np.abs(gauss.P_nodes - cvodes.P_nodes)) < 1e-10 * np.max(np.abs(cvodes.P_nodes))
    assert max(gauss.residual, cvodes.residual) < 1e-9


@pytest.mark.parametrize("width", [1 / 10, 1 / 40])
def test_step_doubling_resolves_what_the_first_steps_cannot_see(width):
    """Coefficients the first step sizes miss: a bump of height 3 and width h/10 or h/40 (h = T/32) between the probe
    points, and an oscillation resonant with the segments (omega h = 4 pi: equal values at a segment's ends and
    midpoint). Step doubling refines those segments until the m- and 2m-step matrices agree, to 1e-12 of the closed
    forms exp(int a)."""
    from scipy.special import erf

    T, N = 2 * np.pi, 32
    h = T / N
    sig, tc = width * h, 5.67 * h
    tm = gauss_transition_matrices(_function(lambda t: 3 * ca.exp(-((t - tc) / sig) ** 2)), T, N)
    F = lambda t: 1.5 * sig * np.sqrt(np.pi) * erf((t - tc) / sig)  # noqa: E731  (int a)
    assert np.max(np.abs(tm.segments[:, 0, 0] / np.exp(F(tm.nodes[1:]) - F(tm.nodes[:-1])) - 1)) < 1e-12
    w = 4 * np.pi / h
    tm = gauss_transition_matrices(_function(lambda t: 3 * ca.cos(w * t)), T, N)
    exact = np.exp(3 * (np.sin(w * tm.nodes[1:]) - np.sin(w * tm.nodes[:-1])) / w)
    assert np.max(np.abs(tm.segments[:, 0, 0] / exact - 1)) < 1e-12


def test_a_huge_nilpotent_coefficient_goes_to_cvodes_without_overflow():
    """[[0, 1e25], [0, 0]]: the step count would overflow an integer; the Gauss method refuses it with an
    IntegrationError (no integer cast before the bound), and transition_matrices falls back to CVODES, whose segment
    matrix is the exact I + M h."""
    from orbitlib.core.integrate import transition_matrices

    M = np.array([[0.0, 1e25], [0.0, 0.0]])
    fn = _function(lambda t: ca.DM(M) + 0 * t)
    with pytest.raises(IntegrationError, match="max_steps"):
        gauss_transition_matrices(fn, 1.0, 4)
    tm = transition_matrices(fn, 1.0, 4)
    assert np.allclose(tm.segments[0], np.eye(2) + 0.25 * M, rtol=1e-10)


def test_a_segment_the_step_budget_cannot_resolve_is_refused_and_a_profile_sizes_the_first_steps():
    """A narrow bump (width 0.01) on one segment of length 2: with a budget of 64 steps the doubling cannot get the
    m- and 2m-step matrices to agree, and the method says so instead of returning the unresolved matrix. A profile
    that reports a large rate sizes the first steps by it: the same budget is then exceeded before any step."""
    fn = _function(lambda t: 3 * ca.exp(-((t - 1.2345) / 0.01) ** 2))
    with pytest.raises(IntegrationError, match="did not reach rtol"):
        gauss_transition_matrices(fn, 2.0, 1, max_steps=64)
    assert gauss_transition_matrices(fn, 2.0, 1).segments.shape == (1, 1, 1)  # the default budget resolves it
    profile = (np.linspace(0.0, 2.0, 64, endpoint=False), np.full(64, 300.0))
    with pytest.raises(IntegrationError, match="need more than max_steps"):
        gauss_transition_matrices(fn, 2.0, 1, max_steps=64, profile=profile)


def test_evaluate_many_equals_single_calls_for_dense_and_sparse_outputs_and_any_count():
    """The buffered, cached mapped call against one plain call per time; a structurally sparse output (a diagonal)
    gives its zeros too, and a second count or a second function does not reuse the first one's buffer."""
    from orbitlib.core.integrate import evaluate_many

    t = ca.SX.sym("t")
    dense = ca.Function("dense", [t], [ca.vertcat(ca.horzcat(ca.sin(t), t ** 2, 1.0), ca.horzcat(ca.cos(t), -t, t))])
    sparse = ca.Function("sparse", [t], [ca.diag(ca.vertcat(ca.exp(t), 2 * t))])
    for fn in (dense, sparse, dense):
        for times in (np.linspace(0.0, 1.0, 7), np.array([0.3, 2.0]), np.linspace(0.0, 1.0, 7)):
            got = evaluate_many(fn, times)
            ref = np.array([np.array(ca.densify(fn(v)), dtype=float) for v in times])
            assert got.shape == ref.shape and np.array_equal(got, ref)


def test_evaluate_many_keeps_no_buffer_for_a_large_output():
    """Above the size bound the values come from a plain mapped call (no buffer held in the cache), equal to it."""
    from orbitlib.core import integrate

    t = ca.SX.sym("t")
    fn = ca.Function("big", [t], [ca.sin(t) * ca.DM.ones(64, 64)])
    times = np.linspace(0.0, 1.0, integrate._MAPPED_MAX_ENTRIES // 4096 + 1)
    got = integrate.evaluate_many(fn, times)
    assert (id(fn), times.size) not in integrate._MAPPED and got.shape == (times.size, 64, 64)
    assert np.allclose(got[:, 3, 5], np.sin(times), rtol=0, atol=1e-15)


def test_segments_integrated_over_threads_equal_the_serial_ones(monkeypatch):
    """From d = SEGMENT_THREADS_MIN_DIM the segments run over CasADi's thread map: the same matrices, bit for bit."""
    from orbitlib.core import integrate as integrate_module

    d = integrate_module.SEGMENT_THREADS_MIN_DIM
    t = ca.SX.sym("t")
    rng = np.random.default_rng(3)
    A0, A1 = rng.standard_normal((d, d)) / d, rng.standard_normal((d, d)) / d
    matrix = ca.Function("A", [t], [ca.DM(A0) + ca.cos(t) * ca.DM(A1)])
    monkeypatch.setattr(integrate_module, "SEGMENT_THREADS", 2)
    assert isinstance(integrate_module.segment_map(matrix, 7, d), integrate_module.SegmentMap)
    threaded = segment_transition_matrices(matrix, 2 * np.pi, 7, rtol=1e-10)  # odd: the last call has one segment
    monkeypatch.setattr(integrate_module, "SEGMENT_THREADS", 1)
    assert isinstance(integrate_module.segment_map(matrix, 7, d), ca.Function)
    serial = segment_transition_matrices(matrix, 2 * np.pi, 7, rtol=1e-10)
    assert np.array_equal(threaded.segments, serial.segments)
    assert np.max(np.abs(threaded.monodromy() - sla.expm(2 * np.pi * A0))) > 1e-3  # the cos(t) part matters


def test_ctrl_c_ends_a_threaded_segment_map_after_one_call_of_threads_segments():
    """CasADi's worker threads do not see Ctrl-C: SegmentMap calls them ``threads`` segments at a time, so an
    interrupt raised during the first segment ends the map after that call (2 of 6 segments), not after all."""
    import os
    import signal

    from orbitlib.core.integrate import SegmentMap
    from orbitlib.tools.interrupt import interruptible

    class Counting(ca.Callback):
        def __init__(self):
            ca.Callback.__init__(self)
            self.calls = 0
            self.construct("counting", {})

        def get_n_in(self):
            return 1

        def get_n_out(self):
            return 1

        def eval(self, arg):
            self.calls += 1
            if self.calls == 1:
                os.kill(os.getpid(), signal.SIGINT)
            return [2 * arg[0]]

    cb = Counting()
    x = ca.MX.sym("x")
    mapped = SegmentMap(ca.Function("f", [x], [cb(x)]), 6, 2)
    with pytest.raises(KeyboardInterrupt):
        with interruptible():
            mapped(np.arange(6.0)[None, :])
    assert cb.calls == 2
    assert np.array_equal(np.array(mapped(np.arange(6.0)[None, :])), 2 * np.arange(6.0)[None, :])


@given(st.integers(1, 24), st.floats(-300, 300), st.integers(0, 2 ** 16))
def test_the_step_sizing_norms_are_the_2_norms(d, scale, seed):
    """The Gauss-Legendre step sizing's batched 2-norms (the scaled Gram matrices' largest eigenvalues) equal numpy's
    SVD-based ones to a few rounding units at any scale the doubles hold (no under- or overflow of the squares);
    a zero matrix has norm 0 and an infinite entry an infinite norm, not NaN."""
    from orbitlib.core.integrate import _spectral_norms

    a = np.random.default_rng(seed).standard_normal((7, d, d)) * 10.0 ** scale
    ref = np.linalg.norm(a, 2, axis=(1, 2))
    assert np.allclose(_spectral_norms(a), ref, rtol=1e-14, atol=0)
    a[1], a[2, 0, 0] = 0.0, np.inf
    got = _spectral_norms(a)
    assert got[1] == 0.0 and np.isposinf(got[2])
    with pytest.raises(ValueError, match="real matrices"):
        _spectral_norms(a[:1] * 1j)


def test_a_segment_map_in_chunks_is_the_casadi_map_bit_for_bit():
    """SegmentMap (threads segments per call) equals fn.map(segments) for inputs of two columns per segment, a
    shared input and an odd number of segments, positionally and by keyword; a mixed call, an input of another width
    and a function without inputs are refused."""
    from orbitlib.core.integrate import SegmentMap

    x, p = ca.SX.sym("x", 3, 2), ca.SX.sym("p", 1, 1)
    fn = ca.Function("f", [x, p], [ca.sin(x) * p, ca.sum1(x) + p], ["x", "p"], ["y", "s"])
    rng = np.random.default_rng(2)
    X, P = rng.standard_normal((3, 10)), rng.standard_normal((1, 5))
    ref = fn.map(5)(X, P)
    mapped = SegmentMap(fn, 5, 2)
    named = mapped(x=X, p=P)
    for got in (mapped(X, P), (named["y"], named["s"]), mapped(X, P.ravel())):
        assert all(np.array_equal(np.array(g), np.array(r)) for g, r in zip(got, ref))
    shared = mapped(X, 0.5)
    assert np.array_equal(np.array(shared[1]), np.array(fn.map(5)(X, 0.5)[1]))
    with pytest.raises(SyntaxError, match="positionally or every one by keyword"):
        mapped(X, p=P)
    with pytest.raises(ValueError, match=r"must be 3 x 2 or 3 x 10, got 3 x 4"):
        mapped(X[:, :4], P)
    with pytest.raises(ValueError, match="inputs and outputs"):
        SegmentMap(ca.Function("none", [], [ca.DM(1.0)]), 5, 2)


def test_evaluate_many_in_expanded_blocks_equals_single_calls():
    """A small SX function is evaluated in expanded blocks of up to 16 times (65 times: 5 blocks, the last padded), a
    large one (beyond the block's instruction bound) and an MX function one time per call: all equal to plain calls,
    bit for bit."""
    from orbitlib.core import integrate

    t = ca.SX.sym("t")
    small = ca.Function("small", [t], [ca.diag(ca.vertcat(ca.sin(t), ca.exp(-t)))])
    big_expr = t
    for i in range(integrate._BLOCK_INSTRUCTIONS):
        big_expr = ca.sin(big_expr + 0.001 * i)
    big = ca.Function("big", [t], [ca.vertcat(big_expr, t)])
    tm = ca.MX.sym("t")
    mx = ca.Function("mx", [tm], [ca.vertcat(ca.cos(tm), tm ** 3)])
    assert integrate._dense_block(small, 65)[1] == 16 and integrate._dense_block(small, 5)[1] == 4
    assert integrate._dense_block(big, 65)[1] == 1 and integrate._dense_block(mx, 65)[1] == 1
    for fn in (small, big, mx):
        for times in (np.linspace(-1.0, 2.0, 65), np.linspace(0.0, 1.0, 5), np.array([0.7])):
            got = integrate.evaluate_many(fn, times)
            ref = np.array([np.array(ca.densify(fn(v)), dtype=float) for v in times])
            assert got.shape == ref.shape and np.array_equal(got, ref), (fn.name(), times.size)


def test_the_first_steps_from_the_frobenius_bound_are_those_of_the_2_norms(monkeypatch):
    """gauss_transition_matrices tries the Frobenius norms first: its matrices are those it computes from the 2-norms
    alone (the bound disabled), bit for bit, on constant matrices of rank 1 to 3 whose first step sits on the boundary
    between one and two steps (a rank-1 matrix's computed 2-norm exceeds its computed Frobenius norm by an ulp in a few
    percent of cases: the bound is raised to cover it), and on time-varying ones."""
    from orbitlib.core import integrate

    rng = np.random.default_rng(8)
    cases = []
    for _ in range(60):
        d, rank = int(rng.integers(1, 4)), int(rng.integers(1, 4))
        M = rng.normal(size=(d, min(rank, d))) @ rng.normal(size=(min(rank, d), d))
        rtol = float(10.0 ** rng.uniform(-12, -6))
        rate = min(1.0, (rtol / integrate._GAUSS_ERROR_CONSTANT) ** (1.0 / (2 * integrate.GAUSS_STAGES + 1)))
        period = rate / np.linalg.norm(M, 2) * float(rng.choice([1.0 - 1e-15, 1.0, 1.0 + 1e-15, 0.5, 3.0]))
        cases.append((_function(lambda t, M=M: ca.DM(M) + 0 * t), period, int(rng.integers(1, 4)), rtol))
    cases.append((_function(lambda t: ca.vertcat(ca.horzcat(ca.sin(t), 1.0), ca.horzcat(-1.0, 0.1 * t))), 2.0, 3, 1e-12))
    fast = [integrate.gauss_transition_matrices(fn, T, N, rtol=rtol).segments for fn, T, N, rtol in cases]
    monkeypatch.setattr(integrate, "_frobenius_norms", lambda stack: np.full(stack.shape[0], 1e300))
    exact = [integrate.gauss_transition_matrices(fn, T, N, rtol=rtol).segments for fn, T, N, rtol in cases]
    assert all(np.array_equal(a, b) for a, b in zip(fast, exact))


def test_a_time_invariant_matrix_is_solved_once_per_step_length(monkeypatch):
    """A matrix equal at every stage (bit for bit) needs one stage solve per distinct step length: on 4 uneven segments
    the solves are as many as the distinct lengths, and the matrices are those of solving every step, bit for bit."""
    from orbitlib.core import integrate

    M = np.array([[0.5, 4.0, 0.0], [0.0, -1.3, 1.0], [0.2, 0.0, 0.1]])
    fn = _function(lambda t: ca.DM(M) + 0 * t)
    nodes = np.array([0.0, 0.25, 0.5, 1.2, 2.0])
    solved = []
    original = integrate._gauss_steps

    def counting(Hs, hs, A, b):
        solved.append(hs.size)
        return original(Hs, hs, A, b)

    monkeypatch.setattr(integrate, "_gauss_steps", counting)
    h, m = np.diff(nodes), 4
    got = integrate._gauss_segments(fn, nodes[:-1], h, m, 3)
    hs = np.repeat(h / m, m)
    assert solved == [np.unique(hs).size] and np.unique(hs).size < hs.size
    c, b, A = integrate._gauss_tableau(integrate.GAUSS_STAGES)
    every = original(np.broadcast_to(M, (hs.size, integrate.GAUSS_STAGES, 3, 3)), hs, A, b).reshape(4, m, 3, 3)
    while every.shape[1] > 1:
        every = every[:, 1::2] @ every[:, 0::2]
    assert np.array_equal(got, every[:, 0])


@pytest.mark.parametrize("period", [1.0, 1e-9, 1e-200])
def test_a_zero_matrix_on_short_segments_takes_one_step(period):
    """y' = 0: every segment matrix is the identity, however short the segments (on 1e-9 the sizing of the first
    steps once divided 0 by an underflowed 0 and asked for "a rate of nan")."""
    fn = _function(lambda t: ca.DM.zeros(2, 2) + 0 * t)
    tm = gauss_transition_matrices(fn, period, 10)
    assert np.array_equal(tm.segments, np.broadcast_to(np.eye(2), (10, 2, 2)))
