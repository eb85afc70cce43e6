"""calH(t) (eq. (8) [lin_hamiltoniansys]): AD versus the paper's block formula, printed matrices, Hamiltonian form."""

import numpy as np
import pytest

import orbitlib as ol
from orbitlib.paper import systems
from orbitlib.core.floquet import symplectic_J
from orbitlib.core.linearization import assemble_calH, reorder_permutation


@pytest.fixture(scope="module", params=["ms-printed", "ms-derived", "ms-hale", "sat", "rayleigh", "hopf3"])
def lin(request, rayleigh, hopf3):
    if request.param == "rayleigh":
        return rayleigh["lin"]
    if request.param == "hopf3":
        return hopf3["lin"]
    if request.param == "sat":
        return ol.linearize(ol.hamiltonian_system(systems.satellite_problem()))
    return ol.linearize(ol.hamiltonian_system(systems.mass_spring_problem(request.param.split("-")[1])))


def test_autodiff_calH_equals_the_block_formula(lin):
    ad = ol.linearize(lin.hamiltonian, route="automatic differentiation")
    assert ad.route == "automatic differentiation"
    for t in np.linspace(0, lin.period, 9):
        assert np.allclose(ad.calH(t), assemble_calH(ad.blocks(t)), atol=1e-10)


def test_the_orbit_formulas_give_the_autodiff_linearization(lin):
    """For a model derived through Hale's frame the default route takes the blocks on the orbit from closed forms
    (two n x n solves, TransverseSystem.on_orbit_fn) and assembles calH: the same blocks and calH as automatic
    differentiation of X_H, to 1e-10, at 9 phases; a model stated in transverse coordinates keeps automatic
    differentiation, and refuses the formulas."""
    system = lin.hamiltonian.problem.system
    ad = ol.linearize(lin.hamiltonian, route="automatic differentiation")
    if system.model_fns is None:
        assert lin.route == "automatic differentiation"
        with pytest.raises(ValueError, match="embedding"):
            ol.linearize(lin.hamiltonian, route="orbit formulas")
        return
    assert lin.route == "orbit formulas"
    for t in np.linspace(0, lin.period, 9):
        assert np.allclose(lin.calH(t), ad.calH(t), atol=1e-10, rtol=0)
        b, c = lin.blocks(t), ad.blocks(t)
        for name in ("A", "Rbar", "Q", "W00", "W0a", "Wa0", "f0tilde"):
            assert np.allclose(getattr(b, name), getattr(c, name), atol=1e-10, rtol=0), name


def _both_routes(lin):
    """The linearization as given and by automatic differentiation (for a model stated in transverse coordinates the
    two are the same route): the structure tests must hold for the matrix AD computes, not only for the assembled
    one."""
    return lin, ol.linearize(lin.hamiltonian, route="automatic differentiation")


def test_calH_is_a_hamiltonian_matrix(lin):
    J = symplectic_J(lin.n)
    Jk = symplectic_J(lin.n - 1)
    for each in _both_routes(lin):
        for t in np.linspace(0, lin.period, 7):
            H = each.calH(t)
            assert np.allclose(J @ H + H.T @ J, 0.0, atol=1e-10)
            Ham = each.Ham(t)
            assert np.allclose(Jk @ Ham + Ham.T @ Jk, 0.0, atol=1e-10)  # eq. (13) [simplectic_diff]


def test_reordered_matrix_has_the_structure_of_eq_lin_hamiltoniansys_new(lin):
    n = lin.n
    for each in _both_routes(lin):
        for t in np.linspace(0, lin.period, 5):
            R = each.calH_reordered(t)
            assert np.allclose(R[:, 0], 0.0, atol=1e-10) and np.allclose(R[1, :], 0.0, atol=1e-10)
            assert np.allclose(R[2:, 2:], each.Ham(t), atol=1e-10)
    S = reorder_permutation(n)
    assert np.allclose(S @ S.T, np.eye(2 * n))


def test_mass_spring_calH_is_the_printed_matrix(ms_lin):
    for t in np.linspace(0, 2 * np.pi, 11):
        c, s = np.cos(t), np.sin(t)
        printed = np.array([[0, 0, -0.5 * c * c, 0.5 * s * c], [0, 0, 0.5 * s * c, -0.5 * s * s],
                            [0, 0, 0, 0], [0, -2, 0, 0]])
        assert np.allclose(ms_lin.calH(t), printed, atol=1e-14)


def test_satellite_calH_is_the_printed_matrix(sat_lin):
    printed = np.array([[0, -2, 0, 0, 0, 0], [0, 0, 1, 0, 0, 0], [0, -1, 0, 0, 0, -0.5], [0, 0, 0, 0, 0, 0],
                        [0, -0.1, 0, 2, 0, 1], [0, 0, 0, 0, -1, 0]])
    for t in (0.0, 1.0, 5.0):
        assert np.allclose(sat_lin.calH(t), printed, atol=1e-14)
