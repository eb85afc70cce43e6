"""Monodromy along Gamma_0: the paper's printed matrix, an independent integrator, Lemma 3 and Prop. 1."""

import numpy as np
import pytest
import scipy.linalg as sla
from hypothesis import given, strategies as st
from scipy.integrate import solve_ivp

import orbitlib as ol
from orbitlib.core.floquet import split_multipliers, stable_subspace, symplectic_J, symplecticity_error
from orbitlib.paper.registry import load_registry


def _printed(prefix):
    return {r.id: r for r in load_registry() if r.id.startswith(prefix)}


def test_mass_spring_monodromy_reproduces_the_printed_matrix_and_multipliers(ms_lin):
    mono = ol.monodromy(ms_lin)
    for pid, ref in _printed("ms.monodromy.").items():
        i, j = int(pid[-2]), int(pid[-1])
        assert abs(mono.full[i, j] - ref.paper_value) <= ref.tolerance, pid
    eig = _printed("ms.eig.")
    assert abs(mono.multipliers.unstable[0] - eig["ms.eig.large"].paper_value) <= eig["ms.eig.large"].tolerance
    assert abs(mono.multipliers.stable[0] - eig["ms.eig.small"].paper_value) <= eig["ms.eig.small"].tolerance


def test_M_Ham_matches_an_independent_integrator(ms_lin, hopf3):
    for lin in (ms_lin, hopf3["lin"]):
        T = lin.period
        k = lin.n - 1
        sol = solve_ivp(lambda t, y: (lin.Ham(t) @ y.reshape(2 * k, 2 * k)).ravel(), [0, T], np.eye(2 * k).ravel(),
                        method="DOP853", rtol=1e-12, atol=1e-12)
        ref = sol.y[:, -1].reshape(2 * k, 2 * k)
        M = ol.monodromy(lin).M_Ham
        assert np.max(np.abs(M - ref)) < 1e-8 * np.max(np.abs(ref))


def test_structure_of_lemma_3_2_and_proposition_3_2(ms_lin, rayleigh, hopf3):
    for lin in (ms_lin, rayleigh["lin"], hopf3["lin"]):
        mono = ol.monodromy(lin)
        k = lin.n - 1
        assert mono.block_triangular_error < 1e-10
        assert mono.block_consistency_error < 1e-9  # two separate integrations at rtol 1e-12
        assert mono.trivial_multiplier_error < 1e-5  # a Jordan block: computed split ~ sqrt(eps |M|)
        assert mono.multipliers.hyperbolic
        assert len(mono.multipliers.unstable) == k and np.all(np.abs(mono.multipliers.unstable) > 1)
        assert mono.multipliers.reciprocal_pair_error < 1e-8
        scale = np.max(np.abs(mono.M_Ham)) ** 2
        assert mono.symplecticity_error_Ham < 1e-12 * max(1.0, scale)


def test_monodromy_from_another_phase_is_similar(ms_lin):
    """M(t + T, t) = M(t, 0) M(T, 0) M(t, 0)^{-1} has the same multipliers (eq. (I.1) [shift_monodromy_app])."""
    a = ol.monodromy(ms_lin)
    b = ol.monodromy(ms_lin, phase=1.234)
    assert np.allclose(np.sort(np.abs(a.multipliers.unstable)), np.sort(np.abs(b.multipliers.unstable)), rtol=1e-9)


@given(st.integers(1, 3), st.integers(0, 10_000))
def test_split_multipliers_pairs_reciprocals_of_random_symplectic_matrices(k, seed):
    rng = np.random.default_rng(seed)
    S = rng.normal(size=(2 * k, 2 * k))
    S = 0.5 * (S + S.T)
    M = sla.expm(symplectic_J(k) @ S)  # exp(J S) with S symmetric is symplectic
    assert symplecticity_error(M) < 1e-8 * max(1.0, np.max(np.abs(M))) ** 2
    split = split_multipliers(M)
    if not split.hyperbolic:
        return
    assert np.allclose(split.unstable * split.stable, 1.0)
    assert split.reciprocal_pair_error < 1e-6
    V = stable_subspace(M, k)
    # invariance: M V = V L for some L with eigenvalues inside the unit circle
    L = np.linalg.lstsq(V, M @ V, rcond=None)[0]
    assert np.allclose(M @ V, V @ L, atol=1e-8 * max(1.0, np.max(np.abs(M))))
    assert np.all(np.abs(np.linalg.eigvals(L)) < 1)


@given(st.integers(1, 12), st.integers(1, 4), st.integers(0, 2 ** 16), st.booleans())
def test_ordered_product_is_the_loop_over_the_segments_in_their_order(N, d, seed, complex_):
    """ordered_product's pairwise batches equal factors[-1] @ ... @ factors[0] (the monodromy's order, a later
    segment on the left), for odd and even N, real and complex; an empty stack is refused."""
    from orbitlib.core.periodic_qr import ordered_product

    rng = np.random.default_rng(seed)
    F = rng.standard_normal((N, d, d)) + (1j * rng.standard_normal((N, d, d)) if complex_ else 0)
    loop = np.eye(d)
    for factor in F:
        loop = factor @ loop
    got = ordered_product(F)
    assert got.dtype == loop.dtype
    assert np.allclose(got, loop, rtol=1e-12, atol=1e-12 * np.max(np.abs(loop)))
    with pytest.raises(ValueError, match="nonempty"):
        ordered_product(np.zeros((0, d, d)))
