"""CasADi helpers of the core layer: the buffered numeric caller."""

import casadi as ca
import numpy as np
import pytest

from orbitlib.core.expressions import numeric_caller


def test_the_buffered_caller_equals_a_plain_call_and_returns_fresh_arrays():
    x = ca.SX.sym("x", 3)
    fn = ca.Function("f", [x], [ca.vertcat(ca.sin(x[0]) * x[1], x[2] ** 2 - x[0])])
    call = numeric_caller(fn)
    rng = np.random.default_rng(0)
    values = [rng.normal(size=3) for _ in range(5)]
    outs = [call(v) for v in values]
    for v, out in zip(values, outs):  # earlier results are not overwritten by later calls
        assert np.array_equal(out, np.array(fn(v), dtype=float).reshape(-1))


def test_the_buffered_caller_refuses_functions_of_several_inputs():
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    with pytest.raises(ValueError, match="one dense input and one dense output"):
        numeric_caller(ca.Function("f", [x, y], [x * y]))


def test_a_failed_evaluation_raises_instead_of_returning_the_previous_values():
    """LAPACK's LU on a singular matrix fails without an exception inside a buffer; the caller reads the flag."""
    x = ca.MX.sym("x", 3, 3)
    call = numeric_caller(ca.Function("f", [ca.vec(x)], [ca.solve(x, ca.DM.ones(3), "lapacklu")]))
    assert np.allclose(call(2 * np.eye(3).ravel()), 0.5)
    with pytest.raises(RuntimeError, match="evaluation failed"):
        call(np.ones(9))  # singular, no zero row
    with pytest.raises(ValueError):  # a wrong length is not broadcast
        call([1.0])


def test_a_busy_buffer_gives_the_same_values_by_a_plain_call():
    """While the buffer is in use (another thread, a callback inside fn) the caller evaluates plainly: the same flat
    values, column by column as the buffer holds them, for a matrix output too."""
    x = ca.SX.sym("x", 2)
    fn = ca.Function("f", [x], [ca.vertcat(ca.horzcat(x[0], 2 * x[1], 3.0), ca.horzcat(-x[1], x[0] * x[1], 5.0))])
    call = numeric_caller(fn)
    v = np.array([0.3, -1.7])
    free = call(v)
    assert np.array_equal(free, np.array(fn(v), dtype=float).T.reshape(-1))  # column by column
    with call.lock:
        busy = call(v)
    assert np.array_equal(busy, free)
