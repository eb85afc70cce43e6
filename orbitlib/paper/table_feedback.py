"""The nonlinear feedback of Theorem 3 from the states of the paper's Tables 1 and 2, beside the optimum and the
linear PRE controller.

The paper's tables compare "the proposed nonlinear control law", computed as an open-loop optimum by direct
collocation, with the linear PRE controller. Here the *feedback* ``u(x) = ubar(x, xi(x))`` of Theorem 3
(thm:main_theorem), interpolated on the lamination ``L`` of Proposition 3 (:mod:`orbitlib.synthesis.feedback`), is
run in closed loop from every printed initial state, and its cost is put beside the optimum ``J_opt`` and the linear
cost ``J_linear`` of :func:`orbitlib.paper.tables.solve_row`:

* Table 1 (mass-spring): the stated setting (the derived model, ``Q = 2``, ``R = 1``, continuous time). The
  reproducing setting (errata E6) has the same plant and cost; it differs only by sampled data and by the printed
  model's linear controller, neither of which a continuous feedback has.
* Table 2 (satellite): the reproducing setting (errata E7: ``Q = diag(1/5, 0)``, ``R = 1/4``), under which the
  printed costs are reproduced; its ``J_opt`` is the certified infinite-horizon optimum.

A closed loop that leaves the feedback's region (where ``L`` was sampled and the HJE residual passed its check) is
not given a cost: the row carries the reason and the state where it left. :data:`TABLE_LAMINATION` holds the
sampling of ``L`` for each table (larger than the cases' of :mod:`orbitlib.paper.cases`, so as to reach the
printed states). Results are cached on disk, keyed by the code.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..control.simulate import simulate_state_feedback
from ..core.hamiltonian import hamiltonian_system
from ..errors import InvalidSettingsError, OutsideRegionError, OutsideTubeError
from ..synthesis.feedback import lamination_feedback
from ..synthesis.lamination import STOP_REASONS, LaminationSettings, compute_lamination
from ..tools.cache import cached_call, code_version
from ..tools.progress import progress
from .tables import SettingResult, setup, solve_row, table_inputs

__all__ = ["TABLE_LAMINATION", "TABLE_SETTING", "TABLE_HORIZON", "FeedbackRow", "TableFeedback", "table_feedback"]

#: The sampling of L for each table. Table 1 has no box (below the orbit the sweep ends at folds of L before the
#: centre z = 0, above it at the requested extent); Table 2 reaches the printed states, up to 5.2 from the orbit.
#: Both are seeded adaptively in theta, because the backward flow stretches the start ellipse very unevenly.
TABLE_LAMINATION = {
    "t1": LaminationSettings(phases=128, s_samples=401, radius=100.0, adapt=6, max_seeds=2048),
    "t2": LaminationSettings(phases=64, directions=32, s_samples=241, radius=6.0, adapt=4, max_seeds=512),
}
#: The setting of :func:`orbitlib.paper.tables.setup` whose plant, cost and optimum the feedback is run on, per table.
TABLE_SETTING = {"t1": "stated", "t2": "reproducing"}
#: The closed loops' horizon per table (the linear costs' closed loops have converged well within it).
TABLE_HORIZON = {"t1": 30.0, "t2": 80.0}


@dataclass(frozen=True, kw_only=True)
class FeedbackRow:
    """One printed initial state: the nonlinear feedback's closed-loop cost beside ``J_opt`` and ``J_linear``.

    Attributes
    ----------
    row : int
        The table's row.
    x : tuple
        The initial state in transverse coordinates ``(x0, xa)``.
    J_feedback : float or None
        Closed-loop cost of the nonlinear feedback (None: not computed, see ``reason``).
    J_opt, J_linear : float
        The row's optimum and linear PRE controller cost under the table's setting.
    reason : str or None
        Why ``J_feedback`` is None.
    left_at : tuple or None
        The state ``(x0, xa)`` where the closed loop left the feedback's region, and ``left_time`` when.
    left_time : float or None
        The time (at a stage of the integrator near the trajectory) where it left.
    reach : float
        How far the feedback's region extends along the ray of ``x`` (the largest ``|xa|`` at its phase and
        direction, :meth:`orbitlib.synthesis.feedback.LaminationFeedback.reach`).
    samples_near : int
        Valid samples of ``L`` near ``x`` (phase within 0.1, ``xa`` within 10 % of ``|xa|``): where there are none,
        no interpolation of ``L`` can reach ``x``.
    """

    row: int
    x: tuple
    J_feedback: float | None
    J_opt: float
    J_linear: float
    reason: str | None = None
    left_at: tuple | None = None
    left_time: float | None = None
    reach: float = float("nan")
    samples_near: int = 0

    @property
    def feedback_vs_optimal(self) -> float | None:
        """``J_feedback / J_opt - 1`` (None without ``J_feedback``)."""
        return None if self.J_feedback is None else self.J_feedback / self.J_opt - 1.0

    @property
    def linear_vs_optimal(self) -> float:
        """``J_linear / J_opt - 1``."""
        return self.J_linear / self.J_opt - 1.0

    @property
    def gain_captured(self) -> float | None:
        """``(J_linear - J_feedback) / (J_linear - J_opt)``: the share of the gain over the linear controller."""
        return None if self.J_feedback is None else (self.J_linear - self.J_feedback) / (self.J_linear - self.J_opt)


@dataclass(frozen=True, kw_only=True)
class TableFeedback:
    """The nonlinear feedback at every printed state of a table, and the extent of the ``L`` it was built from.

    Attributes
    ----------
    table, setting : str
        ``"t1"`` or ``"t2"``, and the setting of :func:`orbitlib.paper.tables.setup` used.
    rows : tuple of FeedbackRow
        One per printed row.
    lamination : dict
        ``L``'s sampling (``settings``), per starting direction the ``|xa|`` its trajectories reached and why they
        ended (``region``: :meth:`orbitlib.synthesis.lamination.LaminationRegion.summary`), and its checks
        (``max_H``, ``max_omega``).
    region : dict
        The feedback's certified region: per grid phase ``x0`` and grid direction the largest ``|xa|``
        (``x0``, ``directions``, ``xa_limit``).
    """

    table: str
    setting: str
    rows: tuple
    lamination: dict = field(repr=False)
    region: dict = field(repr=False)


def _samples_near(xs: np.ndarray, period: float, x: np.ndarray) -> int:
    """How many of the states ``xs`` (L's valid samples, rows) lie within 0.1 of ``x`` in phase and 10 % in ``xa``."""
    T = period
    dphase = np.abs(np.mod(xs[:, 0] - x[0] + 0.5 * T, T) - 0.5 * T)
    dxa = np.linalg.norm(xs[:, 1:] - x[1:], axis=1)
    return int(np.sum((dphase < 0.1) & (dxa < 0.1 * np.linalg.norm(x[1:]))))


def _row(problem, fb, inp, x, horizon: float, opt: SettingResult, samples_near: int) -> FeedbackRow:
    base = dict(row=inp.row, x=tuple(float(v) for v in x), J_opt=float(opt.J_opt), J_linear=float(opt.J_linear),
                reach=fb.reach(x), samples_near=samples_near)
    try:
        cl = simulate_state_feedback(problem, fb, x, horizon)
    except OutsideTubeError as exc:  # the loop ran out of the moving coordinates (no state is attached)
        return FeedbackRow(**base, J_feedback=None, reason=" ".join(str(exc).split()))
    except OutsideRegionError as exc:
        state = np.asarray(getattr(exc, "state", x), dtype=float)  # simulate_state_feedback attaches it
        start = np.allclose(state, x)
        reason = ("the initial state lies outside the feedback's region" if start else
                  "the closed loop leaves the feedback's region")
        return FeedbackRow(**base, J_feedback=None, reason=reason, left_at=tuple(float(v) for v in state),
                           left_time=float(getattr(exc, "time", 0.0)))
    return FeedbackRow(**base, J_feedback=float(cl.cost))


def _table_feedback(table: str, version: str) -> dict:
    setting = TABLE_SETTING[table]
    S = getattr(setup(table), setting)
    problem, ric = S.plant.problem, S.riccati
    lam = compute_lamination(hamiltonian_system(problem), ric, TABLE_LAMINATION[table])
    fb = lamination_feedback(lam, ric)
    xs = lam.samples()[0]  # once: every row counts L's points near its state among them
    rows = []
    for inp in progress(table_inputs(table), desc=f"{table}: the feedback from the printed states"):
        x = S.plant.to_x(np.array([inp.a, inp.b])) if table == "t1" else np.array([0.0, inp.a, inp.b])
        rows.append(_row(problem, fb, inp, x, TABLE_HORIZON[table], solve_row(table, inp.row).setting(setting),
                         _samples_near(xs, lam.period, x)))
    reg = lam.region()
    counts = np.bincount(reg.reasons.ravel(), minlength=len(STOP_REASONS))
    lamination = {"settings": repr(TABLE_LAMINATION[table]), "region": reg.summary(),
                  "reasons": {STOP_REASONS[c]: int(counts[c]) for c in np.flatnonzero(counts)},
                  "max_H": float(lam.max_H), "max_omega": float(lam.max_omega)}
    region = {"x0": fb.x0_grid, "directions": fb.dirs, "xa_limit": fb.delta * np.expm1(fb.w_limit)}
    return {"table": table, "setting": setting, "rows": tuple(rows), "lamination": lamination, "region": region}


def table_feedback(table: str) -> TableFeedback:
    """The nonlinear feedback of Theorem 3 in closed loop from every printed state of ``table`` (cached on disk).

    Parameters
    ----------
    table : str
        ``"t1"`` or ``"t2"``.

    Returns
    -------
    TableFeedback
        The rows (cost, or the reason there is none) and the extent of ``L`` and of the feedback's region.
    """
    if table not in TABLE_SETTING:
        raise InvalidSettingsError(f"unknown table {table!r}: 't1' or 't2'")
    return TableFeedback(**cached_call(_table_feedback, table, code_version(__name__)))
