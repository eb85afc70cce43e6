"""Floquet multipliers of monodromy matrices: reciprocal pairs of symplectic ones, and stable subspaces.

For a Hamiltonian ``Ham(t)`` (eq. (13) [simplectic_diff]) the monodromy ``M`` is symplectic, so its multipliers come in
pairs ``lambda, 1/lambda`` (proof of Proposition 1). A monodromy is a product of segment transition matrices; when
the multipliers span many decades the eigenvalues of the formed product lose the small ones (absolute error
``eps |M|``), so every multiplier here is computed from the segments by the periodic QR iteration
(:mod:`orbitlib.core.periodic_qr`), with the reciprocal pairs and the determinant checked as its certificate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla

from .periodic_qr import (ProductSpectrum, group_factors, ordered_product, product_eigenvalues, sweep_2x2,
                          sweep_2x2_norms)

__all__ = ["MultiplierSplit", "split_multipliers", "multipliers", "stable_subspace", "symplectic_J",
           "symplecticity_error", "segment_symplecticity_error", "UNIT_CIRCLE_TOL"]

#: Multipliers with ``| |lambda| - 1 | < UNIT_CIRCLE_TOL`` count as lying on the unit circle.
UNIT_CIRCLE_TOL = 1e-7


def symplectic_J(k: int) -> np.ndarray:
    """``J = [[0, I], [-I, 0]]`` of size ``2k``.

    Parameters
    ----------
    k : int
        Size of each block.

    Returns
    -------
    numpy.ndarray
        ``J``, shape ``(2k, 2k)``.
    """
    return np.block([[np.zeros((k, k)), np.eye(k)], [-np.eye(k), np.zeros((k, k))]])


def symplecticity_error(M: np.ndarray) -> float:
    """``max |M^T J M - J| / max(1, |M|^2)``: zero for a symplectic matrix, relative to the size of ``M^T J M``.

    Parameters
    ----------
    M : numpy.ndarray
        A ``2k x 2k`` matrix.

    Returns
    -------
    float
        The relative defect.
    """
    k = M.shape[0] // 2
    J = symplectic_J(k)
    return float(np.max(np.abs(M.T @ J @ M - J)) / max(1.0, float(np.max(np.abs(M))) ** 2))


def segment_symplecticity_error(factors) -> float:
    """The largest :func:`symplecticity_error` of the segment transition matrices (a product of symplectic factors is
    symplectic, so this bounds the monodromy's defect without forming it).

    Parameters
    ----------
    factors : numpy.ndarray or TransitionMatrices
        ``(N, 2k, 2k)`` segment matrices.

    Returns
    -------
    float
        ``max_j |Phi_j^T J Phi_j - J| / max(1, |Phi_j|^2)``.
    """
    F = _factors(factors)
    return max(symplecticity_error(P) for P in F)


def _factors(obj) -> np.ndarray:
    """``(N, d, d)`` factors from a matrix, a stack of matrices or a :class:`~orbitlib.core.integrate.TransitionMatrices`."""
    segs = getattr(obj, "segments", obj)
    F = np.asarray(segs, dtype=float)
    return F[None] if F.ndim == 2 else F


def multipliers(factors) -> ProductSpectrum:
    """The multipliers of the product of ``factors`` (the monodromy), in log form, by the periodic QR iteration.

    Parameters
    ----------
    factors : numpy.ndarray or TransitionMatrices
        A matrix, or ``(N, d, d)`` segment matrices in the order they act.

    Returns
    -------
    ProductSpectrum
        Log-moduli, angles and the determinant certificate.
    """
    return product_eigenvalues(_factors(factors))


@dataclass(frozen=True)
class MultiplierSplit:
    """Multipliers of a ``2k x 2k`` symplectic monodromy split by the unit circle into reciprocal pairs.

    Attributes
    ----------
    direct : numpy.ndarray
        All ``2k`` multipliers (periodic QR over the segments), by decreasing modulus.
    unstable : numpy.ndarray
        The ``k`` multipliers outside the unit circle.
    stable : numpy.ndarray
        Their reciprocals ``1/lambda`` (the structured stable multipliers).
    stable_direct : numpy.ndarray
        The computed multipliers inside the unit circle, matched to ``stable``.
    on_unit_circle : numpy.ndarray
        Multipliers with ``| |lambda| - 1 | < UNIT_CIRCLE_TOL`` (Proposition I.1 needs none).
    reciprocal_pair_error : float
        ``max |lambda_u lambda_s - 1| / max(1, |log |lambda_u||)`` over matched pairs (computed in log form, and
        relative to the size of the log-moduli, whose integration error grows with them: meaningful at any spread).
    spectrum : ProductSpectrum
        Log-moduli, angles and the determinant certificate of the periodic QR iteration.
    """

    direct: np.ndarray
    unstable: np.ndarray
    stable: np.ndarray
    stable_direct: np.ndarray
    on_unit_circle: np.ndarray
    reciprocal_pair_error: float
    spectrum: ProductSpectrum = field(default=None, repr=False)

    @property
    def hyperbolic(self) -> bool:
        """No multiplier on the unit circle."""
        return self.on_unit_circle.size == 0

    @property
    def log10_unstable(self) -> np.ndarray:
        """``log10 |lambda|`` of the unstable multipliers (finite even where ``|lambda|`` overflows a double)."""
        return self.spectrum.log10_modulus[:len(self.unstable)]


def split_multipliers(factors) -> MultiplierSplit:
    """Split the multipliers of a symplectic monodromy into reciprocal pairs (proof of Proposition 1).

    Parameters
    ----------
    factors : numpy.ndarray or TransitionMatrices
        The monodromy matrix, or (better, for large spreads) its segment matrices.

    Returns
    -------
    MultiplierSplit
        The unstable multipliers, their reciprocals, the computed stable ones and the reciprocal-pair error.
    """
    sp = multipliers(factors)
    lam = sp.values
    k = len(lam) // 2
    on = lam[np.abs(sp.log_modulus) < np.log1p(UNIT_CIRCLE_TOL)]
    unstable, small = lam[:k], lam[k:]
    if on.size:
        return MultiplierSplit(lam, unstable, 1.0 / unstable, small, on, float("nan"), sp)
    stable = 1.0 / unstable
    # match each unstable multiplier with the stable one of opposite log-modulus and conjugate-opposite angle
    remaining = list(range(k, 2 * k))
    matched, pair_err = [], 0.0
    for i in range(k):
        j = min(remaining, key=lambda r: abs(sp.log_modulus[r] + sp.log_modulus[i])
                + abs(np.angle(np.exp(1j * (sp.angle[r] + sp.angle[i])))))
        remaining.remove(j)
        matched.append(lam[j])
        log_prod = sp.log_modulus[i] + sp.log_modulus[j]
        # relative to the log-modulus: each one accumulates integration error in proportion to its size (a pair
        # e^{+-63} of a strong cycle is reciprocal to ~2e-9 absolute, 3e-11 relative)
        pair_err = max(pair_err, abs(np.expm1(log_prod + 1j * (sp.angle[i] + sp.angle[j])))
                       / max(1.0, abs(float(sp.log_modulus[i]))))
    return MultiplierSplit(lam, unstable, stable, np.array(matched), on, float(pair_err), sp)


def stable_subspace(factors, k: int, *, max_sweeps: int = 400, tol: float = 1e-14,
                    spectrum: ProductSpectrum | None = None) -> np.ndarray:
    """Orthonormal basis (``2k x k``) of the invariant subspace of the monodromy for multipliers inside the unit circle.

    The ordered real Schur form of the formed product gives a first basis (where LAPACK's reordering fails, the
    product's eigenvectors of its ``k`` smallest eigenvalues); for a product of several segments it is then refined
    by backward orthogonal iteration over the segments (``S_j = orth(Phi_j^{-1} S_{j+1})``, over runs of segments
    whose products stay well conditioned, :func:`~orbitlib.core.periodic_qr.group_factors`), the direction in which
    the stable subspace attracts, so that it stays accurate when the multipliers span many decades. The iteration
    runs until a sweep moves the subspace by less than ``tol``, or the move stops shrinking (the rounding floor), or
    it has not halved in 30 sweeps. For ``2 x 2`` factors (one stable direction) it runs over every factor, ungrouped,
    one compiled sweep per call (:func:`~orbitlib.core.periodic_qr.sweep_2x2`), from the formed product's stable
    eigenvector.

    Parameters
    ----------
    factors : numpy.ndarray or TransitionMatrices
        The monodromy matrix, or its segment matrices.
    k : int
        The expected number of stable multipliers.
    max_sweeps : int, optional
        Bound on the backward sweeps.
    tol : float, optional
        The refinement stops when a sweep moves the subspace by less than this angle.
    spectrum : ProductSpectrum or None, optional
        The :func:`multipliers` of the same ``factors`` when already computed (e.g. a :class:`MultiplierSplit`'s); its
        formed product and grouped factors, if any, are the ones the start and the backward iteration use.

    Returns
    -------
    numpy.ndarray
        The basis at the start of the first segment.

    Raises
    ------
    ValueError
        There are not exactly ``k`` multipliers inside the unit circle.
    """
    F = _factors(factors)
    sp = spectrum if spectrum is not None else multipliers(F)
    if sp.product is not None:  # formed with the multipliers, bit for bit this product
        M = sp.product
    else:
        with np.errstate(over="ignore", invalid="ignore"):
            M = ordered_product(F)
    if int(np.sum(sp.log_modulus < 0)) != k:
        raise ValueError(f"expected {k} multipliers inside the unit circle, found {int(np.sum(sp.log_modulus < 0))}")
    if (F.shape[1:] == (2, 2) and k == 1 and F.shape[0] > 1 and sp.method != "formed product"
            and sweep_2x2_norms(F) is not None):
        # one stable direction of 2 x 2 factors: the backward iteration over every factor, compiled (no groups);
        # where it leaves the range of a double (a singular factor), the iteration below
        compiled, arg = sweep_2x2(F.shape[0], backward=True), np.concatenate([F[::-1].reshape(-1), [0.0, 0.0]])

        def sweep_2x2_from(S):
            arg[-2:] = S[:, 0]
            return compiled(arg)[:, None]

        S = _backward_iteration(_stable_start_2x2(M, sp), sweep_2x2_from, max_sweeps, tol)
        if np.all(np.isfinite(S)):
            return S
    S = None
    if np.all(np.isfinite(M)):
        try:
            _, Z, _ = sla.schur(M, output="real", sort=lambda re, im: re * re + im * im < 1.0)
            S = Z[:, :k]
        except sla.LinAlgError:  # LAPACK's reordering lost the split to rounding (multipliers spanning many decades)
            S = None
    if S is None:
        S = _eigenvector_start(M, k)
    elif F.shape[0] == 1 or sp.method == "formed product":  # a moderate spread: its Schur basis is accurate
        return S
    # well-conditioned runs of segments: the same subspace at t = 0, fewer solves per sweep (the multipliers' groups
    # where their orthogonal iteration formed them)
    G = sp.grouped if sp.grouped is not None else group_factors(F)

    def sweep(S):
        for P in G[::-1]:
            S = np.linalg.qr(np.linalg.solve(P, S))[0]
        return S

    return _backward_iteration(S, sweep, max_sweeps, tol)


def _backward_iteration(S: np.ndarray, sweep, max_sweeps: int, tol: float) -> np.ndarray:
    """``S <- sweep(S)`` until a sweep moves the subspace by less than ``tol``, or the move stops shrinking (the
    rounding floor), or it has not halved in 30 sweeps; at most ``max_sweeps`` (:func:`stable_subspace`)."""
    previous, best, stalled = np.inf, np.inf, 0
    for _ in range(max_sweeps):
        S_new = sweep(S)
        moved = _largest_angle(S, S_new)
        S = S_new
        # converged, or at the rounding floor: a small move that no longer shrinks at all, or a move that has not
        # halved in 30 sweeps (a slow contraction, the ratio of the stable and unstable multipliers near 1, shrinks
        # it steadily but by less than half per sweep, and is followed to the end)
        stalled = 0 if moved < 0.5 * best else stalled + 1
        best = min(best, moved)
        if moved < tol or (moved < 1e-8 and moved >= previous) or stalled >= 30:
            break
        previous = moved
    return S


def _largest_angle(S: np.ndarray, S_new: np.ndarray) -> float:
    """The largest principal angle between the spans of two orthonormal bases, ``arcsin |(I - S S^T) S_new|_2``: the
    value of ``scipy.linalg.subspace_angles`` with one small SVD instead of its three (to rounding, except within
    about 1e-8 of pi/2, where arcsin loses digits: a move that large only says "not converged" here)."""
    gap = S_new - S @ (S.T @ S_new)
    # a single column's 2-norm as a matrix is its norm as a vector (no SVD)
    return float(np.arcsin(min(1.0, np.linalg.norm(gap[:, 0]) if gap.shape[1] == 1 else np.linalg.norm(gap, 2))))


def _stable_start_2x2(M: np.ndarray, sp: ProductSpectrum) -> np.ndarray:
    """The eigenvector of the formed 2 x 2 product ``M = [[a, b], [c, d]]`` for its stable multiplier ``lam`` as the
    spectrum ``sp`` gives it (real: one multiplier on either side of the unit circle), in closed form: the larger of
    ``(b, lam - a)`` and ``(lam - d, c)``, normalized (:func:`_eigenvector_start` where neither is a finite nonzero
    vector)."""
    lam = float(np.exp(sp.log_modulus[-1]) * np.cos(sp.angle[-1]))
    (a, b), (c, d) = M.tolist()
    v = max([(b, lam - a), (lam - d, c)], key=lambda w: abs(w[0]) + abs(w[1]))
    norm = math.hypot(*v)
    if not 0.0 < norm < math.inf:
        return _eigenvector_start(M, 1)
    return np.array([[v[0] / norm], [v[1] / norm]])


def _eigenvector_start(M: np.ndarray, k: int) -> np.ndarray:
    """An orthonormal basis of the eigenvectors of ``M`` for its ``k`` eigenvalues of smallest modulus (real and
    imaginary parts of the complex ones), the start of the orthogonal iteration where the Schur reordering failed;
    a random basis if they do not span ``k`` dimensions."""
    with np.errstate(all="ignore"):
        try:
            w, V = np.linalg.eig(M)
            V = V[:, np.argsort(np.abs(w))[:k]]
            basis = sla.orth(np.hstack([V.real, V.imag]), rcond=1e-10)
        except (np.linalg.LinAlgError, ValueError):
            basis = np.zeros((M.shape[0], 0))
    if basis.shape[1] == k:
        return basis
    return np.linalg.qr(np.random.default_rng(0).normal(size=(M.shape[0], k)))[0]
