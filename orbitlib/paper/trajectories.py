"""Trajectories behind the paper's Figs. 2-5: optimal (direct collocation) and linear PRE closed loop, cached on disk.

* Mass-spring (Figs. 2-3): every initial state of Table 1, stated setting, 10 s.
* Satellite (Figs. 4-5): the paper's "representative initial condition", identified by
  :func:`fig5_identification` as a Table 2 state, over the 17 s the paper plots, under the stated and the
  reproducing weights.
  The optimal trajectory is the infinite-horizon optimum (collocation with the PRE terminal cost); in exact
  arithmetic it is also the closed loop of the optimal feedback of Theorem 3 from that state.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..tools.cache import cached_call, code_version

__all__ = ["MassSpringTrajectories", "Fig5Candidate", "Fig5Curves", "mass_spring_trajectories", "satellite_fig5_curves",
           "fig5_identification", "fig5_row", "FIG5_HORIZON"]

@dataclass(frozen=True)
class MassSpringTrajectories:
    """The optimum and the linear closed loop from one Table 1 state (Figs. 2-3; :func:`mass_spring_trajectories`).

    Attributes
    ----------
    row : int
        The Table 1 row.
    z0 : numpy.ndarray
        The initial state ``z(0)``.
    t_opt, z_opt, u_opt : numpy.ndarray
        The optimum's time grid, states ``z`` and input.
    t_lin, z_lin, u_lin : numpy.ndarray
        The linear PRE closed loop over 10 s.
    J_opt, J_lin : float
        Their costs.
    """

    row: int
    z0: np.ndarray
    t_opt: np.ndarray = field(repr=False)
    z_opt: np.ndarray = field(repr=False)
    u_opt: np.ndarray = field(repr=False)
    t_lin: np.ndarray = field(repr=False)
    z_lin: np.ndarray = field(repr=False)
    u_lin: np.ndarray = field(repr=False)
    J_opt: float
    J_lin: float


@dataclass(frozen=True)
class Fig5Candidate:
    """One candidate for the state behind Figs. 4-5: a Table 2 row under a setting (:func:`fig5_identification`).

    Attributes
    ----------
    setting : str
        ``"stated"`` or ``"reproducing"``.
    row : int
        The Table 2 row.
    x2_sign : float
        ``+1`` or ``-1``: the sign given to the printed ``x2``.
    max_deviation : float
        The largest deviation of the linear input from the paper's plotted points.
    """

    setting: str
    row: int
    x2_sign: float
    max_deviation: float


@dataclass(frozen=True)
class Fig5Curves:
    """Inputs and states of Figs. 4-5 on the optimum's time grid over :data:`FIG5_HORIZON`
    (:func:`satellite_fig5_curves`).

    Attributes
    ----------
    t : numpy.ndarray
        The time grid.
    nonlinear, linear : numpy.ndarray
        The optimal input and the linear PRE feedback's input.
    x_nonlinear, x_linear : numpy.ndarray
        The transverse states ``x = (x0, x1, x2)`` of both.
    J_nonlinear, J_linear : float
        Their costs over the horizon.
    row : int
        The Table 2 row (:func:`fig5_row`).
    state : tuple
        Its printed state ``(x1, x2)``.
    """

    t: np.ndarray = field(repr=False)
    nonlinear: np.ndarray = field(repr=False)
    linear: np.ndarray = field(repr=False)
    x_nonlinear: np.ndarray = field(repr=False)
    x_linear: np.ndarray = field(repr=False)
    J_nonlinear: float
    J_linear: float
    row: int
    state: tuple

    def input(self, kind: str) -> np.ndarray:
        """The input ``"nonlinear"`` (optimal) or ``"linear"``.

        Parameters
        ----------
        kind : str
            ``"nonlinear"`` or ``"linear"``.

        Returns
        -------
        numpy.ndarray
            The input on ``t``.

        Raises
        ------
        InvalidSettingsError
            If ``kind`` is neither.
        """
        from ..errors import InvalidSettingsError

        if kind not in ("nonlinear", "linear"):
            raise InvalidSettingsError(f"kind must be 'nonlinear' or 'linear', got {kind!r}")
        return getattr(self, kind)


#: Length of the plotted time axis of Figs. 4-5.
FIG5_HORIZON = 17.1


def _identify(version: str) -> list[Fig5Candidate]:
    from .registry import paper_fig5_data
    from ..control.simulate import simulate_linear_feedback
    from .tables import initial_state, setup, table_inputs

    data = paper_fig5_data()["linear"]
    out = []
    for setting in ("stated", "reproducing"):
        S = getattr(setup("t2"), setting)
        for inp in table_inputs("t2"):
            for sign in (1.0, -1.0):
                s0 = initial_state("t2", inp, S.plant)
                s0[2] *= sign
                lin = simulate_linear_feedback(S.plant, S.riccati, s0, FIG5_HORIZON, samples=1711)
                dev = float(np.max(np.abs(np.interp(data[:, 0], lin.t, lin.u[:, 0]) - data[:, 1])))
                out.append(Fig5Candidate(setting, inp.row, sign, dev))
    return sorted(out, key=lambda r: r.max_deviation)


def fig5_identification() -> list[Fig5Candidate]:
    """Which Table 2 initial state and setting produce the linear curve of Fig. 5 (the embedded data)?

    Simulates the linear PRE controller from every Table 2 state (and with the sign of ``x2`` flipped) under both
    settings and returns the maximum deviation from the paper's plotted points, best first.

    Returns
    -------
    list of Fig5Candidate
        One per setting, row and sign of ``x2``: ``setting``, ``row``, ``x2_sign`` and ``max_deviation``
        (of the linear input from the embedded points), sorted by ``max_deviation``.
    """
    return cached_call(_identify, code_version(__name__))


def fig5_row() -> int:
    """The Table 2 row whose state Figs. 4-5 show: the best match of :func:`fig5_identification`.

    Returns
    -------
    int
        The row number.
    """
    return int(fig5_identification()[0].row)


def _mass_spring(version: str) -> list[MassSpringTrajectories]:
    from ..control.collocation import optimal_cost
    from ..control.simulate import simulate_linear_feedback
    from .tables import TABLE_OCP, initial_state, setup, table_inputs

    S = setup("t1").stated
    out = []
    for inp in table_inputs("t1"):
        s0 = initial_state("t1", inp, S.plant)
        best = optimal_cost(S.plant, S.riccati, s0, TABLE_OCP).best
        lin = simulate_linear_feedback(S.plant, S.riccati, s0, 10.0, samples=1001)
        out.append(MassSpringTrajectories(inp.row, s0, best.t, best.s, best.u[:, 0], lin.t, lin.s, lin.u[:, 0],
                                          best.cost, lin.cost))
    return out


def mass_spring_trajectories() -> list[MassSpringTrajectories]:
    """Optimal and linear closed-loop trajectories from every Table 1 initial state (stated setting).

    Returns
    -------
    list of MassSpringTrajectories
        One per Table 1 row: ``row``, ``z0``, the optimum ``t_opt``, ``z_opt``, ``u_opt``, ``J_opt`` and the
        linear closed loop over 10 s ``t_lin``, ``z_lin``, ``u_lin``, ``J_lin``.
    """
    return cached_call(_mass_spring, code_version(__name__))


def _satellite(setting: str, version: str) -> Fig5Curves:
    from ..control.collocation import OCPSettings, optimal_cost
    from ..control.simulate import simulate_linear_feedback
    from .tables import initial_state, setup, table_inputs

    S = getattr(setup("t2"), setting)
    plant, ric = S.plant, S.riccati
    row = fig5_row()
    inp = next(i for i in table_inputs("t2") if i.row == row)
    s0 = initial_state("t2", inp, plant)
    knots = int(round(FIG5_HORIZON * 100)) + 1
    best = optimal_cost(plant, ric, s0, OCPSettings(knots=knots, horizon=FIG5_HORIZON)).best
    lin = simulate_linear_feedback(plant, ric, s0, FIG5_HORIZON, samples=knots)
    t = best.t
    return Fig5Curves(t, best.u[:, 0], np.interp(t, lin.t, lin.u[:, 0]), best.x,
                      np.stack([np.interp(t, lin.t, lin.x[:, i]) for i in range(3)], 1), best.cost, lin.cost, row,
                      (inp.a, inp.b))


def satellite_fig5_curves(setting: str = "reproducing") -> Fig5Curves:
    """Control inputs and states of Figs. 4-5 from the state of :func:`fig5_row`, for ``'stated'``/``'reproducing'``.

    Parameters
    ----------
    setting : str, optional
        ``"stated"`` or ``"reproducing"`` (:func:`orbitlib.paper.tables.setup`).

    Returns
    -------
    Fig5Curves
        On the optimum's time grid ``t`` over :data:`FIG5_HORIZON`: the inputs ``nonlinear`` (optimal) and ``linear``,
        the states ``x_nonlinear`` and ``x_linear``, the costs ``J_nonlinear`` and ``J_linear``, the ``row``
        (:func:`fig5_row`) and its printed ``state``.
    """
    return cached_call(_satellite, setting, code_version(__name__))
