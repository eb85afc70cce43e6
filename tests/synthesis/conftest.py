"""The mass-spring problem (as derived), its Hamiltonian system and PRE, and its case's lamination and feedback:
built once for the synthesis tests."""

import pytest

import orbitlib as ol
from orbitlib.paper import systems
from orbitlib.paper.cases import build_case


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
