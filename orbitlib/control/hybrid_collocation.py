"""The optimal cost of a hybrid system (a walker) from a state: multi-phase direct collocation with free impact times,
with an error bound from a feasible control, from doubling the number of steps and from refining the mesh.

Problem 1 of the paper (eq. (4) [optimal_control_problem]) on a hybrid orbit, with the cost in the coordinates of
eq. (5) [cost_new_coordinates]: minimize

    J = sum over steps of  int 1/2 xa^T Q xa + u^T R u dt   [+ V_lin(z_K-)]

over the inputs and the impact times, subject to ``z' = f(z) + g(z) u`` during each step, ``guard(z_k-) = 0`` at
its end, ``z_{k+1}(0) = reset(z_k-)`` and ``z_1(0) = z_start``. ``xa`` is measured in the same phase-indexed
transverse coordinates as the linear closed loop's cost (:mod:`orbitlib.control.hybrid_loop`): at every collocation
point the phase ``s`` is a variable with the orthogonality condition ``gamma'(s)^T (z - gamma(s)) = 0`` and the
tube condition (the phase stays the closest point of the orbit), and ``xa = Z(s)^T (z - gamma(s))``; the guard stays
positive at the points inside each step. ``V_lin = 1/2 xa^T P(s) xa`` at the last impact (``P`` of the hybrid PRE) approximates the
cost-to-go of the rest.

:class:`HybridCollocation` transcribes it with Hermite-Simpson collocation (separated form), ``knots`` points per
step and the step's duration a variable; the NLP is solved by IPOPT from the linear closed loop's trajectory.
:func:`certified_hybrid_optimum` gives the infinite-horizon optimum with a bound of its error, as
:func:`orbitlib.control.certificate.certified_optimum` does for smooth orbits:

* from above, ``U_K``: the optimum's input replayed open loop on the plant (every impact located, each step's input
  in the time since its actual impact), then the linear closed loop until the walker is back on its gait. A control
  the plant can apply, so ``J_inf <= U_K`` (to the integrator's accuracy);
* the truncation, ``|J_K - J_K'|`` between the last two numbers of steps (the tail decays geometrically);
* the discretization, ``|J_K(fine) - J_K(coarser)|`` between the last two meshes (Hermite-Simpson is of order 4, so
  this overstates the fine mesh's error about 15 times).

The bound is their sum relative to ``J_K``. It is not a rigorous lower bound: a local optimum of the NLP would go
unseen (the solves start from the linear closed loop). Optima held by the tube condition or by a bound on a step's
duration are refused (they are a constrained problem's, not Problem 1's). Near the gait the collocation's absolute
error in ``z`` (of the size of the orbit's own discretization error) makes the relative error grow like
``1 / |xa|``, so the finest meshes are needed there.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..core.checks import finite_vector, positive_int, require_instance
from ..core.hybrid import HybridSystem
from ..core.hybrid_riccati import constant_weights
from ..errors import InvalidSettingsError, IpoptError
from ..tools.interrupt import interruptible
from .hybrid_loop import HybridClosedLoop, HybridLinearFeedback, simulate_hybrid_feedback

__all__ = ["HYBRID_REL_TOL", "HybridOCPSolution", "HybridCollocation", "HybridOptimum", "certified_hybrid_optimum"]

#: Post-impact distance to the gait at which a linear closed loop counts as converged (its tail is of the order of
#: the square of it, relative to the cost).
CONVERGED = 1e-8

#: The relative error bound aimed at by default (``J_optimal`` is verified when its bound is below it).
HYBRID_REL_TOL = 1e-5

#: The relative tolerance of the linear closed loop that gives the initial guess (only a guess: IPOPT corrects it).
GUESS_RTOL = 1e-7

#: Every collocation point keeps ``tube(z, s) <= TUBE_MARGIN`` (-1 on the orbit, 0 at the edge of the tube where the
#: phase stops being a local minimum of the distance): the phase stays on the branch of the closest point. The tube
#: is thin where the orbit turns fast in the state's Euclidean metric (its radius is 0.05 at the rimless wheel's
#: mid-stance), so the margin is loose: IPOPT otherwise finds phases at maxima of the distance.
TUBE_MARGIN = -0.1

#: Steps the linear closed loops (the initial guess and the feasible tail) may take before they count as failed.
MAX_LOOP_STEPS = 80


@dataclass(frozen=True)
class HybridOCPSolution:
    """A solved multi-phase transcription: each step's knots, the impact times and the cost.

    Attributes
    ----------
    steps, knots : int
        The number of steps (impacts) and of knots per step.
    durations : numpy.ndarray
        Each step's duration (the time from one impact to the next), shape ``(steps,)``.
    z, u, phases : tuple of numpy.ndarray
        Per step, the state ``(knots, n)``, the input ``(knots, m)`` and the phase ``(knots,)`` at the knots.
    u_mid : tuple of numpy.ndarray
        Per step, the input at the midpoints ``(knots - 1, m)`` (Hermite-Simpson's input is quadratic on each
        interval through the knots and the midpoint: :meth:`input`).
    cost : float
        ``J``, the terminal cost included.
    terminal_cost : float
        ``V_lin(z_K-)`` at the last impact.
    z_end : numpy.ndarray
        ``z_K-``, the state at the last impact (on the guard).
    status : str
        IPOPT's return status.
    iterations : int
        IPOPT's iteration count.
    solve_time : float
        Wall time of the solve (s).
    guard_min : float
        The smallest guard value at the knots inside the steps (positive: no impact was skipped by the transcription).
    w : numpy.ndarray
        The NLP's solution vector.
    """

    steps: int
    knots: int
    durations: np.ndarray
    z: tuple = field(repr=False)
    u: tuple = field(repr=False)
    phases: tuple = field(repr=False)
    cost: float = 0.0
    terminal_cost: float = 0.0
    z_end: np.ndarray = field(default=None, repr=False)
    status: str = ""
    iterations: int = 0
    solve_time: float = 0.0
    guard_min: float = 0.0
    w: np.ndarray = field(default=None, repr=False)
    u_mid: tuple = field(default=(), repr=False)

    def input(self, step: int):
        """Step ``step``'s input as a function of the time since its impact: quadratic on each interval through the
        knots and the midpoint (as Hermite-Simpson collocates it), held beyond the step's end.

        Parameters
        ----------
        step : int
            The step, from 0.

        Returns
        -------
        callable
            ``t -> u`` (shape ``(m,)``).
        """
        N, tau = self.knots - 1, float(self.durations[step])
        U, Um = self.u[step], self.u_mid[step]

        def u(t: float) -> np.ndarray:
            x = min(max(t / tau * N, 0.0), float(N))
            i = min(int(x), N - 1)
            r = x - i  # Lagrange through r = 0, 1/2, 1
            return (2 * (r - 0.5) * (r - 1)) * U[i] + (-4 * r * (r - 1)) * Um[i] + (2 * r * (r - 0.5)) * U[i + 1]

        return u


def _hermite_simpson_step(f: ca.Function, n: int, m: int, N: int) -> tuple[dict, list, ca.MX]:
    """One step's variables, Hermite-Simpson defects (separated form) and Simpson's rule for the cost, with the
    duration ``tau`` a variable; ``f(z, u, s) = (z', running cost)``."""
    X, U, S = ca.MX.sym("X", n, N + 1), ca.MX.sym("U", m, N + 1), ca.MX.sym("S", 1, N + 1)
    Xm, Um, Sm = ca.MX.sym("Xm", n, N), ca.MX.sym("Um", m, N), ca.MX.sym("Sm", 1, N)
    tau = ca.MX.sym("tau")
    h = tau / N
    FX, LX = f.map(N + 1)(X, U, S)
    Fm, Lm = f.map(N)(Xm, Um, Sm)
    g1 = Xm - 0.5 * (X[:, :-1] + X[:, 1:]) - (h / 8) * (FX[:, :-1] - FX[:, 1:])
    g2 = X[:, 1:] - X[:, :-1] - (h / 6) * (FX[:, :-1] + 4 * Fm + FX[:, 1:])
    J = (h / 6) * (ca.sum2(LX[:, :-1]) + 4 * ca.sum2(Lm) + ca.sum2(LX[:, 1:]))
    blocks = {"X": X, "U": U, "S": S, "Xm": Xm, "Um": Um, "Sm": Sm, "tau": tau}
    return blocks, [ca.vec(g1), ca.vec(g2)], J


class HybridCollocation:
    """The transcribed multi-phase NLP of ``steps`` steps from a free start (module text).

    Parameters
    ----------
    system : HybridSystem
        The plant.
    feedback : HybridLinearFeedback
        The linear feedback of the hybrid PRE: its phase-indexed coordinates define ``xa`` and its ``P`` the terminal
        cost.
    steps : int
        Impacts in the horizon.
    knots : int, optional
        Knots per step (at least 3).
    tol : float, optional
        IPOPT's tolerance.
    max_iter : int, optional
        IPOPT's iteration limit.

    Raises
    ------
    InvalidSettingsError
        Bad arguments.
    """

    def __init__(self, system: HybridSystem, feedback: HybridLinearFeedback, steps: int, *, knots: int = 40,
                 tol: float = 1e-11, max_iter: int = 300):
        require_instance(system, HybridSystem, "system", "HybridCollocation")
        require_instance(feedback, HybridLinearFeedback, "feedback", "HybridCollocation")
        self.system, self.feedback = system, feedback
        self.steps = positive_int(steps, "steps", "HybridCollocation")
        self.knots = positive_int(knots, "knots", "HybridCollocation", minimum=3)
        n, m, N = system.n, system.m, self.knots - 1
        self.period = feedback.riccati.transverse.orbit.period
        Q, R = constant_weights(feedback.riccati.transverse.cost, n - 1, m)
        z, u, s = ca.SX.sym("z", n), ca.SX.sym("u", m), ca.SX.sym("s")
        fns = feedback.functions
        xa = fns["xa"](z, s)
        drift, input_matrix = system.flow.functions
        f = ca.Function("f", [z, u, s], [drift(z) + ca.mtimes(input_matrix(z), u),
                                         0.5 * ca.mtimes([xa.T, Q, xa]) + ca.mtimes([u.T, R, u])])
        orth = ca.Function("c", [z, s], [fns["orth"](z, s)[0]])
        tube = fns["tube"]
        guard, reset = system.functions
        g, J, w_blocks, inside, ahead = [], 0, [], [], []
        z_start = ca.MX.sym("z_start", n)
        previous_end = z_start
        for k in range(self.steps):
            blocks, defects, Jk = _hermite_simpson_step(f, n, m, N)
            X, S, Xm, Sm = blocks["X"], blocks["S"], blocks["Xm"], blocks["Sm"]
            cons = defects + [X[:, 0] - previous_end, guard(X[:, -1]),
                              ca.vec(orth.map(N + 1)(X, S)), ca.vec(orth.map(N)(Xm, Sm))]
            g += cons
            inside += [ca.vec(tube.map(N + 1)(X, S)), ca.vec(tube.map(N)(Xm, Sm))]
            ahead += [ca.vec(guard.map(N - 1)(X[:, 1:-1])), ca.vec(guard.map(N)(Xm))]
            J += Jk
            w_blocks.append(blocks)
            previous_end = reset(X[:, -1])
        X_end, s_end = w_blocks[-1]["X"][:, -1], w_blocks[-1]["S"][:, -1]
        xa_end = fns["xa"](X_end, s_end)
        terminal = 0.5 * ca.mtimes([xa_end.T, fns["P"](s_end), xa_end])
        self._names = ("X", "U", "S", "Xm", "Um", "Sm", "tau")
        w = ca.vertcat(*[ca.vec(b[name]) for b in w_blocks for name in self._names])
        self._sizes = [(name, w_blocks[0][name].shape) for name in self._names]
        self._parts = ca.Function("parts", [w, z_start], [J, terminal])
        gv, inside, ahead = ca.vertcat(*g), ca.vertcat(*inside), ca.vertcat(*ahead)
        # the defects and conditions are equalities; every point stays inside the tube (tube <= TUBE_MARGIN), and
        # the guard stays positive inside each step (no impact the transcription does not see)
        ne, nt, na = gv.shape[0], inside.shape[0], ahead.shape[0]
        self._lbg = np.r_[np.zeros(ne), np.full(nt, -np.inf), np.zeros(na)]
        self._ubg = np.r_[np.zeros(ne), np.full(nt, TUBE_MARGIN), np.full(na, np.inf)]
        self._tube_rows = slice(ne, ne + nt)
        gv = ca.vertcat(gv, inside, ahead)
        opts = {"print_time": False, "error_on_fail": False, "show_eval_warnings": False,
                "ipopt": {"print_level": 0, "sb": "yes", "tol": tol, "max_iter": max_iter, "mu_strategy": "adaptive"}}
        self.solver = ca.nlpsol("hybrid_ocp", "ipopt", {"x": w, "p": z_start, "f": J + terminal, "g": gv}, opts)
        # a step lasts between 0.2 T and the end of the orbit's extension (where the coordinates end)
        self._lbx_tau, self._ubx_tau = 0.2 * self.period, float(feedback.times[-1])
        self._lbx, self._ubx = self._bounds()

    def _bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The phases stay in the extended interval and each step's duration within its bounds."""
        lo, hi = [], []
        t = self.feedback.times
        for _ in range(self.steps):
            for name, (r, c) in self._sizes:
                size = r * c
                if name in ("S", "Sm"):
                    lo.append(np.full(size, t[0]))
                    hi.append(np.full(size, t[-1]))
                elif name == "tau":
                    lo.append([self._lbx_tau])
                    hi.append([self._ubx_tau])
                else:
                    lo.append(np.full(size, -np.inf))
                    hi.append(np.full(size, np.inf))
        return np.concatenate(lo), np.concatenate(hi)

    def _unpack(self, w: np.ndarray) -> list[dict]:
        out, i = [], 0
        for _ in range(self.steps):
            step = {}
            for name, (r, c) in self._sizes:
                step[name] = w[i:i + r * c].reshape((r, c), order="F")
                i += r * c
            out.append(step)
        return out

    def guess_from_loop(self, loop: HybridClosedLoop) -> np.ndarray:
        """The NLP's variables from a simulated closed loop (:func:`~orbitlib.control.hybrid_loop.simulate_hybrid_feedback`)
        with at least ``steps`` flights: each flight resampled at the knots and midpoints, its phases and inputs from
        the feedback.

        Parameters
        ----------
        loop : HybridClosedLoop
            The closed loop (its ``flights``).

        Returns
        -------
        numpy.ndarray
            The NLP's variable vector.

        Raises
        ------
        InvalidSettingsError
            The loop has fewer flights than ``steps``.
        """
        if len(loop.flights) < self.steps:
            raise InvalidSettingsError(f"the guess needs {self.steps} flights, the closed loop has {len(loop.flights)}")
        N, parts = self.knots - 1, []
        for t, z in loop.flights[:self.steps]:
            tau = float(t[-1])
            tk = np.linspace(0.0, tau, N + 1)
            tm = tk[:-1] + 0.5 * tau / N
            at = {}
            for key, times in (("", tk), ("m", tm)):
                Z = np.stack([np.interp(times, t, z[:, i]) for i in range(z.shape[1])], axis=1)
                phases = np.array([self.feedback.phase(zi) for zi in Z])
                U = np.stack([self.feedback(zi) for zi in Z])
                at[key] = (Z, U, phases)
            for name in self._names:
                if name == "tau":
                    parts.append([tau])
                    continue
                key = "m" if name.endswith("m") else ""
                Z, U, phases = at[key]
                block = {"X": Z, "U": U, "S": phases[:, None]}[name.rstrip("m")]
                parts.append(block.T.ravel(order="F"))
        return np.concatenate([np.asarray(p, dtype=float) for p in parts])

    def _check_unconstrained(self, g: np.ndarray, steps: list, where: str, status: str, iterations: int) -> None:
        """:class:`IpoptError` where the optimum is held by the tube inequality or by a bound on a step's duration:
        it is then the optimum of a constrained problem, not of Problem 1."""
        worst = float(np.max(g[self._tube_rows]))
        if worst >= TUBE_MARGIN - 1e-6:
            raise IpoptError(f"the optimum is held at the edge of the phase-indexed coordinates' tube (tube "
                             f"{worst:.3f}, limit {TUBE_MARGIN}) {where}: a constrained optimum, not Problem 1's; "
                             "start closer to the gait", status, iterations)
        tau = np.array([float(b["tau"][0, 0]) for b in steps])
        lo, hi = self._lbx_tau, self._ubx_tau
        if np.any(tau <= lo * (1 + 1e-9)) or np.any(tau >= hi * (1 - 1e-9)):
            raise IpoptError(f"a step's duration sits on its bound [{lo:.3g}, {hi:.3g}] {where}: a constrained "
                             "optimum; start closer to the gait", status, iterations)

    def solve(self, z_start, guess: np.ndarray) -> HybridOCPSolution:
        """Solve from ``z_start`` and the variable vector ``guess``.

        Parameters
        ----------
        z_start : array_like
            The start (``guard > 0``), shape ``(n,)``.
        guess : numpy.ndarray
            The NLP's variables (:meth:`guess_from_loop`).

        Returns
        -------
        HybridOCPSolution
            The optimum.

        Raises
        ------
        IpoptError
            IPOPT does not converge, or the optimum's steps cross the guard between their knots' ends.
        """
        z_start = finite_vector(z_start, self.system.n, "z_start", "HybridCollocation.solve")
        t0 = time.perf_counter()
        with interruptible():
            res = self.solver(x0=guess, p=z_start, lbx=self._lbx, ubx=self._ubx, lbg=self._lbg,
                              ubg=self._ubg)
        elapsed = time.perf_counter() - t0
        stats = self.solver.stats()
        status = str(stats.get("return_status", "unknown"))
        w = np.array(res["x"], dtype=float).reshape(-1)
        where = f"[hybrid collocation, {self.steps} steps of {self.knots} knots]"
        if not stats.get("success", False) or not np.all(np.isfinite(w)):
            raise IpoptError(f"IPOPT did not converge ({status}) after {stats.get('iter_count', '?')} iterations "
                             f"{where}", status, int(stats.get("iter_count", -1)))
        steps = self._unpack(w)
        self._check_unconstrained(np.array(res["g"], dtype=float).reshape(-1), steps, where, status,
                                  int(stats.get("iter_count", -1)))
        guard_min = min(self.system.guard_value(zi) for b in steps for zi in b["X"].T[1:-1])
        if not guard_min > 0:
            raise IpoptError(f"the optimum crosses the guard inside a step (guard {guard_min:.2e} at a knot) {where}: "
                             "an impact the transcription does not see; start closer to the gait", status,
                             int(stats.get("iter_count", -1)))
        J, term = (float(v) for v in self._parts(w, z_start))
        return HybridOCPSolution(self.steps, self.knots, np.array([float(b["tau"][0, 0]) for b in steps]),
                                 tuple(b["X"].T for b in steps), tuple(b["U"].T for b in steps),
                                 tuple(b["S"].reshape(-1) for b in steps), J + term, term, steps[-1]["X"][:, -1].copy(),
                                 status, int(stats.get("iter_count", -1)), elapsed, float(guard_min), w,
                                 tuple(b["Um"].T for b in steps))


@dataclass(frozen=True)
class HybridOptimum:
    """The infinite-horizon optimal cost of a hybrid system from a state, certified (:func:`certified_hybrid_optimum`).

    Attributes
    ----------
    value : float
        ``J_K`` with the finer mesh at the last number of steps.
    steps : int
        ``K``, the impacts in the horizon.
    bound : float
        The bound of ``|J_inf - value| / value`` (module text).
    upper : float
        ``U_K``: the cost of a feasible control (the optimum's input replayed on the plant, then the linear closed
        loop).
    truncation, discretization : float
        ``|J_K - J_K'|`` and ``|J_K(fine) - J_K(coarser)|``, absolute.
    history : tuple
        ``(K, knots, J)`` of every solve.
    solution : HybridOCPSolution
        The finest solution.
    """

    value: float
    steps: int
    bound: float
    upper: float
    truncation: float
    discretization: float
    history: tuple = field(repr=False)
    solution: HybridOCPSolution = field(repr=False)


def _feasible_cost(system, feedback, solution: HybridOCPSolution, rtol: float) -> float:
    """``U_K``: the optimum's input replayed open loop on the plant (each step's input in the time since the actual
    impact, every impact located), then the linear closed loop from the last actual post-impact state until it is
    back on the gait. A control that the plant can apply, so its cost bounds the infinite-horizon optimum from
    above."""
    replay = simulate_hybrid_feedback(system, None, solution.z[0][0], solution.steps, gait=feedback, rtol=rtol,
                                      inputs=[solution.input(k) for k in range(solution.steps)])
    if replay.steps < solution.steps:
        raise IpoptError(f"the optimum's input replayed on the plant does not complete its {solution.steps} steps "
                         f"({replay.fell}): no feasible cost for the certificate", "replay failed", -1)
    z_plus = replay.post_impact_states[-1]
    if np.linalg.norm(z_plus - feedback.riccati.transverse.orbit.z0) <= CONVERGED:
        return float(replay.cost)
    tail = simulate_hybrid_feedback(system, feedback, z_plus, MAX_LOOP_STEPS, converged=CONVERGED, rtol=rtol)
    if tail.fell or tail.distances[-1] > CONVERGED:
        raise IpoptError("the linear closed loop does not return to the gait from the replayed optimum's last impact "
                         f"({tail.fell or f'distance {tail.distances[-1]:.1e}'}): the certificate has no feasible "
                         "tail; use more steps", "no feasible tail", -1)
    return float(replay.cost + tail.cost)


def _solve(system, feedback, z_start, K: int, knots: int, loop: HybridClosedLoop) -> HybridOCPSolution:
    ocp = HybridCollocation(system, feedback, K, knots=knots)
    return ocp.solve(z_start, ocp.guess_from_loop(loop))


def certified_hybrid_optimum(system: HybridSystem, feedback: HybridLinearFeedback, z_start, *,
                             steps: tuple = (4, 8, 16), knots: tuple = (41, 81, 161, 321),
                             rel_tol: float = HYBRID_REL_TOL, rtol: float = 1e-10) -> HybridOptimum:
    """The infinite-horizon optimal cost from ``z_start`` by multi-phase collocation, with an error bound.

    Problem 1 (eq. (4) [optimal_control_problem]) on the hybrid orbit, in the phase-indexed coordinates of the
    linear closed loop (module text). The number of steps ``K`` runs through ``steps`` on the coarsest mesh until
    ``|J_K - J_K'| <= rel_tol J_K`` (``K'`` the previous number); the mesh at that ``K`` then runs through ``knots``
    until two successive meshes agree to ``rel_tol``. Every solve starts from the linear closed loop's trajectory.
    The bound is ``(|U_K - J_K| + |J_K - J_K'| + |J_K(fine) - J_K(coarser)|) / J_K`` (module text).

    Parameters
    ----------
    system : HybridSystem
        The plant.
    feedback : HybridLinearFeedback
        The linear feedback of the hybrid PRE (:func:`~orbitlib.control.hybrid_loop.hybrid_linear_feedback`).
    z_start : array_like
        The start (``guard > 0``), shape ``(n,)``.
    steps : tuple of int, optional
        The numbers of steps tried, increasing (at least two).
    knots : tuple of int, optional
        The knots per step tried, increasing (at least two).
    rel_tol : float, optional
        The certified relative bound aimed at.
    rtol : float, optional
        The relative tolerance of the replay and of the feasible tail's closed loop (``U_K``).

    Returns
    -------
    HybridOptimum
        ``J_K`` on the finest mesh used, with its bound (compare ``bound`` with ``rel_tol``).

    Raises
    ------
    IpoptError
        IPOPT fails, the optimum leaves the phase-indexed coordinates' tube or crosses the guard inside a step, or
        the linear closed loop (the initial guess or the feasible tail) does not return to the gait.
    InvalidSettingsError
        Bad arguments.
    """
    require_instance(system, HybridSystem, "system", "certified_hybrid_optimum")
    require_instance(feedback, HybridLinearFeedback, "feedback", "certified_hybrid_optimum")
    z_start = finite_vector(z_start, system.n, "z_start", "certified_hybrid_optimum")
    steps, knots = (_increasing(v, name) for v, name in ((steps, "steps"), (knots, "knots")))
    loop = simulate_hybrid_feedback(system, feedback, z_start, steps[-1], rtol=GUESS_RTOL)
    if loop.steps < steps[-1]:
        raise IpoptError(f"the linear closed loop from z_start does not complete {steps[-1]} steps ({loop.fell}): "
                         "no initial guess for the collocation", "no initial guess", -1)
    history, previous, truncation = [], None, np.inf
    for K in steps:
        sol = _solve(system, feedback, z_start, K, knots[0], loop)
        history.append((K, knots[0], sol.cost))
        if previous is not None:
            truncation = abs(sol.cost - previous)
            if truncation <= rel_tol * abs(sol.cost):
                break
        previous = sol.cost
    discretization = np.inf
    for N in knots[1:]:
        fine = _solve(system, feedback, z_start, K, N, loop)
        history.append((K, N, fine.cost))
        discretization, sol = abs(fine.cost - sol.cost), fine
        if discretization <= rel_tol * abs(sol.cost):
            break
    upper = _feasible_cost(system, feedback, sol, rtol)
    bound = (abs(upper - sol.cost) + truncation + discretization) / max(abs(sol.cost), np.finfo(float).tiny)
    return HybridOptimum(sol.cost, K, float(bound), float(upper), float(truncation), float(discretization),
                         tuple(history), sol)


def _increasing(values, name: str) -> tuple:
    """``values`` as a tuple of at least two increasing positive integers, or :class:`InvalidSettingsError`."""
    out = tuple(positive_int(v, name, "certified_hybrid_optimum") for v in values)
    if len(out) < 2 or list(out) != sorted(set(out)):
        raise InvalidSettingsError(f"{name} must be at least two increasing positive integers, got {values!r}")
    return out
