"""Periodic orbits by shooting, against independent references (event-based period, Liouville, closed forms)."""

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp

import orbitlib as ol
from orbitlib import examples
from orbitlib.paper import systems
from orbitlib.errors import OrbitIsEquilibriumError, OrbitNotClosedError
from orbitlib.core.orbit import orbit_from_function


def test_rayleigh_period_matches_poincare_return_times(rayleigh):
    f = lambda t, z: [z[1], -z[0] + (1 - z[1] ** 2) * z[1]]  # noqa: E731
    ev = lambda t, z: z[0]  # noqa: E731
    ev.direction = 1.0
    sol = solve_ivp(f, [0, 120], [0.0, 1.2], events=ev, rtol=1e-12, atol=1e-12, method="DOP853")
    crossings = sol.t_events[0]
    assert abs(np.diff(crossings)[-1] - rayleigh["orbit"].period) < 1e-8


def test_rayleigh_floquet_multiplier_obeys_liouville(rayleigh):
    """prod(mu) = exp(int_0^T div f(gamma(t)) dt); div f = 1 - 3 z2^2 for the Rayleigh oscillator."""
    orb = rayleigh["orbit"]
    integral = quad(lambda t: 1 - 3 * orb(t)[1] ** 2, 0, orb.period, limit=200, epsabs=1e-13)[0]
    mu = orb.floquet_multipliers
    assert abs(mu[0] - 1) < 1e-8
    assert abs(np.prod(mu).real - np.exp(integral)) < 1e-9 * max(1.0, np.exp(integral))


def test_orbit_interpolant_satisfies_the_ode(rayleigh):
    orb = rayleigh["orbit"]
    t = np.linspace(0, orb.period, 77)
    resid = orb.gamma(t, 1) - np.stack([rayleigh["system"].drift(z) for z in orb(t)])
    assert np.max(np.abs(resid)) < 1e-9


def test_hopf_multipliers_have_their_closed_form(hopf3):
    orb = hopf3["orbit"]
    assert abs(orb.period - 2 * np.pi) < 1e-10
    mu = np.sort(np.abs(orb.floquet_multipliers))
    assert np.allclose(mu, np.sort([np.exp(-4 * np.pi), 1.0, np.exp(2 * np.pi * 0.3)]), rtol=1e-7)


def test_no_orbit_near_the_guess_raises():
    damped = ol.ControlSystem(lambda z: [z[1], -z[0] - 0.5 * z[1]], lambda z: [[0], [1]], 2, 1, "damped")
    with pytest.raises((OrbitNotClosedError, OrbitIsEquilibriumError)):
        ol.find_periodic_orbit(damped, [1.0, 0.0], 6.0)


def test_equilibrium_guess_raises():
    with pytest.raises(OrbitIsEquilibriumError, match="equilibrium"):
        ol.find_periodic_orbit(examples.rayleigh_system(), [0.0, 0.0], 6.6)


def test_orbit_from_function_checks_the_dynamics():
    system = systems.mass_spring_system()
    orb = systems.mass_spring_orbit()
    assert orb.interpolation_error < 1e-12 and np.allclose(np.abs(orb.floquet_multipliers), 1.0, atol=1e-8)
    with pytest.raises(OrbitNotClosedError, match="not a periodic orbit"):
        orbit_from_function(system, lambda t: np.array([np.cos(t), np.sin(t)]), 2 * np.pi)
