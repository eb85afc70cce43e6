"""A ring of diffusively coupled Stuart-Landau oscillators: a family of any size with closed-form references, for
measuring how the analysis scales with ``n``.

``N`` oscillators on a ring, in complex form,

``z_j' = (mu + i w) z_j - (1 + i b) |z_j|^2 z_j + k (z_{j+1} - 2 z_j + z_{j-1}) + u_j``,

in real coordinates ``(x_j, y_j)`` (``n = 2 N``), with complex inputs ``u_j`` (two real inputs each) on the
``actuated`` nodes (``m = 2 len(actuated)``). The uniform oscillation ``z_j = sqrt(mu) e^{i W t}``, ``W = w - b mu``,
is a periodic orbit of period ``T = 2 pi / W``, and a relative equilibrium: in the frame rotating at ``W``,
``zeta = e^{-i W t} z``, it is the equilibrium ``zeta_j = sqrt(mu)`` of an autonomous system whose linearization
``L`` is constant (:func:`ring_reference`). Hence, with no integration along the orbit:

* **the Floquet multipliers** are the eigenvalues of ``expm(L T)`` (the rotation by ``W T = 2 pi`` is the identity);
  the trivial one belongs to the tangent ``J zeta*`` in the kernel of ``L``;
* **the periodic Riccati solution**: a complex input rotated by ``e^{-i W t}`` is another complex input of the same
  size, so with ``R = r I`` the optimal control problem in the rotating frame is time-invariant. Its transverse part
  ``A = Z^T L Z``, ``B = Z^T B_zeta`` (``Z`` orthonormal, orthogonal to the tangent) is constant, and the
  stabilizing ``P`` of the PRE (eq. (11) [p1Riccati]) is the solution of the algebraic Riccati equation of
  ``(A, B, Q, R)``. Hale's frame differs from ``Z`` by a rotation of the transverse space, so with ``Q = q I`` the
  trace of ``P(t)`` is constant and equal to ``trace P_ARE``, and the closed-loop and Hamiltonian multipliers are
  those of the constant matrices.

The synchronous oscillation is stable for real coupling ``k > 0`` (no Benjamin-Feir instability), so every
transverse multiplier lies inside the unit circle.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.linalg as sla

from ..core.system import ControlSystem

__all__ = ["stuart_landau_ring", "RingReference", "ring_reference"]


def _checked(N: int, actuated, mu: float, w: float, b: float, k: float) -> tuple[int, tuple[int, ...]]:
    N = int(N)
    if N < 1:
        raise ValueError(f"the ring needs N >= 1 oscillators, got {N}")
    nodes = tuple(sorted({int(j) for j in (actuated if actuated is not None else range(N))}))
    if not nodes or nodes[0] < 0 or nodes[-1] >= N:
        raise ValueError(f"actuated must be node indices in [0, {N}), got {actuated!r}")
    if not (mu > 0 and k >= 0 and w - b * mu != 0):
        raise ValueError(f"need mu > 0, k >= 0 and W = w - b mu != 0 (a rotating oscillation), got mu={mu!r}, "
                         f"k={k!r}, w={w!r}, b={b!r}")
    return N, nodes


def _field(z, N: int, mu: float, w: float, b: float, k: float, rotation: float = 0.0) -> list:
    """The ring's vector field at ``z`` (real coordinates), in a frame rotating at ``rotation``."""
    out = []
    for j in range(N):
        x, y = z[2 * j], z[2 * j + 1]
        xl, yl = z[2 * ((j - 1) % N)], z[2 * ((j - 1) % N) + 1]
        xr, yr = z[2 * ((j + 1) % N)], z[2 * ((j + 1) % N) + 1]
        r2 = x * x + y * y
        wr = w - rotation
        out.append(mu * x - wr * y - r2 * (x - b * y) + k * (xl - 2 * x + xr))
        out.append(wr * x + mu * y - r2 * (b * x + y) + k * (yl - 2 * y + yr))
    return out


def _input_matrix(N: int, nodes: tuple[int, ...]) -> np.ndarray:
    B = np.zeros((2 * N, 2 * len(nodes)))
    for c, j in enumerate(nodes):
        B[2 * j, 2 * c] = B[2 * j + 1, 2 * c + 1] = 1.0
    return B


def stuart_landau_ring(N: int, actuated=None, *, mu: float = 1.0, w: float = 1.0, b: float = 0.5,
                       k: float = 0.3) -> ControlSystem:
    """The ring of ``N`` Stuart-Landau oscillators with complex inputs on the ``actuated`` nodes (module text).

    Parameters
    ----------
    N : int
        Oscillators (``n = 2 N``).
    actuated : sequence of int, optional
        The nodes with an input (default all).
    mu, w, b : float, optional
        Growth rate, frequency and nonlinear frequency shift (the uniform oscillation has amplitude ``sqrt(mu)`` and
        frequency ``W = w - b mu``).
    k : float, optional
        The diffusive coupling.

    Returns
    -------
    ControlSystem
        ``z' = f(z) + B u`` with ``n = 2 N``, ``m = 2 len(actuated)``.

    Raises
    ------
    ValueError
        ``N < 1``, a node out of range, ``mu <= 0``, ``k < 0`` or ``W = 0``.
    """
    N, nodes = _checked(N, actuated, mu, w, b, k)
    B = _input_matrix(N, nodes)
    return ControlSystem(lambda z: _field(z, N, mu, w, b, k), lambda z: B.tolist(), 2 * N, 2 * len(nodes),
                         f"Stuart-Landau ring (N = {N}, inputs at {list(nodes)})")


@dataclass(frozen=True)
class RingReference:
    """The closed-form references of the ring (module text).

    Attributes
    ----------
    period : float
        ``T = 2 pi / W``.
    z0 : numpy.ndarray
        The uniform oscillation at ``t = 0``, ``x_j = sqrt(mu)``, ``y_j = 0``.
    floquet_multipliers : numpy.ndarray
        The eigenvalues of ``expm(L T)`` (``exp(T lambda)`` of ``L``'s), by decreasing modulus (the trivial 1 among
        them).
    trace_P : float
        ``trace P_ARE`` of the transverse problem ``(Z^T L Z, Z^T B_zeta, q I, r I)``.
    closed_loop_multipliers : numpy.ndarray
        The eigenvalues of ``expm((A - Rbar P_ARE) T)``, ``Rbar = 1/2 B R^-1 B^T`` (the cost's ``u^T R u`` has no
        factor 1/2), by decreasing modulus.
    hamiltonian_multipliers : numpy.ndarray
        The eigenvalues of ``expm(Ham T)``, ``Ham = [[A, -Rbar], [-Q, -A^T]]``, by decreasing modulus.
    L : numpy.ndarray
        The linearization in the rotating frame, ``n x n``.
    """

    period: float
    z0: np.ndarray
    floquet_multipliers: np.ndarray
    trace_P: float
    closed_loop_multipliers: np.ndarray
    hamiltonian_multipliers: np.ndarray
    L: np.ndarray


def _by_modulus(values: np.ndarray) -> np.ndarray:
    return values[np.argsort(-np.abs(values), kind="stable")]


def ring_reference(N: int, actuated=None, *, q: float = 1.0, r: float = 1.0, mu: float = 1.0, w: float = 1.0,
                   b: float = 0.5, k: float = 0.3) -> RingReference:
    """The ring's period, multipliers and Riccati solution from the rotating frame, with no integration along the orbit
    (module text; the cost ``Q = q I`` on ``xa``, ``R = r I``).

    Parameters
    ----------
    N : int
        Oscillators.
    actuated : sequence of int, optional
        The nodes with an input (default all).
    q, r : float, optional
        The weights ``Q = q I`` (``(n - 1) x (n - 1)``) and ``R = r I``.
    mu, w, b, k : float, optional
        The ring's parameters (:func:`stuart_landau_ring`).

    Returns
    -------
    RingReference
        The references.

    Raises
    ------
    ValueError
        Bad parameters, or ``q, r`` not positive.
    """
    N, nodes = _checked(N, actuated, mu, w, b, k)
    if not (q > 0 and r > 0):
        raise ValueError(f"need q > 0 and r > 0, got q={q!r}, r={r!r}")
    W = w - b * mu
    n = 2 * N
    z = ca.SX.sym("z", n)
    zs = np.zeros(n)
    zs[0::2] = np.sqrt(mu)
    L = np.array(ca.Function("L", [z], [ca.jacobian(ca.vertcat(*_field(z, N, mu, w, b, k, rotation=W)), z)])(zs),
                 dtype=float)
    T = 2 * np.pi / abs(W)
    tangent = np.zeros(n)
    tangent[1::2] = np.sqrt(mu)  # J zeta*: the rotation generator applied to the equilibrium
    Z = sla.null_space(tangent[None, :] / np.linalg.norm(tangent))
    A, Bt = Z.T @ L @ Z, Z.T @ _input_matrix(N, nodes)
    Q, R = q * np.eye(n - 1), r * np.eye(Bt.shape[1])
    # the cost 1/2 xa^T Q xa + u^T R u (eq. (5)) is the standard 1/2 (x^T Q x + u^T (2 R) u)
    P = sla.solve_continuous_are(A, Bt, Q, 2.0 * R)
    Rbar = 0.5 * Bt @ np.linalg.solve(R, Bt.T)
    Ham = np.block([[A, -Rbar], [-Q, -A.T]])
    # constant matrices: the multipliers are exp(T lambda) of their eigenvalues (no expm, whose small eigenvalues
    # would be lost to rounding beside the large ones)
    return RingReference(T, zs, _by_modulus(np.exp(T * np.linalg.eigvals(L))), float(np.trace(P)),
                         _by_modulus(np.exp(T * np.linalg.eigvals(A - Rbar @ P))),
                         _by_modulus(np.exp(T * np.linalg.eigvals(Ham))), L)
