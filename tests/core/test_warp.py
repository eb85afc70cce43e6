"""The warp of the period (orbits with fast and slow parts): the map and its inverse, its CasADi form, the warped
interpolant against a closed form, and the rule that puts kernels only on the peaks of a rate profile."""

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.integrate import quad
from scipy.linalg import expm

from orbitlib.core.fourier import PeriodicInterpolant, uniform_nodes
from orbitlib.core.integrate import segment_transition_matrices
from orbitlib.core.warp import WIDTH_RATE, PeriodWarp, WarpedInterpolant, rate_warp, segments_for_growth

T = 7.0


def _warp(centres=(1.0, 4.5), widths=(0.01, 0.05), weight=0.6):
    radii = np.exp(-2 * np.pi * np.asarray(widths) / T)
    return PeriodWarp(T, np.asarray(centres, float), radii, np.full(len(centres), weight / len(centres)))


@given(st.floats(-20.0, 20.0))
def test_the_warp_fixes_the_period_and_its_inverse_undoes_it(t):
    w = _warp()
    assert abs(float(w.s(0.0))) < 1e-14 and abs(float(w.s(T)) - T) < 1e-12
    assert abs(float(w.s(t + T)) - float(w.s(t)) - T) < 1e-11
    assert abs(float(w.t_of(w.s(t))) - t) < 1e-12 * max(1.0, abs(t))
    # ds/dt against a central difference, and positive
    h = 1e-6
    fd = (float(w.s(t + h)) - float(w.s(t - h))) / (2 * h)
    assert abs(float(w.ds(t)) - fd) < 1e-5 * max(1.0, fd)
    assert float(w.ds(t)) >= 1 - 0.6 - 1e-12


def test_the_casadi_form_is_the_numpy_form():
    w = _warp()
    t = ca.SX.sym("t")
    fn = ca.Function("s", [t], [w.casadi_s(t), w.casadi_ds(t), ca.jacobian(w.casadi_s(t), t)])
    for ti in np.linspace(-3.0, 10.0, 41):
        s, ds, jac = (float(v) for v in fn(ti))
        assert abs(s - float(w.s(ti))) < 1e-12 and abs(ds - float(w.ds(ti))) < 1e-9 * float(w.ds(ti))
        assert abs(jac - ds) < 1e-9 * ds


def test_the_nodes_run_from_zero_to_the_period_and_crowd_at_the_centres():
    w = _warp()
    nodes = w.nodes(201)
    assert nodes[0] == 0.0 and nodes[-1] == T and np.all(np.diff(nodes) > 0)
    h = np.diff(nodes)
    near = np.abs(nodes[:-1] - 1.0) < 0.01
    assert h[near].max() < 0.1 * h.max()


def _poisson(t, t0, r):
    """A sharp analytic periodic function (width ``(1 - r) T / 2 pi``) with closed-form derivative and mean 1."""
    th = 2 * np.pi * (t - t0) / T
    den = 1 - 2 * r * np.cos(th) + r ** 2
    return (1 - r ** 2) / den, -(1 - r ** 2) * 2 * r * np.sin(th) * (2 * np.pi / T) / den ** 2


def test_a_warped_series_resolves_a_sharp_function_that_a_uniform_one_does_not():
    """The same 201 nodes: on equally spaced times the series of a peak of width 0.01 is off by O(1); at the warp's
    nodes (a kernel on the peak) it is right to 1e-8 (its derivative to 1e-7), and its time average is the exact 1."""
    r = np.exp(-2 * np.pi * 0.01 / T)
    warp = rate_warp(_rate_matrix(1.0, 0.01), T)
    assert warp.centres.size == 1 and abs(warp.centres[0] - 1.0) < 2 * T / 4096
    N = 201
    uniform = PeriodicInterpolant.from_samples(_poisson(uniform_nodes(T, N), 1.0, r)[0], T)
    warped = WarpedInterpolant(PeriodicInterpolant.from_samples(_poisson(warp.nodes(N)[:-1], 1.0, r)[0], T), warp)
    t = np.linspace(0.0, T, 5001)
    f, df = _poisson(t, 1.0, r)
    assert np.max(np.abs(uniform(t) - f)) > 1.0
    assert np.max(np.abs(warped(t) - f)) < 1e-8 * f.max()  # measured 3.8e-10 (uniform: 117)
    assert np.max(np.abs(warped(t, derivative=1) - df)) < 1e-7 * np.abs(df).max()
    assert abs(float(warped.mean()) - 1.0) < 1e-10
    mid = warp.t_of(uniform_nodes(T, N) + 0.5 * T / N)  # halfway in s: the residual check's points
    t_mid, *values = warped.midpoints()
    assert np.array_equal(t_mid, mid)
    assert all(np.allclose(a, b, rtol=0, atol=1e-12 * np.max(np.abs(b)))
               for a, b in zip(values, warped.value_and_derivative(mid)))
    v, d = warped.value_and_derivative(1.003)
    assert abs(float(v) - _poisson(1.003, 1.0, r)[0]) < 1e-8 * f.max() and abs(float(d) - float(warped(1.003, 1))) < 1e-9
    ts = ca.SX.sym("t")
    fn = ca.Function("F", [ts], [warped.casadi(ts), warped.casadi(ts, derivative=1)])
    assert abs(float(fn(1.003)[0]) - float(v)) < 1e-10 * f.max() and abs(float(fn(1.003)[1]) - float(d)) < 1e-8 * abs(d)
    with pytest.raises(ValueError, match="first derivatives only"):
        warped(t, derivative=2)


def _rate_matrix(t0, width):
    """``t -> [[rate(t)]]``: a background 1 and a peak of ``WIDTH_RATE / width`` at ``t0`` (a kernel of that width)."""
    t = ca.SX.sym("t")
    r = np.exp(-2 * np.pi * width / T)
    th = 2 * np.pi * (t - t0) / T
    peak = (1 + r) / (1 - r)
    return ca.Function("M", [t], [1 + (WIDTH_RATE / width) / peak * (1 - r ** 2) / (1 - 2 * r * ca.cos(th) + r ** 2)])


def test_a_flat_rate_profile_gets_the_identity_and_the_usual_segments():
    t = ca.SX.sym("t")
    flat = ca.Function("M", [t], [ca.vertcat(ca.horzcat(0.3 * ca.cos(t), 1.0), ca.horzcat(-1.0, 0.2))])
    assert rate_warp(flat, T).is_identity
    assert segments_for_growth(flat, T, 32) == 32
    fast = ca.Function("M", [t], [ca.DM([[0.0, 100.0], [-100.0, 0.0]]) + 0 * t])
    assert segments_for_growth(fast, T, 32) == int(np.ceil(100 * T / 2.5))  # the spectral radius, not a norm


@settings(max_examples=10, deadline=None)
@given(st.integers(3, 40))
def test_transition_matrices_between_given_nodes_are_the_exponentials(count):
    """A constant matrix: each segment between a warp's nodes is ``expm(A h_j)``, to the integration tolerance."""
    t = ca.SX.sym("t")
    A = np.array([[0.1, 1.0], [-2.0, -0.3]])
    nodes = _warp().nodes(count)
    tm = segment_transition_matrices(ca.Function("A", [t], [ca.DM(A) + 0 * t]), T, count, nodes=nodes)
    for j, Phi in enumerate(tm.segments):
        assert np.max(np.abs(Phi - expm(A * (nodes[j + 1] - nodes[j])))) < 1e-10
    with pytest.raises(ValueError, match="increasing"):
        segment_transition_matrices(ca.Function("A", [t], [ca.DM(A) + 0 * t]), T, count, nodes=nodes[::-1])


def test_the_mean_is_exact_even_for_a_kernel_much_narrower_than_the_node_spacing():
    """A constant through 65 nodes of a warp of width 1e-5: the time average is the constant (the weights
    ``dt/ds`` resolved by their own series, not by the nodes)."""
    warp = _warp(centres=(2.0,), widths=(1e-5,))
    const = WarpedInterpolant(PeriodicInterpolant.from_samples(np.full(65, 3.0), T), warp)
    assert abs(float(const.mean()) - 3.0) < 1e-12


@pytest.mark.parametrize("scale", [1.0, 1e2, 1e4])
def test_the_segments_do_not_depend_on_scaling_q_and_r_together(scale):
    """``Ham = [[A, -Rbar], [-Q, -A^T]]`` with ``Q -> c Q``, ``R -> c R`` is similar to itself: the same rates."""
    t = ca.SX.sym("t")
    a, rbar, q = 0.3 * ca.cos(t), 2.0 + ca.sin(t), 5.0
    ham = ca.Function("Ham", [t], [ca.vertcat(ca.horzcat(a, -rbar / scale), ca.horzcat(-q * scale, -a))])
    period = 12 * np.pi
    growth = quad(lambda x: np.sqrt((0.3 * np.cos(x)) ** 2 + 5.0 * (2.0 + np.sin(x))), 0.0, period, limit=200)[0]
    assert segments_for_growth(ham, period, 8) == int(np.ceil(growth / 2.5))  # rho = sqrt(a^2 + q rbar)
    assert rate_warp(ham, period).is_identity


def test_a_hamiltonian_that_is_not_finite_is_named_and_a_bad_warp_refused():
    from orbitlib.errors import InvalidSystemError

    t = ca.SX.sym("t")
    bad = ca.Function("Ham", [t], [1.0 / (t - 1.0) + 0 * t])
    with pytest.raises(InvalidSystemError, match="not finite at t = 1"):
        segments_for_growth(bad, 2.0, 8, samples=64)
    with pytest.raises(ValueError, match="radii in"):
        PeriodWarp(T, np.array([1.0]), np.array([1.0]), np.array([0.5]))
    with pytest.raises(ValueError, match="summing to less than 1"):
        PeriodWarp(T, np.array([1.0, 2.0]), np.array([0.5, 0.5]), np.array([0.5, 0.6]))
