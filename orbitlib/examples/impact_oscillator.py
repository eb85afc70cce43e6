"""An impact oscillator with a smooth counterpart: the Van der Pol oscillator between two walls, rigid or with a stiff
smooth contact of parameter ``eps``, for testing the paper's smoothing conjecture (Section 7).

The Van der Pol oscillator ``x'' = mu (1 - x^2) x' - x + u`` between walls at ``x = -c`` and ``x = c``: inside
``|x| < c`` the flow pumps energy in (``mu (1 - x^2) > 0`` for ``c <= 1``) and the impacts take it out, so the motion
settles on an impacting cycle. The model is odd, ``f(-z) = -f(z)``, with ``g`` even, and so is its cost
``1/2 xa^T Q xa + u^T R u``; its cycle is symmetric, and each model is reduced by the symmetry ``z -> -z`` (with ``u
-> -u``) to one flight per half-period:

* :func:`walled_vdp`, **rigid**: a velocity jump ``v+ = -e v-`` at the wall. The flight runs from the left wall to the
  right one: ``guard(z) = c - x`` and ``reset(z) = -(x, -e v) = (-x, e v)``, the impact followed by the symmetry. Its
  saltation matrix has ``det Xi = e^2``, so the multiplier of the half-period map is
  ``e^2 exp(mu int (1 - x^2) dt)`` over the flight (Liouville; :func:`liouville_multiplier`).
* :func:`smoothed_walled_vdp`, **smooth**: at each wall a softplus spring of stiffness ``1 / eps^2`` and width
  ``eps^2`` and a sigmoid-gated damper ``2 zeta / eps`` (Kelvin-Voigt: contact time ``pi eps / sqrt(1 - zeta^2)``,
  restitution ``exp(-pi zeta / sqrt(1 - zeta^2)) = e`` as ``eps -> 0``), all ``C^infinity``. The flight runs
  between the crossings of ``x = 0``, through one contact: ``guard(z) = x``, ``reset(z) = -z`` (``Xi = -I``,
  ``det = 1``), and the multiplier is ``exp(int div f dt)`` with ``div f = mu (1 - x^2) - damper'``.

Both are :class:`~orbitlib.core.hybrid.HybridSystem`, so the hybrid pipeline's linear stages apply to each: the
orbit, the multipliers, Hale's frame and the Riccati equation. The smooth model has no impact at all (its "reset" is
a symmetry of the smooth flow), so the pipeline there is the smooth pipeline on the half period. Hale's frame and the
Riccati equation are integrated by CVODES' BDF, a stiff method, straight through the contact. The phase-indexed
coordinates of the closed loops and of the series do not carry over: at the smooth contact the orbit's radius of
curvature, the coordinates' tube, shrinks roughly like ``eps^2`` (:attr:`SmoothingPoint.tube_radius`).
:func:`smoothing_study` compares the two models as ``eps -> 0`` (:class:`SmoothingStudy`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np
from scipy.optimize import brentq, minimize_scalar

from ..core.hybrid import HybridOrbit, HybridSystem, find_hybrid_orbit
from ..core.hybrid_riccati import continued_solution, hybrid_riccati, hybrid_transverse, subspace_riccati
from ..core.integrate import integrate
from ..core.problem import QuadraticCost
from ..core.system import ControlSystem

__all__ = ["walled_vdp", "smoothed_walled_vdp", "contact_damping", "liouville_multiplier", "SmoothingPoint",
           "SmoothingStudy", "smoothing_study", "log_slope"]


def _checked(mu, wall, restitution):
    if not (mu > 0 and 0 < wall <= 1 and 0 < restitution < 1):
        raise ValueError(f"need mu > 0, 0 < wall <= 1 (the flow pumps energy in between the walls) and 0 < restitution "
                         f"< 1, got mu={mu!r}, wall={wall!r}, restitution={restitution!r}")


def _vdp_flow(mu: float, contact=None, label: str = "") -> ControlSystem:
    def f(z):
        a = mu * (1 - z[0] ** 2) * z[1] - z[0]
        return [z[1], a - contact(z) if contact is not None else a]

    return ControlSystem(f, lambda z: [[0.0], [1.0]], 2, 1, label)


def walled_vdp(mu: float = 0.5, wall: float = 1.0, restitution: float = 0.6) -> HybridSystem:
    """The Van der Pol oscillator between rigid walls at ``x = +-wall``, reduced by its symmetry (module text).

    Parameters
    ----------
    mu : float, optional
        The Van der Pol parameter.
    wall : float, optional
        The walls' distance ``c`` from 0 (at most 1).
    restitution : float, optional
        The coefficient of restitution ``e`` of the velocity jump ``v+ = -e v-``.

    Returns
    -------
    HybridSystem
        ``n = 2``, ``m = 1``; the flight from the left wall to the right one.

    Raises
    ------
    ValueError
        Parameters out of range.
    """
    _checked(mu, wall, restitution)
    flow = _vdp_flow(mu, label=f"Van der Pol (mu={mu:g}) between walls")
    return HybridSystem(flow, lambda z: wall - z[0], lambda z: [-z[0], restitution * z[1]],
                        f"Van der Pol between rigid walls (mu={mu:g}, c={wall:g}, e={restitution:g})")


def contact_damping(restitution: float) -> float:
    """The damping ratio ``zeta`` of a Kelvin-Voigt contact with the restitution ``e``:
    ``e = exp(-pi zeta / sqrt(1 - zeta^2))``.

    Parameters
    ----------
    restitution : float
        ``e`` in ``(0, 1)``.

    Returns
    -------
    float
        ``zeta = -ln e / sqrt(pi^2 + ln^2 e)``.
    """
    le = np.log(restitution)
    return float(-le / np.sqrt(np.pi ** 2 + le ** 2))


def smoothed_walled_vdp(eps: float, mu: float = 0.5, wall: float = 1.0, restitution: float = 0.6) -> HybridSystem:
    """The Van der Pol oscillator with a stiff smooth contact at ``x = +-wall``, reduced by its symmetry (module text).

    The contact force at the right wall is ``k w softplus((x - c) / w) + d sigmoid((x - c) / w) x'`` with ``k = 1 /
    eps^2``, ``w = eps^2`` and ``d = 2 zeta / eps`` (:func:`contact_damping`), written in overflow-free forms
    (``softplus(p) = max(p, 0) + log1p(exp(-|p|))``, ``sigmoid(p) = (1 + tanh(p / 2)) / 2``); the left wall's is its
    mirror image. Only the right wall is met on the reduced flight.

    Parameters
    ----------
    eps : float
        The contact parameter (contact time ``~ pi eps``), positive.
    mu, wall, restitution : float, optional
        As in :func:`walled_vdp`.

    Returns
    -------
    HybridSystem
        ``n = 2``, ``m = 1``; the flight between the crossings of ``x = 0``, ``reset(z) = -z``.

    Raises
    ------
    ValueError
        Parameters out of range.
    """
    _checked(mu, wall, restitution)
    if not eps > 0:
        raise ValueError(f"eps must be positive, got {eps!r}")
    k, w, d = 1.0 / eps ** 2, eps ** 2, 2.0 * contact_damping(restitution) / eps

    def one_wall(p, v):
        softplus = ca.fmax(p, 0) + ca.log1p(ca.exp(-ca.fabs(p)))
        return k * w * softplus + d * 0.5 * (1 + ca.tanh(0.5 * p)) * v

    def contact(z):
        return one_wall((z[0] - wall) / w, z[1]) - one_wall((-z[0] - wall) / w, -z[1])

    flow = _vdp_flow(mu, contact, f"Van der Pol (mu={mu:g}) with smooth contacts (eps={eps:g})")
    return HybridSystem(flow, lambda z: z[0], lambda z: [-z[0], -z[1]],
                        f"Van der Pol with smooth contacts (mu={mu:g}, c={wall:g}, e={restitution:g}, eps={eps:g})")


def liouville_multiplier(orbit: HybridOrbit) -> float:
    """The multiplier of a planar hybrid orbit from Liouville's formula: ``det Xi exp(int_0^T div f dt)`` (``n = 2``:
    the trivial multiplier is 1, so the other is the monodromy's determinant). An independent route to the monodromy's
    eigenvalue: no variational equation is integrated.

    Parameters
    ----------
    orbit : HybridOrbit
        A planar orbit (``n = 2``); ``div f`` is integrated by CVODES along it from each shooting node.

    Returns
    -------
    float
        The multiplier.

    Raises
    ------
    ValueError
        ``n != 2``.
    """
    if orbit.system.n != 2:
        raise ValueError(f"liouville_multiplier is for planar orbits (n = 2), got n = {orbit.system.n}")
    flow = orbit.system.flow
    z, q = ca.SX.sym("z", 2), ca.SX.sym("q")
    f = flow.functions[0](z)
    div = ca.trace(ca.jacobian(f, z))
    aug = ca.Function("aug", [ca.vertcat(z, q)], [ca.vertcat(f, div)])
    h = orbit.period / len(orbit.nodes)
    total = 0.0
    for node in orbit.nodes:  # one integral per shooting segment, from its node
        total += float(integrate(aug, np.r_[node, 0.0], np.array([0.0, h]), rtol=1e-12)[-1, 2])
    return float(np.linalg.det(orbit.impact.saltation) * np.exp(total))


def log_slope(eps, errors) -> float:
    """The least-squares slope of ``log(errors)`` against ``log(eps)``.

    Parameters
    ----------
    eps, errors : array_like
        Positive values.

    Returns
    -------
    float
        The fitted exponent ``p`` of ``errors ~ eps^p``.
    """
    return float(np.polyfit(np.log(np.asarray(eps, dtype=float)), np.log(np.asarray(errors, dtype=float)), 1)[0])


@dataclass(frozen=True)
class SmoothingPoint:
    """One model's numbers at the comparison point (the crossing of ``x = 0`` with ``v > 0``, away from the contacts).

    Attributes
    ----------
    eps : float
        The contact parameter (0 for the rigid model).
    v_top : float
        The orbit's speed at the comparison point.
    multiplier : float
        The half-period map's multiplier from the monodromy.
    liouville : float
        The same from Liouville's formula (:func:`liouville_multiplier`).
    trivial_multiplier_error : float
        ``|M f(z0) - f(z0)| / |f(z0)|``: the monodromy's own accuracy.
    closed_loop_multiplier : float
        The linear feedback's multiplier per half period.
    P_top : float
        ``P`` at the comparison point (``n = 2``: a scalar, the same in any orthonormal transverse frame).
    gain_top : numpy.ndarray
        The linear feedback's gain on the state there, ``K Z^T`` (``1 x 2``, independent of the frame's sign).
    tube_radius : float
        The orbit's smallest radius of curvature in ``(x, v)`` over the flight: beyond it from the orbit the phase of
        the (Euclidean) phase-indexed coordinates is no longer the closest point's, and the feedback in those
        coordinates is not defined.
    riccati_route : str
        How the Riccati solution was obtained and certified (:mod:`orbitlib.core.hybrid_riccati`).
    transverse_error : float
        The larger of the transverse system's symplecticity and frame errors: the accuracy of the integration
        through the contact.
    spread : float
        ``|P_top(rtol) - P_top(10 rtol)|``: how much ``P`` moves when the integrator's tolerance is loosened tenfold
        (0 for the rigid model, computed at one tolerance).
    """

    eps: float
    v_top: float
    multiplier: float
    liouville: float
    trivial_multiplier_error: float
    closed_loop_multiplier: float
    P_top: float
    gain_top: np.ndarray = field(repr=False)
    tube_radius: float = np.inf
    riccati_route: str = ""
    transverse_error: float = 0.0
    spread: float = 0.0


@dataclass(frozen=True)
class SmoothingStudy:
    """The smooth models against the rigid one as ``eps -> 0`` (:func:`smoothing_study`).

    Attributes
    ----------
    rigid : SmoothingPoint
        The rigid model's numbers.
    points : tuple of SmoothingPoint
        The smooth models', by decreasing ``eps``.
    """

    rigid: SmoothingPoint
    points: tuple

    @property
    def eps(self) -> np.ndarray:
        """The contact parameters."""
        return np.array([p.eps for p in self.points])

    @property
    def resolved(self) -> np.ndarray:
        """Where ``P`` is resolved: its spread between two tolerances is below a tenth of its distance to the rigid
        model's (elsewhere the integration through the contact, not the model, sets the number)."""
        return np.array([p.spread < 0.1 * abs(p.P_top - self.rigid.P_top) for p in self.points])

    def errors(self) -> dict:
        """Each quantity's error against the rigid model, per ``eps``.

        Returns
        -------
        dict
            ``{"orbit (v_top)", "multiplier", "closed-loop multiplier", "P", "gain"}`` -> arrays (the gain's error is
            the 2-norm).
        """
        r = self.rigid
        return {"orbit (v_top)": np.array([abs(p.v_top - r.v_top) for p in self.points]),
                "multiplier": np.array([abs(p.liouville - r.liouville) for p in self.points]),
                "closed-loop multiplier": np.array([abs(p.closed_loop_multiplier - r.closed_loop_multiplier)
                                                    for p in self.points]),
                "P": np.array([abs(p.P_top - r.P_top) for p in self.points]),
                "gain": np.array([float(np.linalg.norm(p.gain_top - r.gain_top)) for p in self.points])}

    def slopes(self) -> dict:
        """The fitted exponents of :meth:`errors` against ``eps`` (:func:`log_slope`): the orbit and the multiplier
        (Liouville's formula, no variational equation) over all ``eps``, the quantities of the Riccati solution over
        the :attr:`resolved` ones.

        Returns
        -------
        dict
            Quantity -> exponent (NaN with fewer than two resolved values).
        """
        ok = self.resolved
        out = {}
        for k, v in self.errors().items():
            sel = np.ones_like(ok) if k in ("orbit (v_top)", "multiplier") else ok
            out[k] = log_slope(self.eps[sel], v[sel]) if sel.sum() >= 2 else float("nan")
        return out


def _top_phase(orbit: HybridOrbit) -> float:
    """The phase of the flight where ``x = 0`` with ``v > 0``: 0 on the smooth model's flight (it starts there), the
    root of ``x(t)`` on the rigid one's (it runs from ``-c`` to ``c``)."""
    if abs(orbit.z0[0]) < 1e-9:
        return 0.0
    return brentq(lambda t: float(orbit.sample(np.array([t]))[0][0]), 0.0, orbit.period, xtol=1e-14)


def _contact_times(orbit: HybridOrbit, eps: float) -> np.ndarray:
    """Dense times over the smooth contact (around ``v = 0``, ``+-6 eps``) and a uniform grid of the flight."""
    t = np.linspace(0.0, orbit.period, 2001)
    v = orbit.sample(t)[:, 1]
    i = int(np.flatnonzero(np.diff(np.sign(v)) != 0)[0])
    tc = brentq(lambda s: float(orbit.sample(np.array([s]))[0][1]), t[i], t[i + 1], xtol=1e-14)
    return np.union1d(t, np.clip(tc + np.linspace(-6.0, 6.0, 2001) * eps, 0.0, orbit.period))


def _curvature_radius(system: HybridSystem, z: np.ndarray) -> float:
    """``|f|^3 / |f x Df f|`` at ``z``: the planar orbit's radius of curvature there."""
    f = system.flow.drift(z)
    df = np.array(system.flow.drift_jacobian_fn(z)) @ f
    return float(np.linalg.norm(f) ** 3 / max(abs(f[0] * df[1] - f[1] * df[0]), 1e-300))


def _tube_radius(system: HybridSystem, orbit: HybridOrbit, times: np.ndarray) -> float:
    """The smallest radius of curvature of the planar orbit: the smallest over ``times``, refined by a bounded scalar
    minimisation between the neighbours of the smallest sample (the contact's U-turn lasts ``~eps^2 / |v|``, far
    below any fixed grid's spacing)."""
    t = np.asarray(times, dtype=float)
    Z = orbit.sample(t)
    r = np.array([_curvature_radius(system, z) for z in Z])
    i = int(np.argmin(r))
    lo, hi = t[max(i - 2, 0)], t[min(i + 2, len(t) - 1)]
    if hi <= lo:
        return float(r[i])
    res = minimize_scalar(lambda s: _curvature_radius(system, orbit.sample(np.array([s]))[0]), bounds=(lo, hi),
                          method="bounded", options={"xatol": 1e-6 * (hi - lo)})
    return float(min(r[i], res.fun))


def _gain(system: HybridSystem, z: np.ndarray, Z: np.ndarray, P: np.ndarray, R: np.ndarray) -> np.ndarray:
    """The linear feedback's gain on the state, ``K Z^T`` with ``K = 1/2 R^-1 (Z^T g)^T P``."""
    return 0.5 * np.linalg.solve(R, (Z.T @ system.flow.input_matrix(z)).T @ P) @ Z.T


def _rigid_point(system: HybridSystem, orbit: HybridOrbit, Q, R) -> SmoothingPoint:
    """The rigid model's numbers: the certified hybrid Riccati solution, continued to the comparison point."""
    ric = hybrid_riccati(hybrid_transverse(orbit, QuadraticCost(Q, R), rtol=1e-12), rtol=1e-12)
    gamma, Z, P = continued_solution(ric, [_top_phase(orbit)], rtol=1e-12)
    return SmoothingPoint(0.0, float(gamma[0][1]), float(orbit.floquet_multipliers[1].real),
                          liouville_multiplier(orbit), orbit.trivial_multiplier_error,
                          float(np.abs(ric.closed_loop_multipliers).max()), float(P[0][0, 0]),
                          _gain(system, gamma[0], Z[0], P[0], R), _tube_radius(system, orbit,
                                                                            np.linspace(0, orbit.period, 2001)),
                          ric.route, max(ric.transverse.symplecticity_error, ric.transverse.frame_error))


def _smooth_point(system: HybridSystem, orbit: HybridOrbit, eps: float, Q, R, rtol: float) -> SmoothingPoint:
    """A smooth model's numbers: its flight starts at the comparison point, where ``P(0+)`` is the stable
    subspace's (:func:`~orbitlib.core.hybrid_riccati.subspace_riccati`; the backward sweep does not converge through
    a stiff contact)."""
    tr = hybrid_transverse(orbit, QuadraticCost(Q, R), rtol=rtol, tol=1e-5)
    sub = subspace_riccati(tr)
    return SmoothingPoint(eps, float(orbit.z0[1]), float(orbit.floquet_multipliers[1].real),
                          liouville_multiplier(orbit), orbit.trivial_multiplier_error,
                          float(np.abs(sub.closed_loop_multipliers).max()), float(sub.P[0][0, 0]),
                          _gain(system, orbit.z0, tr.frames[0], sub.P[0], R),
                          _tube_radius(system, orbit, _contact_times(orbit, eps)), "stable subspace (no sweep)",
                          max(tr.symplecticity_error, tr.frame_error))


def smoothing_study(eps_values=(1e-2, 5e-3, 2e-3, 1e-3, 5e-4, 2e-4, 1e-4), *, mu: float = 0.5, wall: float = 1.0,
                    restitution: float = 0.6, Q=((1.0,),), R=((1.0,),), rtol: float = 1e-13) -> SmoothingStudy:
    """The rigid and the smooth walled Van der Pol oscillator through the same linear pipeline, at each ``eps``.

    For each model: the orbit (shooting with CVODES' BDF), its multiplier two ways (the monodromy and Liouville's
    formula), the Riccati solution with its closed-loop multiplier, ``P`` and the gain at the comparison point (``x =
    0``, ``v > 0``, far from the contacts), and the tube radius of the phase-indexed coordinates. Each smooth model is
    computed at ``rtol`` and at ``10 rtol``; the difference of ``P`` is its ``spread`` (:attr:`SmoothingStudy.resolved`).

    Parameters
    ----------
    eps_values : sequence of float, optional
        The contact parameters, decreasing.
    mu, wall, restitution : float, optional
        The model (:func:`walled_vdp`).
    Q, R : array_like, optional
        The weights (``1 x 1``).
    rtol : float, optional
        CVODES' relative tolerance for the smooth models (their stiff contacts): the orbits, the frames and the
        Hamiltonian flights.

    Returns
    -------
    SmoothingStudy
        The rigid and the smooth models' numbers (errors and slopes by its methods).
    """
    Q, R = np.atleast_2d(np.asarray(Q, dtype=float)), np.atleast_2d(np.asarray(R, dtype=float))
    rigid_sys = walled_vdp(mu, wall, restitution)
    rigid = find_hybrid_orbit(rigid_sys, [-wall, 1.0], 2.0, rtol=1e-12)
    ref = _rigid_point(rigid_sys, rigid, Q, R)
    points, guess = [], None
    for eps in eps_values:
        system = smoothed_walled_vdp(eps, mu, wall, restitution)
        z_guess = guess if guess is not None else [0.0, ref.v_top]
        pair = []
        for tol in (rtol, 10 * rtol):
            orbit = find_hybrid_orbit(system, z_guess, 0.5 * rigid.period, segments=16, rtol=tol, tol=1e-9,
                                      multiplier_tol=1e-3)
            pair.append(_smooth_point(system, orbit, float(eps), Q, R, tol))
            if tol == rtol:
                guess = orbit.z0
        points.append(replace(pair[0], spread=abs(pair[0].P_top - pair[1].P_top)))
    return SmoothingStudy(ref, tuple(points))
