"""Linearization of eq. (7) [hamiltoniansys] along Gamma_0: ``calH(t)`` (eq. (8) [lin_hamiltoniansys]) and its blocks.

Along the trivial solution ``q(t) = (t, 0, 0, 0)`` (Lemma 2) the variational equation is
``d/dt (x0, xa, p0, pa) = calH(t) (x0, xa, p0, pa)`` with

``calH(t) = [[0, f0tilde^T, W00, W0a], [0, A, Wa0, -Rbar], [0, 0, 0, 0], [0, -Q, -f0tilde, -A^T]]``,

``W_ij = -1/2 g_i R^{-1} g_j^T`` and ``Rbar = -W_aa = 1/2 ga R^{-1} ga^T``. After the reordering
``(x0, p0, xa, pa)`` it becomes eq. (9) [lin_hamiltoniansys_new] with ``Ham(t) = [[A, -Rbar], [-Q, -A^T]]``
in the lower right block. :func:`linearize` computes ``calH`` by automatic differentiation of ``X_H``, or, for a
model derived through Hale's frame, assembles it from the blocks' closed forms on the orbit (:func:`linearize`'s
``route``); :func:`assemble_calH` assembles it from the blocks by the paper's formula (an independent route).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

from .hamiltonian import HamiltonianSystem
from .riccati import PeriodicLQ

__all__ = ["LinearizationAlongOrbit", "linearize", "reorder_permutation", "assemble_calH", "Blocks"]


def reorder_permutation(n: int) -> np.ndarray:
    """Permutation matrix ``S`` with ``S (x0, xa, p0, pa) = (x0, p0, xa, pa)`` (the paper's 'reordering').

    Parameters
    ----------
    n : int
        State dimension.

    Returns
    -------
    numpy.ndarray
        ``S``, shape ``(2n, 2n)``.
    """
    order = [0, n] + list(range(1, n)) + list(range(n + 1, 2 * n))
    return np.eye(2 * n)[order]


@dataclass(frozen=True)
class Blocks:
    """The blocks of eq. (8) [lin_hamiltoniansys] at one time ``t``.

    Attributes
    ----------
    A, Rbar, Q : numpy.ndarray
        ``k x k`` blocks of ``Ham(t)`` (``k = n - 1``).
    W00 : float
        ``-1/2 g0 R^{-1} g0^T``.
    W0a, Wa0 : numpy.ndarray
        ``-1/2 g0 R^{-1} ga^T`` and ``-1/2 ga R^{-1} g0^T``, shape ``(k,)``.
    f0tilde : numpy.ndarray
        ``f0tilde(t)`` of Lemma 1 (iv), shape ``(k,)``.
    """

    A: np.ndarray
    Rbar: np.ndarray
    Q: np.ndarray
    W00: float
    W0a: np.ndarray
    Wa0: np.ndarray
    f0tilde: np.ndarray


def assemble_calH(b: Blocks) -> np.ndarray:
    """``calH(t)`` of eq. (8) [lin_hamiltoniansys] assembled from its blocks by the paper's formula.

    Parameters
    ----------
    b : Blocks
        The blocks at one time.

    Returns
    -------
    numpy.ndarray
        ``calH(t)``, shape ``(2n, 2n)``.
    """
    k = b.A.shape[0]
    n = k + 1
    M = np.zeros((2 * n, 2 * n))
    M[0, 1:n] = b.f0tilde
    M[0, n] = b.W00
    M[0, n + 1:] = b.W0a
    M[1:n, 1:n] = b.A
    M[1:n, n] = b.Wa0
    M[1:n, n + 1:] = -b.Rbar
    M[n + 1:, 1:n] = -b.Q
    M[n + 1:, n] = -b.f0tilde
    M[n + 1:, n + 1:] = -b.A.T
    return M


@dataclass(frozen=True)
class LinearizationAlongOrbit:
    """``calH(t)`` (eq. (8) [lin_hamiltoniansys]), its reordering (eq. (9) [lin_hamiltoniansys_new]), blocks on Gamma_0.

    Attributes
    ----------
    hamiltonian : HamiltonianSystem
        The Hamiltonian system that is linearized.
    calH_fn : casadi.Function
        ``t -> calH(t)``, ``2n x 2n``.
    blocks_fn : casadi.Function
        ``t -> (A, Rbar, Q, W00, W0a, Wa0, f0tilde, input_gain)``.
    route : str
        How ``calH`` was obtained: ``"automatic differentiation"`` of ``X_H``, or ``"orbit formulas"`` (assembled from
        the blocks, which come from the closed forms of
        :attr:`~orbitlib.core.system.TransverseSystem.on_orbit_fn`).
    """

    hamiltonian: HamiltonianSystem
    calH_fn: ca.Function = field(repr=False)
    blocks_fn: ca.Function = field(repr=False)
    route: str = "automatic differentiation"

    @property
    def n(self) -> int:
        """``n``."""
        return self.hamiltonian.n

    @property
    def period(self) -> float:
        """Period ``T``."""
        return self.hamiltonian.period

    def calH(self, t: float) -> np.ndarray:
        """``calH(t)`` of eq. (8) [lin_hamiltoniansys] by automatic differentiation of ``X_H`` at ``(t, 0, 0, 0)``.

        Parameters
        ----------
        t : float
            Time (= phase ``x0``).

        Returns
        -------
        numpy.ndarray
            ``calH(t)``, shape ``(2n, 2n)``.
        """
        d = 2 * self.n
        return np.array(self.calH_fn(float(t)), dtype=float).reshape(d, d)

    def calH_reordered(self, t: float) -> np.ndarray:
        """``tilde calH(t)`` of eq. (9) [lin_hamiltoniansys_new]: ``S calH(t) S^T`` with the reordering ``S``.

        Parameters
        ----------
        t : float
            Time (= phase ``x0``).

        Returns
        -------
        numpy.ndarray
            ``tilde calH(t)``, shape ``(2n, 2n)``.
        """
        S = reorder_permutation(self.n)
        return S @ self.calH(t) @ S.T

    def blocks(self, t: float) -> Blocks:
        """``A, Rbar, Q, W00, W0a, Wa0, f0tilde`` at time ``t`` (phase ``x0 = t``).

        Parameters
        ----------
        t : float
            Time (= phase ``x0``).

        Returns
        -------
        Blocks
            The blocks of eq. (8) [lin_hamiltoniansys].
        """
        k = self.n - 1
        out = [np.array(v, dtype=float) for v in self.blocks_fn(float(t))]
        return Blocks(A=out[0].reshape(k, k), Rbar=out[1].reshape(k, k), Q=out[2].reshape(k, k),
                      W00=float(out[3].item()), W0a=out[4].reshape(k), Wa0=out[5].reshape(k), f0tilde=out[6].reshape(k))

    def Ham(self, t: float) -> np.ndarray:
        """``Ham(t) = [[A, -Rbar], [-Q, -A^T]]`` (Section 3).

        Parameters
        ----------
        t : float
            Time (= phase ``x0``).

        Returns
        -------
        numpy.ndarray
            ``Ham(t)``, shape ``(2(n - 1), 2(n - 1))``.
        """
        b = self.blocks(t)
        return np.block([[b.A, -b.Rbar], [-b.Q, -b.A.T]])

    def periodic_lq(self) -> PeriodicLQ:
        """The data ``(A(t), Rbar(t), Q(t))`` of the periodic Riccati equation (eq. (11) [p1Riccati]), built once
        (the same object at every call, so that what it caches, as its growth profile, is shared by the stages).

        Returns
        -------
        PeriodicLQ
            With the input gain ``1/2 R^{-1} ga(t)^T`` of the linear feedback ``u = -input_gain(t) P(t) xa``.
        """
        return self._periodic_lq

    @cached_property
    def _periodic_lq(self) -> PeriodicLQ:
        t = ca.SX.sym("t")
        out = self.blocks_fn(t)
        A, Rbar, Q, gain = out[0], out[1], out[2], out[7]
        return PeriodicLQ(ca.Function("A", [t], [A]), ca.Function("Rbar", [t], [Rbar]), ca.Function("Q", [t], [Q]),
                          self.period, ca.Function("input_gain", [t], [gain]))


def linearize(ham: HamiltonianSystem, route: str | None = None) -> LinearizationAlongOrbit:
    """Linearize ``X_H`` along Gamma_0: ``calH(t) = D X_H(t, 0, ..., 0)`` (eq. (8) [lin_hamiltoniansys]).

    Two routes give the same matrices. ``"automatic differentiation"`` differentiates the Hamiltonian vector field
    and substitutes the orbit; ``"orbit formulas"`` takes the blocks ``A, g0, ga, f0tilde`` on the orbit from their
    closed forms (:attr:`~orbitlib.core.system.TransverseSystem.on_orbit_fn`) and assembles ``calH`` by the paper's
    formula (:func:`assemble_calH`, as CasADi expressions). The second needs a model derived through ``z = psi(x)``
    and costs two ``n x n`` solves per evaluation instead of the derivative of the transformed model's symbolic
    solve, which grows far faster.

    Parameters
    ----------
    ham : HamiltonianSystem
        The Hamiltonian system of an orbital problem.
    route : str, optional
        ``"automatic differentiation"``, ``"orbit formulas"``, or None: the orbit formulas for a model derived
        through an embedding (Hale's frame), automatic differentiation for a model stated in transverse coordinates
        (the paper's examples).

    Returns
    -------
    LinearizationAlongOrbit
        ``calH(t)`` and its blocks as CasADi functions of ``t``.

    Raises
    ------
    ValueError
        An unknown ``route``, or the orbit formulas for a model with no embedding.
    """
    problem = ham.problem
    n = problem.n
    system = problem.system
    route = route or ("orbit formulas" if system.model_fns is not None else "automatic differentiation")
    if route not in ("automatic differentiation", "orbit formulas"):
        raise ValueError(f"route must be 'automatic differentiation' or 'orbit formulas', got {route!r}")
    if route == "orbit formulas" and system.model_fns is None:
        raise ValueError("the orbit formulas need a model derived through z = psi(x) (TransverseSystem.from_embedding)")
    formulas = route == "orbit formulas"
    t = ca.SX.sym("t")
    if formulas:
        A, g0, ga, f0tilde = system.on_orbit_fn(t)
    else:
        parts = system.parts_fn(ca.vertcat(t, ca.SX.zeros(n - 1)))  # the blocks from the transverse parts: the
        A, g0, ga, f0tilde = parts[2], parts[3], parts[4], parts[5]  # paper's definitions (not from X_H)
    Rinv = ca.DM(problem.R_inv)
    W00 = -0.5 * ca.mtimes([g0, Rinv, g0.T])
    W0a = -0.5 * ca.mtimes([g0, Rinv, ga.T])
    Wa0 = -0.5 * ca.mtimes([ga, Rinv, g0.T])
    Rbar = 0.5 * ca.mtimes([ga, Rinv, ga.T])
    Q = problem.Q_expr(t)
    gain = 0.5 * ca.mtimes(Rinv, ga.T)  # u = -gain(t) P(t) xa
    blocks = ca.Function("blocks", [t], [A, Rbar, Q, W00, W0a, Wa0, f0tilde, gain],
                         ["t"], ["A", "Rbar", "Q", "W00", "W0a", "Wa0", "f0tilde", "input_gain"])
    if formulas:  # assemble_calH's layout
        k = n - 1
        z1, zk = ca.SX.zeros(1, 1), ca.SX.zeros(k, 1)
        calH = ca.vertcat(ca.horzcat(z1, f0tilde.T, W00, W0a),
                          ca.horzcat(zk, A, Wa0, -Rbar),
                          ca.SX.zeros(1, 2 * n),
                          ca.horzcat(zk, -Q, -f0tilde, -A.T))
    else:
        q = ca.SX.sym("q", 2 * n)
        on_orbit = ca.vertcat(t, ca.SX.zeros(2 * n - 1))
        calH = ca.substitute(ca.jacobian(ham.vector_field_fn(q), q), q, on_orbit)
    return LinearizationAlongOrbit(ham, ca.Function("calH", [t], [calH]), blocks, route)
