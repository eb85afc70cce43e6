"""Floquet multipliers of symplectic monodromy matrices: reciprocal pairs and stable subspaces.

For a Hamiltonian ``Ham(t)`` (eq. simplectic_diff) the monodromy ``M`` is symplectic, so its multipliers
come in pairs ``lambda, 1/lambda`` (proof of Proposition 3.2). The small multipliers of a matrix with large
entries lose relative accuracy when computed directly (absolute error ``~ eps |M|``), so the structured
values take them as reciprocals of the large ones.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

__all__ = ["MultiplierSplit", "split_multipliers", "stable_subspace", "symplectic_J", "symplecticity_error"]

#: Multipliers with ``| |lambda| - 1 | < UNIT_CIRCLE_TOL`` count as lying on the unit circle.
UNIT_CIRCLE_TOL = 1e-7


def symplectic_J(k: int) -> np.ndarray:
    """``J = [[0, I], [-I, 0]]`` of size ``2k``."""
    return np.block([[np.zeros((k, k)), np.eye(k)], [-np.eye(k), np.zeros((k, k))]])


def symplecticity_error(M: np.ndarray) -> float:
    """``max |M^T J M - J|`` (zero for a symplectic matrix)."""
    k = M.shape[0] // 2
    J = symplectic_J(k)
    return float(np.max(np.abs(M.T @ J @ M - J)))


@dataclass(frozen=True)
class MultiplierSplit:
    """Multipliers of a ``2k x 2k`` symplectic matrix split by the unit circle.

    Attributes
    ----------
    direct:
        All eigenvalues as computed from the matrix.
    unstable:
        The ``k`` multipliers outside the unit circle (sorted by decreasing modulus).
    stable:
        Their reciprocals ``1/lambda`` (the structured stable multipliers).
    stable_direct:
        The directly computed multipliers inside the unit circle, matched to ``stable``.
    on_unit_circle:
        Multipliers with ``| |lambda| - 1 | < UNIT_CIRCLE_TOL`` (Proposition A.2 needs none).
    reciprocal_pair_error:
        ``max |lambda_s lambda_u - 1|`` over matched direct pairs.
    """

    direct: np.ndarray
    unstable: np.ndarray
    stable: np.ndarray
    stable_direct: np.ndarray
    on_unit_circle: np.ndarray
    reciprocal_pair_error: float

    @property
    def hyperbolic(self) -> bool:
        """No multiplier on the unit circle."""
        return self.on_unit_circle.size == 0


def split_multipliers(M: np.ndarray) -> MultiplierSplit:
    """Split the eigenvalues of a symplectic ``M`` into reciprocal pairs (proof of Proposition 3.2)."""
    lam = np.linalg.eigvals(M)
    k = M.shape[0] // 2
    mod = np.abs(lam)
    on = lam[np.abs(mod - 1.0) < UNIT_CIRCLE_TOL]
    order = np.argsort(-mod)
    unstable = lam[order[:k]]
    small = lam[order[k:]]
    if on.size:
        return MultiplierSplit(lam, unstable, 1.0 / unstable, small, on, float("nan"))
    stable = 1.0 / unstable
    # match each structured stable multiplier with the closest direct one
    remaining = list(small)
    matched = []
    for s in stable:
        j = int(np.argmin([abs(r - s) for r in remaining]))
        matched.append(remaining.pop(j))
    matched = np.array(matched)
    pair_err = float(np.max(np.abs(matched * unstable - 1.0))) if k else 0.0
    return MultiplierSplit(lam, unstable, stable, matched, on, pair_err)


def stable_subspace(M: np.ndarray, k: int) -> np.ndarray:
    """Orthonormal basis (``2k x k``) of the invariant subspace of ``M`` for multipliers inside the unit circle.

    Computed by the ordered real Schur form; raises ``ValueError`` if there are not exactly ``k`` of them.
    """
    T, Z, sdim = sla.schur(M, output="real", sort=lambda re, im: re * re + im * im < 1.0)
    if sdim != k:
        raise ValueError(f"expected {k} multipliers inside the unit circle, found {sdim}")
    return Z[:, :k]
