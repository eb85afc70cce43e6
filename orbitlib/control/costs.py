"""The costs of eq. (5) [cost_new_coordinates] from one state, compared: linear PRE feedback, optimum, a feedback.

:func:`compare_costs` is the one comparison used by the command line, the cases of Sections 3-5 and the
examples: ``J_linear`` (the PRE controller ``u = -1/2 R^{-1} ga^T P xa`` in closed loop until its cost has
converged), ``J_optimal`` (multi-start direct collocation, :func:`~orbitlib.control.collocation.optimal_cost`) and,
if a state feedback ``u(x)`` is given (e.g. the lamination feedback of Theorem 3), ``J_feedback`` from its closed
loop. A failing part is reported with its error instead of ending the comparison.

Every number it reports means something, or is ``None`` with the reason:

- a state on the orbit (``xa = 0``) costs 0 under every controller, and its ratios are undefined;
- ratios need an optimum above the collocation's resolution (``COST_FLOOR``; ``Q = 0`` gives an optimum of 0);
- a feedback that its own check (``feedback_check``) does not trust at the state is not simulated;
- ``optimal_verified`` holds only if the starts agree, the mesh resolves the fastest closed-loop rate
  (``h * rate <= RESOLUTION``; the mesh is refined up to ``MAX_KNOTS`` knots to get there) and the optimum
  costs no more than every feasible feedback that was simulated (the linear one to convergence, the given one when
  the cost still to come at its end is below ``CERTIFICATE_RTOL / 10``), within ``CERTIFICATE_RTOL``: an optimum
  above a feasible cost is a discretization or convergence error, not an optimum;
- a feedback's closed loop runs until the cost still to come (``1/2 xa^T P xa`` at its last state) is negligible,
  its horizon doubled a few times; where that is not reached, its cost carries a note that it is truncated, it is
  no bound on the optimum and its ratio is not reported.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from ..errors import IntegrationError, IpoptError, OrbitlibError
from .collocation import OCPSettings, optimal_cost
from .plant import Plant
from .simulate import converged_linear_cost, simulate_state_feedback

__all__ = ["CostComparison", "compare_costs", "fastest_closed_loop_rate", "COST_FLOOR", "CERTIFICATE_RTOL", "RESOLUTION", "MAX_KNOTS",
           "FEEDBACK_HORIZON_DOUBLINGS"]

COST_FLOOR = 1e-12  # costs below this are not resolved by a collocation solved to IPOPT's tol 1e-9 at O(1) scale
CERTIFICATE_RTOL = 1e-5  # the optimum's error floor: on the paper's cases the feedback comes within -2.7e-6 of it
RESOLUTION = 0.2  # largest knot spacing times the fastest closed-loop rate (Hermite-Simpson error ~ (h rate)^5)
MAX_KNOTS = 4000  # the mesh refinement's bound
FEEDBACK_HORIZON_DOUBLINGS = 4  # a feedback's closed loop runs for at most 16 times its first horizon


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
        How ``J_optimal`` was computed (after any mesh refinement).
    errors : dict
        ``{"J_linear" | "J_optimal" | "J_feedback": message}`` for the parts that failed or were not trusted.
    notes : dict
        ``{"ratios": reason}`` when the ratios are undefined, ``{"verified": reason}`` when the optimum is not
        verified, ``{"J_feedback": reason}`` when the feedback's cost is truncated (the cost still to come at the end
        of its loop is not negligible).
    """

    s0: np.ndarray = field(repr=False)
    x0: np.ndarray = field(repr=False)
    J_linear: float | None
    J_optimal: float | None
    optimal_verified: bool
    J_feedback: float | None
    settings: OCPSettings = field(repr=False)
    errors: dict = field(default_factory=dict)
    notes: dict = field(default_factory=dict)

    def _ratio(self, J) -> float | None:
        if J is None or self.J_optimal is None or "ratios" in self.notes:
            return None
        return J / self.J_optimal - 1.0

    @property
    def linear_vs_optimal(self) -> float | None:
        """``J_linear / J_optimal - 1`` (``>= 0`` up to the optimum's accuracy; ``None`` where undefined)."""
        return self._ratio(self.J_linear)

    @property
    def feedback_vs_optimal(self) -> float | None:
        """``J_feedback / J_optimal - 1`` (``None`` where undefined, or where ``J_feedback`` is truncated)."""
        return None if "J_feedback" in self.notes else self._ratio(self.J_feedback)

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
        if "ratios" in self.notes:
            out["ratios_note"] = self.notes["ratios"]
        if "verified" in self.notes:
            out["J_optimal_verified_note"] = self.notes["verified"]
        if "J_feedback" in self.notes:
            out["J_nonlinear_feedback_note"] = self.notes["J_feedback"]
        return out


def fastest_closed_loop_rate(riccati) -> float:
    """``max_i -log |mu_i| / T`` over the closed-loop multipliers of the PRE feedback (eq. (11) [p1Riccati]).

    Parameters
    ----------
    riccati : PeriodicRiccatiSolution
        The stabilizing solution.

    Returns
    -------
    float
        The fastest decay rate (1/time) of the linear closed loop, which an optimal trajectory near the orbit shares.
    """
    rates = _closed_loop_rates(riccati)
    return float(rates.max()) if rates.size else 0.0


def _closed_loop_rates(riccati) -> np.ndarray:
    """``-log |mu_i| / T`` for the closed-loop multipliers of the PRE feedback."""
    mu = np.abs(np.asarray(riccati.closed_loop_multipliers, dtype=complex))
    return -np.log(np.maximum(mu, 1e-300)) / float(riccati.period)


def _feedback_cost(problem, feedback: Callable, x0: np.ndarray, riccati, horizon: float) -> tuple[float, str | None]:
    """A state feedback's cost from ``x0``, and a note if it is truncated.

    The loop runs for ``horizon``, continued from its last state (for as long again, at most
    ``FEEDBACK_HORIZON_DOUBLINGS`` times) while the cost still to come exceeds ``CERTIFICATE_RTOL / 10`` of the cost
    so far. The cost to come is estimated by the PRE's value function ``1/2 xa^T P(phase) xa`` at the last state:
    the linear optimal cost-to-go, which near the orbit approximates any stabilizing feedback's tail to leading
    order. A continuation that fails (the loop leaves the feedback's region or the coordinates' tube) keeps the cost
    so far, with the note.
    """
    res = simulate_state_feedback(problem, feedback, x0, horizon)
    reason = None
    for doubling in range(FEEDBACK_HORIZON_DOUBLINGS + 1):
        x = res.x[-1]
        tail = 0.5 * float(x[1:] @ riccati(x[0]) @ x[1:])
        if tail <= 0.1 * CERTIFICATE_RTOL * res.cost:
            return res.cost, None
        reason = (f"the cost over {res.horizon:g} time units, with about {tail:.3g} still to come "
                  f"({tail / max(res.cost, 1e-300):.1e} of it, by 1/2 xa^T P xa at the last state)")
        if doubling == FEEDBACK_HORIZON_DOUBLINGS:
            break
        try:
            res = res.continued(simulate_state_feedback(problem, feedback, x, res.horizon))
        except OrbitlibError as exc:
            reason += f"; continuing the loop failed: {_one_line(exc)}"
            break
    return res.cost, reason + ": it understates the feedback's cost, and its ratio is not reported"


def _resolving_settings(settings: OCPSettings, rate: float) -> tuple[OCPSettings, str | None]:
    """The settings with a mesh fine enough for ``rate`` (``h * rate <= RESOLUTION``), or a reason why not."""
    need = int(np.ceil(settings.horizon * rate / RESOLUTION))
    if need <= settings.knots:
        return settings, None
    if need > MAX_KNOTS:
        return replace(settings, knots=MAX_KNOTS), (
            f"the mesh does not resolve the fastest closed-loop rate {rate:.3g}/time: it needs {need} knots over "
            f"{settings.horizon:g} time units, more than the bound {MAX_KNOTS}")
    return replace(settings, knots=need), None


def compare_costs(plant: Plant, riccati, s0, *, settings: OCPSettings = OCPSettings(), feedback: Callable | None = None,
                  feedback_horizon: float = 20.0, feedback_check: Callable | None = None) -> CostComparison:
    """Costs from the plant state ``s0``: linear PRE feedback, collocation optimum and (optionally) ``feedback``.

    Parameters
    ----------
    plant : Plant
        Dynamics and cost (eq. (5) [cost_new_coordinates]).
    riccati : PeriodicRiccatiSolution
        The stabilizing PRE solution (eq. (11) [p1Riccati]): the linear feedback, the guesses and the terminal cost.
    s0 : array_like
        Initial plant state.
    settings : OCPSettings, optional
        How the optimum is computed (default: Hermite-Simpson, 1000 knots, 10 s, PRE terminal cost, multi-start).
    feedback : callable, optional
        A state feedback ``u(x)`` in transverse coordinates (numpy), e.g. the lamination feedback of Theorem 3;
        its closed loop runs on the transverse system of ``plant.problem`` for ``feedback_horizon``, continued (at
        most ``FEEDBACK_HORIZON_DOUBLINGS`` times, each for as long as the loop so far) until the cost still to come,
        ``1/2 xa^T P xa`` at its last state, is below ``CERTIFICATE_RTOL / 10`` of it.
    feedback_horizon : float, optional
        First horizon of the feedback's closed loop.
    feedback_check : callable, optional
        ``reason = feedback_check(x)``: ``None`` where ``feedback`` is trusted at the transverse state ``x``, else why
        not (then its cost is not computed).

    Returns
    -------
    CostComparison
        The three costs, with the error of any part that failed.
    """
    s0 = np.asarray(s0, dtype=float).reshape(-1)
    x0 = plant.to_x(s0)
    errors: dict = {}
    notes: dict = {}
    if np.max(np.abs(x0[1:])) <= 1e-12 * max(1.0, float(np.max(np.abs(s0)))):  # on the orbit: nothing to stabilize
        notes["ratios"] = "the state lies on the orbit: every controller costs 0 and the ratios are undefined"
        return CostComparison(s0=s0, x0=x0, J_linear=0.0, J_optimal=0.0, optimal_verified=True,
                              J_feedback=0.0 if feedback is not None else None, settings=settings, errors=errors,
                              notes=notes)
    J_lin = J_opt = J_fb = None
    verified = False
    try:
        J_lin = converged_linear_cost(plant, riccati, s0).cost
    except IntegrationError as exc:
        errors["J_linear"] = _one_line(exc)
    if feedback is not None:
        reason = feedback_check(x0) if feedback_check is not None else None
        if reason is not None:
            errors["J_feedback"] = f"not reported: {reason}"
        else:
            try:
                J_fb, truncated = _feedback_cost(plant.problem, feedback, x0, riccati, feedback_horizon)
                if truncated:
                    notes["J_feedback"] = truncated
            except OrbitlibError as exc:
                errors["J_feedback"] = _one_line(exc)
    settings, unresolved = _resolving_settings(settings, fastest_closed_loop_rate(riccati))
    # feasible costs the optimum must not exceed: the converged linear one, and the feedback's if its horizon leaves a
    # negligible tail (a truncated cost would understate it and make a right optimum look too high)
    feasible = [J for J in (J_lin, J_fb if "J_feedback" not in notes else None) if J is not None]
    above = lambda J: bool(feasible) and J > min(feasible) * (1 + CERTIFICATE_RTOL) + COST_FLOOR  # noqa: E731
    try:
        ms = optimal_cost(plant, riccati, s0, settings)
        J_opt, verified = ms.best.cost, bool(ms.verified)
        if above(J_opt) and 2 * settings.knots <= MAX_KNOTS:
            settings = replace(settings, knots=2 * settings.knots)  # once: a finer mesh
            ms = optimal_cost(plant, riccati, s0, settings)
            J_opt, verified = ms.best.cost, bool(ms.verified)
    except IpoptError as exc:
        errors["J_optimal"] = _one_line(exc)
    if J_opt is not None:
        if not verified:
            notes["verified"] = "the multi-start did not reach one optimum from two or more starts"
        if unresolved:
            notes["verified"] = unresolved
        if above(J_opt):
            notes["verified"] = (f"J_optimal = {J_opt:.10g} exceeds the cost {min(feasible):.10g} of a feasible "
                                 f"feedback by {J_opt / min(feasible) - 1:.2e} (more than {CERTIFICATE_RTOL:g}): a "
                                 f"discretization or convergence error of the collocation ({settings.knots} knots)")
        verified = verified and "verified" not in notes
        if J_opt <= COST_FLOOR:
            notes["ratios"] = (f"J_optimal = {J_opt:.3g} is below the collocation's resolution {COST_FLOOR:g} (Q = 0, "
                               "or a state on the orbit): the ratios are undefined")
    return CostComparison(s0=s0, x0=x0, J_linear=J_lin, J_optimal=J_opt, optimal_verified=verified, J_feedback=J_fb,
                          settings=settings, errors=errors, notes=notes)
