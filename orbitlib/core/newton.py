"""One damped (Gauss-)Newton iteration for the shooting problems of orbitlib.

The periodic orbit (multiple shooting on ``z' = f(z)``), the invariant circles ``Gamma(e)`` of the continuation
(Proposition 2) and the Hamiltonian boundary value problem of the stable-manifold shooting all solve
``r(w) = 0`` with Jacobians from CVODES sensitivities. :func:`damped_newton` is the one iteration they share:
least-squares steps (the systems may be over-determined or rank deficient; a sparse square Jacobian, as the
multiple-shooting ones are, is solved by sparse LU), backtracking on the residual norm,
trial points where the integration fails count as "no decrease", and a bounded number of steps. Ctrl-C ends it
at once, also when it arrives inside a CasADi call (:func:`orbitlib.tools.interrupt.interruptible`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import scipy.sparse as sparse
from scipy.sparse.linalg import splu

from ..errors import IntegrationError
from ..tools.interrupt import interruptible

__all__ = ["NewtonResult", "damped_newton"]


@dataclass(frozen=True)
class NewtonResult:
    """The outcome of :func:`damped_newton`.

    Attributes
    ----------
    x : numpy.ndarray
        The last accepted iterate.
    residual : numpy.ndarray
        ``r(x)``.
    jacobian : numpy.ndarray or scipy.sparse.csc_matrix
        ``dr/dx`` at ``x``, as the residual function returned it.
    extra : object
        Whatever the residual function returned beyond ``(r, J)`` at ``x`` (``None`` if nothing).
    iterations : int
        Accepted Newton steps.
    converged : bool
        ``norm(r) <= tol``.
    reason : str
        ``"converged"``, ``"max_iter"``, ``"no decrease"`` (the line search found no better point),
        ``"deadline"`` (out of time) or ``"non-finite residual or Jacobian at the start"`` (no step can be taken;
        trial points with a non-finite residual or Jacobian are rejected by the line search).
    """

    x: np.ndarray = field(repr=False)
    residual: np.ndarray = field(repr=False)
    jacobian: np.ndarray = field(repr=False)
    extra: object = field(repr=False)
    iterations: int
    converged: bool
    reason: str

    @property
    def residual_norm(self) -> float:
        """``max |r(x)|``."""
        return float(np.max(np.abs(self.residual))) if self.residual.size else 0.0


def _evaluate(fun: Callable, x: np.ndarray):
    with interruptible():
        out = fun(x)
    J = sparse.csc_matrix(out[1], dtype=float) if sparse.issparse(out[1]) else np.asarray(out[1], dtype=float)
    return np.asarray(out[0], dtype=float), J, (out[2] if len(out) > 2 else None)


def _finite(J) -> bool:
    return bool(np.all(np.isfinite(J.data if sparse.issparse(J) else J)))


def _newton_step(J, r: np.ndarray) -> np.ndarray:
    """The least-squares solution of ``J dx = -r``: by sparse LU for a square sparse ``J`` (the block-bidiagonal
    multiple-shooting Jacobians: about 1 ms against 10-60 ms for the dense least squares at 250-1000 unknowns),
    by LAPACK's least squares otherwise and where the LU finds ``J`` numerically singular (a pivot below
    ``size * eps`` times the largest)."""
    if sparse.issparse(J):
        if J.shape[0] == J.shape[1]:
            try:
                lu = splu(J)
                pivots = np.abs(lu.U.diagonal())
                if pivots.min() > J.shape[0] * np.finfo(float).eps * pivots.max():  # not numerically singular
                    step = lu.solve(-r)
                    if np.all(np.isfinite(step)):
                        return step
            except RuntimeError:  # exactly singular
                pass
        J = J.toarray()  # singular or not square: the minimum-norm least-squares step
    return np.linalg.lstsq(J, -r, rcond=None)[0]


def damped_newton(fun: Callable, x0, *, tol: float, max_iter: int, norm: Callable = np.linalg.norm,
                  converged: Callable | None = None, admissible: Callable | None = None, min_damping: float = 1e-4,
                  sufficient_decrease: float = 1e-4,
                  failures: tuple = (RuntimeError, IntegrationError, np.linalg.LinAlgError),
                  deadline: float | None = None) -> NewtonResult:
    """Solve ``r(x) = 0`` by Newton steps ``J dx = -r`` (least squares) with backtracking.

    Parameters
    ----------
    fun : callable
        ``x -> (r, J)`` or ``(r, J, extra)``; ``J`` dense or a ``scipy.sparse`` matrix.
    x0 : array_like
        Start.
    tol : float
        Convergence when ``norm(r) <= tol`` (or when ``converged(x, r)`` is true, if given).
    max_iter : int
        At most this many accepted steps.
    norm : callable, optional
        Norm of the residual used for the decrease test and the default convergence test.
    converged : callable, optional
        ``(x, r) -> bool`` replacing the test ``norm(r) <= tol``.
    admissible : callable, optional
        ``x -> bool``; trial points where it is false are rejected (e.g. a positive period).
    min_damping : float, optional
        The backtracking halves the step down to this factor.
    sufficient_decrease : float, optional
        Armijo constant ``c``: a trial is accepted if ``norm(r_new) < (1 - c lam) norm(r)``.
    failures : tuple of type, optional
        Exceptions of a trial evaluation that count as "no decrease" (an integration that failed there).
    deadline : float, optional
        A ``time.monotonic()`` value after which the iteration stops (``reason = "deadline"``).

    Returns
    -------
    NewtonResult
        The last iterate, whether it converged and why it stopped.

    Raises
    ------
    KeyboardInterrupt
        Ctrl-C, also when CasADi reported it as a failed integration.
    """
    done = converged or (lambda x, r: norm(r) <= tol)
    x = np.array(x0, dtype=float)
    r, J, extra = _evaluate(fun, x)
    it = 0
    reason = "converged"
    while not done(x, r):
        if not (np.all(np.isfinite(r)) and _finite(J)):  # only the start can be: trials are checked
            reason = "non-finite residual or Jacobian at the start"
            break
        if it >= max_iter:
            reason = "max_iter"
            break
        if deadline is not None and time.monotonic() > deadline:
            reason = "deadline"
            break
        step = _newton_step(J, r)
        lam, accepted = 1.0, None
        while lam >= min_damping and (deadline is None or time.monotonic() <= deadline):
            trial = x + lam * step
            if admissible is None or admissible(trial):
                try:
                    cand = _evaluate(fun, trial)
                except failures:
                    cand = None
                if cand is not None and np.all(np.isfinite(cand[0])) and _finite(cand[1]) and \
                        norm(cand[0]) < (1.0 - sufficient_decrease * lam) * norm(r):
                    accepted = (trial, cand)
                    break
            lam *= 0.5
        if accepted is None:
            reason = "no decrease"
            break
        x, (r, J, extra) = accepted
        it += 1
    return NewtonResult(x, r, J, extra, it, bool(done(x, r)), "converged" if done(x, r) else reason)
