"""The Taylor data of the HJE about an orbit, shared by the power-series solutions on smooth orbits
(:mod:`orbitlib.synthesis.series`) and across impacts (:mod:`orbitlib.synthesis.hybrid_series`).

In the transverse coordinates ``x = (x0, xa)`` the HJE (eq. (6) [HJE_newCordinate]) is
``H(x, p) = p0 F0 + pa . Fa - 1/4 (G^T p)^T R^-1 (G^T p) + 1/2 xa^T Q xa = 0`` with ``F``, ``G`` from
eq. (4) [controlSys_transformed]. Both solvers expand ``F`` and ``G`` about ``xa = 0`` at phase samples
(:func:`taylor_matrix`, automatic differentiation), hold them in :class:`PhaseData`, and evaluate the truncated
polynomial ``H(x, dV/dx)`` (:func:`hamiltonian_terms`) order by order; :func:`order_residuals` is the certificate
both report.
"""

from __future__ import annotations

from dataclasses import dataclass
from math import factorial

import casadi as ca
import numpy as np

from .polynomials import MonomialBasis

__all__ = ["taylor_matrix", "PhaseData", "quadratic_poly", "hamiltonian_terms", "gauss_legendre", "order_residuals",
           "ORDER_SCALE_FLOOR"]


#: An order's residual is relative to the size of its terms, but that size is floored at this fraction of the quadratic
#: order's: an order that vanishes exactly (a system without terms of that degree) would otherwise be judged by the
#: ratio of two rounding errors (measured 1.7e-14 over 3.7e-14 for a linear system with its input on the phase).
ORDER_SCALE_FLOOR = 1e-6


def taylor_matrix(E, xa, basis: MonomialBasis, order: int):
    """The Taylor coefficients ``d^alpha E(0) / alpha!`` of the CasADi column ``E(xa)`` about ``xa = 0``, ``|alpha| <=
    order``, as the columns of a matrix over ``basis`` (zero columns above ``order``). Each coefficient is one
    directional derivative of its parent's (automatic differentiation, no finite differences).

    Parameters
    ----------
    E : casadi.SX
        A column expression of ``xa`` (and of other symbols, which stay free).
    xa : casadi.SX
        The ``k`` variables.
    basis : MonomialBasis
        The graded basis in ``k`` variables.
    order : int
        The highest degree.

    Returns
    -------
    casadi.SX
        ``rows(E) x basis.size``, with ``xa = 0`` substituted.
    """
    k = basis.k
    cols = [None] * basis.size
    level = {(): E}
    cols[0] = E
    for deg in range(1, order + 1):
        nxt = {}
        for key, expr in level.items():
            for v in range(key[-1] if key else 0, k):
                nxt[key + (v,)] = ca.jacobian(expr, xa[v])
        for key, expr in nxt.items():
            e = np.bincount(np.array(key), minlength=k)
            idx = int(basis.index_of(e[None])[0])
            cols[idx] = expr / float(np.prod([factorial(v) for v in e]))
        level = nxt
    zero = ca.SX.zeros(E.shape[0], 1)
    M = ca.horzcat(*[c if c is not None else zero for c in cols])
    return ca.substitute(M, xa, ca.DM.zeros(k))


@dataclass(frozen=True)
class PhaseData:
    """The Taylor data of ``F``, ``G`` (eq. (4) [controlSys_transformed]) and ``Q`` at phase samples.

    Attributes
    ----------
    t : numpy.ndarray
        The phases, shape ``(N,)``.
    F : numpy.ndarray
        ``F``'s coefficients over the basis, shape ``(N, n, size)``.
    G : numpy.ndarray
        ``G``'s coefficients, shape ``(N, n, m, size)``.
    Q : numpy.ndarray
        ``Q(x0)``, shape ``(N, k, k)``.
    """

    t: np.ndarray
    F: np.ndarray
    G: np.ndarray
    Q: np.ndarray


def quadratic_poly(basis: MonomialBasis, S: np.ndarray) -> np.ndarray:
    """Coefficients of ``1/2 xa^T S xa`` over the basis.

    Parameters
    ----------
    basis : MonomialBasis
        The graded basis in ``k`` variables.
    S : numpy.ndarray
        Shape ``(..., k, k)`` (symmetrised).

    Returns
    -------
    numpy.ndarray
        Shape ``(..., size)``.
    """
    k = basis.k
    out = np.zeros(S.shape[:-2] + (basis.size,))
    S = 0.5 * (S + np.swapaxes(S, -1, -2))
    for a in range(k):
        for b in range(a, k):
            e = np.zeros(k, dtype=np.int64)
            e[a] += 1
            e[b] += 1
            idx = int(basis.index_of(e[None])[0])
            out[..., idx] = 0.5 * S[..., a, a] if a == b else S[..., a, b]
    return out


def hamiltonian_terms(basis, data: PhaseData, Rinv, p0, pa, upto, scale: bool = False):
    """The truncated polynomial ``H(x, p)`` of eq. (6) [HJE_newCordinate] at the phase samples (and, with ``scale``,
    the size of its terms).

    ``H = p0 F0 + pa . Fa - 1/4 (G^T p)^T R^{-1} (G^T p) + 1/2 xa^T Q xa``. The size is the same polynomial arithmetic
    on the absolute values of all coefficients (an upper bound of the monomial products that have to cancel).

    Parameters
    ----------
    basis : MonomialBasis
        The graded basis.
    data : PhaseData
        ``F``, ``G``, ``Q`` at the samples.
    Rinv : numpy.ndarray
        ``R^-1``.
    p0, pa : numpy.ndarray
        ``dV/dx0`` ``(N, size)`` and ``dV/dxa`` ``(N, k, size)``.
    upto : int
        The truncation degree.
    scale : bool, optional
        Also return the size of the terms.

    Returns
    -------
    tuple
        ``(H, size)``, ``size`` ``None`` unless ``scale``.
    """
    def evaluate(F, G, Q, q0, qa, Ri, sign):
        n, m = G.shape[1], G.shape[2]
        p = np.concatenate([q0[:, None, :], qa], axis=1)  # (N, n, size)
        out = basis.mul(q0, F[:, 0], upto)
        for v in range(n - 1):
            out = out + basis.mul(qa[:, v], F[:, 1 + v], upto)
        Gp = [sum(basis.mul(G[:, i, u], p[:, i], upto) for i in range(n)) for u in range(m)]
        for u in range(m):
            for v in range(m):
                if Ri[u, v] != 0.0:
                    out = out - sign * 0.25 * Ri[u, v] * basis.mul(Gp[u], Gp[v], upto)
        return out + quadratic_poly(basis, Q)

    H = evaluate(data.F, data.G, data.Q, p0, pa, Rinv, 1.0)
    if not scale:
        return H, None
    size = evaluate(np.abs(data.F), np.abs(data.G), np.abs(data.Q), np.abs(p0), np.abs(pa), np.abs(Rinv), -1.0)
    return H, size


def gauss_legendre(points: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights on ``[0, 1]`` (the quadrature of the transported source).

    Parameters
    ----------
    points : int
        The number of nodes.

    Returns
    -------
    tuple of numpy.ndarray
        ``(nodes, weights)``.
    """
    x, w = np.polynomial.legendre.leggauss(points)
    return 0.5 * (x + 1.0), 0.5 * w


def order_residuals(basis: MonomialBasis, data: PhaseData, Rinv, V: np.ndarray, p0: np.ndarray, degree: int) -> tuple:
    """``max |[H(x, dV/dx)]_j| / max(scale_j, ORDER_SCALE_FLOOR scale_2)`` for ``j = 2..d``: the certificate of a
    truncated series ``V`` (coefficients ``(N, size)``, ``p0 = dV/dx0``) at the phases of ``data``.

    Parameters
    ----------
    basis : MonomialBasis
        The graded basis of degree ``>= degree``.
    data : PhaseData
        ``F``, ``G``, ``Q`` at the check phases.
    Rinv : numpy.ndarray
        ``R^-1``.
    V, p0 : numpy.ndarray
        ``V``'s coefficients and their ``x0``-derivatives at the check phases.
    degree : int
        The truncation degree.

    Returns
    -------
    tuple of float
        One relative residual per degree ``2..d`` (``j = 2`` is the Riccati residual of eq. (11) [p1Riccati]).
    """
    pa = np.stack([basis.diff(V, v) for v in range(basis.k)], axis=1)
    H, scale = hamiltonian_terms(basis, data, Rinv, p0, pa, degree, scale=True)
    floor = ORDER_SCALE_FLOOR * np.max(scale[:, basis.slice(2)])
    return tuple(float(np.max(np.abs(H[:, basis.slice(j)])) / max(np.max(scale[:, basis.slice(j)]), floor, 1e-300))
                 for j in range(2, degree + 1))
