"""The costs of eq. (cost_new_coordinates) from one initial state, compared: linear PRE feedback, optimum, a feedback.

:func:`compare_costs` is the one comparison used by the command line, the cases of Sections 3-5 and the
examples: ``J_linear`` (the PRE controller ``u = -1/2 R^{-1} ga^T P xa`` in closed loop until its cost has
converged), ``J_optimal`` (multi-start direct collocation, :func:`~orbitlib.control.collocation.optimal_cost`) and,
if a state feedback ``u(x)`` is given (e.g. the lamination feedback of Theorem 3), ``J_feedback`` from its closed
loop. A failing part is reported with its error instead of ending the comparison.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..errors import IntegrationError, IpoptError, OrbitlibError
from .collocation import OCPSettings, optimal_cost
from .plant import Plant
from .simulate import converged_linear_cost, simulate_state_feedback

__all__ = ["CostComparison", "compare_costs"]


def _one_line(exc: Exception) -> str:
    return " ".join(str(exc).split())


@dataclass(frozen=True, kw_only=True)
class CostComparison:
    """The costs from one initial state (``None`` where a part failed; ``errors`` says why).

    Attributes
    ----------
    s0 : numpy.ndarray
        The plant state.
    x0 : numpy.ndarray
        Its transverse coordinates ``(x0, xa)``.
    J_linear : float or None
        Cost of the linear PRE feedback (infinite horizon).
    J_optimal : float or None
        The collocation optimum (its horizon and transcription are in ``settings``).
    optimal_verified : bool
        At least two starts converged and all reached the same cost.
    J_feedback : float or None
        Closed-loop cost of the given feedback (``None`` if none was given or it failed).
    settings : OCPSettings
        How ``J_optimal`` was computed.
    errors : dict
        ``{"J_linear" | "J_optimal" | "J_feedback": message}`` for the parts that failed.
    """

    s0: np.ndarray = field(repr=False)
    x0: np.ndarray = field(repr=False)
    J_linear: float | None
    J_optimal: float | None
    optimal_verified: bool
    J_feedback: float | None
    settings: OCPSettings = field(repr=False)
    errors: dict = field(default_factory=dict)

    @property
    def linear_vs_optimal(self) -> float | None:
        """``J_linear / J_optimal - 1`` (``>= 0`` up to the optimum's accuracy)."""
        return None if None in (self.J_linear, self.J_optimal) else self.J_linear / self.J_optimal - 1.0

    @property
    def feedback_vs_optimal(self) -> float | None:
        """``J_feedback / J_optimal - 1``."""
        return None if None in (self.J_feedback, self.J_optimal) else self.J_feedback / self.J_optimal - 1.0

    def as_dict(self) -> dict:
        """JSON-ready summary.

        Returns
        -------
        dict
            The initial state, the three costs, their ratios, the optimal-control settings and the errors of the parts
            that failed.
        """
        out = {"z0": self.s0.tolist(), "x0": self.x0.tolist(), "J_linear": self.J_linear,
               "J_optimal": self.J_optimal, "J_optimal_verified": self.optimal_verified,
               "J_nonlinear_feedback": self.J_feedback, "linear_vs_optimal": self.linear_vs_optimal,
               "feedback_vs_optimal": self.feedback_vs_optimal,
               "optimal_control": {"scheme": self.settings.scheme, "knots": self.settings.knots,
                                   "horizon": self.settings.horizon, "terminal_cost": self.settings.terminal_cost}}
        for key, msg in self.errors.items():
            out[f"{'J_nonlinear_feedback' if key == 'J_feedback' else key}_error"] = msg
        return out


def compare_costs(plant: Plant, riccati, s0, *, settings: OCPSettings = OCPSettings(), feedback: Callable | None = None,
                  feedback_horizon: float = 20.0) -> CostComparison:
    """Costs from the plant state ``s0``: linear PRE feedback, collocation optimum and (optionally) ``feedback``.

    Parameters
    ----------
    plant : Plant
        Dynamics and cost (eq. cost_new_coordinates).
    riccati : PeriodicRiccatiSolution
        The stabilizing PRE solution (eq. p1Riccati): the linear feedback, the guesses and the terminal cost.
    s0 : array_like
        Initial plant state.
    settings : OCPSettings, optional
        How the optimum is computed (default: Hermite-Simpson, 1000 knots, 10 s, PRE terminal cost, multi-start).
    feedback : callable, optional
        A state feedback ``u(x)`` in transverse coordinates (numpy), e.g. the lamination feedback of Theorem 3;
        its closed loop runs on the transverse system of ``plant.problem`` for ``feedback_horizon``.
    feedback_horizon : float, optional
        Horizon of the feedback's closed loop.

    Returns
    -------
    CostComparison
        The three costs, with the error of any part that failed.
    """
    s0 = np.asarray(s0, dtype=float).reshape(-1)
    x0 = plant.to_x(s0)
    errors: dict = {}
    J_lin = J_opt = J_fb = None
    verified = False
    try:
        J_lin = converged_linear_cost(plant, riccati, s0).cost
    except IntegrationError as exc:
        errors["J_linear"] = _one_line(exc)
    try:
        ms = optimal_cost(plant, riccati, s0, settings)
        J_opt, verified = ms.best.cost, bool(ms.verified)
    except IpoptError as exc:
        errors["J_optimal"] = _one_line(exc)
    if feedback is not None:
        try:
            J_fb = simulate_state_feedback(plant.problem, feedback, x0, feedback_horizon).cost
        except OrbitlibError as exc:
            errors["J_feedback"] = _one_line(exc)
    return CostComparison(s0=s0, x0=x0, J_linear=J_lin, J_optimal=J_opt, optimal_verified=verified, J_feedback=J_fb,
                          settings=settings, errors=errors)
