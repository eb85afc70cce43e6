"""The cost of eq. (5) [cost_new_coordinates]: validation of Q(x0) >= 0 and R > 0, periodic Q, normalisation."""

import casadi as ca
import numpy as np
import pytest

import orbitlib as ol
from orbitlib.paper import systems
from orbitlib.errors import InvalidCostError


def test_cost_validation_messages():
    sys_ = systems.mass_spring_printed()
    with pytest.raises(InvalidCostError, match="positive definite"):
        ol.OrbitalProblem(sys_, ol.QuadraticCost([[1.0]], [[0.0]]))
    with pytest.raises(InvalidCostError, match="semidefinite"):
        ol.OrbitalProblem(sys_, ol.QuadraticCost([[-1.0]], [[1.0]]))
    with pytest.raises(InvalidCostError, match="1x1"):
        ol.OrbitalProblem(sys_, ol.QuadraticCost(np.eye(2), [[1.0]]))
    with pytest.raises(InvalidCostError, match="periodic"):
        ol.OrbitalProblem(sys_, ol.QuadraticCost(lambda x0: [[1 + 0.1 * x0]], [[1.0]]))
    with pytest.raises(InvalidCostError, match="semidefinite"):
        ol.OrbitalProblem(sys_, ol.QuadraticCost(lambda x0: [[ca.sin(x0)]], [[1.0]]))


def test_phase_dependent_Q_enters_calH_and_the_riccati_equation():
    """Q(x0) = 2 + cos(x0): the p1 row of calH carries -Q(t), and P(t) solves the PRE with it."""
    problem = systems.mass_spring_problem().with_cost(Q=lambda x0: [[2 + ca.cos(x0)]])
    lin = ol.linearize(ol.hamiltonian_system(problem))
    for t in np.linspace(0, 2 * np.pi, 7):
        assert np.isclose(lin.calH(t)[3, 1], -(2 + np.cos(t)))
    sol = ol.solve_periodic_riccati(lin.periodic_lq())
    assert sol.residual < 1e-9
    const = ol.solve_periodic_riccati(ol.linearize(ol.hamiltonian_system(systems.mass_spring_problem())).periodic_lq())
    assert not np.allclose(sol(1.0), const(1.0), rtol=1e-3)


def test_stage_cost_is_the_integrand():
    problem = systems.satellite_problem()
    assert np.isclose(problem.stage_cost([0.3, 0.2, -0.1], [0.5]), 0.5 * 0.1 * 0.2**2 + 0.25)
