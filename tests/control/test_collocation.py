"""Direct collocation: convergence to the Hamiltonian-shooting value, schemes, typed IPOPT errors, multi-start and its
initial guesses, the adjoint guess of the shooting."""

import numpy as np
import pytest

import orbitlib as ol
from orbitlib.paper import systems
from orbitlib.control.collocation import GUESS_LABELS, SCHEMES, DirectCollocation, initial_guesses, multistart
from orbitlib.errors import InvalidSettingsError, IpoptError
from orbitlib.control.simulate import simulate_linear_feedback
from orbitlib.control.shooting import adjoint_guess, cost_to_go_by_shooting


@pytest.fixture(scope="module")
def ms():
    plant = systems.mass_spring_plant()
    ham = ol.hamiltonian_system(plant.problem)
    ric = ol.solve_periodic_riccati(ol.linearize(ham).periodic_lq())
    return plant, ham, ric


def test_plant_coordinates_are_the_stated_ones(ms):
    plant, _, _ = ms
    z = np.array([0.3, -1.2])
    assert np.allclose(plant.to_x(z), [-np.arctan2(z[1], z[0]), 0.5 * z @ z - 1])
    assert np.allclose(plant.state_from_x(plant.to_x(z)), z)


def test_collocation_converges_to_the_shooting_value(ms):
    plant, ham, ric = ms
    z0 = np.array([0.0, 0.5])
    ref = DirectCollocation(plant, scheme="hermite-simpson", knots=1000, terminal=ric).solve(z0)
    shoot = cost_to_go_by_shooting(ham, ric, plant.to_x(z0), guess=(ref.t, ref.x, ref.u))
    assert shoot.residual < 1e-8 and shoot.hamiltonian_drift < 1e-7
    errs = [abs(DirectCollocation(plant, scheme="trapezoidal", knots=k, terminal=ric).solve(z0).cost - shoot.cost)
            for k in (40, 80, 160)]
    assert errs[0] > errs[1] > errs[2]  # second order: halving the step quarters the error
    assert errs[1] / errs[2] > 3
    assert abs(ref.cost - shoot.cost) < 1e-8


def test_all_schemes_agree_at_1000_knots(ms):
    plant, _, ric = ms
    z0 = np.array([0.0, 10.0])
    costs = {s: DirectCollocation(plant, scheme=s, knots=1000, terminal=ric).solve(
        z0, (np.array([0, 10.0]), np.vstack([z0, z0]), np.zeros((2, 1)))).cost for s in SCHEMES}
    ref = costs["hermite-simpson"]
    assert all(abs(c / ref - 1) < 3e-3 for c in costs.values()), costs
    assert costs["trapezoidal"] > ref  # the trapezoidal rule overestimates this cost at 1000 knots


def test_ipopt_failure_is_a_typed_error(ms):
    plant, _, ric = ms
    ocp = DirectCollocation(plant, knots=200, max_iter=1)
    with pytest.raises(IpoptError) as exc:
        ocp.solve(np.array([0.0, 10.0]))
    assert exc.value.status == "Maximum_Iterations_Exceeded"


def test_multistart_detects_distinct_local_optima(ms):
    plant, _, ric = ms
    ocp = DirectCollocation(plant, scheme="hermite-simpson", knots=400, terminal=ric)
    res = multistart(ocp, np.array([0.433, 0.25]), ric)
    assert res.distinct_optima and not res.verified
    costs = sorted({round(s.cost, 4) for s in res.solutions})
    assert len(costs) >= 2 and costs[-1] > 1.03 * costs[0]
    assert res.best.cost == min(s.cost for s in res.solutions)


def test_zero_order_hold_cost_converges_to_the_continuous_one(ms):
    plant, _, ric = ms
    z0 = np.array([0.0, 0.5])
    cont = simulate_linear_feedback(plant, ric, z0, 10.0).cost
    gaps = [abs(simulate_linear_feedback(plant, ric, z0, 10.0, sample_time=dt).cost - cont) for dt in (0.2, 0.1, 0.05)]
    assert gaps[0] > gaps[1] > gaps[2] and gaps[2] < 1e-2 * cont


def test_only_the_requested_initial_guesses_are_built(ms):
    """``labels`` selects guesses in the multi-start's order; an unknown label is a typed error that lists them."""
    plant, _, ric = ms
    ocp = DirectCollocation(plant, scheme="trapezoidal", knots=50, terminal=ric)
    z0 = np.array([0.0, 0.5])
    every = initial_guesses(ocp, z0, ric)
    assert tuple(every) == GUESS_LABELS
    some = initial_guesses(ocp, z0, ric, labels=("linear closed loop", "free motion"))
    assert tuple(some) == ("free motion", "linear closed loop")
    for label in some:
        assert all(np.array_equal(a, b) for a, b in zip(some[label], every[label]))
    assert tuple(initial_guesses(ocp, z0, None)) == ("free motion", "constant state")  # no PRE: no closed loops
    with pytest.raises(InvalidSettingsError, match="choose from"):
        initial_guesses(ocp, z0, ric, labels=("linear  closed loop",))


def test_adjoint_guess_recovers_the_costate_of_a_pontryagin_solution(ms):
    """Along the shooting solution (x, u, p satisfy Pontryagin's conditions), the adjoint equation integrated backward
    from p(T) = dV_lin/dx gives p back, up to the linear interpolation of x and u between the output times."""
    plant, ham, ric = ms
    z0 = np.array([0.0, 0.5])
    ref = DirectCollocation(plant, scheme="hermite-simpson", knots=400, terminal=ric).solve(z0)
    shoot = cost_to_go_by_shooting(ham, ric, plant.to_x(z0), guess=(ref.t, ref.x, ref.u))
    p = adjoint_guess(ham, ric, shoot.t, shoot.x, shoot.u)
    assert p.shape == shoot.p.shape
    assert np.max(np.abs(p - shoot.p)) < 1e-4 * np.max(np.abs(shoot.p))
    assert np.max(np.abs(p[-1] - shoot.p[-1])) < 1e-10  # the terminal condition itself
    with pytest.raises(InvalidSettingsError, match="strictly increasing"):
        adjoint_guess(ham, ric, shoot.t[::-1], shoot.x, shoot.u)
    with pytest.raises(InvalidSettingsError, match="shapes"):
        adjoint_guess(ham, ric, shoot.t, shoot.x[:, :1], shoot.u)


def test_zero_order_hold_equals_a_step_by_step_reference(ms):
    """The held inputs of the sampled-data loop, all intervals in one mapped CasADi call, against a Python loop over the
    intervals with scipy's DOP853 (a different integrator): states and cost to 1e-9."""
    import casadi as ca
    from scipy.integrate import solve_ivp

    from orbitlib.control.simulate import simulate_feedback

    plant, _, ric = ms
    s = ca.SX.sym("s", plant.n)
    u_sym = ca.SX.sym("u", plant.m)
    law = lambda v: plant.feedback_expr(v, ric)  # noqa: E731
    u_fn = ca.Function("u", [s], [law(s)])
    rhs = ca.Function("rhs", [s, u_sym], [ca.vertcat(plant.rhs_fn(s, u_sym), plant.stage_cost_expr(s, u_sym))])
    z0, dt, steps = np.array([0.0, 0.5]), 0.1, 30
    res = simulate_feedback(plant, law, z0, steps * dt, sample_time=dt, rtol=1e-12)
    y = np.r_[z0, 0.0]
    for k in range(steps):
        uk = np.array(u_fn(y[:2]), dtype=float).reshape(-1)
        assert np.allclose(res.u[k], uk, rtol=1e-9, atol=1e-12)
        y = solve_ivp(lambda t, v: np.array(rhs(v[:2], uk), dtype=float).reshape(-1), (0.0, dt), y, method="DOP853",
                      rtol=1e-12, atol=1e-14).y[:, -1]
        assert np.max(np.abs(res.s[k + 1] - y[:2])) < 1e-9, (k, res.s[k + 1] - y[:2])
    assert res.cost == pytest.approx(y[2], rel=1e-9)
    assert res.u.shape == (steps + 1, plant.m) and np.array_equal(res.u[-1], res.u[-2])


def test_one_closed_loop_simulator_serves_every_state_and_horizon(ms):
    """closed_loop_simulator integrates in tau = t / horizon with the horizon as a parameter: one build, then runs
    from two states over 0.7 s and 7 s equal scipy's DOP853 in t (states and cost to 1e-9); converged_feedback_cost,
    which doubles the horizon on it, matches the reference's cost over 160 s, and refuses a stray keyword."""
    import casadi as ca
    from scipy.integrate import solve_ivp

    from orbitlib.control.simulate import closed_loop_simulator, converged_feedback_cost

    plant, _, ric = ms
    s = ca.SX.sym("s", plant.n)
    law = lambda v: plant.feedback_expr(v, ric)  # noqa: E731
    u = law(s)
    rhs = ca.Function("rhs", [s], [ca.vertcat(plant.rhs_fn(s, u), plant.stage_cost_expr(s, u))])
    f = lambda t, v: np.array(rhs(v[:2]), dtype=float).reshape(-1)  # noqa: E731
    run = closed_loop_simulator(plant, law, samples=201, rtol=1e-12)
    for z0 in (np.array([0.0, 0.5]), np.array([0.9, -0.3])):
        for horizon in (0.7, 7.0):
            res = run(z0, horizon)
            ref = solve_ivp(f, (0.0, horizon), np.r_[z0, 0.0], method="DOP853", t_eval=res.t, rtol=1e-12, atol=1e-14)
            assert res.horizon == horizon and res.t[-1] == pytest.approx(horizon, rel=1e-15)
            assert np.max(np.abs(res.s - ref.y[:2].T)) < 1e-9
            assert res.cost == pytest.approx(ref.y[2, -1], rel=1e-9)
    z0 = np.array([0.0, 0.5])
    conv = converged_feedback_cost(plant, law, z0, rtol=1e-12)
    ref = solve_ivp(f, (0.0, conv.horizon), np.r_[z0, 0.0], method="DOP853", rtol=1e-12, atol=1e-14)
    assert conv.cost == pytest.approx(ref.y[2, -1], rel=1e-9)
    with pytest.raises(TypeError, match="horizn"):
        converged_feedback_cost(plant, law, z0, horizn=5.0)


def test_the_problem_without_terminal_cost_shares_the_nlp_of_the_one_with_it(ms):
    """The plain problem is the terminal problem's NLP with the weight 0: no second build, the same optimum as an NLP
    built without the terminal cost."""
    from orbitlib.control.collocation import OCPSettings, collocation_solvers

    plant, _, ric = ms
    z0 = np.array([0.0, 0.5])
    with_terminal, _ = collocation_solvers(plant, ric, OCPSettings(knots=80, horizon=2.0, screen_scheme=None))
    plain, _ = collocation_solvers(plant, ric, OCPSettings(knots=80, horizon=2.0, screen_scheme=None,
                                                           terminal_cost=False))
    assert plain.solver is with_terminal.solver and plain.terminal is None and with_terminal.terminal is ric
    built_plain = DirectCollocation(plant, scheme="hermite-simpson", knots=80, horizon=2.0)
    a, b = plain.solve(z0), built_plain.solve(z0)
    assert a.terminal_cost == 0.0 and a.cost == pytest.approx(b.cost, rel=1e-9)
    c = with_terminal.solve(z0)  # the weight is still 1 on the original, and reaches IPOPT
    d = DirectCollocation(plant, scheme="hermite-simpson", knots=80, horizon=2.0, terminal=ric).solve(z0)
    assert c.terminal_cost > 0.01 * c.cost and c.cost == pytest.approx(d.cost, rel=1e-9) and c.cost > a.cost


def _cvodes_holds(plant, law, z0, steps, dt, rtol):
    from orbitlib.control.simulate import _held_by_cvodes, _held_functions

    return _held_by_cvodes(*_held_functions(plant, law), np.r_[z0, 0.0], steps, dt, rtol)[0]


def test_zero_order_hold_by_rk4_agrees_with_cvodes_hold_by_hold(ms):
    """A loop like Table 1's E6 (999 holds of 10/999 s from |z| = 10, the PRE feedback): the RK4 holds, certified by
    step doubling at the default rtol = 1e-10, against CVODES at 1e-13 with each hold's cost integrated from 0: cost
    and states to 1e-10 (on E6 itself, CVODES at 1e-10 carrying the cost through the restarts was 5e-8 off)."""
    from orbitlib.control.simulate import simulate_feedback

    plant, _, ric = ms
    law = lambda v: plant.feedback_expr(v, ric)  # noqa: E731
    z0, dt = np.array([0.0, 10.0]), 10.0 / 999.0
    res = simulate_feedback(plant, law, z0, 10.0, sample_time=dt)
    ref = _cvodes_holds(plant, law, z0, 999, dt, 1e-13)
    assert res.cost == pytest.approx(ref[-1, -1], rel=1e-10)
    assert np.max(np.abs(res.s - ref[:, :2]) / (1.0 + np.abs(ref[:, :2]))) < 1e-10


def test_a_loop_on_the_orbit_is_certified_by_rk4_although_its_cost_is_zero(ms, monkeypatch):
    """From a point of the orbit the exact cost is 0 and RK4's is its truncation error (3e-14 here): the step
    doubling compares the cost on the absolute floor 1e-2 * rtol instead of relative to itself (which no two results
    could meet), so RK4 certifies the loop at 16 substeps and CVODES is not called."""
    from orbitlib.control import simulate as sim

    plant, _, ric = ms
    monkeypatch.setattr(sim, "_held_by_cvodes", lambda *a, **k: pytest.fail("fell back to CVODES"))
    res = sim.simulate_feedback(plant, lambda v: plant.feedback_expr(v, ric), np.array([0.0, np.sqrt(2.0)]), 5.0,
                                sample_time=0.01)
    assert 0.0 <= res.cost < 1e-12 and np.allclose(np.hypot(res.s[:, 0], res.s[:, 1]), np.sqrt(2.0), atol=1e-12)


def test_holds_rk4_cannot_certify_are_integrated_by_cvodes(ms, monkeypatch):
    """With one and two RK4 substeps per hold, which disagree by far more than rtol = 1e-12, the loop is integrated
    by CVODES instead: the same result as the CVODES holds themselves, and within 1e-9 of the loop RK4 certifies
    with its own substeps at the default rtol = 1e-10."""
    from orbitlib.control import simulate as sim

    plant, _, ric = ms
    law = lambda v: plant.feedback_expr(v, ric)  # noqa: E731
    z0, dt = np.array([0.0, 0.5]), 0.01
    levels = []
    run = sim._held_run
    monkeypatch.setattr(sim, "_held_run", lambda *a: levels.append(a[-1]) or run(*a))
    certified = sim.simulate_feedback(plant, law, z0, 1.0, sample_time=dt)
    assert levels[-1] < sim.RK4_SUBSTEPS[-1]  # RK4 certified it
    monkeypatch.setattr(sim, "RK4_SUBSTEPS", (1, 2))
    fallback = sim.simulate_feedback(plant, law, z0, 1.0, sample_time=dt, rtol=1e-12)
    ref = _cvodes_holds(plant, law, z0, 100, dt, 1e-12)
    assert np.array_equal(fallback.s, ref[:, :2]) and fallback.cost == ref[-1, -1]
    assert fallback.cost == pytest.approx(certified.cost, rel=1e-9) and fallback.cost != certified.cost


def test_a_sampled_data_horizon_shorter_than_half_a_sample_is_refused(ms):
    plant, _, ric = ms
    with pytest.raises(InvalidSettingsError, match="shorter than half the sample time"):
        simulate_linear_feedback(plant, ric, np.array([0.0, 0.5]), 0.04, sample_time=0.1)


def test_a_failed_hold_interval_is_named_by_its_start(ms):
    """The one-call loop fails as a whole; the error still says at which sample the integration broke down."""
    import casadi as ca

    from orbitlib.control.simulate import simulate_feedback
    from orbitlib.errors import IntegrationError

    plant, _, _ = ms
    with pytest.raises(IntegrationError, match=r"failed at t = 0\.5: CVODES stopped"):
        simulate_feedback(plant, lambda s: 1e3 * ca.sum1(s ** 3), np.array([0.0, 0.5]), 5.0, sample_time=0.5)


def test_the_divergence_guard_stops_only_when_the_multipliers_outgrow_its_factor():
    """The guard takes its reference after the first iteration (floored at 1, skipping restoration's zeroed
    multipliers) and asks IPOPT to stop (output 1) once max |lam_g| exceeds factor times it for two calls in a row, or
    at once for multipliers that are not finite; a factor at or below 1 is refused."""
    from orbitlib.control.collocation import _DivergenceGuard

    guard = _DivergenceGuard(2, 3, 1, 100.0)

    def step(lam_g):
        return int(guard(np.zeros(2), 0.0, np.zeros(3), np.zeros(2), np.asarray(lam_g, float), np.zeros(1)))

    assert step([1e9, 0, 0]) == 0  # the starting point is not the reference
    assert step([0.5, -2.0, 1.0]) == 0 and guard.reference == 2.0
    assert step([150.0, 0, 0]) == 0 and step([-199.0, 0, 0]) == 0
    assert step([0, 0, 201.0]) == 0  # one call above: a spike
    assert step([0, 0, 150.0]) == 0 and step([0, 0, 250.0]) == 0  # the count starts again
    assert step([0, 0, 300.0]) == 1 and guard.growth == pytest.approx(150.0)
    guard.reset()
    assert guard.growth is None and step([1e9, 0, 0]) == 0
    assert step([0.0, 0.0, 0.0]) == 0 and guard.reference is None  # restoration resets the multipliers to 0
    assert step([1e-3, 0, 0]) == 0 and guard.reference == 1.0  # floored: restoration's own multipliers are ~1e3
    assert step([0.0, 0, 0]) == 0 and step([1e3, 0, 0]) == 0 and step([99.0, 0, 0]) == 0
    assert step([500.0, 0, 0]) == 0 and step([0.0, 0, 0]) == 0 and step([500.0, 0, 0]) == 0  # not in a row
    assert step([float("nan"), 0, 0]) == 1 and guard.growth == np.inf
    plant = systems.mass_spring_plant()
    for bad in (1.0, 0.5, float("nan"), float("inf")):
        with pytest.raises(InvalidSettingsError, match="divergence"):
            DirectCollocation(plant, knots=20, divergence=bad)


def test_the_violation_guard_stops_only_when_the_defects_stay_above_its_bound():
    """With a ``violation``, the guard asks IPOPT to stop once max |g| exceeds it for two calls in a row, the starting
    point (the guess) not counted, and records the violation; without a factor the multipliers are not watched (not
    even when they are not finite); a bound that is not finite and positive is refused."""
    from orbitlib.control.collocation import _DivergenceGuard

    guard = _DivergenceGuard(2, 3, 1, None, 10.0)

    def step(g, lam_g=(0.0, 0.0, 0.0)):
        return int(guard(np.zeros(2), 0.0, np.asarray(g, float), np.zeros(2), np.asarray(lam_g, float), np.zeros(1)))

    assert step([50.0, 0, 0]) == 0 and step([0, -50.0, 0]) == 0  # the guess, then one iterate above: not yet
    assert step([0, 0, 9.0]) == 0  # back below: the count starts again
    assert step([0, 0, -11.0], [float("nan"), 0, 0]) == 0 and guard.growth is None  # no factor: multipliers ignored
    assert step([12.0, 0, 0]) == 1 and guard.violated == (11.0, 12.0) and guard.growth is None
    guard.reset()
    assert guard.violated is None and step([50.0, 0, 0]) == 0
    assert step([10.0, 0, 0]) == 0 and step([0, 10.0, 0]) == 0 and step([0, 0, 10.0]) == 0  # at the bound: not above
    assert step([10.5, 0, 0]) == 0 and step([10.5, 0, 0]) == 1 and guard.violated == (10.5, 10.5)
    both = _DivergenceGuard(2, 3, 1, 100.0, 10.0)
    assert int(both(np.zeros(2), 0.0, np.zeros(3), np.zeros(2), np.array([float("nan"), 0, 0]), np.zeros(1))) == 1
    assert both.growth == np.inf and both.violated is None
    plant = systems.mass_spring_plant()
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(InvalidSettingsError, match="violation"):
            DirectCollocation(plant, knots=20, violation=bad)
