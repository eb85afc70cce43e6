"""The cart-pole (n = 4, m = 1, underactuated): its pendulum swinging at a chosen amplitude, an orbit of a conservative
system selected by its energy, momentum and centre of mass, and its lamination ``L`` (Proposition 3, disk-cached).

* :func:`cartpole_system`, :func:`cartpole_orbit` and :func:`cartpole_problem`: the plant, the orbit and Problem 1;
* :func:`cartpole_energy`, :func:`cartpole_momentum`, :func:`cartpole_center_of_mass`: the conserved quantities and
  the centre of mass that select the orbit;
* :func:`cartpole_lamination`: ``L`` inside the coordinates' domain.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..core.frame import hale_frame, transverse_system
from ..core.orbit import PeriodicOrbit, find_periodic_orbit
from ..core.problem import OrbitalProblem, QuadraticCost
from ..core.system import ControlSystem
from ..errors import InvalidSystemError
from .gallery import TWO_PI

__all__ = ["CARTPOLE_PARAMETERS", "cartpole_system", "cartpole_energy", "cartpole_momentum", "cartpole_center_of_mass",
           "cartpole_orbit", "cartpole_problem", "cartpole_lamination"]


#: The cart-pole of Barto, Sutton & Anderson (1983), "Neuronlike adaptive elements that can solve difficult learning
#: control problems", IEEE Trans. SMC 13(5): cart mass 1 kg, pole mass 0.1 kg, length 0.5 m, g = 9.8 m/s^2 (here
#: with the pole's mass at its end, the point-mass model of Tedrake's "Underactuated Robotics", ch. 3).
CARTPOLE_PARAMETERS = {"cart_mass": 1.0, "pole_mass": 0.1, "length": 0.5, "gravity": 9.8}


def _trig(z):
    return (ca.sin, ca.cos) if isinstance(z, (ca.SX, ca.MX, ca.DM)) else (np.sin, np.cos)


def cartpole_system(mass_ratio: float | None = None) -> ControlSystem:
    """The cart-pole in nondimensional form: ``z = (X, theta, X', theta')``, a force ``U`` on the cart (n = 4, m = 1).

    With the pole length ``l`` as the unit of length, ``sqrt(l / g)`` as the unit of time and ``m_c g`` as the unit
    of force (``x = l X``, ``t = sqrt(l / g) tau``, ``F = m_c g U``), the point-mass cart-pole
    (``theta = 0`` hanging down) is, with ``mu = m_p / m_c`` and ``d = 1 + mu sin^2 theta``,

    ``X'' = (U + mu sin theta (theta'^2 + cos theta)) / d``,
    ``theta'' = (-U cos theta - mu theta'^2 sin theta cos theta - (1 + mu) sin theta) / d``.

    Unforced, it conserves :func:`cartpole_energy` and :func:`cartpole_momentum`, and the centre of mass
    (:func:`cartpole_center_of_mass`) moves uniformly: its periodic orbits (the pendulum swinging, the cart
    rocking against it) come in a three-parameter family, and the input is a single force (underactuated).

    Parameters
    ----------
    mass_ratio : float or None, optional
        ``mu = m_p / m_c``; None for the parameters of :data:`CARTPOLE_PARAMETERS` (``0.1``).

    Returns
    -------
    ControlSystem
        ``z' = f(z) + g(z) U``.

    Raises
    ------
    InvalidSystemError
        The mass ratio is not positive.
    """
    mu = _mass_ratio(mass_ratio)

    def drift(z):
        s, c = ca.sin(z[1]), ca.cos(z[1])
        d = 1 + mu * s ** 2
        return [z[2], z[3], mu * s * (z[3] ** 2 + c) / d, (-mu * z[3] ** 2 * s * c - (1 + mu) * s) / d]

    def input_field(z):
        s, c = ca.sin(z[1]), ca.cos(z[1])
        d = 1 + mu * s ** 2
        return [[0.0], [0.0], [1 / d], [-c / d]]

    return ControlSystem(drift, input_field, 4, 1, f"cart-pole (mu={mu:g})")


def _mass_ratio(mass_ratio):
    p = CARTPOLE_PARAMETERS
    mu = p["pole_mass"] / p["cart_mass"] if mass_ratio is None else float(mass_ratio)
    if not mu > 0:
        raise InvalidSystemError(f"mass_ratio = {mass_ratio!r}: the pole-to-cart mass ratio must be positive")
    return mu


def cartpole_energy(z, mass_ratio: float | None = None):
    """The cart-pole's energy ``E = (1+mu) X'^2 / 2 + mu X' theta' cos theta + mu theta'^2 / 2 - mu cos theta``.

    In units of ``m_c g l``; conserved by the unforced system (:func:`cartpole_system`).

    Parameters
    ----------
    z : array_like or casadi.SX or casadi.MX
        The state ``(X, theta, X', theta')``.
    mass_ratio : float or None, optional
        ``mu = m_p / m_c`` (None: :data:`CARTPOLE_PARAMETERS`).

    Returns
    -------
    float or casadi.SX or casadi.MX
        ``E(z)``.
    """
    mu = _mass_ratio(mass_ratio)
    sin, cos = _trig(z)
    return (0.5 * (1 + mu) * z[2] ** 2 + mu * z[2] * z[3] * cos(z[1]) + 0.5 * mu * z[3] ** 2
            - mu * cos(z[1]))


def cartpole_momentum(z, mass_ratio: float | None = None):
    """The horizontal momentum ``(1 + mu) X' + mu theta' cos theta`` (units ``m_c sqrt(g l)``), conserved unforced.

    Parameters
    ----------
    z : array_like or casadi.SX or casadi.MX
        The state ``(X, theta, X', theta')``.
    mass_ratio : float or None, optional
        ``mu = m_p / m_c`` (None: :data:`CARTPOLE_PARAMETERS`).

    Returns
    -------
    float or casadi.SX or casadi.MX
        The momentum at ``z``.
    """
    mu = _mass_ratio(mass_ratio)
    sin, cos = _trig(z)
    return (1 + mu) * z[2] + mu * z[3] * cos(z[1])


def cartpole_center_of_mass(z, mass_ratio: float | None = None):
    """The horizontal centre of mass times the total mass, ``(1 + mu) X + mu sin theta`` (units ``m_c l``).

    Unforced, it moves with the (constant) momentum; at zero momentum it stays put.

    Parameters
    ----------
    z : array_like or casadi.SX or casadi.MX
        The state ``(X, theta, X', theta')``.
    mass_ratio : float or None, optional
        ``mu = m_p / m_c`` (None: :data:`CARTPOLE_PARAMETERS`).

    Returns
    -------
    float or casadi.SX or casadi.MX
        ``(1 + mu) X + mu sin theta`` at ``z``.
    """
    mu = _mass_ratio(mass_ratio)
    sin, cos = _trig(z)
    return (1 + mu) * z[0] + mu * sin(z[1])


def cartpole_orbit(amplitude: float = 1.0, mass_ratio: float | None = None) -> PeriodicOrbit:
    """The cart-pole's swing of amplitude ``theta_max = amplitude`` at rest overall (zero momentum, centre at 0).

    The unforced cart-pole's orbits form a family (energy, momentum, centre of mass); this one is selected by the
    three conditions ``E(z) = -mu cos(amplitude)`` (the energy of the pendulum at rest at ``theta = amplitude``),
    zero momentum and the centre of mass at the origin (:func:`orbitlib.core.orbit.find_periodic_orbit` with
    ``condition``). The guess of the period is the small-swing period ``2 pi / sqrt(1 + mu)`` with the pendulum's
    amplitude correction.

    Parameters
    ----------
    amplitude : float, optional
        The pendulum's largest angle (rad), in ``(0, pi)``.
    mass_ratio : float or None, optional
        ``mu = m_p / m_c`` (None: :data:`CARTPOLE_PARAMETERS`).

    Returns
    -------
    PeriodicOrbit
        The orbit; all four Floquet multipliers are 1 (a conservative system with a symmetry).

    Raises
    ------
    InvalidSystemError
        ``amplitude`` is not in ``(0, pi)`` or the mass ratio is not positive.
    OrbitNotClosedError
        Shooting did not close the orbit (very large amplitudes, near the upright position).
    """
    a = float(amplitude)
    if not 0.0 < a < np.pi:
        raise InvalidSystemError(f"amplitude = {amplitude!r}: the swing's largest angle must lie in (0, pi) (rad)")
    mu = _mass_ratio(mass_ratio)
    energy = -mu * np.cos(a)

    def condition(z):
        return [cartpole_energy(z, mu) - energy, cartpole_momentum(z, mu), cartpole_center_of_mass(z, mu)]

    z_guess = [-mu * np.sin(a) / (1 + mu), a, 0.0, 0.0]
    period_guess = TWO_PI / np.sqrt(1 + mu) * (1 + a ** 2 / 16)
    return find_periodic_orbit(cartpole_system(mu), z_guess, period_guess, condition=condition)


def cartpole_problem(amplitude: float = 1.0, mass_ratio: float | None = None, Q=None, R=None) -> OrbitalProblem:
    """The cart-pole around :func:`cartpole_orbit` in Hale's (numerically computed) frame, ``Q = I_3``, ``R = 1``.

    Parameters
    ----------
    amplitude : float, optional
        The pendulum's largest angle on the orbit (rad).
    mass_ratio : float or None, optional
        ``mu = m_p / m_c`` (None: :data:`CARTPOLE_PARAMETERS`).
    Q : array_like or None, optional
        The state weight (``3 x 3``, transverse coordinates); None for ``I``.
    R : array_like or None, optional
        The input weight (``1 x 1``); None for ``1``.

    Returns
    -------
    OrbitalProblem
        The transverse system eq. (4) [controlSys_transformed] with its cost.
    """
    return _cartpole_frame_and_problem(amplitude, mass_ratio, Q, R)[1]


def _cartpole_frame_and_problem(amplitude: float, mass_ratio: float | None, Q=None, R=None):
    orbit = cartpole_orbit(amplitude, mass_ratio)
    frame = hale_frame(orbit)
    system = transverse_system(orbit.system, frame, name=f"cart-pole swinging at {amplitude:g} rad (Hale frame)")
    return frame, OrbitalProblem(system, QuadraticCost(np.eye(3) if Q is None else Q, [[1.0]] if R is None else R),
                                 f"cart-pole swinging at {amplitude:g} rad (n = 4, m = 1)")


def cartpole_lamination(settings, amplitude: float = 1.0, mass_ratio: float | None = None):
    """The lamination ``L`` (Proposition 3) of :func:`cartpole_problem` inside its coordinates' domain; disk-cached.

    ``L`` is swept as :func:`orbitlib.synthesis.lamination.compute_lamination` does it, without refinement, halted
    where Hale's coordinates end (the domain function of the transverse system and the frame's nearest-point
    check). The sweep takes tens of seconds (the numerically computed frame inside ``X_H``), so the result is kept in
    the disk cache (:mod:`orbitlib.tools.cache`) and shared by every caller with the same arguments.

    Parameters
    ----------
    settings : LaminationSettings
        The sampling (:class:`orbitlib.synthesis.lamination.LaminationSettings`).
    amplitude : float, optional
        The pendulum's largest angle on the orbit (rad).
    mass_ratio : float or None, optional
        ``mu = m_p / m_c`` (None: :data:`CARTPOLE_PARAMETERS`).

    Returns
    -------
    Lamination
        The samples of ``L`` with ``V``, their checks and stop reasons.
    """
    from ..tools.cache import cached_call, code_version

    return cached_call(_cartpole_lamination, settings, float(amplitude), mass_ratio, code_version(__name__))


def _cartpole_lamination(settings, amplitude: float, mass_ratio: float | None, version: str):
    from ..core.hamiltonian import hamiltonian_system
    from ..core.linearization import linearize
    from ..core.riccati import solve_periodic_riccati
    from ..synthesis.lamination import compute_lamination

    frame, problem = _cartpole_frame_and_problem(amplitude, mass_ratio)
    ham = hamiltonian_system(problem)
    ric = solve_periodic_riccati(linearize(ham).periodic_lq())
    return compute_lamination(ham, ric, settings, domain=problem.system.coordinate_domain_fn,
                              domain_check=frame.in_domain, refine=0)
