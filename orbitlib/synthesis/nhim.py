"""The normally hyperbolic splitting along M(eps) (Theorems 1–2) and the structure Lemmas 5–7 rely on.

Along a circle ``Gamma(e)`` of :mod:`orbitlib.synthesis.continuation`, ``R^{2n} = T (+) N^s (+) N^u`` is invariant under the
monodromy ``DPhi_H(tau(e))``: ``T`` for the double multiplier 1 (tangent to M(eps)), ``N^s``/``N^u`` for the
``n - 1`` multipliers inside/outside the unit circle. :func:`nhim_splitting` computes orthonormal bases of the
three subspaces at every phase: by ordered Schur forms at phase 0 and then by transporting them around the circle
with the segment transition matrices (Step 2 of the proof), the unstable and center ones forward and the stable
one backward, the directions in which each is attracting. The growth estimates (ineq. nhim_estimates) are
measured on the restrictions of the monodromy to the invariant subspaces, where they are computed stably.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.linalg as sla

from .continuation import InvariantCircle
from ..core.hamiltonian import HamiltonianSystem
from ..core.integrate import _checked, _options

__all__ = ["NHIMSplitting", "nhim_splitting", "circle_transition_matrices"]


def _orth(M: np.ndarray) -> np.ndarray:
    """Orthonormal basis of range(M) that varies continuously with M (QR with a positive diagonal of R)."""
    q, r = np.linalg.qr(M)
    sign = np.sign(np.diag(r))
    sign[sign == 0] = 1.0
    return q * sign


def _invariant_subspace(M: np.ndarray, select) -> np.ndarray:
    _, Z, sdim = sla.schur(M, output="real", sort=select)
    return Z[:, :sdim]


def circle_transition_matrices(ham: HamiltonianSystem, circle: InvariantCircle, segments: int,
                               rtol: float = 1e-11) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points ``q(t_j)`` on ``Gamma(e)`` and the segment matrices ``DPhi_H`` over ``[t_j, t_{j+1}]``, ``t_j = j tau / N``.

    Parameters
    ----------
    ham : HamiltonianSystem
        The Hamiltonian system of the problem.
    circle : InvariantCircle
        The circle.
    segments : int
        Number ``N`` of segments of the return time.
    rtol : float, optional
        CVODES relative tolerance.

    Returns
    -------
    tuple of numpy.ndarray
        ``(times, points, matrices)`` of shapes ``(N + 1,)``, ``(N + 1, 2n)`` and ``(N, 2n, 2n)``.

    Raises
    ------
    IntegrationError
        The variational equation could not be integrated.
    """
    n2 = 2 * ham.n
    q = ca.SX.sym("q", n2)
    Y = ca.SX.sym("Y", n2, n2)
    f = ham.vector_field_fn(q)
    rhs = ca.vertcat(f, ca.vec(ca.mtimes(ca.jacobian(f, q), Y)))
    h = circle.tau / segments
    integ = ca.integrator("circle_var", "cvodes", {"x": ca.vertcat(q, ca.vec(Y)), "ode": rhs}, 0.0, h,
                          _options(rtol, rtol * 1e-2))
    pts = np.empty((segments + 1, n2))
    mats = np.empty((segments, n2, n2))
    pts[0] = circle.q0
    for j in range(segments):
        out = _checked(integ(x0=np.r_[pts[j], np.eye(n2).reshape(-1, order="F")])["xf"], "variational equation")
        out = out.reshape(-1)
        pts[j + 1] = out[:n2]
        mats[j] = out[n2:].reshape(n2, n2, order="F")
    return np.arange(segments + 1) * h, pts, mats


@dataclass(frozen=True)
class NHIMSplitting:
    """Bases of ``T``, ``N^s``, ``N^u`` at the phases of one circle, and the measured estimates of Theorem 1.

    Attributes
    ----------
    e, tau : float
        The circle's energy and return time.
    times, points : numpy.ndarray
        ``t_j`` and ``q(t_j)`` on the circle (``N + 1`` of them, the last one back at ``x0 = T``).
    T_c, T_s, T_u : numpy.ndarray
        Orthonormal bases, shape ``(N + 1, 2n, k)`` (``k = 2, n - 1, n - 1``).
    multipliers_center, multipliers_stable, multipliers_unstable : numpy.ndarray
        Eigenvalues of the monodromy's restrictions.
    a, C_s, C_u, C_c : float
        ``a < 1`` and the constants of ineq. (nhim_estimates): ``|DPhi^k u| <= C a^k |u|`` on ``N^s`` (``C_s``),
        ``|DPhi^{-k} u| <= C a^k |u|`` on ``N^u`` (``C_u``), ``|DPhi^k u| <= C (1 + |k|) |u|`` on ``T`` (``C_c``).
    growth : dict
        ``{"k": k, "stable": |DPhi^k|_{N^s}|, "unstable": |DPhi^{-k}|_{N^u}|, "center": |DPhi^k|_T|}`` arrays.
    continuity : float
        Largest principal angle between the bases at neighbouring phases, divided by the phase step.
    closure : float
        Largest principal angle between the bases at ``t = 0`` and ``t = tau`` (transported once around).
    monodromy_at_zero, segment_matrices : numpy.ndarray
        ``DPhi_H(tau)`` from ``q(0)`` and the ``N`` segment transition matrices it is the product of.
    """

    e: float
    tau: float
    times: np.ndarray = field(repr=False)
    points: np.ndarray = field(repr=False)
    T_c: np.ndarray = field(repr=False)
    T_s: np.ndarray = field(repr=False)
    T_u: np.ndarray = field(repr=False)
    multipliers_center: np.ndarray
    multipliers_stable: np.ndarray
    multipliers_unstable: np.ndarray
    a: float
    C_s: float
    C_u: float
    C_c: float
    growth: dict = field(repr=False)
    continuity: float
    closure: float
    monodromy_at_zero: np.ndarray = field(repr=False, default=None)
    segment_matrices: np.ndarray = field(repr=False, default=None)

    @property
    def n(self) -> int:
        """``n``."""
        return self.points.shape[1] // 2

    def p0_component_of_stable(self) -> float:
        """Lemma 5: the ``p0`` component of ``N^s`` (zero on Gamma_0), max over phases.

        Returns
        -------
        float
            ``max |p0 row of the N^s basis|``.
        """
        return float(np.max(np.abs(self.T_s[:, self.n, :])))

    def projectability(self) -> np.ndarray:
        """Lemma 7: smallest singular value of the ``xa`` block of the ``N^s`` basis at every phase.

        It is nonzero iff ``N^s`` projects isomorphically to the ``xa``-space.

        Returns
        -------
        numpy.ndarray
            One singular value per phase, shape ``(N + 1,)``.
        """
        n = self.n
        return np.array([np.linalg.svd(B[1:n, :], compute_uv=False).min() for B in self.T_s])


def nhim_splitting(ham: HamiltonianSystem, circle: InvariantCircle, *, segments: int = 64, powers: int = 8,
                   rtol: float = 1e-11, delta: float = 1e-3) -> NHIMSplitting:
    """The splitting ``T (+) N^s (+) N^u`` of Theorem 1 along ``circle`` and its growth estimates.

    Parameters
    ----------
    ham : HamiltonianSystem
        The Hamiltonian system of the problem.
    circle : InvariantCircle
        A member ``Gamma(e)`` of the family (Proposition 2).
    segments : int, optional
        Number ``N`` of phases (segments) along the circle.
    powers : int, optional
        Highest power ``k`` of the monodromy in the growth estimates.
    rtol : float, optional
        CVODES relative tolerance of the variational equation.
    delta : float, optional
        Margin around the unit circle that separates stable, centre and unstable multipliers.

    Returns
    -------
    NHIMSplitting
        The bases and the measured constants of ineq. (nhim_estimates).

    Raises
    ------
    IntegrationError
        The variational equation could not be integrated.
    """
    times, pts, mats = circle_transition_matrices(ham, circle, segments, rtol)
    M = np.eye(mats.shape[1])
    for P in mats:
        M = P @ M
    c_sel = lambda re, im: abs(complex(re, im) - 1.0) < 10 * delta  # noqa: E731
    Bc = _invariant_subspace(M, c_sel)
    Bs = _invariant_subspace(M, lambda re, im: abs(complex(re, im)) < 1 - delta)
    Bu = _invariant_subspace(M, lambda re, im: abs(complex(re, im)) > 1 + delta)
    N = segments
    Tc, Ts, Tu = (np.empty((N + 1, *B.shape)) for B in (Bc, Bs, Bu))
    Tc[0], Tu[0] = Bc, Bu
    for j in range(N):  # center and unstable: forward
        Tc[j + 1] = _orth(mats[j] @ Tc[j])
        Tu[j + 1] = _orth(mats[j] @ Tu[j])
    Ts[N] = Bs
    for j in range(N - 1, -1, -1):  # stable: backward
        Ts[j] = _orth(np.linalg.solve(mats[j], Ts[j + 1]))
    h = circle.tau / N
    angle = lambda A, B: float(np.max(sla.subspace_angles(A, B))) if A.shape[1] else 0.0  # noqa: E731
    cont = max(max(angle(T[j], T[j + 1]) for j in range(N)) for T in (Tc, Ts, Tu)) / h
    closure = max(angle(Tc[0], Tc[N]), angle(Tu[0], Tu[N]), angle(Ts[0], Ts[N]))
    # restrictions of the monodromy to the invariant subspaces (orthonormal bases: L = B^T M B)
    Ls, Lu, Lc = Bs.T @ M @ Bs, Bu.T @ M @ Bu, Bc.T @ M @ Bc
    lam_s, lam_u, lam_c = (np.linalg.eigvals(L) if L.size else np.array([]) for L in (Ls, Lu, Lc))
    a = float(max(np.max(np.abs(lam_s)) if lam_s.size else 0.0, np.max(1 / np.abs(lam_u)) if lam_u.size else 0.0))
    ks = np.arange(powers + 1)
    norm = lambda L, k: float(np.linalg.norm(np.linalg.matrix_power(L, k), 2)) if L.size else 0.0  # noqa: E731
    gs = np.array([norm(Ls, k) for k in ks])
    gu = np.array([norm(np.linalg.inv(Lu), k) if Lu.size else 0.0 for k in ks])
    gc = np.array([max(norm(Lc, k), norm(np.linalg.inv(Lc), k)) for k in ks])
    a_safe = max(a, 1e-300)
    C_s = float(np.max(gs / a_safe**ks)) if lam_s.size else 0.0
    C_u = float(np.max(gu / a_safe**ks)) if lam_u.size else 0.0
    C_c = float(np.max(gc / (1 + ks)))
    return NHIMSplitting(circle.e, circle.tau, times, pts, Tc, Ts, Tu, lam_c, lam_s, lam_u, a, C_s, C_u, C_c,
                         {"k": ks, "stable": gs, "unstable": gu, "center": gc}, cont, closure, M, mats)
