"""Eigenvalues of a product of matrices without forming the product: the periodic QR iteration, in log form.

The monodromy of a linear periodic system is the product ``M = Phi_{N-1} ... Phi_1 Phi_0`` of the segment
transition matrices (:mod:`orbitlib.core.integrate`). When its multipliers span many decades (a strongly attracting
or repelling limit cycle: Floquet multipliers of ``1e-27``, Hamiltonian multipliers ``1e27`` and ``1e-27``), the
eigenvalues of the formed product lose every small one: their absolute error is ``eps |M|``. Here the product is
never formed. Orthogonal iteration over the factors,

``Phi_j Q_j = Q_{j+1} R_j`` (QR with ``diag(R_j) > 0``), ``j = 0..N-1``, restarted with ``Q_0 <- Q_N``,

converges to a periodic Schur form: ``M Q_0 = Q_0 Z (R_{N-1} ... R_0)`` with ``Z = Q_0^T Q_N`` block diagonal
(1x1 blocks for multipliers of distinct modulus, 2x2 or larger for complex pairs and clusters) and the product of the
triangular ``R_j`` upper triangular. A multiplier of a 1x1 block is ``sign(Z_ii) exp(sum_j log R_j[i, i])``: its
modulus comes as a sum of logarithms of moderate numbers, accurate to a few ulps per factor whatever its size. A
cluster's block is multiplied out with rescaling; inside a cluster the moduli are close, so that product is
well conditioned.

When every multiplier is resolvable from the formed product (``|lambda_min| > 1e-4 |M|``) its eigenvalues are used
directly; the iteration runs only for larger spreads. Independent certificate: the sum of the log-moduli equals ``log |det M| = sum_j log |det Phi_j|`` (each
``det Phi_j`` computed directly). The convergence rate per sweep is the ratio of neighbouring moduli, so large
spreads converge in one or two sweeps; ratios closer to 1 than ``ratio_limit`` stay together in one block.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["ProductSpectrum", "product_eigenvalues", "group_factors", "ordered_product"]


@dataclass(frozen=True)
class ProductSpectrum:
    """Eigenvalues of ``Phi_{N-1} ... Phi_0`` as log-moduli and angles, sorted by decreasing modulus.

    Attributes
    ----------
    log_modulus : numpy.ndarray
        ``log |lambda_i|`` (natural logarithm).
    angle : numpy.ndarray
        ``arg lambda_i`` in ``(-pi, pi]``.
    blocks : tuple of int
        Sizes of the diagonal blocks of the periodic Schur form (1: a real multiplier of its own modulus); ``(0,)``
        when every multiplier was resolvable from the formed product and no iteration was needed.
    sweeps : int
        Sweeps of the orthogonal iteration (0: the formed product sufficed).
    determinant_error : float
        ``|sum log|lambda_i| - sum_j log|det Phi_j||`` relative to ``max(1, sum_i |log|lambda_i||, sum_j
        |log|det Phi_j||)`` (the size of the summands): the certificate that no modulus was lost.
    """

    log_modulus: np.ndarray = field(repr=False)
    angle: np.ndarray = field(repr=False)
    blocks: tuple
    sweeps: int
    determinant_error: float

    @property
    def values(self) -> np.ndarray:
        """The multipliers as complex numbers (``0`` or ``inf`` where they under- or overflow a double)."""
        with np.errstate(over="ignore", under="ignore"):
            return np.exp(self.log_modulus) * np.exp(1j * self.angle)

    @property
    def log10_modulus(self) -> np.ndarray:
        """``log10 |lambda_i|``."""
        return self.log_modulus / np.log(10.0)


def group_factors(factors: np.ndarray, growth: float = 1e4) -> np.ndarray:
    """Multiply consecutive factors as long as the partial product's condition number stays below ``growth``.

    Fewer, still well-conditioned factors make the iteration cheaper without losing accuracy.

    Parameters
    ----------
    factors : numpy.ndarray
        ``(N, d, d)``: ``Phi_0, ..., Phi_{N-1}``.
    growth : float, optional
        Largest condition number of a grouped factor.

    Returns
    -------
    numpy.ndarray
        ``(G, d, d)`` with ``G <= N`` and the same ordered product.
    """
    # cond(P @ acc) <= cond(P) cond(acc): a product's condition number is computed only where that bound exceeds
    # ``growth`` (one batched SVD gives every factor's; the grouping is the same as testing every product)
    conds = np.linalg.cond(factors)
    out = []
    acc, acc_cond = None, 1.0
    for P, c in zip(factors, conds):
        if acc is None:
            acc, acc_cond = P, c
            continue
        cand, bound = P @ acc, acc_cond * c
        cand_cond = bound if bound <= growth else np.linalg.cond(cand)
        if cand_cond > growth:
            out.append(acc)
            acc, acc_cond = P, c
        else:
            acc, acc_cond = cand, cand_cond
    out.append(acc)
    return np.stack(out)


def _determinant_error(log_mod: np.ndarray, log_det: np.ndarray) -> float:
    """``|sum_i log|lambda_i| - sum_j log|det Phi_j||`` relative to the size of the summands.

    Each sum accumulates rounding in proportion to the moduli it adds (``+28.5`` and ``-28.5`` give ``0`` to about
    ``1e-12`` absolute), so the scale is ``max(1, sum_i |log|lambda_i||, sum_j |log|det Phi_j||)``: the error is then
    a relative one, at rounding level for any spread of the multipliers.
    """
    scale = max(1.0, float(np.sum(np.abs(log_mod))), float(np.sum(np.abs(log_det))))
    return abs(float(np.sum(log_mod)) - float(np.sum(log_det))) / scale


def _qr_positive(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    Q, R = np.linalg.qr(A)
    s = np.sign(np.diag(R))
    s[s == 0] = 1.0
    return Q * s, s[:, None] * R


def _split_points(Z: np.ndarray, tol: float) -> list[int]:
    """Indices ``i`` where ``Z[i:, :i]`` is negligible: the block boundaries of the periodic Schur form."""
    d = Z.shape[0]
    return [i for i in range(1, d) if np.max(np.abs(Z[i:, :i])) <= tol]


def product_eigenvalues(factors, *, max_sweeps: int = 200, tol: float = 1e-13, ratio_limit: float = 0.9,
                        group: bool = True) -> ProductSpectrum:
    """Eigenvalues of ``factors[-1] @ ... @ factors[0]`` by the periodic QR iteration, in log form.

    Parameters
    ----------
    factors : array_like
        ``(N, d, d)``: the factors in the order they act (``Phi_0`` first).
    max_sweeps : int, optional
        Bound on the sweeps of the orthogonal iteration; moduli whose ratio has not separated by then are kept in
        one block.
    tol : float, optional
        A block boundary where the coupling ``|Z[i:, :i]|`` is below ``tol``.
    ratio_limit : float, optional
        The iteration stops early when every open coupling decays slower than this factor per sweep (moduli within
        about this ratio of each other stay in one block).
    group : bool, optional
        First multiply runs of well-conditioned factors (:func:`group_factors`).

    Returns
    -------
    ProductSpectrum
        Log-moduli and angles, with the determinant certificate.

    Raises
    ------
    ValueError
        ``factors`` is not a stack of square matrices, or contains NaN or inf.
    """
    F = np.asarray(factors, dtype=float)
    if F.ndim != 3 or F.shape[1] != F.shape[2] or F.shape[0] < 1:
        raise ValueError(f"factors must have shape (N, d, d), got {F.shape}")
    if not np.all(np.isfinite(F)):
        raise ValueError("factors contain NaN or inf")
    sign_det, log_det = np.linalg.slogdet(F)
    log_det_total = float(np.sum(log_det))
    direct = _direct_if_safe(F, log_det_total, log_det)
    if direct is not None:
        return direct
    if group:
        F = group_factors(F)
    d = F.shape[1]
    Q0 = np.eye(d)
    sweeps = 0
    history = []
    for sweeps in range(1, max_sweeps + 1):
        Q = Q0
        Rs = np.empty_like(F)
        for j, P in enumerate(F):
            Q, Rs[j] = _qr_positive(P @ Q)
        Z = Q0.T @ Q
        Q0 = Q
        splits = _split_points(Z, tol)
        if len(splits) == d - 1:
            break
        history.append(np.array([np.max(np.abs(Z[i:, :i])) for i in range(1, d)]))
        if _stalled(history, splits, ratio_limit):
            break
    bounds = [0] + splits + [d]
    log_mod, angle, sizes = [], [], []
    for a, b in zip(bounds[:-1], bounds[1:]):
        if b - a == 1:
            log_mod.append(float(np.sum(np.log(Rs[:, a, a]))))
            angle.append(0.0 if Z[a, a] > 0 else np.pi)
        else:
            lm, an = _block_eigenvalues(Z[a:b, a:b], Rs[:, a:b, a:b])
            log_mod += lm
            angle += an
        sizes.append(b - a)
    log_mod, angle = np.array(log_mod), np.array(angle)
    order = np.argsort(-log_mod, kind="stable")
    err = _determinant_error(log_mod, log_det)
    return ProductSpectrum(log_mod[order], angle[order], tuple(sizes), sweeps, err)


def ordered_product(factors: np.ndarray) -> np.ndarray:
    """``factors[-1] @ ... @ factors[0]`` by pairwise batched products (``log2 N`` numpy calls instead of ``N``).

    Parameters
    ----------
    factors : numpy.ndarray
        ``(N, d, d)``, ``N >= 1``, in the order they act (real or complex).

    Returns
    -------
    numpy.ndarray
        The product, ``(d, d)``.

    Raises
    ------
    ValueError
        ``factors`` is not a nonempty stack of square matrices.
    """
    X = np.asarray(factors)
    X = X.astype(np.result_type(X.dtype, float), copy=False)
    if X.ndim != 3 or X.shape[0] == 0 or X.shape[1] != X.shape[2]:
        raise ValueError(f"ordered_product needs a nonempty (N, d, d) stack of square matrices, got shape {X.shape}")
    while X.shape[0] > 1:
        half = X.shape[0] // 2
        pairs = X[1:2 * half:2] @ X[0:2 * half:2]  # each later factor times the one before it
        X = np.concatenate([pairs, X[2 * half:]]) if X.shape[0] % 2 else pairs
    return X[0]


def _direct_if_safe(F: np.ndarray, log_det_total: float, log_det: np.ndarray, margin: float = 1e-4):
    """The eigenvalues of the formed product when every one of them is resolvable (``|lambda_min| > margin |M|``, so
    the absolute error ``eps |M|`` is at most ``eps / margin`` relative); ``None`` when the spread is too large."""
    with np.errstate(over="ignore", invalid="ignore"):
        M = ordered_product(F)
    if not np.all(np.isfinite(M)):
        return None
    lam = np.linalg.eigvals(M)
    if np.min(np.abs(lam)) <= margin * np.linalg.norm(M, 2):
        return None
    log_mod = np.log(np.abs(lam))
    order = np.argsort(-log_mod, kind="stable")
    err = _determinant_error(log_mod, log_det)
    return ProductSpectrum(log_mod[order], np.angle(lam)[order], (0,), 0, err)


def _stalled(history: list, splits: list[int], ratio_limit: float, window: int = 5) -> bool:
    """True when every coupling not yet below ``tol`` decays slower than ``ratio_limit`` per sweep: those moduli are
    so close (complex pairs, clusters, a Jordan block) that they stay together in one block."""
    if len(history) <= window:
        return False
    now, before = history[-1], history[-1 - window]
    open_ = [i - 1 for i in range(1, len(now) + 1) if i not in splits]
    with np.errstate(divide="ignore", invalid="ignore"):
        rate = (now[open_] / before[open_]) ** (1.0 / window)
    return bool(np.all(~(rate < ratio_limit)))


def _block_eigenvalues(Zb: np.ndarray, Rb: np.ndarray) -> tuple[list[float], list[float]]:
    """Eigenvalues of ``Zb @ Rb[-1] @ ... @ Rb[0]`` with the product rescaled at every step (log form)."""
    acc = np.eye(Zb.shape[0])
    log_scale = 0.0
    for R in Rb:
        acc = R @ acc
        s = np.max(np.abs(acc))
        acc /= s
        log_scale += np.log(s)
    lam = np.linalg.eigvals(Zb @ acc)
    with np.errstate(divide="ignore"):
        lm = np.log(np.abs(lam)) + log_scale
    return lm.tolist(), np.angle(lam).tolist()
