"""Hale's moving orthonormal frame along the orbit, coordinates ``z = gamma(x0) + Z(x0) xa`` (eq. (3) [def_trafo_Hale]).

``e0 = gamma'/|gamma'|`` and ``Z(x0) = [e1 .. e_{n-1}]`` orthonormal, orthogonal to ``e0``, smooth and
``T``-periodic. For ``n = 2`` ``e1`` is ``e0`` turned by +90 degrees. For ``n >= 3`` a frame transported
along the orbit need not close after one period: ``Z`` is first transported with minimal rotation
(``Z' = -e0 e0'^T Z``, no rotation about ``e0``), which returns rotated by a holonomy ``R in SO(n-1)``;
the correcting rotation ``expm(-log(R) x0 / T)`` spread evenly over the period closes it smoothly.

The inverse map ``z -> (x0, xa)`` is the nearest-point projection: a global search over the whole orbit
first (so a stale phase guess cannot lock onto a wrong foot point), then Newton on ``psi(x) = z``. It is used wherever
the nearest point is unique and the map's Jacobian is nonsingular (the local reach of the orbit); elsewhere it raises
:class:`~orbitlib.errors.OutsideTubeError`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.linalg as sla

from ..errors import OrbitNotClosedError, OutsideTubeError
from .checks import finite_vector, positive_float, positive_int, require_instance
from .fourier import PeriodicInterpolant, uniform_nodes
from .integrate import DEFAULT_RTOL, checked, cvodes_integrator
from .orbit import PeriodicOrbit
from .system import ControlSystem, TransverseSystem

__all__ = ["MovingFrame", "PlanarNormal", "hale_frame", "transverse_system"]


@dataclass(frozen=True)
class MovingFrame:
    """Hale's moving orthonormal frame ``(e0, Z)`` along ``gamma`` (Section 2.2).

    Attributes
    ----------
    orbit : PeriodicOrbit
        The orbit the frame moves along.
    gamma : PeriodicInterpolant
        Trigonometric interpolant of ``gamma(x0)`` (``n``).
    Z : PeriodicInterpolant or PlanarNormal
        ``Z(x0)`` (``n x (n-1)``): for ``n = 2`` the normal in closed form from ``gamma`` (:class:`PlanarNormal`), for
        ``n >= 3`` a trigonometric interpolant of the transported frame.
    holonomy_angle : float
        Rotation angle (rad) of the minimal-rotation transport after one period that the correction removes
        (0 for ``n = 2``).
    tube_radius : float
        A conservative radius ``rho`` within which eq. (3) [def_trafo_Hale] is certainly one-to-one (half the smallest
        radius of curvature and of the self-distance of the orbit); :meth:`to_x` accepts every state whose nearest
        point is unique and where the coordinates are nonsingular, far beyond it on the convex side.
    orthonormality_error : float
        ``max |[e0 Z]^T [e0 Z] - I|`` at off-node phases.
    """

    orbit: PeriodicOrbit = field(repr=False)
    gamma: PeriodicInterpolant = field(repr=False)
    Z: "PeriodicInterpolant | PlanarNormal" = field(repr=False)
    holonomy_angle: float
    tube_radius: float
    orthonormality_error: float

    @property
    def n(self) -> int:
        """State dimension."""
        return self.gamma.shape[0]

    @property
    def period(self) -> float:
        """Period ``T``."""
        return self.gamma.period

    def e0(self, x0) -> np.ndarray:
        """Unit tangent ``e0(x0) = gamma'(x0) / |gamma'(x0)|``.

        Parameters
        ----------
        x0 : float or numpy.ndarray
            Phase(s) in time units.

        Returns
        -------
        numpy.ndarray
            ``e0``, shape ``(n,)`` (or ``(len(x0), n)``).
        """
        d = self.gamma(x0, derivative=1)
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def to_z(self, x) -> np.ndarray:
        """``z = gamma(x0) + Z(x0) xa`` (eq. (3) [def_trafo_Hale]).

        Parameters
        ----------
        x : array_like
            Moving coordinates ``(x0, xa)``, shape ``(n,)``.

        Returns
        -------
        numpy.ndarray
            The state ``z``, shape ``(n,)``.
        """
        x = finite_vector(x, self.orbit.system.n, "x", "MovingFrame.to_z")
        return self.gamma(x[0]) + self.Z(x[0]) @ x[1:]

    def psi_expr(self, x):
        """eq. (3) [def_trafo_Hale] as a CasADi expression of the symbol ``x``.

        For ``n = 2`` the frame of :func:`hale_frame` is ``Z = e0`` turned by +90 degrees with ``e0 = gamma'/|gamma'|``
        from the orbit's own series (:class:`PlanarNormal`: no series of its own); a frame sampled at fixed ``samples``
        keeps its interpolant, as :meth:`to_z` does.

        Parameters
        ----------
        x : casadi.SX
            Symbol of the moving coordinates ``(x0, xa)``, ``n x 1``.

        Returns
        -------
        casadi.SX
            ``psi(x) = gamma(x0) + Z(x0) xa``, ``n x 1``.
        """
        if self.n == 2:
            return self.gamma.casadi(x[0]) + self.Z.casadi(x[0]) * x[1]
        return self.gamma.casadi(x[0]) + ca.mtimes(self.Z.casadi(x[0]), x[1:])

    def jacobian_solve(self, x, Dpsi, rhs, refinements: int | None = None):
        """``Dpsi(x)^{-1} rhs`` for Hale's embedding eq. (3) [def_trafo_Hale], in ``O(n^2)`` operations per column.

        ``Dpsi = [v, Z]`` with ``v = gamma' + Z' xa``. Were ``[e0, Z]`` exactly orthonormal, the inverse would be
        ``x0-rate = e0^T y / (e0^T v)`` and ``xa-rate = Z^T y - (Z^T v) x0-rate``, at any ``xa``. The interpolated
        frame is orthonormal to its :attr:`orthonormality_error` ``eps``, so that approximate inverse is refined on
        the residual ``y - Dpsi x``: each refinement multiplies the error by ``O(eps)``, and ``k`` leave
        ``eps^(k + 1)``. By default ``k`` is the least that brings ``eps^(k + 1)`` to ``1e-16`` (one for every frame
        :func:`hale_frame` checks, ``eps < 1e-8``), and a frame with ``eps >= JACOBIAN_SOLVE_MAX_ERROR`` (1e-3)
        (one built from few ``samples``, or by hand) takes CasADi's symbolic LU of ``Dpsi``, which grows like
        ``n^3`` (at ``n = 64``, 10 s to simplify its expression).

        Parameters
        ----------
        x : casadi.SX
            Symbol of the moving coordinates ``(x0, xa)``.
        Dpsi : casadi.SX
            ``Dpsi(x)``, the Jacobian of :meth:`psi_expr` (``n x n``).
        rhs : casadi.SX
            Right-hand side(s), ``n x m``.
        refinements : int or None, optional
            Refinement steps on the residual (None: from :attr:`orthonormality_error`, as above).

        Returns
        -------
        casadi.SX
            ``Dpsi^{-1} rhs``, ``n x m``.
        """
        if refinements is None:
            eps = self.orthonormality_error
            if not eps < JACOBIAN_SOLVE_MAX_ERROR:
                return ca.solve(Dpsi, rhs)
            refinements = 1 if eps <= 1e-8 else int(np.ceil(np.log(1e-16) / np.log(eps))) - 1
        d1 = self.gamma.casadi(x[0], 1)
        e0 = d1 / ca.norm_2(d1)
        v, Z = Dpsi[:, 0], Dpsi[:, 1:]
        a, c = ca.dot(e0, v), ca.mtimes(Z.T, v)

        def approximate(y):
            rate0 = ca.mtimes(e0.T, y) / a
            return ca.vertcat(rate0, ca.mtimes(Z.T, y) - ca.mtimes(c, rate0))

        out = approximate(rhs)
        for _ in range(int(refinements)):
            out = out + approximate(rhs - ca.mtimes(Dpsi, out))
        return out

    def _grid(self) -> tuple[np.ndarray, np.ndarray]:
        """Phases and points of the orbit for the global nearest-point search."""
        grid = np.linspace(0.0, self.period, min(8 * self.gamma.modes + 64, 2048), endpoint=False)
        return grid, self.gamma(grid)

    def _foot_point(self, z: np.ndarray, x0: float, tol: float, max_iter: int) -> float:
        """Newton on the foot-point condition ``gamma'(x0)^T (z - gamma(x0)) = 0`` from ``x0``."""
        T = self.period
        for _ in range(max_iter):
            g, g1, g2 = self.gamma(x0), self.gamma(x0, 1), self.gamma(x0, 2)
            curvature_term = g2 @ (z - g) - g1 @ g1
            if curvature_term >= 0:  # not a minimum of the distance (at or beyond the centre of curvature)
                break
            step = -(g1 @ (z - g)) / curvature_term
            x0 += step
            if abs(step) < tol * T:
                break
        return float(x0)

    def Dpsi(self, x) -> np.ndarray:
        """``Dpsi(x) = [gamma'(x0) + Z'(x0) xa, Z(x0)]``, the Jacobian of Hale's embedding (eq. (3) [def_trafo_Hale]).

        Parameters
        ----------
        x : array_like
            Moving coordinates ``(x0, xa)``, shape ``(n,)``.

        Returns
        -------
        numpy.ndarray
            Shape ``(n, n)``.
        """
        x = np.asarray(x, dtype=float)
        return np.column_stack([self.gamma(x[0], 1) + self.Z(x[0], 1) @ x[1:], self.Z(x[0])])

    def domain_value(self, x) -> float:
        """``det Dpsi(x) / det Dpsi(x0, 0)``: 1 on the orbit; the coordinates are singular where it reaches 0.

        That is beyond the centre of curvature on the concave side.

        Parameters
        ----------
        x : array_like
            Moving coordinates ``(x0, xa)``, shape ``(n,)``.

        Returns
        -------
        float
            The ratio of the Jacobian determinants.
        """
        x = np.asarray(x, dtype=float)
        return float(np.linalg.det(self.Dpsi(x)) / np.linalg.det(self.Dpsi(np.r_[x[0], np.zeros(self.n - 1)])))

    def to_x(self, z, *, tol: float = 1e-13, max_iter: int = 30, min_domain: float = 0.05) -> np.ndarray:
        """Inverse of :meth:`to_z` by nearest-point projection; phase in ``[0, T)``.

        The moving coordinates are used wherever they are what eq. (3) [def_trafo_Hale] needs: the nearest point of the
        orbit is unique (checked against every local minimum of the distance along the orbit, found by a global
        search and refined by Newton) and the map's Jacobian is nonsingular there (:meth:`domain_value` above
        ``min_domain``). This is the local reach (the radius of curvature on the concave side, the distance to other
        parts of the orbit), not one global radius.

        Parameters
        ----------
        z : array_like
            A state.
        tol : float, optional
            Newton tolerance.
        max_iter : int, optional
            Bound on each Newton iteration.
        min_domain : float, optional
            Smallest accepted :meth:`domain_value`.

        Returns
        -------
        numpy.ndarray
            ``(x0, xa)``.

        Raises
        ------
        OutsideTubeError
            The nearest point is not unique (``z`` lies on the medial axis of the orbit) or the coordinates are
            singular at ``z``; the message says how far ``z`` is from that set.
        """
        z = finite_vector(z, self.orbit.system.n, "z", "MovingFrame.to_x")
        T = self.period
        grid, pts = self._grid()
        d = np.linalg.norm(pts - z, axis=1)
        if np.ptp(d) <= 1e-9 * max(1.0, float(d.max())):
            raise OutsideTubeError(f"z = {np.array2string(z, precision=4)} is equally far ({d[0]:.3g}) from every point "
                                   "of the orbit: its nearest point is not unique (the centre of a circular orbit), so "
                                   "the moving coordinates are not defined there")
        local = np.flatnonzero((d <= np.roll(d, 1)) & (d <= np.roll(d, -1)))
        local = local[np.argsort(d[local])][:8]  # the deepest basins of the distance along the orbit
        feet = sorted(((float(np.linalg.norm(self.gamma(s) - z)), s) for s in
                       (self._foot_point(z, grid[i], tol, max_iter) for i in local)))
        d1, x0 = feet[0]
        others = [dd for dd, s in feet[1:] if abs(np.angle(np.exp(2j * np.pi * (s - x0) / T))) * T / (2 * np.pi)
                  > 1e-6 * T]
        if others and others[0] - d1 <= 1e-9 * max(1.0, d1):
            raise OutsideTubeError(
                f"z = {np.array2string(z, precision=4)} is {d1:.3g} from two points of the orbit at once: its nearest "
                "point is not unique (z lies on the orbit's medial axis), so the moving coordinates are ambiguous there")
        x = np.r_[x0, self.Z(x0).T @ (z - self.gamma(x0))]
        for _ in range(max_iter):  # Newton on psi(x) = z (exact inverse of the interpolated embedding)
            r = self.to_z(x) - z
            if np.max(np.abs(r)) < tol * max(1.0, np.max(np.abs(z))):
                break
            x = x - np.linalg.solve(self.Dpsi(x), r)
        c = self.domain_value(x)
        if not c > min_domain:
            raise OutsideTubeError(
                f"z = {np.array2string(z, precision=4)} is {d1:.3g} from the orbit, beyond the centre of curvature of its "
                f"foot point: the moving coordinates are singular there (det Dpsi ratio {c:.3g} <= {min_domain:g})")
        x[0] = np.mod(x[0], T)
        if x[0] > T * (1 - 1e-12):
            x[0] -= T
        return x

    def in_domain(self, x, *, rtol: float = 1e-6) -> np.ndarray:
        """For states ``x`` (rows): is ``gamma(x0)`` the nearest point of the orbit to ``psi(x)``? (The coordinates of
        ``psi(x)`` are then ``x`` itself.)

        Parameters
        ----------
        x : array_like
            ``(N, n)`` or ``(n,)`` transverse states.
        rtol : float, optional
            Relative margin on the distance ``|xa|``.

        Returns
        -------
        numpy.ndarray
            ``(N,)`` booleans.
        """
        X = np.atleast_2d(np.asarray(x, dtype=float))
        _, pts = self._grid()
        out = np.empty(X.shape[0], bool)
        for a in range(0, X.shape[0], 512):
            chunk = X[a:a + 512]
            z = self.gamma(chunk[:, 0]) + np.einsum("...ij,...j->...i", self.Z(chunk[:, 0]), chunk[:, 1:])
            dist = np.linalg.norm(pts[None, :, :] - z[:, None, :], axis=2).min(axis=1)
            out[a:a + 512] = dist >= np.linalg.norm(chunk[:, 1:], axis=1) * (1 - rtol) - 1e-12
        return out


@dataclass(frozen=True)
class PlanarNormal:
    """``Z(t) = e0(t)`` turned by +90 degrees, ``e0 = gamma'/|gamma'|``, for ``n = 2`` (Section 2.2): Hale's frame in
    closed form from the orbit's own series.

    The same interface as :class:`~orbitlib.core.fourier.PeriodicInterpolant` where the frame uses it (values and the
    first two derivatives, a CasADi expression). It is orthonormal to rounding at every phase, and exactly the function
    of :meth:`MovingFrame.psi_expr`: no series of its own to resolve. On a relaxation oscillation ``e0`` turns by a
    right angle within a fraction of the period, which an interpolant of ``Z`` sampled uniformly in time cannot follow
    (Van der Pol with ``mu = 10``: 1847 harmonics, orthonormality error 0.19 between the nodes).

    Attributes
    ----------
    gamma : PeriodicInterpolant
        The orbit's series.
    """

    gamma: PeriodicInterpolant = field(repr=False)

    @property
    def period(self) -> float:
        """Period ``T``."""
        return self.gamma.period

    @property
    def shape(self) -> tuple[int, int]:
        """``(2, 1)``."""
        return (2, 1)

    @property
    def modes(self) -> int:
        """Harmonics evaluated per call (those of ``gamma``)."""
        return self.gamma.modes

    def __call__(self, t, derivative: int = 0) -> np.ndarray:
        """``Z``, ``Z'`` or ``Z''`` at ``t`` (scalar or array); shape ``(*t.shape, 2, 1)``."""
        if derivative not in (0, 1, 2):
            raise ValueError(f"derivative must be 0, 1 or 2, got {derivative!r}")
        v, a = self.gamma(t, 1), self.gamma(t, 2)
        s = np.linalg.norm(v, axis=-1, keepdims=True)
        e = v / s
        ea = np.sum(e * a, axis=-1, keepdims=True)
        d1 = (a - e * ea) / s  # e0' = (I - e0 e0^T) gamma'' / |gamma'|
        if derivative == 0:
            out = e
        elif derivative == 1:
            out = d1
        else:
            b = self.gamma(t, 3)
            out = (b - d1 * ea - e * (np.sum(d1 * a, axis=-1, keepdims=True) + np.sum(e * b, axis=-1, keepdims=True))
                   ) / s - d1 * ea / s
        return np.stack([-out[..., 1], out[..., 0]], axis=-1)[..., None]

    def casadi(self, t, derivative: int = 0):
        """The same function as a CasADi expression of the scalar ``t``.

        Parameters
        ----------
        t : casadi.SX or casadi.MX
            The scalar phase.
        derivative : int, optional
            Order of the phase derivative (0: ``Z`` itself).

        Returns
        -------
        casadi.SX or casadi.MX
            ``Z(t)`` or its derivative, ``2 x 1``.
        """
        tau = ca.SX.sym("tau")
        d1 = self.gamma.casadi(tau, 1)
        e0 = d1 / ca.norm_2(d1)
        expr = ca.vertcat(-e0[1], e0[0])
        for _ in range(int(derivative)):
            expr = ca.jacobian(expr, tau)
        return ca.Function("Z", [tau], [expr])(t)

    def trimmed(self, tol: float = 1e-15) -> "PlanarNormal":
        """``self``: the normal has no series of its own (trim ``gamma`` instead).

        Parameters
        ----------
        tol : float, optional
            Ignored (the interface of :meth:`~orbitlib.core.fourier.PeriodicInterpolant.trimmed`).

        Returns
        -------
        PlanarNormal
            ``self``.
        """
        return self


def _minimal_rotation_transport(gamma: PeriodicInterpolant, Z0: np.ndarray, times: np.ndarray, rtol: float):
    n, k = Z0.shape
    t = ca.SX.sym("t")
    d1 = gamma.casadi(t, 1)
    e0 = d1 / ca.norm_2(d1)
    de0 = ca.jacobian(e0, t)
    Zs = ca.SX.sym("Z", n * k)
    Zm = ca.reshape(Zs, n, k)
    rhs = -ca.mtimes(e0, ca.mtimes(de0.T, Zm))
    integ = cvodes_integrator("transport", {"x": Zs, "t": t, "ode": ca.vec(rhs)}, 0.0, times[1:], rtol=rtol)
    out = checked(integ(x0=Z0.reshape(-1, order="F"))["xf"], "frame transport")
    return np.stack([Z0] + [out[:, j].reshape(n, k, order="F") for j in range(out.shape[1])])


def _complement(e: np.ndarray) -> np.ndarray:
    """Orthonormal basis of ``e``'s orthogonal complement (deterministic)."""
    n = e.size
    if n == 2:
        return np.array([[-e[1]], [e[0]]])
    q, _ = np.linalg.qr(np.column_stack([e, np.eye(n)]))
    Z = q[:, 1:n]
    Z -= np.outer(e, e @ Z)
    return np.linalg.qr(Z)[0]


def _frame_samples(gamma: PeriodicInterpolant, N: int, rtol: float) -> tuple[np.ndarray, float]:
    """``Z`` at the ``N`` nodes (closed by the holonomy correction for ``n >= 3``) and the holonomy angle."""
    T = gamma.period
    n = gamma.shape[0]
    t = uniform_nodes(T, N)
    e0 = gamma(t, 1)
    e0 /= np.linalg.norm(e0, axis=1, keepdims=True)
    if n == 2:
        return np.stack([_complement(e) for e in e0]), 0.0
    Zb = _minimal_rotation_transport(gamma, _complement(e0[0]), np.r_[t, T], rtol)
    R = Zb[0].T @ Zb[-1]
    U, _, Vt = np.linalg.svd(R)
    R = U @ Vt  # nearest rotation
    S = np.real(sla.logm(R))
    S = 0.5 * (S - S.T)
    Zs = np.stack([Zb[j] @ sla.expm(-S * t[j] / T) for j in range(N)])
    for j in range(N):  # re-orthonormalise against e0 to remove integration drift
        Zj = Zs[j] - np.outer(e0[j], e0[j] @ Zs[j])
        u, _, vt = np.linalg.svd(Zj, full_matrices=False)
        Zs[j] = u @ vt
    return Zs, float(np.linalg.norm(S, 2))


def _orthonormality_error(gamma: PeriodicInterpolant, Z: PeriodicInterpolant, N: int) -> float:
    T = gamma.period
    mid = uniform_nodes(T, N) + 0.5 * T / N
    d = gamma(mid, 1)
    E = np.concatenate([(d / np.linalg.norm(d, axis=1, keepdims=True))[:, :, None], Z(mid)], axis=2)
    return float(np.max(np.abs(np.swapaxes(E, 1, 2) @ E - np.eye(gamma.shape[0]))))


#: The largest orthonormality error between the nodes that :func:`hale_frame` returns when it chooses the samples itself
#: (its target ``tol`` is 1e-11; beyond this bound the coordinates would carry errors a user cannot see).
MAX_ORTHONORMALITY_ERROR = 1e-8
#: Frames orthonormal only to this or worse invert ``Dpsi`` by CasADi's symbolic LU in
#: :meth:`MovingFrame.jacobian_solve` (the refined approximate inverse converges like ``eps^(k + 1)``: at
#: ``eps = 1e-3`` five refinements reach ``1e-16``; beyond, near the tube's focal set, it may not converge).
JACOBIAN_SOLVE_MAX_ERROR = 1e-3


def hale_frame(orbit: PeriodicOrbit, *, samples: int | None = None, rtol: float = DEFAULT_RTOL,
               tol: float = 1e-11, max_samples: int = 4097, trim: float = 1e-13) -> MovingFrame:
    """Hale's moving orthonormal frame along ``orbit``, smooth and ``T``-periodic (eq. (3) [def_trafo_Hale]).

    For ``n = 2`` (and ``samples`` None) ``Z`` is the normal in closed form from the orbit's series
    (:class:`PlanarNormal`): orthonormal to rounding however sharply the orbit turns. For ``n >= 3`` ``Z`` is sampled
    at ``samples`` nodes (default: adaptively doubled from twice the orbit's harmonics until its
    orthonormality error between nodes is below ``tol``). Harmonics below ``trim`` of the largest coefficient are
    trimmed from both series (:meth:`~orbitlib.core.fourier.PeriodicInterpolant.trimmed`): the default lies a hundred
    times below ``tol``, and every CasADi expression built on the frame (``X_H``, the collocation, the series) has that
    many fewer terms (the cart-pole's frame: 55 -> 39 harmonics, its lamination sweep ~20 % faster). The
    orthonormality error is that of the trimmed frame; where trimming ``Z`` would take it to ``tol`` or above, ``Z`` is
    kept whole.

    Parameters
    ----------
    orbit : PeriodicOrbit
        The periodic orbit ``gamma``.
    samples : int or None, optional
        Fixed number of nodes of ``Z`` (made odd); None chooses it adaptively.
    rtol : float, optional
        Relative tolerance of the minimal-rotation transport (``n >= 3``).
    tol : float, optional
        Orthonormality error between nodes that stops the adaptive doubling.
    max_samples : int, optional
        Bound on the adaptive number of nodes.
    trim : float, optional
        Relative amplitude below which the top harmonics of ``gamma`` and ``Z`` are dropped (0: keep them all).

    Returns
    -------
    MovingFrame
        The frame, with its holonomy angle, tube radius and orthonormality error.

    Raises
    ------
    IntegrationError
        The transport equation of the frame (``n >= 3``) could not be integrated.
    OrbitNotClosedError
        ``n >= 3`` and the frame is not resolved within ``max_samples`` (orthonormality error at or above
        ``MAX_ORTHONORMALITY_ERROR``): the orbit could not be sampled accurately enough for its frame.
    """
    require_instance(orbit, PeriodicOrbit, "orbit", "hale_frame")
    if samples is not None:
        samples = positive_int(samples, "samples", "hale_frame", minimum=3)
    rtol = positive_float(rtol, "rtol", "hale_frame")
    gamma = orbit.gamma.trimmed(trim)
    if orbit.system.n == 2 and samples is None:
        Z = PlanarNormal(gamma)
        N = 2 * gamma.modes + 1
        return MovingFrame(orbit, gamma, Z, 0.0, _tube_radius(gamma), _orthonormality_error(gamma, Z, N))
    N = samples or (2 * gamma.modes + 1)
    N += 1 - N % 2
    while True:
        Zs, angle = _frame_samples(gamma, N, rtol)
        Z = PeriodicInterpolant.from_samples(Zs, orbit.period)
        ortho = _orthonormality_error(gamma, Z, N)
        if samples is not None or ortho < tol or 2 * N + 1 > max_samples:
            break
        N = 2 * N + 1
    if samples is None and not ortho < MAX_ORTHONORMALITY_ERROR:
        raise OrbitNotClosedError(
            f"hale_frame: the transported frame is not resolved with {N} samples (orthonormality error {ortho:.2g} "
            f"between the nodes, at most {MAX_ORTHONORMALITY_ERROR:g} is accepted): the orbit turns too sharply for a "
            f"series sampled uniformly in time; raise max_samples (now {max_samples})")
    Zt = Z.trimmed(trim)
    ortho_t = max(ortho, _orthonormality_error(gamma, Zt, N))
    if ortho_t < tol or ortho_t <= ortho:  # the trimmed frame meets the tolerance, or trimming added no error
        Z, ortho = Zt, ortho_t
    return MovingFrame(orbit, gamma, Z, angle, _tube_radius(gamma), ortho)


def _tube_radius(gamma: PeriodicInterpolant, safety: float = 0.5) -> float:
    """``safety * min(1 / max curvature, half the least distance between points far apart along the orbit)``."""
    T = gamma.period
    t = np.linspace(0.0, T, min(8 * gamma.modes + 64, 1024), endpoint=False)
    d1, d2 = gamma(t, 1), gamma(t, 2)
    speed = np.linalg.norm(d1, axis=1)
    normal_acc = d2 - (np.sum(d2 * d1, axis=1) / speed**2)[:, None] * d1
    kappa = np.linalg.norm(normal_acc, axis=1) / speed**2
    r_curv = 1.0 / max(float(kappa.max()), 1e-300)
    pts = gamma(t)
    arc = np.cumsum(np.r_[0.0, speed[:-1]]) * (T / t.size)
    length = arc[-1] + speed[-1] * T / t.size
    diff = np.abs(arc[:, None] - arc[None, :])
    sep = np.minimum(diff, length - diff)
    far = sep > np.pi * r_curv
    r_glob = np.inf
    if np.any(far):
        dist = np.linalg.norm(pts[:, None, :] - pts[None, :, :], axis=2)
        r_glob = 0.5 * float(dist[far].min())
    return safety * min(r_curv, r_glob)


def transverse_system(system: ControlSystem, frame: MovingFrame, *, name: str | None = None) -> TransverseSystem:
    """The transformed system eq. (4) [controlSys_transformed] of ``system`` in Hale's coordinates ``frame``.

    ``x' = Dpsi(x)^{-1} (f(psi(x)) + g(psi(x)) u)`` with ``Dpsi^{-1}`` applied by :meth:`MovingFrame.jacobian_solve`
    (``O(n^2)`` per column, where a symbolic LU grows like ``n^3``).

    Parameters
    ----------
    system : ControlSystem
        ``z' = f(z) + g(z) u`` (eq. (1) [controlSys]).
    frame : MovingFrame
        Hale's frame along a periodic orbit of ``system``'s drift.
    name : str or None, optional
        A label; None names it after ``system``.

    Returns
    -------
    TransverseSystem
        ``x' = F(x) + G(x) u`` with ``z = psi(x)`` of eq. (3) [def_trafo_Hale] as its embedding.

    Raises
    ------
    InvalidSystemError
        The orbit of ``frame`` is not an orbit of ``system`` (the drift on ``xa = 0`` is not ``(1, 0, ..., 0)``).
    """
    return TransverseSystem.from_embedding(system, frame.psi_expr, frame.period,
                                           name=name or f"{system.name} (Hale frame)",
                                           source="derived from z' = f(z) + g(z) u in Hale's moving orthonormal frame",
                                           solve=frame.jacobian_solve)
