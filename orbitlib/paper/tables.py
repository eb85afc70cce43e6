"""Tables 1 and 2 of the paper (Section 6), regenerated: optimal cost, linear PRE controller cost and their ratio.

Every row is computed under two settings:

* ``stated``: what the paper states. Table 1: the mass-spring ``z``-dynamics with the stated coordinates
  (``x1 = |z|^2/2 - 1``), ``Q = 2``, ``R = 1``; Table 2: the polar satellite model, ``Q = diag(1/10, 0)``,
  ``R = 1``. ``J_opt`` is the infinite-horizon optimum approximated by direct collocation (Hermite-Simpson,
  1000 knots, 10 s) with the terminal cost ``1/2 xa^T P xa`` (multi-start; ``J_opt_10s`` is the plain 10-s
  problem of Section 6.1), ``J_linear`` the PRE controller ``u = -1/2 R^{-1} ga^T P xa`` in closed loop on the
  plant, integrated until its cost has converged.
* ``reproducing``: the setting the errata search found to reproduce the printed numbers. Table 1: the same
  optimum, and the *printed* model's PRE controller with the plant's sign of ``ga``, both costs scaled by
  ``1000/999`` (a cost summed with the step of 1000 knots over 999 intervals, 10/999, over a trajectory with
  step 10/1000). Table 2: ``Q = diag(1/5, 0)``, ``R = 1/4`` (the setting that also reproduces the printed ``P``
  and Fig. 6).

Rows run in parallel (``n_jobs``, ``backend``, ``scheduler``: :func:`orbitlib.tools.parallel.parallel_map`) and are
cached on disk (:mod:`orbitlib.tools.cache`).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Callable

import numpy as np

from ..control.collocation import OCPSettings, collocation_solvers, optimal_cost
from ..control.simulate import converged_feedback_cost
from ..core.hamiltonian import hamiltonian_system
from ..core.linearization import linearize
from ..core.riccati import solve_periodic_riccati
from ..errors import IntegrationError, IpoptError
from ..tools.cache import code_version, memory
from . import systems

__all__ = ["TABLES", "SETTINGS", "TABLE_OCP", "TABLE_OCP_10S", "TableInput", "TableSetting", "TableSetup", "table_inputs",
           "setup", "initial_state", "solve_row", "compute_table", "write_tables"]

#: table id -> (file name, caption)
TABLES = {
    "t1": ("table1_mass_spring.csv", "Table 1: mass-spring energy control"),
    "t2": ("table2_satellite.csv", "Table 2: satellite orbit transfer"),
}

#: table id -> setting -> description
SETTINGS = {
    "t1": {"stated": "z-dynamics, x1 = |z|^2/2 - 1, Q = 2, R = 1; PRE controller of that model",
           "reproducing": "optimum from the linear closed-loop guess; PRE controller of the printed model (plant's "
                          "sign of ga); costs x 1000/999"},
    "t2": {"stated": "polar model, Q = diag(1/10, 0), R = 1 (as stated)",
           "reproducing": "polar model, Q = diag(1/5, 0), R = 1/4 (reproduces the printed P and Fig. 6)"},
}


@dataclass(frozen=True)
class TableInput:
    """One row's printed initial state ``(a, b)``: ``z`` for Table 1, ``(x1, x2)`` for Table 2."""

    table: str
    row: int
    a: float
    b: float
    meaning: str


def table_inputs(table: str) -> list[TableInput]:
    """The printed initial states of ``table`` (``orbitlib/paper/data/table_inputs.csv``)."""
    text = resources.files("orbitlib.paper").joinpath("data/table_inputs.csv").read_text()
    return [TableInput(r["table"], int(r["row"]), float(r["x1"]), float(r["x2"]), r["meaning"])
            for r in csv.DictReader(text.splitlines()) if r["table"] == table]


#: The optimal control problem of the tables ("direct collocation with 1000 knot points over 10 s", Section 6.1)
#: with Hermite-Simpson, the PRE terminal cost (the infinite-horizon approximation) and a trapezoidal screen.
TABLE_OCP = OCPSettings(scheme="hermite-simpson", knots=1000, horizon=10.0)
#: The plain 10-s problem of Section 6.1 (no terminal cost), warm-started from the solution of :data:`TABLE_OCP`.
TABLE_OCP_10S = OCPSettings(scheme="hermite-simpson", knots=1000, horizon=10.0, terminal_cost=False, screen_scheme=None)


@dataclass(frozen=True, kw_only=True)
class TableSetting:
    """One setting of a table: the plant, its PRE solution, the linear controller and how the costs are reported.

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
    """

    name: str
    description: str
    plant: object = field(repr=False)
    riccati: object = field(repr=False)
    feedback: Callable = field(repr=False)
    factor: float = 1.0
    start: str | None = None


@dataclass(frozen=True, kw_only=True)
class TableSetup:
    """Both settings of a table."""

    stated: TableSetting
    reproducing: TableSetting

    def settings(self) -> tuple:
        """``(stated, reproducing)``."""
        return self.stated, self.reproducing


def _pre(problem):
    return solve_periodic_riccati(linearize(hamiltonian_system(problem)).periodic_lq())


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
                                   factor=1000.0 / 999.0, start="linear closed loop")
        return TableSetup(stated=stated, reproducing=reproducing)
    if table == "t2":
        plant = systems.satellite_plant()
        plant_r = plant.with_problem(plant.problem.with_cost(Q=np.diag([0.2, 0.0]), R=[[0.25]]))
        out = {}
        for key, pl in (("stated", plant), ("reproducing", plant_r)):
            ric = _pre(pl.problem)
            out[key] = TableSetting(name=key, description=SETTINGS["t2"][key], plant=pl, riccati=ric,
                                    feedback=(lambda p, r: (lambda s: p.feedback_expr(s, r)))(pl, ric))
        return TableSetup(**out)
    raise ValueError(f"unknown table {table!r}")


def initial_state(table: str, inp: TableInput, plant) -> np.ndarray:
    """The plant state of a printed initial condition."""
    if table == "t1":
        return np.array([inp.a, inp.b])
    return plant.state_from_x([0.0, inp.a, inp.b])


def _solve_setting(S: TableSetting, s0: np.ndarray, shared=None) -> dict:
    f = S.factor
    out: dict = {}
    try:
        ms = shared if shared is not None else optimal_cost(S.plant, S.riccati, s0, TABLE_OCP)
        sols = {s.guess: s for s in ms.solutions}
        chosen = sols.get(S.start, ms.best) if S.start else ms.best
        out.update(J_opt=f * chosen.cost, J_opt_best=f * ms.best.cost, distinct_optima=bool(ms.distinct_optima),
                   verified=bool(ms.verified), local_optima=sorted({round(f * s.cost, 6) for s in ms.solutions}),
                   starts=len(ms.solutions), failed_starts=len(ms.failures),
                   solve_time=float(np.median([s.solve_time for s in ms.solutions])), start=chosen.guess)
        out["_multistart"] = ms
    except IpoptError as exc:
        out.update(J_opt=np.nan, error=str(exc))
    if "_multistart" in out:
        try:
            ocp10, _ = collocation_solvers(S.plant, S.riccati, TABLE_OCP_10S)
            warm = ocp10.solve(s0, chosen.w, label="warm start from the terminal-cost problem")
            out["J_opt_10s"] = f * warm.cost
        except IpoptError as exc:  # the plain 10-s problem is only reported alongside
            out.update(J_opt_10s=np.nan, error_10s=str(exc))
    try:
        lin = converged_feedback_cost(S.plant, S.feedback, s0, max_horizon=640.0)
        out.update(J_linear=f * lin.cost, linear_horizon=lin.horizon, linear_final_distance=lin.final_distance,
                   stabilised=bool(lin.final_distance < 1e-3))
    except IntegrationError as exc:
        out.update(J_linear=np.inf, stabilised=False, error_linear=str(exc))
    out["ratio"] = out["J_opt"] / out["J_linear"]
    return out


def _solve_row(table: str, row: int, version: str) -> dict:
    inp = next(i for i in table_inputs(table) if i.row == row)
    settings = setup(table)
    res = {"row": row, "a": inp.a, "b": inp.b}
    s0 = initial_state(table, inp, settings.stated.plant)
    res["stated"] = _solve_setting(settings.stated, s0)
    shared = res["stated"].get("_multistart") if table == "t1" else None  # Table 1: the same optimal control problem
    res["reproducing"] = _solve_setting(settings.reproducing, s0, shared)
    for key in ("stated", "reproducing"):
        res[key].pop("_multistart", None)
    return res


def solve_row(table: str, row: int) -> dict:
    """One row of a table under both settings (cached on disk, keyed by the code version)."""
    return memory().cache(_solve_row)(table, row, code_version(__name__))


def compute_table(table: str, *, n_jobs: int = 2, backend: str | None = None, scheduler: str | None = None,
                  progress: bool = True) -> dict:
    """All rows of ``table`` (both settings): ``{"stated": DataFrame, "reproducing": DataFrame}``.

    Parameters
    ----------
    table : str
        ``"t1"`` or ``"t2"``.
    n_jobs : int, optional
        Worker processes.
    backend, scheduler : str, optional
        A process-based joblib backend or a dask scheduler (:func:`orbitlib.tools.parallel.parallel_map`).
    progress : bool, optional
        Show a progress bar.

    Returns
    -------
    dict
        ``{"stated": pandas.DataFrame, "reproducing": pandas.DataFrame}`` indexed by row.
    """
    import pandas as pd

    from ..tools.parallel import parallel_map

    rows = [i.row for i in table_inputs(table)]
    results = parallel_map(solve_row, [(table, r) for r in rows], n_jobs=n_jobs, backend=backend, scheduler=scheduler,
                           desc=TABLES[table][1], progress=progress)
    out = {}
    for key in ("stated", "reproducing"):
        out[key] = pd.DataFrame([dict(r[key], row=r["row"], a=r["a"], b=r["b"]) for r in results]).set_index("row")
    return out


def write_tables(out_dir: Path, *, n_jobs: int = 2, progress: bool = True) -> list[Path]:
    """Write both tables (printed values, both settings, relative errors) as CSV into ``out_dir``."""
    from .registry import load_registry

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    reg = {r.id: r for r in load_registry()}
    paths = []
    for table, (fname, _caption) in TABLES.items():
        frames = compute_table(table, n_jobs=n_jobs, progress=progress)
        path = out_dir / fname
        cols = ["row", "x1(0)", "x2(0)"]
        for q in ("J_nonlinear", "J_linear", "ratio"):
            cols += [f"{q}_paper", f"{q}_stated", f"rel_err_stated_{q}", f"{q}_reproducing", f"rel_err_reproducing_{q}"]
        cols += ["distinct_local_optima", "local_optima_stated", "linear_stabilises"]
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(cols)
            for row in frames["stated"].index:
                st, rp = frames["stated"].loc[row], frames["reproducing"].loc[row]
                line = [row, st["a"], st["b"]]
                for q, key in (("J_nonlinear", "J_opt"), ("J_linear", "J_linear"), ("ratio", "ratio")):
                    paper = reg[f"{table}.r{row:02d}.{q}"].paper_value
                    rel = lambda v: abs(v - paper) / abs(paper)  # noqa: E731
                    line += [f"{paper:.4f}", f"{st[key]:.6f}", f"{rel(st[key]):.2e}", f"{rp[key]:.6f}",
                             f"{rel(rp[key]):.2e}"]
                line += [bool(st["distinct_optima"]), ";".join(f"{c:.6f}" for c in st["local_optima"]),
                         bool(st["stabilised"])]
                w.writerow(line)
        paths.append(path)
    return paths
