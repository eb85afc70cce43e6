"""Theorem 1 and Lemmas 5-7: the NHIM splitting along Gamma(e), its rates and growth estimates, and the Floquet frame
of the stable fibres that starts the sweep of L."""

import numpy as np
import pytest

import orbitlib as ol
from orbitlib.paper.cases import CASES
from orbitlib.synthesis.continuation import invariant_circle
from orbitlib.synthesis.lamination import LaminationError
from orbitlib.synthesis.nhim import (circle_transition_matrices, nhim_splitting, splitting_from_segments,
                                     stable_floquet_frame)
from perturbation import assert_tolerance_above_noise, spread_under_perturbation


def test_nhim_splitting_along_gamma0(ms):
    """Theorem 1 and Lemmas 5–7 on Gamma_0: splitting, rates, p0 = 0 on N^s, projectability."""
    problem, ham, ric = ms
    sp = nhim_splitting(ham, invariant_circle(ham, 0.0), segments=64)
    mono = ol.monodromy(ol.linearize(ham))
    assert np.allclose(sp.multipliers_stable, mono.multipliers.stable, rtol=1e-6)
    assert np.allclose(sp.multipliers_unstable, mono.multipliers.unstable, rtol=1e-6)
    assert np.allclose(sp.multipliers_center, 1.0, atol=1e-6)
    assert sp.a < 0.01 and sp.closure < 1e-10
    assert sp.p0_component_of_stable() < 1e-10  # Lemma 5
    assert sp.projectability().min() > 0.1  # Lemma 7: N^s projects onto the xa-space
    # the growth estimates of ineq. (18) [nhim_estimates]
    k = sp.growth["k"]
    assert k[-1] == 200  # a window long enough for a non-normal transient
    assert np.all(sp.growth["log10_stable"] <= np.log10(sp.C_s) + k * np.log10(sp.a) + 1e-9)
    assert np.all(sp.growth["center"] <= sp.C_c * (1 + k) * (1 + 1e-9))
    # the NHIM definition's products (ineq. (II.2) [nhim_contraction_appdx]) for rho = 0..3 decay exponentially
    # (the centre grows only linearly)
    for rho in range(4):
        stable, unstable = sp.rho_products(rho)
        assert stable[-1] - stable[100] < 100 * 0.5 * np.log10(sp.a) and unstable[-1] - unstable[100] < 0
    assert 0.3 < sp.stable_unstable_angle() <= np.pi / 2


def test_a_normally_elliptic_circle_has_no_splitting():
    """Past the satellite's Krein collision (e = 0.022) the normal multipliers lie on the unit circle: a typed error,
    not a = 0 and C = 0."""
    from orbitlib.paper import systems

    ham = ol.hamiltonian_system(systems.satellite_problem())
    circle = invariant_circle(ham, 0.022, guess=invariant_circle(ham, 0.015))
    with pytest.raises(ol.UnitCircleMultiplierError, match="normally elliptic"):
        nhim_splitting(ham, circle, segments=16)


def test_power_norms_without_underflow_and_the_transient_of_a_non_normal_rate():
    """log10 |L^k| by normalised products agrees with matrix_power where that does not underflow, and follows a fast
    rate (0.003^200 = 1e-505) where it does; a non-normal restriction (0.97 with a large coupling) peaks after
    dozens of periods, which the default window of 200 powers sees."""
    from orbitlib.synthesis.nhim import _log10_power_norms

    L = np.array([[0.97, 5.0], [0.0, 0.96]])
    ref = np.array([np.log10(np.linalg.norm(np.linalg.matrix_power(L, k), 2)) for k in range(201)])
    got = _log10_power_norms(L, 200)
    assert np.max(np.abs(got - ref)) < 1e-12
    assert 20 < int(np.argmax(got)) < 60 and got.max() > 1.5  # peaks at k = 28, |L^28| = 54
    fast = _log10_power_norms(np.array([[0.003]]), 200)
    assert np.isclose(fast[-1], 200 * np.log10(0.003), rtol=1e-12)


def test_nhim_splitting_is_invariant_off_gamma0(ms):
    problem, ham, _ = ms
    c = invariant_circle(ham, 0.2)
    sp = nhim_splitting(ham, c, segments=32)
    from orbitlib.synthesis.nhim import circle_transition_matrices

    _, _, mats = circle_transition_matrices(ham, c, 32)
    M = np.eye(4)
    for P in mats:
        M = P @ M
    for B in (sp.T_s[0], sp.T_u[0], sp.T_c[0]):
        L = np.linalg.lstsq(B, M @ B, rcond=None)[0]
        assert np.allclose(M @ B, B @ L, atol=1e-7 * np.abs(M).max())


def test_negative_stable_multiplier_is_refused():
    """A fibre that turns over once per period (negative multiplier) gets a clear error, not a wrong L."""

    class FakeSplitting:  # N^s spanned by e_1 with multiplier -0.5 (one segment flips it, the other halves it)
        tau = 2 * np.pi
        T_s = np.array([np.eye(4)[:, :1]] * 3)
        segment_matrices = np.array([np.diag([-1.0, 1.0, 1.0, -1.0]), np.diag([0.5, 1.0, 1.0, 2.0])])

    with pytest.raises(LaminationError, match="negative"):
        stable_floquet_frame(FakeSplitting())


def _frame_checks(ham, circle, mats, times, points):
    """The frame's periodicity (one more segment past the last phase), its rates and F(0) from given segments."""
    from scipy.linalg import expm

    fr = stable_floquet_frame(splitting_from_segments(circle, times, points, mats))
    F_T = mats[-1] @ fr.F[-1] @ expm(-fr.Lam * (circle.tau / len(fr.F)))  # theta = T
    return np.r_[np.abs(F_T - fr.F[0]).max() / np.abs(fr.F[0]).max(), fr.mu, fr.F[0].ravel()]


@pytest.mark.parametrize("case", ["satellite", "hopf3"])
def test_floquet_frame_of_the_stable_fibres_is_periodic(case):
    """The start ring of the sweep: F(theta + h) = DPhi_j F(theta) exp(-Lambda h) closes after one period to 1e-10
    (complex pair: satellite; distinct real rates 2 and ~0.8: hopf3), with rates that agree with the PRE's
    closed-loop multipliers and N^s = graph(P) at every phase. The tolerances stand >= 10x above the spread under
    1e-14 perturbations of the segment matrices (the noise of another machine's rounding)."""
    ham = ol.hamiltonian_system(CASES[case].problem())  # H alone: the case's lamination is not needed
    T, n = ham.period, ham.n
    circle = invariant_circle(ham, 0.0)
    times, points, mats = circle_transition_matrices(ham, circle, 64)
    fr = stable_floquet_frame(splitting_from_segments(circle, times, points, mats))
    spread = spread_under_perturbation(lambda m: _frame_checks(ham, circle, m, times, points), (mats,), draws=4)
    k = len(fr.mu)
    periodicity, mu = spread.base[0], spread.base[1:1 + k]
    assert_tolerance_above_noise(1e-10, spread.absolute, what="frame periodicity, rates and F(0)")
    assert periodicity < 1e-10 and fr.equation_error < 1e-10
    # the rates against an independent computation: the PRE's closed-loop multipliers exp(-mu T) (and 2 in closed
    # form for hopf3's uncontrolled radial direction, r' = r - r^3 at r = 1)
    ric = ol.solve_periodic_riccati(ol.linearize(ham).periodic_lq())
    cl = np.sort(np.abs(ric.closed_loop_multipliers))[::-1]
    assert np.allclose(np.exp(-mu * T), cl, rtol=3e-8)  # two integrations: 3.7e-9 apart (hopf3)
    if case == "hopf3":  # to the segment matrices' integration accuracy (CVODES rtol 1e-11 over 2 pi: ~5e-10)
        assert abs(mu[1] - 2.0) < 1e-8
    # N^s is the graph of the stabilizing P(t): pa = P(theta) xa along every column, at every phase
    xa, pa = fr.F[:, 1:n, :], fr.F[:, n + 1:, :]
    P = ric(times[:-1])
    assert np.max(np.abs(pa - P @ xa)) < 1e-9 * np.max(np.abs(fr.F))  # measured 2.5e-11 (hopf3)
    assert np.max(np.abs(fr.F[:, n, :])) < 1e-10  # Lemma 5: p0 = 0 on N^s
