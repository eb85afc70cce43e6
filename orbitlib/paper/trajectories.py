"""Trajectories behind the paper's Figs. 2-5: optimal (direct collocation) and linear PRE closed loop, cached on disk.

* Mass-spring (Figs. 2-3): every initial state of Table 1, stated setting, 10 s.
* Satellite (Figs. 4-5): the paper's "representative initial condition", identified by
  :func:`fig5_identification` as a Table 2 state, over the 17 s the paper plots, under the stated and the
  reproducing weights.
  The optimal trajectory is the infinite-horizon optimum (collocation with the PRE terminal cost); in exact
  arithmetic it is also the closed loop of the optimal feedback of Theorem 3 from that state.
"""

from __future__ import annotations

import numpy as np

from ..tools.cache import cached_call, code_version

__all__ = ["mass_spring_trajectories", "satellite_fig5_curves", "fig5_identification", "fig5_row", "FIG6_HORIZON"]

#: Length of the plotted time axis of Figs. 4-5.
FIG6_HORIZON = 17.1


def _identify(version: str) -> list[dict]:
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
                lin = simulate_linear_feedback(S.plant, S.riccati, s0, FIG6_HORIZON, samples=1711)
                dev = float(np.max(np.abs(np.interp(data[:, 0], lin.t, lin.u[:, 0]) - data[:, 1])))
                out.append({"setting": setting, "row": inp.row, "x2_sign": sign, "max_deviation": dev})
    return sorted(out, key=lambda r: r["max_deviation"])


def fig5_identification() -> list[dict]:
    """Which Table 2 initial state and setting produce the linear curve of Fig. 5 (the embedded data)?

    Simulates the linear PRE controller from every Table 2 state (and with the sign of ``x2`` flipped) under both
    settings and returns the maximum deviation from the paper's plotted points, best first.

    Returns
    -------
    list of dict
        One dict per setting, row and sign of ``x2``: ``setting``, ``row``, ``x2_sign`` and ``max_deviation``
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
    best = fig5_identification()[0]
    return int(best["row"])


def _mass_spring(version: str) -> list[dict]:
    from ..control.collocation import optimal_cost
    from ..control.simulate import simulate_linear_feedback
    from .tables import TABLE_OCP, initial_state, setup, table_inputs

    S = setup("t1").stated
    out = []
    for inp in table_inputs("t1"):
        s0 = initial_state("t1", inp, S.plant)
        best = optimal_cost(S.plant, S.riccati, s0, TABLE_OCP).best
        lin = simulate_linear_feedback(S.plant, S.riccati, s0, 10.0, samples=1001)
        out.append({"row": inp.row, "z0": s0, "t_opt": best.t, "z_opt": best.s, "u_opt": best.u[:, 0],
                    "t_lin": lin.t, "z_lin": lin.s, "u_lin": lin.u[:, 0], "J_opt": best.cost, "J_lin": lin.cost})
    return out


def mass_spring_trajectories() -> list[dict]:
    """Optimal and linear closed-loop trajectories from every Table 1 initial state (stated setting).

    Returns
    -------
    list of dict
        One dict per Table 1 row: ``row``, ``z0``, the optimum ``t_opt``, ``z_opt``, ``u_opt``, ``J_opt`` and the
        linear closed loop over 10 s ``t_lin``, ``z_lin``, ``u_lin``, ``J_lin``.
    """
    return cached_call(_mass_spring, code_version(__name__))


def _satellite(setting: str, version: str) -> dict:
    from ..control.collocation import OCPSettings, optimal_cost
    from ..control.simulate import simulate_linear_feedback
    from .tables import initial_state, setup, table_inputs

    S = getattr(setup("t2"), setting)
    plant, ric = S.plant, S.riccati
    row = fig5_row()
    inp = next(i for i in table_inputs("t2") if i.row == row)
    s0 = initial_state("t2", inp, plant)
    knots = int(round(FIG6_HORIZON * 100)) + 1
    best = optimal_cost(plant, ric, s0, OCPSettings(knots=knots, horizon=FIG6_HORIZON)).best
    lin = simulate_linear_feedback(plant, ric, s0, FIG6_HORIZON, samples=knots)
    t = best.t
    return {"t": t, "nonlinear": best.u[:, 0], "linear": np.interp(t, lin.t, lin.u[:, 0]),
            "x_nonlinear": best.x, "x_linear": np.stack([np.interp(t, lin.t, lin.x[:, i]) for i in range(3)], 1),
            "J_nonlinear": best.cost, "J_linear": lin.cost, "row": row, "state": (inp.a, inp.b)}


def satellite_fig5_curves(setting: str = "reproducing") -> dict:
    """Control inputs and states of Figs. 4-5 from the state of :func:`fig5_row`, for ``'stated'``/``'reproducing'``.

    Parameters
    ----------
    setting : str, optional
        ``"stated"`` or ``"reproducing"`` (:func:`orbitlib.paper.tables.setup`).

    Returns
    -------
    dict
        On the optimum's time grid ``t`` over :data:`FIG6_HORIZON`: the inputs ``nonlinear`` (optimal) and ``linear``,
        the states ``x_nonlinear`` and ``x_linear``, the costs ``J_nonlinear`` and ``J_linear``, the ``row``
        (:func:`fig5_row`) and its printed ``state``.
    """
    return cached_call(_satellite, setting, code_version(__name__))
