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


def test_a_repelling_cycle_is_found_backward_within_the_probe_budget(monkeypatch):
    """r' = a r (1 - r^2), theta' = 1 with a = -2: the unit circle repels. Forward, the guess falls to the origin (a
    bounded candidate), so the backward run gets the probe's step budget, and it is the backward run that closes; the
    multipliers are 1 and exp(-2 a T) = exp(8 pi)."""
    import casadi as ca
    from orbitlib.core import orbit as orbit_module

    a = -2.0
    system = ol.ControlSystem(lambda z: ca.vertcat(a * z[0] * (1 - z[0] ** 2 - z[1] ** 2) - z[1],
                                                   a * z[1] * (1 - z[0] ** 2 - z[1] ** 2) + z[0]),
                              lambda z: ca.vertcat(0, 1), 2, 1)
    budgets = []
    real = orbit_module.integrate

    def spy(*args, max_num_steps=None, **kwargs):
        budgets.append(max_num_steps)
        return real(*args, max_num_steps=max_num_steps, **kwargs)

    monkeypatch.setattr(orbit_module, "integrate", spy)
    orb = ol.find_periodic_orbit(system, [0.98, 0.0], 6.2)
    assert budgets[:2] == [None, orbit_module.BACKWARD_PROBE_STEPS]
    assert orb.period == pytest.approx(2 * np.pi, rel=1e-10)
    assert np.allclose(np.linalg.norm(orb.gamma(np.linspace(0, orb.period, 7)), axis=1), 1.0, atol=1e-9)
    mu = np.sort(np.abs(orb.floquet_multipliers))
    assert mu[0] == pytest.approx(1.0, abs=1e-7) and mu[1] == pytest.approx(np.exp(8 * np.pi), rel=1e-6)


def test_flow_map_derivatives_agree_with_central_differences():
    """``flow_map``'s ``D_z phi_h`` (CVODES sensitivities) and ``d phi_h / dh = f(phi_h)`` (the vector field at the end
    point) agree with fourth-order central differences of the flow itself, off the orbit and over a long segment."""
    from orbitlib.core.orbit import flow_map
    from orbitlib.examples.oscillator_ring import ring_reference, stuart_landau_ring

    system, ref = stuart_landau_ring(2, (0,)), ring_reference(2, (0,))
    phi = flow_map(system, 1e-12)
    flow = lambda z, h: np.array(phi(z, h)[0], dtype=float).ravel()  # noqa: E731
    z = ref.z0 + np.array([0.05, -0.03, 0.02, 0.04])
    h, eps = 0.7 * ref.period, 3e-3  # differences of the flow: error 2.5e-9 in D, 8e-12 in dh (measured)
    stencil = lambda g: (8 * (g(eps) - g(-eps)) - (g(2 * eps) - g(-2 * eps))) / (12 * eps)  # noqa: E731
    _, D, dh = (np.array(v, dtype=float) for v in phi(z, h))
    D_fd = np.column_stack([stencil(lambda e, i=i: flow(z + e * np.eye(4)[i], h)) for i in range(4)])
    dh_fd = stencil(lambda e: flow(z, h + e))
    assert np.max(np.abs(D - D_fd)) <= 1e-7 * max(1.0, np.max(np.abs(D)))
    assert np.max(np.abs(dh.ravel() - dh_fd)) <= 1e-8 * max(1.0, np.max(np.abs(dh_fd)))
    assert np.max(np.abs(dh.ravel() - system.drift(flow(z, h)))) <= 1e-14 * max(1.0, np.max(np.abs(dh)))


def test_the_shootings_mapped_segments_equal_one_by_one_calls(monkeypatch):
    """The closure residual calls the flow map mapped over all segments (two threads from n = 16, also on a one-CPU
    runner): its residual, Jacobian and segment matrices equal those of the flow map called segment by segment."""
    from orbitlib.core import integrate as integrate_module
    from orbitlib.core.orbit import _closure_residual, flow_map
    from orbitlib.examples.oscillator_ring import ring_reference, stuart_landau_ring

    monkeypatch.setattr(integrate_module, "SEGMENT_THREADS", 2)
    system, ref = stuart_landau_ring(8, (0, 4)), ring_reference(8, (0, 4))
    n, K = system.n, 5  # odd: the last call of the threads has one segment
    assert n >= integrate_module.SEGMENT_THREADS_MIN_DIM
    phi = flow_map(system, 1e-10)
    rng = np.random.default_rng(1)
    Z = ref.z0 + 1e-2 * rng.standard_normal((K, n))
    w = np.r_[Z.ravel(), ref.period]
    kw = dict(f_ref=system.drift(ref.z0), z_ref=ref.z0, cond_fn=None, K=K, n=n, extra=1)
    mapped = integrate_module.segment_map(phi, K, n)
    assert isinstance(mapped, integrate_module.SegmentMap)
    r, J, blocks = _closure_residual(w, phi=mapped, **kw)
    for j in range(K):
        end, D, dh = (np.array(v, dtype=float) for v in phi(Z[j], ref.period / K))
        assert np.array_equal(blocks[j], D)
        assert np.array_equal(r[j * n:(j + 1) * n], end.ravel() - Z[(j + 1) % K])
        assert np.array_equal(J[j * n:(j + 1) * n, -1], dh.ravel() / K)
