"""The Hamiltonian of the HJE (eq. (6) [HJE_newCordinate]) and its Hamiltonian system (eq. (7) [hamiltoniansys]).

``H(x, p) = p^T F(x) - 1/4 G(x,p)^T R^{-1} G(x,p) + 1/2 xa^T Q(x0) xa`` with ``G = g0^T p0 + ga^T pa``
(Section 3), its minimiser ``ubar(x, p) = -1/2 R^{-1} G(x, p)`` and the vector field
``X_H = (dH/dp, -dH/dx)``, all by automatic differentiation (CasADi). States of the extended system are
``q = (x0, xa, p0, pa)`` in R^{2n}.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from .integrate import integrate
from .problem import OrbitalProblem
from .expressions import shared_subexpressions

__all__ = ["HamiltonianSystem", "hamiltonian_system", "gamma0_invariance_error", "conservation_error"]


@dataclass(frozen=True)
class HamiltonianSystem:
    """``H``, ``ubar`` and ``X_H`` of Section 3 as compiled CasADi functions of ``q = (x, p)``, each built on first
    use (``H_fn``, ``ubar_fn``, ``vector_field_fn``).

    Attributes
    ----------
    problem : OrbitalProblem
        The optimal control problem the Hamiltonian belongs to.
    """

    problem: OrbitalProblem

    def _symbols(self) -> tuple:
        """``q`` and the expressions of ``H`` and ``ubar``, built by automatic differentiation for each function on
        its first use (the linear analysis of a model derived through Hale's frame needs none of them; at ``n = 64``
        they take tens of seconds). Not cached: SX expressions do not pickle, the compiled functions do."""
        problem = self.problem
        n = problem.n
        q = ca.SX.sym("q", 2 * n)
        x, p = q[:n], q[n:]
        system = problem.system
        F = system.drift_fn(x)
        Gx = system.input_fn(x)
        Rinv = ca.DM(problem.R_inv)
        G = ca.mtimes(Gx.T, p)  # = g0^T p0 + ga^T pa
        ubar = -0.5 * ca.mtimes(Rinv, G)
        xa = x[1:]
        H = ca.dot(p, F) - 0.25 * ca.mtimes([G.T, Rinv, G]) + 0.5 * ca.mtimes([xa.T, problem.Q_expr(x[0]), xa])
        return q, H, ubar

    @cached_property
    def H_fn(self) -> ca.Function:
        """``q -> H(x, p)``."""
        q, H, _ = self._symbols()
        return ca.Function("H", [q], [shared_subexpressions(H)])

    @cached_property
    def ubar_fn(self) -> ca.Function:
        """``q -> ubar(x, p)``, the minimizing input, ``m x 1``."""
        q, _, ubar = self._symbols()
        return ca.Function("ubar", [q], [ubar])

    @cached_property
    def vector_field_fn(self) -> ca.Function:
        """``q -> X_H(q)`` (eq. (7) [hamiltoniansys]), ``2n x 1``."""
        q, H, _ = self._symbols()
        n = self.problem.n
        return ca.Function("X_H", [q], [shared_subexpressions(ca.vertcat(ca.gradient(H, q[n:]),
                                                                          -ca.gradient(H, q[:n])))])

    @property
    def n(self) -> int:
        """``n``; the extended state has ``2n`` entries."""
        return self.problem.n

    @property
    def period(self) -> float:
        """Period of the orbit in ``x0``."""
        return self.problem.period

    def H(self, q) -> float:
        """``H(x, p)`` (Section 3).

        Parameters
        ----------
        q : array_like
            ``(x, p)``, shape ``(2n,)``.

        Returns
        -------
        float
            The value of the Hamiltonian.
        """
        return float(self.H_fn(np.asarray(q, dtype=float)))

    def ubar(self, q) -> np.ndarray:
        """``ubar(x, p) = -1/2 R^{-1} (g0^T p0 + ga^T pa)``.

        Parameters
        ----------
        q : array_like
            ``(x, p)``, shape ``(2n,)``.

        Returns
        -------
        numpy.ndarray
            The minimizing input, shape ``(m,)``.
        """
        return np.array(self.ubar_fn(np.asarray(q, dtype=float)), dtype=float).reshape(-1)

    def vector_field(self, q) -> np.ndarray:
        """``X_H(q)``, the right side of eq. (7) [hamiltoniansys].

        Parameters
        ----------
        q : array_like
            ``(x, p)``, shape ``(2n,)``.

        Returns
        -------
        numpy.ndarray
            ``q'``, shape ``(2n,)``.
        """
        return np.array(self.vector_field_fn(np.asarray(q, dtype=float)), dtype=float).reshape(-1)

    def flow(self, q0, times, *, rtol: float = 1e-12) -> np.ndarray:
        """``Phi_H(t, q0)`` at ``times`` (array ``(len(times), 2n)``).

        Parameters
        ----------
        q0 : array_like
            Initial ``(x, p)``, shape ``(2n,)``.
        times : array_like
            Increasing output times, starting at the initial time.
        rtol : float, optional
            Relative tolerance of the integrator.

        Returns
        -------
        numpy.ndarray
            The trajectory, shape ``(len(times), 2n)``.

        Raises
        ------
        IntegrationError
            The flow could not be integrated (it blew up or the integrator failed).
        """
        return integrate(lambda q: self.vector_field_fn(q), q0, times, rtol=rtol)


def hamiltonian_system(problem: OrbitalProblem) -> HamiltonianSystem:
    """Build ``H``, ``ubar`` and ``X_H`` (eq. (7) [hamiltoniansys]) for ``problem`` by automatic differentiation.

    Parameters
    ----------
    problem : OrbitalProblem
        The transverse system with its cost weights.

    Returns
    -------
    HamiltonianSystem
        The compiled functions (each built on first use).
    """
    return HamiltonianSystem(problem)


def gamma0_invariance_error(ham: HamiltonianSystem, phases: int = 64) -> float:
    """Lemma 2: ``max |X_H(x0, 0) - (1, 0, ..., 0)|`` over sampled phases (zero iff Gamma_0 is invariant).

    Parameters
    ----------
    ham : HamiltonianSystem
        The Hamiltonian system.
    phases : int, optional
        Number of equally spaced phases in ``[0, T)``.

    Returns
    -------
    float
        The largest deviation.
    """
    n = ham.n
    e = np.zeros(2 * n)
    e[0] = 1.0
    err = 0.0
    for x0 in np.linspace(0.0, ham.period, phases, endpoint=False):
        q = np.zeros(2 * n)
        q[0] = x0
        err = max(err, float(np.max(np.abs(ham.vector_field(q) - e))))
    return err


def conservation_error(ham: HamiltonianSystem, q0, t_final: float, samples: int = 101, rtol: float = 1e-12) -> float:
    """``max_t |H(Phi_H(t, q0)) - H(q0)|`` over ``[0, t_final]``: ``H`` is a first integral of ``X_H``.

    Parameters
    ----------
    ham : HamiltonianSystem
        The Hamiltonian system.
    q0 : array_like
        Initial ``(x, p)``, shape ``(2n,)``.
    t_final : float
        Length of the time interval.
    samples : int, optional
        Number of equally spaced sample times.
    rtol : float, optional
        Relative tolerance of the integrator.

    Returns
    -------
    float
        The largest drift of ``H``.

    Raises
    ------
    IntegrationError
        The flow could not be integrated.
    """
    traj = ham.flow(q0, np.linspace(0.0, t_final, samples), rtol=rtol)
    H0 = ham.H(traj[0])
    return float(max(abs(ham.H(q) - H0) for q in traj))
