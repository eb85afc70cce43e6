"""A gallery of systems the paper does not treat, with closed-form or numerically computed Hale frames.

* :func:`rayleigh_system`: the Rayleigh oscillator (a stable limit cycle, numerically computed Hale frame);
* :func:`van_der_pol_system`: the Van der Pol oscillator, the same in position form (``examples/vanderpol.py``);
* :func:`hopf_unstable_direction_system` and :func:`hopf3_problem`: a 3-state system with a stable planar limit
  cycle and an open-loop unstable, controllable third direction (closed-form Hale frame);
* :func:`hopf4_system` and :func:`hopf4_problem`: the same with a fourth, stable direction (n = 4);
* :func:`cubic_value_problem`: an n = 2 problem whose value function is known in closed form.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..core.problem import OrbitalProblem, QuadraticCost
from ..core.system import ControlSystem, TransverseSystem

__all__ = ["rayleigh_system", "van_der_pol_system", "hopf_unstable_direction_system", "hopf3_problem", "hopf4_system",
           "hopf4_problem", "cubic_value_problem"]

TWO_PI = 2.0 * np.pi


def rayleigh_system(mu: float = 1.0) -> ControlSystem:
    """Rayleigh oscillator ``z1' = z2``, ``z2' = -z1 + mu (1 - z2^2) z2 + u`` (stable limit cycle).

    Parameters
    ----------
    mu : float, optional
        The damping parameter (``mu > 0``: a stable limit cycle).

    Returns
    -------
    ControlSystem
        ``z' = f(z) + g(z) u`` with ``n = 2``, ``m = 1``.
    """
    return ControlSystem(lambda z: [z[1], -z[0] + mu * (1 - z[1] ** 2) * z[1]], lambda z: [[0.0], [1.0]], 2, 1,
                         f"Rayleigh (mu={mu:g})")


def van_der_pol_system(mu: float = 1.0) -> ControlSystem:
    """Van der Pol oscillator ``z1' = z2``, ``z2' = (1 - z1^2) mu z2 - z1 + u`` (its limit cycle passes near (2, 0)).

    Parameters
    ----------
    mu : float, optional
        The damping parameter (``mu > 0``: a stable limit cycle; the period is about 6.66 at ``mu = 1``).

    Returns
    -------
    ControlSystem
        ``z' = f(z) + g(z) u`` with ``n = 2``, ``m = 1``.
    """
    return ControlSystem(lambda z: [z[1], mu * (1 - z[0] ** 2) * z[1] - z[0]], lambda z: [[0.0], [1.0]], 2, 1,
                         f"Van der Pol (mu={mu:g})")


def hopf_unstable_direction_system(a: float = 0.3, c: float = 0.5) -> ControlSystem:
    """A 3-state system with a stable planar limit cycle and an open-loop unstable, controllable third direction.

    ``z1' = z1 - z2 - z1 r2``, ``z2' = z1 + z2 - z2 r2``, ``z3' = a z3 + c z1 z3 + u`` with
    ``r2 = z1^2 + z2^2``: the unit circle in ``z3 = 0`` is a periodic orbit (period ``2 pi``) whose
    Floquet multiplier along ``z3`` is ``exp(2 pi a) > 1``; the input acts on ``z3`` only.

    Parameters
    ----------
    a : float, optional
        The open-loop growth rate of ``z3`` on the orbit.
    c : float, optional
        The coupling of ``z3``'s rate to ``z1`` (a nonlinearity along the orbit).

    Returns
    -------
    ControlSystem
        ``z' = f(z) + g(z) u`` with ``n = 3``, ``m = 1``.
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

    Parameters
    ----------
    a, c : float, optional
        The parameters of :func:`hopf_unstable_direction_system`.
    Q : array_like or None, optional
        The state weight (``2 x 2``); None for ``I``.
    R : array_like or None, optional
        The input weight (``1 x 1``); None for ``1``.

    Returns
    -------
    OrbitalProblem
        The transverse system eq. (4) [controlSys_transformed] with its cost.
    """
    system = TransverseSystem.from_embedding(
        hopf_unstable_direction_system(a, c), _hopf3_psi, TWO_PI, name=f"Hopf + unstable direction (a={a:g})",
        source="z = gamma(x0) + Z(x0) xa along the unit circle (Hale's frame in closed form)")
    return OrbitalProblem(system, QuadraticCost(np.eye(2) if Q is None else Q, [[1.0]] if R is None else R),
                          f"Hopf + unstable direction (a={a:g}, n = 3)")


def hopf4_system(a: float = 0.3, c: float = 0.5, b: float = 0.5, d: float = 1.0, e: float = 0.3,
                 input_z4: float = 0.5) -> ControlSystem:
    """:func:`hopf_unstable_direction_system` with a fourth, open-loop stable direction coupled nonlinearly (n = 4).

    ``z1, z2`` as there (stable unit circle, period ``2 pi``), ``z3' = a z3 + c z1 z3 + u`` (unstable, controlled),
    ``z4' = -b z4 + d z3^2 + e z1 z4 + input_z4 u``; the unit circle in ``z3 = z4 = 0`` stays a periodic orbit.

    Parameters
    ----------
    a, c : float, optional
        The parameters of :func:`hopf_unstable_direction_system`.
    b : float, optional
        The decay rate of ``z4``.
    d : float, optional
        The quadratic forcing of ``z4`` by ``z3``.
    e : float, optional
        The coupling of ``z4``'s rate to ``z1``.
    input_z4 : float, optional
        How strongly the input acts on ``z4``.

    Returns
    -------
    ControlSystem
        ``z' = f(z) + g(z) u`` with ``n = 4``, ``m = 1``.
    """
    return ControlSystem(
        lambda z: [z[0] - z[1] - z[0] * (z[0] ** 2 + z[1] ** 2), z[0] + z[1] - z[1] * (z[0] ** 2 + z[1] ** 2),
                   a * z[2] + c * z[0] * z[2], -b * z[3] + d * z[2] ** 2 + e * z[0] * z[3]],
        lambda z: [[0.0], [0.0], [1.0], [input_z4]], 4, 1, f"Hopf + unstable + stable direction (a={a:g}, b={b:g})")


def _hopf4_psi(x):
    """Hale's frame in closed form for :func:`hopf4_system`: ``gamma = (cos, sin, 0, 0)``,
    ``Z = [(cos, sin, 0, 0), e3, e4]``."""
    return [(1 + x[1]) * ca.cos(x[0]), (1 + x[1]) * ca.sin(x[0]), x[2], x[3]]


def hopf4_problem(Q=None, R=None, **params) -> OrbitalProblem:
    """:func:`hopf4_system` in Hale's frame (closed form), ``Q = I_3``, ``R = 1``: a 4-state problem (``n - 1 = 3``).

    Parameters
    ----------
    Q : array_like or None, optional
        The state weight (``3 x 3``); None for ``I``.
    R : array_like or None, optional
        The input weight (``1 x 1``); None for ``1``.
    **params
        Keyword parameters of :func:`hopf4_system`.

    Returns
    -------
    OrbitalProblem
        The transverse system eq. (4) [controlSys_transformed] with its cost.
    """
    system = TransverseSystem.from_embedding(
        hopf4_system(**params), _hopf4_psi, TWO_PI, name="Hopf + unstable + stable direction (n = 4)",
        source="z = gamma(x0) + Z(x0) xa along the unit circle (Hale's frame in closed form)")
    return OrbitalProblem(system, QuadraticCost(np.eye(3) if Q is None else Q, [[1.0]] if R is None else R),
                          "Hopf + unstable + stable direction (n = 4)")


def cubic_value_problem(p_amp: float = 0.3, beta_amp: float = 0.5, q: float = 2.0) -> OrbitalProblem:
    """A scalar-transverse problem (n = 2) whose HJE solution is known in closed form (inverse optimality).

    With ``P(x0) = 1 + p_amp sin x0`` and ``beta(x0) = beta_amp cos x0``, the model ``x0' = 1``,
    ``x1' = x1 (1/4 (P + beta x1)^2 - q/2 - P'/2 - beta' x1 / 3) / (P + beta x1) + u``, cost ``Q = q``, ``R = 1``
    has ``V = 1/2 P(x0) x1^2 + 1/3 beta(x0) x1^3`` exactly (``H(x, dV/dx) = 0``, eq. (6) [HJE_newCordinate]);
    ``P`` is the stabilizing periodic Riccati solution, so the power series of the HJE solution is ``V_3 = beta x1^3 / 3`` and
    ``V_j = 0`` for ``j >= 4``. Valid for ``|x1| < (1 - p_amp) / beta_amp``.

    Parameters
    ----------
    p_amp : float, optional
        The amplitude of ``P(x0)``'s oscillation (``< 1``).
    beta_amp : float, optional
        The amplitude of the cubic coefficient ``beta(x0)``.
    q : float, optional
        The state weight ``Q = q``.

    Returns
    -------
    OrbitalProblem
        The transverse system (already in the paper's normal form) with its cost.
    """
    def drift(x):
        P = 1 + p_amp * ca.sin(x[0])
        dP = p_amp * ca.cos(x[0])
        beta = beta_amp * ca.cos(x[0])
        dbeta = -beta_amp * ca.sin(x[0])
        D = P + beta * x[1]
        return [1.0, x[1] * (0.25 * D ** 2 - 0.5 * q - 0.5 * dP - dbeta * x[1] / 3) / D]

    system = TransverseSystem.from_callables(2, 1, TWO_PI, drift, lambda x: [[0.0], [1.0]],
                                             name="cubic value function (closed form)",
                                             source="constructed so that V = P x1^2 / 2 + beta x1^3 / 3")
    return OrbitalProblem(system, QuadraticCost([[q]], [[1.0]]), "cubic value function (n = 2)")
