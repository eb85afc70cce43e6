"""The normally hyperbolic splitting along M(eps) (Theorems 1–2) and the structure Lemmas 5–7 rely on.

Along a circle ``Gamma(e)`` of :mod:`orbitlib.synthesis.continuation`, ``R^{2n} = T (+) N^s (+) N^u`` is invariant under the
monodromy ``DPhi_H(tau(e))``: ``T`` for the double multiplier 1 (tangent to M(eps)), ``N^s``/``N^u`` for the
``n - 1`` multipliers inside/outside the unit circle. :func:`nhim_splitting` computes orthonormal bases of the
three subspaces at every phase: by ordered Schur forms at phase 0, refined by transporting them around the circle
with the segment transition matrices (Step 2 of the proof) until they close, the unstable one forward and the
stable one backward, the directions in which each is attracting; the centre ``T`` is the symplectic complement of
``N^s (+) N^u``. The growth estimates (ineq. (18) [nhim_estimates]) are measured on the restrictions of the monodromy to
the invariant subspaces, formed as products of the restricted segment maps, where they are computed stably.
:func:`stable_floquet_frame` gives ``N^s`` a periodic Floquet frame, the start of the lamination.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.linalg as sla

from .continuation import InvariantCircle
from ..core.hamiltonian import HamiltonianSystem
from ..core.integrate import checked, cvodes_integrator
from ..core.periodic_qr import ordered_product, product_eigenvalues
from ..errors import LaminationError, UnitCircleMultiplierError

__all__ = ["NHIMSplitting", "nhim_splitting", "splitting_from_segments", "circle_transition_matrices",
           "restricted_factors", "StableFloquetFrame", "stable_floquet_frame"]


def _orth(M: np.ndarray) -> np.ndarray:
    """Orthonormal basis of range(M) that varies continuously with M (QR with a positive diagonal of R)."""
    q, r = np.linalg.qr(M)
    sign = np.sign(np.diag(r))
    sign[sign == 0] = 1.0
    return q * sign


def _invariant_subspace(M: np.ndarray, select) -> np.ndarray:
    _, Z, sdim = sla.schur(M, output="real", sort=select)
    return Z[:, :sdim]


def _subspace_angle(A: np.ndarray, B: np.ndarray) -> float:
    return float(np.max(sla.subspace_angles(A, B))) if A.shape[1] else 0.0


def _transport(mats: np.ndarray, B: np.ndarray, *, backward: bool) -> np.ndarray:
    """One sweep of orthogonal iteration: the bases ``(N + 1, d, k)`` of ``span B`` transported through the factors,
    forward from phase 0 or backward from phase ``N`` (QR with a positive diagonal at every step)."""
    N = len(mats)
    T = np.empty((N + 1, *B.shape))
    if backward:
        T[N] = B
        for j in range(N - 1, -1, -1):
            T[j] = _orth(np.linalg.solve(mats[j], T[j + 1]))
    else:
        T[0] = B
        for j in range(N):
            T[j + 1] = _orth(mats[j] @ T[j])
    return T


def _periodic_subspace(mats: np.ndarray, B: np.ndarray, *, backward: bool, tol: float = 1e-14,
                       max_sweeps: int = 20) -> np.ndarray:
    """Orthonormal bases at the ``N + 1`` phases of the invariant subspace spanned by ``B`` at phase 0.

    Periodic orthogonal iteration: transported once around (forward for ``N^u``, backward for ``N^s``: the direction
    in which the subspace attracts the others) and restarted from where it ended, until it closes to ``tol`` (or
    stops improving, at rounding level). The start ``B`` (an ordered Schur basis of the formed monodromy) carries
    errors of ``eps |M| / gap``; each sweep divides them by the spectral gap, so a few sweeps reach the accuracy of
    the segment matrices.
    """
    N = len(mats)
    previous = np.inf
    for _ in range(max_sweeps):
        T = _transport(mats, B, backward=backward)
        B = T[0] if backward else T[N]
        change = _subspace_angle(T[0], T[N])
        if change <= tol or change > 0.5 * previous:
            break
        previous = change
    return T


def _center_bases(mats: np.ndarray, Ts: np.ndarray, Tu: np.ndarray) -> np.ndarray:
    """Orthonormal bases of ``T`` (multiplier 1) at the ``N + 1`` phases: the symplectic complement of ``N^s (+) N^u``.

    Eigenvectors of a symplectic map with ``lambda mu != 1`` are ``omega``-orthogonal, so ``T = (N^s (+) N^u)^omega``
    exactly. Neither direction of transport attracts ``T`` (forward ``N^u`` would swamp it, backward ``N^s``), so it
    is transported forward for continuity and projected back onto that complement at every phase.
    """
    N, n2 = len(mats), mats.shape[1]
    J = np.block([[np.zeros((n2 // 2, n2 // 2)), np.eye(n2 // 2)], [-np.eye(n2 // 2), np.zeros((n2 // 2, n2 // 2))]])

    def complement(j):
        W = np.hstack([Ts[j], Tu[j]])
        _, _, vt = np.linalg.svd(W.T @ J)
        return vt[W.shape[1]:].T  # null space of W^T J, orthonormal

    Tc = np.empty((N + 1, n2, n2 - Ts.shape[2] - Tu.shape[2]))
    C = complement(0)
    Tc[0] = C
    for j in range(N):
        C = complement(j + 1)
        Tc[j + 1] = _orth(C @ (C.T @ (mats[j] @ Tc[j])))
    return Tc


def restricted_factors(mats: np.ndarray, T: np.ndarray) -> np.ndarray:
    """The segment maps restricted to an invariant subspace: ``A_j = T_{j+1}^T DPhi_j T_j``, the last into ``T_0``.

    Their product ``A_{N-1} ... A_0`` is the monodromy restricted to the subspace at phase 0, in the coordinates of
    the basis ``T_0`` (the last factor maps into ``T_0``'s coordinates, not ``T_N``'s, which span the same subspace
    in another basis).

    Parameters
    ----------
    mats : numpy.ndarray
        ``(N, 2n, 2n)`` segment transition matrices.
    T : numpy.ndarray
        ``(N + 1, 2n, k)`` (or ``(N, 2n, k)``: ``T_N`` is not used) orthonormal bases of an invariant subspace at the
        phases ``t_0, ..., t_N``.

    Returns
    -------
    numpy.ndarray
        ``(N, k, k)``.
    """
    N = len(mats)
    nxt = [T[j + 1] for j in range(N - 1)] + [T[0]]
    return np.stack([nxt[j].T @ mats[j] @ T[j] for j in range(N)])


def _eigvals(L: np.ndarray) -> np.ndarray:
    return np.linalg.eigvals(L) if L.size else np.array([])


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
    integ = cvodes_integrator("circle_var", {"x": ca.vertcat(q, ca.vec(Y)), "ode": rhs}, 0.0, h, rtol=rtol)
    pts = np.empty((segments + 1, n2))
    mats = np.empty((segments, n2, n2))
    pts[0] = circle.q0
    for j in range(segments):
        out = checked(integ(x0=np.r_[pts[j], np.eye(n2).reshape(-1, order="F")])["xf"], "variational equation")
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
        ``a < 1`` and the constants of ineq. (18) [nhim_estimates]: ``|DPhi^k u| <= C a^k |u|`` on ``N^s`` (``C_s``),
        ``|DPhi^{-k} u| <= C a^k |u|`` on ``N^u`` (``C_u``), ``|DPhi^k u| <= C (1 + |k|) |u|`` on ``T`` (``C_c``).
    growth : dict
        ``{"k": k, "stable": |DPhi^k|_{N^s}|, "unstable": |DPhi^{-k}|_{N^u}|, "center": max |DPhi^{+-k}|_T|}`` arrays,
        and the same as ``log10`` (``"log10_stable"``, ``"log10_unstable"``, ``"log10_center_forward"``,
        ``"log10_center_backward"``: no underflow at fast rates).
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

    def rho_products(self, rho: float) -> tuple[np.ndarray, np.ndarray]:
        """The products of the NHIM definition (``dfn:NHIM_appdx``, ineq. (II.2) [nhim_contraction_appdx]) for one
        ``rho``, as
        ``log10`` over ``k``.

        ``|DF^k|_{N^s}| |(DF^k|_T)^{-1}|^rho`` and ``|(DF^k|_{N^u})^{-1}| |DF^k|_T|^rho``, with ``F`` the time-``tau``
        map (the definition asks for one map ``F``; the flow's return map at phase 0 is it). An ``r``-NHIM needs both
        below ``C a^k`` (some ``a < 1``) for every ``0 <= rho <= r``.

        Parameters
        ----------
        rho : float
            The exponent ``rho >= 0``.

        Returns
        -------
        tuple of numpy.ndarray
            ``(stable, unstable)`` ``log10`` products for ``k = 0..powers``.
        """
        g = self.growth
        return (g["log10_stable"] + rho * g["log10_center_backward"],
                g["log10_unstable"] + rho * g["log10_center_forward"])

    def stable_unstable_angle(self) -> float:
        """The smallest principal angle between ``N^s`` and ``N^u`` over the phases (rad): it falls to 0 where the
        splitting degenerates (a Krein collision of the normal multipliers).

        Returns
        -------
        float
            ``min_j`` of the smallest principal angle between ``N^s`` and ``N^u`` at phase ``t_j``.
        """
        cos = [np.linalg.svd(S.T @ U, compute_uv=False).max() for S, U in zip(self.T_s, self.T_u)]
        return float(np.arccos(min(1.0, max(cos))))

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


def nhim_splitting(ham: HamiltonianSystem, circle: InvariantCircle, *, segments: int = 64, powers: int = 200,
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
        Highest power ``k`` of the monodromy in the growth estimates: long enough to see the transient of a
        non-normal restriction (the satellite at its largest ``e``, ``a = 0.962``: ``|DPhi^k|_{N^s}|`` grows to about
        1.5 at ``k = 9``, and the ratio ``|DPhi^k|_{N^s}| / a^k`` that defines ``C_s`` keeps growing to ``k ~ 130``;
        a window ``k <= 8`` gave ``C_s = 2.02`` where 2.21 is right).
    rtol : float, optional
        CVODES relative tolerance of the variational equation.
    delta : float, optional
        Margin around the unit circle that separates stable, centre and unstable multipliers.

    Returns
    -------
    NHIMSplitting
        The bases and the measured constants of ineq. (18) [nhim_estimates].

    Raises
    ------
    IntegrationError
        The variational equation could not be integrated.
    UnitCircleMultiplierError
        The circle's normal multipliers are not ``n - 1`` inside and ``n - 1`` outside the unit circle (beyond
        ``delta``): a normally elliptic circle has no such splitting.
    """
    times, pts, mats = circle_transition_matrices(ham, circle, segments, rtol)
    return splitting_from_segments(circle, times, pts, mats, powers=powers, delta=delta)


def splitting_from_segments(circle: InvariantCircle, times: np.ndarray, pts: np.ndarray, mats: np.ndarray, *,
                            powers: int = 200, delta: float = 1e-3) -> NHIMSplitting:
    """The splitting of :func:`nhim_splitting` from given segment matrices (``circle_transition_matrices``).

    Parameters
    ----------
    circle : InvariantCircle
        The circle the matrices were computed along.
    times, pts, mats : numpy.ndarray
        ``t_j``, ``q(t_j)`` and the segment matrices, as returned by :func:`circle_transition_matrices`.
    powers : int, optional
        Highest power ``k`` of the monodromy in the growth estimates: long enough to see the transient of a
        non-normal restriction (the satellite at its largest ``e``, ``a = 0.962``: ``|DPhi^k|_{N^s}|`` grows to about
        1.5 at ``k = 9``, and the ratio ``|DPhi^k|_{N^s}| / a^k`` that defines ``C_s`` keeps growing to ``k ~ 130``;
        a window ``k <= 8`` gave ``C_s = 2.02`` where 2.21 is right).
    delta : float, optional
        Margin around the unit circle that separates stable, centre and unstable multipliers.

    Returns
    -------
    NHIMSplitting
        The bases and the measured constants of ineq. (18) [nhim_estimates].

    Raises
    ------
    UnitCircleMultiplierError
        No hyperbolic splitting (see :func:`nhim_splitting`).
    """
    segments = len(mats)
    M = ordered_product(mats)
    Bs = _invariant_subspace(M, lambda re, im: abs(complex(re, im)) < 1 - delta)
    Bu = _invariant_subspace(M, lambda re, im: abs(complex(re, im)) > 1 + delta)
    k = M.shape[0] // 2 - 1
    if Bs.shape[1] != k or Bu.shape[1] != k:
        lam = np.linalg.eigvals(M)
        raise UnitCircleMultiplierError(
            f"the circle Gamma({circle.e:.6g}) has {Bs.shape[1]} stable and {Bu.shape[1]} unstable normal multipliers "
            f"(|mu| beyond 1 -+ {delta:g}), not {k} each: no splitting T + N^s + N^u (Theorem 1 needs the normal "
            f"multipliers off the unit circle; here |mu| = {np.array2string(np.sort(np.abs(lam)), precision=6)}). The "
            "circle is normally elliptic or too close to it: take a circle of smaller |e|", lam)
    Ts = _periodic_subspace(mats, Bs, backward=True)  # N^s attracts backward in time, N^u forward
    Tu = _periodic_subspace(mats, Bu, backward=False)
    Tc = _center_bases(mats, Ts, Tu)
    N = segments
    h = circle.tau / N
    cont = max(max(_subspace_angle(T[j], T[j + 1]) for j in range(N)) for T in (Tc, Ts, Tu)) / h
    closure = max(_subspace_angle(T[0], T[N]) for T in (Tc, Tu, Ts))
    # restrictions of the monodromy at phase 0 to the invariant subspaces, as products of the restricted segment
    # maps (each of moderate norm): the formed M has absolute errors eps |M|, which would swamp a fast stable rate
    Ls, Lu, Lc = (ordered_product(restricted_factors(mats, T)) for T in (Ts, Tu, Tc))
    lam_s, lam_u, lam_c = (_eigvals(L) for L in (Ls, Lu, Lc))
    a = float(max(np.max(np.abs(lam_s)), np.max(1 / np.abs(lam_u))))  # both blocks have n - 1 >= 1 dimensions
    ks = np.arange(powers + 1)
    ls, lu = _log10_power_norms(Ls, powers), _log10_power_norms(np.linalg.inv(Lu), powers)
    lc_fwd, lc_inv = _log10_power_norms(Lc, powers), _log10_power_norms(np.linalg.inv(Lc), powers)
    lc = np.maximum(lc_fwd, lc_inv)
    log_a = np.log10(max(a, 1e-300))
    C_s = float(10 ** np.max(ls - ks * log_a))
    C_u = float(10 ** np.max(lu - ks * log_a))
    C_c = float(10 ** np.max(lc - np.log10(1 + ks)))
    gs, gu, gc = (10.0 ** v for v in (ls, lu, lc))
    growth = {"k": ks, "stable": gs, "unstable": gu, "center": gc, "log10_stable": ls, "log10_unstable": lu,
              "log10_center_forward": lc_fwd, "log10_center_backward": lc_inv}
    return NHIMSplitting(circle.e, circle.tau, times, pts, Tc, Ts, Tu, lam_c, lam_s, lam_u, a, C_s, C_u, C_c,
                         growth, cont, closure, M, mats)


def _log10_power_norms(L: np.ndarray, powers: int) -> np.ndarray:
    """``log10 |L^k|`` (spectral norm) for ``k = 0..powers``, by normalised repeated products (no underflow or
    overflow however fast the rate)."""
    out = np.zeros(powers + 1)
    P, scale = np.eye(L.shape[0]), 0.0
    for k in range(1, powers + 1):
        P = L @ P
        c = float(np.linalg.norm(P, 2))
        P, scale = P / c, scale + np.log10(c)
        out[k] = scale
    return out


@dataclass(frozen=True)
class StableFloquetFrame:
    """A periodic Floquet frame of ``N^s`` along Gamma_0: ``F(theta_{j+1}) = DPhi_j F(theta_j) exp(-Lambda h)``.

    Attributes
    ----------
    F : numpy.ndarray
        ``(N, 2n, k)``: the frame at the phases ``theta_j = j h``, ``h = T / N`` (``F(T) = F(0)``).
    mu : numpy.ndarray
        The decay rates ``mu_i > 0``, slowest first (equal for the two columns of a complex pair).
    Lam : numpy.ndarray
        ``(k, k)`` real normal form (block diagonal: ``-mu_i`` for a real multiplier, ``(log rho I + alpha J2) / T``
        for a complex pair ``rho exp(+-i alpha)``), so that ``M F(0) = F(0) exp(Lambda T)``.
    equation_error : float
        ``max_j |DPhi_j F_j exp(-Lambda h) - F_{j+1}| / max |F|`` over all ``N`` segments, the last one closing the
        period (``F_N = F_0``): the discrete frame equation and its periodicity.
    """

    F: np.ndarray = field(repr=False)
    mu: np.ndarray
    Lam: np.ndarray = field(repr=False)
    equation_error: float


def _spectral_blocks(factors: np.ndarray, min_log_gap: float = 0.05) -> list[tuple[int, int, float]]:
    """The real normal form's blocks of the cyclic product, slowest first: ``(start, size, log modulus)``.

    Neighbouring blocks must differ in modulus by ``exp(min_log_gap)`` at least: their directions are separated by
    orthogonal iteration, whose error falls by that ratio per sweep.
    """
    spec = product_eigenvalues(factors)
    blocks, i, k = [], 0, len(spec.log_modulus)
    while i < k:
        ang = spec.angle[i]
        size = 2 if (i + 1 < k and 1e-12 < abs(ang) < np.pi - 1e-12) else 1
        if size == 1 and abs(ang) > np.pi / 2:
            raise LaminationError(f"the stable multipliers {spec.values} include a negative one: its fibre turns "
                                  "over once per period and the lamination is periodic only over two periods "
                                  "(not supported)")
        blocks.append((i, size, float(spec.log_modulus[i])))
        i += size
    logs = [b[2] for b in blocks]
    for a, b in zip(logs, logs[1:]):
        if a - b < min_log_gap:
            raise LaminationError(f"the stable multipliers {spec.values} have (nearly) equal moduli in different "
                                  f"blocks (ratio {np.exp(b - a):.3f} > {np.exp(-min_log_gap):.3f}): their Floquet "
                                  "directions cannot be separated reliably")
    return blocks


def _dominant_subspaces(factors: np.ndarray, dim: int, *, backward: bool, ratio: float) -> np.ndarray:
    """Bases ``(N, k, dim)`` of the ``dim``-dimensional subspace that dominates transport forward (or backward).

    Periodic orthogonal iteration on the ``k x k`` factors, sweeps enough for the errors, divided by ``ratio`` (the
    modulus ratio across the subspace's edge, ``< 1``) per sweep, to fall from 1 to below rounding.
    """
    N, k = factors.shape[0], factors.shape[1]
    sweeps = 2 + int(np.ceil(np.log(1e-17) / np.log(ratio))) if ratio > 0 else 2
    # start from the ordered Schur basis of the formed product (a start inside a complementary invariant subspace,
    # e.g. a coordinate axis of a diagonal product, would stay there until rounding errors push it out)
    P = ordered_product(factors)
    eigenvalues = np.linalg.eigvals(P)
    moduli = np.sort(np.abs(eigenvalues))
    if backward:  # the dim smallest moduli dominate backward
        edge = np.sqrt(moduli[dim - 1] * moduli[dim]) if dim < k else np.inf
        Q = _invariant_subspace(P, lambda re, im: abs(complex(re, im)) < edge)
    else:
        edge = np.sqrt(moduli[k - dim] * moduli[k - dim - 1]) if dim < k else -np.inf
        Q = _invariant_subspace(P, lambda re, im: abs(complex(re, im)) > edge)
    if Q.shape[1] != dim:
        raise LaminationError(f"the stable multipliers {eigenvalues} could not be separated into invariant subspaces")
    for _ in range(sweeps):
        out = _transport(factors, Q, backward=backward)
        Q = out[0] if backward else out[N]
    return out[:N]


def _block_bases(factors: np.ndarray, start: int, size: int, ratios: tuple[float, float]) -> np.ndarray:
    """Bases ``(N, k, size)`` of one block's invariant subspace: the forward-dominant subspace of the blocks up to it
    intersected with the backward-dominant one of the blocks from it on."""
    N, k = factors.shape[0], factors.shape[1]
    end = start + size
    fwd = _dominant_subspaces(factors, end, backward=False, ratio=ratios[1]) if end < k else None
    bwd = _dominant_subspaces(factors, k - start, backward=True, ratio=ratios[0]) if start > 0 else None
    if bwd is None:
        return fwd if fwd is not None else np.broadcast_to(np.eye(k), (N, k, k)).copy()
    if fwd is None:
        return bwd
    S = np.empty((N, k, size))
    for j in range(N):
        u, _, _ = np.linalg.svd(fwd[j].T @ bwd[j])
        S[j] = fwd[j] @ u[:, :size]  # the principal vectors at angle 0: the intersection
    return S


def stable_floquet_frame(sp: NHIMSplitting) -> StableFloquetFrame:
    """A periodic Floquet frame of ``N^s`` along Gamma_0 in real normal form, each column accurate to rounding.

    ``F(theta) = DPhi(theta, 0) F(0) exp(-Lambda theta)`` with ``M F(0) = F(0) exp(Lambda T)``, so ``F`` is
    ``T``-periodic and satisfies ``F' = calH(theta) F - F Lambda``: in the coordinates ``w`` of ``F`` the linearized
    flow on ``N^s`` is ``w' = Lambda w`` (Floquet's theorem restricted to the invariant subspace).

    Computed without the formed monodromy (whose absolute errors ``eps |M|`` would swamp a fast stable rate, and
    whose backward transport lets the fastest direction swamp the slower ones): in the coordinates of the bases
    ``T_s`` the segment maps are well conditioned (:func:`restricted_factors`); each real block's direction is the
    intersection of a forward- and a backward-dominant subspace, both computed by periodic orthogonal iteration, so
    every direction is accurate to rounding at every phase. Along each direction the scale is carried by the
    restricted map itself, and the rates come from the sums of its logarithms, so the frame closes after one
    period to rounding.

    Parameters
    ----------
    sp : NHIMSplitting
        The splitting along Gamma_0 (:func:`nhim_splitting` of ``invariant_circle(ham, 0.0)``).

    Returns
    -------
    StableFloquetFrame
        ``F`` at the ``N`` phases, the rates ``mu`` and ``Lambda``, and the frame equation's residual.

    Raises
    ------
    LaminationError
        A negative stable multiplier (the fibre turns over once per period), a repeated multiplier whose
        directions cannot be separated, or a frame whose equation residual exceeds ``1e-8``.

    References
    ----------
    Beck & Sakamoto, proof of Proposition 3 (prop:lamination): the stable fibres of ``N^s`` seed ``L``.
    """
    mats, Ts, T = sp.segment_matrices, sp.T_s, sp.tau
    N, k = len(mats), Ts.shape[2]
    h = T / N
    A = restricted_factors(mats, Ts)
    blocks = _spectral_blocks(A)
    logs = [b[2] for b in blocks]
    columns, Lam_blocks, rates = [], [], []
    for i, (start, size, log_mod) in enumerate(blocks):
        ratios = (np.exp(log_mod - logs[i - 1]) if i > 0 else 0.0,
                  np.exp(logs[i + 1] - log_mod) if i + 1 < len(blocks) else 0.0)
        S = _block_bases(A, start, size, ratios)
        C = restricted_factors(A, S)  # the block's maps, the last into S_0
        if size == 1:
            c = C[:, 0, 0].copy()
            v0 = Ts[0] @ S[0, :, 0]
            if v0[np.argmax(np.abs(v0))] < 0:  # a reproducible orientation: the largest entry at phase 0 positive
                S[0] *= -1
                c[0] *= -1
                c[-1] *= -1
            for j in range(N - 1):  # orient the directions so that the map keeps each one's sign
                if c[j] < 0:
                    S[j + 1] *= -1
                    c[j] *= -1
                    c[j + 1] *= -1
            if c[-1] <= 0:
                raise LaminationError(f"the stable multiplier {np.prod(c):.6g} is negative: its fibre turns over "
                                      "once per period and the lamination is periodic only over two periods (not "
                                      "supported)")
            logc = np.log(c)
            log_lam = float(np.sum(logc))
            W = np.exp(np.concatenate([[0.0], np.cumsum(logc)[:-1]]) - log_lam * np.arange(N) / N)[:, None, None]
            Lam_blocks.append(np.array([[log_lam / T]]))
            rates.append(-log_lam / T)
        else:
            P = ordered_product(C)
            lam, vec = np.linalg.eig(P)
            up = int(np.argmax(lam.imag))
            rho, alpha = abs(lam[up]), float(np.angle(lam[up]))
            block = (np.log(rho) * np.eye(2) + alpha * np.array([[0.0, 1.0], [-1.0, 0.0]])) / T
            W = np.empty((N, 2, 2))
            W[0] = np.column_stack([vec[:, up].real, vec[:, up].imag])
            W[0] /= np.max(np.linalg.norm(W[0], axis=0))  # one scale: it commutes with the block
            step = sla.expm(-block * h)
            for j in range(N - 1):
                W[j + 1] = C[j] @ W[j] @ step
            Lam_blocks.append(block)
            rates += [-np.log(rho) / T] * 2
        columns.append(np.einsum("jab,jbc->jac", S, W))  # in the coordinates of T_s
    Fs = np.concatenate(columns, axis=2)
    F = np.einsum("jnk,jkl->jnl", Ts[:N], Fs)
    Lam = sla.block_diag(*Lam_blocks)
    step = sla.expm(-Lam * h)
    F_next = np.concatenate([F[1:], F[:1]])
    err = max(float(np.max(np.abs(mats[j] @ F[j] @ step - F_next[j]))) for j in range(N)) / float(np.max(np.abs(F)))
    if not err <= 1e-8:
        raise LaminationError(f"the Floquet frame of N^s does not satisfy its equation: residual {err:.1e} > 1e-8 "
                              "(use more phases, or a tighter rtol of the segment matrices)")
    return StableFloquetFrame(F, np.array(rates), Lam, err)
