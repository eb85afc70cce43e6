"""Proposition 2 on the paper's examples: the family Gamma(e) of invariant circles of H, its return time tau(e)
and where normal hyperbolicity is lost."""

import numpy as np

import orbitlib as ol
from orbitlib.paper import systems
from orbitlib.synthesis.continuation import continue_family, hyperbolicity_gap


def test_family_of_invariant_circles(ms):
    """Proposition 2: Gamma(e) on H = e with return time tau(e), tau(0) = T, through a smooth branch."""
    problem, ham, _ = ms
    fam = continue_family(ham, 0.3, step=0.1)
    assert "reached e = 0.3" in fam.stop_reason and "reached e = -0.3" in fam.stop_reason
    c0 = fam.circle(0.0)
    assert abs(c0.tau - 2 * np.pi) < 1e-10 and np.allclose(c0.q0, 0.0)
    for c in fam.circles:
        assert abs(ham.H(c.q0) - c.e) < 1e-9  # on the level set H = e
        end = ham.flow(c.q0, [0.0, c.tau])[-1]
        assert abs(end[0] - 2 * np.pi) < 1e-7 and np.allclose(end[1:], c.q0[1:], atol=1e-7)  # closes after tau(e)
        assert hyperbolicity_gap(c.monodromy) > 0.5
    assert np.all(np.diff(fam.tau) > 0)  # tau increases with e on this branch


def test_satellite_family_loses_normal_hyperbolicity_for_positive_e():
    ham = ol.hamiltonian_system(systems.satellite_problem())
    fam = continue_family(ham, 0.2, step=0.02)
    assert "normal hyperbolicity lost" in fam.stop_reason and "reached e = -0.2" in fam.stop_reason
    assert 0.005 < fam.e.max() < 0.1
