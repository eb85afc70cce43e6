"""Tables 1 and 2 of the paper (Section 6), regenerated: optimal cost, linear PRE controller cost and their ratio.

Every row is computed under two settings:

* ``stated``: what the paper states. Table 1: the mass-spring ``z``-dynamics with the stated coordinates
  (``x1 = |z|^2/2 - 1``), ``Q = 2``, ``R = 1``, the printed initial states; Table 2: the polar satellite model,
  ``Q = diag(1/10, 0)``, ``R = 1``. ``J_opt`` is the infinite-horizon optimum. Table 1: direct collocation
  (Hermite-Simpson, 1000 knots, 10 s) with the terminal cost ``1/2 xa^T P xa`` of eq. (11) [p1Riccati]'s stabilizing
  solution (multi-start; the cost has converged at 10 s, ``J_opt_10s`` is the plain 10-s problem of Section 6.1).
  Table 2: the 10-s problem is *not* converged (the quadratic terminal cost underestimates the remaining cost by
  0.2-1 %), so the optimum is continued to longer horizons by shooting on the Hamiltonian system (eq.
  (7) [hamiltoniansys]) with ``p(T)`` on the linear stable fibre, and certified as an infinite-horizon value
  (:func:`~orbitlib.control.certificate.certified_optimum`; the plain 10-s problem is solved under the reproducing
  weights only, see :class:`TableSetting`'s ``plain_10s``). ``J_linear`` is the PRE controller
  ``u = -1/2 R^{-1} ga^T P xa`` in closed loop on the plant, integrated until its cost has converged.
* ``reproducing``: the setting that the errata search found behind the printed numbers. Table 1 (errata entry E6,
  "sampled data, exact circle states"): the initial states exactly on the circles ``|z| = 10`` and ``0.5`` at the
  printed angles; ``J_nonlinear`` the optimum over inputs held constant on the 1000-knot grid (999 intervals of
  10/999 s); ``J_linear`` the *printed* model's PRE controller with the plant's sign of ``ga``, run as a sampled-
  data controller (zero-order hold at 10/999 s, exact cost integral); both costs times ``1000/999``. Table 2
  (errata entry E7): ``Q = diag(1/5, 0)``, ``R = 1/4`` (they also reproduce the printed ``P`` and Fig. 5), the
  certified infinite-horizon optimum, and ``J_linear`` integrated as the paper did, by MATLAB's ``ode45`` at its
  default tolerances with ``trapz`` over its output (:mod:`orbitlib.paper.ode45`).

Rows run in parallel (``n_jobs``, ``backend``, ``scheduler``: :func:`orbitlib.tools.parallel.parallel_map`) and are
cached on disk (:mod:`orbitlib.tools.cache`).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field, fields
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Callable

import numpy as np

from ..control.certificate import HorizonCertificate, certified_optimum
from ..control.collocation import OCPSettings, collocation_solvers, optimal_cost
from ..control.simulate import converged_feedback_cost, simulate_feedback
from ..core.expressions import numeric_caller
from ..core.hamiltonian import hamiltonian_system
from ..core.linearization import linearize
from ..core.riccati import solve_periodic_riccati
from ..errors import IntegrationError, InvalidSettingsError, IpoptError, ShootingError
from ..tools.cache import cached_call, code_version, is_cached
from . import systems
from .ode45 import Ode45Options, ode45_many, trapz_cost

__all__ = ["TABLES", "SETTINGS", "TABLE_OCP", "TABLE_OCP_10S", "TABLE1_SAMPLED_OCP", "TableInput", "TableSetting",
           "TableSetup", "SampledData", "Ode45Cost", "table_inputs",
           "setup", "initial_state", "exact_circle_state", "ode45_closed_loop", "ode45_closed_loops",
           "ode45_linear_cost",
           "ode45_rounding_range", "SettingResult", "TableRow", "solve_row",
           "compute_table", "compute_tables", "write_tables"]

#: table id -> (file name, caption)
TABLES = {
    "t1": ("table1_mass_spring.csv", "Table 1: mass-spring energy control"),
    "t2": ("table2_satellite.csv", "Table 2: satellite orbit transfer"),
}

#: table id -> setting -> description
SETTINGS = {
    "t1": {"stated": "z-dynamics, x1 = |z|^2/2 - 1, Q = 2, R = 1, printed states; PRE controller of that model",
           "reproducing": "E6 sampled data: exact circle states; optimum over inputs held constant on the 1000-knot "
                          "grid; printed model's PRE controller (plant's sign of ga) with zero-order hold 10/999 s; "
                          "costs x 1000/999"},
    "t2": {"stated": "polar model, Q = diag(1/10, 0), R = 1 (as stated); certified infinite-horizon optimum",
           "reproducing": "E7: polar model, Q = diag(1/5, 0), R = 1/4; certified infinite-horizon optimum; J_lin by "
                          "MATLAB's ode45 (default tolerances) on (x1, x2) and trapz over its output"},
}


@dataclass(frozen=True)
class TableInput:
    """One row's printed initial state ``(a, b)``: ``z`` for Table 1, ``(x1, x2)`` for Table 2."""

    table: str
    row: int
    a: float
    b: float
    meaning: str
    rounding: tuple = (0.0, 0.0)


def _half_unit(text: str) -> float:
    """Half a unit of the last printed digit of a decimal number; 0 for an integer (read as exact)."""
    return 0.5 * 10.0 ** -len(text.split(".")[1]) if "." in text else 0.0


def table_inputs(table: str) -> list[TableInput]:
    """The printed initial states of ``table`` (``orbitlib/paper/data/table_inputs.csv``) and their rounding.

    Parameters
    ----------
    table : str
        ``"t1"`` or ``"t2"``.

    Returns
    -------
    list of TableInput
        The table's rows in file order, each with the half-units of its printed digits as ``rounding``.
    """
    text = resources.files("orbitlib.paper").joinpath("data/table_inputs.csv").read_text()
    return [TableInput(r["table"], int(r["row"]), float(r["x1"]), float(r["x2"]), r["meaning"],
                       (_half_unit(r["x1"]), _half_unit(r["x2"])))
            for r in csv.DictReader(text.splitlines()) if r["table"] == table]


#: The optimal control problem of the tables ("direct collocation with 1000 knot points over 10 s", Section 6.1)
#: with Hermite-Simpson, the PRE terminal cost (the infinite-horizon approximation) and a trapezoidal screen of at
#: most 50 IPOPT iterations per start. Measured over the 140 screened starts of both tables (60 of Table 1, whose
#: settings share them, and 80 of Table 2) with 100 iterations:
#: every local optimum is reached by some start within 23 iterations, the successful starts take at most 46 but two
#: (89 and 91, reaching optima that other starts reach too), and 27 starts fail, at 0.5 s each (at 500 iterations
#: all but one still fail). With 50, Table 2 takes 17 % less time and one start fewer converges in two rows: E7 row 1
#: is then reached by one start only, so its multi-start is not ``verified`` (its optimum is certified by shooting).
#: Most failing starts diverge: in 27 of the 29 the largest constraint multiplier grows to 2e4-1e18 times its value
#: after the first iteration, while no successful start's grows beyond 80 times. The screen therefore abandons a start
#: at a growth of 1e4 (``screen_divergence``): it caught 27 after 5 to 47 iterations instead of 50 when introduced
#: (now 25, after 6 to 49: 647 iterations instead of 1450 for all 29). Every table value and start count is unchanged
#: (compared field by field against the unguarded screen), and both tables take 0.80-0.87 of their time. Most failing
#: starts leave the dynamics before their multipliers grow: in 27 of the 29 the largest collocation defect ``max |g|``
#: exceeds 10 for two iterations in a row (at iterations 3 to 37, peaking at 16-75), while no successful start's
#: exceeds 2.3 for two in a row (all 111). The screen also abandons a start there (``screen_violation``): the 29 then
#: end after 329 iterations instead of 647, every successful start takes the same iterations to the same cost, every
#: table value and start count is again unchanged, and both tables take 0.93-0.95 of the time they take with the
#: multiplier guard alone.
TABLE_OCP = OCPSettings(scheme="hermite-simpson", knots=1000, horizon=10.0, screen_max_iter=50, screen_divergence=1e4,
                        screen_violation=10.0)
#: The plain 10-s problem of Section 6.1 (no terminal cost), warm-started from the solution of :data:`TABLE_OCP`.
TABLE_OCP_10S = OCPSettings(scheme="hermite-simpson", knots=1000, horizon=10.0, terminal_cost=False, screen_scheme=None)
#: The optimal control problem of E6, with inputs held constant on the 1000 knots (999 intervals of 10/999 s), the dynamics and the cost integrated by
#: RK4 (two steps) inside each interval, the same terminal cost; warm-started from the Hermite-Simpson optima.
TABLE1_SAMPLED_OCP = OCPSettings(scheme="piecewise-constant", knots=1000, horizon=10.0, screen_scheme=None,
                                 max_iter=500)


@dataclass(frozen=True)
class SampledData:
    """Table 1's reproducing computation (errata E6): inputs held on the knot grid, a sampled-data linear controller.

    Attributes
    ----------
    ocp : OCPSettings
        The optimal control problem over piecewise-constant inputs.
    sample_time : float
        Zero-order hold of the linear controller (the knot spacing 10/999 s).
    horizon : float
        Length of the sampled-data simulation (its cost has converged long before: the 10-s value is the same).
    """

    ocp: OCPSettings = TABLE1_SAMPLED_OCP
    sample_time: float = 10.0 / 999.0
    horizon: float = 20.0


@dataclass(frozen=True)
class Ode45Cost:
    """Table 2's reproducing ``J_linear`` (errata E7): ``ode45`` on ``(x1, x2)`` over ``[0, horizon]``, ``trapz``.

    Any ``horizon >= 25`` s gives the same value to 2e-7 (``ode45``'s largest step is a tenth of the span).
    """

    options: Ode45Options = Ode45Options()
    horizon: float = 50.0


@dataclass(frozen=True, kw_only=True)
class SettingResult:
    """One row of Table 1 or 2 under one setting (stated or reproducing): the optimum, the linear cost, their ratio.

    ``J_opt`` is the infinite-horizon optimal cost (Problem 1 with eq. (5) [cost_new_coordinates]; multi-start
    collocation, certified by :func:`~orbitlib.control.certificate.certified_optimum` for Table 2), ``J_linear`` the cost of the linear PRE
    feedback in closed loop, ``ratio = J_opt / J_linear`` and ``ratio_global`` the same with the best local optimum.
    The diagnostics are ``None`` where they do not apply (e.g. the certificate for Table 1); an ``error...`` field
    holds the message of a computation that failed (its cost is then ``NaN`` or ``inf``).
    """

    J_opt: float
    J_linear: float
    ratio: float
    ratio_global: float
    J_opt_best: float | None = None
    distinct_optima: bool | None = None
    verified: bool | None = None
    local_optima: list | None = None
    starts: int | None = None
    failed_starts: int | None = None
    solve_time: float | None = None
    start: str | None = None
    J_opt_10s: float | None = None
    J_opt_terminal_10s: float | None = None
    horizon_certified: float | None = None
    truncation_bound: float | None = None
    J_opt_upper: float | None = None
    certificate: list | None = None
    stabilised: bool | None = None
    linear_horizon: float | None = None
    linear_final_distance: float | None = None
    J_linear_exact: float | None = None
    ode45_steps: int | None = None
    J_linear_rounding_range: tuple | None = None
    error: str | None = None
    error_10s: str | None = None
    error_certificate: str | None = None
    error_linear: str | None = None

    def as_dict(self) -> dict:
        """The fields that apply (``None`` ones left out), as the columns of :func:`compute_table`'s frames.

        Returns
        -------
        dict
            Field name -> value.
        """
        return {f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) is not None}


@dataclass(frozen=True)
class TableRow:
    """One row of Table 1 or 2: the printed state ``(a, b)`` and the results under both settings (:func:`solve_row`)."""

    row: int
    a: float
    b: float
    stated: SettingResult
    reproducing: SettingResult

    def setting(self, name: str) -> SettingResult:
        """The result under ``"stated"`` or ``"reproducing"``.

        Parameters
        ----------
        name : str
            ``"stated"`` or ``"reproducing"``.

        Returns
        -------
        SettingResult
            The row's result under that setting.

        Raises
        ------
        InvalidSettingsError
            If ``name`` is neither.
        """
        if name not in ("stated", "reproducing"):
            raise InvalidSettingsError(f"setting must be 'stated' or 'reproducing', got {name!r}")
        return getattr(self, name)


@dataclass(frozen=True, kw_only=True)
class TableSetting:
    """One setting of a table: the plant, its PRE solution, the linear controller and how the costs are computed.

    Attributes
    ----------
    name, description : str
        ``"stated"`` or ``"reproducing"`` and what it is.
    plant : Plant
        Dynamics and cost of the optimal control problem.
    riccati : PeriodicRiccatiSolution
        The PRE solution of the plant's problem (guesses, terminal cost).
    feedback : callable
        The linear controller as a CasADi expression of the plant state.
    factor : float
        A factor applied to both printed costs (``1000/999`` in Table 1's reproducing setting).
    start : str or None
        The multi-start label whose optimum the printed ``J_nonlinear`` follows (``None``: the best one).
    sampled : SampledData or None
        Table 1's E6 computation (exact circle states, inputs on the knot grid, zero-order hold).
    linear_ode45 : Ode45Cost or None
        Compute ``J_linear`` as MATLAB's ``ode45`` + ``trapz`` would (Table 2, E7).
    certificate : ~orbitlib.control.certificate.HorizonCertificate or None
        Certify the optimum as an infinite-horizon value by longer horizons (Table 2).
    plain_10s : bool
        Also solve the paper's literal problem, 10 s without a terminal cost (:data:`TABLE_OCP_10S`), warm-started
        at the optimum: ``J_opt_10s``. Table 1's stated setting (where the terminal cost changes the 10-s optimum by
        1e-10 to 3e-8, notebook 09) and Table 2's reproducing one (where it shows that the printed numbers are not
        the literal 10-s values, errata E7) do. The others do not: nothing reads Table 1's E6 value (its optimum is
        the sampled-data one), and under Table 2's stated weights it reproduces no printed number, while from the
        terminal-cost optimum IPOPT took 6 to 114 iterations (5 s of the 31 s of both tables in one process) and
        did not converge in 150 in row 7.
    erratum : str or None
        The errata entry that documents this setting (``"E6"``, ``"E7"``).
    """

    name: str
    description: str
    plant: object = field(repr=False)
    riccati: object = field(repr=False)
    feedback: Callable = field(repr=False)
    factor: float = 1.0
    start: str | None = None
    sampled: SampledData | None = None
    linear_ode45: Ode45Cost | None = None
    certificate: HorizonCertificate | None = None
    plain_10s: bool = True
    erratum: str | None = None


@dataclass(frozen=True, kw_only=True)
class TableSetup:
    """Both settings of a table."""

    stated: TableSetting
    reproducing: TableSetting

    def settings(self) -> tuple:
        """``(stated, reproducing)``.

        Returns
        -------
        tuple of TableSetting
            Both settings, the stated one first.
        """
        return self.stated, self.reproducing


def _pre(problem):
    return solve_periodic_riccati(linearize(hamiltonian_system(problem)).periodic_lq())


#: Table 2's horizon sequences of the certificate: the stated weights make the closed loop decay slowly (``|xa|``
#: is still 1e-2 at 40 s), the reproducing ones four times faster.
T2_HORIZONS = {"stated": (40.0, 80.0, 160.0), "reproducing": (20.0, 40.0, 80.0)}


@lru_cache(maxsize=None)
def setup(table: str) -> TableSetup:
    """Plants, PRE solutions and linear feedback laws of both settings of ``table`` (once per process)."""
    if table == "t1":
        plant = systems.mass_spring_plant("derived")
        ric = _pre(plant.problem)
        ric_printed = _pre(systems.mass_spring_problem("printed"))
        stated = TableSetting(name="stated", description=SETTINGS["t1"]["stated"], plant=plant, riccati=ric,
                              feedback=lambda s: plant.feedback_expr(s, ric))
        reproducing = TableSetting(name="reproducing", description=SETTINGS["t1"]["reproducing"], plant=plant,
                                   riccati=ric, feedback=lambda s: -plant.feedback_expr(s, ric_printed),
                                   factor=1000.0 / 999.0, start="linear closed loop", sampled=SampledData(),
                                   plain_10s=False, erratum="E6")
        return TableSetup(stated=stated, reproducing=reproducing)
    if table == "t2":
        plant = systems.satellite_plant()
        plant_r = plant.with_problem(plant.problem.with_cost(Q=np.diag([0.2, 0.0]), R=[[0.25]]))
        out = {}
        for key, pl in (("stated", plant), ("reproducing", plant_r)):
            ric = _pre(pl.problem)
            out[key] = TableSetting(name=key, description=SETTINGS["t2"][key], plant=pl, riccati=ric,
                                    feedback=(lambda p, r: (lambda s: p.feedback_expr(s, r)))(pl, ric),
                                    certificate=HorizonCertificate(horizons=T2_HORIZONS[key]),
                                    linear_ode45=Ode45Cost() if key == "reproducing" else None,
                                    plain_10s=key == "reproducing",
                                    erratum="E7" if key == "reproducing" else None)
        return TableSetup(**out)
    raise InvalidSettingsError(f"unknown table {table!r}: 't1' or 't2'")


def initial_state(table: str, inp: TableInput, plant) -> np.ndarray:
    """The plant state of a printed initial condition.

    Parameters
    ----------
    table : str
        ``"t1"`` (the printed state is ``z`` itself) or ``"t2"`` (it is ``(x1, x2)``, taken at ``x0 = 0``).
    inp : TableInput
        The printed row.
    plant : Plant
        The table's plant (unused for ``"t1"``).

    Returns
    -------
    numpy.ndarray
        The state ``s`` of the plant.
    """
    if table == "t1":
        return np.array([inp.a, inp.b])
    return plant.state_from_x([0.0, inp.a, inp.b])


def exact_circle_state(inp: TableInput) -> np.ndarray:
    """Table 1's state exactly on its circle: radius ``|z|`` to two significant digits, angle to a multiple of 30 deg.

    The printed states (``8.66``, ``0.433``, ...) are these rounded; :class:`~orbitlib.errors.InvalidSettingsError`
    if the printed state is not the rounding of the exact one to its printed digits.

    Parameters
    ----------
    inp : TableInput
        A row of Table 1.

    Returns
    -------
    numpy.ndarray
        The exact state ``z``, shape ``(2,)``.

    Raises
    ------
    InvalidSettingsError
        If the printed state is not the rounding of a state on such a circle.
    """
    z = np.array([inp.a, inp.b])
    radius = float(f"{np.hypot(*z):.2g}")
    angle = np.radians(30.0 * round(np.degrees(np.arctan2(z[1], z[0])) / 30.0))
    exact = radius * np.array([np.cos(angle), np.sin(angle)])
    if np.max(np.abs(exact - z)) > 5e-4 * max(1.0, radius / 10.0) + 1e-12:
        raise InvalidSettingsError(f"Table 1 row {inp.row}: {z} is not a rounded state on a circle")
    return exact


# --- the infinite-horizon certificate ------------------------------------------------------------------
# --- the linear controller -----------------------------------------------------------------------------
def _closed_loop_fn(S: TableSetting):
    import casadi as ca

    problem = S.plant.problem
    sys = problem.system
    x = ca.SX.sym("x", sys.n)
    u = -ca.mtimes([S.riccati.lq.input_gain(x[0]), S.riccati.interpolant.casadi(x[0]), x[1:]])
    xdot = sys.drift_fn(x) + ca.mtimes(sys.input_fn(x), u)
    L = 0.5 * ca.mtimes([x[1:].T, problem.Q_expr(x[0]), x[1:]]) + ca.mtimes([u.T, ca.DM(problem.R), u])
    return ca.Function("closed_loop", [x], [xdot[1:], L, u])


def ode45_closed_loop(S: TableSetting, xa0) -> tuple:
    """The linear closed loop by MATLAB's ``ode45`` (defaults) from ``xa0``: ``(Ode45Result, running cost, u)``.

    Integrates only ``xa = (x1, x2)`` under ``u = -1/2 R^{-1} ga^T P xa``, with ``x0 = t``: the satellite's
    ``xa``-dynamics, ``ga`` and ``P`` do not depend on ``x0``. The running cost is that of eq.
    (5) [cost_new_coordinates].

    Parameters
    ----------
    S : TableSetting
        A setting with ``linear_ode45`` (:class:`Ode45Cost`: horizon and ``ode45`` options).
    xa0 : array_like
        The initial ``xa = (x1, x2)``.

    Returns
    -------
    tuple
        ``(result, running_cost, u)``: the :class:`~orbitlib.paper.ode45.Ode45Result` and the running cost and
        input at its output times (numpy.ndarray).

    Raises
    ------
    IntegrationError
        If ``ode45``'s step size falls below its ``hmin``.
    """
    return ode45_closed_loops(S, [xa0])[0]


def ode45_closed_loops(S: TableSetting, states) -> list[tuple]:
    """:func:`ode45_closed_loop` from each of several ``xa0`` at once.

    :func:`~orbitlib.paper.ode45.ode45_many` gives each run its own steps, as one run alone would take them, and
    evaluates the closed loop of all runs by one mapped call per stage: 2.9x faster than one run after the other for
    the 21 states of a rounding box.

    Parameters
    ----------
    S : TableSetting
        A setting with ``linear_ode45`` (:class:`Ode45Cost`: horizon and ``ode45`` options).
    states : array_like
        The initial ``xa = (x1, x2)``, shape ``(K, 2)``.

    Returns
    -------
    list of tuple
        For each state ``(result, running_cost, u)`` as :func:`ode45_closed_loop` returns it.

    Raises
    ------
    IntegrationError
        If ``ode45``'s step size falls below its ``hmin`` in some run.
    """
    states = np.atleast_2d(np.asarray(states, dtype=float))
    fn = _closed_loop_fn(S)
    K = states.shape[0]
    xdot = numeric_caller(fn.slice("closed_loop_rhs", [0], [0]).map(K))  # column k: (t_k, xa_k)
    rhs = lambda t, Y: xdot(np.column_stack([t, Y]).reshape(-1)).reshape(K, -1)  # noqa: E731
    out = []
    for res in ode45_many(rhs, [0.0, S.linear_ode45.horizon], states, S.linear_ode45.options):
        _, running, u = fn.map(res.t.size)(np.column_stack([res.t, res.y]).T)  # all output points in one call
        out.append((res, np.array(running, dtype=float).reshape(-1), np.array(u, dtype=float).reshape(-1)))
    return out


def ode45_linear_cost(S: TableSetting, xa0) -> tuple[float, int]:
    """``J_linear`` as MATLAB's ``ode45`` (defaults) + ``trapz`` give it: ``(cost, steps)`` (errata E7).

    Parameters
    ----------
    S : TableSetting
        A setting with ``linear_ode45`` (:class:`Ode45Cost`).
    xa0 : array_like
        The initial ``xa = (x1, x2)``.

    Returns
    -------
    tuple
        ``(cost, steps)``: the trapezoidal cost over ``ode45``'s output (float) and its number of steps (int).

    Raises
    ------
    IntegrationError
        If ``ode45``'s step size falls below its ``hmin``.
    """
    res, running, _ = ode45_closed_loop(S, xa0)
    return trapz_cost(res.t, running), res.steps


def ode45_rounding_range(S: TableSetting, xa0, rounding, samples: int = 21) -> tuple[float, float]:
    """``(min, max)`` of :func:`ode45_linear_cost` over the rounding box of a printed state (``rounding``: half-widths).

    ``ode45``'s step sequence, hence its error, changes with the state, so a printed ``J_linear`` computed from the
    unrounded state may differ from the value at the rounded one by more than the printed precision.

    Parameters
    ----------
    S : TableSetting
        A setting with ``linear_ode45`` (:class:`Ode45Cost`).
    xa0 : array_like
        The printed ``xa = (x1, x2)``.
    rounding : tuple of float
        Half-widths of the box per coordinate (``TableInput.rounding``); a coordinate with 0 is not varied.
    samples : int, optional
        Points per coordinate on ``[-half, half]`` (one coordinate varied at a time).

    Returns
    -------
    tuple of float
        ``(min, max)`` of the cost.

    Raises
    ------
    IntegrationError
        If ``ode45``'s step size falls below its ``hmin``.
    """
    xa0 = np.asarray(xa0, dtype=float)
    states = []
    for k, half in enumerate(rounding):
        for d in np.linspace(-half, half, samples if half > 0 else 1):
            x = xa0.copy()
            x[k] += d
            states.append(x)
    values = [trapz_cost(res.t, running) for res, running, _ in ode45_closed_loops(S, states)]
    return float(min(values)), float(max(values))


def _linear(S: TableSetting, s0: np.ndarray, rounding=(0.0, 0.0)) -> dict:
    f = S.factor
    try:
        if S.sampled is not None:
            lin = simulate_feedback(S.plant, S.feedback, s0, S.sampled.horizon, sample_time=S.sampled.sample_time)
        else:
            lin = converged_feedback_cost(S.plant, S.feedback, s0, max_horizon=640.0)
    except IntegrationError as exc:
        return {"J_linear": np.inf, "stabilised": False, "error_linear": str(exc)}
    out = {"J_linear": f * lin.cost, "linear_horizon": lin.horizon, "linear_final_distance": lin.final_distance,
           "stabilised": bool(lin.final_distance < 1e-3)}
    if S.linear_ode45 is not None:
        xa0 = S.plant.to_x(s0)[1:]
        cost, steps = ode45_linear_cost(S, xa0)
        lo, hi = ode45_rounding_range(S, xa0, rounding)
        out.update(J_linear=f * cost, J_linear_exact=f * lin.cost, ode45_steps=steps,
                   J_linear_rounding_range=(f * lo, f * hi))
    return out


# --- the optimum -----------------------------------------------------------------------------------------
def _sampled_optima(S: TableSetting, s0: np.ndarray, ms, chosen) -> dict:
    """E6: the optimum over inputs held on the knot grid from the exact state, warm-started at the chosen and the best
    Hermite-Simpson optimum."""
    ocp, _ = collocation_solvers(S.plant, S.riccati, S.sampled.ocp)
    out = {}
    for key, sol in (("J_opt", chosen), ("J_opt_best", ms.best)):
        out[key] = S.factor * ocp.solve(s0, (sol.t, sol.s, sol.u), label=sol.guess).cost
    out["J_opt_best"] = min(out["J_opt_best"], out["J_opt"])
    return out


def _optimum(S: TableSetting, s0: np.ndarray, s_opt: np.ndarray, shared=None) -> dict:
    f = S.factor
    try:
        ms = shared if shared is not None else optimal_cost(S.plant, S.riccati, s0, TABLE_OCP)
    except IpoptError as exc:
        return {"J_opt": np.nan, "error": str(exc)}
    sols = {s.guess: s for s in ms.solutions}
    chosen = sols.get(S.start, ms.best) if S.start else ms.best
    out = {"J_opt": f * chosen.cost, "J_opt_best": f * ms.best.cost, "distinct_optima": bool(ms.distinct_optima),
           "verified": bool(ms.verified), "local_optima": sorted({round(f * s.cost, 6) for s in ms.solutions}),
           "starts": len(ms.solutions), "failed_starts": len(ms.failures),
           "solve_time": float(np.median([s.solve_time for s in ms.solutions])), "start": chosen.guess,
           "_multistart": ms}
    try:
        if S.plain_10s:
            ocp10, _ = collocation_solvers(S.plant, S.riccati, TABLE_OCP_10S)
            out["J_opt_10s"] = f * ocp10.solve(s0, chosen.w, label="warm start from the terminal-cost problem").cost
    except IpoptError as exc:  # the plain 10-s problem is only reported alongside
        out.update(J_opt_10s=np.nan, error_10s=str(exc))
    if S.sampled is not None:
        try:
            out.update(_sampled_optima(S, s_opt, ms, chosen))
        except IpoptError as exc:
            out.update(J_opt=np.nan, error=f"E6 optimum: {exc}")
    if S.certificate is not None:
        out["J_opt_terminal_10s"] = f * chosen.cost
        try:
            c = certified_optimum(S.plant, S.riccati, chosen, S.certificate)
            out.update(J_opt=f * c.value, J_opt_best=f * c.value, horizon_certified=c.horizon,
                       truncation_bound=c.bound, J_opt_upper=f * c.upper,
                       certificate=[list(h) for h in c.history])
        except (ShootingError, IntegrationError) as exc:
            out.update(horizon_certified=np.nan, truncation_bound=np.inf, error_certificate=str(exc))
    return out


def _solve_setting(S: TableSetting, s0: np.ndarray, s_exact: np.ndarray, shared=None,
                   rounding=(0.0, 0.0)) -> tuple[SettingResult, object]:
    """One setting's row and the multi-start collocation result behind it (Table 1 shares it between settings)."""
    s_use = s_exact if S.sampled is not None else s0
    out = _optimum(S, s0, s_use, shared)
    out.update(_linear(S, s_use, rounding))
    out["ratio"] = out["J_opt"] / out["J_linear"]
    out["ratio_global"] = out.get("J_opt_best", out["J_opt"]) / out["J_linear"]
    multistart = out.pop("_multistart", None)
    return SettingResult(**out), multistart


def _solve_row(table: str, row: int, version: str) -> TableRow:
    inp = next(i for i in table_inputs(table) if i.row == row)
    settings = setup(table)
    s0 = initial_state(table, inp, settings.stated.plant)
    s_exact = exact_circle_state(inp) if table == "t1" else s0
    stated, ms = _solve_setting(settings.stated, s0, s_exact)
    shared = ms if table == "t1" else None  # Table 1: the same optimal control problem
    reproducing, _ = _solve_setting(settings.reproducing, s0, s_exact, shared, inp.rounding)
    return TableRow(row, inp.a, inp.b, stated, reproducing)


def solve_row(table: str, row: int) -> TableRow:
    """One row of a table under both settings (cached on disk, keyed by the code version).

    Parameters
    ----------
    table : str
        ``"t1"`` or ``"t2"``.
    row : int
        The row number (``TableInput.row``).

    Returns
    -------
    TableRow
        The printed state ``a``, ``b`` and the row's :class:`SettingResult` under ``stated`` and ``reproducing``
        (``J_opt``, ``J_linear``, ``ratio``, ``ratio_global``, diagnostics; an ``error...`` field where a
        computation failed).
    """
    return cached_call(_solve_row, table, row, code_version(__name__))


def compute_table(table: str, *, n_jobs: int = 2, backend: str | None = None, scheduler: str | None = None,
                  progress: bool = True) -> dict:
    """All rows of ``table`` (both settings): ``{"stated": DataFrame, "reproducing": DataFrame}``.

    Parameters
    ----------
    table : str
        ``"t1"`` or ``"t2"``.
    n_jobs, backend, scheduler, progress : optional
        The workers and the progress bar, as in :func:`compute_tables`.

    Returns
    -------
    dict
        ``{"stated": pandas.DataFrame, "reproducing": pandas.DataFrame}`` indexed by row.

    Raises
    ------
    InvalidSettingsError
        An unknown table.
    """
    return compute_tables((table,), n_jobs=n_jobs, backend=backend, scheduler=scheduler, progress=progress)[table]


def compute_tables(tables=tuple(TABLES), *, n_jobs: int = 2, backend: str | None = None,
                   scheduler: str | None = None, progress: bool = True) -> dict:
    """The rows of several tables by one pool of workers: ``{table: {"stated": DataFrame, "reproducing": DataFrame}}``.

    One pool for all rows saves a second start of the workers and the wait for the slowest row of the first table;
    Table 2's rows, several times longer than Table 1's, are handed out first.

    Parameters
    ----------
    tables : sequence of str, optional
        Keys of :data:`TABLES` (default both).
    n_jobs : int, optional
        Worker processes.
    backend, scheduler : str, optional
        A process-based joblib backend or a dask scheduler (:func:`orbitlib.tools.parallel.parallel_map`).
    progress : bool, optional
        Show a progress bar.

    Returns
    -------
    dict
        For each table, ``{"stated": pandas.DataFrame, "reproducing": pandas.DataFrame}`` indexed by row.

    Raises
    ------
    InvalidSettingsError
        No table, or an unknown one.
    """
    import pandas as pd

    from ..tools.parallel import parallel_map

    tables = tuple(tables)
    if not tables:
        raise InvalidSettingsError(f"compute_tables needs at least one table of {sorted(TABLES)}")
    for table in tables:
        if table not in TABLES:
            raise InvalidSettingsError(f"unknown table {table!r}: one of {sorted(TABLES)}")
    order = sorted(tables, key=lambda t: t != "t2")  # the long rows first
    tasks = [(table, i.row) for table in order for i in table_inputs(table)]
    version = code_version(__name__)
    desc = TABLES[tables[0]][1] if len(tables) == 1 else "the paper's tables"
    results = parallel_map(solve_row, tasks, n_jobs=n_jobs, backend=backend, scheduler=scheduler, desc=desc,
                           progress=progress,
                           in_process=lambda t, r: is_cached(_solve_row, t, r, version))  # stored rows load here
    out = {}
    for table in tables:
        rows = [res for (t, _), res in zip(tasks, results) if t == table]
        out[table] = {key: pd.DataFrame([dict(r.setting(key).as_dict(), row=r.row, a=r.a, b=r.b)
                                         for r in rows]).set_index("row") for key in ("stated", "reproducing")}
    return out


def _csv_columns(table: str) -> list[str]:
    cols = ["row", "x1(0)", "x2(0)"]
    for q in ("J_nonlinear", "J_linear", "ratio"):
        cols += [f"{q}_paper", f"{q}_stated", f"rel_err_stated_{q}", f"{q}_reproducing", f"rel_err_reproducing_{q}"]
    cols += ["ratio_global_stated", "ratio_global_reproducing", "distinct_local_optima", "local_optima_stated",
             "linear_stabilises"]
    if table == "t2":
        cols += ["horizon_stated", "truncation_bound_stated", "horizon_reproducing", "truncation_bound_reproducing",
                 "J_nonlinear_10s_terminal_stated"]
    return cols


def _csv_row(table: str, row: int, st, rp, reg) -> list:
    line = [row, st["a"], st["b"]]
    for q, key in (("J_nonlinear", "J_opt"), ("J_linear", "J_linear"), ("ratio", "ratio")):
        paper = reg[f"{table}.r{row:02d}.{q}"].paper_value
        rel = lambda v: abs(v - paper) / abs(paper)  # noqa: E731
        line += [f"{paper:.4f}", f"{st[key]:.8f}", f"{rel(st[key]):.2e}", f"{rp[key]:.8f}", f"{rel(rp[key]):.2e}"]
    line += [f"{st['ratio_global']:.6f}", f"{rp['ratio_global']:.6f}", bool(st["distinct_optima"]),
             ";".join(f"{c:.6f}" for c in st["local_optima"]), bool(st["stabilised"])]
    if table == "t2":
        line += [st["horizon_certified"], f"{st['truncation_bound']:.1e}", rp["horizon_certified"],
                 f"{rp['truncation_bound']:.1e}", f"{st['J_opt_terminal_10s']:.8f}"]
    return line


def write_tables(out_dir: Path, *, n_jobs: int = 2, progress: bool = True) -> list[Path]:
    """Write both tables (printed values, both settings, relative errors, certificates) as CSV into ``out_dir``.

    Parameters
    ----------
    out_dir : path-like
        The folder (created if missing).
    n_jobs : int, optional
        Worker processes (:func:`compute_tables`).
    progress : bool, optional
        Show a progress bar.

    Returns
    -------
    list of pathlib.Path
        The CSV files of Table 1 and Table 2 (:data:`TABLES`).
    """
    from .registry import load_registry

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    reg = {r.id: r for r in load_registry()}
    paths = []
    computed = compute_tables(tuple(TABLES), n_jobs=n_jobs, progress=progress)
    for table, (fname, _caption) in TABLES.items():
        frames = computed[table]
        path = out_dir / fname
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(_csv_columns(table))
            for row in frames["stated"].index:
                w.writerow(_csv_row(table, row, frames["stated"].loc[row], frames["reproducing"].loc[row], reg))
        paths.append(path)
    return paths
