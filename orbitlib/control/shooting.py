"""The optimal cost-to-go by shooting on the Hamiltonian system (the stable-manifold idea, Sakamoto & van der Schaft).

For an initial state ``x(0)``, find ``p(0)`` such that the trajectory of ``X_H`` (eq. (7) [hamiltoniansys]) ends on the
linear stable fibre of Gamma_0 after a horizon ``T``: ``p(T) = dV_lin/dx (x(T))`` with
``V_lin = 1/2 xa^T P(x0) xa`` from the stabilizing PRE solution. These are exactly Pontryagin's conditions of
the finite-horizon problem with terminal cost ``V_lin``; for long horizons the trajectory approximates the one on
the lamination ``L`` (Proposition 3) and its cost the optimal infinite-horizon cost, so this is a second,
independent route to the numbers that direct collocation computes.

The boundary value problem is solved by multiple shooting (the Hamiltonian flow is unstable forward in time)
with a damped Newton iteration; the initial guess for ``p`` comes from integrating the adjoint equation
backward along a given state/input trajectory (e.g. a collocation solution or the linear closed loop).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import partial

import casadi as ca
import numpy as np
import scipy.sparse as sparse

from ..errors import IntegrationError, InvalidSettingsError, ShootingError
from ..core.hamiltonian import HamiltonianSystem
from ..core.integrate import cvodes_integrator
from ..core.newton import damped_newton
from ..tools.interrupt import interruptible

__all__ = ["ShootingSolution", "cost_to_go_by_shooting", "adjoint_guess"]


@dataclass(frozen=True)
class ShootingSolution:
    """A solution of the Hamiltonian boundary value problem and its cost.

    Attributes
    ----------
    t : numpy.ndarray
        Output times, shape ``(N,)``.
    x, p : numpy.ndarray
        State and costate, shape ``(N, n)``.
    u : numpy.ndarray
        The input ``ubar(x, p)``, shape ``(N, m)``.
    cost : float
        Running cost plus terminal cost.
    terminal_cost : float
        ``1/2 xa^T P(x0) xa`` at the horizon.
    residual : float
        Max residual of the shooting equations.
    iterations : int
        Newton steps.
    horizon : float
        Length of the time interval.
    hamiltonian_drift : float
        ``max |H(q(t)) - H(q(0))|`` along the solution.
    """

    t: np.ndarray = field(repr=False)
    x: np.ndarray = field(repr=False)
    p: np.ndarray = field(repr=False)
    u: np.ndarray = field(repr=False)
    cost: float
    terminal_cost: float
    residual: float
    iterations: int
    horizon: float
    hamiltonian_drift: float


def _terminal_expr(riccati, x):
    xa = x[1:]
    P = riccati.interpolant.casadi(x[0])
    return 0.5 * ca.mtimes([xa.T, P, xa])


def adjoint_guess(ham: HamiltonianSystem, riccati, t, x, u) -> np.ndarray:
    """Costate along a given trajectory by the adjoint equation ``p' = -dH_d/dx`` backward from ``p(T) = dV_lin/dx``.

    ``x`` and ``u`` are interpolated linearly between the given times; CVODES integrates the (linear in ``p``)
    adjoint equation backward at ``rtol = 1e-8``. Along a solution of Pontryagin's conditions this returns its
    costate up to the interpolation error.

    Parameters
    ----------
    ham : HamiltonianSystem
        The Hamiltonian system (transverse coordinates).
    riccati : PeriodicRiccatiSolution
        Stabilizing PRE solution (``V_lin = 1/2 xa^T P(x0) xa``).
    t : array_like
        Increasing times, shape ``(N,)``.
    x : array_like
        Transverse states at ``t``, shape ``(N, n)``.
    u : array_like
        Inputs at ``t``, shape ``(N, m)``.

    Returns
    -------
    numpy.ndarray
        The costate at ``t``, shape ``(N, n)``.

    Raises
    ------
    InvalidSettingsError
        Fewer than two times, times that do not increase strictly, or ``x``, ``u`` of other shapes.
    ShootingError
        The adjoint equation could not be integrated.
    """
    problem = ham.problem
    n, m = problem.n, problem.m
    t = np.asarray(t, dtype=float).reshape(-1)
    x, u = np.atleast_2d(np.asarray(x, dtype=float)), np.atleast_2d(np.asarray(u, dtype=float))
    if t.size < 2 or np.any(np.diff(t) <= 0):
        raise InvalidSettingsError("adjoint_guess needs at least two strictly increasing times t")
    if x.shape != (t.size, n) or u.shape != (t.size, m):
        raise InvalidSettingsError(f"adjoint_guess: x and u must have shapes ({t.size}, {n}) and ({t.size}, {m}) for "
                                   f"{t.size} times, got {x.shape} and {u.shape}")
    xs, ps, us = ca.SX.sym("x", n), ca.SX.sym("p", n), ca.SX.sym("u", m)
    sys = problem.system
    Hd = ca.dot(ps, sys.drift_fn(xs) + ca.mtimes(sys.input_fn(xs), us)) \
        + 0.5 * ca.mtimes([xs[1:].T, problem.Q_expr(xs[0]), xs[1:]]) + ca.mtimes([us.T, ca.DM(problem.R), us])
    dH = ca.Function("dHdx", [xs, ps, us], [ca.gradient(Hd, xs)])
    grad_V = ca.Function("dV", [xs], [ca.gradient(_terminal_expr(riccati, xs), xs)])
    pT = np.array(grad_V(x[-1]), dtype=float).reshape(-1)
    # backward in time s = t[-1] - tau: dp/dtau = dH/dx along the trajectory, interpolated linearly (CVODES)
    tau = t[-1] - t[::-1]
    x_of = ca.interpolant("x_of_tau", "linear", [tau], x[::-1].ravel())
    u_of = ca.interpolant("u_of_tau", "linear", [tau], u[::-1].ravel())
    tm, pm = ca.MX.sym("tau"), ca.MX.sym("p", n)
    integ = cvodes_integrator("adjoint", {"t": tm, "x": pm, "ode": dH(x_of(tm), pm, u_of(tm))}, 0.0, tau[1:],
                              rtol=1e-8, atol=1e-10)
    try:
        with interruptible():
            back = np.array(integ(x0=pT)["xf"], dtype=float)
    except RuntimeError as exc:
        raise ShootingError(f"adjoint integration for the initial guess failed: {' '.join(str(exc).split())}") from exc
    p = np.column_stack([pT, back]).T  # at tau, i.e. at t reversed
    if not np.all(np.isfinite(p)):
        raise ShootingError("adjoint integration for the initial guess gave non-finite values")
    return p[::-1]


def cost_to_go_by_shooting(ham: HamiltonianSystem, riccati, x_init, *, horizon: float = 10.0, segments: int = 20,
                           guess=None, tol: float = 1e-10, max_iter: int = 40, rtol: float = 1e-11,
                           samples_per_segment: int = 20) -> ShootingSolution:
    """Optimal cost from ``x_init`` by multiple shooting on ``X_H`` with the terminal condition on the linear stable fibre.

    Parameters
    ----------
    ham : HamiltonianSystem
        The Hamiltonian system (transverse coordinates).
    riccati : PeriodicRiccatiSolution
        Stabilizing PRE solution (terminal cost ``1/2 xa^T P(x0) xa`` and its gradient as ``p(T)``).
    x_init : array_like
        Initial transverse state, shape ``(n,)``.
    horizon : float, optional
        Length of the time interval.
    segments : int, optional
        Number of shooting segments.
    guess : tuple or None, optional
        ``(t, x, u)``: a state and input trajectory in transverse coordinates (e.g. from direct collocation) from
        which the costate guess is computed by :func:`adjoint_guess`; without it, the linear guess
        ``p = dV_lin/dx`` along ``x = x_init``.
    tol : float, optional
        Newton tolerance (relative to the size of the unknowns).
    max_iter : int, optional
        Bound on the Newton steps.
    rtol : float, optional
        CVODES relative tolerance.
    samples_per_segment : int, optional
        Output times per segment of the dense trajectory.

    Returns
    -------
    ShootingSolution
        The trajectory, its cost and the shooting residual.

    Raises
    ------
    ShootingError
        Newton did not converge (the message gives the residual).
    """
    n = ham.problem.n
    K = int(segments)
    h = horizon / K
    x_init = np.asarray(x_init, dtype=float).reshape(-1)
    q, Jv, ode = _cost_augmented_ode(ham)
    seg = _segment_flow(q, Jv, ode, n, h, rtol, K)
    term_fn = _terminal_functions(riccati, n)
    w = _initial_unknowns(ham, riccati, x_init, guess, term_fn, n, K, h)
    residual = partial(_shooting_residual, seg=seg, term_fn=term_fn, x_init=x_init, n=n, K=K)
    try:
        sol = damped_newton(residual, w, tol=tol, max_iter=max_iter,
                            converged=lambda v, r: np.max(np.abs(r)) <= tol * max(1.0, np.max(np.abs(v))))
    except (RuntimeError, IntegrationError) as exc:
        raise ShootingError(f"Hamiltonian shooting failed while integrating (the guess is too far): {exc}") from exc
    w, r, it = sol.x, sol.residual, sol.iterations
    res = float(np.max(np.abs(r)))
    if not np.isfinite(res) or res > 1e3 * tol * max(1.0, np.max(np.abs(w))):
        raise ShootingError(f"Hamiltonian shooting did not converge: residual {res:.3g} after {it} Newton steps; "
                            "give a better guess (e.g. a collocation solution) or a shorter horizon")
    Qn = _unpack_nodes(w, x_init, n, K)
    ts, qs, cost = _dense_trajectory(q, Jv, ode, Qn, h, rtol, samples_per_segment)
    term = float(term_fn(Qn[K, :n])[0])
    uu = np.array(ham.ubar_fn.map(len(qs))(qs.T), dtype=float).T
    H = np.array(ham.H_fn.map(len(qs))(qs.T), dtype=float).reshape(-1)
    return ShootingSolution(np.array(ts), qs[:, :n], qs[:, n:], uu, cost + term, term, res, it, float(horizon),
                            float(np.max(np.abs(H - H[0]))))


def _cost_augmented_ode(ham: HamiltonianSystem):
    """``q = (x, p)``, the cost state ``J`` and ``(X_H(q), L(x, ubar(x, p)))``: eq. (7) with the running cost."""
    problem = ham.problem
    n = problem.n
    q = ca.SX.sym("q", 2 * n)
    Jv = ca.SX.sym("J")
    L = 0.5 * ca.mtimes([q[1:n].T, problem.Q_expr(q[0]), q[1:n]])
    ub = ham.ubar_fn(q)
    L = L + ca.mtimes([ub.T, ca.DM(problem.R), ub])
    ode = ca.vertcat(ham.vector_field_fn(q), L)
    return q, Jv, ode


def _segment_flow(q, Jv, ode, n: int, h: float, rtol: float, K: int) -> ca.Function:
    """``(q_0..q_{K-1}) -> (q_k(h), dq_k(h)/dq_k)`` side by side: the ``K`` shooting segments as one mapped call.

    The Jacobian comes from the variational equation ``Phi' = DX_H(q) Phi``, ``Phi(0) = I``, integrated with the flow
    as one ODE, so CVODES' error control covers it. On 80 of Table 2's certificate segments this is 2.6-2.8 times
    faster than ``ca.jacobian`` of the flow (CasADi's sensitivities, which integrate the flow a second time;
    ``benchmarks/run.py``), and the ends are 2.5-10 times closer to an ``rtol = 1e-13`` reference.
    CVODES' Adams method: the Hamiltonian flow is not stiff, and BDF takes three times as long.
    """
    d = 2 * n
    Phi = ca.SX.sym("Phi", d, d)
    variational = ca.vertcat(ode, ca.vec(ca.mtimes(ca.jacobian(ode[:d], q), Phi)))
    integ = cvodes_integrator("hamiltonian_segment", {"x": ca.vertcat(q, Jv, ca.vec(Phi)), "ode": variational}, 0.0,
                              h, rtol=rtol, method="adams")
    qm = ca.MX.sym("q", d)
    out = integ(x0=ca.vertcat(qm, 0, ca.vec(ca.DM.eye(d))))["xf"]
    one = ca.Function("seg", [qm], [out[:d], ca.reshape(out[d + 1:], d, d)])
    return one.map(K)


def _terminal_functions(riccati, n: int) -> ca.Function:
    """``x -> (V_lin, dV_lin/dx, d2V_lin/dx2)`` of the terminal cost ``V_lin = 1/2 xa^T P(x0) xa``."""
    xs = ca.SX.sym("x", n)
    return ca.Function("term", [xs], [_terminal_expr(riccati, xs), ca.gradient(_terminal_expr(riccati, xs), xs),
                                      ca.hessian(_terminal_expr(riccati, xs), xs)[0]])


def _initial_unknowns(ham: HamiltonianSystem, riccati, x_init: np.ndarray, guess, term_fn: ca.Function, n: int,
                      K: int, h: float) -> np.ndarray:
    """The initial unknowns ``(p_0, q_1..q_K)`` at the nodes: from the adjoint guess along ``guess``, or linear."""
    nodes = np.arange(K + 1) * h
    if guess is not None:
        gt, gx, gu = guess
        gp = adjoint_guess(ham, riccati, gt, gx, gu)
        Q0 = np.hstack([np.stack([np.interp(nodes, gt, gx[:, i]) for i in range(n)], axis=1),
                        np.stack([np.interp(nodes, gt, gp[:, i]) for i in range(n)], axis=1)])
    else:
        xg = np.tile(x_init, (K + 1, 1))
        Q0 = np.hstack([xg, np.stack([np.array(term_fn(v)[1], dtype=float).reshape(-1) for v in xg])])
    Q0[0, :n] = x_init
    # unknowns: p_0, q_1..q_K
    return np.r_[Q0[0, n:], Q0[1:].reshape(-1)]


def _unpack_nodes(w: np.ndarray, x_init: np.ndarray, n: int, K: int) -> np.ndarray:
    """The node states ``q_0..q_K`` (``(K + 1, 2n)``) from the unknowns ``(p_0, q_1..q_K)`` and ``x(0)``."""
    Qn = np.empty((K + 1, 2 * n))
    Qn[0, :n] = x_init
    Qn[0, n:] = w[:n]
    Qn[1:] = w[n:].reshape(K, 2 * n)
    return Qn


def _shooting_residual(w: np.ndarray, *, seg: ca.Function, term_fn: ca.Function, x_init: np.ndarray,
                       n: int, K: int) -> tuple[np.ndarray, sparse.csc_matrix]:
    """Residual and (sparse, block-bidiagonal) Jacobian of the shooting equations: continuity at the nodes,
    ``p(T) = dV_lin/dx (x(T))``."""
    Qn = _unpack_nodes(w, x_init, n, K)
    d = 2 * n
    m = d * K + n
    ends, jac = (np.array(v, dtype=float) for v in seg(Qn[:K].T))  # (d, K) and (d, d K): all segments in one call
    dq = jac.reshape(d, K, d).transpose(1, 0, 2)
    r = np.empty(m)
    r[:d * K] = (ends.T - Qn[1:]).reshape(-1)
    _, gV, HV = term_fn(Qn[K, :n])
    r[-n:] = Qn[K, n:] - np.array(gV, dtype=float).reshape(-1)
    # unknowns (p_0, q_1..q_K): segment k's end depends on q_k (on p_0 alone for k = 0) and is compared with q_{k+1}
    i, j = np.arange(d)[:, None], np.arange(d)[None, :]
    k = np.arange(1, K)[:, None, None]
    cK = n + d * (K - 1)
    rows = [np.broadcast_to(i, (d, n)), d * k + i, np.arange(d * K), m - n + np.arange(n)[:, None],
            m - n + np.arange(n)]
    cols = [np.broadcast_to(j[:, :n], (d, n)), n + d * (k - 1) + j, n + np.arange(d * K), cK + j[:, :n],
            cK + n + np.arange(n)]
    vals = [dq[0][:, n:], dq[1:], -np.ones(d * K), -np.array(HV, dtype=float), np.ones(n)]
    Jac = sparse.csc_matrix((np.concatenate([np.ravel(v) for v in vals]),
                             (np.concatenate([np.ravel(np.broadcast_to(a, np.shape(v))) for a, v in zip(rows, vals)]),
                              np.concatenate([np.ravel(np.broadcast_to(b, np.shape(v))) for b, v in zip(cols, vals)]))),
                            shape=(m, w.size))
    return r, Jac


def _dense_trajectory(q, Jv, ode, Qn: np.ndarray, h: float, rtol: float, samples_per_segment: int):
    """Times, states ``q`` and running cost of the solution, integrated from each node over its segment (all
    segments in one mapped call, as the shooting's)."""
    K, n = Qn.shape[0] - 1, Qn.shape[1] // 2
    grid = np.linspace(0, h, samples_per_segment + 1)[1:]
    dense = cvodes_integrator("dense", {"x": ca.vertcat(q, Jv), "ode": ode}, 0.0, grid, rtol=rtol, method="adams")
    out = np.array(dense.map(K)(x0=np.column_stack([Qn[:K], np.zeros(K)]).T)["xf"], dtype=float)  # segment by segment
    ts = np.r_[0.0, (np.arange(K)[:, None] * h + grid[None, :]).reshape(-1)]
    qs = np.vstack([Qn[0], out[:2 * n].T])
    cost = float(np.sum(out[2 * n, samples_per_segment - 1::samples_per_segment]))
    return list(ts), qs, cost
