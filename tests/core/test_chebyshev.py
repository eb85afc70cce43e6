"""Chebyshev interpolation (orbitlib.core.chebyshev) against closed forms: values, derivatives and Taylor
coefficients inside the interval, the CasADi expression, and the tail that says whether a function is resolved."""

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from orbitlib.core.chebyshev import ChebyshevInterpolant, chebyshev_nodes
from orbitlib.errors import InvalidSettingsError


def _fit(fn, a=-0.3, b=1.4, count=41):
    t = chebyshev_nodes(a, b, count)
    return ChebyshevInterpolant.from_samples(fn(t), a, b)


@given(a=st.floats(-3, 3), width=st.floats(0.2, 4), c=st.floats(-2, 2))
@settings(max_examples=30, deadline=None)
def test_an_analytic_function_and_its_derivatives_to_rounding(a, width, c):
    """exp(c t) on any interval, at points between 10 % and 90 % of it: values to 1e-13 relative, the first derivative
    to 1e-11 and the second to 1e-9 (times 1 / width per derivative: rounding is differentiated too), from 41 points.
    At the ends the derivatives are less accurate (the clustered nodes amplify rounding by ~N^2 per derivative)."""
    b = a + width
    I = _fit(lambda t: np.exp(c * t), a, b)
    s = a + width * np.linspace(0.1, 0.9, 11)
    scale = np.exp(abs(c) * max(abs(a), abs(b)))
    assert np.abs(I(s) - np.exp(c * s)).max() <= 1e-13 * scale
    assert np.abs(I(s, 1) - c * np.exp(c * s)).max() <= 1e-11 * scale * max(1, abs(c)) / min(width, 1)
    assert np.abs(I(s, 2) - c ** 2 * np.exp(c * s)).max() <= 1e-9 * scale * max(1, c * c) / min(width, 1) ** 2


def test_taylor_coefficients_at_an_interior_point_and_the_casadi_expression():
    """The Taylor coefficients of (sin, cos) at 0.4 match sin^(k)(0.4) / k! to 1e-10 for k <= 3 and 1e-8 at k = 5 (each
    derivative amplifies rounding by about N^2 / width); the CasADi
    expression equals the numpy evaluation to 1e-15; the nodes are increasing and contain both ends."""
    I = _fit(lambda t: np.stack([np.sin(t), np.cos(t)], axis=1))
    tay = I.taylor(0.4, 5)
    from math import factorial
    exact = np.array([[np.sin(0.4 + k * np.pi / 2), np.cos(0.4 + k * np.pi / 2)] for k in range(6)])
    exact /= np.array([factorial(k) for k in range(6)])[:, None]
    assert np.abs(tay - exact).max(axis=1)[:4].max() < 1e-10 and np.abs(tay - exact)[5].max() < 1e-8  # 2e-11, 1.5e-9
    x = ca.SX.sym("x")
    F = ca.Function("F", [x], [I.casadi(x)])
    assert np.abs(np.array(F(0.77)).ravel() - I(0.77)).max() < 1e-15
    t = chebyshev_nodes(-0.3, 1.4, 9)
    assert t[0] == -0.3 and abs(t[-1] - 1.4) < 1e-15 and np.all(np.diff(t) > 0)


def test_the_tail_tells_a_resolved_function_from_an_unresolved_one():
    """A smooth function has a tail at rounding level; a kink (|t - 0.5|) is not resolved by 41 points."""
    assert _fit(np.cos).tail_ratio() < 1e-14
    assert _fit(lambda t: np.abs(t - 0.5)).tail_ratio() > 1e-4


def test_bad_intervals_are_refused():
    with pytest.raises(InvalidSettingsError, match="a < b"):
        chebyshev_nodes(1.0, 1.0, 5)
    with pytest.raises(InvalidSettingsError, match="count >= 2"):
        chebyshev_nodes(0.0, 1.0, 1)
