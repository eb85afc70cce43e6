"""Trigonometric interpolation: exactness on trigonometric polynomials, derivatives, CasADi form."""

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, strategies as st

from orbitlib.core.fourier import PeriodicInterpolant, uniform_nodes


def _trig(t, T, coeffs):
    w = 2 * np.pi / T
    return sum(a * np.cos(k * w * t) + b * np.sin(k * w * t) for k, (a, b) in enumerate(coeffs))


@given(st.floats(0.5, 20.0), st.lists(st.tuples(st.floats(-3, 3), st.floats(-3, 3)), min_size=1, max_size=6))
def test_exact_on_trigonometric_polynomials(T, coeffs):
    N = 2 * len(coeffs) + 1
    f = PeriodicInterpolant.from_samples(_trig(uniform_nodes(T, N), T, coeffs), T)
    t = np.linspace(-T, 2 * T, 37)
    assert np.allclose(f(t), _trig(t, T, coeffs), atol=1e-11)
    # derivative against the closed form
    w = 2 * np.pi / T
    d = sum(k * w * (-a * np.sin(k * w * t) + b * np.cos(k * w * t)) for k, (a, b) in enumerate(coeffs))
    assert np.allclose(f(t, derivative=1), d, atol=1e-9)


@given(st.floats(0.5, 20.0), st.integers(1, 12), st.floats(-50.0, 50.0), st.integers(0, 2 ** 31))
def test_value_and_derivative_at_one_time_are_the_series_and_its_derivative(T, modes, t, seed):
    """The feedback's fast path (one evaluation of the harmonics) against the array evaluation, for a matrix series."""
    rng = np.random.default_rng(seed)
    f = PeriodicInterpolant.from_samples(rng.normal(size=(2 * modes + 1, 3, 2)), T)
    value, slope = f.value_and_derivative(t)
    assert value.shape == slope.shape == (3, 2)
    assert np.allclose(value, f(t), rtol=1e-12, atol=1e-12)
    assert np.allclose(slope, f(t, derivative=1), rtol=1e-12, atol=1e-12 * modes * 2 * np.pi / T)


@given(st.floats(0.5, 20.0), st.integers(1, 200), st.integers(0, 2 ** 31))
def test_the_midpoints_by_fft_are_the_series_there(T, modes, seed):
    """``midpoints()`` (one inverse FFT of the shifted coefficients) against the harmonics summed at ``(j + 1/2) T /
    N``, for scalar and matrix series with decaying and with flat spectra: the same values and derivatives to the sum's
    own rounding, whose phases ``k w t`` carry ``eps K w T`` each (so the bound is ``16 eps K`` times the sum of the
    coefficients' moduli, weighted by ``k w`` for the derivative; measured up to 1.4 and 3.2 of ``eps K`` times those
    sums over 400 random series up to K = 200)."""
    rng = np.random.default_rng(seed)
    N = 2 * modes + 1
    shape = [(), (3,), (2, 2)][seed % 3]
    samples = rng.normal(size=(N,) + shape)
    if seed % 2:  # a smooth function (decaying spectrum) instead of white noise
        samples = np.exp(np.sin(2 * np.pi * uniform_nodes(T, N) / T)).reshape((N,) + (1,) * len(shape)) * samples[:1]
    f = PeriodicInterpolant.from_samples(samples, T)
    t_mid, value, slope = f.midpoints()
    assert np.array_equal(t_mid, uniform_nodes(T, N) + 0.5 * T / N)
    ref_value, ref_slope = f.value_and_derivative(t_mid)
    assert value.shape == slope.shape == (N,) + shape
    kw = np.arange(1, modes + 1) * 2 * np.pi / T
    moduli = (np.abs(f.cos_coeffs[1:]) + np.abs(f.sin_coeffs)).reshape(modes, -1)
    bound = 16 * np.finfo(float).eps * modes
    assert np.max(np.abs(value - ref_value)) <= bound * (np.sum(np.abs(f.cos_coeffs[0])) + np.sum(moduli))
    assert np.max(np.abs(slope - ref_slope)) <= bound * np.sum(kw[:, None] * moduli)


def test_spectral_accuracy_and_higher_derivatives():
    T = 3.0
    g = lambda t: np.exp(np.sin(2 * np.pi * t / T))  # noqa: E731
    f = PeriodicInterpolant.from_samples(g(uniform_nodes(T, 41)), T)
    t = np.linspace(0, T, 101)
    w = 2 * np.pi / T
    assert np.max(np.abs(f(t) - g(t))) < 1e-12
    d2 = g(t) * (w**2) * (np.cos(w * t) ** 2 - np.sin(w * t))
    assert np.max(np.abs(f(t, derivative=2) - d2)) < 1e-8
    assert f.tail_ratio() < 1e-12


def test_matrix_values_and_casadi_expression_agree():
    T = 2 * np.pi
    t = uniform_nodes(T, 9)
    samples = np.stack([[[np.cos(s), np.sin(s), 1.0], [2.0, np.sin(2 * s), np.cos(s)]] for s in t])
    f = PeriodicInterpolant.from_samples(samples, T)
    assert f.shape == (2, 3)
    ts = ca.SX.sym("t")
    F = ca.Function("F", [ts], [f.casadi(ts)])
    dF = ca.Function("dF", [ts], [f.casadi(ts, 1)])
    for s in [0.1, 1.3, 4.0]:
        assert np.allclose(np.array(F(s)), f(s), atol=1e-13)
        assert np.allclose(np.array(dF(s)), f(s, 1), atol=1e-12)
        assert np.allclose(f(s), [[np.cos(s), np.sin(s), 1.0], [2.0, np.sin(2 * s), np.cos(s)]], atol=1e-13)


def test_rejects_even_sample_counts_and_nan():
    with pytest.raises(ValueError, match="odd"):
        PeriodicInterpolant.from_samples(np.zeros(8), 1.0)
    with pytest.raises(ValueError, match="NaN"):
        PeriodicInterpolant.from_samples(np.r_[np.zeros(6), np.nan], 1.0)
