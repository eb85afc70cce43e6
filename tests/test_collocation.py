"""Direct collocation: convergence to the Hamiltonian-shooting value, schemes, typed IPOPT errors, multi-start."""

import numpy as np
import pytest

import orbitlib as ol
from orbitlib.paper import systems
from orbitlib.control.collocation import SCHEMES, DirectCollocation, multistart
from orbitlib.errors import IpoptError
from orbitlib.control.simulate import simulate_linear_feedback
from orbitlib.synthesis.stable_manifold import cost_to_go_by_shooting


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
