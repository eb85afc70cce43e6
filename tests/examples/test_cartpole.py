"""The cart-pole (orbitlib.examples.cartpole_*): an underactuated n = 4, m = 1 system the paper does not treat.

From the orbit of a conservative system (a member of a three-parameter family, selected by its energy, momentum
and centre of mass) through Hale's numerically computed frame, the hypotheses of Theorem 3 and the periodic Riccati
equation to the nonlinear feedback of the power series (orbitlib.synthesis.series), checked against the collocation
optimum, the linear feedback and the lamination L (Proposition 3, 3-dimensional fibres).
"""

import numpy as np
import pytest

import orbitlib as ol
from orbitlib import examples
from orbitlib.control.collocation import OCPSettings, optimal_cost
from orbitlib.errors import InvalidSystemError
from orbitlib.synthesis.lamination import LaminationSettings
from orbitlib.synthesis.series import solve_series

MU = 0.1


@pytest.fixture(scope="module")
def cart():
    orbit = examples.cartpole_orbit(1.0)
    frame = ol.hale_frame(orbit)
    problem = ol.OrbitalProblem(ol.transverse_system(orbit.system, frame), ol.QuadraticCost(np.eye(3), [[1.0]]))
    ham = ol.hamiltonian_system(problem)
    lq = ol.linearize(ham).periodic_lq()
    ric = ol.solve_periodic_riccati(lq)
    return dict(orbit=orbit, frame=frame, problem=problem, ham=ham, lq=lq, ric=ric,
                series=solve_series(problem, ric, degree=5))


def test_parameters_are_the_cited_ones():
    p = examples.CARTPOLE_PARAMETERS
    assert p["pole_mass"] / p["cart_mass"] == pytest.approx(MU)


def test_orbit_is_the_selected_member_of_the_family(cart):
    """Energy -mu cos(1), zero momentum and the centre of mass at 0 along the whole orbit; all multipliers 1."""
    orbit = cart["orbit"]
    G = orbit.gamma(np.linspace(0.0, orbit.period, 201))
    E = np.array([examples.cartpole_energy(z) for z in G])
    assert np.max(np.abs(E + MU * np.cos(1.0))) < 1e-11
    assert np.max(np.abs([examples.cartpole_momentum(z) for z in G])) < 1e-11
    assert np.max(np.abs([examples.cartpole_center_of_mass(z) for z in G])) < 1e-11
    assert np.max(np.abs(G[:, 1])) == pytest.approx(1.0, abs=1e-6)  # the swing's amplitude
    assert np.max(np.abs(orbit.floquet_multipliers - 1.0)) < 1e-5  # conservative, with a symmetry: all at 1
    assert orbit.period > 2 * np.pi / np.sqrt(1 + MU)  # larger swings are slower


def test_small_swings_have_the_linearized_period():
    """As the amplitude a -> 0 the period tends to 2 pi / sqrt(1 + mu) (the linearization), with an O(a^2) gap."""
    T0 = 2 * np.pi / np.sqrt(1 + MU)
    gaps = [examples.cartpole_orbit(a).period / T0 - 1 for a in (0.1, 0.05)]
    assert 0 < gaps[1] < gaps[0] < 1e-2
    assert gaps[0] / gaps[1] == pytest.approx(4.0, rel=0.02)


def test_hypotheses_and_periodic_riccati(cart):
    """Theorem 3's hypotheses hold; P(t) solves the PRE with a stabilizing feedback (multipliers in the disc)."""
    report = ol.check_hypotheses(cart["lq"])
    assert report.ok, report.messages()
    ric = cart["ric"]
    assert ric.residual < 1e-9
    assert np.max(np.abs(ric.closed_loop_multipliers)) < 0.5
    mono = ol.monodromy(ol.linearize(cart["ham"]))
    assert mono.multipliers.reciprocal_pair_error < 1e-8


@pytest.mark.parametrize("xa", [(0.3, 0.0, 0.0), (0.0, 0.3, 0.0), (0.0, 0.0, -0.3)])
def test_series_feedback_is_near_optimal(cart, xa):
    """J(series, d = 5) within 1e-3 of the collocation optimum and below J(linear PRE feedback)."""
    problem, ric, series = cart["problem"], cart["ric"], cart["series"]
    plant = ol.Plant.from_transverse(problem)
    x0 = np.r_[0.0, xa]
    settings = OCPSettings(scheme="hermite-simpson", knots=300, horizon=20.0, screen_scheme=None,
                           guesses=("linear closed loop",))
    J_opt = optimal_cost(plant, ric, x0, settings).best.cost
    J_lin = ol.converged_linear_cost(plant, ric, x0).cost
    fn = series.casadi_feedback()
    J_ser = ol.simulate_feedback(plant, lambda s: fn(s), x0, 40.0).cost
    assert abs(J_ser / J_opt - 1) < 1e-3, (J_ser, J_opt)
    assert J_ser < J_lin and J_lin / J_opt - 1 > 1e-5, (J_ser, J_lin, J_opt)


def test_series_matches_the_lamination_for_n_4(cart):
    """L with 3-dimensional fibres (a complex pair of stable multipliers) against the series: H = 0 and omega = 0 on
    L; along each trajectory of L, |V_d - V_L| falls like |xa|^(d+1) (median slope); each degree is closer to L."""
    assert np.any(np.abs(np.imag(cart["ric"].closed_loop_multipliers)) > 1e-6)  # the complex normal form is used
    # the L of notebook 13 (disk-cached): compute_lamination on this problem inside Hale's coordinates
    lam = examples.cartpole_lamination(LaminationSettings(phases=8, directions=12, s_samples=61, radius=0.5))
    assert lam.max_H < 1e-8 and lam.max_omega < 1e-8
    q = lam.q[np.isfinite(lam.V)]
    r = np.linalg.norm(q[:, 1:cart["problem"].n], axis=1)
    in_band = (r > 0.05) & (r < 0.1)
    band = []
    for d in (2, 3, 4, 5):
        series = cart["series"].truncated(d)
        slopes = series.slopes_along(lam)
        assert len(slopes) > 0.8 * lam.q.shape[0] * lam.q.shape[1]
        if d <= 4:
            assert abs(np.median(slopes) - (d + 1)) < 0.5, (d, np.median(slopes))
        err = np.abs(series.V(q[in_band, :cart["problem"].n]) - lam.V[np.isfinite(lam.V)][in_band])
        band.append(float(err.max(initial=0.0)))
    assert all(b < a for a, b in zip(band, band[1:])), band  # degree by degree closer to L


@pytest.mark.parametrize("kwargs", [dict(amplitude=0.0), dict(amplitude=np.pi), dict(amplitude=1.0, mass_ratio=-1)])
def test_bad_parameters_are_refused(kwargs):
    with pytest.raises(InvalidSystemError):
        examples.cartpole_orbit(**kwargs)
