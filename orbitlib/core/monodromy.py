"""Monodromy of the linearized Hamiltonian system along Gamma_0 (Lemma 3.2, Proposition 3.2).

``DPhi_H(T, (x0, 0))`` is the monodromy of ``calH(t)`` (eq. lin_hamiltoniansys); after the reordering it has
the block-triangular form of eq. (FundamentalMatrix) with ``M_Ham(T, 0)`` in the lower right block, so its
multipliers are ``{1, 1}`` and those of ``M_Ham`` in reciprocal pairs. Both matrices are computed by
segment-wise integration (multiple shooting) with CVODES.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .floquet import MultiplierSplit, split_multipliers, symplecticity_error
from .integrate import DEFAULT_RTOL, segment_transition_matrices
from .linearization import LinearizationAlongOrbit, reorder_permutation

__all__ = ["MonodromyResult", "monodromy"]


@dataclass(frozen=True)
class MonodromyResult:
    """Monodromy matrices along Gamma_0 and the structure claimed by Lemma 3.2 and Proposition 3.2.

    Attributes
    ----------
    full:
        ``DPhi_H(T, (x0, 0))`` in the order ``(x0, xa, p0, pa)`` (``2n x 2n``).
    reordered:
        The same in the order ``(x0, p0, xa, pa)`` (eq. FundamentalMatrix).
    M_Ham:
        ``M_Ham(T, 0)``, integrated separately from ``Ham(t)``.
    multipliers:
        Reciprocal-pair split of the multipliers of ``M_Ham`` (structured small ones = ``1/large``).
    eigenvalues_full:
        Eigenvalues of ``full`` as computed directly.
    block_triangular_error:
        Max deviation of ``reordered`` from the form of eq. (FundamentalMatrix): zeros below the leading
        ``2 x 2`` block's first column and in the ``p0`` row, ones on its diagonal.
    block_consistency_error:
        ``max |reordered[2:, 2:] - M_Ham|`` (Lemma 3.2: the lower right block is ``M_Ham``).
    trivial_multiplier_error:
        Distance of the two trivial multipliers of ``full`` from 1 (Proposition 3.2: multiplicity 2).
    symplecticity_error, symplecticity_error_Ham:
        ``max |M^T J M - J|`` for ``full`` and ``M_Ham``.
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

    @property
    def structured_eigenvalues(self) -> np.ndarray:
        """``{1, 1}`` followed by the unstable multipliers of ``M_Ham`` and their reciprocals."""
        return np.concatenate([[1.0, 1.0], self.multipliers.unstable, self.multipliers.stable])


def monodromy(lin: LinearizationAlongOrbit, *, segments: int = 32, rtol: float = DEFAULT_RTOL,
              phase: float = 0.0) -> MonodromyResult:
    """``DPhi_H(T, (phase, 0))`` and ``M_Ham(T, 0)`` by segment-wise integration, with structure checks.

    Computes eq. (FundamentalMatrix) of Lemma 3.2 and the multiplier structure of Proposition 3.2.
    """
    n = lin.n
    T = lin.period
    full = segment_transition_matrices(lin.calH_fn, T, segments, rtol=rtol, t_start=phase).monodromy()
    lq = lin.periodic_lq()
    M_Ham = segment_transition_matrices(lq.Ham_fn, T, segments, rtol=rtol, t_start=phase).monodromy()
    S = reorder_permutation(n)
    re = S @ full @ S.T
    scale = max(1.0, float(np.max(np.abs(re))))
    tri = max(float(np.max(np.abs(re[1:, 0]))), float(np.max(np.abs(re[1, 2:]))),
              abs(re[0, 0] - 1.0), abs(re[1, 1] - 1.0)) / scale
    consist = float(np.max(np.abs(re[2:, 2:] - M_Ham))) / scale
    eig = np.linalg.eigvals(full)
    # the two multipliers closest to 1
    trivial = np.sort(np.abs(eig - 1.0))[:2]
    return MonodromyResult(
        phase=float(phase), period=T, full=full, reordered=re, M_Ham=M_Ham, multipliers=split_multipliers(M_Ham),
        eigenvalues_full=eig, block_triangular_error=tri, block_consistency_error=consist,
        trivial_multiplier_error=float(trivial.max()), symplecticity_error=symplecticity_error(full),
        symplecticity_error_Ham=symplecticity_error(M_Ham), segments=segments)
