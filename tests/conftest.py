"""Shared fixtures: the paper's problems and their linearizations, built once per test session."""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

import orbitlib as ol
from orbitlib import examples
from orbitlib.paper import systems

settings.register_profile("ci", max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow],
                          derandomize=True)
settings.register_profile("dev", max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


@pytest.fixture(scope="session")
def ms_lin():
    """Linearization of the mass-spring problem as printed (Section 6.1)."""
    return ol.linearize(ol.hamiltonian_system(systems.mass_spring_problem("printed")))


@pytest.fixture(scope="session")
def sat_lin():
    """Linearization of the satellite problem as printed (Section 6.2)."""
    return ol.linearize(ol.hamiltonian_system(systems.satellite_problem("printed")))


@pytest.fixture(scope="session")
def rayleigh():
    """Rayleigh oscillator: orbit, Hale frame, transverse system and problem."""
    system = examples.rayleigh_system()
    orbit = ol.find_periodic_orbit(system, [0.0, 1.2], 6.6)
    frame = ol.hale_frame(orbit)
    tsys = ol.transverse_system(system, frame)
    problem = ol.OrbitalProblem(tsys, ol.QuadraticCost([[1.0]], [[1.0]]))
    return {"system": system, "orbit": orbit, "frame": frame, "tsys": tsys, "problem": problem,
            "lin": ol.linearize(ol.hamiltonian_system(problem))}


@pytest.fixture(scope="session")
def hopf3():
    """3-state system with an open-loop unstable, controllable transverse direction."""
    system = examples.hopf_unstable_direction_system()
    orbit = ol.find_periodic_orbit(system, [1.0, 0.0, 0.0], 6.0)
    frame = ol.hale_frame(orbit)
    tsys = ol.transverse_system(system, frame)
    problem = ol.OrbitalProblem(tsys, ol.QuadraticCost(np.eye(2), [[1.0]]))
    return {"system": system, "orbit": orbit, "frame": frame, "tsys": tsys, "problem": problem,
            "lin": ol.linearize(ol.hamiltonian_system(problem))}


# Wall time only (what is tested does not change): the longest items start first and `make test` hands the two
# workers one item at a time (--maxschedchunk 1, two queued per worker), so no long item starts last while the other
# worker idles. Items that compute a cached result come before the items that load it, so that no worker waits on
# another's lock: worker 1 starts with the report's tables and then notebook 10 (table 2), worker 2 with the satellite
# and hopf3 cases (notebooks 05-08 and 11 load them); the cart-pole's L (its test) comes before notebook 13.
_LONG_FIRST = (
    "tests/paper/test_reproduction.py::test_match_rows_are_within_tolerance",
    "test_notebook_executes[10_example_satellite]",
    "tests/paper/test_cases.py::test_the_paper_end_to_end[satellite]",
    "tests/paper/test_cases.py::test_the_paper_end_to_end[hopf3]",
    "tests/examples/test_cartpole.py::test_series_matches_the_lamination_for_n_4",
    "test_notebook_executes[13_cartpole]",
    "test_notebook_executes[12_your_own_system]",
    "test_notebook_executes[09_example_mass_spring]",
    "tests/paper/test_cases.py::test_the_paper_end_to_end[mass-spring]",
    "tests/cli/test_your_own_system.py::test_the_lamination_region_and_its_end_are_reported",
    "test_notebook_executes[05_continuation]",
    "test_notebook_executes[11_three_state_system]",
)


def pytest_collection_modifyitems(items):
    def rank(item):
        return next((i for i, key in enumerate(_LONG_FIRST) if key in item.nodeid), len(_LONG_FIRST))

    items.sort(key=rank)  # stable: the rest keeps its order
