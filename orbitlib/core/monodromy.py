"""Monodromy of the linearized Hamiltonian system along Gamma_0 (Lemma 3, Proposition 1).

``DPhi_H(T, (x0, 0))`` is the monodromy of ``calH(t)`` (eq. (8) [lin_hamiltoniansys]); after the reordering it has
the block-triangular form of eq. (10) [FundamentalMatrix] with ``M_Ham(T, 0)`` in the lower right block, so its
multipliers are ``{1, 1}`` and those of ``M_Ham`` in reciprocal pairs. Both are computed by segment-wise
integration (multiple shooting) with CVODES, and every claim is checked on the segments, without forming a product
whose entries may span many decades: the multipliers by the periodic QR iteration
(:mod:`orbitlib.core.periodic_qr`), symplecticity and the block structure segment by segment (relative to each
segment's size), the trivial multipliers as products of the segments' diagonal entries in log form.
:func:`monodromy` returns a result only when these certificates hold (:data:`ACCURACY`), otherwise it raises
:class:`~orbitlib.errors.MultiplierAccuracyError`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import MultiplierAccuracyError
from .checks import positive_float, positive_int, require_instance
from .floquet import MultiplierSplit, multipliers, segment_symplecticity_error, split_multipliers
from .integrate import DEFAULT_RTOL, segment_transition_matrices
from .linearization import LinearizationAlongOrbit, reorder_permutation
from .warp import segments_for_growth

__all__ = ["MonodromyResult", "monodromy", "ACCURACY", "accuracy_bounds"]

#: The certificates a monodromy must meet at the default CVODES tolerance ``rtol = 1e-12``, namely reciprocal pairs
#: ``|lambda_u lambda_s - 1|``, the trivial multipliers ``|mu - 1|``, the segments' relative symplecticity and
#: block-triangular defects, and the determinant check of the periodic QR iteration; a looser ``rtol`` loosens them
#: in proportion (:func:`accuracy_bounds`).
ACCURACY = {"reciprocal_pair": 1e-8, "trivial": 1e-6, "symplecticity": 1e-8, "block": 1e-8, "determinant": 1e-8}


def accuracy_bounds(rtol: float = DEFAULT_RTOL) -> dict:
    """:data:`ACCURACY` scaled to the integration tolerance: the bounds grow with ``rtol / 1e-12`` (never below the
    defaults).

    Parameters
    ----------
    rtol : float, optional
        CVODES relative tolerance of the segments.

    Returns
    -------
    dict
        ``{name: bound}``.
    """
    scale = max(1.0, rtol / DEFAULT_RTOL)
    return {k: v * scale for k, v in ACCURACY.items()}


@dataclass(frozen=True)
class MonodromyResult:
    """Monodromy matrices along Gamma_0 and the structure claimed by Lemma 3 and Proposition 1.

    Attributes
    ----------
    phase : float
        The phase the monodromy starts from.
    period : float
        ``T``.
    full : numpy.ndarray
        ``DPhi_H(T, (x0, 0))`` in the order ``(x0, xa, p0, pa)`` (``2n x 2n``), the formed product (informative;
        its small entries are not accurate when the multipliers span many decades).
    reordered : numpy.ndarray
        The same in the order ``(x0, p0, xa, pa)`` (eq. (10) [FundamentalMatrix]).
    M_Ham : numpy.ndarray
        ``M_Ham(T, 0)``, integrated separately from ``Ham(t)`` (formed product, informative).
    multipliers : MultiplierSplit
        Reciprocal-pair split of the multipliers of ``M_Ham`` (periodic QR over its segments).
    eigenvalues_full : numpy.ndarray
        The multipliers of ``DPhi_H(T)`` (periodic QR over its segments).
    block_triangular_error : float
        Largest deviation of a reordered segment matrix from the form of eq. (10) [FundamentalMatrix] (zeros below the
        leading ``2 x 2`` block's first column and in the ``p0`` row, ones on its diagonal), relative to its size.
    block_consistency_error : float
        Largest ``|reordered segment[2:, 2:] - M_Ham segment|`` relative to its size (Lemma 3).
    trivial_multiplier_error : float
        ``|mu - 1|`` of the two trivial multipliers (Proposition 1: multiplicity 2), each the product of the
        segments' diagonal entries of the ``(x0, p0)`` block.
    symplecticity_error, symplecticity_error_Ham : float
        Largest ``|Phi_j^T J Phi_j - J| / |Phi_j|^2`` over the segments of ``DPhi_H`` and of ``M_Ham``.
    segments : int
        Number of segments.
    rtol : float
        CVODES relative tolerance of the integrations.
    """

    phase: float
    period: float
    full: np.ndarray = field(repr=False)
    reordered: np.ndarray = field(repr=False)
    M_Ham: np.ndarray = field(repr=False)
    multipliers: MultiplierSplit
    eigenvalues_full: np.ndarray
    block_triangular_error: float
    block_consistency_error: float
    trivial_multiplier_error: float
    symplecticity_error: float
    symplecticity_error_Ham: float
    segments: int
    rtol: float = DEFAULT_RTOL

    @property
    def structured_eigenvalues(self) -> np.ndarray:
        """``{1, 1}`` followed by the unstable multipliers of ``M_Ham`` and their reciprocals."""
        return np.concatenate([[1.0, 1.0], self.multipliers.unstable, self.multipliers.stable])

    def certificate(self) -> dict:
        """The accuracy measures checked against :data:`ACCURACY` (the failing ones make :func:`monodromy` raise).

        Returns
        -------
        dict
            ``{name: (value, bound)}``.
        """
        b = accuracy_bounds(self.rtol)
        return {"reciprocal_pair": (self.multipliers.reciprocal_pair_error, b["reciprocal_pair"]),
                "trivial": (self.trivial_multiplier_error, b["trivial"]),
                "symplecticity": (max(self.symplecticity_error, self.symplecticity_error_Ham), b["symplecticity"]),
                "block": (max(self.block_triangular_error, self.block_consistency_error), b["block"]),
                "determinant": (self.multipliers.spectrum.determinant_error, b["determinant"])}


def _block_errors(full_segments: np.ndarray, ham_segments: np.ndarray, S: np.ndarray) -> tuple[float, float, float]:
    """Block-triangular and consistency defects per segment, and the trivial multipliers' error (log form)."""
    tri = consist = 0.0
    log_diag = np.zeros(2)
    for F, Hs in zip(full_segments, ham_segments):
        re = S @ F @ S.T
        scale = max(1.0, float(np.max(np.abs(re))))
        tri = max(tri, max(float(np.max(np.abs(re[1:, 0]))), float(np.max(np.abs(re[1, 2:])))) / scale)
        consist = max(consist, float(np.max(np.abs(re[2:, 2:] - Hs))) / scale)
        log_diag += np.log(np.abs(np.diag(re)[:2]))
        tri = max(tri, float(np.max(np.abs(np.diag(re)[:2] - 1.0))) / scale)
    trivial = float(np.max(np.abs(np.expm1(log_diag))))
    return tri, consist, trivial


def monodromy(lin: LinearizationAlongOrbit, *, segments: int = 32, rtol: float = DEFAULT_RTOL,
              phase: float = 0.0, check: bool = True) -> MonodromyResult:
    """``DPhi_H(T, (phase, 0))`` and ``M_Ham(T, 0)`` by segment-wise integration, with structure checks.

    Computes eq. (10) [FundamentalMatrix] of Lemma 3 and the multiplier structure of Proposition 1.

    Parameters
    ----------
    lin : LinearizationAlongOrbit
        ``calH(t)`` along Gamma_0 (eq. (8) [lin_hamiltoniansys]).
    segments : int, optional
        Number of segments of the period (raised where ``Ham(t)`` is fast: :func:`~orbitlib.core.warp.segments_for_growth`).
    rtol : float, optional
        CVODES relative tolerance.
    phase : float, optional
        Start phase.
    check : bool, optional
        Raise when a certificate of :data:`ACCURACY` fails (``False``: return the result anyway, for diagnosis).

    Returns
    -------
    MonodromyResult
        The matrices, the multipliers and their certificates.

    Raises
    ------
    MultiplierAccuracyError
        A certificate fails (reciprocal pairs, trivial multipliers, symplecticity, block structure, determinant):
        more segments or a tighter ``rtol`` may help; the error carries the certificate.
    InvalidSettingsError
        ``lin`` is not a linearization, or ``segments``, ``rtol`` are not positive.
    InvalidCostError
        The weights' scale makes the Hamiltonian too stiff to integrate over a period.
    InvalidSystemError
        ``Ham(t)`` is not finite at some phase (named).
    """
    require_instance(lin, LinearizationAlongOrbit, "lin", "monodromy")
    segments, rtol = positive_int(segments, "segments", "monodromy"), positive_float(rtol, "rtol", "monodromy")
    n = lin.n
    T = lin.period
    lq = lin.periodic_lq()
    segments = segments_for_growth(lq.Ham_fn, T, segments, profile=lq.growth_profile)  # fast parts: short segments
    lq.check_integrable(segments, "monodromy")
    tm_full = segment_transition_matrices(lin.calH_fn, T, segments, rtol=rtol, t_start=phase)
    tm_ham = segment_transition_matrices(lq.Ham_fn, T, segments, rtol=rtol, t_start=phase)
    S = reorder_permutation(n)
    with np.errstate(over="ignore", invalid="ignore"):
        full, M_Ham = tm_full.monodromy(), tm_ham.monodromy()
    tri, consist, trivial = _block_errors(tm_full.segments, tm_ham.segments, S)
    res = MonodromyResult(
        phase=float(phase), period=T, full=full, reordered=S @ full @ S.T, M_Ham=M_Ham,
        multipliers=split_multipliers(tm_ham), eigenvalues_full=multipliers(tm_full).values,
        block_triangular_error=tri, block_consistency_error=consist, trivial_multiplier_error=trivial,
        symplecticity_error=segment_symplecticity_error(tm_full), symplecticity_error_Ham=segment_symplecticity_error(tm_ham),
        segments=segments, rtol=rtol)
    cert = res.certificate()
    if not res.multipliers.hyperbolic:  # multipliers on the unit circle: no pairs to match (hypotheses report it)
        cert.pop("reciprocal_pair")
    failed = {k: v for k, v in cert.items() if not (np.isfinite(v[0]) and v[0] <= v[1])}
    if check and failed:
        raise MultiplierAccuracyError(
            "the monodromy's accuracy could not be certified: " + ", ".join(
                f"{k} error {v[0]:.2g} > {v[1]:g}" for k, v in failed.items())
            + f" (segments={segments}, rtol={rtol:g}); use more segments or a tighter rtol", res.certificate())
    return res
