"""The mass-spring problem (as derived), its Hamiltonian system and PRE, and its case's lamination and feedback; the
rimless wheel and the compass gait with their hybrid Riccati solutions, linear feedbacks and degree-4 series across
impacts: built once for the synthesis tests."""

import numpy as np
import pytest

import orbitlib as ol
from orbitlib.control.hybrid_loop import hybrid_linear_feedback
from orbitlib.examples import walkers
from orbitlib.paper import systems
from orbitlib.paper.cases import build_case
from orbitlib.synthesis.hybrid_series import solve_hybrid_series


@pytest.fixture(scope="session")
def ms():
    problem = systems.mass_spring_problem("derived")
    ham = ol.hamiltonian_system(problem)
    ric = ol.solve_periodic_riccati(ol.linearize(ham).periodic_lq())
    return problem, ham, ric


@pytest.fixture(scope="session")
def ms_lamination(ms):
    objs = build_case("mass-spring")  # phases=128, s_max=15, s_samples=201, 0.95 < 1 + x1 < 61
    return objs.lamination, objs.feedback


@pytest.fixture(scope="session")
def wheel():
    """The rimless wheel (Q = R = 1): system, orbit, hybrid Riccati solution, linear feedback, series of degree 4."""
    ref = walkers.rimless_wheel_reference()
    system = walkers.rimless_wheel()
    orbit = ol.find_hybrid_orbit(system, [ref.post_impact_state[0], 1.2], 0.5)
    ric = ol.hybrid_riccati(ol.hybrid_transverse(orbit, ol.QuadraticCost([[1.0]], [[1.0]])))
    return system, orbit, ric, hybrid_linear_feedback(ric), solve_hybrid_series(ric, 4)


@pytest.fixture(scope="session")
def gait():
    """The compass gait with a hip torque (Q = 10 I, R = 0.1): the same five objects."""
    system = walkers.compass_gait()
    orbit = ol.find_hybrid_orbit(system, [-0.22, 0.32, 1.1, 0.38], 0.73)
    ric = ol.hybrid_riccati(ol.hybrid_transverse(orbit, ol.QuadraticCost(10 * np.eye(3), [[0.1]])))
    return system, orbit, ric, hybrid_linear_feedback(ric), solve_hybrid_series(ric, 4)
