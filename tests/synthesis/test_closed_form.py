"""The synthesis layer on systems whose answers are known in closed form, independent of the paper's cases.

orbitlib's Hamiltonian is ``H = p^T F - 1/4 (G^T p)^T R^-1 (G^T p) + 1/2 xa^T Q xa`` (Section 3), so a constant
scalar transverse linearization ``(A, B, Q, R)`` has the Hamiltonian matrix ``[[A, -B^2 / (2R)], [-Q, -A]]`` with the
eigenvalues ``+-lam``, ``lam = sqrt(A^2 + B^2 Q / (2R))``, and the PRE (eq. (11), ``V = 1/2 P xa^2``) the stabilizing
solution ``P = 2R (A + lam) / B^2`` (closed loop ``A - B^2 P / (2R) = -lam``).

* **affine** (``x0' = 1 + b0 u``, ``x1' = A x1 + b1 u``, ``Q = q``, ``R = r``): ``H`` does not depend on ``x0``, so
  ``p0`` is conserved and ``Gamma(e)`` (Proposition 2) is the equilibrium of the ``(x1, p1)`` dynamics for that
  ``p0``: with ``D = 2 r A^2 + b1^2 q`` and ``kappa = A^2 b0^2 / (2 D)``, ``e = p0 - kappa p0^2``,
  ``p1 = -b0 b1 q p0 / D``, ``x1 = -A p1 / q``, and the phase speed ``1 - 2 kappa p0`` gives
  ``tau(e) = T / sqrt(1 - 4 kappa e)``; no circle exists for ``e >= 1 / (4 kappa)``. ``X_H`` is affine, its
  Jacobian constant: the monodromy is ``expm(J tau)``, the normal multipliers ``exp(+-lam tau(e))``, ``N^s`` / ``N^u``
  the eigenvectors of ``-+lam``. ``V = 1/2 P x1^2`` solves the HJE exactly (``p0 = 0``).
* **radial** (``x0' = 1``, ``x1' = -(1 + x1) x1 (2 + x1)``, ``x2' = a x2 + u``, ``Q = I``, ``R = 1``): the radial
  dynamics ``r' = r (1 - r^2)`` of :func:`orbitlib.examples.hopf_unstable_direction_system` with ``c = 0``, written
  in its closed-form Hale frame (``x1 = r - 1``, ``x2 = z3``). ``Gamma(e) = {xa = pa = 0, p0 = e}``,
  ``tau(e) = T``; the normal rates are ``2`` (uncontrolled, ``A = -2``) and ``k = sqrt(a^2 + 1/2)``;
  ``V = log(1 + x1/2) - 1/2 log(1 + x1) + (a + k) x2^2`` exactly (``p1 = x1 / (2 (1 + x1)(2 + x1))`` makes
  ``p1 x1' + x1^2 / 2 = 0``), whose Taylor coefficients are ``(-1)^(j+1) (2^-j - 1/2) / j`` for ``x1^j``.
* **cubic**: :func:`orbitlib.examples.cubic_value_problem`, ``V = 1/2 P(x0) x1^2 + 1/3 beta(x0) x1^3``.

Tolerances: each assertion carries the error measured on the development machine; tolerances stand at least 10x
above it.
"""

import math

import numpy as np
import pytest
import scipy.linalg as sla

import orbitlib as ol
from orbitlib import examples
from orbitlib.errors import ContinuationError, InvalidSettingsError
from orbitlib.synthesis.continuation import (continue_family, hyperbolicity_gap, invariant_circle,
                                             normal_multipliers)
from orbitlib.synthesis.lamination import LaminationSettings, compute_lamination
from orbitlib.synthesis.nhim import nhim_splitting, stable_floquet_frame

T = 2 * np.pi

# --- affine: x0' = 1 + b0 u, x1' = A x1 + b1 u ---------------------------------------------------------------
A, B0, B1, QW, RW = 1.0, 0.5, 1.0, 1.0, 1.0
LAM = math.sqrt(A ** 2 + B1 ** 2 * QW / (2 * RW))           # normal rate
P_AFF = 2 * RW * (A + LAM) / B1 ** 2                        # PRE, V = 1/2 P x1^2
D_AFF = 2 * RW * A ** 2 + B1 ** 2 * QW
KAPPA = A ** 2 * B0 ** 2 / (2 * D_AFF)                      # e = p0 - kappa p0^2
E_FOLD = 1 / (4 * KAPPA)                                    # = 6: tau(e) -> infinity, no circle beyond


def _affine_problem():
    system = ol.TransverseSystem.from_callables(2, 1, T, lambda x: [1.0, A * x[1]], lambda x: [[B0], [B1]],
                                                name="affine (closed form)")
    return ol.OrbitalProblem(system, ol.QuadraticCost([[QW]], [[RW]]))


def _affine_circle(e):
    """``(q0, tau)`` of Gamma(e) in closed form."""
    root = math.sqrt(1 - 4 * KAPPA * e)
    p0 = 2 * e / (1 + root)  # = (1 - root) / (2 kappa), without the cancellation
    p1 = -B0 * B1 * QW * p0 / D_AFF
    return np.array([0.0, -A * p1 / QW, p0, p1]), T / root


def _affine_jacobian():
    """``DX_H`` (constant): ``x0' = 1 - b0 s / (2r)``, ``x1' = A x1 - b1 s / (2r)``, ``p0' = 0``,
    ``p1' = -(A p1 + q x1)`` with ``s = b0 p0 + b1 p1``."""
    c = 1 / (2 * RW)
    return np.array([[0.0, 0.0, -c * B0 * B0, -c * B0 * B1],
                     [0.0, A, -c * B0 * B1, -c * B1 * B1],
                     [0.0, 0.0, 0.0, 0.0],
                     [0.0, -QW, 0.0, -A]])


def _affine_eigenvectors():
    """The eigenvectors of ``DX_H`` for ``-lam`` (``N^s``) and ``+lam`` (``N^u``), order ``(x0, x1, p0, p1)``."""
    ps, pu = QW / (LAM - A), -QW / (LAM + A)  # p1 / x1; ps = P_AFF
    vs = np.array([B0 * B1 * ps / (2 * RW * LAM), 1.0, 0.0, ps])
    vu = np.array([-B0 * B1 * pu / (2 * RW * LAM), 1.0, 0.0, pu])
    return vs, vu


# --- radial: x0' = 1, x1' = -(1 + x1) x1 (2 + x1), x2' = a x2 + u ----------------------------------------------
A_RAD = 0.3
K_RAD = math.sqrt(A_RAD ** 2 + 0.5)
P_RAD = np.diag([0.25, 2 * (A_RAD + K_RAD)])


def _radial_problem():
    system = ol.TransverseSystem.from_callables(
        3, 1, T, lambda x: [1.0, -(1 + x[1]) * x[1] * (2 + x[1]), A_RAD * x[2]], lambda x: [[0.0], [0.0], [1.0]],
        name="radial (closed form)")
    return ol.OrbitalProblem(system, ol.QuadraticCost(np.eye(2), [[1.0]]))


def _radial_V(x):
    x1, x2 = x[..., 1], x[..., 2]
    return np.log1p(x1 / 2) - 0.5 * np.log1p(x1) + (A_RAD + K_RAD) * x2 ** 2


def _radial_dV(x):
    x1, x2 = x[..., 1], x[..., 2]
    return np.stack([np.zeros_like(x1), x1 / (2 * (1 + x1) * (2 + x1)), 2 * (A_RAD + K_RAD) * x2], axis=-1)


def _radial_subspaces():
    """``N^s`` (graph of P), ``N^u`` and ``T`` of the radial system, order ``(x0, x1, x2, p0, p1, p2)``."""
    Ns = np.array([[0, 1, 0, 0, P_RAD[0, 0], 0], [0, 0, 1, 0, 0, P_RAD[1, 1]]], float).T
    Nu = np.array([[0, 0, 0, 0, 1, 0], [0, 0, 1, 0, 0, 2 * (A_RAD - K_RAD)]], float).T
    Tc = np.array([[1, 0, 0, 0, 0, 0], [0, 0, 0, 1, 0, 0]], float).T
    return Ns, Nu, Tc


# --- cubic: examples.cubic_value_problem (p_amp = 0.3, beta_amp = 0.5, q = 2) ------------------------------------
P_AMP, BETA_AMP = 0.3, 0.5


def _cubic_V_and_dV(x):
    x0, x1 = x[..., 0], x[..., 1]
    P, beta = 1 + P_AMP * np.sin(x0), BETA_AMP * np.cos(x0)
    V = 0.5 * P * x1 ** 2 + beta * x1 ** 3 / 3
    dV = np.stack([0.5 * P_AMP * np.cos(x0) * x1 ** 2 - BETA_AMP * np.sin(x0) * x1 ** 3 / 3, P * x1 + beta * x1 ** 2],
                  axis=-1)
    return V, dV


def _pre(ham):
    return ol.solve_periodic_riccati(ol.linearize(ham).periodic_lq())


@pytest.fixture(scope="module")
def affine():
    problem = _affine_problem()
    ham = ol.hamiltonian_system(problem)
    return problem, ham, _pre(ham)


@pytest.fixture(scope="module")
def radial():
    problem = _radial_problem()
    ham = ol.hamiltonian_system(problem)
    return problem, ham, _pre(ham)


@pytest.fixture(scope="module")
def cubic():
    problem = examples.cubic_value_problem(P_AMP, BETA_AMP, 2.0)
    ham = ol.hamiltonian_system(problem)
    return problem, ham, _pre(ham)


def test_the_radial_model_is_hopf3_without_coupling():
    """The premise of the radial closed forms: examples.hopf3_problem(c=0) (Hale's frame computed from the embedding,
    eq. (4) [controlSys_transformed]) is the model written here in closed form."""
    ref = examples.hopf3_problem(a=A_RAD, c=0.0).system
    mine = _radial_problem().system
    rng = np.random.default_rng(0)
    for x in np.column_stack([rng.uniform(0, T, 8), rng.uniform(-0.5, 0.5, (8, 2))]):
        assert np.allclose(mine.drift(x), ref.drift(x), rtol=0, atol=1e-13)  # measured 1e-16
        assert np.allclose(mine.input_matrix(x), ref.input_matrix(x), rtol=0, atol=1e-13)


def test_the_pre_solutions_are_the_closed_forms(affine, radial):
    """eq. (11) [p1Riccati], the input of Lemma 5-7 and Proposition 3: constant P = 2R (A + lam) / B^2 per
    direction (radial: the uncontrolled x1 has P = Q / (-2A) = 1/4), closed-loop multipliers exp(-lam T)."""
    t = np.linspace(0, T, 7)
    _, _, ric = affine
    assert np.max(np.abs(ric(t)[:, 0, 0] - P_AFF)) < 1e-12  # measured 8.0e-15
    assert np.allclose(np.abs(ric.closed_loop_multipliers), np.exp(-LAM * T), rtol=1e-8)  # measured 1.3e-10
    _, _, ric = radial
    assert np.max(np.abs(ric(t) - P_RAD)) < 1e-12  # measured 2.7e-15
    cl = np.sort(np.abs(ric.closed_loop_multipliers))
    assert np.allclose(cl, np.exp(-np.array([2.0, K_RAD]) * T), rtol=1e-8)  # measured 4.6e-10


# --- Proposition 2: the family Gamma(e) ------------------------------------------------------------------------
def test_affine_family_has_the_closed_form_start_and_return_time(affine):
    """Proposition 2: each member of continue_family is Gamma(e) of the closed form: q(0) = (0, a(e)) with
    H(q(0)) = e, return time tau(e) = T / sqrt(1 - 4 kappa e) (tau(0) = T, increasing in e), and the flow closes
    after tau(e) (x0 = T, the other coordinates back)."""
    _, ham, _ = affine
    fam = continue_family(ham, 0.5, step=0.25)
    assert "reached e = 0.5" in fam.stop_reason and "reached e = -0.5" in fam.stop_reason
    assert fam.e.min() == -0.5 and fam.e.max() == 0.5 and len(fam.circles) >= 5
    assert abs(fam.circle(0.0).tau - T) < 1e-12 and np.all(fam.circle(0.0).q0 == 0.0)
    for c in fam.circles:
        q0, tau = _affine_circle(c.e)
        assert abs(c.tau - tau) < 1e-10 * tau, (c.e, c.tau - tau)  # measured 6.3e-13 (e = 0.5)
        assert np.max(np.abs(c.q0 - q0)) < 1e-11, (c.e, c.q0 - q0)  # measured 7.8e-14
        assert abs(ham.H(c.q0) - c.e) < 1e-11  # measured 7.5e-14
        end = ham.flow(c.q0, [0.0, c.tau])[-1]
        assert np.max(np.abs(end - (c.q0 + [T, 0, 0, 0]))) < 1e-9  # measured 5.6e-13
    assert np.all(np.diff(fam.tau) > 0)


def test_affine_monodromy_is_the_matrix_exponential(affine):
    """Theorem 1's splitting is read off the monodromy DPhi_H(tau): for the affine X_H it is expm(J tau(e)), its
    normal multipliers exp(+-lam tau(e)) and the hyperbolicity gap 1 - exp(-lam tau(e))."""
    _, ham, _ = affine
    for e in (0.0, 0.5):
        c = invariant_circle(ham, e, guess=invariant_circle(ham, 0.25) if e else None)
        _, tau = _affine_circle(e)
        M = sla.expm(_affine_jacobian() * tau)
        assert np.max(np.abs(c.monodromy - M)) < 1e-8 * np.max(np.abs(M)), e  # measured 5.4e-11
        nm = np.sort(np.abs(normal_multipliers(c.monodromy)))
        assert np.allclose(nm, np.exp(np.array([-1.0, 1.0]) * LAM * tau), rtol=1e-8)  # measured 1.2e-10
        assert abs(hyperbolicity_gap(c.monodromy) - (1 - np.exp(-LAM * tau))) < 1e-10  # measured 4.0e-14


def test_affine_family_ends_at_the_fold_where_tau_blows_up(affine):
    """Proposition 2's family exists for e < 1/(4 kappa) = 6 only (tau(e) -> infinity): the continuation towards
    e = 8 stops below 6 with a collapsed step, every member on the closed-form tau(e)."""
    _, ham, _ = affine
    fam = continue_family(ham, 8.0, e_min=0.0, step=1.0)
    assert "step collapsed" in fam.stop_reason
    assert 5.0 < fam.e.max() < E_FOLD  # measured 5.869 (tau = 6.8 T)
    for c in fam.circles:
        _, tau = _affine_circle(c.e)
        assert abs(c.tau / tau - 1) < 1e-10, (c.e, c.tau, tau)  # measured 1.2e-12 (tau up to 42)


def test_no_circle_beyond_the_fold_is_a_typed_error(affine):
    """invariant_circle past the fold (e = 7 > 6: no Gamma(e) exists) and with too small an iteration bound raise
    ContinuationError after at most max_iter steps, not a hang or a NaN circle; bad settings are typed too."""
    _, ham, _ = affine
    with pytest.raises(ContinuationError, match="e = 7"):
        invariant_circle(ham, 7.0, max_iter=25)
    with pytest.raises(ContinuationError, match="after 1 steps"):
        invariant_circle(ham, 0.5, max_iter=1)
    with pytest.raises(InvalidSettingsError):
        invariant_circle(ham, float("nan"))
    with pytest.raises(InvalidSettingsError):
        invariant_circle(ham, 0.1, segments=0)
    with pytest.raises(InvalidSettingsError):
        continue_family(ham, -1.0)


def test_radial_family_is_gamma0_shifted_in_p0(radial):
    """Proposition 2 with x0' = 1 and g0 = 0: Gamma(e) = {xa = pa = 0, p0 = e}, tau(e) = T for every e, normal
    multipliers exp(+-2T), exp(+-kT) independent of e."""
    _, ham, _ = radial
    fam = continue_family(ham, 0.4, step=0.2)
    assert "reached e = 0.4" in fam.stop_reason and "reached e = -0.4" in fam.stop_reason
    ref = np.exp(np.array([-2.0, -K_RAD, K_RAD, 2.0]) * T)
    for c in fam.circles:
        assert abs(c.tau - T) < 1e-11  # measured 9.4e-14
        assert np.max(np.abs(c.q0 - [0, 0, 0, c.e, 0, 0])) < 1e-13  # measured 3.1e-16
        nm = np.sort(np.abs(normal_multipliers(c.monodromy)))
        assert np.allclose(nm, ref, rtol=1e-7)  # measured 6.3e-9 (exp(-4 pi) from the formed monodromy)
        assert abs(hyperbolicity_gap(c.monodromy) - (1 - np.exp(-K_RAD * T))) < 1e-11  # measured 1.7e-13


# --- Theorem 1, Lemmas 5-7: the NHIM splitting -----------------------------------------------------------------
def _max_angle(bases, reference):
    return max(float(np.max(sla.subspace_angles(B, reference))) for B in bases)


@pytest.mark.parametrize("e", [0.0, 0.3])
def test_radial_splitting_is_the_closed_form_one(radial, e):
    """Theorem 1 on Gamma(e): T, N^s, N^u at every phase are the closed-form subspaces (N^s the graph of P,
    T = span(e_x0, e_p0)); the restricted multipliers exp(-2T), exp(-kT) and inverses, a = exp(-kT); the
    restrictions are normal, so C_s = C_u = C_c = 1 in ineq. (18); Lemma 5 (p0 = 0 on N^s) and Lemma 7
    (projectability, smallest singular value 1 / sqrt(1 + P22^2))."""
    _, ham, _ = radial
    sp = nhim_splitting(ham, invariant_circle(ham, e), segments=16)
    Ns, Nu, Tc = _radial_subspaces()
    assert _max_angle(sp.T_s, Ns) < 1e-11  # measured 3.3e-13
    assert _max_angle(sp.T_u, Nu) < 1e-11  # measured 1.4e-15
    assert _max_angle(sp.T_c, Tc) < 1e-11  # measured 3.3e-16
    rates = np.array([2.0, K_RAD])  # multipliers measured 2.0e-9 (stable), 2.5e-9 (unstable) off, relative
    assert np.allclose(np.sort(np.abs(sp.multipliers_stable)), np.exp(-rates * T), rtol=1e-7)
    assert np.allclose(np.sort(np.abs(sp.multipliers_unstable)), np.exp(rates[::-1] * T), rtol=1e-7)
    assert np.max(np.abs(sp.multipliers_center - 1)) < 1e-10  # measured 0
    assert abs(sp.a / np.exp(-K_RAD * T) - 1) < 1e-9  # measured 1.3e-11
    assert max(abs(sp.C_s - 1), abs(sp.C_u - 1), abs(sp.C_c - 1)) < 1e-10  # measured 2.9e-12
    assert sp.p0_component_of_stable() < 1e-13  # Lemma 5; measured 0
    assert np.allclose(sp.projectability(), 1 / math.sqrt(1 + P_RAD[1, 1] ** 2), rtol=1e-10)  # Lemma 7; 2.2e-15
    assert sp.closure < 1e-12 and sp.continuity < 1e-10  # constant subspaces; measured 3.4e-16, 8.5e-13
    # the angle between N^s and N^u, from the closed form (the x2 block; the x1 block's are orthogonal)
    cos = np.linalg.svd(sla.orth(Ns).T @ sla.orth(Nu), compute_uv=False).max()
    assert abs(sp.stable_unstable_angle() - math.acos(cos)) < 1e-10  # measured 4.4e-16


def test_affine_splitting_off_gamma0(affine):
    """Theorem 1 on Gamma(0.5) of the affine system (the input moves the phase, so N^s has an x0 component):
    N^s, N^u the closed-form eigenvectors of -+lam at every phase, multipliers exp(-+lam tau(e)); Lemma 5 (p0 = 0
    on N^s: p0 is conserved); Lemma 7 (projectability |v1| / |v|); T contains X_H = e_x0 and its multipliers are 1
    (a Jordan block: the centre grows linearly, |DPhi^k|_T| <= C_c (1 + k))."""
    _, ham, _ = affine
    e = 0.5
    c = invariant_circle(ham, e, guess=invariant_circle(ham, 0.25))
    _, tau = _affine_circle(e)
    sp = nhim_splitting(ham, c, segments=16)
    vs, vu = _affine_eigenvectors()
    assert _max_angle(sp.T_s, vs[:, None]) < 1e-11  # measured 1.2e-15
    assert _max_angle(sp.T_u, vu[:, None]) < 1e-11  # measured 4.3e-16
    e_x0 = np.eye(4)[:, 0]  # X_H on the circle is (1 - 2 kappa p0) e_x0, tangent to it
    assert max(float(np.linalg.norm(e_x0 - B @ (B.T @ e_x0))) for B in sp.T_c) < 1e-11  # measured 8.7e-16
    assert np.isclose(abs(sp.multipliers_stable[0]), np.exp(-LAM * tau), rtol=1e-8)  # measured 1.3e-11
    assert np.isclose(abs(sp.multipliers_unstable[0]), np.exp(LAM * tau), rtol=1e-8)  # measured 7.3e-10
    assert np.max(np.abs(sp.multipliers_center - 1)) < 1e-6  # a Jordan block: sqrt(rounding), measured 1.4e-8
    assert sp.p0_component_of_stable() < 1e-13  # Lemma 5; measured 7e-26
    assert np.allclose(sp.projectability(), 1 / np.linalg.norm(vs), rtol=1e-10)  # Lemma 7; measured 2e-15
    k = sp.growth["k"]
    assert np.all(sp.growth["center"] <= sp.C_c * (1 + k) * (1 + 1e-12))
    # the shear itself against the restriction of the closed-form monodromy expm(J tau) to T (at phase 0)
    L_ref = sp.T_c[0].T @ sla.expm(_affine_jacobian() * tau) @ sp.T_c[0]
    ref = max(np.linalg.norm(np.linalg.matrix_power(M, int(k[-1])), 2) for M in (L_ref, np.linalg.inv(L_ref)))
    assert sp.growth["center"][-1] > 10 and abs(sp.growth["center"][-1] / ref - 1) < 1e-9  # 106.47, 2e-12


def test_floquet_frames_have_the_closed_form_rates(affine, radial):
    """The seed of L (proof of Proposition 3): the periodic Floquet frame of N^s has the rates mu = (k, 2) (radial,
    slowest first) and lam (affine), Lambda = -diag(mu), and its columns lie in N^s = graph(P) with p0 = 0."""
    _, ham, _ = radial
    fr = stable_floquet_frame(nhim_splitting(ham, invariant_circle(ham, 0.0), segments=16))
    assert np.max(np.abs(fr.mu - [K_RAD, 2.0])) < 1e-8  # measured 3.2e-10 (the fast rate)
    assert np.max(np.abs(fr.Lam + np.diag([K_RAD, 2.0]))) < 1e-8  # measured 3.2e-10
    xa, p0, pa = fr.F[:, 1:3, :], fr.F[:, 3, :], fr.F[:, 4:, :]
    assert np.max(np.abs(pa - P_RAD @ xa)) < 1e-12 * np.max(np.abs(fr.F))  # measured 2.6e-15
    assert np.max(np.abs(p0)) < 1e-14 and np.max(np.abs(fr.F[:, 0, :])) < 1e-14  # no x0, p0 components (measured 0)
    _, ham, _ = affine
    fr = stable_floquet_frame(nhim_splitting(ham, invariant_circle(ham, 0.0), segments=16))
    assert abs(fr.mu[0] - LAM) < 1e-10  # measured 6.1e-12
    vs, _ = _affine_eigenvectors()
    assert _max_angle(fr.F[:, :, :], vs[:, None]) < 1e-11 and fr.equation_error < 1e-12  # measured 2.3e-15


# --- Proposition 3: the lamination L and V on it ---------------------------------------------------------------
def _lamination_checks(lam, max_H, max_omega, max_dV):
    x, p, V = lam.samples()
    assert lam.max_H < max_H and lam.max_omega < max_omega and lam.max_dV_mismatch < max_dV, lam
    assert np.all(V >= 0)
    return x, p, V


def test_lamination_of_the_affine_problem_is_the_quadratic_graph(affine):
    """Proposition 3: L = {p0 = 0, p1 = P x1} and V = 1/2 P x1^2 exactly (the input on the phase does not change
    that); H = 0, omega|L = 0, dV = p dx on the samples."""
    _, ham, ric = affine
    lam = compute_lamination(ham, ric, LaminationSettings(phases=16, s_samples=41, radius=1.0), refine=0)
    x, p, V = _lamination_checks(lam, 1e-12, 1e-12, 1e-10)  # measured 2e-16, 2e-22, 1.2e-17
    assert np.abs(x[:, 1]).max() > 0.2  # measured 0.215: the start ellipse's radius 1 in the frame's norm
    V_ref = 0.5 * P_AFF * x[:, 1] ** 2
    assert np.max(np.abs(V - V_ref)) < 1e-9 * V_ref.max()  # measured 6.8e-11
    assert np.max(np.abs(p[:, 0])) < 1e-14 and np.max(np.abs(p[:, 1] - P_AFF * x[:, 1])) < 1e-13  # meas. 7e-16


def test_lamination_of_the_radial_problem_is_the_closed_form_value(radial):
    """Proposition 3 for n = 3 with a nonlinear closed form: V on L equals
    log(1 + x1/2) - 1/2 log(1 + x1) + (a + k) x2^2 and p = dV/dx, with H = 0, omega|L = 0, dV = p dx."""
    _, ham, ric = radial
    lam = compute_lamination(ham, ric, LaminationSettings(phases=8, directions=8, s_samples=41, radius=0.5),
                             refine=0)
    x, p, V = _lamination_checks(lam, 1e-10, 1e-10, 1e-6)  # measured 3.9e-12, 3.2e-12, 4.0e-8
    assert x[:, 1].min() < -0.25 and x[:, 1].max() > 0.7  # measured -0.29 .. 0.78: well into the nonlinear part
    assert np.max(np.abs(V - _radial_V(x))) < 1e-10  # measured 1.8e-12 (max V ~ 0.07)
    assert np.max(np.abs(p - _radial_dV(x))) < 1e-10  # measured 1.8e-12


@pytest.fixture(scope="module")
def cubic_lamination(cubic):
    _, ham, ric = cubic
    return compute_lamination(ham, ric, LaminationSettings(phases=32, s_samples=61, radius=0.5), refine=0)


def test_lamination_of_the_cubic_problem_is_the_closed_form_value(cubic_lamination):
    """Proposition 3 with x0-dependent closed form: V on L equals 1/2 P(x0) x1^2 + 1/3 beta(x0) x1^3 and
    p = (dV/dx0, dV/dx1), with H = 0, omega|L = 0, dV = p dx."""
    x, p, V = _lamination_checks(cubic_lamination, 1e-9, 1e-9, 1e-4)  # measured 2.4e-11, 2.3e-11, 1.6e-6
    assert x[:, 1].min() < -0.5 and x[:, 1].max() > 0.7  # measured -0.58 .. 0.80
    V_ref, dV_ref = _cubic_V_and_dV(x)
    assert np.max(np.abs(V - V_ref)) < 1e-10  # measured 3.5e-12 (max V ~ 0.2)
    assert np.max(np.abs(p - dV_ref)) < 1e-9  # measured 7.0e-11


# --- Theorem 3: the feedback from L; the stable-manifold shooting ----------------------------------------------
def test_lamination_feedback_of_the_cubic_problem(cubic, cubic_lamination):
    """Theorem 3: the feedback interpolated on L has the costate xi(x) = dV/dx of the closed form and the input
    u = -1/2 R^-1 G^T xi = -1/2 (P x1 + beta x1^2), inside its certified region (which covers |x1| <= 0.25)."""
    from orbitlib.synthesis.feedback import lamination_feedback

    _, _, ric = cubic
    fb = lamination_feedback(cubic_lamination, ric)
    X0, X1 = np.meshgrid(np.linspace(0, T, 13)[:-1], np.linspace(-0.25, 0.25, 11))
    X = np.column_stack([X0.ravel(), X1.ravel()])
    X = X[X[:, 1] != 0]
    assert all(fb.inside(x) for x in X)
    xi = np.array([fb.costate(x) for x in X])
    u = np.array([fb(x)[0] for x in X])
    _, dV = _cubic_V_and_dV(X)
    rel = np.max(np.abs(xi - dV), axis=1) / np.max(np.abs(dV), axis=1)
    assert rel.max() < 1e-4  # measured 7.0e-6 (the interpolation across L's 32 phases)
    assert np.max(np.abs(u + 0.5 * dV[:, 1])) < 5e-6  # measured 4.4e-7


def test_shooting_cost_is_the_closed_form_value(affine, radial, cubic):
    """The stable-manifold boundary value problem (a second route to V on L, Proposition 3): its optimal cost from
    x equals V(x). For the affine problem V_lin = V, so any horizon is exact; for the others the terminal cost
    V_lin differs from V by O(|x(horizon)|^3), negligible after a long horizon."""
    from orbitlib.control.shooting import cost_to_go_by_shooting

    _, ham, ric = affine
    for x in ([0.5, 0.3], [3.0, -2.0]):
        sol = cost_to_go_by_shooting(ham, ric, x, horizon=2.0, segments=4)
        assert abs(sol.cost / (0.5 * P_AFF * x[1] ** 2) - 1) < 1e-8  # measured 1.7e-10
        # the costate on L = {p0 = 0, p1 = P x1} all along (measured 1.1e-12)
        assert np.max(np.abs(sol.p[:, 0])) < 1e-10 and np.max(np.abs(sol.p[:, 1] - P_AFF * sol.x[:, 1])) < 1e-10
    _, ham, ric = radial
    x = np.array([1.0, 0.3, -0.2])
    sol = cost_to_go_by_shooting(ham, ric, x, horizon=8.0, segments=8)
    assert abs(sol.cost / _radial_V(x) - 1) < 5e-9  # measured 2.0e-10
    _, ham, ric = cubic
    for x in ([0.5, 0.3], [3.0, -0.4]):
        x = np.asarray(x)
        sol = cost_to_go_by_shooting(ham, ric, x, horizon=8.0, segments=8)
        assert abs(sol.cost / _cubic_V_and_dV(x)[0] - 1) < 5e-9  # measured 2.3e-10
        assert sol.hamiltonian_drift < 1e-9  # H is conserved along X_H (measured 1.9e-11)


# --- the periodic power series of V --------------------------------------------------------------------------
def test_series_of_the_radial_problem_has_the_closed_form_coefficients(radial):
    """The series solution of the HJE (eq. (6)) term by term: V_j = (-1)^(j+1) (2^-j - 1/2) / j x1^j (every j: an
    infinite series), V_2 also (a + k) x2^2, all mixed terms 0; the truncation error is the first omitted term."""
    from orbitlib.synthesis.series import solve_series

    problem, _, ric = radial
    sol = solve_series(problem, ric, degree=6)
    assert sol.certificate.passed(1e-9)  # measured max order residual 1.3e-11
    for c, exps in zip(sol.coefficients, sol.exponents):
        j = int(exps[0].sum())
        ref = np.where(exps[:, 1] == 0, (-1) ** (j + 1) * (2.0 ** -j - 0.5) / j, 0.0)
        ref[(exps[:, 0] == 0) & (exps[:, 1] == 2)] = A_RAD + K_RAD
        assert np.max(np.abs(c - ref)) < 1e-9, (j, np.max(np.abs(c - ref)))  # measured 1.1e-11 (j = 6)
    x = np.array([[0.5, 0.05, -0.05], [2.0, -0.1, 0.1], [4.0, 0.1, 0.0]])
    c = [(-1) ** (j + 1) * (2.0 ** -j - 0.5) / j for j in (7, 8)]
    omitted = -(c[0] * x[:, 1] ** 7 + c[1] * x[:, 1] ** 8)
    # measured: 0.2 %, 0.8 %, 0.8 % off (the degree-9 term, c9 x1^9 / (c7 x1^7) ~ 0.8 % at |x1| = 0.1)
    assert np.allclose(sol.V(x) - _radial_V(x), omitted, rtol=0.1)


def test_series_with_input_on_the_phase_is_exactly_quadratic(affine):
    """The series with g0 != 0 (the input also moves the phase): V = 1/2 P x1^2 exactly, so V_j = 0 for j >= 3
    and the feedback is -1/2 R^-1 (b0 p0 + b1 p1) = -b1 P x1 / (2R)."""
    from orbitlib.synthesis.series import solve_series

    problem, _, ric = affine
    sol = solve_series(problem, ric, degree=5)
    assert np.max(np.abs(sol.coefficients[0] - 0.5 * P_AFF)) < 1e-12  # measured 4e-15
    assert max(float(np.max(np.abs(c))) for c in sol.coefficients[1:]) < 1e-13  # measured 9e-16
    x = np.array([[0.4, 0.5], [2.0, -1.5]])
    assert np.allclose(sol.feedback(x)[:, 0], -B1 * P_AFF * x[:, 1] / (2 * RW), rtol=0, atol=1e-12)
    assert np.max(np.abs(sol.hje_residual(x))) < 1e-12  # measured 3.6e-14


def test_series_certificate_passes_on_an_exactly_quadratic_solution(affine):
    """The certificate of the series (H(x, dV/dx) = O(|xa|^(d+1))) passes where V is exact: the orders 3..d vanish
    exactly, and their residuals are measured against a floor of 1e-6 times the quadratic order's size (without it
    order 3 read 0.45, rounding over rounding)."""
    from orbitlib.synthesis.series import solve_series

    problem, _, ric = affine
    cert = solve_series(problem, ric, degree=5).certificate
    assert cert.passed(1e-8) and cert.max_order_residual < 1e-8, cert.order_residuals  # measured 1.7e-9
