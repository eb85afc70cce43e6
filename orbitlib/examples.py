"""Systems the paper does not treat: a gallery for tests, notebooks and the command line.

* :func:`rayleigh_system`: the Rayleigh oscillator (a stable limit cycle, numerically computed Hale frame);
* :func:`hopf_unstable_direction_system` and :func:`hopf3_problem`: a 3-state system with a stable planar limit
  cycle and an open-loop unstable, controllable third direction (closed-form Hale frame).

The paper's own examples (mass-spring, satellite) are in :mod:`orbitlib.paper.systems`.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .core.problem import OrbitalProblem, QuadraticCost
from .core.system import ControlSystem, TransverseSystem

__all__ = ["rayleigh_system", "hopf_unstable_direction_system", "hopf3_problem"]

TWO_PI = 2.0 * np.pi


# --- systems the paper does not treat ------------------------------------------------------------------
def rayleigh_system(mu: float = 1.0) -> ControlSystem:
    """Rayleigh oscillator ``z1' = z2``, ``z2' = -z1 + mu (1 - z2^2) z2 + u`` (stable limit cycle)."""
    return ControlSystem(lambda z: [z[1], -z[0] + mu * (1 - z[1] ** 2) * z[1]], lambda z: [[0.0], [1.0]], 2, 1,
                         f"Rayleigh (mu={mu:g})")


def hopf_unstable_direction_system(a: float = 0.3, c: float = 0.5) -> ControlSystem:
    """A 3-state system with a stable planar limit cycle and an open-loop unstable, controllable third direction.

    ``z1' = z1 - z2 - z1 r2``, ``z2' = z1 + z2 - z2 r2``, ``z3' = a z3 + c z1 z3 + u`` with
    ``r2 = z1^2 + z2^2``: the unit circle in ``z3 = 0`` is a periodic orbit (period ``2 pi``) whose
    Floquet multiplier along ``z3`` is ``exp(2 pi a) > 1``; the input acts on ``z3`` only.
    """
    return ControlSystem(
        lambda z: [z[0] - z[1] - z[0] * (z[0] ** 2 + z[1] ** 2), z[0] + z[1] - z[1] * (z[0] ** 2 + z[1] ** 2),
                   a * z[2] + c * z[0] * z[2]],
        lambda z: [[0.0], [0.0], [1.0]], 3, 1, f"Hopf + unstable direction (a={a:g})")


def _hopf3_psi(x):
    """Hale's frame along the unit circle in closed form: ``z = gamma(x0) + Z(x0) xa``, ``gamma = (cos, sin, 0)``,
    ``Z = [(cos, sin, 0), (0, 0, 1)]`` (orthonormal, normal to ``gamma' = (-sin, cos, 0)``, ``2 pi``-periodic)."""
    return [(1 + x[1]) * ca.cos(x[0]), (1 + x[1]) * ca.sin(x[0]), x[2]]


def hopf3_problem(a: float = 0.3, c: float = 0.5, Q=None, R=None) -> OrbitalProblem:
    """The 3-state system of :func:`hopf_unstable_direction_system` in Hale's frame (closed form), ``Q = I``, ``R = 1``.

    Transverse coordinates: ``x1 = r - 1`` (the attracting radial direction) and ``x2 = z3`` (open-loop unstable,
    multiplier ``exp(2 pi a)``, controlled): stabilizable, and a system the paper does not treat.
    """
    system = TransverseSystem.from_embedding(
        hopf_unstable_direction_system(a, c), _hopf3_psi, TWO_PI, name=f"Hopf + unstable direction (a={a:g})",
        source="z = gamma(x0) + Z(x0) xa along the unit circle (Hale's frame in closed form)")
    return OrbitalProblem(system, QuadraticCost(np.eye(2) if Q is None else Q, [[1.0]] if R is None else R),
                          f"Hopf + unstable direction (a={a:g}, n = 3)")
