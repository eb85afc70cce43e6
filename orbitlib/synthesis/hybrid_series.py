"""The value function across impacts: the power-series solution of the HJE on a hybrid orbit, with its jump condition.

On the flight of a hybrid orbit (:mod:`orbitlib.core.hybrid`) the coordinates are Hale's, ``z = psi(x0, xa) =
gamma(x0) + Z(x0) xa`` (eq. (3) [def_trafo_Hale]; ``Z`` transported along the flight from ``Z(0+)``,
:mod:`orbitlib.core.hybrid_riccati`), and the HJE of the cost ``int 1/2 xa^T Q xa + u^T R u dt`` is
eq. (6) [HJE_newCordinate] with ``F = Dpsi^-1 f(psi)``, ``G = Dpsi^-1 g(psi)``, ``Dpsi = [f(gamma) + Z' xa, Z]``. Its solution
has, as on a smooth orbit (:mod:`orbitlib.synthesis.series`), the expansion

``V(x0, xa) = 1/2 xa^T P(x0) xa + sum_{j=3..d} V_j(x0, xa) + O(|xa|^(d+1))``

whose degree-``j`` part solves the homological equation ``L_j V_j = dV_j/dx0 + dV_j/dxa . A_cl xa = r_j :=
-[H(x, dV^{<j}/dx)]_j`` along the flight. What closes the problem is not periodicity but the impact.

**The jump condition.** The optimal cost-to-go is continuous along trajectories across the impact: a state on the
guard costs what its reset costs, ``V-(z) = V+(reset(z))`` for ``guard(z) = 0``. In the coordinates a state just
before the impact is ``z- = psi(s-, xa-)``, where ``s- = T + delta-(xa-)`` is the phase at which the state with
transverse part ``xa-`` meets the guard (a perturbed state strikes early or late, ``delta- = O(|xa-|)``); its reset
``z+ = reset(z-)`` has the phase ``s+ = delta+(xa-)`` (the root of ``gamma'(s)^T (z+ - gamma(s)) = 0`` near ``0``) and
the transverse part ``xa+ = Z(s+)^T (z+ - gamma(s+))``. This is the nonlinear transverse reset map (with the
impact-time shift in it), and the jump condition is

``J(xa-) := V(s+(xa-), xa+(xa-)) - V(T + delta-(xa-), xa-) = 0``   for all small ``xa-``.

Its degree-2 part is the hybrid Riccati jump ``P(T-) = Pi^T P(0+) Pi`` (``xa+ = Pi xa- + O(2)``,
``Pi = Z(0+)^T Xi Z(T-)``). At degree ``j >= 3``, ``V_j`` enters ``[J]_j`` only through ``V_j(0, Pi xa-) -
V_j(T, xa-)``, since ``delta+-`` shift the phase at higher order; so

``c_j(T) - C_j(Pi) c_j(0) = [J(V^{<j})]_j``,

where ``c_j`` are the coefficients of ``V_j`` and ``C_j(Pi)`` the substitution ``xa -> Pi xa`` on degree-``j``
polynomials. ``[J(V^{<j})]_j`` involves the lower orders and their ``x0``-derivatives at ``T`` and ``0`` (a
Taylor expansion in the phase shifts) and the Taylor coefficients of the reset map: all are computed by automatic
differentiation of one CasADi expression in which ``delta-`` and ``delta+`` are Newton iterations on the guard and on
the orthogonality condition (``ceil(log2(d + 1))`` steps from 0 are exact to degree ``d``, as a power series).
``J`` is linear in ``V``, so its Taylor coefficients are two fixed matrices applied to ``V``'s Taylor data at ``T``
and at ``0``.

**Solution.** The coefficients live on ``[a, b] = [-margin T, (1 + margin) T]``: the flight's functions continued
past both ends by the flow and the Riccati equation (:func:`~orbitlib.core.hybrid_riccati.continued_solution`), so a
state that strikes late (``s > T``) or lands early (``s < 0``) has its value, and the derivatives at ``0`` and ``T``
are interior. They are sampled at Chebyshev-Lobatto points and interpolated in Chebyshev polynomials
(:class:`~orbitlib.core.chebyshev.ChebyshevInterpolant`). Between consecutive nodes the homological equation is
``c_i = C_j(Phi_i) c_{i+1} - w_i`` (the closed loop's transition ``Phi_i`` and the transported source ``w_i`` by
Gauss-Legendre quadrature, as on a smooth orbit); running it backward from the last node expresses every ``c_i`` in
that node's, and the jump condition at the interpolated ``c_j(T)`` and ``c_j(0)`` fixes it: a linear system of
the size of the degree's monomials, uniquely solvable when no product of ``j`` closed-loop multipliers of the
hybrid step (``Pi Phi_cl``) equals 1 (all lie inside the unit circle for the stabilizing ``P``).

**Certificate.** The HJE's Taylor coefficients ``[H(x, dV/dx)]_j``, ``j = 2..d``, at phases between the nodes
(``gamma`` and ``Z`` integrated there anew, ``x0``-derivatives from the interpolant), and the jump's
``[J(V)]_j``, ``j = 2..d``, from the finished interpolant, each relative to the size of its terms
(:class:`HybridSeriesCertificate`).

The feedback of Theorem 3 is ``u = -1/2 R^-1 G^T dV/dx`` with ``G = Dpsi^-1 g(z)``
(:meth:`HybridSeriesSolution.casadi_input`); its phase is the caller's (the phase-indexed coordinates of
:mod:`orbitlib.control.hybrid_loop`), or the state's own (:meth:`HybridSeriesSolution.phase`, decided across the impact
from the state alone, as the exported C controller of :mod:`orbitlib.synthesis.hybrid_controller` does).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import cached_property
from math import ceil, factorial, log2

import casadi as ca
import numpy as np

from ..core.chebyshev import ChebyshevInterpolant, chebyshev_nodes
from ..core.checks import finite_vector, positive_float, positive_int, require_instance
from ..core.hybrid_riccati import HybridRiccati, constant_weights, continued_solution, hale_transport
from ..core.integrate import checked, cvodes_integrator
from ..errors import OutsideTubeError, SeriesAccuracyError, SeriesInputError, UnitCircleMultiplierError
from .hje_taylor import PhaseData, gauss_legendre, hamiltonian_terms, order_residuals, quadratic_poly, taylor_matrix
from .polynomials import MonomialBasis, monomial_basis

__all__ = ["HybridSeriesCertificate", "HybridSeriesSolution", "solve_hybrid_series", "jump_matrices", "flow_taylor",
           "hale_jacobian"]

#: Largest degree accepted by :func:`solve_hybrid_series`.
MAX_DEGREE = 8
#: The integrator's relative tolerance for the flight's data (the series' accuracy is set by it).
SERIES_RTOL = 1e-12
#: Equally spaced phases of the interval from whose nearest :meth:`HybridSeriesSolution.phase` starts Newton.
PHASE_SCAN = 512
#: Newton on the foot-point condition: converged after a step below ``PHASE_TOL (b - a)`` (the step applied: on a
#: smooth condition the next would be below ``1e-20 (b - a)``), at most ``PHASE_MAX_ITER`` steps. The exported C uses
#: the same rule on its piecewise tables, which jump by up to their tolerance between pieces: a root at a piece's end
#: may have no exact root there, and a tighter rule would not converge.
PHASE_TOL, PHASE_MAX_ITER = 1e-10, 30


# --------------------------------------------------------------------------------------------------------------
# data along the flight
# --------------------------------------------------------------------------------------------------------------
def hale_jacobian(system, gamma, Z, xa):
    """``Dpsi = [f(gamma) + Z' xa, Z]``, the Jacobian of Hale's embedding ``psi(x0, xa) = gamma(x0) + Z(x0) xa``
    (eq. (3) [def_trafo_Hale]) with ``Z'`` Hale's transport, as a CasADi expression of ``gamma``, ``Z`` and ``xa``.

    Parameters
    ----------
    system : orbitlib.core.system.ControlSystem
        The flow.
    gamma : casadi.SX
        A point of the orbit, ``n``.
    Z : casadi.SX
        Hale's frame there, ``n x (n - 1)``.
    xa : casadi.SX
        The transverse coordinates, ``n - 1``.

    Returns
    -------
    casadi.SX
        ``Dpsi``, ``n x n``.
    """
    f0, dZ, _, _ = hale_transport(system, gamma, Z, np.eye(system.m))
    return ca.horzcat(f0 + ca.mtimes(dZ, xa), Z)


def _flight_taylor_function(system, basis: MonomialBasis, order: int) -> ca.Function:
    """``(gamma, Z) -> (F, G)`` Taylor coefficients in ``xa`` up to ``order`` at a point of the orbit with Hale's frame
    there: ``F = Dpsi^-1 f(gamma + Z xa)``, ``G = Dpsi^-1 g(gamma + Z xa)``, ``Dpsi = [f(gamma) + Z' xa, Z]`` (layout
    of :func:`orbitlib.synthesis.series.taylor_matrix`: ``F`` ``n x size``, ``vec G`` ``(n m) x size``)."""
    n, m, k = system.n, system.m, system.n - 1
    gamma, Zv, xa = ca.SX.sym("gamma", n), ca.SX.sym("Z", n * k), ca.SX.sym("xa", k)
    Z = ca.reshape(Zv, n, k)
    z = gamma + ca.mtimes(Z, xa)
    f_fn, g_fn = system.functions
    Dpsi = hale_jacobian(system, gamma, Z, xa)
    E = ca.vertcat(ca.solve(Dpsi, f_fn(z)), ca.vec(ca.solve(Dpsi, g_fn(z))))
    M = taylor_matrix(E, xa, basis, order)
    return ca.Function("flight_taylor", [gamma, Zv], [M[:n, :], M[n:, :]])


def _flight_data(system, taylor: ca.Function, basis: MonomialBasis, t, gamma, frames, Q) -> PhaseData:
    """The Taylor data of ``F`` and ``G`` at the samples ``(t, gamma, Z)`` (one mapped call)."""
    n, m, N = system.n, system.m, len(t)
    Fm, Gm = taylor.map(N)(ca.DM(gamma.T), ca.DM(frames.transpose(0, 2, 1).reshape(N, -1).T))
    F = np.array(Fm, dtype=float).reshape(n, N, basis.size).transpose(1, 0, 2)
    G = np.array(Gm, dtype=float).reshape(n * m, N, basis.size).transpose(1, 0, 2)
    G = G.reshape(N, m, n, basis.size).transpose(0, 2, 1, 3)
    if not (np.all(np.isfinite(F)) and np.all(np.isfinite(G))):
        raise SeriesInputError("the Taylor coefficients of F or G about the hybrid orbit are not finite at some "
                               "phase: the model is not smooth along the flight")
    return PhaseData(np.asarray(t, dtype=float), F, G, np.broadcast_to(Q, (N,) + Q.shape).copy())


def _segment_transitions(riccati: HybridRiccati, t, gamma, frames, P, sigma, rtol: float):
    """``Phi(t_i + h_i sigma_q, t_i)`` (``(N, Q, k, k)``) and ``Phi_i = Phi(t_{i+1}, t_i)`` of the closed loop
    ``A - Rbar P`` on each segment between consecutive nodes, from the identity (forward, the closed loop's stable
    direction), the orbit, the frame and ``P`` carried along from the node; one mapped CVODES call."""
    tr = riccati.transverse
    system, n, k = tr.orbit.system.flow, tr.orbit.system.n, tr.orbit.system.n - 1
    Q, R = constant_weights(tr.cost, k, system.m)
    v = ca.SX.sym("v", n + n * k + 2 * k * k)
    h = ca.SX.sym("h")
    Z = ca.reshape(v[n:n + n * k], n, k)
    Pm = ca.reshape(v[n + n * k:n + n * k + k * k], k, k)
    Y = ca.reshape(v[n + n * k + k * k:], k, k)
    f, dZ, A, Rbar = hale_transport(system, v[:n], Z, R)
    minus_dP = ca.mtimes(A.T, Pm) + ca.mtimes(Pm, A) - ca.mtimes([Pm, Rbar, Pm]) + ca.DM(Q)
    ode = h * ca.vertcat(f, ca.vec(dZ), -ca.vec(minus_dP), ca.vec(ca.mtimes(A - ca.mtimes(Rbar, Pm), Y)))
    grid = [float(s) for s in sigma] + [1.0]
    integ = cvodes_integrator("hybrid_series_transitions", {"x": v, "p": h, "ode": ode}, 0.0, grid, rtol=rtol)
    N = len(t) - 1
    x0 = np.hstack([gamma[:N], frames[:N].transpose(0, 2, 1).reshape(N, -1), P[:N].transpose(0, 2, 1).reshape(N, -1),
                    np.tile(np.eye(k).ravel(), (N, 1))]).T
    out = integ.map(N)(x0=ca.DM(x0), p=ca.DM(np.diff(t)).T)
    xf = checked(out["xf"], "the closed loop's transition matrices along the hybrid orbit's flight")
    Yv = xf[n + n * k + k * k:].reshape(k, k, N, len(grid)).transpose(2, 3, 1, 0)
    return Yv[:, :-1], Yv[:, -1]


# --------------------------------------------------------------------------------------------------------------
# the jump condition
# --------------------------------------------------------------------------------------------------------------
def flow_taylor(system, z, Z, order: int) -> tuple[np.ndarray, np.ndarray]:
    """The Taylor coefficients in time of the orbit and of Hale's frame through ``(z, Z)``: the Lie series of the
    transport ``(z, Z)' = (f(z), (e' e^T - e e'^T) Z)`` (eq. (3) [def_trafo_Hale]), by automatic differentiation.

    Parameters
    ----------
    system : ControlSystem
        The flow.
    z : array_like
        A point of the orbit, shape ``(n,)``.
    Z : array_like
        Hale's frame there, shape ``(n, n - 1)``.
    order : int
        The highest order.

    Returns
    -------
    tuple of numpy.ndarray
        ``(gamma_k, Z_k)``: ``gamma^(k) / k!`` and ``Z^(k) / k!`` for ``k = 0..order``, shapes ``(order + 1, n)`` and
        ``(order + 1, n, n - 1)``.
    """
    n, k = system.n, system.n - 1
    w = ca.SX.sym("w", n + n * k)
    f, dZ, _, _ = hale_transport(system, w[:n], ca.reshape(w[n:], n, k), np.eye(system.m))
    F = ca.vertcat(f, ca.vec(dZ))
    terms, d = [w], w
    for _ in range(int(order)):
        d = ca.mtimes(ca.jacobian(d, w), F)
        terms.append(d)
    fn = ca.Function("lie_series", [w], [ca.horzcat(*terms)])
    W = np.array(fn(np.r_[np.asarray(z, dtype=float), np.asarray(Z, dtype=float).ravel(order="F")]), dtype=float)
    W = W / np.array([float(factorial(j)) for j in range(int(order) + 1)])[None, :]
    return W[:n].T.copy(), W[n:].T.reshape(-1, k, n).transpose(0, 2, 1).copy()


def _polynomial(coeffs: np.ndarray, s):
    """``sum_k coeffs[k] s^k`` (Horner) for numeric coefficients (``(K, *shape)``, flattened row-major) and the
    CasADi scalar ``s``."""
    c = coeffs.reshape(coeffs.shape[0], -1)
    out = ca.DM(c[-1])
    for row in c[-2::-1]:
        out = out * s + ca.DM(row)
    return out


def _pairs(basis: MonomialBasis) -> list[tuple[int, int]]:
    """``(k, i)``: the phase power ``k`` and the monomial ``i`` (degree 2..d) of the terms ``delta^k xa^alpha_i`` of
    ``V``'s Taylor expansion in the phase that reach degree ``<= d``."""
    d = basis.degree
    degs = basis.degrees
    return [(kk, i) for i in range(basis.offsets[2], basis.size) for kk in range(d - int(degs[i]) + 1)]


def jump_matrices(riccati: HybridRiccati, gamma: ChebyshevInterpolant, frames: ChebyshevInterpolant,
                  basis: MonomialBasis) -> tuple[np.ndarray, np.ndarray, list]:
    """The Taylor coefficients in ``xa-`` of the two sides of the jump condition (module text), as matrices.

    For each pair ``(k, i)`` (a power ``k`` of the phase shift and a monomial ``i`` of degree 2..d with
    ``k + deg i <= d``): the coefficients of ``delta+(xa-)^k (xa+(xa-))^alpha_i`` (the post-impact
    side, expanded about ``0``) and of ``delta-(xa-)^k (xa-)^alpha_i`` (the pre-impact side, about ``T``), up to
    degree ``d``, with ``gamma`` and ``Z`` in the impact's Newton iterations taken from their
    interpolants' values at ``T`` and ``0`` and expanded in the phase by their Lie series (:func:`flow_taylor`,
    exact derivatives: a Chebyshev interpolant's fifth derivative is wrong in its second digit).

    Parameters
    ----------
    riccati : HybridRiccati
        The hybrid Riccati solution (its orbit, guard and reset).
    gamma, frames : ChebyshevInterpolant
        The orbit and Hale's frame on an interval containing ``[0, T]`` in its interior.
    basis : MonomialBasis
        The basis in ``xa`` (``k = n - 1`` variables, degree ``d``).

    Returns
    -------
    tuple
        ``(E_plus, E_minus, pairs)``: ``basis.size x len(pairs)`` each, so that ``[J(V)] = E_plus v(0) - E_minus v(T)``
        with ``v(t)[p] = c_i^(k)(t) / k!`` for ``p = (k, i)``.
    """
    orbit = riccati.transverse.orbit
    system = orbit.system
    n, k, d, T = system.n, system.n - 1, basis.degree, orbit.period
    guard, reset = system.functions
    order = d + 1
    gT, ZT = flow_taylor(system.flow, gamma(T), frames(T), order)
    g0, Z0 = flow_taylor(system.flow, gamma(0.0), frames(0.0), order)
    xa = ca.SX.sym("xa", k)
    s, zs = ca.SX.sym("s"), ca.SX.sym("z", n)

    def curve(gc, Zc, phase):
        return _polynomial(gc, phase), ca.reshape(_polynomial(Zc, phase), k, n).T  # samples of Z, row-major

    # pre-impact side: the phase shift delta- at which gamma(T + s) + Z(T + s) xa meets the guard
    gs, Zs = curve(gT, ZT, s)
    hit = guard(gs + ca.mtimes(Zs, xa))
    hit_fn = ca.Function("hit", [s, xa], [hit, ca.jacobian(hit, s)])
    g0s, Z0s = curve(g0, Z0, s)
    orth = ca.dot(ca.jacobian(g0s, s), zs - g0s)
    orth_fn = ca.Function("orth", [s, zs], [orth, ca.jacobian(orth, s)])
    steps = ceil(log2(d + 1))  # Newton from 0 is exact to degree 2^steps - 1 >= d
    dm = ca.SX(0.0)
    for _ in range(steps):
        c, dc = hit_fn(dm, xa)
        dm = dm - c / dc
    gm, Zm = curve(gT, ZT, dm)
    zp = reset(gm + ca.mtimes(Zm, xa))
    dp = ca.SX(0.0)
    for _ in range(steps):
        c, dc = orth_fn(dp, zp)
        dp = dp - c / dc
    gp, Zp = curve(g0, Z0, dp)
    xp = ca.mtimes(Zp.T, zp - gp)
    # the orbit maps to itself: the values at xa- = 0 (of the size of the orbit's closure error) are removed, so that
    # a monomial of degree i of xa+ or a power of the phase shifts has no terms below degree i
    at_orbit = lambda e: ca.evalf(ca.substitute(e, xa, ca.DM.zeros(k)))  # noqa: E731
    dm, dp, xp = dm - at_orbit(dm), dp - at_orbit(dp), xp - at_orbit(xp)
    pairs = _pairs(basis)
    mono_p, mono_m = basis.casadi_monomials(xp), basis.casadi_monomials(xa)
    plus = ca.vertcat(*[dp ** kk * mono_p[i] for kk, i in pairs])
    minus = ca.vertcat(*[dm ** kk * mono_m[i] for kk, i in pairs])
    Mp, Mm = (np.array(ca.evalf(taylor_matrix(e, xa, basis, d)), dtype=float).T for e in (plus, minus))
    return Mp, Mm, pairs


def _taylor_data(interp: ChebyshevInterpolant, t0: float, pairs: list, degree: int) -> np.ndarray:
    """``v[p] = c_i^(k)(t0) / k!`` for the pairs ``p = (k, i)`` (module text)."""
    tay = interp.taylor(t0, degree)  # (degree + 1, size)
    return np.array([tay[kk, i] for kk, i in pairs])


# --------------------------------------------------------------------------------------------------------------
# results
# --------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class HybridSeriesCertificate:
    """A-posteriori accuracy of the hybrid series.

    Attributes
    ----------
    order_residuals : tuple
        For ``j = 2..d``: ``max |[H(x, dV/dx)]_j|`` at phases between the nodes, relative to the size of the HJE's
        terms (``j = 2``: the Riccati residual of eq. (11) [p1Riccati]).
    jump_residuals : tuple
        For ``j = 2..d``: ``max |[J(V)]_j|`` of the jump condition (module text), relative to the size of its terms
        (``j = 2``: the Riccati jump ``P(T-) - Pi^T P(0+) Pi``).
    tail_ratio : float
        Chebyshev resolution of the coefficients (:meth:`~orbitlib.core.chebyshev.ChebyshevInterpolant.tail_ratio`,
        degrees 2..d).
    nodes : int
        Chebyshev-Lobatto nodes on ``[a, b]``.
    quadrature_points : int
        Gauss points per segment.
    closed_loop_multipliers : numpy.ndarray
        The hybrid closed loop's multipliers per step (``Pi Phi_cl``, from the hybrid Riccati solution).
    seconds : float
        Wall time of :func:`solve_hybrid_series`.
    """

    order_residuals: tuple
    jump_residuals: tuple
    tail_ratio: float
    nodes: int
    quadrature_points: int
    closed_loop_multipliers: np.ndarray = field(repr=False)
    seconds: float = 0.0

    def passed(self, tol: float = 1e-7) -> bool:
        """All order and jump residuals below ``tol``.

        Parameters
        ----------
        tol : float, optional
            The bound.

        Returns
        -------
        bool
            True if the certificate passes.
        """
        return max(self.order_residuals) <= tol and max(self.jump_residuals) <= tol


@dataclass(frozen=True)
class HybridSeriesSolution:
    """``V = 1/2 xa^T P(x0) xa + sum_{j=3..d} V_j(x0, xa)`` on a hybrid orbit, with its jump condition (module text).

    Attributes
    ----------
    degree : int
        The truncation degree ``d``.
    riccati : HybridRiccati
        The hybrid Riccati solution (``V_2``).
    nodes : numpy.ndarray
        The Chebyshev-Lobatto phases on ``[a, b]``.
    coefficients : ChebyshevInterpolant
        ``V``'s coefficients over the graded basis of degree ``<= d`` (degrees 0 and 1 are 0) as functions of the phase.
    gamma, frames : ChebyshevInterpolant
        The orbit and Hale's frame continued over ``[a, b]``.
    certificate : HybridSeriesCertificate
        The a-posteriori accuracy.
    jump : tuple
        ``(E_plus, E_minus, pairs)`` of :func:`jump_matrices` for these interpolants.
    """

    degree: int
    riccati: HybridRiccati = field(repr=False)
    nodes: np.ndarray = field(repr=False)
    coefficients: ChebyshevInterpolant = field(repr=False)
    gamma: ChebyshevInterpolant = field(repr=False)
    frames: ChebyshevInterpolant = field(repr=False)
    certificate: HybridSeriesCertificate = None
    jump: tuple = field(default=(), repr=False)

    @property
    def n(self) -> int:
        """State dimension ``n``."""
        return self.riccati.transverse.orbit.system.n

    @property
    def basis(self) -> MonomialBasis:
        """The graded monomial basis in ``xa`` of degree ``<= degree``."""
        return monomial_basis(self.n - 1, self.degree)

    @property
    def interval(self) -> tuple[float, float]:
        """``(a, b)``, the phases on which the coefficients are defined (the flight ``[0, T]`` continued)."""
        return self.coefficients.a, self.coefficients.b

    def _phase(self, s) -> float:
        """``s`` as a float inside :attr:`interval` (rounding beyond its ends clipped), or
        :class:`~orbitlib.errors.OutsideTubeError`."""
        a, b = self.interval
        s = float(s)
        slack = 1e-9 * (b - a)
        if not a - slack <= s <= b + slack:
            raise OutsideTubeError(f"the phase {s!r} lies outside the series' interval [{a:.6g}, {b:.6g}] (the flight "
                                   "continued by margin T past its ends): the state strikes later or lands earlier than "
                                   "the series reaches, or it is not a phase")
        return min(max(s, a), b)

    def value(self, s: float, xa) -> float:
        """``V(s, xa)``.

        Parameters
        ----------
        s : float
            The phase, inside :attr:`interval`.
        xa : array_like
            The transverse coordinates, shape ``(n - 1,)``.

        Returns
        -------
        float
            ``V``.

        Raises
        ------
        OutsideTubeError
            The phase lies outside :attr:`interval`.
        """
        xa = finite_vector(xa, self.n - 1, "xa", "HybridSeriesSolution.value")
        return float(self.coefficients(self._phase(s)) @ self.basis.monomials(xa[None])[0])

    def gradient(self, s: float, xa) -> np.ndarray:
        """``p = (dV/dx0, dV/dxa)`` at ``(s, xa)``.

        Parameters
        ----------
        s : float
            The phase, inside :attr:`interval`.
        xa : array_like
            The transverse coordinates, shape ``(n - 1,)``.

        Returns
        -------
        numpy.ndarray
            ``p``, shape ``(n,)``.

        Raises
        ------
        OutsideTubeError
            The phase lies outside :attr:`interval`.
        """
        xa = finite_vector(xa, self.n - 1, "xa", "HybridSeriesSolution.gradient")
        s = self._phase(s)
        mono, grads = self.basis.monomials_and_gradients(xa[None])
        c = self.coefficients(s)
        return np.r_[self.coefficients(s, derivative=1) @ mono[0], grads[0] @ c]

    @cached_property
    def _input_function(self) -> ca.Function:
        tr = self.riccati.transverse
        system = tr.orbit.system.flow
        n, k = system.n, system.n - 1
        z, s, sigma = ca.SX.sym("z", n), ca.SX.sym("s"), ca.SX.sym("sigma")
        a, b = self.interval
        sc = ca.fmin(ca.fmax(s, a), b)
        g = self.gamma.casadi(sc)
        Z = ca.reshape(self.frames.casadi(sc), k, n).T
        xa, xs = ca.mtimes(Z.T, z - g), ca.SX.sym("xa", k)
        Dpsi = hale_jacobian(system, g, Z, xa)
        c = self.coefficients.casadi(sigma)  # d/ds before the clamp (a derivative through it halves at its ends)
        mono = self.basis.casadi_monomials(xs)
        p = ca.vertcat(ca.dot(ca.jacobian(c, sigma), mono), ca.gradient(ca.dot(c, mono), xs))
        p = ca.substitute(ca.substitute(p, xs, xa), sigma, sc)
        R_inv = np.linalg.inv(tr.cost.R_array())
        u = -0.5 * ca.mtimes([ca.DM(R_inv), system.functions[1](z).T, ca.solve(Dpsi.T, p)])
        return ca.Function("hybrid_series_input", [z, s], [u], ["z", "s"], ["u"])

    def casadi_input(self, z, s):
        """The feedback of Theorem 3, ``u = -1/2 R^-1 g(z)^T Dpsi^-T dV/dx`` at the state ``z`` with the phase ``s``
        (``xa = Z(s)^T (z - gamma(s))``), as a CasADi call (numbers or symbols).

        Parameters
        ----------
        z : array_like or casadi.SX
            The state, ``n``.
        s : float or casadi.SX
            Its phase (the phase-indexed coordinates of :mod:`orbitlib.control.hybrid_loop`). The compiled function
            clamps it to :attr:`interval` (outside, it is the input of another point of the orbit: its callers check
            the phase, as :func:`~orbitlib.control.hybrid_loop.simulate_hybrid_feedback` and :meth:`input` do).

        Returns
        -------
        casadi.DM or casadi.SX
            ``u`` (``m x 1``).
        """
        return self._input_function(z, s)

    def input(self, z, s: float) -> np.ndarray:
        """``u`` at the state ``z`` with the phase ``s`` (:meth:`casadi_input`) as a numpy vector.

        Parameters
        ----------
        z : array_like
            The state, shape ``(n,)``.
        s : float
            Its phase.

        Returns
        -------
        numpy.ndarray
            ``u``, shape ``(m,)``.

        Raises
        ------
        OutsideTubeError
            The phase lies outside :attr:`interval`.
        """
        z = finite_vector(z, self.n, "z", "HybridSeriesSolution.input")
        return np.array(self._input_function(z, self._phase(s)), dtype=float).reshape(-1)

    @cached_property
    def scan(self) -> tuple[np.ndarray, np.ndarray]:
        """``(s_i, gamma(s_i))`` at ``PHASE_SCAN`` equally spaced phases of :attr:`interval`, the starts of
        :meth:`phase` (the exported controller tables the same points)."""
        a, b = self.interval
        s = np.linspace(a, b, PHASE_SCAN)
        return s, self.gamma(s)

    def phase(self, z) -> float:
        """The phase of the state ``z``: the root of ``gamma'(s)^T (z - gamma(s)) = 0`` (the foot point of Hale's
        coordinates, eq. (3) [def_trafo_Hale]) on :attr:`interval`, by Newton from the nearest of :attr:`scan`.

        The phase is decided afresh from ``z`` at every call, so a state just before the impact gets a phase near
        ``T`` (beyond it if it strikes late) and its reset one near ``0`` (below it if it lands early): no memory of
        the last impact is needed. The steps are clamped to :attr:`interval`; at most ``PHASE_MAX_ITER`` of them,
        converged after a step below ``PHASE_TOL (b - a)``, with ``d/ds`` of the condition negative (a local
        minimum of the distance) at every step.

        Parameters
        ----------
        z : array_like
            The state, shape ``(n,)``.

        Returns
        -------
        float
            ``s`` in :attr:`interval`.

        Raises
        ------
        OutsideTubeError
            Newton does not converge inside the interval, or the distance has no local minimum there (the state is
            too far from the orbit, or strikes later or lands earlier than the series reaches).
        InvalidSettingsError
            ``z`` is not ``n`` finite numbers.
        """
        z = finite_vector(z, self.n, "z", "HybridSeriesSolution.phase")
        a, b = self.interval
        times, points = self.scan
        s = float(times[int(np.argmin(np.sum((points - z) ** 2, axis=1)))])
        for _ in range(PHASE_MAX_ITER):
            d = z - self.gamma(s)
            g1, g2 = self.gamma(s, 1), self.gamma(s, 2)
            c, dc = float(g1 @ d), float(g2 @ d - g1 @ g1)
            if not (np.isfinite(c) and dc < 0):
                break
            step = c / dc
            s = min(max(s - step, a), b)
            if abs(step) <= PHASE_TOL * (b - a):
                return s
        raise OutsideTubeError(f"no phase of the hybrid orbit for z = {np.array2string(z, precision=4)}: the foot-point "
                               f"condition has no converged local minimum of the distance in [{a:.6g}, {b:.6g}] (the "
                               "state is too far from the orbit, or strikes later or lands earlier than the series "
                               "reaches)")

    def coordinates(self, z) -> tuple[float, np.ndarray]:
        """``(s, xa)`` of the state ``z``: its :meth:`phase` and ``xa = Z(s)^T (z - gamma(s))``.

        Parameters
        ----------
        z : array_like
            The state, shape ``(n,)``.

        Returns
        -------
        tuple
            ``(s, xa)``.

        Raises
        ------
        OutsideTubeError
            The state has no phase (:meth:`phase`).
        InvalidSettingsError
            ``z`` is not ``n`` finite numbers.
        """
        s = self.phase(z)
        return s, self.frames(s).T @ (np.asarray(z, dtype=float) - self.gamma(s))

    def feedback(self, z) -> np.ndarray:
        """The feedback of Theorem 3 as a function of the state alone, ``u(z) = input(z, phase(z))``.

        Parameters
        ----------
        z : array_like
            The state, shape ``(n,)``.

        Returns
        -------
        numpy.ndarray
            ``u``, shape ``(m,)``.

        Raises
        ------
        OutsideTubeError
            The state has no phase (:meth:`phase`).
        InvalidSettingsError
            ``z`` is not ``n`` finite numbers.
        """
        return self.input(z, self.phase(z))

    def linear_gain(self, s: float) -> np.ndarray:
        """``K(s) = 1/2 R^-1 (Z(s)^T g(gamma(s)))^T P(s)`` with ``P`` the series' degree-2 part (the linear feedback
        ``u = -K(s) xa`` of the hybrid Riccati solution, eq. (11) [p1Riccati], continued over :attr:`interval`).

        Parameters
        ----------
        s : float
            The phase, inside :attr:`interval`.

        Returns
        -------
        numpy.ndarray
            ``K``, shape ``(m, n - 1)``.

        Raises
        ------
        OutsideTubeError
            The phase lies outside :attr:`interval`.
        """
        s = self._phase(s)
        tr = self.riccati.transverse
        R_inv = np.linalg.inv(tr.cost.R_array())
        B = self.frames(s).T @ tr.orbit.system.flow.input_matrix(self.gamma(s))
        return 0.5 * R_inv @ B.T @ self.quadratic(s)

    def quadratic(self, s) -> np.ndarray:
        """``P(s)``, the Hessian in ``xa`` of the series' degree-2 part ``1/2 xa^T P(s) xa``.

        Parameters
        ----------
        s : float or array_like
            The phase or phases, inside :attr:`interval`.

        Returns
        -------
        numpy.ndarray
            ``P``, shape ``(n - 1, n - 1)``, or ``(*s.shape, n - 1, n - 1)`` for an array of phases.

        Raises
        ------
        OutsideTubeError
            A phase lies outside :attr:`interval`.
        """
        s = np.asarray(s, dtype=float)
        c = self.coefficients(np.array([self._phase(v) for v in s.ravel()]))  # (N, size)
        k = self.n - 1
        P = np.zeros((len(c), k, k))
        for b, e in enumerate(self.basis.exponents):
            if e.sum() != 2:
                continue
            i = np.flatnonzero(e)
            if i.size == 1:
                P[:, i[0], i[0]] = 2.0 * c[:, b]
            else:
                P[:, i[0], i[1]] = P[:, i[1], i[0]] = c[:, b]
        return P.reshape(s.shape + (k, k))

    def _coordinates_map(self, s: float, xa: np.ndarray):
        """``z = psi(s, xa)`` and ``Dpsi(s, xa) = [f(gamma) + Z' xa, Z]`` from the interpolants (numbers)."""
        s = float(self._phase(s))
        g, Z = self.gamma(s), self.frames(s)
        return g + Z @ xa, np.array(self._embedding_jacobian(g, Z.ravel(order="F"), xa), dtype=float)

    @cached_property
    def _embedding_jacobian(self) -> ca.Function:
        system = self.riccati.transverse.orbit.system.flow
        n, k = system.n, system.n - 1
        g, Zv, xa = ca.SX.sym("g", n), ca.SX.sym("Z", n * k), ca.SX.sym("xa", k)
        return ca.Function("Dpsi", [g, Zv, xa], [hale_jacobian(system, g, ca.reshape(Zv, n, k), xa)])

    def hje_residual(self, s: float, xa) -> tuple[float, float]:
        """``H(x, dV/dx)`` of eq. (6) [HJE_newCordinate] at ``x = (s, xa)`` on the flow, and the running cost's size
        ``l = 1/2 xa^T Q xa + u^T R u`` there (the ratio is the relative residual; ``O(|xa|^(d+1))`` absolute).

        ``F = Dpsi^-1 f(z)``, ``G = Dpsi^-1 g(z)`` at ``z = psi(s, xa)`` from the system itself (not from the Taylor
        data the series was solved with), ``p = dV/dx`` from the interpolants,
        ``H = p . F - 1/4 (G^T p)^T R^-1 (G^T p) + 1/2 xa^T Q xa``.

        Parameters
        ----------
        s : float
            The phase (in :attr:`interval`).
        xa : array_like
            The transverse coordinates, shape ``(n - 1,)``.

        Returns
        -------
        tuple of float
            ``(H, l)``.

        Raises
        ------
        OutsideTubeError
            The phase lies outside :attr:`interval`.
        """
        xa = finite_vector(xa, self.n - 1, "xa", "HybridSeriesSolution.hje_residual")
        tr = self.riccati.transverse
        system = tr.orbit.system.flow
        Q, R = constant_weights(tr.cost, self.n - 1, system.m)
        z, Dpsi = self._coordinates_map(s, xa)
        F = np.linalg.solve(Dpsi, system.drift(z))
        G = np.linalg.solve(Dpsi, system.input_matrix(z))
        p = self.gradient(s, xa)
        Gp = G.T @ p
        u = -0.5 * np.linalg.solve(R, Gp)
        H = float(p @ F - 0.25 * Gp @ np.linalg.solve(R, Gp) + 0.5 * xa @ Q @ xa)
        return H, float(0.5 * xa @ Q @ xa + u @ R @ u)

    def nonlinear_jump(self, xa_minus) -> tuple[float, float, np.ndarray, float]:
        """The jump condition at one state: ``(s-, s+, xa+, V(s+, xa+) - V(s-, xa-))`` (module text).

        ``s-`` is the root of ``guard(psi(s, xa-)) = 0`` near ``T``, ``s+`` that of ``gamma'(s)^T (reset(z-) - gamma(s))
        = 0`` near 0 (Newton, at most 30 steps each, on the interpolants of ``gamma`` and ``Z``), ``xa+ = Z(s+)^T
        (z+ - gamma(s+))``. The jump of the truncated ``V`` is ``O(|xa-|^(d+1))`` above a floor of about
        ``1e-10 |xa-|`` (the orbit's closure error, which the Taylor data of the jump condition remove).

        Parameters
        ----------
        xa_minus : array_like
            ``xa`` of the state as it meets the guard, shape ``(n - 1,)``.

        Returns
        -------
        tuple
            ``(s-, s+, xa+, jump)``.

        Raises
        ------
        OutsideTubeError
            Newton does not converge (the state is too far from the orbit to meet the guard near ``T``).
        """
        xa = finite_vector(xa_minus, self.n - 1, "xa_minus", "HybridSeriesSolution.nonlinear_jump")
        system = self.riccati.transverse.orbit.system
        T = self.riccati.transverse.orbit.period

        def hit(s):
            z, D = self._coordinates_map(s, xa)
            return system.guard_value(z), float(np.array(system.guard_gradient_fn(z)).reshape(-1) @ D[:, 0])

        s_m = _newton_root(hit, T, T, "the state's impact phase")
        z_p = system.reset_state(self._coordinates_map(s_m, xa)[0])

        def orth(s):
            g, dg, d2g = self.gamma(s), self.gamma(s, 1), self.gamma(s, 2)
            return float(dg @ (z_p - g)), float(d2g @ (z_p - g) - dg @ dg)

        s_p = _newton_root(orth, 0.0, T, "the reset state's phase")
        xa_p = self.frames(s_p).T @ (z_p - self.gamma(s_p))
        return s_m, s_p, xa_p, self.value(s_p, xa_p) - self.value(s_m, xa)


def _newton_root(value, x: float, scale: float, what: str) -> float:
    """The root near ``x`` of ``value(x) -> (c, dc)`` (at most 30 Newton steps, to ``1e-14 scale``), or
    :class:`~orbitlib.errors.OutsideTubeError`."""
    for _ in range(30):
        c, dc = value(x)
        if not (np.isfinite(c) and np.isfinite(dc) and dc != 0):
            break
        step = c / dc
        x -= step
        if abs(step) <= 1e-14 * scale:
            return x
    raise OutsideTubeError(f"{what}: Newton did not converge near the orbit's impact; the state is too far from the "
                           "orbit")


# --------------------------------------------------------------------------------------------------------------
# the solver
# --------------------------------------------------------------------------------------------------------------
def _order_solve(basis, j, r, t, Phi_q, Phi_seg, sigma, omega, weights, C_pi, q, pivot: int):
    """The degree-``j`` coefficients at the nodes: the recursion ``c_i = C_j(Phi_i) c_{i+1} - w_i`` from the ``pivot``
    node (the one nearest ``T``) backward to the first node and forward (inverted) to the last, every ``c_i`` affine
    in ``c_pivot``, closed by the jump condition ``c(T) - C_j(Pi) c(0) = q`` at the interpolated ``c(T)``, ``c(0)``
    (``weights``: the interpolation rows at ``T`` and ``0``). The pivot near ``T`` keeps the system well conditioned:
    the closed loop contracts forward in time, so the coefficients far past ``T`` depend strongly on those at
    ``T``, not the reverse."""
    a, b = t[0], t[-1]
    N, Mj = len(t) - 1, r.shape[1]
    h = np.diff(t)
    gauss_t = (t[:-1, None] + h[:, None] * sigma[None, :]).ravel()
    rq = ChebyshevInterpolant.from_samples(r, a, b)(gauss_t).reshape(N, len(sigma), Mj)
    k = basis.k
    y = basis.compose(Phi_q.reshape(-1, k, k), rq.reshape(-1, Mj), j).reshape(N, len(sigma), Mj)
    w = h[:, None] * np.einsum("q,iqb->ib", omega, y)
    S = basis.induced(Phi_seg, j)                                   # (N, Mj, Mj)
    A = np.empty((N + 1, Mj, Mj))
    B = np.zeros((N + 1, Mj))
    A[pivot] = np.eye(Mj)
    for i in range(pivot - 1, -1, -1):                              # backward: c_i = S_i c_{i+1} - w_i
        A[i] = S[i] @ A[i + 1]
        B[i] = S[i] @ B[i + 1] - w[i]
    if pivot < N:
        S_inv = basis.induced(np.linalg.inv(Phi_seg[pivot:]), j)    # C_j(Phi^-1) = C_j(Phi)^-1
        for i in range(pivot, N):                                   # forward: c_{i+1} = S_i^-1 (c_i + w_i)
            A[i + 1] = S_inv[i - pivot] @ A[i]
            B[i + 1] = S_inv[i - pivot] @ (B[i] + w[i])
    wT, w0 = weights
    LT, L0 = np.tensordot(wT, A, axes=1), np.tensordot(w0, A, axes=1)
    bT, b0 = wT @ B, w0 @ B
    cp = np.linalg.solve(LT - C_pi @ L0, q - bT + C_pi @ b0)
    return np.einsum("iab,b->ia", A, cp) + B


def _solve_on_nodes(riccati, basis, taylor, degree, N, margin, quad, rtol):
    """One pass of the order-by-order solution on ``N + 1`` Chebyshev-Lobatto nodes; returns the interpolants and the
    jump matrices."""
    tr = riccati.transverse
    orbit = tr.orbit
    system, k, T = orbit.system.flow, orbit.system.n - 1, orbit.period
    Qc, R = constant_weights(tr.cost, k, system.m)
    Rinv = np.linalg.inv(R)
    a, b = -margin * T, (1.0 + margin) * T
    t = chebyshev_nodes(a, b, N + 1)
    gamma, frames, P = continued_solution(riccati, t, rtol=rtol)
    gamma_i = ChebyshevInterpolant.from_samples(gamma, a, b)
    frames_i = ChebyshevInterpolant.from_samples(frames, a, b)
    data = _flight_data(system, taylor, basis, t, gamma, frames, Qc)
    lin = basis.slice(1)
    A = data.F[:, 1:, lin]
    ga0 = data.G[:, 1:, :, 0]
    Rbar = 0.5 * np.einsum("niu,uv,njv->nij", ga0, Rinv, ga0)
    AtP = np.swapaxes(A, 1, 2) @ P
    dP = -(AtP + np.swapaxes(AtP, 1, 2) - P @ Rbar @ P + Qc)
    Acl = A - Rbar @ P
    sigma, omega = gauss_legendre(quad)
    Phi_q, Phi_seg = _segment_transitions(riccati, t, gamma, frames, P, sigma, rtol)
    Ep, Em, pairs = jump_matrices(riccati, gamma_i, frames_i, basis)
    eye = ChebyshevInterpolant.from_samples(np.eye(N + 1), a, b)
    weights = (eye(T), eye(0.0))
    pivot = int(np.argmin(np.abs(t - T)))
    Acl_poly = np.zeros((N + 1, k, basis.size))
    Acl_poly[:, :, lin] = Acl
    V = quadratic_poly(basis, P)
    p0 = quadratic_poly(basis, dP)
    for j in range(3, degree + 1):
        sj = basis.slice(j)
        pa = np.stack([basis.diff(V, v) for v in range(k)], axis=1)
        H, _ = hamiltonian_terms(basis, data, Rinv, p0, pa, j)
        r = -H[:, sj]
        interp = ChebyshevInterpolant.from_samples(V, a, b)
        q = (Ep @ _taylor_data(interp, 0.0, pairs, degree) - Em @ _taylor_data(interp, T, pairs, degree))[sj]
        lead = [p for p, (kk, i) in enumerate(pairs) if kk == 0 and sj.start <= i < sj.stop]
        C_pi = Ep[sj][:, lead]                                          # [V_j(0, xa+)]_j = C_j(Pi) c_j(0)
        c = _order_solve(basis, j, r, t, Phi_q, Phi_seg, sigma, omega, weights, C_pi, q, pivot)
        Vj = np.zeros((N + 1, basis.size))
        Vj[:, sj] = c
        adv = sum(basis.mul(basis.diff(Vj, v), Acl_poly[:, v], j) for v in range(k))
        dVj = np.zeros((N + 1, basis.size))
        dVj[:, sj] = r - adv[:, sj]
        V = V + Vj
        p0 = p0 + dVj
    return t, ChebyshevInterpolant.from_samples(V, a, b), gamma_i, frames_i, (Ep, Em, pairs)


def _order_residuals(riccati, basis, taylor, coeffs: ChebyshevInterpolant, degree: int, t_check, rtol) -> tuple:
    """:func:`~orbitlib.synthesis.hje_taylor.order_residuals` at the check phases: the orbit and the frame integrated
    there anew, ``V`` and ``dV/dx0`` from the interpolant."""
    tr = riccati.transverse
    system, k = tr.orbit.system.flow, tr.orbit.system.n - 1
    Qc, R = constant_weights(tr.cost, k, system.m)
    gamma, frames, _ = continued_solution(riccati, t_check, rtol=rtol)
    data = _flight_data(system, taylor, basis, t_check, gamma, frames, Qc)
    return order_residuals(basis, data, np.linalg.inv(R), coeffs(t_check), coeffs(t_check, derivative=1), degree)


def _jump_residuals(coeffs: ChebyshevInterpolant, jump, basis, degree: int, T: float) -> tuple:
    """``max |[J(V)]_j|`` relative to ``max(|E+| |v(0)| + |E-| |v(T)|)`` at degree ``j``, ``j = 2..d``."""
    Ep, Em, pairs = jump
    v0, vT = _taylor_data(coeffs, 0.0, pairs, degree), _taylor_data(coeffs, T, pairs, degree)
    J = Ep @ v0 - Em @ vT
    size = np.abs(Ep) @ np.abs(v0) + np.abs(Em) @ np.abs(vT)
    return tuple(float(np.max(np.abs(J[basis.slice(j)])) / max(np.max(size[basis.slice(j)]), 1e-300))
                 for j in range(2, degree + 1))


def _coefficient_tail(coeffs: ChebyshevInterpolant, basis: MonomialBasis, degree: int) -> float:
    """The largest Chebyshev tail ratio over the degrees 2..d, each relative to its own size (a degree whose size is
    below ``1e-6`` of the quadratic's counts as zero)."""
    amp = np.abs(coeffs.coeffs)
    q = max(1, amp.shape[0] // 8)
    out, floor = 0.0, 0.0
    for j in range(2, degree + 1):
        a = amp[:, basis.slice(j)].max(axis=1)
        scale = float(a.max())
        if j == 2:
            floor = 1e-6 * scale
        if scale > floor:
            out = max(out, float(a[-q:].max() / scale))
    return out


def solve_hybrid_series(riccati: HybridRiccati, degree: int = 4, *, nodes: int = 48, margin: float = 0.1,
                        quadrature_points: int = 6, tail_tol: float = 1e-10, max_nodes: int = 800,
                        rtol: float = SERIES_RTOL) -> HybridSeriesSolution:
    """The power-series solution of the HJE on a hybrid orbit up to degree ``degree``, with the jump condition across
    the impact (module text).

    Parameters
    ----------
    riccati : HybridRiccati
        The stabilizing hybrid Riccati solution (:func:`~orbitlib.core.hybrid_riccati.hybrid_riccati`) with an
        invertible or singular jump (the jump condition needs no inverse of ``Pi``).
    degree : int, optional
        ``d`` in ``[2, MAX_DEGREE]``.
    nodes : int, optional
        Chebyshev-Lobatto intervals ``N`` to start from; doubled while the coefficients' tail exceeds ``tail_tol``,
        at most to ``max_nodes``.
    margin : float, optional
        The flight continued by this fraction of ``T`` past each end (a state that strikes later or lands earlier
        than that has its phase clamped). Beyond ``T`` the Riccati equation runs forward, its unstable direction:
        with strong weights it escapes to infinity within a fraction of the period (``Q = 10 I``, ``R = 0.1`` on the
        compass gait: ``|P|`` grows 10 times by ``0.2 T``), so keep it small.
    quadrature_points : int, optional
        Gauss-Legendre points per segment for the transported source.
    tail_tol : float, optional
        The Chebyshev tail that counts as resolved.
    max_nodes : int, optional
        Bound on ``N``.
    rtol : float, optional
        CVODES' relative tolerance of the flight's data and the closed loop's transitions.

    Returns
    -------
    HybridSeriesSolution
        ``V`` with its certificate (order residuals on the flight, jump residuals, resolution).

    Raises
    ------
    SeriesInputError
        Bad arguments, or a model that is not smooth along the flight.
    UnitCircleMultiplierError
        The hybrid closed loop is not asymptotically stable (a product of multipliers reaches 1).
    SeriesAccuracyError
        The coefficients are not resolved with ``max_nodes`` nodes.
    """
    t_start = time.perf_counter()
    require_instance(riccati, HybridRiccati, "riccati", "solve_hybrid_series")
    if not (isinstance(degree, (int, np.integer)) and 2 <= degree <= MAX_DEGREE):
        raise SeriesInputError(f"degree must be an integer in [2, {MAX_DEGREE}], got {degree!r}")
    N = positive_int(nodes, "nodes", "solve_hybrid_series", minimum=8)
    margin = positive_float(margin, "margin", "solve_hybrid_series")
    quad = positive_int(quadrature_points, "quadrature_points", "solve_hybrid_series")
    tail_tol = positive_float(tail_tol, "tail_tol", "solve_hybrid_series")
    max_nodes = positive_int(max_nodes, "max_nodes", "solve_hybrid_series", minimum=N)
    mult = riccati.closed_loop_multipliers
    rho = float(np.max(np.abs(mult)))
    if not rho < 1.0 - 1e-12:
        raise UnitCircleMultiplierError(f"the hybrid closed loop is not asymptotically stable (largest multiplier "
                                        f"modulus {rho:.6g}): the jump condition of the homological equations is not "
                                        "uniquely solvable; pass the stabilizing hybrid Riccati solution", mult)
    orbit = riccati.transverse.orbit
    k, T = orbit.system.n - 1, orbit.period
    basis = monomial_basis(k, int(degree))
    taylor = _flight_taylor_function(orbit.system.flow, basis, int(degree) - 1)
    for _ in range(6):  # bounded: N -> 2N at most 6 times
        t, coeffs, gamma_i, frames_i, jump = _solve_on_nodes(riccati, basis, taylor, int(degree), N, margin, quad,
                                                              rtol)
        tail = _coefficient_tail(coeffs, basis, int(degree))
        if tail <= tail_tol or 2 * N > max_nodes:
            break
        N *= 2
    if not np.isfinite(tail) or tail > tail_tol:
        raise SeriesAccuracyError(f"the hybrid series' coefficients are not resolved along the flight (Chebyshev tail "
                                  f"{tail:.3g} with {N + 1} nodes, max_nodes = {max_nodes}); raise max_nodes")
    mid = 0.5 * (t[1:] + t[:-1])
    t_check = mid[:: max(1, len(mid) // 33)]
    res = _order_residuals(riccati, basis, taylor, coeffs, int(degree), t_check, rtol)
    jumps = _jump_residuals(coeffs, jump, basis, int(degree), T)
    cert = HybridSeriesCertificate(res, jumps, tail, N + 1, quad, mult, time.perf_counter() - t_start)
    return HybridSeriesSolution(int(degree), riccati, t, coeffs, gamma_i, frames_i, cert, jump)
