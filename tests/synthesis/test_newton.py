"""orbitlib.core.newton.damped_newton on closed-form root problems.

The one damped (Gauss-)Newton iteration behind the periodic orbit, the invariant circles Gamma(e) of Proposition 2
and the stable-manifold shooting. Checked here on problems whose roots (or whose lack of one) are known in closed
form: convergence to the stated tolerance, the quadratic rate, the least-squares step (over-determined and rank
deficient systems), the bound on the steps, the backtracking with rejected and failing trial points, the deadline.
"""

import math

import numpy as np
import pytest

from orbitlib.core.newton import NewtonResult, damped_newton
from orbitlib.errors import IntegrationError


def _circle_and_diagonal(history=None):
    """``r(x, y) = (x^2 + y^2 - 4, x - y)``: the roots are ``+-(sqrt 2, sqrt 2)``."""
    def fun(w):
        x, y = w
        r = np.array([x * x + y * y - 4.0, x - y])
        if history is not None:
            history.append(float(np.linalg.norm(r)))
        return r, np.array([[2 * x, 2 * y], [1.0, -1.0]])
    return fun


def test_converges_to_the_closed_form_root_quadratically():
    """Proposition 2's corrector (and every shooting problem) rests on this: from (3, 1) the iteration reaches the root
    (sqrt 2, sqrt 2) to the tolerance, with full steps and the quadratic rate |r_{k+1}| <= C |r_k|^2."""
    history = []
    sol = damped_newton(_circle_and_diagonal(history), [3.0, 1.0], tol=1e-12, max_iter=20)
    assert isinstance(sol, NewtonResult)
    assert sol.converged and sol.reason == "converged"
    assert sol.residual_norm <= 1e-12 and np.linalg.norm(sol.residual) <= 1e-12
    assert np.max(np.abs(sol.x - math.sqrt(2.0))) < 1e-13  # measured 6.7e-16
    # every step was a full Newton step (one evaluation per step): the history is the iterates' residuals
    assert len(history) == sol.iterations + 1 and sol.iterations <= 6  # measured: 5 steps
    r = np.array(history)
    assert np.all(np.diff(r) < 0)
    # quadratic: r_{k+1} / r_k^2 measured 0.053, 0.041, 0.060, 0.062, 0.067 (the last one at rounding level);
    # a linear rate would leave the ratio unbounded as r_k -> 0
    ratios = r[1:] / r[:-1] ** 2
    assert np.all(ratios < 1.0), ratios
    assert r[-2] < 1e-6 and r[-1] < 1e-13  # measured 2.6e-7 then 4.4e-15: one step squares the residual
    # the Jacobian returned is the one at the solution (dr/dx of the closed form)
    assert np.allclose(sol.jacobian, [[2 * sol.x[0], 2 * sol.x[1]], [1.0, -1.0]], rtol=0, atol=1e-14)


def test_an_already_converged_start_takes_no_step():
    """The convergence test comes first: a start on the root returns it unchanged after 0 steps."""
    start = np.array([math.sqrt(2.0), math.sqrt(2.0)])
    sol = damped_newton(_circle_and_diagonal(), start, tol=1e-12, max_iter=5)
    assert sol.converged and sol.iterations == 0 and np.array_equal(sol.x, start)


def test_least_squares_steps_for_overdetermined_and_rank_deficient_systems():
    """The closing conditions of Gamma(e) are 2n + 1 equations for 2n unknowns (consistent because H is conserved):
    the step is a least-squares step. An over-determined consistent system converges to its root; a rank-deficient
    linear one takes the minimum-norm step, (0, 0) -> (1, 1) on x + y = 2, in one step."""
    def over(w):  # three equations, root (1, 2)
        x, y = w
        return np.array([x + y - 3.0, x * y - 2.0, y - 2.0 * x]), np.array([[1.0, 1.0], [y, x], [-2.0, 1.0]])

    sol = damped_newton(over, [1.3, 1.5], tol=1e-12, max_iter=20)
    assert sol.converged and np.max(np.abs(sol.x - [1.0, 2.0])) < 1e-12  # measured: exact (0)

    def singular(w):  # the same equation twice: a rank-1 Jacobian
        s = w[0] + w[1] - 2.0
        return np.array([s, 2.0 * s]), np.array([[1.0, 1.0], [2.0, 2.0]])

    sol = damped_newton(singular, [0.0, 0.0], tol=1e-14, max_iter=5)
    assert sol.converged and sol.iterations == 1
    assert np.max(np.abs(sol.x - [1.0, 1.0])) < 1e-14  # the minimum-norm solution (measured: exact)


def test_the_iteration_bound_is_honoured_without_a_root():
    """r(x) = exp(x) has no root and every full step x -> x - 1 decreases it: the iteration runs into its bound,
    stops there with reason 'max_iter' and the closed-form iterate x0 - max_iter (no hang, no NaN)."""
    calls = []

    def fun(x):
        calls.append(float(x[0]))
        return np.exp(x), np.diag(np.exp(x))

    sol = damped_newton(fun, [0.5], tol=1e-12, max_iter=7)
    assert not sol.converged and sol.reason == "max_iter" and sol.iterations == 7
    assert abs(sol.x[0] - (0.5 - 7)) < 1e-14 and np.isclose(sol.residual[0], np.exp(-6.5), rtol=1e-14)
    assert len(calls) == 8  # one evaluation per accepted full step, plus the start


def test_a_problem_with_no_root_stops_with_no_decrease_at_the_least_squares_minimum():
    """r(x) = x^2 + 1 >= 1 has no root: the damped iteration stops ('no decrease') within a bounded number of
    evaluations, finite and near the minimiser x = 0 of |r|, with |r| >= 1 (closed form)."""
    calls = []

    def fun(x):
        calls.append(float(x[0]))
        return np.array([x[0] ** 2 + 1.0]), np.array([[2.0 * x[0]]])

    min_damping, max_iter = 1e-4, 30
    sol = damped_newton(fun, [0.7], tol=1e-10, max_iter=max_iter, min_damping=min_damping)
    assert not sol.converged and sol.reason == "no decrease"
    assert np.all(np.isfinite(sol.x)) and np.all(np.isfinite(calls))
    assert sol.residual_norm >= 1.0 and abs(sol.x[0]) < 1e-2  # measured x = -3.2e-4 after 5 steps
    # each step tries lam = 1, 1/2, ... >= min_damping: at most 1 + floor(log2(1 / min_damping)) trials
    trials = 1 + math.floor(math.log2(1 / min_damping))
    assert sol.iterations <= max_iter and len(calls) <= 1 + max_iter * trials  # measured 52 evaluations


def test_rejected_and_failing_trial_points_are_backtracked():
    """r(x) = log x, root 1, from x = 3: the full step lands at 3 - 3 log 3 < 0. An inadmissible trial (admissible),
    a trial whose evaluation fails with one of `failures` (an integration that failed there) and a NaN residual
    all count as 'no decrease' and the step is halved; the iteration still reaches the root."""
    def log_residual(x):
        return np.log(x), np.diag(1.0 / x)

    def failing(x):
        if x[0] <= 0:
            raise IntegrationError("made-up failure of a trial evaluation")
        return log_residual(x)

    def nan_outside(x):
        if x[0] <= 0:
            return np.array([np.nan]), np.array([[np.nan]])
        return log_residual(x)

    for fun, kw in ((log_residual, {"admissible": lambda x: x[0] > 0}), (failing, {}), (nan_outside, {})):
        sol = damped_newton(fun, [3.0], tol=1e-13, max_iter=30, **kw)
        assert sol.converged and abs(sol.x[0] - 1.0) < 1e-13, (fun, sol)  # measured: exact (0) after 6 steps


def test_an_exception_outside_failures_propagates():
    """Only the exception types in `failures` are taken for a failed trial: another one (here a ValueError, and
    Ctrl-C's KeyboardInterrupt) reaches the caller instead of being swallowed by the line search."""
    for exc in (ValueError, KeyboardInterrupt):
        def fun(x, exc=exc):
            if x[0] != 3.0:
                raise exc("not a failure of the trial point")
            return np.log(x), np.diag(1.0 / x)

        with pytest.raises(exc):
            damped_newton(fun, [3.0], tol=1e-13, max_iter=30)


def test_custom_convergence_test_norm_and_extra():
    """`converged` replaces norm(r) <= tol (the continuation uses max |r| <= tol); `extra` is what the residual
    function returned at the final iterate (the monodromy, for Gamma(e))."""
    def fun(w):
        r, J = _circle_and_diagonal()(w)
        return r, J, ("at", w.copy())

    seen = []

    def converged(x, r):
        seen.append(float(np.max(np.abs(r))))
        return np.max(np.abs(r)) <= 1e-3

    sol = damped_newton(fun, [3.0, 1.0], tol=0.0, max_iter=20, converged=converged, norm=lambda r: np.max(np.abs(r)))
    assert sol.converged and sol.reason == "converged"
    assert 0 < sol.residual_norm <= 1e-3  # stopped by the custom test, not at rounding level (tol = 0)
    assert sol.iterations == 4  # measured max |r|: 6, 2.1, 0.18, 2.0e-3, 2.6e-7
    assert sol.extra[0] == "at" and np.array_equal(sol.extra[1], sol.x)


def test_a_deadline_in_the_past_stops_before_the_first_step():
    """The time budget of the continuation: past its deadline the iteration stops with reason 'deadline' and the
    start as its iterate (no timing is measured: the deadline is already over)."""
    import time

    sol = damped_newton(_circle_and_diagonal(), [3.0, 1.0], tol=1e-12, max_iter=20, deadline=time.monotonic() - 1.0)
    assert not sol.converged and sol.reason == "deadline" and sol.iterations == 0
    assert np.array_equal(sol.x, [3.0, 1.0])
    on_root = damped_newton(_circle_and_diagonal(), [math.sqrt(2.0)] * 2, tol=1e-12, max_iter=20,
                            deadline=time.monotonic() - 1.0)
    assert on_root.converged and on_root.reason == "converged"  # converged wins over the deadline


def test_a_non_finite_jacobian_stops_with_a_reason_not_a_linalg_error():
    """A start whose Jacobian is not finite gives a result with its reason (no LinAlgError from lstsq, no LAPACK
    noise); a trial whose Jacobian is not finite is backtracked like a failed one."""
    import warnings

    from orbitlib.core.newton import damped_newton

    def fun(x):
        return np.array([x[0] - 1.0]), np.array([[np.nan if x[0] < 0 else 1.0]])

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = damped_newton(fun, [-2.0], tol=1e-12, max_iter=20)
    assert not res.converged and res.iterations == 0 and "non-finite" in res.reason

    def bad_far(x):  # the full step lands where J is NaN; halving it does not
        return np.array([x[0] ** 3 - 8.0]), np.array([[np.nan if x[0] > 10 else 3 * x[0] ** 2]])

    res = damped_newton(bad_far, [0.5], tol=1e-12, max_iter=60)
    assert res.converged and abs(res.x[0] - 2.0) < 1e-12


def test_a_sparse_jacobian_takes_the_same_steps_by_sparse_lu():
    """The multiple-shooting Jacobians are sparse and square: a ``scipy.sparse`` Jacobian is solved by sparse LU and
    gives the dense iteration's iterates (to rounding); a singular one, exactly or in floating point, falls back to the
    minimum-norm least-squares step, as a dense one takes; a sparse Jacobian with a NaN stops with the reason, as a
    dense one does."""
    import scipy.sparse as sparse

    def chain(w, as_sparse):  # a coupled chain x_{k+1} = x_k^2 / 4 + 1 ... solved from a guess: block-bidiagonal
        r = np.r_[w[0] - 1.0, w[1:] - 0.25 * w[:-1] ** 2 - 1.0]
        J = sparse.diags([np.ones(w.size), -0.5 * w[:-1]], [0, -1], format="csc")
        return r, (J if as_sparse else J.toarray())

    x0 = np.linspace(0.0, 3.0, 40)
    dense = damped_newton(lambda w: chain(w, False), x0, tol=1e-13, max_iter=30)
    sp = damped_newton(lambda w: chain(w, True), x0, tol=1e-13, max_iter=30)
    assert sparse.issparse(sp.jacobian) and sp.converged and sp.iterations == dense.iterations
    assert np.max(np.abs(sp.x - dense.x)) < 1e-13  # measured: 0 (the same steps)

    def singular(w):  # the same equation twice, as a sparse matrix: splu refuses it, least squares takes over
        s = w[0] + w[1] - 2.0
        return np.array([s, 2.0 * s]), sparse.csc_matrix([[1.0, 1.0], [2.0, 2.0]])

    sol = damped_newton(singular, [0.0, 0.0], tol=1e-14, max_iter=5)
    assert sol.converged and sol.iterations == 1 and np.max(np.abs(sol.x - [1.0, 1.0])) < 1e-14

    def nearly(w):  # singular in floating point only (a pivot of -5.6e-17 against 0.3): the dense step, not LU's
        J = np.array([[0.1, 0.3], [0.3, 0.9]])
        return J @ w - np.array([1.0, 3.0]), sparse.csc_matrix(J)

    dense_near = damped_newton(lambda w: (nearly(w)[0], nearly(w)[1].toarray()), [0.0, 0.0], tol=1e-12, max_iter=5)
    sparse_near = damped_newton(nearly, [0.0, 0.0], tol=1e-12, max_iter=5)
    assert sparse_near.converged and np.max(np.abs(sparse_near.x - dense_near.x)) < 1e-12
    assert np.max(np.abs(sparse_near.x - [1.0, 3.0])) < 1e-12  # the minimum-norm solution (LU alone: [10, 0])

    res = damped_newton(lambda w: (np.array([w[0] - 1.0]), sparse.csc_matrix([[np.nan]])), [-2.0], tol=1e-12,
                        max_iter=5)
    assert not res.converged and "non-finite" in res.reason
