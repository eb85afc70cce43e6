"""The paper's two examples (Section 6): the mass-spring energy control and the satellite orbit transfer.

Each example is available *as printed* in transverse coordinates and *derived* from the original
``z``-dynamics by the generic machinery, so that the two can be compared:

* mass-spring (Section 6.1): ``z1' = z2``, ``z2' = -z1 + u``, target energy ``1/2 (z1^2 + z2^2) = 1``,
  the stated coordinates ``x0 = -arctan(z2/z1)``, ``x1 = 1/2 (z1^2 + z2^2) - 1``, cost
  ``int x1^2 + u^2 dt`` (``Q = 2``, ``R = 1``), period ``2 pi``. The printed transverse model
  ``x0' = 1 - cos(x0) u``, ``x1' = (2 x1 + 1) sin(x0) u`` does **not** follow from the stated coordinate
  change, which gives ``x0' = 1 - cos(x0) u / r`` and ``x1' = -r sin(x0) u`` with ``r = sqrt(2 (x1 + 1))``
  (see the errata page); :func:`mass_spring_printed` and :func:`mass_spring_derived` keep both.
* satellite (Section 6.2): the drag-free polar model with conserved ``h = z1^2 z2'`` (``h = 1`` for the
  orbit ``z1 = 1``), coordinates ``x = (z2, z1 - 1, z3)``, cost ``int 1/20 x1^2 + u^2 dt``
  (``Q = diag(1/10, 0)``, ``R = 1``). Printed and derived models agree.

Systems the paper does not treat are in :mod:`orbitlib.examples`.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..control.plant import Plant
from ..core.frame import hale_frame, transverse_system
from ..core.orbit import orbit_from_function
from ..core.problem import OrbitalProblem, QuadraticCost
from ..core.system import ControlSystem, TransverseSystem

__all__ = [
    "mass_spring_system",
    "mass_spring_printed",
    "mass_spring_derived",
    "mass_spring_problem",
    "mass_spring_orbit_guess",
    "mass_spring_orbit",
    "mass_spring_hale",
    "mass_spring_hale_problem",
    "satellite_polar_system",
    "satellite_printed",
    "satellite_derived",
    "satellite_problem",
    "mass_spring_plant",
    "satellite_plant",
]

TWO_PI = 2.0 * np.pi


# --- mass-spring (Section 6.1) -------------------------------------------------------------------------
def mass_spring_system() -> ControlSystem:
    """``z1' = z2``, ``z2' = -z1 + u`` (Section 6.1).

    Returns
    -------
    ControlSystem
        The ``z``-dynamics (``n = 2``, ``m = 1``).
    """
    return ControlSystem(lambda z: [z[1], -z[0]], lambda z: [[0.0], [1.0]], 2, 1, "mass-spring")


def mass_spring_orbit_guess() -> tuple[np.ndarray, float]:
    """A state on the target-energy orbit ``1/2 |z|^2 = 1`` and its period.

    Returns
    -------
    tuple
        ``(z, T)``: the state ``(sqrt(2), 0)`` (numpy.ndarray) and the period ``2 pi`` (float).
    """
    return np.array([np.sqrt(2.0), 0.0]), TWO_PI


def mass_spring_printed() -> TransverseSystem:
    """The transverse model as printed in Section 6.1: ``x0' = 1 - cos(x0) u``, ``x1' = (2 x1 + 1) sin(x0) u``.

    Returns
    -------
    TransverseSystem
        The printed model, period ``2 pi``.
    """
    return TransverseSystem.from_callables(
        2, 1, TWO_PI, lambda x: [1.0, 0.0], lambda x: [[-ca.cos(x[0])], [(2 * x[1] + 1) * ca.sin(x[0])]],
        name="mass-spring (as printed)", source="printed in Section 6.1")


def _mass_spring_psi(x):
    """Inverse of the stated coordinates ``x0 = -arctan(z2/z1)``, ``x1 = 1/2 |z|^2 - 1``."""
    r = ca.sqrt(2 * (x[1] + 1))
    return [r * ca.cos(x[0]), -r * ca.sin(x[0])]


def mass_spring_derived() -> TransverseSystem:
    """The transverse model derived from ``z`` by the stated coordinates of Section 6.1 (not the printed one).

    Returns
    -------
    TransverseSystem
        ``x0' = 1 - cos(x0) u / r``, ``x1' = -r sin(x0) u`` with ``r = sqrt(2 (x1 + 1))``, period ``2 pi``.
    """
    return TransverseSystem.from_embedding(
        mass_spring_system(), _mass_spring_psi, TWO_PI, name="mass-spring (derived from stated coordinates)",
        source="derived from z1' = z2, z2' = -z1 + u with x0 = -arctan(z2/z1), x1 = |z|^2/2 - 1")


def mass_spring_orbit():
    """The target orbit ``z(t) = sqrt(2) (cos t, -sin t)`` (energy 1), checked against the dynamics.

    The undamped oscillator's orbits form a continuous family, so shooting cannot isolate this one; it is
    given in closed form and verified by :func:`orbitlib.core.orbit.orbit_from_function`.

    Returns
    -------
    PeriodicOrbit
        The orbit of period ``2 pi`` with its Floquet multipliers.
    """
    return orbit_from_function(mass_spring_system(), lambda t: np.sqrt(2.0) * np.array([np.cos(t), -np.sin(t)]),
                               TWO_PI)


def mass_spring_hale() -> TransverseSystem:
    """The mass-spring in Hale's moving orthonormal frame (eq. (3) [def_trafo_Hale]) along the energy-1 orbit.

    Returns
    -------
    TransverseSystem
        The ``z``-dynamics in the frame of :func:`orbitlib.core.frame.hale_frame` along :func:`mass_spring_orbit`.
    """
    orbit = mass_spring_orbit()
    return transverse_system(mass_spring_system(), hale_frame(orbit), name="mass-spring (Hale frame)")


def mass_spring_problem(model: str = "printed") -> OrbitalProblem:
    """The mass-spring problem with ``Q = 2``, ``R = 1`` on the ``'printed'``, ``'derived'`` or ``'hale'`` model.

    Parameters
    ----------
    model : str, optional
        ``"printed"`` (:func:`mass_spring_printed`), ``"derived"`` (:func:`mass_spring_derived`) or ``"hale"``
        (:func:`mass_spring_hale`).

    Returns
    -------
    OrbitalProblem
        The model with the cost ``Q = 2``, ``R = 1``.
    """
    system = {"printed": mass_spring_printed, "derived": mass_spring_derived, "hale": mass_spring_hale}[model]()
    return OrbitalProblem(system, QuadraticCost([[2.0]], [[1.0]]), f"mass-spring ({model})")


def mass_spring_hale_problem() -> OrbitalProblem:
    """:func:`mass_spring_problem` on Hale's frame (``Q = 2`` weighting the distance from the orbit).

    Returns
    -------
    OrbitalProblem
        ``mass_spring_problem("hale")``.
    """
    return mass_spring_problem("hale")


# --- satellite (Section 6.2) ---------------------------------------------------------------------------
def satellite_polar_system(h: float = 1.0, drag: float = 0.0) -> ControlSystem:
    """Polar model of Section 6.2 with the angular velocity eliminated through ``h = z1^2 z2' + drag z2``.

    ``z1' = z3``, ``z2' = (h - drag z2) / z1^2``, ``z3' = (h - drag z2)^2 / z1^3 - (drag z3 + 1) / z1^2 + u``;
    the paper writes it for ``h = 1``. With ``drag > 0`` there is no periodic orbit (the paper's remark).

    Parameters
    ----------
    h : float, optional
        The conserved quantity ``h`` (1: the orbit ``z1 = 1``).
    drag : float, optional
        The drag coefficient (0: drag-free).

    Returns
    -------
    ControlSystem
        The polar model (``n = 3``, ``m = 1``).
    """
    return ControlSystem(
        lambda z: [z[2], (h - drag * z[1]) / z[0] ** 2,
                   (h - drag * z[1]) ** 2 / z[0] ** 3 - (drag * z[2] + 1) / z[0] ** 2],
        lambda z: [[0.0], [0.0], [1.0]], 3, 1, f"satellite (polar, h={h:g}, drag={drag:g})")


def satellite_printed() -> TransverseSystem:
    """As printed: ``x0' = 1/(x1+1)^2``, ``x1' = x2``, ``x2' = 1/(x1+1)^3 - 1/(x1+1)^2 + u``.

    Returns
    -------
    TransverseSystem
        The printed model, period ``2 pi``.
    """
    return TransverseSystem.from_callables(
        3, 1, TWO_PI, lambda x: [1 / (x[1] + 1) ** 2, x[2], 1 / (x[1] + 1) ** 3 - 1 / (x[1] + 1) ** 2],
        lambda x: [[0.0], [0.0], [1.0]], name="satellite (as printed)", source="printed in Section 6.2")


def satellite_derived(h: float = 1.0) -> TransverseSystem:
    """Derived from the polar model by the stated coordinates ``x = (z2, z1 - 1, z3)``.

    Parameters
    ----------
    h : float, optional
        The conserved quantity of the drag-free polar model (:func:`satellite_polar_system`).

    Returns
    -------
    TransverseSystem
        The derived model, period ``2 pi``.
    """
    return TransverseSystem.from_embedding(
        satellite_polar_system(h=h), lambda x: [1 + x[1], x[0], x[2]], TWO_PI,
        name="satellite (derived from the polar model)",
        source="derived from the drag-free polar model with x = (z2, z1 - 1, z3)")


def satellite_problem(model: str = "printed") -> OrbitalProblem:
    """The satellite problem with ``Q = diag(1/10, 0)``, ``R = 1`` (``int 1/20 x1^2 + u^2 dt``).

    Parameters
    ----------
    model : str, optional
        ``"printed"`` (:func:`satellite_printed`) or ``"derived"`` (:func:`satellite_derived`).

    Returns
    -------
    OrbitalProblem
        The model with the stated cost.
    """
    system = {"printed": satellite_printed, "derived": satellite_derived}[model]()
    return OrbitalProblem(system, QuadraticCost(np.diag([0.1, 0.0]), [[1.0]]), f"satellite ({model})")


# --- the real plants, for simulation and optimal control --------------------------------------------------
def mass_spring_plant(model: str = "derived"):
    """The mass-spring ``z``-dynamics with the stated coordinates ``x0 = -atan2(z2, z1)``, ``x1 = |z|^2/2 - 1``.

    ``model`` selects the transverse model whose PRE data and cost the plant carries (``'derived'``: the one
    that the coordinates give; ``'printed'`` is not equivalent to the ``z``-dynamics, see the errata).

    Parameters
    ----------
    model : str, optional
        ``"derived"`` or ``"printed"``: the model of :func:`mass_spring_problem` whose PRE data and cost the plant
        carries.

    Returns
    -------
    Plant
        The ``z``-dynamics with the stated coordinates and their inverse.
    """
    return Plant.from_system(mass_spring_problem(model), mass_spring_system(),
                             lambda z: [-ca.atan2(z[1], z[0]), 0.5 * (z[0] ** 2 + z[1] ** 2) - 1],
                             from_x=lambda x: np.sqrt(2 * (x[1] + 1)) * np.array([np.cos(x[0]), -np.sin(x[0])]),
                             name="mass-spring (z-dynamics, stated coordinates)")


def satellite_plant():
    """The drag-free polar model with ``x = (z2, z1 - 1, z3)`` (equivalent to the printed transverse model).

    Returns
    -------
    Plant
        The polar model carrying :func:`satellite_problem`'s printed model and cost; optimal control keeps
        ``z1 >= 0.05``.
    """
    return Plant.from_system(satellite_problem("printed"), satellite_polar_system(),
                             lambda z: [z[1], z[0] - 1, z[2]],
                             from_x=lambda x: np.array([1 + x[1], x[0], x[2]], dtype=float),
                             name="satellite (polar model)", lower=(0.05, None, None))
