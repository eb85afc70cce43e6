"""Walking models with impacts: hybrid systems (:class:`~orbitlib.core.hybrid.HybridSystem`) with a periodic gait.

* :func:`rimless_wheel`: the rimless wheel on a slope (McGeer 1990; Coleman, Chatterjee & Ruina 1997; Drake's
  ``examples/rimless_wheel``), ``n = 2``, ``m = 1`` (an ankle torque);
* :func:`rimless_wheel_reference`: its passive gait in closed form (the post-impact rate, the Poincare multiplier
  ``cos^2(2 a)``, the post-impact state and the period), a :class:`RimlessWheelReference`;
* :func:`compass_gait`: the compass-gait biped (Goswami, Thuilot & Espiau 1998; Drake's ``examples/compass_gait``),
  ``n = 4``, ``m = 1`` (a hip torque).

Each model is the flow ``z' = f(z) + g(z) u`` while ``guard(z) > 0``, and the reset ``z+ = reset(z-)`` where the
guard falls to 0; ``f``, ``g``, ``guard`` and ``reset`` are written with arithmetic and casadi functions, so they
evaluate on floats and on CasADi symbols. Only forward (downhill) steps are modelled.

References
----------
* T. McGeer, "Passive dynamic walking", Int. J. Robotics Research 9(2):62-82, 1990.
* M. J. Coleman, A. Chatterjee & A. Ruina, "Motions of a rimless spoked wheel: a simple three-dimensional system
  with impacts", Dynamics and Stability of Systems 12(3):139-159, 1997.
* A. Goswami, B. Thuilot & B. Espiau, "A study of the passive gait of a compass-like biped robot: symmetry and
  chaos", Int. J. Robotics Research 17(12):1282-1301, 1998.
* R. Tedrake, Drake, ``examples/rimless_wheel/rimless_wheel.cc`` and ``examples/compass_gait/compass_gait.cc``
  (github.com/RobotLocomotion/drake); R. Tedrake, "Underactuated Robotics", chapter "Simple models of walking".
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..core.hybrid import HybridSystem
from ..core.system import ControlSystem

__all__ = ["rimless_wheel", "RimlessWheelReference", "rimless_wheel_reference", "compass_gait", "simplest_walker"]


def _rimless_wheel_checked(length, gravity, spokes, slope):
    """The half-angle ``pi / spokes`` after checking the parameters."""
    if isinstance(spokes, bool) or not isinstance(spokes, (int, np.integer)) or spokes < 5:
        raise ValueError(f"spokes must be an integer >= 5 (cos(2 pi / spokes) > 0), got {spokes!r}")
    if not (length > 0 and gravity > 0):
        raise ValueError(f"length and gravity must be positive, got {length!r}, {gravity!r}")
    if not 0 < slope < np.pi / 2:
        raise ValueError(f"slope must lie in (0, pi/2) (forward == downhill), got {slope!r}")
    return np.pi / spokes


def rimless_wheel(length: float = 1.0, gravity: float = 9.81, spokes: int = 8, slope: float = 0.08) -> HybridSystem:
    """The rimless wheel rolling down a slope (McGeer 1990; Coleman et al. 1997; Drake's ``RimlessWheel``).

    A point mass ``m`` at the hub on ``spokes`` massless spokes of length ``l``, half-angle ``a = pi / spokes``
    between neighbouring spokes. The state is ``z = (theta, theta')``: ``theta`` is the stance spoke's angle from
    the vertical, positive forward (downhill), as in Drake (hub at ``l (sin theta, cos theta)`` from the stance
    toe). Stance: ``theta'' = (g / l) sin(theta) + u``, with ``u`` an ankle torque per unit ``m l^2``
    (``g(z) = [[0], [1]]``). Impact (the next spoke touches down) when ``theta`` reaches ``slope + a`` going
    forward: ``guard(z) = slope + a - theta``. Reset (the inelastic impact conserves the angular momentum about
    the new contact): ``theta+ = theta- - 2 a``, ``theta'+ = cos(2 a) theta'-``. Drake's backward step (``theta``
    falling to ``slope - a``) and its double-support (standing) mode are not modelled, nor is Drake's ``epsilon``
    added to ``theta+``.

    Parameters
    ----------
    length : float, optional
        The spoke length ``l`` (m).
    gravity : float, optional
        ``g`` (m/s^2).
    spokes : int, optional
        The number of spokes (at least 5, so that ``cos(2 a) > 0``).
    slope : float, optional
        The ramp's inclination (rad, in ``(0, pi/2)``).

    Returns
    -------
    HybridSystem
        ``n = 2``, ``m = 1``; the passive gait is given by :func:`rimless_wheel_reference`.

    Raises
    ------
    ValueError
        Parameters out of range.
    """
    half = _rimless_wheel_checked(length, gravity, spokes, slope)
    w2 = gravity / length
    flow = ControlSystem(lambda z: [z[1], w2 * ca.sin(z[0])], lambda z: [[0.0], [1.0]], 2, 1,
                         f"rimless wheel stance ({spokes} spokes, slope={slope:g})")
    contraction = float(np.cos(2.0 * half))
    return HybridSystem(flow, lambda z: slope + half - z[0],
                        lambda z: [z[0] - 2.0 * half, contraction * z[1]],
                        f"rimless wheel ({spokes} spokes, slope={slope:g})")


@dataclass(frozen=True)
class RimlessWheelReference:
    """The rimless wheel's passive gait in closed form (:func:`rimless_wheel_reference`).

    Attributes
    ----------
    rate : float
        The post-impact rate ``theta'+ = cot(2 a) sqrt(4 (g / l) sin(a) sin(slope))`` of the fixed point.
    multiplier : float
        The Poincare multiplier ``cos^2(2 a)`` of the (1-D, in the post-impact rate) step-to-step map.
    post_impact_state : numpy.ndarray
        ``(slope - a, rate)``, shape ``(2,)``.
    pre_impact_state : numpy.ndarray
        ``(slope + a, rate / cos(2 a))``, shape ``(2,)``.
    period : float
        The time from ``theta = slope - a`` to ``slope + a`` on the stance dynamics.
    period_method : str
        ``"elliptic"`` (closed form by the incomplete elliptic integral of the first kind) or ``"quadrature"``.
    """

    rate: float
    multiplier: float
    post_impact_state: np.ndarray
    pre_impact_state: np.ndarray
    period: float
    period_method: str


def rimless_wheel_reference(length: float = 1.0, gravity: float = 9.81, spokes: int = 8,
                            slope: float = 0.08) -> RimlessWheelReference:
    """The passive gait of :func:`rimless_wheel` in closed form (Coleman et al. 1997; Tedrake, Underactuated).

    With ``w2 = g / l`` and ``a = pi / spokes``, the energy integral of the stance,
    ``theta'^2 = rate^2 + 2 w2 (cos(slope - a) - cos(theta))``, gives the pre-impact rate, the reset multiplies it
    by ``cos(2 a)``, and the fixed point is ``rate = cot(2 a) sqrt(4 w2 sin(a) sin(slope))`` (1.0954628396 at the
    defaults). The step map in the post-impact rate, ``r -> cos(2 a) sqrt(r^2 + 4 w2 sin(a) sin(slope))``, has the
    derivative ``cos^2(2 a)`` at the fixed point (0.5 at the defaults).

    The period: with ``phi = theta / 2`` and ``C = rate^2 - 4 w2 sin^2((slope - a) / 2)`` (the squared rate at
    ``theta = 0``, the hub above the contact), ``theta'^2 = C + 4 w2 sin^2(phi)`` and, for ``C > 0``,
    ``T = (2 / sqrt(C)) [F(phi1 | -k) - F(phi0 | -k)]`` with ``k = 4 w2 / C``, ``phi0,1 = (slope -+ a) / 2`` and
    ``F(phi | m) = int_0^phi (1 - m sin^2)^(-1/2)`` (``scipy.special.ellipkinc``): "elliptic" (1.03455 s at the
    defaults). For ``C <= 0`` and ``slope >= a`` (``theta > 0`` throughout the step, ``theta' >= rate``) the period
    is the quadrature (``scipy.integrate.quad``) of ``dt = dtheta / theta'(theta)``: "quadrature". ``C <= 0`` with
    ``slope < a`` has no rolling gait.

    Parameters
    ----------
    length, gravity, spokes, slope : optional
        As in :func:`rimless_wheel`.

    Returns
    -------
    RimlessWheelReference
        The rate, the multiplier, the post- and pre-impact states, the period and how it was computed.

    Raises
    ------
    ValueError
        Parameters out of range, or ``C <= 0`` with ``slope < a``: the wheel would not pass over the top and there
        is no rolling gait.
    """
    from scipy.integrate import quad
    from scipy.special import ellipkinc

    half = _rimless_wheel_checked(length, gravity, spokes, slope)
    w2 = gravity / length
    rate = float(np.sqrt(4.0 * w2 * np.sin(half) * np.sin(slope)) / np.tan(2.0 * half))
    theta0, theta1 = slope - half, slope + half
    C = rate ** 2 - 4.0 * w2 * np.sin(theta0 / 2.0) ** 2
    if C > 0:
        k = 4.0 * w2 / C
        period = 2.0 / np.sqrt(C) * (ellipkinc(theta1 / 2.0, -k) - ellipkinc(theta0 / 2.0, -k))
        method = "elliptic"
    elif theta0 >= 0:
        period = quad(lambda th: 1.0 / np.sqrt(rate ** 2 + 2.0 * w2 * (np.cos(theta0) - np.cos(th))), theta0,
                      theta1, epsabs=1e-14, epsrel=1e-13)[0]
        method = "quadrature"
    else:
        raise ValueError(f"no rolling gait: at the fixed-point rate {rate:g} the wheel does not pass over the top "
                         f"(C = {C:g} <= 0)")
    return RimlessWheelReference(rate=rate, multiplier=float(np.cos(2.0 * half) ** 2),
                                 post_impact_state=np.array([theta0, rate]),
                                 pre_impact_state=np.array([theta1, rate / np.cos(2.0 * half)]),
                                 period=float(period), period_method=method)


def compass_gait(m: float = 5.0, m_hip: float = 10.0, a: float = 0.5, b: float = 0.5, slope: float = np.deg2rad(3.0),
                 gravity: float = 9.81) -> HybridSystem:
    """The compass-gait biped with a hip torque (Goswami, Thuilot & Espiau 1998; Drake's ``CompassGait``).

    Two straight legs of length ``l = a + b``, each a point mass ``m`` at the distance ``a`` from its foot (``b``
    from the hip), a point mass ``m_hip`` at the hip, walking down a ramp of inclination ``slope``. Drake's sign
    convention: ``z = (stance, swing, stance', swing')``, both angles those of the foot-to-hip vector from the
    vertical, positive forward (downhill): the hip is at ``l (sin(stance), cos(stance))`` from the stance foot and
    the swing foot at ``hip - l (sin(swing), cos(swing))``.

    Stance (Drake's ``MassMatrix`` and ``DynamicsBiasTerm``; the legs are point masses): ``M(q) q'' + C(q, q') q' =
    tau_g(q) + B u`` with ``q = (stance, swing)``, ``c = cos(swing - stance)``, ``s = sin(stance - swing)``,

    * ``M = [[m_hip l^2 + m (l^2 + a^2), -m l b c], [-m l b c, m b^2]]``,
    * ``C q' = [-m l b s swing'^2, m l b s stance'^2]``,
    * ``tau_g = [(m_hip l + m (a + l)) g sin(stance), -m b g sin(swing)]``,
    * ``B = [-1, 1]``: the hip torque ``u`` (N m) acts on the swing leg and reacts on the stance leg,

    and ``M^-1`` by the explicit 2x2 formula, ``det M = m b^2 (m_hip l^2 + m a^2 + m l^2 sin^2(swing - stance))``.

    Guard (Drake's ``FootCollision``): ``max(2 slope - stance - swing, swing - stance)`` (``casadi.fmax``). The
    swing foot's height is ``l (cos(stance - slope) - cos(swing - slope))``, which vanishes at heel strike,
    ``stance + swing = 2 slope`` with the swing foot ahead (``swing < stance``), and also when the legs pass each
    other at mid-stance (``swing = stance``): the second argument of the max discards that scuffing, so the
    guard counts only the heel strike (it is positive during the step provided the legs pass while
    ``stance < slope``, as on the passive gait).

    Reset (heel strike, Goswami et al. 1998 Section 3; equal to Drake's ``CollisionDynamics``, a plastic impact
    of the floating-base model): the angles swap, ``(stance+, swing+) = (swing-, stance-)``, and the rates follow
    from the conservation of the whole biped's angular momentum about the new stance foot and of the old stance
    leg's about the hip, ``Q+ (stance'+, swing'+) = Q- (stance'-, swing'-)``, with ``c = cos(stance- - swing-)``,

    * ``Q- = [[m a b - (m_hip l^2 + 2 m a l) c, m a b], [m a b, 0]]``,
    * ``Q+ = [[m b l c - m a^2 - (m + m_hip) l^2, m b (l c - b)], [m b l c, -m b^2]]``,

    solved by the explicit 2x2 formula (``det Q+ = m b^2 (m a^2 + m_hip l^2 + m l^2 (1 - c^2)) > 0``).
    The passive gait (``u = 0``) at the defaults starts just after the impact at about
    ``(-0.218669, 0.323389, 1.092384, 0.377374)``, with the period 0.734346 s.

    Parameters
    ----------
    m : float, optional
        The mass of each leg (kg).
    m_hip : float, optional
        The hip mass (kg).
    a : float, optional
        The distance from a foot to its leg's mass (m); Drake's ``length_leg - center_of_mass_leg``.
    b : float, optional
        The distance from the hip to a leg's mass (m); Drake's ``center_of_mass_leg``.
    slope : float, optional
        The ramp's inclination (rad, in ``[0, pi/2)``; 3 degrees as in Goswami et al., Drake uses 0.0525).
    gravity : float, optional
        ``g`` (m/s^2).

    Returns
    -------
    HybridSystem
        ``n = 4``, ``m = 1``.

    Raises
    ------
    ValueError
        Non-positive masses or lengths, or a slope outside ``[0, pi/2)``.
    """
    if not (m > 0 and m_hip >= 0 and a > 0 and b > 0 and gravity > 0):
        raise ValueError(f"need m, a, b, gravity > 0 and m_hip >= 0, got m={m!r}, m_hip={m_hip!r}, a={a!r}, "
                         f"b={b!r}, gravity={gravity!r}")
    if not 0 <= slope < np.pi / 2:
        raise ValueError(f"slope must lie in [0, pi/2) (forward == downhill), got {slope!r}")
    l = a + b
    M11_const = m_hip * l * l + m * (l * l + a * a)
    M22 = m * b * b
    lb = m * l * b
    g_st = (m_hip * l + m * (a + l)) * gravity
    g_sw = m * b * gravity

    def mass_inverse(z):
        c = ca.cos(z[1] - z[0])
        M12 = -lb * c
        det = M11_const * M22 - M12 * M12
        return M22 / det, -M12 / det, M11_const / det

    def f(z):
        stance, swing, vst, vsw = z[0], z[1], z[2], z[3]
        s = ca.sin(stance - swing)
        # rhs = tau_g - C q'
        r1 = g_st * ca.sin(stance) + lb * s * vsw * vsw
        r2 = -g_sw * ca.sin(swing) - lb * s * vst * vst
        i11, i12, i22 = mass_inverse(z)
        return [vst, vsw, i11 * r1 + i12 * r2, i12 * r1 + i22 * r2]

    def g(z):
        i11, i12, i22 = mass_inverse(z)
        return [[0.0], [0.0], [-i11 + i12], [-i12 + i22]]

    def guard(z):
        return ca.fmax(2.0 * slope - z[0] - z[1], z[1] - z[0])

    def reset(z):
        stance, swing, vst, vsw = z[0], z[1], z[2], z[3]
        c = ca.cos(stance - swing)
        mab = m * a * b
        p1 = (mab - (m_hip * l * l + 2.0 * m * a * l) * c) * vst + mab * vsw  # Q- q'-
        p2 = mab * vst
        q11 = m * b * l * c - m * a * a - (m + m_hip) * l * l
        q12 = m * b * (l * c - b)
        q21 = m * b * l * c
        q22 = -m * b * b
        det = q11 * q22 - q12 * q21
        return [swing, stance, (q22 * p1 - q12 * p2) / det, (-q21 * p1 + q11 * p2) / det]

    flow = ControlSystem(f, g, 4, 1, f"compass gait stance (slope={slope:g})")
    return HybridSystem(flow, guard, reset, f"compass gait (slope={slope:g})")


def simplest_walker(slope: float = 0.009) -> HybridSystem:
    """The simplest walking model (Garcia, Chatterjee, Ruina & Coleman, J. Biomech. Eng. 120, 1998) with a hip torque.

    A point mass at the hip, infinitesimal point-mass feet, legs of unit length, time in units of ``sqrt(l / g)``:
    ``z = (theta, phi, theta', phi')`` with ``theta`` the stance leg's angle from the slope's normal and ``phi``
    the angle between the legs,

    * ``theta'' = sin(theta - slope)``,
    * ``phi'' = sin(theta - slope) + theta'^2 sin(phi) - cos(theta - slope) sin(phi) + u`` (the hip torque ``u``
      acts on the massless swing leg).

    Heel strike where ``phi = 2 theta`` after mid-stance (``theta < 0``): the guard ``max(2 theta - phi, theta)``
    ignores the swing foot's scuffing at mid-stance. The reset swaps the legs and loses the swing leg's state
    (massless legs): ``theta+ = -theta-``, ``phi+ = -2 theta-``, ``theta'+ = cos(2 theta-) theta'-``,
    ``phi'+ = cos(2 theta-) (1 - cos(2 theta-)) theta'-``. The reset's Jacobian therefore has rank 2, the transverse
    jump ``Pi`` is singular (no Hamiltonian monodromy: :func:`~orbitlib.core.hybrid_riccati.hybrid_riccati` takes
    the backward sweep), and one multiplier of the monodromy is 0 (the
    saltation matrix has rank 3: the phase shift keeps the flow direction).

    Parameters
    ----------
    slope : float, optional
        The ramp's inclination (rad); Garcia et al. find the stable period-one gait at 0.009.

    Returns
    -------
    HybridSystem
        ``n = 4``, ``m = 1``.
    """
    slope = float(slope)

    def f(z):
        a = ca.sin(z[0] - slope)
        return [z[2], z[3], a, a + z[2] ** 2 * ca.sin(z[1]) - ca.cos(z[0] - slope) * ca.sin(z[1])]

    def g(z):
        return [[0.0], [0.0], [0.0], [1.0]]

    def guard(z):
        return ca.fmax(2.0 * z[0] - z[1], z[0])

    def reset(z):
        c = ca.cos(2.0 * z[0])
        return [-z[0], -2.0 * z[0], c * z[2], c * (1.0 - c) * z[2]]

    flow = ControlSystem(f, g, 4, 1, f"simplest walker stance (slope={slope:g})")
    return HybridSystem(flow, guard, reset, f"simplest walker (slope={slope:g})")
