"""The walled Van der Pol oscillator (orbitlib.examples.impact_oscillator), rigid and with a smooth contact: its
multipliers against Liouville's closed form, the contact law's restitution, and the smoothing conjecture's
convergence of the orbit, the multiplier and the Riccati solution as eps -> 0."""

import numpy as np
import pytest

import orbitlib as ol
from orbitlib.examples import impact_oscillator as io


def test_the_rigid_multiplier_is_liouville_s_closed_form():
    """The half-period map's multiplier from the monodromy equals e^2 exp(mu int (1 - x^2) dt) over the flight to
    1e-9 (measured 3e-12): det Xi = e^2 exactly (the velocity jump with the symmetry), no variational equation in
    the closed form."""
    mu, e = 0.5, 0.6
    system = io.walled_vdp(mu, 1.0, e)
    orbit = ol.find_hybrid_orbit(system, [-1.0, 1.0], 2.0, rtol=1e-12)
    assert abs(np.linalg.det(orbit.impact.saltation) - e ** 2) < 1e-12
    t = np.linspace(0.0, orbit.period, 4001)
    x = orbit.sample(t)[:, 0]
    quad = np.sum(0.5 * ((1 - x[1:] ** 2) + (1 - x[:-1] ** 2)) * np.diff(t))  # trapezoid: O(h^2) ~ 1e-8
    closed = e ** 2 * np.exp(mu * quad)
    assert abs(orbit.floquet_multipliers[1].real - io.liouville_multiplier(orbit)) < 1e-9
    assert abs(closed - io.liouville_multiplier(orbit)) < 1e-7


def test_the_smooth_contact_has_the_restitution_and_a_liouville_multiplier():
    """zeta from contact_damping gives exp(-pi zeta / sqrt(1 - zeta^2)) = e to rounding; on the smooth model at eps =
    1e-2 the monodromy's multiplier equals Liouville's exp(int div f dt) to 1e-7 (measured 1.1e-8: the variational
    equations through the stiff contact are the less accurate route; the damper enters div f), and the symmetry
    reset's saltation matrix is -I."""
    zeta = io.contact_damping(0.6)
    assert abs(np.exp(-np.pi * zeta / np.sqrt(1 - zeta ** 2)) - 0.6) < 1e-15
    system = io.smoothed_walled_vdp(1e-2)
    orbit = ol.find_hybrid_orbit(system, [0.0, 1.86], 0.6, segments=16, rtol=1e-12, tol=1e-9)
    assert np.abs(orbit.impact.saltation + np.eye(2)).max() < 1e-12
    assert abs(orbit.floquet_multipliers[1].real - io.liouville_multiplier(orbit)) < 1e-7


def test_the_smooth_models_converge_to_the_rigid_one_at_first_order():
    """From eps = 1e-2 to 2.5e-3: the orbit's speed at x = 0, the multiplier, P, the gain and the closed-loop
    multiplier at that point, far from the contacts, approach the rigid model's monotonically, with fitted slopes >=
    0.8 (measured 1.00, 0.94, 1.04, 1.04, 0.92); P is resolved at every eps (its spread between two tolerances below a
    tenth of its error); the tube radius of the phase-indexed coordinates at the contact shrinks like eps^2 (slope >=
    1.8: measured 2.0)."""
    st = io.smoothing_study((1e-2, 5e-3, 2.5e-3), rtol=1e-11)
    errors, slopes = st.errors(), st.slopes()
    assert st.resolved.all()
    for name in ("orbit (v_top)", "multiplier", "P", "gain", "closed-loop multiplier"):
        assert np.all(np.diff(errors[name]) < 0), name
        assert slopes[name] >= 0.8, (name, slopes[name])
    assert io.log_slope(st.eps, [p.tube_radius for p in st.points]) >= 1.8
    assert st.rigid.tube_radius > 0.1


def test_bad_parameters_are_refused():
    with pytest.raises(ValueError, match="restitution"):
        io.walled_vdp(restitution=1.0)
    with pytest.raises(ValueError, match="eps"):
        io.smoothed_walled_vdp(0.0)
    with pytest.raises(ValueError, match="planar"):
        io.liouville_multiplier(ol.find_hybrid_orbit(ol.examples.walkers.compass_gait(), [-0.22, 0.32, 1.1, 0.38],
                                                     0.73))
