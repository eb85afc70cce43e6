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
directly. For larger spreads the periodic Schur form comes from SLICOT (``MB03VD``: periodic Hessenberg reduction,
``MB03WD``: the periodic QR algorithm with shifts, through slycot), which converges quadratically where the unshifted
iteration above converges at the ratio of neighbouring moduli: at n = 32 (62 x 62 factors, moduli ``e^{+-40}`` with
many close ratios) 0.02 s against 0.37 s (200 sweeps). Its eigenvalues are read off the factors' diagonals in log
form, as above; SLICOT's own eigenvalue output is not used (it lost ``4.3e-13`` beside ``2.3e12``). For real 2 x 2
factors (the Hamiltonian monodromy of one transverse coordinate: the mass-spring's) of condition number at most
:data:`GROWTH` each, the orthogonal iteration runs first, over every factor rather than over groups, one compiled
sweep per call (:func:`sweep_2x2`): quadratic convergence is not needed where the formed product is refused because
the moduli are far apart (where their ratio exceeds :data:`RATIO_2X2` it hands over to SLICOT), and ungrouped each QR
step is backward stable relative to its own factor (the mass-spring's log-moduli at rounding from the exact ones of
the float factors, 0 and 1.8e-15 in its two frames, against 7e-14 over groups, SLICOT's form being refused there).
The orthogonal iteration remains the fallback, started from the formed product's eigenvectors by decreasing modulus
(accurate for its resolvable eigenvalues: one sweep instead of five on the mass-spring's segments), where SLICOT does
not converge, deflates too early (an entry it set to zero is above rounding in the recomputed similarity: seen at
3e-9 of a factor on a random product, and at 1e-12 on the mass-spring's) or its determinant certificate is worse.
Independent certificate: the sum of the log-moduli equals ``log |det M| = sum_j log |det Phi_j|`` (each ``det Phi_j``
computed directly). The convergence rate per sweep is the ratio of neighbouring moduli, so large spreads converge in
one or two sweeps; ratios closer to 1 than ``ratio_limit`` stay together in one block.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field, replace
from functools import lru_cache

import casadi as ca
import numpy as np
import slycot
from slycot.exceptions import SlycotError, SlycotResultWarning

from ..errors import MultiplierAccuracyError
from .expressions import loop_caller

__all__ = ["ProductSpectrum", "product_eigenvalues", "periodic_schur_spectrum", "group_factors", "ordered_product",
           "sweep_2x2", "sweep_2x2_norms", "GROWTH", "NORMAL_LOW", "NORMAL_HIGH", "RATIO_2X2", "FLOOR_2X2",
           "SCHUR_DETERMINANT_LIMIT", "SCHUR_RESIDUAL_LIMIT"]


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
        Sweeps of the orthogonal iteration (0 where none ran).
    determinant_error : float
        ``|sum log|lambda_i| - sum_j log|det Phi_j||`` relative to ``max(1, sum_i |log|lambda_i||, sum_j
        |log|det Phi_j||)`` (the size of the summands): the certificate that no modulus was lost.
    method : str
        How they were computed: ``"formed product"`` (every multiplier resolvable from it), ``"periodic Schur"``
        (SLICOT's periodic QR algorithm) or ``"orthogonal iteration"``.
    grouped : numpy.ndarray or None
        The :func:`group_factors` of the factors where the orthogonal iteration ran on them (None otherwise): the
        backward iteration of :func:`~orbitlib.core.floquet.stable_subspace` runs on the same groups.
    product : numpy.ndarray or None
        The formed product ``Phi_{N-1} ... Phi_0`` (:func:`ordered_product`) where :func:`product_eigenvalues` formed
        it within the normal range of a double (None otherwise): :func:`~orbitlib.core.floquet.stable_subspace`
        starts from it instead of forming it again.
    """

    log_modulus: np.ndarray = field(repr=False)
    angle: np.ndarray = field(repr=False)
    blocks: tuple
    sweeps: int
    determinant_error: float
    method: str = "orthogonal iteration"
    grouped: np.ndarray | None = field(default=None, repr=False, compare=False)
    product: np.ndarray | None = field(default=None, repr=False, compare=False)

    @property
    def values(self) -> np.ndarray:
        """The multipliers as complex numbers (``0`` or ``inf`` where they under- or overflow a double)."""
        with np.errstate(over="ignore", under="ignore"):
            return np.exp(self.log_modulus) * np.exp(1j * self.angle)

    @property
    def log10_modulus(self) -> np.ndarray:
        """``log10 |lambda_i|``."""
        return self.log_modulus / np.log(10.0)


#: The range ``[NORMAL_LOW, NORMAL_HIGH]`` of magnitudes (entries, or squared norms of the 2 x 2 sweeps' factors) that
#: the products and sweeps here are taken in: within it they neither overflow nor lose digits to subnormal numbers.
NORMAL_LOW, NORMAL_HIGH = 1e-280, 1e280


def _in_normal_range(values) -> bool:
    """Every one of ``values`` within ``[NORMAL_LOW, NORMAL_HIGH]`` (False for a NaN)."""
    return bool(np.all((values >= NORMAL_LOW) & (values <= NORMAL_HIGH)))


_EPS = float(np.finfo(float).eps)

#: The largest condition number of a factor, grouped (:func:`group_factors`) or not, that the orthogonal iteration
#: runs on: its QR steps are then backward stable to ``eps * GROWTH`` relative to each factor.
GROWTH = 1e4


def group_factors(factors: np.ndarray, growth: float = GROWTH) -> np.ndarray:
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
    cond_of = _cond_2x2 if np.shape(factors)[1:] == (2, 2) and np.isrealobj(factors) else _cond_finite
    out = []
    acc, acc_cond = None, 1.0
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):  # an overflowing product: the range test below
        for P, c in zip(factors, conds):
            if acc is None:
                acc, acc_cond = P, c
                continue
            cand, bound = P @ acc, acc_cond * c
            cand_cond = bound if bound <= growth else cond_of(cand)
            if cand_cond > growth:
                out.append(acc)
                acc, acc_cond = P, c
            else:
                acc, acc_cond = cand, cand_cond
    out.append(acc)
    grouped = np.stack(out)
    # products of many well-conditioned but growing (or shrinking) factors may leave the range of a double, above or
    # into the subnormal numbers and zero (factors of 1e-158: a grouped zero, a log-modulus -inf): the factors as they
    # are then (the iteration is as accurate over them, only slower)
    with np.errstate(invalid="ignore"):
        top = np.max(np.abs(grouped), axis=(1, 2))
    return grouped if _in_normal_range(top) else np.asarray(factors)


def _cond_finite(A: np.ndarray) -> float:
    """The 2-norm condition number, ``inf`` for a matrix with an infinite or NaN entry (LAPACK's SVD fails on it)."""
    return float(np.linalg.cond(A)) if np.isfinite(A).all() else math.inf


def _cond_2x2(A: np.ndarray) -> float:
    """The 2-norm condition number ``s1 / s2`` of a real 2 x 2 matrix in closed form (a microsecond, against an SVD's
    ten): scaled by a power of two to entries of at most 1 (exactly), ``s1^2 / |det|`` with ``s1^2`` the larger root of
    ``x^2 - |A|_F^2 x + det^2`` (no cancellation); ``inf`` for a singular or non-finite matrix."""
    entries = A.ravel().tolist()
    top = max(abs(v) for v in entries)
    if not 0.0 < top < math.inf:
        return math.inf
    shift = math.frexp(top)[1]
    a, b, c, d = (math.ldexp(v, -shift) for v in entries)
    frob2, det = a * a + b * b + c * c + d * d, abs(a * d - b * c)
    if not det > 0.0:
        return math.inf
    return 0.5 * (frob2 + math.sqrt(max(frob2 * frob2 - 4.0 * det * det, 0.0))) / det


@lru_cache(maxsize=16)
def sweep_2x2(count: int, backward: bool = False):
    """One sweep of the orthogonal iteration over ``count`` real 2 x 2 factors, compiled: a CasADi ``mapaccum`` of one
    step (:func:`~orbitlib.core.expressions.loop_caller`: 6.5 us for 65 factors, against 0.13 ms for the same
    arithmetic in a Python loop).

    Forward (the iteration of :func:`product_eigenvalues` in 2 x 2): the orthonormal ``Q_j = [q_j, q_j^perp]``
    (``q^perp = (-q_1, q_0)``, a rotation) follows ``Phi_j Q_j = Q_{j+1} R_j``, so ``q_{j+1} = Phi_j q_j / r_j`` with
    ``r_j = |Phi_j q_j| = R_j[0, 0]`` and ``R_j[1, 1] = q_{j+1}^perp . Phi_j q_j^perp`` (of either sign: counted).
    Input: the factors row by row (``factors.reshape(-1)``), then ``q_0``. Output: ``q_N``, ``sum_j log r_j``,
    ``sum_j log |R_j[1, 1]|`` and the number of negative ``R_j[1, 1]``.

    Backward (the iteration of :func:`~orbitlib.core.floquet.stable_subspace` in 2 x 2): the direction of
    ``Phi_j^{-1} s``, which is that of ``adj(Phi_j) s`` (no division by the determinant), normalized after each
    factor. Input: the factors in reverse order, row by row (``factors[::-1].reshape(-1)``), then ``s_N``. Output:
    ``s_0``.

    Parameters
    ----------
    count : int
        The number of factors.
    backward : bool, optional
        The backward sweep instead of the forward one.

    Returns
    -------
    callable
        ``numpy vector -> numpy vector`` (:func:`~orbitlib.core.expressions.loop_caller`); the outputs are not
        finite where a factor is singular or a product leaves the range of a double (for the caller to check).
    """
    size = 2 if backward else 5
    state, f = ca.SX.sym("state", size), ca.SX.sym("f", 4)
    q0, q1 = state[0], state[1]
    a, b, c, d = f[0], f[1], f[2], f[3]
    if backward:
        x, y = d * q0 - b * q1, a * q1 - c * q0
        r = ca.sqrt(x * x + y * y)
        new = ca.vertcat(x / r, y / r)
    else:
        x, y = a * q0 + b * q1, c * q0 + d * q1
        r = ca.sqrt(x * x + y * y)
        n0, n1 = x / r, y / r
        r11 = n0 * (d * q0 - c * q1) - n1 * (b * q0 - a * q1)  # q_{j+1}^perp . Phi_j q_j^perp
        new = ca.vertcat(n0, n1, state[2] + ca.log(r), state[3] + ca.log(ca.fabs(r11)), state[4] + (r11 < 0))
    step = ca.Function("step_2x2", [state, f], [new])
    arg = ca.MX.sym("arg", 4 * count + 2)
    start = arg[4 * count:] if backward else ca.vertcat(arg[4 * count:], ca.MX.zeros(3))
    out = step.mapaccum("sweep_2x2", count)(start, ca.reshape(arg[:4 * count], 4, count))
    return loop_caller(ca.Function("sweep_2x2", [arg], [out[:, -1]]), count)


def _two_by_two(F: np.ndarray, log_det: np.ndarray, eigen, max_sweeps: int, tol: float) -> ProductSpectrum | None:
    """The compiled 2 x 2 iteration (:func:`_iteration_2x2`) where it applies: real 2 x 2 factors of condition number
    at most :data:`GROWTH` each and real multipliers of the formed product ``M``, whose dominant eigenvector (``eigen
    = (lam, V, |M|_2)``) is its start and whose non-normality ``|M|_2 / |lambda_1|`` sets its rounding floor; None
    elsewhere, or where it gives up or its determinant certificate exceeds :data:`SCHUR_DETERMINANT_LIMIT`."""
    if F.shape[1] != 2 or eigen is None or np.any(eigen[0].imag != 0.0):
        return None
    # |Phi|_F^2 / |det Phi| = (s1^2 + s2^2) / (s1 s2) = cond + 1 / cond: a bound on each condition number without an
    # SVD (sweep_2x2_norms has refused zero and overflowing factors; a singular one gives inf, so not below GROWTH)
    frob2 = sweep_2x2_norms(F)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if frob2 is None or not np.max(np.log(frob2) - log_det) <= math.log(GROWTH):
            return None
    lam, V, norm = eigen
    top = int(np.argmax(np.abs(lam)))
    q = V[:, top].real
    out = _iteration_2x2(F, log_det, q / np.linalg.norm(q), max_sweeps, tol, norm / abs(lam[top]))
    return out if out is not None and out.determinant_error <= SCHUR_DETERMINANT_LIMIT else None


#: The largest ratio ``|lambda_2 / lambda_1|`` of the moduli that the compiled 2 x 2 iteration of
#: :func:`product_eigenvalues` takes: its error falls by that ratio per sweep, so at most 0.5 the change between two
#: sweeps bounds what remains. Closer moduli go to SLICOT's shifted QR algorithm (at 0.94, with a non-normal product
#: of norm 2e4 times the multipliers, a sweep whose coupling was below 1e-13 still left 4.7e-9 in the log-moduli,
#: against SLICOT's 1.7e-10).
RATIO_2X2 = 0.5


#: The rounding floor, in units of ``N eps kappa`` with ``kappa = |M|_2 / |lambda_1|`` the formed product's
#: non-normality, within which the compiled 2 x 2 iteration accepts log-moduli whose change between sweeps has stopped
#: falling (their change, absolute, and the coupling must both be within it). ``N eps kappa`` is about the
#: log-moduli's own sensitivity to one ulp in the factors (3.5e-10 at ``kappa = 7.5e3``, N = 194), which no sweep's
#: rounding beats: there the change levelled off at 1e-10, far above the tolerance, and SLICOT's answer was 5.4e-9
#: off. On 91 random products of that kind (review), all of which SLICOT took before (a median of 2.9x that
#: sensitivity, up to 140x), the iteration at this floor takes all 91, within 1.3x of it (a median of 0.16x); a floor
#: of 0.25 left 45 of them to SLICOT and 1 left 3.
FLOOR_2X2 = 2.0


def sweep_2x2_norms(F: np.ndarray) -> np.ndarray | None:
    """The squared Frobenius norms of 2 x 2 factors where the compiled sweeps (:func:`sweep_2x2`) apply to them.

    Where every ``|Phi_j|_F^2`` lies in ``[NORMAL_LOW, NORMAL_HIGH]`` the sweeps' squares neither overflow nor lose
    digits to subnormal numbers (with condition numbers at most :data:`GROWTH`, ``|Phi q|^2 >= |Phi|_F^2 /
    GROWTH^2``); factors of entries near 1e-158 left 7e-11 in the log-moduli, below the determinant certificate's limit
    (review).

    Parameters
    ----------
    F : numpy.ndarray
        ``(N, 2, 2)`` real factors.

    Returns
    -------
    numpy.ndarray or None
        ``(N,)``: the squared Frobenius norms, or None where one lies outside that range.
    """
    with np.errstate(over="ignore", under="ignore"):
        frob2 = np.einsum("nij,nij->n", F, F)
    return frob2 if _in_normal_range(frob2) else None


def _iteration_2x2(F: np.ndarray, log_det: np.ndarray, q: np.ndarray, max_sweeps: int, tol: float,
                   nonnormality: float = 1.0) -> ProductSpectrum | None:
    """The orthogonal iteration over real 2 x 2 factors, ungrouped, one compiled sweep (:func:`sweep_2x2`) per call,
    from ``q`` (the formed product's dominant eigenvector), to converged log-moduli; None (left to the periodic QR
    algorithm with shifts) where their ratio exceeds :data:`RATIO_2X2` (moduli close together, a complex pair), where
    the change between sweeps stops falling geometrically above both the tolerance and the product's rounding floor
    ``FLOOR_2X2 N eps nonnormality`` (``nonnormality = |M|_2 / |lambda_1|``), or where the sums are not finite.

    The error of the log-moduli falls by the ratio ``rho = |lambda_2 / lambda_1|`` per sweep, so after a sweep that
    changed them by ``delta`` about ``delta rho / (1 - rho)`` remains: the iteration stops when that is below ``tol``
    relative to ``max(1, |log|lambda||)`` and the coupling ``Z[1, 0] = q_0^perp . q_N`` is below ``tol`` (at least two
    sweeps: the coupling alone is blind to the start's error times the product's non-normality, 2.5e-11 in the
    log-moduli after one sweep of a product of norm 1.2e3 |lambda_1|, 1e-12 after two). Where the change stops
    falling by about ``rho`` (by less than halfway from ``rho`` to 1) the iteration has reached its rounding: it gives
    up there unless the change and the coupling are within the product's own floor (:data:`FLOOR_2X2`). Ungrouped,
    each QR step is backward stable relative to its factor: on the mass-spring's 65 segments the log-moduli come out
    at rounding from the exact ones of the float factors, against 7e-14 over groups of condition number up to 1e4.
    With ``Z = Q_0^T Q_N = diag(s, s)`` at convergence (both rotations), the multipliers are ``s exp(sum log r_j)``
    and ``s (-1)^negatives exp(sum log |R_j[1, 1]|)``."""
    sweep = sweep_2x2(F.shape[0])
    floor = FLOOR_2X2 * F.shape[0] * _EPS * nonnormality
    arg = np.concatenate([F.reshape(-1), q])  # the factors, then the start of each sweep
    q0, q1 = float(q[0]), float(q[1])
    logs, change = None, math.inf
    for sweeps in range(1, max_sweeps + 1):
        arg[-2:] = q0, q1
        p0, p1, l0, l1, negatives = sweep(arg).tolist()
        if not all(map(math.isfinite, (p0, p1, l0, l1))):
            return None
        coupling = abs(q0 * p1 - q1 * p0)
        z00, q0, q1 = q0 * p0 + q1 * p1, p0, p1
        rho = math.exp(min(l1 - l0, 1.0))
        if not rho <= RATIO_2X2:
            return None
        if logs is not None:
            previous, change = change, max(abs(l0 - logs[0]), abs(l1 - logs[1]))
            scale = max(1.0, abs(l0), abs(l1))
            if coupling <= tol and change * rho / (1.0 - rho) <= tol * scale:
                break
            if change > 0.5 * (1.0 + rho) * previous:  # not falling by about rho per sweep (the test is halfway
                # from rho to 1: rounding lifted single ratios of a fall by rho = 0.496 above 0.5): stalled above the
                # tolerance, accepted only at the product's own rounding floor
                if coupling <= max(tol, floor) and change <= floor:
                    break
                return None
        logs = (l0, l1)
    else:
        return None
    s = 1.0 if z00 > 0 else -1.0
    log_mod = np.array([l0, l1])
    angle = np.array([0.0 if s > 0 else np.pi, 0.0 if s * (-1) ** int(negatives) > 0 else np.pi])
    order = np.argsort(-log_mod, kind="stable")
    return ProductSpectrum(log_mod[order], angle[order], (1, 1), sweeps, _determinant_error(log_mod, log_det),
                           "orthogonal iteration")


def _determinant_error(log_mod: np.ndarray, log_det: np.ndarray) -> float:
    """``|sum_i log|lambda_i| - sum_j log|det Phi_j||`` relative to the size of the summands.

    Each summand carries rounding in proportion to its size (``+28.5`` and ``-28.5`` from sums of logarithms over the
    factors agree to about ``1e-12`` absolute), so the scale is ``max(1, sum_i |log|lambda_i||, sum_j |log|det
    Phi_j||)``: the error is then a relative one, at rounding level for any spread of the multipliers. The sums are
    correctly rounded (``math.fsum``: none of their own rounding enters, and a microsecond or two on Python floats
    against 14 us of numpy calls). A singular factor (``log |det| = -inf``, a zero multiplier) leaves nothing to
    compare: ``inf``, uncertified, rather than NaN.
    """
    lm, ld = np.asarray(log_mod, dtype=float).tolist(), np.asarray(log_det, dtype=float).tolist()
    if not all(map(math.isfinite, lm + ld)):
        return float("inf")
    scale = max(1.0, math.fsum(map(abs, lm)), math.fsum(map(abs, ld)))
    return abs(math.fsum(lm) - math.fsum(ld)) / scale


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
                        group: bool = True, method: str = "auto") -> ProductSpectrum:
    """Eigenvalues of ``factors[-1] @ ... @ factors[0]`` by the periodic QR algorithm, in log form.

    The formed product's eigenvalues where all are resolvable from it; else, for well-conditioned real 2 x 2 factors
    with moduli far apart, the orthogonal iteration over every factor, compiled (:func:`sweep_2x2`; ``group`` and
    ``ratio_limit`` do not apply to it); else SLICOT's periodic Schur form (:func:`periodic_schur_spectrum`); else,
    or with ``method="iteration"`` (neither of the two before), the unshifted orthogonal iteration over the grouped
    factors (the parameters ``max_sweeps`` to ``group``).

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
    method : str, optional
        ``"auto"`` (as above) or ``"iteration"`` (the formed product where it suffices, else the orthogonal
        iteration over groups, never SLICOT nor the compiled 2 x 2 iteration: the second method of a cross-check).

    Returns
    -------
    ProductSpectrum
        Log-moduli and angles, with the determinant certificate.

    Raises
    ------
    ValueError
        ``factors`` is not a stack of square matrices, or contains NaN or inf, or ``method`` is unknown.
    """
    F = np.asarray(factors, dtype=float)
    if F.ndim != 3 or F.shape[1] != F.shape[2] or F.shape[0] < 1:
        raise ValueError(f"factors must have shape (N, d, d), got {F.shape}")
    if not np.all(np.isfinite(F)):
        raise ValueError("factors contain NaN or inf")
    if method not in ("auto", "iteration"):
        raise ValueError(f"method must be 'auto' or 'iteration', got {method!r}")
    if F.shape[1] == 1:  # scalar factors: the one multiplier is their product, its log-modulus their logs' sum
        with np.errstate(divide="ignore"):  # a zero factor: -inf
            log_abs = np.log(np.abs(F[:, 0, 0]))
        log_mod = np.array([math.fsum(log_abs)]) if np.all(np.isfinite(log_abs)) else np.array([-np.inf])
        angle = np.array([np.pi if np.count_nonzero(F[:, 0, 0] < 0) % 2 else 0.0])
        return ProductSpectrum(log_mod, angle, (0,), 0, _determinant_error(log_mod, log_abs), "formed product")
    log_det = np.linalg.slogdet(F)[1]
    direct, eigen, M = _formed_product(F, log_det)
    out = _product_routes(F, log_det, direct, eigen, method, max_sweeps, tol, ratio_limit, group)
    return out if M is None else replace(out, product=M)


def _product_routes(F: np.ndarray, log_det: np.ndarray, direct, eigen, method: str, max_sweeps: int, tol: float,
                    ratio_limit: float, group: bool) -> ProductSpectrum:
    """:func:`product_eigenvalues` for factors of dimension at least 2 once the product is formed (``direct``,
    ``eigen``: :func:`_formed_product`'s): its spectrum, the compiled 2 x 2 iteration, SLICOT's periodic Schur form or
    the orthogonal iteration, whichever applies first with its certificate passing (else the best of them)."""
    if direct is not None and direct.determinant_error <= SCHUR_DETERMINANT_LIMIT:  # else lost to rounding: below
        return direct
    fast = _two_by_two(F, log_det, eigen, max_sweeps, tol) if method == "auto" else None
    if fast is not None:
        return fast
    start = None if eigen is None else _dominant_start(*eigen[:2])
    schur = _periodic_schur(F, log_det) if method == "auto" else None
    if schur is not None and schur.determinant_error <= SCHUR_DETERMINANT_LIMIT:
        return schur
    iterated = _orthogonal_iteration(F, log_det, max_sweeps, tol, ratio_limit, group, start)
    if start is not None and iterated.determinant_error > SCHUR_DETERMINANT_LIMIT:
        # a second chance from the identity: on hard products (non-normal factors whose couplings level off near
        # tol) either start may stall, which one at random under 1e-14 perturbations of the factors
        plain = _orthogonal_iteration(F, log_det, max_sweeps, tol, ratio_limit, group)
        iterated = plain if plain.determinant_error < iterated.determinant_error else iterated
    if schur is not None and schur.determinant_error < iterated.determinant_error:
        return schur
    return iterated


#: The largest entry, relative to the factor's, that the periodic Schur form of SLICOT may leave out of ``Z_j^T A_j
#: Z_{j+1}`` below its (quasi-)triangle (the orthogonal iteration runs where it is more). Measured: 1.2e-15 to
#: 1.7e-15 on the ring's Hamiltonian and Floquet products of ``benchmarks/scaling.py`` at n = 32, 1.7e-13 on one of
#: them (refused), 1e-12 to 5e-12 on the mass-spring's (refused), 3e-9 on a random product where MB03WD deflated
#: too early; beyond spreads of about e^110 its ``T`` and ``Z`` disagree altogether. An independent review measured
#: accepted spectra up to 10x less accurate than the iteration's at the earlier limit 1e-12 (against mpmath).
SCHUR_RESIDUAL_LIMIT = 1e-13

#: The determinant certificate above which the periodic Schur route is checked against the orthogonal iteration,
#: and the iteration from the formed product's eigenvectors against the one from the identity (the better one is
#: returned); all are at 1e-15 to 1e-12 on the paper's and the scaling benchmark's products, while
#: :data:`orbitlib.core.monodromy.ACCURACY` accepts 1e-8.
SCHUR_DETERMINANT_LIMIT = 1e-10


def periodic_schur_spectrum(factors) -> ProductSpectrum:
    """Eigenvalues of ``factors[-1] @ ... @ factors[0]`` from SLICOT's periodic Schur form, in log form: the
    multipliers of a monodromy given by its segments (those of ``M_Ham`` that Proposition 1 splits into pairs).

    ``MB03VD`` reduces the product to periodic Hessenberg form and ``MB03WD`` runs the periodic QR algorithm with
    shifts on it: ``Z_j^T A_j Z_{j+1} = T_j`` with ``T_1`` quasi-triangular and the others triangular (SLICOT's
    ``A_1 ... A_p`` is ``Phi_{N-1} ... Phi_0``). A real multiplier is ``prod_j T_j[i, i]``, taken as a sum of
    logarithms; a complex pair is the eigenvalue pair of the product of its ``2 x 2`` diagonal blocks, multiplied
    out with rescaling. Both are read off ``R_j = Z_j^T A_j Z_{j+1}`` recomputed from SLICOT's ``Z_j``, accepted
    where its entries below the Schur form's pattern are at rounding level (:data:`SCHUR_RESIDUAL_LIMIT`).

    Parameters
    ----------
    factors : array_like
        ``(N, d, d)``: the factors in the order they act (``Phi_0`` first).

    Returns
    -------
    ProductSpectrum
        Log-moduli, angles and the determinant certificate (``method="periodic Schur"``).

    Raises
    ------
    ValueError
        ``factors`` is not a stack of finite square matrices.
    MultiplierAccuracyError
        SLICOT's periodic QR algorithm did not converge, or its Schur form leaves more than
        :data:`SCHUR_RESIDUAL_LIMIT` of a factor out (it deflated too early).
    """
    F = np.asarray(factors, dtype=float)
    if F.ndim != 3 or F.shape[1] != F.shape[2] or F.shape[0] < 1 or not np.all(np.isfinite(F)):
        raise ValueError(f"factors must be a finite (N, d, d) stack, got shape {F.shape}")
    out = _periodic_schur(F, np.linalg.slogdet(F)[1])
    if out is None:
        raise MultiplierAccuracyError("SLICOT's periodic Schur form (MB03WD) did not converge on these factors, or "
                                      "left more than SCHUR_RESIDUAL_LIMIT of a factor out of it; "
                                      "product_eigenvalues() falls back to the orthogonal iteration there")
    return out


def _periodic_schur(F: np.ndarray, log_det: np.ndarray) -> ProductSpectrum | None:
    """The spectrum from SLICOT's periodic Schur form, or None where SLICOT reports a failure."""
    p, d = F.shape[0], F.shape[1]
    A = np.array(F[::-1].transpose(1, 2, 0), order="F")  # A[:, :, j] = A_{j+1}: the last factor first
    with warnings.catch_warnings():
        warnings.simplefilter("error", SlycotResultWarning)  # a warning, should a version issue one, is a failure too
        try:
            H, tau = slycot.mb03vd(d, 1, d, A.copy(order="F"))
            Q = slycot.mb03vy(d, 1, d, H.copy(order="F"), tau)
            H[:, :, 0] = np.triu(H[:, :, 0], -1)  # drop the stored reflectors: Hessenberg H_1, triangular H_j
            H[:, :, 1:] = np.triu(H[:, :, 1:].transpose(2, 0, 1)).transpose(1, 2, 0)
            T, Z, _ = slycot.mb03wd("S", "V", d, 1, d, 1, d, np.asfortranarray(H), Q)
        except (SlycotError, SlycotResultWarning, ValueError):  # MB03WD's INFO > 0 (no convergence): SlycotError
            return None
    T, Z = np.asarray(T), np.asarray(Z)
    if not (np.all(np.isfinite(T)) and np.all(np.isfinite(Z))):
        return None
    # MB03WD deflates on the product's scale: it may zero a subdiagonal entry of T_1 that is 1e-9 of |A_1| (measured),
    # which moves the small multipliers by as much. The similarity is therefore recomputed, R_j = Z_j^T A_j Z_{j+1},
    # and accepted only where what the Schur form leaves out of it is at rounding level.
    Zs = Z.transpose(2, 0, 1)
    R = np.swapaxes(Zs, 1, 2) @ A.transpose(2, 0, 1) @ np.roll(Zs, -1, axis=0)
    sub = np.diagonal(T[:, :, 0], -1).copy()  # T_1's subdiagonal: nonzero at a complex pair's 2 x 2 block
    pattern = np.tril(np.ones((d, d), dtype=bool), -1)[None].repeat(p, axis=0)
    pattern[0][np.arange(1, d), np.arange(d - 1)] = sub == 0.0  # T_1's 2 x 2 blocks are part of the form
    left_out = np.max(np.where(pattern, np.abs(R), 0.0), axis=(1, 2), initial=0.0)
    if np.any(left_out > SCHUR_RESIDUAL_LIMIT * np.max(np.abs(A), axis=(0, 1))):  # each factor against its own size
        return None
    T = R.transpose(1, 2, 0)
    diag = np.diagonal(T, axis1=0, axis2=1)  # (p, d): T_j[i, i]
    log_mod, angle, sizes = [], [], []
    i = 0
    while i < d:
        if i + 1 < d and sub[i] != 0.0:
            blocks = T[i:i + 2, i:i + 2, ::-1].transpose(2, 0, 1)  # T_p first: their product is T_1 ... T_p
            lm, an = _block_eigenvalues(np.eye(2), blocks)
            log_mod += lm
            angle += an
            sizes.append(2)
            i += 2
        else:
            with np.errstate(divide="ignore"):
                log_mod.append(float(np.sum(np.log(np.abs(diag[:, i])))))
            angle.append(0.0 if np.count_nonzero(diag[:, i] < 0) % 2 == 0 else np.pi)
            sizes.append(1)
            i += 1
    log_mod, angle = np.array(log_mod), np.array(angle)
    if not np.all(np.isfinite(log_mod)):
        return None
    order = np.argsort(-log_mod, kind="stable")
    return ProductSpectrum(log_mod[order], angle[order], tuple(sizes), 0, _determinant_error(log_mod, log_det),
                           "periodic Schur")


def _rescaled_product(blocks: np.ndarray) -> tuple[np.ndarray, float]:
    """``blocks[-1] @ ... @ blocks[0]`` as ``(acc, log_scale)``, the product being ``exp(log_scale) acc``: pairwise,
    every partial product divided by its largest entry (no over- or underflow for any number of factors)."""
    X = np.array(blocks, dtype=float)
    scale = np.max(np.abs(X), axis=(1, 2))
    scale[~(scale > 0)] = 1.0
    X /= scale[:, None, None]  # every factor's entries at most 1 before any product
    logs = np.log(scale)
    while X.shape[0] > 1:
        half = X.shape[0] // 2
        pairs = X[1:2 * half:2] @ X[0:2 * half:2]  # each later block times the one before it
        plog = logs[1:2 * half:2] + logs[0:2 * half:2]
        scale = np.max(np.abs(pairs), axis=(1, 2))
        scale[~(scale > 0)] = 1.0
        pairs /= scale[:, None, None]
        plog += np.log(scale)
        X = np.concatenate([pairs, X[2 * half:]]) if X.shape[0] % 2 else pairs
        logs = np.r_[plog, logs[2 * half:]] if logs.shape[0] % 2 else plog
    return X[0], float(logs[0])


def _orthogonal_iteration(F: np.ndarray, log_det: np.ndarray, max_sweeps: int, tol: float, ratio_limit: float,
                          group: bool, start: np.ndarray | None = None) -> ProductSpectrum:
    """The unshifted periodic QR iteration over the (grouped) factors, to the block-diagonal periodic Schur form, from
    the orthonormal ``start`` (:func:`_formed_product`'s; None: the identity)."""
    grouped = group_factors(F) if group else None
    if group:
        F = grouped
    d = F.shape[1]
    Q0 = np.eye(d) if start is None else start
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
            with np.errstate(divide="ignore"):  # a singular factor's zero: -inf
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
    return ProductSpectrum(log_mod[order], angle[order], tuple(sizes), sweeps, err, "orthogonal iteration", grouped)


def ordered_product(factors: np.ndarray) -> np.ndarray:
    """``factors[-1] @ ... @ factors[0]`` by pairwise batched products (``log2 N`` numpy calls instead of ``N``).

    Parameters
    ----------
    factors : numpy.ndarray
        ``(N, d, d)``, ``N >= 1``, in the order they act (real or complex).

    Returns
    -------
    numpy.ndarray
        The product, ``(d, d)``: a new array (for one factor, a copy of it, not a view of ``factors``).

    Raises
    ------
    ValueError
        ``factors`` is not a nonempty stack of square matrices.
    """
    X = np.asarray(factors)
    X = X.astype(np.result_type(X.dtype, float), copy=False)
    if X.ndim != 3 or X.shape[0] == 0 or X.shape[1] != X.shape[2]:
        raise ValueError(f"ordered_product needs a nonempty (N, d, d) stack of square matrices, got shape {X.shape}")
    single = X.shape[0] == 1  # X[0] would be a view of the caller's array (ProductSpectrum.product keeps it)
    while X.shape[0] > 1:
        half = X.shape[0] // 2
        pairs = X[1:2 * half:2] @ X[0:2 * half:2]  # each later factor times the one before it
        X = np.concatenate([pairs, X[2 * half:]]) if X.shape[0] % 2 else pairs
    return X[0].copy() if single else X[0]


def _formed_product(F: np.ndarray, log_det: np.ndarray, margin: float = 1e-4):
    """``(spectrum, (lam, V, |M|_2), M)``: the spectrum from the formed product when every eigenvalue is resolvable
    from it (``|lambda_min| > margin |M|``, so the absolute error ``eps |M|`` is at most ``eps / margin`` relative;
    else None), and its eigenvalues, eigenvectors and 2-norm: the start of the iterations (:func:`_dominant_start`:
    accurate from ``M`` for its resolvable eigenvalues, on the mass-spring's 65 segments 1 sweep instead of 5) and the
    2 x 2 iteration's rounding floor (:data:`FLOOR_2X2`), and ``M`` itself; ``(None, None, None)`` where the
    product's entries leave the normal range of a double (a subnormal product of ordinary factors, 7e-322, gave
    log-moduli 10 off: review) or LAPACK fails on it."""
    with np.errstate(over="ignore", invalid="ignore", under="ignore"):
        M = ordered_product(F)
        top = np.max(np.abs(M))
    if not _in_normal_range(top):
        return None, None, None
    try:
        lam, V = np.linalg.eig(M)
    except np.linalg.LinAlgError:
        return None, None, None
    norm = float(np.linalg.svd(M, compute_uv=False)[0])  # |M|_2
    if np.min(np.abs(lam)) > margin * norm:
        log_mod = np.log(np.abs(lam))
        order = np.argsort(-log_mod, kind="stable")
        return ProductSpectrum(log_mod[order], np.angle(lam)[order], (0,), 0, _determinant_error(log_mod, log_det),
                               "formed product"), (lam, V, norm), M
    return None, (lam, V, norm), M


def _dominant_start(lam: np.ndarray, V: np.ndarray) -> np.ndarray | None:
    """The orthonormalized eigenvectors by decreasing ``|lam|`` (a complex pair as its real and imaginary parts), or
    None where they are not finite or do not span the space."""
    cols = []
    for i in np.argsort(-np.abs(lam), kind="stable"):
        if lam[i].imag == 0.0:
            cols.append(V[:, i].real)
        elif lam[i].imag > 0.0:  # LAPACK returns exact conjugate pairs: the one with negative part adds nothing
            cols += [V[:, i].real, V[:, i].imag]
    if len(cols) != V.shape[0] or not np.all(np.isfinite(cols)):
        return None
    Q, R = np.linalg.qr(np.column_stack(cols))
    d = np.abs(np.diag(R))
    return Q if np.min(d) > 1e-8 * np.max(d) else None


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
    """Eigenvalues of ``Zb @ Rb[-1] @ ... @ Rb[0]``, the product rescaled as it is formed (:func:`_rescaled_product`),
    in log form."""
    acc, log_scale = _rescaled_product(Rb)
    lam = np.linalg.eigvals(Zb @ acc)
    with np.errstate(divide="ignore"):
        lm = np.log(np.abs(lam)) + log_scale
    return lm.tolist(), np.angle(lam).tolist()
