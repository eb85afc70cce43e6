"""Hypotheses of Theorem 3 (and Theorem I.1): periodic stabilizability of ``(A, Rbar)``, detectability of ``(Q, A)``.

Definition I.2 of the paper: a multiplier ``lambda`` of ``M_A(T, 0)`` is ``(A, B)``-controllable if no left
eigenvector ``xi`` (``M_A^T xi = lambda xi``) satisfies ``B(t)^T M_A(t, 0)^{-T} xi = 0`` on ``[0, T]``;
``(A, B)`` is stabilizable if every multiplier with ``|lambda| >= 1`` is controllable, and dually for
detectability. The test used here is exact in exact arithmetic: ``xi`` annihilates ``B^T M_A(t,0)^{-T}`` on
``[0, T]`` iff ``xi^H W xi = 0`` for the Gramian ``W = int_0^T M_A(T, s) B B^T M_A(T, s)^T ds`` (the paper's
``W_c(0, T)``), because ``M_A(t,0)^{-T} xi = lambda^{-1} M_A(T,t)^T xi`` for such an eigenvector. As in the
paper, ``B = Rbar`` (same range as ``ga R^{-1/2}``) and ``C^T C = Q``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..errors import NotDetectableError, NotStabilizableError, UnitCircleMultiplierError
from .checks import positive_float, positive_int, require_instance
from .floquet import UNIT_CIRCLE_TOL, MultiplierSplit, multipliers, split_multipliers
from .integrate import DEFAULT_RTOL, checked, cvodes_integrator, segment_transition_matrices
from .riccati import PeriodicLQ
from .warp import segments_for_growth

__all__ = ["HypothesisReport", "check_hypotheses", "controllability_gramian", "observability_gramian"]

#: Relative size below which a Gramian direction counts as zero.
GRAMIAN_TOL = 1e-9


def controllability_gramian(lq: PeriodicLQ, t0: float, t1: float, *, rtol: float = DEFAULT_RTOL) -> np.ndarray:
    """``W_c(t0, t1) = int_{t0}^{t1} M_A(t1, s) Rbar(s) Rbar(s)^T M_A(t1, s)^T ds`` (Section 6.1).

    Solves the Lyapunov ODE ``W' = A W + W A^T + Rbar Rbar^T``, ``W(t0) = 0``.

    Parameters
    ----------
    lq : PeriodicLQ
        The data of eq. (11) [p1Riccati].
    t0, t1 : float
        The time interval.
    rtol : float, optional
        Relative tolerance of the integration.

    Returns
    -------
    numpy.ndarray
        The symmetric Gramian, shape ``(k, k)``.

    Raises
    ------
    IntegrationError
        The Lyapunov equation could not be integrated.
    """
    k = lq.k
    t = ca.MX.sym("t")  # MX: calls of the compiled A(t), Rbar(t) (an inlined SX graph is slow to build at large k)
    Wv = ca.MX.sym("W", k * k)
    W = ca.reshape(Wv, k, k)
    A, B = lq.A(t), lq.Rbar(t)
    rhs = ca.mtimes(A, W) + ca.mtimes(W, A.T) + ca.mtimes(B, B.T)
    integ = cvodes_integrator("gramian", {"x": Wv, "t": t, "ode": ca.vec(rhs)}, float(t0), float(t1), rtol=rtol,
                              atol=1e-16)
    out = checked(integ(x0=np.zeros(k * k))["xf"], "controllability Gramian").reshape(k, k, order="F")
    return 0.5 * (out + out.T)


def observability_gramian(lq: PeriodicLQ, t0: float, t1: float, *, rtol: float = DEFAULT_RTOL) -> np.ndarray:
    """``W_o(t0, t1) = int_{t0}^{t1} M_A(s, t0)^T Q(s) M_A(s, t0) ds`` by the backward Lyapunov ODE.

    Parameters
    ----------
    lq : PeriodicLQ
        The data of eq. (11) [p1Riccati].
    t0, t1 : float
        The time interval.
    rtol : float, optional
        Relative tolerance of the integration.

    Returns
    -------
    numpy.ndarray
        The symmetric Gramian, shape ``(k, k)``.

    Raises
    ------
    IntegrationError
        The Lyapunov equation could not be integrated.
    """
    k = lq.k
    sig = ca.MX.sym("sigma")
    Nv = ca.MX.sym("N", k * k)
    Nm = ca.reshape(Nv, k, k)
    t = t1 - sig
    A = lq.A(t)
    rhs = ca.mtimes(A.T, Nm) + ca.mtimes(Nm, A) + lq.Q(t)
    integ = cvodes_integrator("obs_gramian", {"x": Nv, "t": sig, "ode": ca.vec(rhs)}, 0.0, float(t1 - t0), rtol=rtol,
                              atol=1e-16)
    out = checked(integ(x0=np.zeros(k * k))["xf"], "observability Gramian").reshape(k, k, order="F")
    return 0.5 * (out + out.T)


def _eigen_groups(M: np.ndarray, tol: float = 1e-6) -> list[tuple[complex, np.ndarray]]:
    """Distinct eigenvalues of ``M`` (clustered within ``tol``) with a basis of each right eigenspace."""
    lam = np.linalg.eigvals(M)
    groups: list[complex] = []
    for v in lam:
        if not any(abs(v - g) < tol * max(1.0, abs(g)) for g in groups):
            groups.append(complex(v))
    scale = max(1.0, np.linalg.norm(M, 2))
    out = []
    for g in groups:
        _, s, vh = np.linalg.svd(M - g * np.eye(M.shape[0]))
        keep = s < 1e-7 * scale
        keep[-1] = True  # an eigenvalue has at least one eigenvector (the best singular vector if defective)
        out.append((g, vh[keep].conj().T))
    return out


def _weakly_reached(eigvals_basis, gram: np.ndarray, threshold: float) -> list[tuple[complex, float]]:
    """Eigenvalues (with ``|lambda| >= 1 - UNIT_CIRCLE_TOL``) whose eigenspace meets the Gramian's kernel."""
    scale = max(float(np.max(np.linalg.eigvalsh(gram))), np.finfo(float).tiny)
    bad = []
    for lam, V in eigvals_basis:
        if abs(lam) < 1.0 - UNIT_CIRCLE_TOL:
            continue
        G = V.conj().T @ gram @ V
        measure = float(np.min(np.linalg.eigvalsh(0.5 * (G + G.conj().T)))) / scale
        if measure < threshold:
            bad.append((lam, measure))
    return bad


@dataclass(frozen=True)
class HypothesisReport:
    """Which hypothesis of Theorem 3 / Theorem I.1 / Proposition I.1 holds, with the numbers behind it.

    Attributes
    ----------
    open_loop_multipliers : numpy.ndarray
        Eigenvalues of ``M_A(T, 0)``.
    stabilizable, detectable : bool
        Definition I.2 (iii) and (iv).
    uncontrollable, unobservable : tuple
        ``(multiplier, relative Gramian measure)`` of the failing multipliers (``|lambda| >= 1``).
    hamiltonian_unit_circle : tuple
        Multipliers of ``M_Ham(T, 0)`` on the unit circle (Proposition I.1 needs none).
    controllability_gramian, observability_gramian : numpy.ndarray or None
        ``W_c(0, T)`` and ``W_o(0, T)``; None when every multiplier of ``M_A`` lies inside the unit circle (the
        hypotheses then hold with no Gramian to test: stability implies stabilizability and detectability).
    """

    open_loop_multipliers: np.ndarray
    stabilizable: bool
    detectable: bool
    uncontrollable: tuple = ()
    unobservable: tuple = ()
    hamiltonian_unit_circle: tuple = ()
    controllability_gramian: np.ndarray = field(default=None, repr=False)
    observability_gramian: np.ndarray = field(default=None, repr=False)

    @property
    def ok(self) -> bool:
        """All hypotheses of Theorem 3 hold and ``M_Ham`` is hyperbolic."""
        return self.stabilizable and self.detectable and not self.hamiltonian_unit_circle

    def messages(self) -> list[str]:
        """One line per hypothesis: what holds, what fails and why.

        Returns
        -------
        list of str
            Stabilizability, detectability and the unit-circle condition, in this order.
        """
        fmt = lambda v: f"{complex(v).real:.6g}{complex(v).imag:+.6g}j" if abs(complex(v).imag) > 1e-12 else f"{complex(v).real:.6g}"  # noqa: E731
        out = []
        if self.stabilizable:
            out.append("(A, Rbar) stabilizable: every multiplier of M_A with |lambda| >= 1 is controllable")
        else:
            out.append("(A, Rbar) NOT stabilizable: uncontrollable multipliers "
                       + ", ".join(f"{fmt(l)} (Gramian measure {m:.2g})" for l, m in self.uncontrollable))
        if self.detectable:
            out.append("(Q, A) detectable: every multiplier of M_A with |lambda| >= 1 is observable")
        else:
            out.append("(Q, A) NOT detectable: unobservable multipliers "
                       + ", ".join(f"{fmt(l)} (Gramian measure {m:.2g})" for l, m in self.unobservable))
        if self.hamiltonian_unit_circle:
            out.append("M_Ham has multipliers on the unit circle: " + ", ".join(fmt(v) for v in self.hamiltonian_unit_circle))
        else:
            out.append("M_Ham has no multiplier on the unit circle")
        return out

    def raise_for_failure(self) -> None:
        """Raise the typed error of the first failing hypothesis."""
        if not self.stabilizable:
            raise NotStabilizableError("; ".join(self.messages()[:1]), [l for l, _ in self.uncontrollable])
        if not self.detectable:
            raise NotDetectableError(self.messages()[1], [l for l, _ in self.unobservable])
        if self.hamiltonian_unit_circle:
            raise UnitCircleMultiplierError(self.messages()[2], np.array(self.hamiltonian_unit_circle))

    def as_dict(self) -> dict:
        """JSON-friendly summary.

        Returns
        -------
        dict
            The verdicts, the multipliers as ``[real, imag]`` pairs, the eigenvalues of the controllability Gramian
            (None where it was not needed) and :meth:`messages`.
        """
        c = lambda v: [float(np.real(v)), float(np.imag(v))]  # noqa: E731
        return {
            "stabilizable": bool(self.stabilizable),
            "detectable": bool(self.detectable),
            "ok": bool(self.ok),
            "open_loop_multipliers": [c(v) for v in self.open_loop_multipliers],
            "uncontrollable_multipliers": [c(l) for l, _ in self.uncontrollable],
            "unobservable_multipliers": [c(l) for l, _ in self.unobservable],
            "hamiltonian_unit_circle_multipliers": [c(v) for v in self.hamiltonian_unit_circle],
            "controllability_gramian_eigenvalues": (None if self.controllability_gramian is None else
                                                    np.linalg.eigvalsh(self.controllability_gramian).tolist()),
            "messages": self.messages(),
        }


def check_hypotheses(lq: PeriodicLQ, *, segments: int = 32, rtol: float = DEFAULT_RTOL,
                     threshold: float = GRAMIAN_TOL, hamiltonian: MultiplierSplit | None = None) -> HypothesisReport:
    """Check the hypotheses of Theorem 3 (stabilizable ``(A, Rbar)``, detectable ``(Q, A)``) and Proposition I.1.

    Parameters
    ----------
    lq : PeriodicLQ
        The data of eq. (11) [p1Riccati].
    segments : int, optional
        Number of shooting segments of the transition matrices over one period (raised where ``Ham(t)`` is fast:
        :func:`~orbitlib.core.warp.segments_for_growth`).
    rtol : float, optional
        Relative tolerance of the integrations.
    threshold : float, optional
        Relative Gramian measure below which a multiplier with ``|lambda| >= 1`` counts as uncontrollable
        (unobservable).
    hamiltonian : MultiplierSplit, optional
        The multipliers of ``M_Ham`` when already computed (:attr:`orbitlib.core.monodromy.MonodromyResult.multipliers`);
        None: computed here.

    Returns
    -------
    HypothesisReport
        The verdicts with the multipliers and Gramians behind them.

    Raises
    ------
    IntegrationError
        A variational or Lyapunov equation could not be integrated.
    InvalidCostError
        The weights' scale makes the Hamiltonian too stiff to integrate over a period.
    InvalidSystemError
        ``Ham(t)`` is not finite at some phase (named).
    InvalidSettingsError
        ``lq`` is not a :class:`~orbitlib.core.riccati.PeriodicLQ`, or ``segments``, ``rtol`` are not positive.
    """
    require_instance(lq, PeriodicLQ, "lq", "check_hypotheses")
    segments = positive_int(segments, "segments", "check_hypotheses")
    rtol = positive_float(rtol, "rtol", "check_hypotheses")
    T = lq.period
    segments = segments_for_growth(lq.Ham_fn, T, segments, profile=lq.growth_profile)  # fast parts: short segments
    lq.check_integrable(segments, "check_hypotheses")  # weights too far apart are named before any integration
    tm_A = segment_transition_matrices(lq.A, T, segments, rtol=rtol)
    MA = tm_A.monodromy()
    open_loop = multipliers(tm_A).values
    if np.any(np.abs(open_loop) >= 1.0 - UNIT_CIRCLE_TOL):  # only these multipliers need a Gramian test
        Wc = controllability_gramian(lq, 0.0, T, rtol=rtol)
        Wo = observability_gramian(lq, 0.0, T, rtol=rtol)
        uncontrollable = tuple(_weakly_reached(_eigen_groups(MA.T), Wc, threshold))  # left eigenvectors of M_A
        unobservable = tuple(_weakly_reached(_eigen_groups(MA), Wo, threshold))
    else:  # every multiplier inside the unit circle: stabilizable and detectable with no Gramian to compute
        Wc = Wo = None
        uncontrollable = unobservable = ()
    split = hamiltonian if hamiltonian is not None else split_multipliers(
        segment_transition_matrices(lq.Ham_fn, T, segments, rtol=rtol))
    return HypothesisReport(
        open_loop_multipliers=open_loop, stabilizable=not uncontrollable, detectable=not unobservable,
        uncontrollable=uncontrollable, unobservable=unobservable,
        hamiltonian_unit_circle=tuple(complex(v) for v in split.on_unit_circle),
        controllability_gramian=Wc, observability_gramian=Wo)
