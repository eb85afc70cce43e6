"""Direct collocation of the optimal orbital stabilization problem over a finite horizon (CasADi + IPOPT).

The paper computes its "nonlinear" costs by "a direct collocation method with 1000 knot points over a time
horizon of 10 seconds" solved by IPOPT (Section 6.1). :class:`DirectCollocation` transcribes

``min int_0^T 1/2 xa^T Q(x0) xa + u^T R u dt  [+ 1/2 xa(T)^T P(x0(T)) xa(T)]``, ``s' = F(s) + G(s) u``,
``s(0) = s0``

on a :class:`~orbitlib.control.plant.Plant` with one of four schemes: ``trapezoidal`` (controls at the knots),
``hermite-simpson`` (separated form, controls at knots and midpoints), ``legendre`` (Gauss-Legendre collocation
of degree 3, piecewise-constant controls) and ``piecewise-constant`` (multiple shooting with RK4, piecewise-
constant controls). The NLP is built once per configuration; each solve only changes the initial state and
guess. The trapezoidal and Hermite-Simpson NLPs get their exact derivatives point by point
(:mod:`orbitlib.control.pointwise`: for the paper's plants built in 0.04-0.11 s at 1000 knots, against 0.3-1.3 s for
CasADi's differentiation of the whole expanded NLP); the other two schemes are differentiated by CasADi. The optional
terminal cost uses the stabilizing PRE solution (an approximation of the infinite-horizon cost-to-go).
:func:`multistart` solves from several initial guesses and reports whether they reached different local optima.
"""

from __future__ import annotations

import copy
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import NamedTuple

import casadi as ca
import numpy as np
import scipy.sparse as sparse

from ..errors import InvalidSettingsError, IpoptError
from ..tools.interrupt import interruptible
from .plant import Plant
from .pointwise import PointwiseNLP, pointwise_derivatives
from .simulate import simulate_feedback

__all__ = ["SCHEMES", "GUESS_LABELS", "OCPSolution", "MultiStartResult", "DirectCollocation", "multistart",
           "initial_guesses", "OCPSettings", "collocation_solvers", "optimal_cost"]

SCHEMES = ("trapezoidal", "hermite-simpson", "legendre", "piecewise-constant")


@dataclass(frozen=True)
class OCPSolution:
    """A solved transcription: trajectory at the knots, cost, and IPOPT's report.

    Attributes
    ----------
    t : numpy.ndarray
        Knot times, shape ``(knots,)``.
    s, x : numpy.ndarray
        Plant states and their transverse coordinates at the knots, shape ``(knots, n)``.
    u : numpy.ndarray
        Inputs at the knots, shape ``(knots, m)``.
    cost : float
        The optimal cost, terminal cost included.
    terminal_cost : float
        The terminal cost ``1/2 xa^T P xa`` at the horizon (0 without one).
    status : str
        IPOPT's return status.
    success : bool
        Whether IPOPT converged.
    iterations : int
        IPOPT's iteration count.
    solve_time : float
        Wall time of the solve in seconds.
    scheme : str
        The transcription.
    knots : int
        Number of knot points.
    horizon : float
        Time horizon.
    guess : str
        Label of the initial guess.
    w : numpy.ndarray
        The NLP's solution vector (for warm starts).
    """

    t: np.ndarray = field(repr=False)
    s: np.ndarray = field(repr=False)
    x: np.ndarray = field(repr=False)
    u: np.ndarray = field(repr=False)
    cost: float
    terminal_cost: float
    status: str
    success: bool
    iterations: int
    solve_time: float
    scheme: str
    knots: int
    horizon: float
    guess: str = ""
    w: np.ndarray = field(default=None, repr=False)   # the NLP's solution vector (for warm starts)


@dataclass(frozen=True)
class MultiStartResult:
    """Solutions from several initial guesses; ``best`` is the cheapest converged one.

    Attributes
    ----------
    best : OCPSolution
        The cheapest converged solution.
    solutions : tuple
        Every converged :class:`OCPSolution`.
    failures : tuple
        ``(label, message)`` of the guesses from which IPOPT failed.
    distinct_optima : bool
        Whether the converged costs differ by more than the relative tolerance.
    cost_spread : float
        ``(max cost - min cost) / best cost``.
    """

    best: OCPSolution
    solutions: tuple
    failures: tuple
    distinct_optima: bool
    cost_spread: float

    @property
    def verified(self) -> bool:
        """At least two guesses converged and all converged ones reached the same cost (to 1e-6 relative)."""
        return (not self.distinct_optima) and sum(s.success for s in self.solutions) >= 2


def _legendre_coefficients(d: int):
    tau = np.r_[0.0, ca.collocation_points(d, "legendre")]
    C = np.zeros((d + 1, d + 1))
    D = np.zeros(d + 1)
    B = np.zeros(d + 1)
    for j in range(d + 1):
        p = np.poly1d([1.0])
        for r in range(d + 1):
            if r != j:
                p *= np.poly1d([1.0, -tau[r]]) / (tau[j] - tau[r])
        D[j] = p(1.0)
        dp = np.polyder(p)
        C[j] = [dp(tr) for tr in tau]
        B[j] = np.polyint(p)(1.0)
    return tau, C, D, B


class _Transcription(NamedTuple):
    """One scheme's NLP pieces: the variable blocks, the defects ``g`` (= 0) and the running cost ``J``."""

    blocks: dict
    g: ca.MX
    J: ca.MX
    tau: np.ndarray | None = None   # the Legendre collocation points (0 first), for the initial guesses


def _transcribe_trapezoidal(f, L, n, m, N, h, rk4_substeps) -> _Transcription:
    """Trapezoidal rule on ``s' = F(s) + G(s) u`` and its running cost, controls at the knots."""
    X, U = ca.MX.sym("X", n, N + 1), ca.MX.sym("U", m, N + 1)
    blocks = {"X": X, "U": U}
    FX, LX = f.map(N + 1)(X, U), L.map(N + 1)(X, U)
    g = X[:, 1:] - X[:, :-1] - 0.5 * h * (FX[:, 1:] + FX[:, :-1])
    J = 0.5 * h * (ca.sum2(LX[:, 1:]) + ca.sum2(LX[:, :-1]))
    return _Transcription(blocks, g, J)


def _transcribe_hermite_simpson(f, L, n, m, N, h, rk4_substeps) -> _Transcription:
    """Separated Hermite-Simpson defects and Simpson's rule for the cost, controls at knots and midpoints."""
    X, U = ca.MX.sym("X", n, N + 1), ca.MX.sym("U", m, N + 1)
    Xm, Um = ca.MX.sym("Xm", n, N), ca.MX.sym("Um", m, N)
    blocks = {"X": X, "U": U, "Xm": Xm, "Um": Um}
    FX, LX = f.map(N + 1)(X, U), L.map(N + 1)(X, U)
    Fm, Lm = f.map(N)(Xm, Um), L.map(N)(Xm, Um)
    g1 = Xm - 0.5 * (X[:, :-1] + X[:, 1:]) - (h / 8) * (FX[:, :-1] - FX[:, 1:])
    g2 = X[:, 1:] - X[:, :-1] - (h / 6) * (FX[:, :-1] + 4 * Fm + FX[:, 1:])
    g = ca.vertcat(g1, g2)
    J = (h / 6) * (ca.sum2(LX[:, :-1]) + 4 * ca.sum2(Lm) + ca.sum2(LX[:, 1:]))
    return _Transcription(blocks, g, J)


def _transcribe_legendre(f, L, n, m, N, h, rk4_substeps) -> _Transcription:
    """Gauss-Legendre collocation of degree 3 per interval (defects and quadrature), piecewise-constant controls."""
    d = 3
    tau, C, D, B = _legendre_coefficients(d)
    X, U = ca.MX.sym("X", n, N + 1), ca.MX.sym("U", m, N)
    Xc = ca.MX.sym("Xc", n * d, N)
    blocks = {"X": X, "U": U, "Xc": Xc}
    xk, xk1, uk = ca.SX.sym("xk", n), ca.SX.sym("xk1", n), ca.SX.sym("uk", m)
    xc = ca.SX.sym("xc", n * d)
    pts = [xk] + [xc[j * n:(j + 1) * n] for j in range(d)]
    defects, Jk = [], 0
    for j in range(1, d + 1):
        xp = sum(C[r, j] * pts[r] for r in range(d + 1))
        defects.append(h * f(pts[j], uk) - xp)
        Jk += B[j] * h * L(pts[j], uk)
    defects.append(xk1 - sum(D[r] * pts[r] for r in range(d + 1)))
    interval = ca.Function("interval", [xk, xc, xk1, uk], [ca.vertcat(*defects), Jk]).map(N)
    g, Jv = interval(X[:, :-1], Xc, X[:, 1:], U)
    J = ca.sum2(Jv)
    return _Transcription(blocks, g, J, tau)


def _transcribe_piecewise_constant(f, L, n, m, N, h, rk4_substeps) -> _Transcription:
    """RK4 multiple shooting with piecewise-constant controls, the cost integrated as an extra state."""
    X, U = ca.MX.sym("X", n, N + 1), ca.MX.sym("U", m, N)
    blocks = {"X": X, "U": U}
    xk, uk = ca.SX.sym("xk", n), ca.SX.sym("uk", m)
    y = ca.vertcat(xk, 0)
    fa = lambda yy: ca.vertcat(f(yy[:n], uk), L(yy[:n], uk))  # noqa: E731
    dt = h / rk4_substeps
    for _ in range(rk4_substeps):
        k1 = fa(y)
        k2 = fa(y + dt / 2 * k1)
        k3 = fa(y + dt / 2 * k2)
        k4 = fa(y + dt * k3)
        y = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    step = ca.Function("rk4", [xk, uk], [y[:n], y[n]]).map(N)
    Xn, Jv = step(X[:, :-1], U)
    g = X[:, 1:] - Xn
    J = ca.sum2(Jv)
    return _Transcription(blocks, g, J)


#: The transcription of each scheme of ``SCHEMES``.
_TRANSCRIPTIONS = {"trapezoidal": _transcribe_trapezoidal, "hermite-simpson": _transcribe_hermite_simpson,
                   "legendre": _transcribe_legendre, "piecewise-constant": _transcribe_piecewise_constant}


def _terminal_function(plant: Plant, terminal) -> ca.Function | None:
    """``s -> 1/2 xa^T P(x0) xa``, the terminal cost at a plant state (None without a PRE solution)."""
    if terminal is None:
        return None
    sT = ca.SX.sym("sT", plant.n)
    xs = plant.to_x_fn(sT)
    return ca.Function("terminal", [sT], [0.5 * ca.mtimes([xs[1:].T, terminal.interpolant.casadi(xs[0]), xs[1:]])])


def _terminal_cost(plant: Plant, terminal, X: ca.MX):
    """The terminal cost ``1/2 xa^T P(x0) xa`` at the last knot of ``X`` (0 without a PRE solution)."""
    tc = _terminal_function(plant, terminal)
    return 0 if tc is None else tc(X[:, -1])


def _knot_blocks(n: int, m: int, N: int, midpoints: bool) -> dict:
    """Where the blocks ``X``, ``U`` (and ``Xm``, ``Um``) of the pointwise schemes lie in ``w``: index arrays of their
    shapes, each block column-major after the previous one."""
    shapes = {"X": (n, N + 1), "U": (m, N + 1)}
    if midpoints:
        shapes.update(Xm=(n, N), Um=(m, N))
    out, start = {}, 0
    for key, (r, c) in shapes.items():
        out[key] = start + np.arange(r * c).reshape((r, c), order="F")
        start += r * c
    return out


def _pointwise_trapezoidal(n: int, m: int, N: int, h: float) -> tuple[PointwiseNLP, dict]:
    """The trapezoidal rule as a :class:`~orbitlib.control.pointwise.PointwiseNLP`: the knots are the points,
    ``g_k = X_{k+1} - X_k - h/2 (F_k + F_{k+1})`` and the weights ``h/2 (1, 2, ..., 2, 1)``."""
    idx = _knot_blocks(n, m, N, False)
    nw = (n + m) * (N + 1)
    I, E0, E1 = sparse.identity(n), sparse.eye(N, N + 1, 0), sparse.eye(N, N + 1, 1)
    A = sparse.hstack([sparse.kron(E1 - E0, I), sparse.csc_matrix((n * N, nw - n * (N + 1)))])
    B = sparse.kron(-0.5 * h * (E0 + E1), I)
    a = 0.5 * h * (np.r_[np.ones(N), 0.0] + np.r_[0.0, np.ones(N)])
    return PointwiseNLP(np.vstack([idx["X"], idx["U"]]), A.tocsc(), B.tocsc(), a, idx["X"][:, -1]), idx


def _pointwise_hermite_simpson(n: int, m: int, N: int, h: float) -> tuple[PointwiseNLP, dict]:
    """Separated Hermite-Simpson as a :class:`~orbitlib.control.pointwise.PointwiseNLP`: the knots, then the
    midpoints, are the points; per interval ``g1 = Xm - (X_k + X_{k+1})/2 - h/8 (F_k - F_{k+1})`` and
    ``g2 = X_{k+1} - X_k - h/6 (F_k + 4 Fm_k + F_{k+1})``; Simpson's weights."""
    idx = _knot_blocks(n, m, N, True)
    I, E0, E1, EN = sparse.identity(n), sparse.eye(N, N + 1, 0), sparse.eye(N, N + 1, 1), sparse.identity(N)
    zU, zUm = sparse.csc_matrix((n * N, m * (N + 1))), sparse.csc_matrix((n * N, m * N))
    zXm = sparse.csc_matrix((n * N, n * N))
    A1 = sparse.hstack([sparse.kron(-0.5 * (E0 + E1), I), zU, sparse.kron(EN, I), zUm])
    A2 = sparse.hstack([sparse.kron(E1 - E0, I), zU, zXm, zUm])
    B1 = sparse.hstack([sparse.kron((h / 8) * (E1 - E0), I), zXm])
    B2 = sparse.hstack([sparse.kron(-(h / 6) * (E0 + E1), I), sparse.kron(-(4 * h / 6) * EN, I)])
    # rows interval by interval, g1 then g2 (the order of vec(vertcat(g1, g2)))
    k, part, i = np.meshgrid(np.arange(N), np.arange(2), np.arange(n), indexing="ij")
    order = (part * n * N + k * n + i).ravel()
    A = sparse.vstack([A1, A2]).tocsr()[order]
    B = sparse.vstack([B1, B2]).tocsr()[order]
    a = np.r_[(h / 6) * (np.r_[np.ones(N), 0.0] + np.r_[0.0, np.ones(N)]), (4 * h / 6) * np.ones(N)]
    index = np.hstack([np.vstack([idx["X"], idx["U"]]), np.vstack([idx["Xm"], idx["Um"]])])
    return PointwiseNLP(index, A.tocsc(), B.tocsc(), a, idx["X"][:, -1]), idx


#: The schemes whose derivatives are assembled point by point (:mod:`orbitlib.control.pointwise`).
_POINTWISE = {"trapezoidal": _pointwise_trapezoidal, "hermite-simpson": _pointwise_hermite_simpson}


def _ipopt_options(expand: bool, tol: float, max_iter: int, guard: "_DivergenceGuard | None" = None) -> dict:
    """The options of ``nlpsol`` and IPOPT for the transcribed NLP (with ``guard`` as its iteration callback).

    ``min_refinement_steps = 0``: IPOPT refines a step only where its residual asks for it (the default forces one
    refinement per solve); the multi-starts of both tables (140 screens and their polishes) reach the same
    optima, failures and iteration counts to 1e-12 in 0.91-0.93 of the time."""
    out = {"expand": expand, "print_time": False, "error_on_fail": False, "show_eval_warnings": False,
           "ipopt": {"print_level": 0, "sb": "yes", "tol": tol, "max_iter": max_iter,
                     "mu_strategy": "adaptive", "min_refinement_steps": 0}}
    if guard is not None:
        out["iteration_callback"] = guard
    return out


def _largest_magnitude(v: ca.DM) -> float:
    """``max |v_i|`` of a CasADi column from its largest and smallest entries (10 us at 2,000 entries, against 28 us
    for ``mmax(fabs(v))``, which forms the absolute values first; both skip NaN); 0 for an empty one."""
    return max(float(ca.mmax(v)), -float(ca.mmin(v))) if v.numel() else 0.0


def _all_finite(v: ca.DM) -> bool:
    """No NaN or inf in a CasADi column: its 1-norm is finite (3 us at 2,000 entries) or, where that overflows,
    ``sum(0 v)`` is (47 us)."""
    return bool(np.isfinite(float(ca.norm_1(v))) or np.isfinite(float(ca.sum1(v * 0))))


class _DivergenceGuard(ca.Callback):
    """IPOPT's iteration callback that stops a solve whose constraint multipliers or violations run away.

    With a ``factor``, it stops the solve once ``max |lam_g|`` exceeds ``factor`` times its reference for two calls
    in a row. The iterates are then heading for a point where the constraints' Jacobian degenerates, and the dual
    infeasibility grows with them. With a ``violation``, it stops the solve once ``max |g|`` (the constraints are the
    equalities ``g = 0`` of the collocation defects) exceeds ``violation`` for two calls in a row after the starting
    point: the iterates have left the dynamics. IPOPT then ends with ``User_Requested_Stop``; :attr:`growth` holds
    the growth that stopped it, or :attr:`violated` the two violations in a row that did.

    The reference is ``max |lam_g|`` at the first call after the starting point (IPOPT's first iterate) where it is
    finite and nonzero, floored at 1: IPOPT's restoration phase resets the multipliers to 0 (those calls are
    skipped) and then carries its own, of order ``1e3``, which the floor keeps below the factors in use. Multipliers
    that are not finite stop the solve at once (:attr:`growth` is then ``inf``).
    """

    #: The reference multiplier is at least this (restoration's own multipliers are ~1e3; see the class docstring).
    FLOOR = 1.0
    _LAM_G = ca.nlpsol_out().index("lam_g")
    _G = ca.nlpsol_out().index("g")

    def __init__(self, nx: int, ng: int, npar: int, factor: float | None, violation: float | None = None):
        ca.Callback.__init__(self)
        self.nx, self.ng, self.npar = nx, ng, npar
        self.factor = None if factor is None else float(factor)
        self.violation = None if violation is None else float(violation)
        self.reset()
        self.construct("divergence_guard", {})

    def reset(self) -> None:
        """Forget the previous solve's multipliers and violations (called before every solve)."""
        self.calls, self.reference, self.growth, self.above = 0, None, None, 0
        self.violated, self.outside, self.last = None, 0, 0.0

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "stop"

    def get_sparsity_in(self, i):
        name = ca.nlpsol_out(i)
        size = {"f": 1, "x": self.nx, "lam_x": self.nx, "g": self.ng, "lam_g": self.ng, "lam_p": self.npar}[name]
        return ca.Sparsity.dense(size, 1)

    def eval(self, arg):
        self.calls += 1
        if self.violation is not None and self.calls >= 2:  # the starting point is the guess, not an iterate
            v = _largest_magnitude(arg[self._G])
            self.outside = self.outside + 1 if v > self.violation else 0
            if self.outside >= 2:
                self.violated = (self.last, v)
                return [1]
            self.last = v
        if self.factor is None:
            return [0]
        lam_g = arg[self._LAM_G]
        lam = _largest_magnitude(lam_g)
        if not (np.isfinite(lam) and _all_finite(lam_g)):  # the largest magnitude skips NaN
            self.growth = np.inf
            return [1]
        if self.calls < 2 or lam == 0.0:  # the starting point; restoration's reset multipliers
            self.above = 0
            return [0]
        if self.reference is None:
            self.reference = max(lam, self.FLOOR)
            return [0]
        self.above = self.above + 1 if lam > self.factor * self.reference else 0
        if self.above >= 2:
            self.growth = lam / self.reference
            return [1]
        return [0]


def _variable_bounds(plant: Plant, order: list, sizes: dict) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds on the NLP's variables: the plant's state bounds on every state variable."""
    n = plant.n
    # state bounds of the plant on every state variable (knots, midpoints, collocation points)
    lo = np.array([-np.inf if v is None else v for v in (plant.lower or [None] * n)], dtype=float)
    hi = np.array([np.inf if v is None else v for v in (plant.upper or [None] * n)], dtype=float)
    lbx, ubx = [], []
    for k in order:
        r, c = sizes[k]
        if k in ("X", "Xm", "Xc"):
            reps = r // n
            lbx.append(np.tile(lo, reps * c))
            ubx.append(np.tile(hi, reps * c))
        else:
            lbx.append(-np.inf * np.ones(r * c))
            ubx.append(np.inf * np.ones(r * c))
    return np.concatenate(lbx), np.concatenate(ubx)


class DirectCollocation:
    """The transcribed NLP for ``plant`` on ``[0, horizon]`` with ``knots`` points (``knots - 1`` intervals).

    Parameters
    ----------
    plant : Plant
        Dynamics and cost (:class:`~orbitlib.control.plant.Plant`).
    horizon : float, optional
        Time horizon (the paper: 10 s).
    knots : int, optional
        Number of knot points, at least 3 (the paper: 1000).
    scheme : str, optional
        One of ``SCHEMES``: ``'trapezoidal'``, ``'hermite-simpson'``, ``'legendre'``, ``'piecewise-constant'``.
    terminal : PeriodicRiccatiSolution or None, optional
        ``None`` or a :class:`~orbitlib.core.riccati.PeriodicRiccatiSolution` for the terminal cost ``1/2 xa^T P xa``.
    tol : float, optional
        IPOPT's tolerance.
    max_iter : int, optional
        IPOPT's iteration limit.
    rk4_substeps : int, optional
        RK4 steps per interval of the ``'piecewise-constant'`` scheme.
    divergence : float or None, optional
        Stop a solve (an :class:`~orbitlib.errors.IpoptError`) once the largest constraint multiplier exceeds this
        factor times its value after the first iteration (floored at 1, for two iterations in a row; IPOPT's
        restoration phase, which resets the multipliers, is skipped) so that a start that diverges ends there
        instead of at ``max_iter``. Restoration then carries multipliers of about ``1e3``: a factor below that may
        stop a solve there as diverging. None: never.
    violation : float or None, optional
        Stop a solve (an :class:`~orbitlib.errors.IpoptError`) once the largest constraint violation ``max |g|``
        (the collocation defects, in the state's units) exceeds this for two iterations in a row after the
        starting point: the iterates have left the dynamics. None: never.
    derivatives : str or None, optional
        ``"pointwise"`` (the default of the trapezoidal and Hermite-Simpson schemes): the exact derivatives assembled
        point by point (:mod:`orbitlib.control.pointwise`); ``"casadi"`` (the default of the others): CasADi
        differentiates the whole NLP, expanded to scalar expressions for small models, the construction the
        pointwise one is checked against (the same values to rounding, 5-15 times longer to build at 1000 knots).

    Attributes
    ----------
    terminal_weight : float
        The weight of the terminal cost in the objective, an NLP parameter: 1 with ``terminal``, 0 without it or in
        :meth:`without_terminal_cost`.

    Raises
    ------
    ValueError
        An unknown ``scheme`` or fewer than 3 knots.
    InvalidSettingsError
        A ``divergence`` that is not a finite factor above 1, a ``violation`` that is not finite and positive, or
        ``derivatives`` not one of the above.
    """

    def __init__(self, plant: Plant, *, horizon: float = 10.0, knots: int = 1000, scheme: str = "trapezoidal",
                 terminal=None, tol: float = 1e-9, max_iter: int = 150, rk4_substeps: int = 2,
                 divergence: float | None = None, violation: float | None = None, derivatives: str | None = None):
        if scheme not in SCHEMES:
            raise ValueError(f"scheme must be one of {SCHEMES}, got {scheme!r}")
        derivatives = derivatives or ("pointwise" if scheme in _POINTWISE else "casadi")
        if derivatives not in ("pointwise", "casadi") or (derivatives == "pointwise" and scheme not in _POINTWISE):
            raise InvalidSettingsError(f"derivatives must be None, 'casadi' or 'pointwise' (only for the schemes "
                                       f"{sorted(_POINTWISE)}), got {derivatives!r} for the {scheme!r} scheme")
        if knots < 3:
            raise ValueError("need at least 3 knot points")
        if divergence is not None and not (np.isfinite(divergence) and divergence > 1):
            raise InvalidSettingsError(f"divergence must be a finite factor above 1 or None, got {divergence!r}")
        if violation is not None and not (np.isfinite(violation) and violation > 0):
            raise InvalidSettingsError(f"violation must be a finite positive bound or None, got {violation!r}")
        self.plant, self.horizon, self.knots, self.scheme = plant, float(horizon), int(knots), scheme
        self.terminal = terminal
        N = self.knots - 1
        self.h = self.horizon / N
        n, m = plant.n, plant.m
        s, u = ca.SX.sym("s", n), ca.SX.sym("u", m)
        f = ca.Function("f", [s, u], [plant.rhs_fn(s, u)])
        L = ca.Function("L", [s, u], [plant.stage_cost_expr(s, u)])
        # the terminal cost's weight is a parameter (1, or 0 in :meth:`without_terminal_cost`): one NLP for both
        self.terminal_weight = 0.0 if terminal is None else 1.0
        if derivatives == "pointwise":  # assembled from per-point functions (no expansion of the NLP)
            structure, index = _POINTWISE[scheme](n, m, N, self.h)
            nlp, options, self._J_fn = pointwise_derivatives(structure, f, L, _terminal_function(plant, terminal))
            w = nlp["x"]
            self._order = list(index)
            self._sizes = {k: v.shape for k, v in index.items()}
            ng = structure.A.shape[0]
            expand = False
        else:
            transcription = _TRANSCRIPTIONS[scheme](f, L, n, m, N, self.h, rk4_substeps)
            blocks, g, J = transcription.blocks, transcription.g, transcription.J
            if transcription.tau is not None:
                self._tau = transcription.tau
            term = _terminal_cost(plant, terminal, blocks["X"])
            self._order = list(blocks)
            self._sizes = {k: blocks[k].shape for k in self._order}
            w = ca.vertcat(*[ca.vec(blocks[k]) for k in self._order])
            self._J_fn = ca.Function("J", [w], [J, term])
            weight = ca.MX.sym("terminal_weight")
            nlp = {"x": w, "p": weight, "f": J + weight * term, "g": ca.vec(g)}
            ng, options = g.numel(), {}
            # expanding to SX is fastest for small models; for big ones (a Hale frame with many harmonics) the
            # mapped functions are kept as calls, which keeps the NLP small. RK4 shooting is not expanded either:
            # its nested steps make the expanded exact Hessian slow to build (E6, mass-spring: 1.5 s, against 0.2 s
            # unexpanded, for solves of 0.02 s against 0.04 s)
            expand = f.n_instructions() + L.n_instructions() < 500 and scheme != "piecewise-constant"
        self._guard = (None if divergence is None and violation is None else
                       _DivergenceGuard(w.numel(), ng, 1, divergence, violation))
        self.solver = ca.nlpsol("ocp", "ipopt", nlp, {**_ipopt_options(expand, tol, max_iter, self._guard), **options})
        self._ng = int(ng)
        self._lbx, self._ubx = _variable_bounds(plant, self._order, self._sizes)

    def without_terminal_cost(self) -> "DirectCollocation":
        """The same transcription without the terminal cost: the terminal weight set to 0 on the same NLP.

        Returns
        -------
        DirectCollocation
            A copy sharing the built NLP (no second build), solving the problem without ``1/2 xa^T P xa``.
        """
        plain = copy.copy(self)
        plain.terminal, plain.terminal_weight = None, 0.0
        return plain

    # -- helpers --------------------------------------------------------------------------------------------
    @property
    def knot_times(self) -> np.ndarray:
        """``t_k = k h``, ``k = 0..knots-1``."""
        return np.arange(self.knots) * self.h

    def _block_times(self) -> dict[str, np.ndarray]:
        h = self.h
        tk = self.knot_times
        out = {"X": tk}
        if self.scheme == "trapezoidal":
            out["U"] = tk
        elif self.scheme == "hermite-simpson":
            out.update(U=tk, Xm=tk[:-1] + h / 2, Um=tk[:-1] + h / 2)
        elif self.scheme == "legendre":
            out.update(U=tk[:-1] + h / 2, Xc=tk[:-1] + h / 2)
        else:
            out["U"] = tk[:-1] + h / 2
        return out

    def guess_from_trajectory(self, t, s, u) -> np.ndarray:
        """Initial guess vector from a (simulated) trajectory: linear interpolation at the variables' times.

        Parameters
        ----------
        t : array_like
            Increasing times, shape ``(N,)``.
        s : array_like
            Plant states at ``t``, shape ``(N, n)``.
        u : array_like
            Inputs at ``t``, shape ``(N, m)``.

        Returns
        -------
        numpy.ndarray
            The NLP's variable vector.
        """
        t, s, u = np.asarray(t), np.atleast_2d(s), np.atleast_2d(u)
        interp = lambda arr, tt: np.stack([np.interp(tt, t, arr[:, i]) for i in range(arr.shape[1])])  # noqa: E731
        parts = []
        times = self._block_times()
        for k in self._order:
            if k in ("X", "Xm"):
                parts.append(interp(s, times[k]).ravel(order="F"))
            elif k in ("U", "Um"):
                parts.append(interp(u, times[k]).ravel(order="F"))
            else:  # Xc: collocation points inside each interval
                tk = self.knot_times[:-1]
                cols = [interp(s, tk + self.h * tj) for tj in self._tau[1:]]
                parts.append(np.concatenate(cols, axis=0).ravel(order="F"))
        return np.concatenate(parts)

    def _unpack(self, w: np.ndarray) -> dict[str, np.ndarray]:
        out, i = {}, 0
        for k in self._order:
            r, c = self._sizes[k]
            out[k] = w[i:i + r * c].reshape((r, c), order="F")
            i += r * c
        return out

    # -- solve ----------------------------------------------------------------------------------------------
    def solve(self, s0, guess=None, *, label: str = "") -> OCPSolution:
        """Solve from the initial state ``s0``; ``guess`` is a vector, ``(t, s, u)`` trajectory, or ``None`` (constant).

        Parameters
        ----------
        s0 : array_like
            Initial plant state, shape ``(n,)``.
        guess : numpy.ndarray or tuple or None, optional
            The NLP's variable vector, a trajectory ``(t, s, u)`` (see :meth:`guess_from_trajectory`), or None for the
            constant state ``s0`` with zero input.
        label : str, optional
            Name of the guess, for reports and error messages.

        Returns
        -------
        OCPSolution
            The optimal trajectory at the knots, its cost and IPOPT's report.

        Raises
        ------
        IpoptError
            IPOPT does not converge.
        """
        s0 = np.asarray(s0, dtype=float).reshape(-1)
        n = self.plant.n
        if guess is None:
            guess = (np.array([0.0, self.horizon]), np.vstack([s0, s0]), np.zeros((2, self.plant.m)))
        w0 = guess if isinstance(guess, np.ndarray) else self.guess_from_trajectory(*guess)
        lbx, ubx = self._lbx.copy(), self._ubx.copy()
        lbx[:n] = ubx[:n] = s0  # X[:, 0] comes first
        w0 = w0.copy()
        w0[:n] = s0
        if self._guard is not None:
            self._guard.reset()
        t0 = time.perf_counter()
        with interruptible():  # Ctrl-C inside IPOPT ends the solve (IPOPT would report it as a failed status)
            res = self.solver(x0=w0, p=self.terminal_weight, lbx=lbx, ubx=ubx, lbg=np.zeros(self._ng),
                              ubg=np.zeros(self._ng))
        elapsed = time.perf_counter() - t0
        stats = self.solver.stats()
        status = str(stats.get("return_status", "unknown"))
        success = bool(stats.get("success", False))
        w = np.array(res["x"], dtype=float).reshape(-1)
        if self._guard is not None and self._guard.growth is not None:
            growth = self._guard.growth
            why = ("are not finite" if not np.isfinite(growth) else
                   f"grew by {growth:.3g} (more than the divergence factor {self._guard.factor:g})")
            raise IpoptError(f"IPOPT stopped after {stats.get('iter_count', '?')} iterations: the constraint "
                             f"multipliers {why}, so the iterates diverge [{self.scheme}, {self.knots} knots, "
                             f"guess {label or 'given'}]", status, int(stats.get("iter_count", -1)))
        if self._guard is not None and self._guard.violated is not None:
            before, last = self._guard.violated
            raise IpoptError(f"IPOPT stopped after {stats.get('iter_count', '?')} iterations: the constraint "
                             f"violation max |g| stayed above {self._guard.violation:g} for two iterations "
                             f"({before:.3g}, then {last:.3g}), so the iterates left the dynamics [{self.scheme}, "
                             f"{self.knots} knots, guess {label or 'given'}]", status, int(stats.get("iter_count", -1)))
        if not success or not np.all(np.isfinite(w)):
            raise IpoptError(f"IPOPT did not converge ({status}) after {stats.get('iter_count', '?')} iterations "
                             f"[{self.scheme}, {self.knots} knots, guess {label or 'given'}]", status,
                             int(stats.get("iter_count", -1)))
        blocks = self._unpack(w)
        X = blocks["X"].T
        U = blocks["U"].T
        if U.shape[0] == self.knots - 1:
            U = np.vstack([U, U[-1:]])
        J, term = (float(v) for v in self._J_fn(w))
        term *= self.terminal_weight
        return OCPSolution(self.knot_times, X, self.plant.to_x(X), U, J + term, term, status, success,
                           int(stats.get("iter_count", -1)), elapsed, self.scheme, self.knots, self.horizon, label, w)


#: The labels of :func:`initial_guesses`, in the order the multi-start tries them.
GUESS_LABELS = ("free motion", "linear closed loop", "gain x0.5", "gain x2", "constant state")


def initial_guesses(ocp: DirectCollocation, s0, riccati=None, *, samples: int = 2001,
                    labels: tuple | None = None) -> dict[str, tuple]:
    """Trajectories to start from: free motion, the linear PRE closed loop, and closed loops with the gain halved/doubled.

    Guesses whose simulation fails are skipped; the constant state is always there (if asked for). Only the guesses
    in ``labels`` are simulated.

    Parameters
    ----------
    ocp : DirectCollocation
        The transcription (its plant and horizon).
    s0 : array_like
        Initial plant state, shape ``(n,)``.
    riccati : PeriodicRiccatiSolution or None, optional
        For the closed-loop guesses (None: free motion and the constant state only).
    samples : int, optional
        Number of output times of the simulations.
    labels : tuple of str or None, optional
        The guesses to build, from :data:`GUESS_LABELS` (``None``: all of them).

    Returns
    -------
    dict
        ``{label: (t, s, u)}``, in the order of :data:`GUESS_LABELS`.

    Raises
    ------
    InvalidSettingsError
        A label that is not in :data:`GUESS_LABELS`.
    """
    wanted = GUESS_LABELS if labels is None else tuple(labels)
    unknown = [label for label in wanted if label not in GUESS_LABELS]
    if unknown:
        raise InvalidSettingsError(f"unknown initial guess {unknown[0]!r}: choose from {GUESS_LABELS}")
    plant = ocp.plant
    gains = {"linear closed loop": 1.0, "gain x0.5": 0.5, "gain x2": 2.0}  # of the PRE feedback
    out = {}
    for label in GUESS_LABELS:
        if label not in wanted or (riccati is None and label not in ("free motion", "constant state")):
            continue
        if label == "constant state":
            out[label] = (np.array([0.0, ocp.horizon]), np.vstack([s0, s0]), np.zeros((2, plant.m)))
            continue
        if label == "free motion":
            law = lambda s: ca.DM.zeros(plant.m)  # noqa: E731
        else:
            law = lambda s, c=gains[label]: c * plant.feedback_expr(s, riccati)  # noqa: E731
        try:
            r = simulate_feedback(plant, law, s0, ocp.horizon, samples=samples)
            out[label] = (r.t, r.s, r.u)
        except Exception:  # noqa: BLE001 - an unusable guess is simply skipped
            pass
    return out


def multistart(ocp: DirectCollocation, s0, riccati=None, *, guesses: dict | None = None, screen=None,
               rel_tol: float = 1e-6) -> MultiStartResult:
    """Solve from every guess of :func:`initial_guesses`; the best converged solution and whether optima differ.

    With ``screen`` (a cheaper :class:`DirectCollocation` of the same problem, e.g. trapezoidal), the starts run on
    it and each distinct local optimum found is then polished on ``ocp`` from the screened trajectory.

    Parameters
    ----------
    ocp : DirectCollocation
        The transcription of the final solves.
    s0 : array_like
        Initial plant state, shape ``(n,)``.
    riccati : PeriodicRiccatiSolution or None, optional
        For the linear closed-loop guesses (None: free motion and the constant state only).
    guesses : dict or None, optional
        ``{label: guess}`` to start from instead of :func:`initial_guesses`.
    screen : DirectCollocation or None, optional
        A cheaper transcription for the starts.
    rel_tol : float, optional
        Relative cost difference beyond which two optima count as distinct.

    Returns
    -------
    MultiStartResult
        The solutions, the failures and the best solution.

    Raises
    ------
    IpoptError
        IPOPT failed from every guess.
    """
    stage = screen if screen is not None else ocp
    guesses = guesses if guesses is not None else initial_guesses(stage, s0, riccati)
    sols, fails = [], []
    for label, g in guesses.items():
        try:
            sols.append(stage.solve(s0, g, label=label))
        except IpoptError as exc:
            fails.append((label, str(exc)))
    if screen is not None and sols:
        polished, seen = [], []
        for sol in sorted(sols, key=lambda v: v.cost):
            match = next((p for c, p in seen if abs(sol.cost - c) <= rel_tol * max(1e-300, abs(c))), None)
            if match is None:
                try:
                    match = ocp.solve(s0, (sol.t, sol.s, sol.u), label=sol.guess)
                except IpoptError as exc:
                    fails.append((sol.guess, f"polishing: {exc}"))
                    continue
                seen.append((sol.cost, match))
            polished.append(OCPSolution(**{**match.__dict__, "guess": sol.guess}))
        sols = polished
    if not sols:
        raise IpoptError("IPOPT failed from every initial guess: " + "; ".join(f"{l}: {m}" for l, m in fails),
                         "all failed", -1)
    costs = np.array([s.cost for s in sols])
    best = sols[int(np.argmin(costs))]
    spread = float((costs.max() - costs.min()) / max(1e-300, abs(best.cost)))
    return MultiStartResult(best, tuple(sols), tuple(fails), spread > rel_tol, spread)


@dataclass(frozen=True, kw_only=True)
class OCPSettings:
    """How an optimal cost is computed by direct collocation: the transcription, the horizon and the multi-start.

    Attributes
    ----------
    scheme : str
        One of ``SCHEMES`` for the final solve.
    knots : int
        Knot points (the paper: 1000).
    horizon : float
        Time horizon (the paper: 10 s).
    terminal_cost : bool
        Add the PRE terminal cost ``1/2 xa^T P xa`` (an approximation of the infinite-horizon cost-to-go).
    tol, max_iter : float, int
        IPOPT's tolerance and iteration limit of the final solve.
    screen_scheme : str or None
        A cheaper scheme on which the multi-start runs before polishing each distinct optimum (``None``: none).
    screen_max_iter : int
        IPOPT's iteration limit on the screen.
    screen_divergence : float or None
        On the screen, a start is abandoned once its largest constraint multiplier exceeds this factor times its
        value after the first iteration, floored at 1, for two iterations in a row (:class:`DirectCollocation`'s
        ``divergence``). None: never.
    screen_violation : float or None
        On the screen, a start is abandoned once its largest constraint violation exceeds this for two iterations in
        a row after the starting point (:class:`DirectCollocation`'s ``violation``). None: never.
    guesses : tuple of str or None
        Labels of :func:`initial_guesses` to start from (``None``: all of them).
    """

    scheme: str = "hermite-simpson"
    knots: int = 1000
    horizon: float = 10.0
    terminal_cost: bool = True
    tol: float = 1e-9
    max_iter: int = 150
    screen_scheme: str | None = "trapezoidal"
    screen_max_iter: int = 100
    screen_divergence: float | None = None
    screen_violation: float | None = None
    guesses: tuple | None = None


#: Built NLPs, keyed by the identity of the plant and of the PRE solution of the terminal cost (also for the problem
#: without it, which is the same NLP with the weight 0) and the transcription's settings; the objects are kept with
#: them so that an id is not reused while its entry lives. Bounded: the oldest entries go first.
_SOLVERS: OrderedDict = OrderedDict()
_SOLVER_CACHE_SIZE = 48


def _transcription(plant: Plant, terminal, scheme: str, knots: int, horizon: float, tol: float,
                   max_iter: int, divergence: float | None = None, violation: float | None = None
                   ) -> DirectCollocation:
    """One cached :class:`DirectCollocation` (built once per process and configuration)."""
    key = (id(plant), id(terminal), scheme, knots, horizon, tol, max_iter, divergence, violation)
    if key in _SOLVERS:
        _SOLVERS.move_to_end(key)
        return _SOLVERS[key][2]
    ocp = DirectCollocation(plant, scheme=scheme, knots=knots, horizon=horizon, terminal=terminal, tol=tol,
                            max_iter=max_iter, divergence=divergence, violation=violation)
    _SOLVERS[key] = (plant, terminal, ocp)
    while len(_SOLVERS) > _SOLVER_CACHE_SIZE:
        _SOLVERS.popitem(last=False)
    return ocp


def collocation_solvers(plant: Plant, riccati, settings: OCPSettings = OCPSettings()) -> tuple:
    """The (cached) :class:`DirectCollocation` of ``settings`` and its screen (or ``None``): the one place that builds them.

    Building an NLP takes longer than most solves, so each transcription is built once per process (settings
    that differ only in the multi-start share their NLPs).

    Parameters
    ----------
    plant : Plant
        Dynamics and cost.
    riccati : PeriodicRiccatiSolution
        For the terminal cost (if ``settings.terminal_cost``).
    settings : OCPSettings, optional
        The transcription, horizon and screen.

    Returns
    -------
    tuple
        ``(ocp, screen)``: the final transcription and the screen (None without ``settings.screen_scheme``).

    Raises
    ------
    ValueError
        An unknown scheme or fewer than 3 knots in ``settings``.
    """
    def built(scheme, max_iter, divergence=None, violation=None):
        # with a PRE solution, the problem without the terminal cost shares its NLP
        ocp = _transcription(plant, riccati, scheme, settings.knots, settings.horizon, settings.tol, max_iter,
                             divergence, violation)
        return ocp if settings.terminal_cost or riccati is None else ocp.without_terminal_cost()

    screen = None if settings.screen_scheme is None else built(settings.screen_scheme, settings.screen_max_iter,
                                                               settings.screen_divergence, settings.screen_violation)
    return built(settings.scheme, settings.max_iter), screen


def optimal_cost(plant: Plant, riccati, s0, settings: OCPSettings = OCPSettings()) -> MultiStartResult:
    """The optimal cost from ``s0`` by multi-start direct collocation as configured by ``settings``.

    Parameters
    ----------
    plant : Plant
        Dynamics and cost.
    riccati : PeriodicRiccatiSolution
        The stabilizing PRE solution (initial guesses and the terminal cost).
    s0 : array_like
        Initial plant state.
    settings : OCPSettings, optional
        Transcription, horizon and multi-start.

    Returns
    -------
    MultiStartResult
        The best converged solution and whether the starts reached different optima.

    Raises
    ------
    IpoptError
        IPOPT failed from every start.
    """
    ocp, screen = collocation_solvers(plant, riccati, settings)
    stage = screen if screen is not None else ocp
    guesses = initial_guesses(stage, s0, riccati, labels=settings.guesses)
    return multistart(ocp, s0, riccati, guesses=guesses, screen=screen)
