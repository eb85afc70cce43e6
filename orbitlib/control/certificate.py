"""The infinite-horizon optimal cost from a finite-horizon optimum, with a certified bound of the truncation error.

A direct-collocation optimum over a horizon ``T`` with the terminal cost ``V_lin = 1/2 xa^T P xa`` (``P`` the
stabilizing solution of eq. (11) [p1Riccati]) underestimates the infinite-horizon optimum of Problem 1 where
``|xa(T)|`` is not small. :func:`certified_optimum` doubles the horizon, solving each problem by multiple shooting on
the Hamiltonian system (eq. (7) [hamiltoniansys]; :func:`orbitlib.control.shooting.cost_to_go_by_shooting`), and
bounds the truncation error from above by a feasible control (the optimum continued by the linear closed loop) and
from below by the change from ``T/2`` to ``T``. The paper's Table 2 is certified this way
(:mod:`orbitlib.paper.tables`); any plant with a PRE solution can be.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.hamiltonian import hamiltonian_system
from ..core.riccati import PeriodicRiccatiSolution
from .collocation import OCPSettings, collocation_solvers
from .plant import Plant
from .shooting import cost_to_go_by_shooting
from .simulate import converged_linear_cost, simulate_linear_feedback

__all__ = ["HorizonCertificate", "CertifiedOptimum", "certified_optimum"]


@dataclass(frozen=True)
class HorizonCertificate:
    """How an optimum of a finite-horizon problem with the terminal cost is certified as the infinite-horizon value.

    The horizon runs through ``horizons``. At each ``T`` the problem with the terminal cost ``1/2 xa^T P xa`` is
    solved by multiple shooting on the Hamiltonian system (``segments_per_second`` segments per second, CVODES at
    ``rtol``: no discretisation error to speak of), started from the previous solution continued by the linear
    closed loop; at the first horizon that guess is first polished by Hermite-Simpson collocation with
    ``collocation_per_second`` knots per second (a guess for Newton only: with 10 instead of 25, Table 2's
    certified values move by 6e-11 relative, within the shooting's tolerance, and the certificate takes 0.75 of the
    time). It stops at the first ``T`` whose certified bound
    (:func:`certified_optimum`) is below ``rel_tol``.
    """

    horizons: tuple = (40.0, 80.0, 160.0)
    collocation_per_second: int = 10
    segments_per_second: float = 1.0
    rel_tol: float = 1e-6
    rtol: float = 1e-11


@dataclass(frozen=True)
class CertifiedOptimum:
    """An infinite-horizon optimal cost with its certificate (:func:`certified_optimum`).

    Attributes
    ----------
    value : float
        ``J_T`` at the certified horizon (shooting; no discretisation beyond CVODES' tolerance).
    horizon : float
        The horizon ``T`` it took.
    bound : float
        Certified bound of the relative truncation error ``|J_inf - J_T| / J_T``.
    upper : float
        ``U_T``, the cost of a feasible control on ``[0, inf)``.
    history : tuple
        ``(T, J_T, U_T, |xa(T)|)`` for every horizon, the first being the collocation solution's.
    collocation_10s : float
        The collocation optimum with the terminal cost that the certificate starts from (over 10 s in Table 2).
    """

    value: float
    horizon: float
    bound: float
    upper: float
    history: tuple
    collocation_10s: float


def _linear_tail(plant, ric, x_end) -> float:
    """``V_cl(x_end)``: the converged cost of the linear closed loop (201 output times per horizon: the cost is
    CVODES' quadrature, not a sum over them; with 2001 the same to 5e-11 relative, in twice the time)."""
    return converged_linear_cost(plant, ric, plant.state_from_x(x_end), horizon=20.0, rel_tol=1e-12,
                                 samples=201).cost


def _continued(plant, ric, t, x, u, T_new):
    """A trajectory on ``[0, t[-1]]`` continued by the linear closed loop up to ``T_new`` (a warm start)."""
    tail = simulate_linear_feedback(plant, ric, plant.state_from_x(x[-1]), T_new - t[-1],
                                    samples=int(20 * (T_new - t[-1])) + 1)
    return np.r_[t, t[-1] + tail.t[1:]], np.vstack([x, tail.x[1:]]), np.vstack([u, tail.u[1:]])


def certified_optimum(plant: Plant, riccati: PeriodicRiccatiSolution, solution,
                      certificate: HorizonCertificate = HorizonCertificate()) -> CertifiedOptimum:
    """Continue a finite-horizon optimum (collocation with the terminal cost) to the infinite-horizon value, certified.

    For a horizon ``T`` with the terminal cost ``V_lin = 1/2 xa^T P xa`` (``P`` the stabilizing solution of eq.
    (11) [p1Riccati]), ``J_T`` is the optimum and ``U_T = J_T - V_lin(x(T)) + V_cl(x(T))``, ``V_cl`` the converged cost of
    the linear closed loop from ``x(T)``: the cost of a feasible control on ``[0, inf)``, so ``J_inf <= U_T``. From
    below, the horizon doubling: the truncation error decays geometrically with ``T`` (``|xa(T)|`` does), so
    ``J_T - J_inf <= |J_T - J_{T/2}|``. The certified bound of ``|J_inf - J_T| / J_T`` is therefore
    ``max(|U_T - J_T|, |J_T - J_{T/2}|) / J_T``. Each ``J_T`` is computed by
    :func:`~orbitlib.control.shooting.cost_to_go_by_shooting` (``p(T)`` on the linear stable fibre, the
    stable-manifold route; CVODES at ``rtol``), started from a coarse Hermite-Simpson solution of the same problem.

    Parameters
    ----------
    plant : Plant
        The plant and its cost (:class:`~orbitlib.control.plant.Plant`).
    riccati : PeriodicRiccatiSolution
        The stabilizing PRE solution of the plant's linearization (the terminal cost ``V_lin``).
    solution : OCPSolution
        A collocation optimum with the terminal cost (:class:`~orbitlib.control.collocation.OCPSolution`), e.g.
        over 10 s.
    certificate : HorizonCertificate, optional
        The horizons and tolerances.

    Returns
    -------
    CertifiedOptimum
        ``J_T`` at the first horizon whose bound is below ``rel_tol`` (or the last one), with its bound and history.

    Raises
    ------
    ShootingError
        If a shooting fails.
    IntegrationError
        If a linear tail does.
    IpoptError
        If a collocation guess does.
    """
    cert, ric = certificate, riccati
    ham = hamiltonian_system(plant.problem)
    t, x, u = solution.t, solution.x, solution.u
    J_prev = None
    history = [(float(solution.horizon), float(solution.cost),
                float(solution.cost - solution.terminal_cost + _linear_tail(plant, ric, x[-1])),
                float(np.linalg.norm(x[-1, 1:])))]
    bound = np.inf
    for T in cert.horizons:
        guess = _continued(plant, ric, t, x, u, T)
        if J_prev is None:  # from the 10-s solution: a collocation solve on the longer horizon first
            ocp, _ = collocation_solvers(plant, ric, OCPSettings(
                knots=int(round(cert.collocation_per_second * T)) + 1, horizon=T, screen_scheme=None, max_iter=500))
            hs = ocp.solve(solution.s[0], (guess[0], np.array([plant.state_from_x(v) for v in guess[1]]), guess[2]),
                           label=f"continued to {T:g} s")
            guess = (hs.t, hs.x, hs.u)
        sh = cost_to_go_by_shooting(ham, ric, x[0], horizon=T, segments=int(round(cert.segments_per_second * T)),
                                    guess=guess, rtol=cert.rtol)
        U = sh.cost - sh.terminal_cost + _linear_tail(plant, ric, sh.x[-1])
        history.append((float(T), float(sh.cost), float(U), float(np.linalg.norm(sh.x[-1, 1:]))))
        if J_prev is not None:
            bound = max(abs(U - sh.cost), abs(sh.cost - J_prev)) / sh.cost
        J_prev, t, x, u = sh.cost, sh.t, sh.x, sh.u
        if bound <= cert.rel_tol:
            break
    return CertifiedOptimum(float(J_prev), float(history[-1][0]), float(bound), float(history[-1][2]),
                            tuple(history), float(solution.cost))
