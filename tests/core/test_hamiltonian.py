"""H, ubar and X_H (eq. (7) [hamiltoniansys]) against the paper's printed flows; Lemma 2; conservation of H."""

import numpy as np
import pytest
from hypothesis import given, strategies as st

import orbitlib as ol
from orbitlib.paper import systems
from orbitlib.core.hamiltonian import conservation_error, gamma0_invariance_error


def _printed_mass_spring_flow(q):
    """The Hamiltonian flow printed in Section 6.1 (consistent with the printed model)."""
    x0, x1, p0, p1 = q
    G = -p0 * np.cos(x0) + p1 * (2 * x1 + 1) * np.sin(x0)
    return np.array([
        1 + 0.5 * G * np.cos(x0),
        -0.5 * (2 * x1 + 1) * G * np.sin(x0),
        0.25 * (2 * p0 * np.sin(x0) + 2 * p1 * (2 * x1 + 1) * np.cos(x0)) * G,
        p1 * G * np.sin(x0) - 2 * x1,
    ])


def _printed_satellite_flow(q):
    """The Hamiltonian flow printed in Section 6.2, with f0 = (1+x1)^-2 - 1 and f2 = (1+x1)^-3 - (1+x1)^-2 + x1."""
    x0, x1, x2, p0, p1, p2 = q
    f0 = (1 + x1) ** -2 - 1
    f2 = (1 + x1) ** -3 - (1 + x1) ** -2 + x1
    df0 = -2 * (1 + x1) ** -3
    df2 = -3 * (1 + x1) ** -4 + 2 * (1 + x1) ** -3 + 1
    return np.array([1 + f0, x2, -p2 / 2 - x1 + f2, 0.0, -p0 * df0 - p2 * df2 + p2 - x1 / 10, -p1])


@given(st.lists(st.floats(-1, 1), min_size=4, max_size=4))
def test_mass_spring_vector_field_equals_the_printed_flow(v):
    ham = ol.hamiltonian_system(systems.mass_spring_problem("printed"))
    q = np.array([3 * v[0], 0.3 * v[1], v[2], v[3]])
    assert np.allclose(ham.vector_field(q), _printed_mass_spring_flow(q), atol=1e-12)


@given(st.lists(st.floats(-1, 1), min_size=6, max_size=6))
def test_satellite_vector_field_equals_the_printed_flow(v):
    ham = ol.hamiltonian_system(systems.satellite_problem("printed"))
    q = np.array([3 * v[0], 0.3 * v[1], v[2], v[3], v[4], v[5]])
    assert np.allclose(ham.vector_field(q), _printed_satellite_flow(q), atol=1e-12)


def test_ubar_minimises_the_pre_hamiltonian(rayleigh):
    """H_d(x, p, ubar + d) - H_d(x, p, ubar) = d^T R d > 0 and H = H_d(x, p, ubar)."""
    problem = rayleigh["problem"]
    ham = ol.hamiltonian_system(problem)
    tsys = problem.system
    rng = np.random.default_rng(4)
    for _ in range(10):
        q = np.r_[rng.uniform(0, 6), rng.normal(scale=0.1), rng.normal(size=2)]
        x, p = q[:2], q[2:]

        def H_d(u):
            return p @ tsys.rhs(x, u) + problem.stage_cost(x, u)

        ub = ham.ubar(q)
        assert np.isclose(ham.H(q), H_d(ub), atol=1e-12)
        for d in rng.normal(size=(3, 1)):
            assert np.isclose(H_d(ub + d) - H_d(ub), d @ problem.R @ d, atol=1e-10)


@pytest.mark.parametrize("model", ["printed", "derived", "hale"])
def test_gamma0_is_invariant_lemma_3_1(model):
    ham = ol.hamiltonian_system(systems.mass_spring_problem(model))
    assert gamma0_invariance_error(ham) < 1e-12


def test_gamma0_is_invariant_in_hale_frames(rayleigh, hopf3):
    for case in (rayleigh, hopf3):
        assert gamma0_invariance_error(ol.hamiltonian_system(case["problem"])) < 1e-10


@pytest.mark.parametrize("name", ["ms", "sat"])
def test_H_is_conserved_along_the_flow(name):
    problem = systems.mass_spring_problem() if name == "ms" else systems.satellite_problem()
    ham = ol.hamiltonian_system(problem)
    q0 = np.r_[0.3, 0.01 * np.ones(problem.n - 1), 0.005, -0.01 * np.ones(problem.n - 1)]
    assert abs(ham.H(q0)) > 1e-3  # a non-trivial level set
    size = np.max(np.abs(ham.flow(q0, np.linspace(0, 2 * np.pi, 50))))  # the flow grows along the unstable fibre
    assert conservation_error(ham, q0, 2 * np.pi) < 1e-10 * max(1.0, size**2)


def test_H_is_conserved_in_a_hale_frame(hopf3):
    ham = ol.hamiltonian_system(hopf3["problem"])
    q0 = np.array([0.5, 0.01, -0.02, 0.01, 0.03, -0.01])
    assert conservation_error(ham, q0, 1.0) < 1e-10
