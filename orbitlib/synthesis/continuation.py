"""Continuation of Gamma_0 into the family Gamma(e) of invariant circles of X_H (Proposition 2) and the surface M(eps).

For each energy ``e`` the circle ``Gamma(e)`` is the trajectory of eq. (7) [hamiltoniansys] from ``q(0) = (0, a(e))``
that returns to ``x0 = T`` after the return time ``tau(e)`` with the same ``(xa, p)``:

``x0(tau) = T``, ``(xa, p)(tau) = a(e)``, ``H(q(0)) = e``.

These are ``2n + 1`` equations for the ``2n`` unknowns ``(a, tau)``, consistent because ``H`` is conserved; a
Gauss-Newton iteration (least squares) with Jacobians from CVODES sensitivities solves them, with multiple
shooting over ``segments`` pieces of the return time when the multipliers are large. Natural-parameter
continuation in ``e`` with step control follows the branch from ``e = 0`` (``a = 0``, ``tau = T``) until the
requested limit or until the step collapses, which marks the limit of the computed family.
"""

from __future__ import annotations

import math
import numbers
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..errors import ContinuationError, IntegrationError, InvalidSettingsError
from ..core.checks import positive_float, positive_int, require_instance
from ..core.hamiltonian import HamiltonianSystem
from ..core.integrate import cvodes_integrator
from ..core.newton import damped_newton

__all__ = ["InvariantCircle", "OrbitFamily", "invariant_circle", "continue_family",
           "normal_multipliers", "hyperbolicity_gap"]


def normal_multipliers(monodromy: np.ndarray) -> np.ndarray:
    """The multipliers of a circle's monodromy without the two trivial ones (those closest to 1).

    Parameters
    ----------
    monodromy : numpy.ndarray
        ``DPhi_H(tau)`` from a point of the circle, shape ``(2n, 2n)``.

    Returns
    -------
    numpy.ndarray
        The ``2n - 2`` normal multipliers (complex).
    """
    lam = np.linalg.eigvals(monodromy)
    return lam[np.argsort(np.abs(lam - 1.0))][2:]


def hyperbolicity_gap(monodromy: np.ndarray) -> float:
    """``min | |lambda| - 1 |`` over the normal multipliers: positive iff Theorem 1's splitting exists.

    Parameters
    ----------
    monodromy : numpy.ndarray
        ``DPhi_H(tau)`` from a point of the circle, shape ``(2n, 2n)``.

    Returns
    -------
    float
        The gap (``inf`` without normal multipliers).
    """
    nm = normal_multipliers(monodromy)
    return float(np.min(np.abs(np.abs(nm) - 1.0))) if nm.size else np.inf


@dataclass(frozen=True)
class InvariantCircle:
    """One member ``Gamma(e)`` of the family: its start ``q(0) = (0, a(e))``, return time and accuracy.

    Attributes
    ----------
    e : float
        The energy ``H = e`` on the circle.
    tau : float
        The return time ``tau(e)`` to ``x0 = T``.
    q0 : numpy.ndarray
        The start ``q(0) = (0, a(e))``, shape ``(2n,)``.
    monodromy : numpy.ndarray
        ``DPhi_H(tau)`` at ``q(0)``, shape ``(2n, 2n)``.
    residual : float
        The Newton residual of the closing conditions.
    iterations : int
        Newton steps.
    """

    e: float
    tau: float
    q0: np.ndarray = field(repr=False)
    monodromy: np.ndarray = field(repr=False)
    residual: float
    iterations: int


@dataclass(frozen=True)
class OrbitFamily:
    """The computed family ``Gamma(e)``, ``e`` in ``[e_min, e_max]``, and why the continuation stopped there.

    Attributes
    ----------
    circles : tuple
        The :class:`InvariantCircle` members, sorted by ``e``.
    stop_reason : str
        Why the continuation stopped (limit reached, step collapsed, time budget).
    period : float
        The period ``T`` of Gamma_0.
    """

    circles: tuple
    stop_reason: str
    period: float

    @property
    def e(self) -> np.ndarray:
        """Energies ``e`` (sorted)."""
        return np.array([c.e for c in self.circles])

    @property
    def tau(self) -> np.ndarray:
        """Return times ``tau(e)``."""
        return np.array([c.tau for c in self.circles])

    def circle(self, e: float) -> InvariantCircle:
        """The computed member closest to ``e``.

        Parameters
        ----------
        e : float
            An energy.

        Returns
        -------
        InvariantCircle
            The member with the nearest energy.
        """
        return self.circles[int(np.argmin(np.abs(self.e - e)))]


class _Shooter:
    """Segment flows of ``X_H`` with their sensitivities, reused across Newton steps and continuation steps.

    The variational equation ``Y' = h DX_H(q) Y`` is integrated together with ``q' = h X_H(q)`` (Adams: the
    Hamiltonian flow is not stiff), and the derivative with respect to the duration ``h`` is ``X_H`` at the end point;
    this is several times cheaper than CVODES' own forward sensitivities with BDF.
    """

    def __init__(self, ham: HamiltonianSystem, rtol: float):
        n2 = 2 * ham.n
        q, h = ca.SX.sym("q", n2), ca.SX.sym("h")
        Y = ca.SX.sym("Y", n2, n2)
        XH = ham.vector_field_fn(q)
        rhs = ca.vertcat(h * XH, ca.vec(h * ca.mtimes(ca.jacobian(XH, q), Y)))
        integ = cvodes_integrator("xh_flow", {"x": ca.vertcat(q, ca.vec(Y)), "p": h, "ode": ca.cse(rhs)}, 0.0, 1.0,
                                  rtol=rtol, method="adams", max_num_steps=50000)
        qm, hm = ca.MX.sym("q", n2), ca.MX.sym("h")
        out = integ(x0=ca.vertcat(qm, ca.vec(ca.DM.eye(n2))), p=hm)["xf"]
        end = out[:n2]
        self.flow = ca.Function("flow", [qm, hm], [end, ca.reshape(out[n2:], n2, n2), ham.vector_field_fn(end)])
        self.H = ham.H_fn
        qs = ca.SX.sym("q", n2)
        self.dH = ca.Function("dH", [qs], [ca.gradient(ham.H_fn(qs), qs)])
        self.n2 = n2


def _newton(sh: _Shooter, T: float, e: float, w0: np.ndarray, K: int, tol: float, max_iter: int,
            deadline: float | None = None):
    """Unknowns ``w = (a (2n-1), q_1..q_{K-1} (2n each), tau)``; returns ``(w, residual, iterations, monodromy)``."""
    n2 = sh.n2

    def unpack(w):
        a, tau = w[:n2 - 1], w[-1]
        Q = [np.r_[0.0, a]] + [w[n2 - 1 + n2 * k: n2 - 1 + n2 * (k + 1)] for k in range(K - 1)]
        return Q, tau

    def residual(w):
        Q, tau = unpack(w)
        m = n2 * K + 1
        r = np.zeros(m)
        J = np.zeros((m, w.size))
        mono = np.eye(n2)
        for k in range(K):
            qn, dq, dh = (np.array(v, dtype=float) for v in sh.flow(Q[k], tau / K))
            mono = dq @ mono
            rows = slice(n2 * k, n2 * (k + 1))
            target = np.r_[T, Q[0][1:]] if k == K - 1 else Q[k + 1]
            r[rows] = qn.reshape(-1) - target
            if k == 0:
                J[rows, :n2 - 1] += dq[:, 1:]
            else:
                c0 = n2 - 1 + n2 * (k - 1)
                J[rows, c0:c0 + n2] += dq
            J[rows, -1] = dh.reshape(-1) / K
            if k == K - 1:
                J[n2 * k + 1:n2 * (k + 1), :n2 - 1] -= np.eye(n2 - 1)
            else:
                c1 = n2 - 1 + n2 * k
                J[rows, c1:c1 + n2] -= np.eye(n2)
        r[-1] = float(sh.H(Q[0])) - e
        J[-1, :n2 - 1] = np.array(sh.dH(Q[0]), dtype=float).reshape(-1)[1:]
        return r, J, mono

    sol = damped_newton(residual, w0, tol=tol, max_iter=max_iter, norm=np.linalg.norm,
                        converged=lambda w, r: np.max(np.abs(r)) <= tol, min_damping=1 / 64, sufficient_decrease=0.0,
                        deadline=deadline)
    return sol.x, sol.residual_norm, sol.iterations, sol.extra


def invariant_circle(ham: HamiltonianSystem, e: float, *, guess: InvariantCircle | None = None, segments: int = 4,
                     tol: float = 1e-10, max_iter: int = 25, rtol: float = 1e-11) -> InvariantCircle:
    """The member ``Gamma(e)`` of Proposition 2 near ``guess`` (default: Gamma_0 itself).

    Parameters
    ----------
    ham : HamiltonianSystem
        The Hamiltonian system of the problem.
    e : float
        The energy of the circle.
    guess : InvariantCircle or None, optional
        A nearby member to start Newton from (None: Gamma_0, ``q(0) = 0``, ``tau = T``).
    segments : int, optional
        Number of multiple-shooting segments of the return time.
    tol : float, optional
        Newton tolerance on the closing conditions.
    max_iter : int, optional
        Bound on the Newton steps.
    rtol : float, optional
        CVODES relative tolerance.

    Returns
    -------
    InvariantCircle
        The circle with its monodromy.

    Raises
    ------
    ContinuationError
        Newton did not converge to the tolerance.
    InvalidSettingsError
        ``e`` is not finite, or ``segments``, ``tol``, ``max_iter``, ``rtol`` are not positive.
    """
    where = "invariant_circle"
    require_instance(ham, HamiltonianSystem, "ham", where)
    if not (isinstance(e, numbers.Real) and not isinstance(e, bool) and math.isfinite(e)):
        raise InvalidSettingsError(f"{where}: the energy e must be a finite number, got {e!r}")
    segments, max_iter = positive_int(segments, "segments", where), positive_int(max_iter, "max_iter", where)
    tol, rtol = positive_float(tol, "tol", where), positive_float(rtol, "rtol", where)
    return _circle(_Shooter(ham, rtol), ham.period, float(e), guess, segments, tol, max_iter)


def _circle(sh: _Shooter, T: float, e: float, guess, K: int, tol: float, max_iter: int,
            deadline: float | None = None) -> InvariantCircle:
    n2 = sh.n2
    if guess is None:
        q0, tau = np.zeros(n2), T
    else:
        q0, tau = guess.q0, guess.tau
    w0 = [q0[1:]]
    for k in range(1, K):  # intermediate nodes from the guess trajectory
        w0.append(np.array(sh.flow(q0, k * tau / K)[0], dtype=float).reshape(-1))
    w0 = np.concatenate(w0 + [[tau]])
    w, res, it, mono = _newton(sh, T, e, w0, K, tol, max_iter, deadline)
    if not np.isfinite(res) or res > tol:
        raise ContinuationError(f"Gamma(e) at e = {e:.4g}: Newton residual {res:.2g} after {it} steps")
    return InvariantCircle(float(e), float(w[-1]), np.r_[0.0, w[:n2 - 1]], mono, res, it)


def continue_family(ham: HamiltonianSystem, e_max: float, *, e_min: float | None = None, step: float | None = None,
                    segments: int = 4, min_step: float | None = None, max_circles: int = 200,
                    rtol: float = 1e-11, tol: float = 1e-10, hyperbolic_tol: float = 1e-3,
                    time_budget: float | None = None) -> OrbitFamily:
    """Follow ``Gamma(e)`` from ``e = 0`` up to ``e_max`` and down to ``e_min`` (default ``-e_max``) (Proposition 2).

    The step starts at ``step`` (default ``e_max / 10``), grows by 1.5 after an easy correction, halves after a
    failed one, and the branch ends when it falls below ``min_step`` or when a circle's normal multipliers come
    within ``hyperbolic_tol`` of the unit circle (normal hyperbolicity, Theorem 1, is lost): the continuation's
    own limit, reported in ``stop_reason``. Every loop is bounded: at most ``max_circles`` circles and
    ``4 max_circles`` corrections per branch, and ``time_budget`` seconds in all.

    Parameters
    ----------
    ham : HamiltonianSystem
        ``X_H`` of eq. (7) [hamiltoniansys].
    e_max : float
        Upper end of the requested range of ``H = e`` (finite, ``>= 0``).
    e_min : float, optional
        Lower end (finite, ``<= 0``; default ``-e_max``).
    step, min_step : float, optional
        Initial and smallest step in ``e``.
    segments : int, optional
        Shooting segments per circle.
    max_circles : int, optional
        Bound on the circles of each branch.
    rtol, tol : float, optional
        CVODES tolerance and the Newton tolerance of each circle.
    hyperbolic_tol : float, optional
        Distance of the normal multipliers from the unit circle below which a branch ends.
    time_budget : float, optional
        Seconds after which the continuation stops where it is (``None``: no limit besides the counts).

    Returns
    -------
    OrbitFamily
        The circles found, sorted by ``e``, and why each branch stopped.

    Raises
    ------
    InvalidSettingsError
        A range or step that is not finite, or ``e_min > 0``, ``e_max < 0``.
    ContinuationError
        ``Gamma_0`` itself could not be corrected.
    """
    e_min = -e_max if e_min is None else e_min
    for name, v in (("e_max", e_max), ("e_min", e_min), ("step", step if step is not None else 1.0),
                    ("min_step", min_step if min_step is not None else 1.0)):
        if not np.isfinite(v):
            raise InvalidSettingsError(f"continue_family: {name} must be finite, got {v}")
    if e_max < 0 or e_min > 0:
        raise InvalidSettingsError(f"continue_family: need e_min <= 0 <= e_max, got [{e_min}, {e_max}]")
    deadline = None if time_budget is None else time.monotonic() + float(time_budget)
    sh = _Shooter(ham, rtol)
    T = ham.period
    step0 = step or max(abs(e_max), abs(e_min)) / 10 or 1.0
    min_step = min_step or step0 / 256
    base = _circle(sh, T, 0.0, None, segments, tol, 25)
    branches, reasons = [], []
    for target in (e_max, e_min):
        if target == 0:
            continue
        sign = np.sign(target)
        circles = [base]
        h = step0
        reason = f"reached e = {target:g}"
        attempts = 0
        while abs(circles[-1].e) < abs(target) - 1e-15 and len(circles) < max_circles:
            attempts += 1
            if attempts > 4 * max_circles:
                reason = f"stopped after {attempts - 1} corrections at e = {circles[-1].e:.4g}"
                break
            if deadline is not None and time.monotonic() > deadline:
                reason = f"time budget of {time_budget:g} s used up at e = {circles[-1].e:.4g}"
                break
            e_new = circles[-1].e + sign * min(h, abs(target - circles[-1].e))
            if len(circles) >= 2:  # secant predictor on (a, tau) in e
                c1, c2 = circles[-2], circles[-1]
                slope = (e_new - c2.e) / (c2.e - c1.e)
                guess = InvariantCircle(e_new, c2.tau + slope * (c2.tau - c1.tau), c2.q0 + slope * (c2.q0 - c1.q0),
                                        c2.monodromy, 0.0, 0)
            else:
                guess = circles[-1]
            try:
                c = _circle(sh, T, e_new, guess, segments, tol, 12, deadline)
                if hyperbolicity_gap(c.monodromy) < hyperbolic_tol:
                    if h / 2 < min_step:
                        reason = f"normal hyperbolicity lost near e = {c.e:.4g} (normal multipliers " \
                                 f"{np.round(np.abs(normal_multipliers(c.monodromy)), 4).tolist()} reach the unit circle)"
                        break
                    h /= 2
                    continue
                circles.append(c)
                if c.iterations <= 3:
                    h *= 1.5
            except (ContinuationError, IntegrationError, RuntimeError) as exc:
                h /= 2
                if h < min_step:
                    reason = f"step collapsed at e = {circles[-1].e:.4g} ({str(exc).splitlines()[0]})"
                    break
        else:
            if len(circles) >= max_circles:
                reason = f"{max_circles} circles computed, up to e = {circles[-1].e:.4g}"
        branches.append(circles[1:])
        reasons.append(reason)
    allc = sorted([base] + [c for b in branches for c in b], key=lambda c: c.e)
    return OrbitFamily(tuple(allc), "; ".join(reasons), float(T))
