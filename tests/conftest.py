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
