"""The linear theory of a hybrid periodic orbit in transverse coordinates: Hale's frame on each side of the impact,
the transverse jump ``Pi``, the hybrid linearized Hamiltonian system and the hybrid periodic Riccati equation.

Along the flight ``[0+, T-]`` the frame ``Z(t)`` (``n x (n-1)``, orthonormal, ``Z^T f = 0``) is Hale's: transported
by ``Z' = (e' e^T - e e'^T) Z`` with ``e = f / |f|`` (eq. (3) [def_trafo_Hale]), so ``Z'^T Z = 0`` and the
transverse linearization is ``A(t) = Z^T Df Z``, ``B(t) = Z^T g`` (eq. (4) [controlSys_transformed] linearized).
The frame starts at ``Z(0+)``, an orthonormal basis of ``f(z0)``'s complement, and ends at ``Z(T-)``. The impact
maps a perturbation ``dz-`` to ``Xi dz-`` (:func:`~orbitlib.core.hybrid.saltation_matrix`); in transverse
coordinates this is the **transverse jump** (stated in :mod:`orbitlib.core.conventions`)::

    xa(0+) = Pi xa(T-),    Pi = Z(0+)^T Xi Z(T-)

(the part of ``Xi`` along ``f+`` is a phase shift and drops out). ``Pi Phi_a(T-, 0+)``, with the flight's
transverse transition ``Phi_a = Z(T-)^T Phi Z(0+)``, equals ``Z(0+)^T M Z(0+)``: its eigenvalues are the Poincare
map's multipliers. With the cost ``int 1/2 xa^T Q xa + u^T R u dt`` the Hamiltonian system of the flight is
eq. (8) [lin_hamiltoniansys], ``Ham(t) = [[A, -Rbar], [-Q, -A^T]]``, ``Rbar = 1/2 B R^-1 B^T``, and the impact the
symplectic jump ``(xa, pa) -> (Pi xa, Pi^-T pa)``; the hybrid periodic Riccati equation (Manchester, Mettin, Iida &
Tedrake, IJRR 30(3), 2011) is eq. (11) [p1Riccati] on the flight with the jump condition::

    -P' = A^T P + P A - P Rbar P + Q  on (0+, T-),    P(T-) = Pi^T P(0+) Pi.

:func:`hybrid_riccati` solves it from the stable subspace of the hybrid Hamiltonian monodromy and cross-checks it by
a backward sweep of the Riccati equation over periods, at ``0+`` and over the whole flight. Where ``Pi`` is singular
(a reset that forgets a transverse direction) the Hamiltonian jump does not exist, but the Riccati jump does: the
sweep then gives ``P`` itself, checked by a second sweep from another start and by the subspace carried forward.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.linalg as sla

from ..errors import (IntegrationError, InvalidCostError, MultiplierAccuracyError, NotStabilizableError, RiccatiAccuracyError,
                      SingularResetError, UnitCircleMultiplierError)
from ..tools.interrupt import interruptible
from .checks import positive_float, positive_int, require_instance
from .hybrid import HybridOrbit, complement_basis
from .integrate import DEFAULT_RTOL, checked, cvodes_integrator, failure_reason
from .problem import QuadraticCost, as_weight

__all__ = ["HybridTransverse", "hybrid_transverse", "HybridRiccati", "hybrid_riccati", "extended_frames",
           "constant_weights", "continued_solution", "hale_transport", "SubspaceRiccati", "subspace_riccati"]

#: The transverse jump is singular (no Hamiltonian jump) where ``sigma_min(Pi) / |Xi|`` is below this.
SINGULAR_RESET_TOL = 1e-8

#: Where the jump is singular the sweep gives ``P(0+)`` itself: its stopping tolerance is this fraction of ``tol``
#: (the contraction is not known before), and a second sweep from a large ``P`` must meet it.
SINGULAR_SWEEP_TOL_FACTOR = 1e-2

#: The scale below which a swept ``P`` counts as 0 (its changes are then measured absolutely).
SWEEP_FLOOR = 1e-14


def _integrated(integ: ca.Function, what: str, hint: str = "", **inputs) -> np.ndarray:
    """``integ(**inputs)["xf"]``, checked finite: a CVODES failure an :class:`~orbitlib.errors.IntegrationError` that
    says what was integrated (and ``hint``), Ctrl-C inside CVODES a ``KeyboardInterrupt``."""
    try:
        with interruptible():
            out = integ(**inputs)["xf"]
    except RuntimeError as exc:
        raise IntegrationError(f"{what} could not be integrated: {failure_reason(exc)}{hint}") from exc
    return checked(out, what)


def constant_weights(cost: QuadraticCost, k: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    """The constant weights of the cost ``int 1/2 xa^T Q xa + u^T R u dt`` (eq. (5) [cost_new_coordinates]) on a hybrid
    orbit, checked.

    Parameters
    ----------
    cost : QuadraticCost
        The weights.
    k, m : int
        ``n - 1`` and the input dimension.

    Returns
    -------
    tuple of numpy.ndarray
        ``(Q, R)``, ``k x k`` and ``m x m``.

    Raises
    ------
    InvalidCostError
        A phase-dependent ``Q(x0)`` or weights of the wrong shapes.
    """
    if callable(cost.Q):
        raise InvalidCostError("a hybrid orbit takes a constant Q (a phase-dependent Q(x0) is not supported yet)")
    Q, R = as_weight(cost.Q, "Q"), cost.R_array()
    if Q.shape != (k, k) or R.shape != (m, m):
        raise InvalidCostError(f"Q must be {k} x {k} (on xa) and R {m} x {m}, got {Q.shape} and {R.shape}")
    return Q, R


def hale_transport(system, z, Z, R: np.ndarray):
    """Along the unforced flow at ``z``: ``(f, dZ/dt, A, Rbar)`` with Hale's transport ``Z' = (e' e^T - e e'^T) Z``
    (eq. (3) [def_trafo_Hale], ``e = f / |f|``), ``A = Z^T Df Z``, ``B = Z^T g`` and ``Rbar = 1/2 B R^-1 B^T``.

    Parameters
    ----------
    system : ControlSystem
        The flow (its compiled ``f``, ``g`` and ``Df``).
    z : casadi.SX
        The state (``n x 1``).
    Z : casadi.SX
        The frame (``n x (n-1)``).
    R : numpy.ndarray
        The input weight (``m x m``).

    Returns
    -------
    tuple of casadi.SX
        ``(f, dZ/dt, A, Rbar)`` as CasADi expressions.
    """
    f_fn, g_fn = system.functions
    f, Df = f_fn(z), system.drift_jacobian_fn(z)
    nf = ca.norm_2(f)
    e = f / nf
    de = (ca.mtimes(Df, f) - e * ca.mtimes(e.T, ca.mtimes(Df, f))) / nf
    dZ = ca.mtimes(ca.mtimes(de, e.T) - ca.mtimes(e, de.T), Z)
    A = ca.mtimes([Z.T, Df, Z])
    B = ca.mtimes(Z.T, g_fn(z))
    return f, dZ, A, 0.5 * ca.mtimes([B, ca.DM(np.linalg.inv(R)), B.T])


def _frame_and_hamiltonian_ode(orbit: HybridOrbit, Q: np.ndarray, R: np.ndarray):
    """The flight's ODE in normalised time ``s`` in ``[0, 1]``: ``z`` (flow), ``Z`` (Hale's transport) and the
    Hamiltonian transition ``Y`` of ``Ham(t)``; returns ``(state symbol, ode, k)``."""
    system = orbit.system.flow
    n, k = system.n, system.n - 1
    w = ca.SX.sym("w", n + n * k + 4 * k * k)
    z, Z, Y = w[:n], ca.reshape(w[n:n + n * k], n, k), ca.reshape(w[n + n * k:], 2 * k, 2 * k)
    f, dZ, A, Rbar = hale_transport(system, z, Z, R)
    Ham = ca.vertcat(ca.horzcat(A, -Rbar), ca.horzcat(-ca.DM(Q), -A.T))
    ode = orbit.period * ca.vertcat(f, ca.vec(dZ), ca.vec(ca.mtimes(Ham, Y)))
    return w, ode, k


@dataclass(frozen=True)
class HybridTransverse:
    """The orbit in transverse coordinates: Hale's frame along the flight, the transverse jump and the hybrid
    Hamiltonian monodromy.

    Attributes
    ----------
    orbit : HybridOrbit
        The orbit.
    cost : QuadraticCost
        ``Q`` (``(n-1) x (n-1)``, on ``xa``) and ``R`` (``m x m``).
    times : numpy.ndarray
        Sample times of the flight, ``0`` to ``T``.
    frames : numpy.ndarray
        ``Z(t)`` at ``times``, shape ``(len(times), n, n - 1)``: ``frames[0] = Z(0+)``, ``frames[-1] = Z(T-)``.
    hamiltonian_transitions : numpy.ndarray
        ``Y(t) = Phi_Ham(t, 0+)`` at ``times``, shape ``(len(times), 2k, 2k)``.
    jump : numpy.ndarray
        ``Pi = Z(0+)^T Xi Z(T-)``.
    transverse_monodromy : numpy.ndarray
        ``Pi Phi_a(T-, 0+)``, ``Phi_a = Z(T-)^T Phi Z(0+)``.
    hamiltonian_monodromy : numpy.ndarray or None
        ``diag(Pi, Pi^-T) Y(T-)``; ``None`` where ``Pi`` is singular (``singular_jump`` says why).
    symplecticity_error : float
        ``|M^T J M - J| / |M|^2`` of the Hamiltonian monodromy (of the flight's ``Y(T-)`` where ``Pi`` is singular).
    frame_error : float
        The largest ``|Z^T Z - I|`` and ``|Z^T f| / |f|`` over the flight's samples.
    singular_jump : str
        Empty, or why the Hamiltonian jump does not exist (a rank-deficient reset, e.g. massless legs).
    """

    orbit: HybridOrbit = field(repr=False)
    cost: QuadraticCost = field(repr=False)
    times: np.ndarray = field(repr=False)
    frames: np.ndarray = field(repr=False)
    hamiltonian_transitions: np.ndarray = field(repr=False)
    jump: np.ndarray
    transverse_monodromy: np.ndarray = field(repr=False)
    hamiltonian_monodromy: np.ndarray = field(repr=False)
    symplecticity_error: float
    frame_error: float
    singular_jump: str = ""

    @property
    def transverse_multipliers(self) -> np.ndarray:
        """Eigenvalues of ``transverse_monodromy`` by decreasing modulus (the Poincare map's multipliers)."""
        lam = np.linalg.eigvals(self.transverse_monodromy)
        return lam[np.lexsort((lam.imag, -np.abs(lam)))]

    @property
    def hamiltonian_multipliers(self) -> np.ndarray:
        """Eigenvalues of ``hamiltonian_monodromy`` by decreasing modulus (reciprocal pairs).

        Raises
        ------
        SingularResetError
            ``Pi`` is singular: there is no Hamiltonian monodromy.
        """
        if self.hamiltonian_monodromy is None:
            raise SingularResetError(self.singular_jump)
        lam = np.linalg.eigvals(self.hamiltonian_monodromy)
        return lam[np.lexsort((lam.imag, -np.abs(lam)))]


def hybrid_transverse(orbit: HybridOrbit, cost: QuadraticCost, *, samples: int = 201,
                      rtol: float = DEFAULT_RTOL, tol: float = 1e-8) -> HybridTransverse:
    """Hale's frame along the flight, the transverse jump ``Pi`` and the hybrid Hamiltonian monodromy (module text).

    Parameters
    ----------
    orbit : HybridOrbit
        The orbit (:func:`~orbitlib.core.hybrid.find_hybrid_orbit`).
    cost : QuadraticCost
        Constant weights: ``Q`` on ``xa`` (``(n-1) x (n-1)``), ``R`` on ``u`` (``m x m``).
    samples : int, optional
        Sample times of the flight (at least 2).
    rtol : float, optional
        CVODES' relative tolerance.
    tol : float, optional
        The bound on the symplecticity and frame errors. A stiff flight (a smooth contact lasting ``~eps``) turns the
        frame by ``pi`` within ``~eps``: its orthonormality drifts to 3e-8 at ``eps = 1e-4`` (rtol 1e-13).

    Returns
    -------
    HybridTransverse
        Frames, ``Pi``, the transverse and the Hamiltonian monodromies, with the certificate. Where ``Pi`` is (near)
        singular there is no Hamiltonian monodromy (``singular_jump`` says so; its multipliers raise
        :class:`~orbitlib.errors.SingularResetError`), and :func:`hybrid_riccati` takes the backward sweep.

    Raises
    ------
    MultiplierAccuracyError
        The Hamiltonian monodromy is not symplectic to ``tol``, or the frame not orthonormal to the flow to ``tol``.
    IntegrationError
        CVODES failed along the flight.
    """
    require_instance(orbit, HybridOrbit, "orbit", "hybrid_transverse")
    require_instance(cost, QuadraticCost, "cost", "hybrid_transverse")
    samples = positive_int(samples, "samples", "hybrid_transverse", minimum=2)
    system, n = orbit.system.flow, orbit.system.n
    Q, R = constant_weights(cost, n - 1, system.m)
    w, ode, k = _frame_and_hamiltonian_ode(orbit, Q, R)
    s = np.linspace(0.0, 1.0, samples)
    integ = cvodes_integrator("hybrid_flight", {"x": w, "ode": ode}, 0.0, s[1:], rtol=rtol)
    Z0 = complement_basis(system.drift(orbit.z0))
    w0 = np.r_[orbit.z0, Z0.ravel(order="F"), np.eye(2 * k).ravel(order="F")]
    out = _integrated(integ, "the frame along the hybrid orbit's flight", x0=w0)
    W = np.vstack([w0[None, :], out.T])
    frames = W[:, n:n + n * k].reshape(-1, k, n).transpose(0, 2, 1)
    Y = W[:, n + n * k:].reshape(-1, 2 * k, 2 * k).transpose(0, 2, 1)
    flows = [system.drift(z) for z in W[:, :n]]
    frame_error = max(max(float(np.abs(F.T @ F - np.eye(k)).max()),
                          float(np.abs(F.T @ f).max() / np.linalg.norm(f))) for F, f in zip(frames, flows))
    Pi = Z0.T @ orbit.impact.saltation @ frames[-1]
    sv = np.linalg.svd(Pi, compute_uv=False)
    note = ""
    if sv[-1] < SINGULAR_RESET_TOL * np.linalg.norm(orbit.impact.saltation, 2):
        note = (f"the transverse jump Pi = Z(0+)^T Xi Z(T-) is singular (singular values "
                f"{np.array2string(sv, precision=3)}): the reset loses a transverse direction, so the Hamiltonian "
                "jump (xa, pa) -> (Pi xa, Pi^-T pa) does not exist (the Riccati jump P(T-) = Pi^T P(0+) Pi does: "
                "hybrid_riccati takes the backward sweep)")
    Phi_a = frames[-1].T @ orbit.flow_monodromy @ Z0
    M_H = None if note else sla.block_diag(Pi, np.linalg.inv(Pi).T) @ Y[-1]
    J = np.block([[np.zeros((k, k)), np.eye(k)], [-np.eye(k), np.zeros((k, k))]])
    M = Y[-1] if M_H is None else M_H  # the flight's transition alone where the jump is singular
    sym = float(np.abs(M.T @ J @ M - J).max() / max(1.0, np.abs(M).max() ** 2))
    tol = positive_float(tol, "tol", "hybrid_transverse")
    if sym > tol or frame_error > tol:
        raise MultiplierAccuracyError(f"the hybrid transverse system is not accurate: symplecticity error {sym:.1e}, "
                                      f"frame error {frame_error:.1e} (both should be below {tol:g}); use a tighter "
                                      "rtol")
    return HybridTransverse(orbit, cost, s * orbit.period, frames, Y, Pi, Pi @ Phi_a, M_H, sym, frame_error, note)


@dataclass(frozen=True)
class HybridRiccati:
    """The stabilizing solution of the hybrid periodic Riccati equation (module text) with its certificate.

    Attributes
    ----------
    transverse : HybridTransverse
        The frames, the jump and the Hamiltonian monodromy it came from.
    times : numpy.ndarray
        Sample times of the flight.
    P : numpy.ndarray
        ``P(t)`` at ``times``, shape ``(len(times), k, k)``; ``P[0] = P(0+)``, ``P[-1] = P(T-)``.
    closed_loop_multipliers : numpy.ndarray
        Eigenvalues of ``Pi Phi_cl(T-, 0+)``, the linear feedback's step map (inside the unit circle).
    jump_residual : float
        ``|P(T-) - Pi^T P(0+) Pi| / |P|``.
    symmetry_error : float
        ``|P - P^T| / |P|`` over the samples.
    sweep_difference : float
        ``|P(0+) - P_other(0+)| / |P|``: against the backward sweep from ``P = 0`` (subspace route), or the second
        sweep from a large ``P`` (sweep route).
    sweeps : int
        Periods the backward sweep took to converge.
    flight_difference : float
        ``max_t |P(t) - P_other(t)| / |P|`` over the flight's samples: the Riccati equation integrated backward from
        the sweep's ``P(T-)`` against the subspace carried forward (required below 1e-8 on the subspace route only).
    route : str
        ``"stable subspace"``, ``"backward sweep (singular jump)"`` or ``"backward sweep (stiff weights)"``.
    certified : bool
        Whether the route's checks passed (:func:`hybrid_riccati` returns only certified solutions).
    """

    transverse: HybridTransverse = field(repr=False)
    times: np.ndarray = field(repr=False)
    P: np.ndarray = field(repr=False)
    closed_loop_multipliers: np.ndarray
    jump_residual: float
    symmetry_error: float
    sweep_difference: float
    sweeps: int
    flight_difference: float = 0.0
    route: str = "stable subspace"
    certified: bool = True

    def describe(self) -> str:
        """The certificate's numbers in one line (for error messages).

        Returns
        -------
        str
            The route, the residuals and the largest closed-loop multiplier.
        """
        return (f"{self.route}: jump residual {self.jump_residual:.1e}, asymmetry {self.symmetry_error:.1e} (below "
                f"1e-9), largest closed-loop multiplier {np.abs(self.closed_loop_multipliers).max():.6g} (below 1), "
                f"the second solution {self.sweep_difference:.1e} apart at 0+ (below 1e-8) and "
                f"{self.flight_difference:.1e} over the flight")

    @property
    def trace(self) -> np.ndarray:
        """``trace P(t)`` at ``times``."""
        return np.trace(self.P, axis1=1, axis2=2)


def _stable_subspace(M_H: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(X0, Y0, multipliers)``: a real basis of the stable subspace of the hybrid Hamiltonian monodromy (ordered
    real Schur form) and its multipliers; typed errors for multipliers on the unit circle or a non-graph subspace."""
    lam = np.linalg.eigvals(M_H)
    closest = float(np.min(np.abs(np.abs(lam) - 1.0)))
    if closest < 1e-8:
        raise UnitCircleMultiplierError(f"the hybrid Hamiltonian monodromy has multipliers on the unit circle "
                                        f"(closest | |mu| - 1 | = {closest:.1e}): no stabilizing hybrid Riccati "
                                        "solution; weight the undamped transverse directions in Q")
    S, U, sdim = sla.schur(M_H, output="real", sort="iuc")
    if sdim != k:
        raise MultiplierAccuracyError(f"the hybrid Hamiltonian monodromy has {sdim} multipliers inside the unit "
                                      f"circle, not k = {k}: its reciprocal pairs are broken (inaccurate monodromy)")
    X0, Y0 = U[:k, :k], U[k:, :k]
    if np.linalg.cond(X0) > 1e10:
        raise NotStabilizableError("the stable subspace of the hybrid Hamiltonian monodromy is not a graph over xa "
                                   f"(cond X = {np.linalg.cond(X0):.1e}): the hybrid pair (A, Rbar, Pi) is not "
                                   "stabilizable or (Q, A, Pi) not detectable")
    return X0, Y0, lam[np.abs(lam) < 1]


def _backward_flight(tr: HybridTransverse, R: np.ndarray, Q: np.ndarray, rtol: float, grid,
                     with_transition: bool = False) -> ca.Function:
    """CVODES for eq. (11) [p1Riccati] backward over the flight, with the orbit and Hale's frame, in reversed time
    ``tau = 1 - t / T`` from ``(z(T-), Z(T-), P(T-))``, output at ``grid`` (values of ``tau``); with
    ``with_transition`` also ``W(t) = Phi_cl(T-, t)``, the closed loop's transition to the flight's end
    (``dW/dt = -W (A - Rbar P)``, ``W(T-) = I``: backward, where the closed loop contracts, it is accurate)."""
    orbit = tr.orbit
    system, n, k = orbit.system.flow, orbit.system.n, orbit.system.n - 1
    v = ca.SX.sym("v", n + n * k + k * k * (1 + with_transition))
    z, Z = v[:n], ca.reshape(v[n:n + n * k], n, k)
    P = ca.reshape(v[n + n * k:n + n * k + k * k], k, k)
    f, dZ, A, Rbar = hale_transport(system, z, Z, R)
    minus_dP = ca.mtimes(A.T, P) + ca.mtimes(P, A) - ca.mtimes([P, Rbar, P]) + ca.DM(Q)
    T = orbit.period  # reversed time tau = 1 - s: d/dtau = -T d/dt
    parts = [-f, -ca.vec(dZ), ca.vec(minus_dP)]
    if with_transition:
        W = ca.reshape(v[n + n * k + k * k:], k, k)
        parts.append(ca.vec(ca.mtimes(W, A - ca.mtimes(Rbar, P))))
    return cvodes_integrator("hybrid_riccati_sweep", {"x": v, "ode": T * ca.vertcat(*parts)}, 0.0, grid, rtol=rtol)


def _sweep_once(tr: HybridTransverse, integ: ca.Function, P0: np.ndarray, with_transition: bool = False):
    """``P`` on the integrator's grid (columns) from ``P(T-) = Pi^T P0 Pi`` backward over the flight (and, with
    ``with_transition``, ``W = Phi_cl(T-, t)`` at the grid's last time)."""
    orbit, n, k = tr.orbit, tr.orbit.system.n, tr.orbit.system.n - 1
    v0 = np.r_[orbit.impact.z_minus, tr.frames[-1].ravel(order="F"), (tr.jump.T @ P0 @ tr.jump).ravel(order="F")]
    if with_transition:
        v0 = np.r_[v0, np.eye(k).ravel()]
    out = np.asarray(_integrated(integ, "the backward sweep of the hybrid Riccati equation", x0=v0))
    P = out[n + n * k:n + n * k + k * k].reshape(k, k, -1, order="F")
    return (P, out[n + n * k + k * k:, -1].reshape(k, k, order="F")) if with_transition else P


def _sweep(tr: HybridTransverse, Q: np.ndarray, R: np.ndarray, rtol: float, max_sweeps: int,
           tol: float, start: np.ndarray | None = None) -> tuple[np.ndarray, int]:
    """``P(0+)`` by the backward sweep: ``P(T-) = Pi^T P(0+) Pi``, then eq. (11) [p1Riccati] backward over the flight,
    from ``P = start`` (default 0), until ``P(0+)`` changes by at most ``tol`` relative (the caller scales ``tol`` by
    the closed loop's contraction)."""
    k = tr.orbit.system.n - 1
    integ = _backward_flight(tr, R, Q, rtol, 1.0)
    P0 = np.zeros((k, k)) if start is None else np.asarray(start, dtype=float)
    for sweep in range(1, max_sweeps + 1):
        P_new = _sweep_once(tr, integ, P0)[:, :, -1]
        # relative, with an absolute floor: with Q = 0 on a passively stable orbit P is 0 up to rounding noise
        change = float(np.abs(P_new - P0).max() / max(np.abs(P_new).max(), SWEEP_FLOOR))
        P0 = 0.5 * (P_new + P_new.T)
        if change <= tol:
            return P0, sweep
    raise RiccatiAccuracyError(f"the backward sweep of the hybrid Riccati equation did not converge in {max_sweeps} "
                               f"periods (last relative change {change:.1e}); the closed loop contracts slowly")


def _riccati_samples(tr: HybridTransverse, Q: np.ndarray, R: np.ndarray, rtol: float, P0: np.ndarray,
                     times) -> np.ndarray:
    """``P(t)`` at ``times`` in ``[0, T]`` by one backward pass of eq. (11) [p1Riccati] from ``P(T-) = Pi^T P0 Pi``
    (the stable direction of the Riccati flow: no loss of accuracy, unlike carrying the subspace forward)."""
    k = tr.orbit.system.n - 1
    tau, back = np.unique(np.clip(1.0 - np.asarray(times, dtype=float) / tr.orbit.period, 0.0, 1.0),
                          return_inverse=True)  # increasing, each time once (held ends repeat)
    inner = tau > 1e-15
    vals = np.empty((len(tau), k, k))
    vals[~inner] = tr.jump.T @ P0 @ tr.jump
    if inner.any():
        vals[inner] = _sweep_once(tr, _backward_flight(tr, R, Q, rtol, tau[inner]), P0).transpose(2, 0, 1)
    return vals[back.reshape(-1)]


def _swept_samples(tr: HybridTransverse, Q: np.ndarray, R: np.ndarray, rtol: float, P0: np.ndarray) -> np.ndarray:
    """``P(t)`` at the flight's samples from the converged ``P(0+)`` (:func:`_riccati_samples`)."""
    return _riccati_samples(tr, Q, R, rtol, P0, tr.times)


def _jump_and_symmetry(tr: HybridTransverse, P: np.ndarray) -> tuple[float, float]:
    """``|P(T-) - Pi^T P(0+) Pi|`` and ``|P - P^T|`` over the flight's samples, relative to ``|P|`` (floored at
    ``SWEEP_FLOOR``: ``P = 0`` for ``Q = 0`` on a passively stable orbit, where the errors are absolute)."""
    scale = max(float(np.abs(P).max()), SWEEP_FLOOR)
    return (float(np.abs(P[-1] - tr.jump.T @ P[0] @ tr.jump).max() / scale),
            float(np.abs(P - P.transpose(0, 2, 1)).max() / scale))


def _certified(tr: HybridTransverse, route: str, P: np.ndarray, closed: np.ndarray, sweep_difference: float,
               flight_difference: float, sweeps: int, require_flight: bool) -> HybridRiccati:
    """One route's solution with its checks (:func:`hybrid_riccati`) and whether they pass."""
    jump, symmetry = _jump_and_symmetry(tr, P)
    closed = closed[np.lexsort((closed.imag, -np.abs(closed)))]
    ok = (jump <= 1e-9 and symmetry <= 1e-9 and float(np.abs(closed).max()) < 1 and sweep_difference <= 1e-8
          and (flight_difference <= 1e-8 or not require_flight))
    return HybridRiccati(tr, tr.times, 0.5 * (P + P.transpose(0, 2, 1)), closed, jump, symmetry, sweep_difference,
                         sweeps, flight_difference, route, ok)


def _carried_forward(tr: HybridTransverse, X0: np.ndarray, Y0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``X(t)`` and ``P(t) = Y(t) X(t)^-1`` at the flight's samples, ``[X; Y](t) = Phi_Ham(t, 0+) [X0; Y0]``."""
    k = tr.orbit.system.n - 1
    XY = tr.hamiltonian_transitions @ np.vstack([X0, Y0])
    X, Y = XY[:, :k, :], XY[:, k:, :]
    return X, np.linalg.solve(X.transpose(0, 2, 1), Y.transpose(0, 2, 1)).transpose(0, 2, 1)


def _subspace_route(tr: HybridTransverse, Q, R, rtol: float, max_sweeps: int, tol: float) -> tuple:
    """The stable subspace of the hybrid Hamiltonian monodromy carried forward, checked by the backward sweep;
    returns the solution and the sweep's ``(P0, sweeps)``."""
    k = tr.orbit.system.n - 1
    X0, Y0, _ = _stable_subspace(tr.hamiltonian_monodromy, k)
    X, P = _carried_forward(tr, X0, Y0)
    closed = np.linalg.eigvals(tr.jump @ X[-1] @ np.linalg.inv(X[0]))
    rho = float(np.abs(closed).max())
    P_sweep, sweeps = _sweep(tr, Q, R, rtol, max_sweeps, tol * (1 - min(rho, 0.999999) ** 2))
    scale = max(float(np.abs(P).max()), SWEEP_FLOOR)
    sweep_difference = float(np.abs(P_sweep - P[0]).max() / max(scale, float(np.abs(P_sweep).max())))
    # the whole flight both ways: the subspace carried forward against the Riccati equation integrated backward
    flight_difference = float(np.abs(P - _swept_samples(tr, Q, R, rtol, P_sweep)).max() / scale)
    return (_certified(tr, "stable subspace", P, closed, sweep_difference, flight_difference, sweeps, True),
            (P_sweep, sweeps))


@dataclass(frozen=True)
class SubspaceRiccati:
    """The hybrid Riccati solution from the stable subspace alone (:func:`subspace_riccati`).

    Attributes
    ----------
    P : numpy.ndarray
        ``P(t) = Y(t) X(t)^-1`` at the flight's samples, shape ``(len(times), k, k)``.
    closed_loop_multipliers : numpy.ndarray
        ``eig(Pi X(T-) X(0+)^-1)``, by decreasing modulus.
    jump_residual : float
        ``|P(T-) - Pi^T P(0+) Pi| / |P|``.
    symmetry_error : float
        ``|P - P^T| / |P|`` over the samples.
    """

    P: np.ndarray = field(repr=False)
    closed_loop_multipliers: np.ndarray
    jump_residual: float
    symmetry_error: float


def subspace_riccati(transverse: HybridTransverse, tol: float = 1e-8) -> SubspaceRiccati:
    """The stabilizing hybrid Riccati solution from the stable subspace of the hybrid Hamiltonian monodromy, carried
    along the flight, without :func:`hybrid_riccati`'s backward sweeps.

    For stiff flights (a smooth contact lasting ``~eps``) the backward sweep's noise per period stops it from
    converging (measured: a relative change of 1e-5 per sweep at ``eps = 1e-3``, rtol 1e-13), while the Hamiltonian
    monodromy stays symplectic to 1e-10. Its own checks: the monodromy's symplecticity (:func:`hybrid_transverse`),
    the jump ``P(T-) = Pi^T P(0+) Pi`` and the symmetry of ``P`` to ``tol``, and the closed loop inside the unit circle.

    Parameters
    ----------
    transverse : HybridTransverse
        The transverse system, with an invertible jump.
    tol : float, optional
        The bound on the relative jump residual and asymmetry.

    Returns
    -------
    SubspaceRiccati
        ``P`` over the flight and the closed loop's multipliers.

    Raises
    ------
    SingularResetError
        ``Pi`` is singular (no Hamiltonian monodromy): use :func:`hybrid_riccati`.
    UnitCircleMultiplierError
        Multipliers on the unit circle.
    NotStabilizableError
        The stable subspace is not a graph over ``xa``.
    RiccatiAccuracyError
        The jump residual or the asymmetry exceeds ``tol``, or the closed loop is not stable.
    """
    require_instance(transverse, HybridTransverse, "transverse", "subspace_riccati")
    if transverse.hamiltonian_monodromy is None:
        raise SingularResetError(transverse.singular_jump)
    k = transverse.orbit.system.n - 1
    X0, Y0, _ = _stable_subspace(transverse.hamiltonian_monodromy, k)
    X, P = _carried_forward(transverse, X0, Y0)
    closed = np.linalg.eigvals(transverse.jump @ X[-1] @ np.linalg.inv(X[0]))
    closed = closed[np.lexsort((closed.imag, -np.abs(closed)))]
    jump, symmetry = _jump_and_symmetry(transverse, P)
    if not (jump <= tol and symmetry <= tol and float(np.abs(closed).max()) < 1):
        raise RiccatiAccuracyError(f"the stable subspace's Riccati solution is not certified: jump residual {jump:.1e}, "
                                   f"asymmetry {symmetry:.1e} (bound {tol:g}), largest closed-loop multiplier "
                                   f"{np.abs(closed).max():.6g}; use a tighter rtol in hybrid_transverse")
    return SubspaceRiccati(0.5 * (P + P.transpose(0, 2, 1)), closed, jump, symmetry)


def _sweep_route(tr: HybridTransverse, Q, R, rtol: float, max_sweeps: int, tol: float, route: str,
                 swept: tuple | None = None) -> HybridRiccati:
    """The backward sweep's fixed point (``swept = (P0, sweeps)`` if already computed), ``P(t)`` and the closed
    loop's transition integrated backward, checked by a second sweep from above and compared with the subspace
    carried forward (reported, not required)."""
    k = tr.orbit.system.n - 1
    P0, sweeps = swept if swept is not None else _sweep(tr, Q, R, rtol, max_sweeps, tol * SINGULAR_SWEEP_TOL_FACTOR)
    P = _swept_samples(tr, Q, R, rtol, P0)
    _, W0 = _sweep_once(tr, _backward_flight(tr, R, Q, rtol, 1.0, with_transition=True), P0, with_transition=True)
    closed = np.linalg.eigvals(tr.jump @ W0)
    scale = max(float(np.abs(P).max()), SWEEP_FLOOR)
    rho = float(np.abs(closed).max())
    P_above, _ = _sweep(tr, Q, R, rtol, max_sweeps, tol * (1 - min(rho, 0.999999) ** 2),
                        (1.0 + 10.0 * scale) * np.eye(k))
    sweep_difference = float(np.abs(P_above - P0).max() / max(scale, float(np.abs(P_above).max())))
    flight_difference = float(np.abs(_carried_forward(tr, np.eye(k), P0)[1] - P).max() / scale)
    return _certified(tr, route, P, closed, sweep_difference, flight_difference, sweeps, False)


def hybrid_riccati(transverse: HybridTransverse, *, rtol: float = DEFAULT_RTOL, max_sweeps: int = 2000,
                   tol: float = 1e-10) -> HybridRiccati:
    """The stabilizing solution of the hybrid periodic Riccati equation (module text), certified.

    Two routes, each with its own certificate (``route`` says which was taken):

    * **the stable subspace** ``[X0; Y0]`` of the hybrid Hamiltonian monodromy ``diag(Pi, Pi^-T) Phi_Ham(T-, 0+)``,
      ``P(0+) = Y0 X0^-1``, carried along the flight, ``P(t) = Y(t) X(t)^-1`` with ``[X; Y](t) = Phi_Ham(t, 0+)
      [X0; Y0]``; closed-loop multipliers ``eig(Pi X(T-) X0^-1)``. Certified if the jump residual
      ``|P(T-) - Pi^T P(0+) Pi|`` and the asymmetry are below ``1e-9`` relative (measured 1e-13 and 3e-11 on the
      compass gait with ``Q = I``, ``R = 1``; 5e-10 with ``Q = 100 I``), the multipliers lie inside the unit
      circle, and an independent backward sweep (eq. (11) [p1Riccati] integrated backward over periods with the
      jump, from ``P = 0``) gives the same ``P(0+)`` and the same ``P(t)`` over the flight to ``1e-8``.
    * **the backward sweep** where ``Pi`` is singular (no Hamiltonian jump), or where the subspace carried forward
      fails its certificate (stiff weights: it loses about ``eps cond(Phi_Ham)``): ``P(0+)`` is the sweep's fixed
      point from ``P = 0``, ``P(t)`` the Riccati equation integrated backward from ``P(T-) = Pi^T P(0+) Pi`` (its
      stable direction), the multipliers ``eig(Pi W(0+))`` with ``W(t) = Phi_cl(T-, t)`` integrated backward too.
      Certified if the fixed point's jump residual and the asymmetry are below ``1e-9``, the multipliers inside the
      unit circle, and a second sweep from a large ``P`` (from above, where the first came from below) reaches the
      same ``P(0+)`` to ``1e-8``.

    Parameters
    ----------
    transverse : HybridTransverse
        The orbit's transverse system (:func:`hybrid_transverse`).
    rtol : float, optional
        CVODES' relative tolerance of the backward sweep.
    max_sweeps : int, optional
        At most this many periods of the backward sweep.
    tol : float, optional
        The sweep's tolerance on ``P(0+)``: it stops when the change per period, times ``1 / (1 - rho^2)`` for the
        closed loop's spectral radius ``rho`` (the geometric tail of the remaining error), is below ``tol``.

    Returns
    -------
    HybridRiccati
        ``P(t)`` on the flight's samples with the certificate.

    Raises
    ------
    UnitCircleMultiplierError
        The hybrid Hamiltonian monodromy has multipliers on the unit circle.
    NotStabilizableError
        Its stable subspace is not a graph over ``xa``.
    RiccatiAccuracyError
        Neither route is certified, or the sweep does not converge.
    """
    require_instance(transverse, HybridTransverse, "transverse", "hybrid_riccati")
    max_sweeps = positive_int(max_sweeps, "max_sweeps", "hybrid_riccati")
    k = transverse.orbit.system.n - 1
    Q, R = constant_weights(transverse.cost, k, transverse.orbit.system.m)
    if transverse.hamiltonian_monodromy is None:
        result, failed = _sweep_route(transverse, Q, R, rtol, max_sweeps, tol, "backward sweep (singular jump)"), None
    else:
        try:
            result, swept = _subspace_route(transverse, Q, R, rtol, max_sweeps, tol)
        except MultiplierAccuracyError:  # the stiff monodromy's reciprocal pairs are lost: the sweep does not need them
            result, swept = None, None
        failed = result
        if result is None or not result.certified:
            result = _sweep_route(transverse, Q, R, rtol, max_sweeps, tol, "backward sweep (stiff weights)", swept)
    if not result.certified:
        raise RiccatiAccuracyError(
            "the hybrid Riccati solution is not certified: " + (f"{failed.describe()}; then " if failed else "")
            + f"{result.describe()}; large weight ratios (Q / R) make the Hamiltonian flight stiff: bring Q and R "
            "closer, or shorten the flight")
    return result


#: At most this many extra backward sweeps refine ``P(0+)`` to the fixed point of the sweep (:func:`continued_solution`).
MAX_REFINING_SWEEPS = 400


def _refined_fixed_point(tr: HybridTransverse, dae: dict, head_T: np.ndarray, P0: np.ndarray, rtol: float,
                         rate: float) -> np.ndarray:
    """``P(0+)`` refined by backward sweeps (jump, then eq. (11) [p1Riccati] over the flight from ``(z, Z)(T-) =
    head_T``): the certified solution is a fixed point to the sweep's tolerance, this one to the integrator's, so that
    the jump ``P(T-) = Pi^T P(0+) Pi`` holds between the continued samples as exactly as they are computed. A sweep
    contracts the error by ``rate`` (the closed loop's ``max |mu|^2``); the sweeps stop when the geometric tail
    ``change rate / (1 - rate)`` is below ``1e-15`` relative, or when a sweep no longer reduces the change (the
    integrator's noise), at most ``MAX_REFINING_SWEEPS``."""
    orbit = tr.orbit
    integ = cvodes_integrator("refining_sweep", dae, 0.0, [orbit.period], rtol=rtol)
    n, k = orbit.system.n, orbit.system.n - 1
    rate = min(max(float(rate), 0.0), 1.0 - 1e-6)
    last = np.inf
    for _ in range(MAX_REFINING_SWEEPS):
        x0 = np.r_[head_T, (tr.jump.T @ P0 @ tr.jump).ravel(order="F")]
        out = _integrated(integ, "a refining backward sweep of the hybrid Riccati equation", x0=x0, p=-1.0)
        P_new = out[n + n * k:].reshape(k, k, order="F")
        P_new = 0.5 * (P_new + P_new.T)
        change = float(np.abs(P_new - P0).max() / max(float(np.abs(P_new).max()), SWEEP_FLOOR))
        P0 = P_new
        if change * rate / (1.0 - rate) <= 1e-15 or change >= last:
            break
        last = change
    return P0


def continued_solution(riccati: HybridRiccati, times, rtol: float = DEFAULT_RTOL) -> tuple[np.ndarray, np.ndarray,
                                                                                          np.ndarray]:
    """The orbit, Hale's frame and ``P`` at ``times``, the flight's solution continued analytically past its ends.

    On the flight ``[0, T]``, ``P`` is eq. (11) [p1Riccati] integrated backward from ``P(T-) = Pi^T P(0+) Pi`` (its
    stable direction), with the orbit and the frame from ``(z(T-), Z(T-))``, after ``P(0+)`` is refined by backward
    sweeps to the fixed point of this integration (so that the jump holds between the samples to the integrator's
    accuracy, not only to the certified solution's); beyond ``T`` the same equations run
    forward from ``(z(T-), Z(T-), P(T-))``, before ``0`` backward from ``(z(0+), Z(0+), P(0+))``, the guard ignored.
    Unlike :func:`extended_frames` (whose ``P`` is held beyond the ends), these are the flight's own functions
    continued: the coefficients of the hybrid value function's series are defined on such an interval
    (:mod:`orbitlib.synthesis.hybrid_series`), since a perturbed state strikes late or lands early.

    Parameters
    ----------
    riccati : HybridRiccati
        The hybrid Riccati solution (:func:`hybrid_riccati`).
    times : array_like
        The times (any order; beyond ``[0, T]`` by a fraction of ``T``).
    rtol : float, optional
        CVODES' relative tolerance.

    Returns
    -------
    tuple of numpy.ndarray
        ``(gamma, Z, P)`` at ``times``: shapes ``(N, n)``, ``(N, n, n-1)``, ``(N, n-1, n-1)``.

    Raises
    ------
    IntegrationError
        The flow or the Riccati equation cannot be continued that far.
    """
    require_instance(riccati, HybridRiccati, "riccati", "continued_solution")
    tr = riccati.transverse
    orbit = tr.orbit
    system, n, k, T = orbit.system.flow, orbit.system.n, orbit.system.n - 1, orbit.period
    Q, R = constant_weights(tr.cost, k, system.m)
    t = np.asarray(times, dtype=float).reshape(-1)
    v = ca.SX.sym("v", n + n * k + k * k)
    sign = ca.SX.sym("sign")  # t = t_start + sign tau
    Z, P = ca.reshape(v[n:n + n * k], n, k), ca.reshape(v[n + n * k:], k, k)
    f, dZ, A, Rbar = hale_transport(system, v[:n], Z, R)
    minus_dP = ca.mtimes(A.T, P) + ca.mtimes(P, A) - ca.mtimes([P, Rbar, P]) + ca.DM(Q)
    flow = {"x": v[:n + n * k], "p": sign, "ode": sign * ca.vertcat(f, ca.vec(dZ))}
    full = {"x": v, "p": sign, "ode": ca.vertcat(sign * f, sign * ca.vec(dZ), -sign * ca.vec(minus_dP))}

    def run(dae: dict, t_start: float, s: float, x0: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """The states at the reversed or forward times ``tau >= 0`` from ``x0`` at ``t_start`` (rows)."""
        vals = np.empty((len(tau), len(x0)))
        inner = tau > 0
        vals[~inner] = x0
        if inner.any():
            integ = cvodes_integrator("continued_flight", dae, 0.0, tau[inner], rtol=rtol)
            vals[inner] = _integrated(integ, f"the flight's solution continued to t = {t_start + s * tau[-1]:.6g}",
                                      "; use a shorter continuation", x0=x0, p=s).T
        return vals

    # on the flight the orbit and the frame run forward from 0+ (where they are exact) and P backward from T- (its
    # stable direction); beyond the ends all three run outward, from the same orbit and frame, so that the samples of
    # gamma and Z are one trajectory (the orbit's closure error would otherwise be a kink at T)
    flight = (t >= 0) & (t <= T)
    tau, back = np.unique(np.r_[t[flight], T], return_inverse=True)
    head_0 = np.r_[orbit.z0, tr.frames[0].ravel(order="F")]
    forward = run(flow, 0.0, 1.0, head_0, tau)
    head_T = forward[-1]
    P0 = _refined_fixed_point(tr, full, head_T, riccati.P[0], rtol,
                              float(np.max(np.abs(riccati.closed_loop_multipliers))) ** 2)
    P_end = tr.jump.T @ P0 @ tr.jump
    out = np.empty((len(t), v.shape[0]))
    out[flight, :n + n * k] = forward[back[:-1]]
    for t_start, s, x0, sel in ((T, -1.0, np.r_[head_T, P_end.ravel(order="F")], flight),
                                (T, 1.0, np.r_[head_T, P_end.ravel(order="F")], t > T),
                                (0.0, -1.0, np.r_[head_0, P0.ravel(order="F")], t < 0)):
        if not sel.any():
            continue
        tau, back = np.unique(np.abs(t[sel] - t_start), return_inverse=True)
        vals = run(full, t_start, s, x0, tau)[back.reshape(-1)]
        cols = slice(n + n * k, None) if sel is flight else slice(None)
        out[np.flatnonzero(sel)[:, None], np.arange(v.shape[0])[cols][None, :]] = vals[:, cols]
    gamma = out[:, :n]
    frames = out[:, n:n + n * k].reshape(-1, k, n).transpose(0, 2, 1)
    P = out[:, n + n * k:].reshape(-1, k, k).transpose(0, 2, 1)
    return gamma, frames, 0.5 * (P + P.transpose(0, 2, 1))


def extended_frames(riccati: HybridRiccati, margin: float = 0.25, samples: int = 601,
                    rtol: float = DEFAULT_RTOL) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The orbit, Hale's frame and ``P`` on ``[-margin T, (1 + margin) T]``: the flight continued past its ends by the
    unforced flow (ignoring the guard), so that a perturbed walker that impacts late or early still has a phase.

    ``P`` is the Riccati equation integrated backward from ``P(T-) = Pi^T P(0+) Pi`` to each sample of the flight
    (no interpolation of the solution's samples), held at ``P(0+)`` before ``0`` and at ``P(T-)`` after ``T``; the
    frame is transported by the same
    equation beyond the ends. These are the data of the linear feedback ``u = -1/2 R^-1 B(t)^T P(t) xa``,
    ``xa = Z(t)^T (z - gamma(t))`` (:mod:`orbitlib.control.hybrid_loop`).

    Parameters
    ----------
    riccati : HybridRiccati
        The hybrid Riccati solution (:func:`hybrid_riccati`).
    margin : float, optional
        The continuation past each end, as a fraction of ``T``.
    samples : int, optional
        Sample times over the extended interval.
    rtol : float, optional
        CVODES' relative tolerance.

    Returns
    -------
    tuple of numpy.ndarray
        ``(t, gamma(t), Z(t), P(t))``, shapes ``(N,)``, ``(N, n)``, ``(N, n, n-1)``, ``(N, n-1, n-1)``.

    Raises
    ------
    IntegrationError
        The unforced flow cannot be continued that far past the ends (the guard ignored).
    InvalidSettingsError
        A non-positive ``margin`` or fewer than 3 ``samples``.
    """
    require_instance(riccati, HybridRiccati, "riccati", "extended_frames")
    margin = positive_float(margin, "margin", "extended_frames")
    samples = positive_int(samples, "samples", "extended_frames", minimum=3)
    orbit = riccati.transverse.orbit
    system, n, k, T = orbit.system.flow, orbit.system.n, orbit.system.n - 1, orbit.period
    w = ca.SX.sym("w", n + n * k)
    s_dir = ca.SX.sym("s_dir")  # +1 forward, -1 backward in time
    f, dZ, _, _ = hale_transport(system, w[:n], ca.reshape(w[n:], n, k), riccati.transverse.cost.R_array())
    t = np.linspace(-margin * T, (1 + margin) * T, samples)
    out = np.empty((len(t), n + n * k))
    start = np.r_[orbit.z0, riccati.transverse.frames[0].ravel(order="F")]
    for sign, sel in ((1.0, t >= 0), (-1.0, t < 0)):
        grid = np.abs(t[sel])
        integ = cvodes_integrator("extended_flight", {"x": w, "p": s_dir, "ode": s_dir * ca.vertcat(f, ca.vec(dZ))},
                                  0.0, grid[grid > 0] if sign > 0 else grid[::-1], rtol=rtol)
        vals = _integrated(integ, f"the orbit continued past the flight's ends (margin {margin:g} T)",
                           "; use a smaller margin", x0=start, p=sign).T
        if sign > 0:
            out[sel] = np.vstack([start[None, :], vals]) if grid[0] == 0 else vals
        else:
            out[sel] = vals[::-1]
    gamma = out[:, :n]
    frames = out[:, n:].reshape(-1, k, n).transpose(0, 2, 1)
    # P by the Riccati equation integrated backward at the samples of the flight, held beyond its ends
    Q, R = constant_weights(riccati.transverse.cost, k, system.m)
    P = _riccati_samples(riccati.transverse, Q, R, rtol, riccati.P[0], np.clip(t, 0.0, T))
    return t, gamma, frames, 0.5 * (P + P.transpose(0, 2, 1))
