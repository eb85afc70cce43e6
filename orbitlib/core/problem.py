"""The optimal orbital stabilization problem (Problem 1): cost eq. (5) [cost_new_coordinates] on a transverse system.

``J(x(0), u) = int_0^inf 1/2 xa^T Q(x0) xa + u^T R u dt`` with ``Q(x0)`` positive semidefinite and
``period``-periodic in the phase ``x0``, and ``R`` positive definite. Time is physical time
(:mod:`orbitlib.core.conventions`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

from ..errors import InvalidCostError, InvalidSystemError
from .expressions import as_matrix
from .system import TransverseSystem

__all__ = ["QuadraticCost", "OrbitalProblem"]


def as_weight(value, what: str) -> np.ndarray:
    """A weight as a finite square 2-D float array, or :class:`~orbitlib.errors.InvalidCostError`."""
    try:
        M = np.atleast_2d(np.asarray(value, dtype=float))
    except (TypeError, ValueError) as exc:
        raise InvalidCostError(f"{what} must be a numeric matrix, got {value!r}") from exc
    if M.ndim != 2 or M.shape[0] != M.shape[1] or M.size == 0:
        raise InvalidCostError(f"{what} must be a square matrix, got shape {M.shape}")
    return M


def check_symmetric_psd(M: np.ndarray, what: str, definite: bool) -> None:
    """:class:`~orbitlib.errors.InvalidCostError` unless ``M`` is finite, symmetric and positive (semi)definite."""
    if not np.all(np.isfinite(M)):
        raise InvalidCostError(f"{what} contains NaN or inf")
    scale = max(1.0, np.max(np.abs(M)))
    if np.max(np.abs(M - M.T)) > 1e-12 * scale:
        raise InvalidCostError(f"{what} must be symmetric, but |M - M^T| = {np.max(np.abs(M - M.T)):.3g}")
    lam = np.linalg.eigvalsh(0.5 * (M + M.T))
    if definite and lam.min() <= 1e-14 * scale:
        raise InvalidCostError(f"{what} must be positive definite, but its smallest eigenvalue is {lam.min():.3g}")
    if not definite and lam.min() < -1e-12 * scale:
        raise InvalidCostError(f"{what} must be positive semidefinite, but has eigenvalue {lam.min():.3g}")


@dataclass(frozen=True)
class QuadraticCost:
    """Weights of eq. (5) [cost_new_coordinates]: ``1/2 xa^T Q(x0) xa + u^T R u``.

    Attributes
    ----------
    Q : array_like or callable
        ``(n-1) x (n-1)`` array, or a callable ``Q(x0)`` (CasADi-compatible, periodic in ``x0``) returning one.
    R : array_like
        ``m x m`` symmetric positive definite array.

    Raises
    ------
    InvalidCostError
        ``R`` is not symmetric positive definite or a constant ``Q`` not symmetric positive semidefinite.
    """

    Q: object
    R: object

    def __post_init__(self):
        check_symmetric_psd(as_weight(self.R, "R"), "R", definite=True)
        if not callable(self.Q):
            check_symmetric_psd(as_weight(self.Q, "Q"), "Q", definite=False)

    def R_array(self) -> np.ndarray:
        """``R`` as an array.

        Returns
        -------
        numpy.ndarray
            ``R``, shape ``(m, m)``.
        """
        return as_weight(self.R, "R")

    def Q_expr(self, x0, size: int):
        """``Q(x0)`` as a CasADi matrix (``x0`` a symbol or a number).

        Parameters
        ----------
        x0 : casadi.SX or float
            The phase.
        size : int
            ``k = n - 1``, the size of ``Q``.

        Returns
        -------
        casadi.SX
            ``Q(x0)``, ``size x size``.

        Raises
        ------
        InvalidSystemError
            A callable ``Q`` does not return a ``size x size`` matrix.
        """
        if callable(self.Q):
            return as_matrix(self.Q(x0), size, size, "Q(x0)")
        return ca.SX(ca.DM(np.atleast_2d(np.asarray(self.Q, dtype=float))))

    def Q_at(self, x0: float, size: int) -> np.ndarray:
        """``Q(x0)`` as a numpy array.

        Parameters
        ----------
        x0 : float
            The phase.
        size : int
            ``k = n - 1``, the size of ``Q``.

        Returns
        -------
        numpy.ndarray
            ``Q(x0)``, shape ``(size, size)``.
        """
        s = ca.SX.sym("s")
        fn = ca.Function("Q", [s], [self.Q_expr(s, size)])
        return np.array(fn(float(x0)), dtype=float).reshape(size, size)

    def validate(self, k: int, m: int, period: float) -> None:
        """Check shapes, ``R > 0`` and ``Q(x0) >= 0`` at 64 phases, and the periodicity of a callable ``Q``.

        Parameters
        ----------
        k : int
            Number of transverse coordinates ``n - 1``.
        m : int
            Number of inputs.
        period : float
            The orbit's period ``T``.

        Raises
        ------
        InvalidCostError
            A weight has the wrong shape, ``R`` is not positive definite, ``Q(x0)`` is not positive semidefinite or not
            ``T``-periodic, or ``Q(x0)`` cannot be evaluated.
        """
        R = self.R_array()
        if not isinstance(k, (int, np.integer)) or not isinstance(m, (int, np.integer)):
            raise InvalidCostError(f"the cost needs integer sizes, got k = {k!r}, m = {m!r}")
        if R.shape != (m, m):
            raise InvalidCostError(f"R must be {m}x{m} (one row/column per input), got shape {R.shape}")
        check_symmetric_psd(R, "R", definite=True)
        if not callable(self.Q):
            Q = as_weight(self.Q, "Q")
            if Q.shape != (k, k):
                raise InvalidCostError(f"Q must be {k}x{k} (it weights the n-1 transverse coordinates xa), "
                                       f"got shape {Q.shape}")
            check_symmetric_psd(Q, "Q", definite=False)
            return
        try:
            for x0 in np.linspace(0.0, period, 64, endpoint=False):
                check_symmetric_psd(self.Q_at(x0, k), f"Q(x0={x0:.4g})", definite=False)
            dev = np.max(np.abs(self.Q_at(0.3 * period + period, k) - self.Q_at(0.3 * period, k)))
        except InvalidCostError:
            raise
        except Exception as exc:
            raise InvalidCostError(f"evaluating Q(x0) failed: {exc}") from exc
        if dev > 1e-9 * max(1.0, np.max(np.abs(self.Q_at(0.3 * period, k)))):
            raise InvalidCostError(f"Q(x0) must be periodic with the orbit's period {period:.6g}; "
                                   f"Q(x0 + T) - Q(x0) = {dev:.3g}")


@dataclass(frozen=True)
class OrbitalProblem:
    """Problem 1 of the paper: stabilize the ``x0``-axis of ``system`` minimising ``cost``.

    Attributes
    ----------
    system : TransverseSystem
        The system in transverse coordinates (eq. (4) [controlSys_transformed]).
    cost : QuadraticCost
        The weights of eq. (5) [cost_new_coordinates].
    name : str
        A label used in reports.

    Raises
    ------
    InvalidSystemError
        ``system`` is not a :class:`~orbitlib.core.system.TransverseSystem`.
    InvalidCostError
        ``cost`` is not a :class:`QuadraticCost` or does not fit the system (see :meth:`QuadraticCost.validate`).
    """

    system: TransverseSystem
    cost: QuadraticCost
    name: str = field(default="")

    def __post_init__(self):
        if not isinstance(self.system, TransverseSystem):
            raise InvalidSystemError(f"system must be a TransverseSystem (e.g. orbitlib.transverse_system(...)), got "
                                     f"{type(self.system).__name__}")
        if not isinstance(self.cost, QuadraticCost):
            raise InvalidCostError(f"cost must be a QuadraticCost, got {type(self.cost).__name__}")
        self.cost.validate(self.system.n - 1, self.system.m, self.system.period)

    @property
    def n(self) -> int:
        """State dimension ``n``."""
        return self.system.n

    @property
    def m(self) -> int:
        """Input dimension ``m``."""
        return self.system.m

    @property
    def period(self) -> float:
        """Period ``T`` of the orbit (physical time)."""
        return self.system.period

    @cached_property
    def R(self) -> np.ndarray:
        """Input weight ``R``."""
        return self.cost.R_array()

    @cached_property
    def R_inv(self) -> np.ndarray:
        """``R^{-1}``."""
        return np.linalg.inv(self.R)

    def Q_expr(self, x0):
        """``Q(x0)`` as a CasADi expression.

        Parameters
        ----------
        x0 : casadi.SX or float
            The phase.

        Returns
        -------
        casadi.SX
            ``Q(x0)``, ``(n-1) x (n-1)``.
        """
        return self.cost.Q_expr(x0, self.n - 1)

    def stage_cost(self, x, u) -> float:
        """The integrand ``1/2 xa^T Q(x0) xa + u^T R u`` of eq. (5) [cost_new_coordinates].

        Parameters
        ----------
        x : array_like
            State ``(x0, xa)``, shape ``(n,)``.
        u : array_like
            Input, shape ``(m,)``.

        Returns
        -------
        float
            The running cost.
        """
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float).reshape(-1)
        Q = self.cost.Q_at(x[0], self.n - 1)
        xa = x[1:]
        return float(0.5 * xa @ Q @ xa + u @ self.R @ u)

    def with_cost(self, Q=None, R=None) -> "OrbitalProblem":
        """The same system with other weights.

        Parameters
        ----------
        Q : array_like or callable, optional
            New ``Q`` (None keeps the current one).
        R : array_like, optional
            New ``R`` (None keeps the current one).

        Returns
        -------
        OrbitalProblem
            The new problem, with the same name.

        Raises
        ------
        InvalidCostError
            The new weights violate the standing assumptions.
        """
        return OrbitalProblem(self.system, QuadraticCost(self.cost.Q if Q is None else Q,
                                                         self.cost.R if R is None else R), self.name)

    def normalised(self) -> "OrbitalProblem":
        """The same problem in the paper's normalised convention (period 1, :mod:`orbitlib.core.conventions`).

        With ``s = x0 / T`` and ``tau = t / T``: ``dxa/dtau = T (A xa + fa + ga u)``, ``Q_1 = T Q(T s)``, ``R_1 = T R``.

        Returns
        -------
        OrbitalProblem
            The problem in ``(s, tau)``, with period 1.
        """
        sys = self.system
        T = sys.period
        n = sys.n
        s = ca.SX.sym("s", n)
        x = ca.vertcat(T * s[0], s[1:])
        scale = ca.vertcat(1, T * ca.DM.ones(n - 1))
        F1 = sys.drift_fn(x) * scale
        G1 = ca.mtimes(ca.diag(scale), sys.input_fn(x))
        sys1 = TransverseSystem(n, sys.m, 1.0, ca.Function("F", [s], [F1]), ca.Function("G", [s], [G1]),
                                f"{sys.name} (normalised, period 1)", sys.source + "; normalised to period 1", None)
        k = n - 1
        if callable(self.cost.Q):
            Q1 = lambda s0: T * self.cost.Q_expr(T * s0, k)  # noqa: E731
        else:
            Q1 = T * self.cost.Q_at(0.0, k)
        return OrbitalProblem(sys1, QuadraticCost(Q1, T * self.R), self.name + " (normalised)")
