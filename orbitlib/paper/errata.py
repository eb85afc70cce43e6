"""Systematic searches behind the errata page: which setting reproduces a printed number that the stated one does not.

Every function here computes; none returns a paper value. The paper's printed values enter only as the
reference that a candidate is compared against (read from :mod:`orbitlib.paper.registry`).
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from itertools import product

import numpy as np
import scipy.linalg as sla

__all__ = ["RiccatiCandidate", "satellite_riccati_candidates", "mass_spring_model_comparison"]


@dataclass(frozen=True)
class RiccatiCandidate:
    """One setting of the satellite's algebraic Riccati equation and its solution."""

    q_factor: Fraction
    r_factor: Fraction
    P: np.ndarray
    max_abs_deviation: float

    @property
    def description(self) -> str:
        """The setting in the paper's notation, the cost ``int (q/20) x1^2 + r u^2 dt``."""
        return (f"cost int {self.q_factor}*(1/20) x1^2 + {self.r_factor}*u^2 dt, i.e. Q = diag({float(self.q_factor) / 10:g}, 0), "
                f"R = {float(self.r_factor):g}")


def satellite_riccati_candidates(P_printed: np.ndarray, factors=(Fraction(1, 4), Fraction(1, 2), Fraction(1),
                                                                  Fraction(2), Fraction(4))) -> list[RiccatiCandidate]:
    """Solve the satellite's ARE ``A^T P + P A - P Rbar P + Q = 0`` for the stated weights scaled by ``factors``.

    The stated setting is ``Q = diag(1/10, 0)``, ``R = 1`` (``Rbar = 1/2 B R^{-1} B^T``); candidates scale ``Q``
    and ``R`` by each pair of factors (a slip of a factor 2 in ``1/2 x^T Q x``, in ``Rbar`` or in ``V = 1/2 x^T P x``
    is among them). Sorted by the max deviation from ``P_printed``.

    Parameters
    ----------
    P_printed : numpy.ndarray
        The printed ``P``, shape ``(2, 2)``: the reference the candidates are compared against.
    factors : tuple of Fraction, optional
        The scale factors of ``Q`` and of ``R`` (every pair is tried; default 1/4, 1/2, 1, 2, 4).

    Returns
    -------
    list of RiccatiCandidate
        One candidate per pair of factors, the smallest ``max |P - P_printed|`` first.
    """
    A = np.array([[0.0, 1.0], [-1.0, 0.0]])
    B = np.array([[0.0], [1.0]])
    out = []
    for qf, rf in product(factors, factors):
        Q = np.diag([0.1 * float(qf), 0.0])
        R = np.array([[float(rf)]])
        P = sla.solve_continuous_are(A, B, Q, 2.0 * R)  # A^T P + P A - P (B (2R)^{-1} B^T) P + Q = 0
        out.append(RiccatiCandidate(qf, rf, P, float(np.max(np.abs(P - P_printed)))))
    return sorted(out, key=lambda c: c.max_abs_deviation)


def mass_spring_model_comparison() -> dict:
    """Multipliers of ``M_Ham`` for the mass-spring models: as printed, derived from the stated coordinates, Hale frame.

    Returns
    -------
    dict
        ``{"printed": ..., "derived": ..., "hale": ...}``, each a dict with the ``unstable`` and ``stable``
        multiplier (real parts), ``W00(0.7)`` and ``Rbar(0.7)`` (the blocks at ``t = 0.7``) and the full
        ``monodromy`` matrix.
    """
    from .systems import mass_spring_hale_problem, mass_spring_problem
    from ..core.hamiltonian import hamiltonian_system
    from ..core.linearization import linearize
    from ..core.monodromy import monodromy

    out = {}
    for label, problem in [("printed", mass_spring_problem("printed")), ("derived", mass_spring_problem("derived")),
                           ("hale", mass_spring_hale_problem())]:
        lin = linearize(hamiltonian_system(problem))
        mono = monodromy(lin)
        b = lin.blocks(0.7)
        out[label] = {"unstable": float(mono.multipliers.unstable[0].real), "stable": float(mono.multipliers.stable[0].real),
                      "W00(0.7)": b.W00, "Rbar(0.7)": float(b.Rbar[0, 0]), "monodromy": mono.full}
    return out
