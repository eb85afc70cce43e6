"""The periodic power-series (orbital Al'brekht) solution of the HJE, eq. (6) [HJE_newCordinate]: orbitlib.series.

(a) the HJE residual of the degree-d truncation falls like |xa|^(d+1); (b) the series agrees with the lamination L
(stable-manifold solution, Proposition 3) to O(|xa|^(d+1)) in V and O(|xa|^d) in the costate; (c) closed forms
(V exactly cubic; V exactly quadratic); (d) the closed-loop cost of the series feedback (Theorem 3) matches the
collocation optimum and beats the linear PRE feedback, for n = 3 and n = 4.
"""

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

import orbitlib as ol
from orbitlib import examples
from orbitlib.paper import systems
from orbitlib.control.collocation import DirectCollocation, multistart
from orbitlib.errors import OrbitlibError, SeriesInputError, UnitCircleMultiplierError
from orbitlib.control.simulate import simulate_state_feedback
from orbitlib.core.fourier import PeriodicInterpolant
from orbitlib.synthesis.lamination import compute_lamination
from orbitlib.control.plant import Plant
from orbitlib.synthesis.polynomials import monomial_basis
from orbitlib.synthesis.series import _phase_data, _taylor_function, solve_series
from orbitlib.control.simulate import converged_linear_cost

PROBLEMS = {
    "mass-spring": lambda: systems.mass_spring_problem("derived"),
    "hopf3": examples.hopf3_problem,
    "hopf4": examples.hopf4_problem,
    "satellite": systems.satellite_problem,
    "cubic": examples.cubic_value_problem,
}


def _pre(problem):
    return ol.solve_periodic_riccati(ol.linearize(ol.hamiltonian_system(problem)).periodic_lq())


@pytest.fixture(scope="module")
def solved():
    """Degree-5 series of every problem (degree 6 for the two compared with L), built once."""
    out = {}
    for key, make in PROBLEMS.items():
        problem = make()
        ric = _pre(problem)
        out[key] = (problem, ric, solve_series(problem, ric, degree=6 if key in ("mass-spring", "hopf3") else 5))
    return out


def _slope(r, err):
    return float(np.polyfit(np.log(r), np.log(err), 1)[0])


# --- the building blocks ---------------------------------------------------------------------------------------
def test_taylor_coefficients_by_automatic_differentiation():
    """F, G of the (non-polynomial) mass-spring model minus their degree-D Taylor polynomial is O(|xa|^(D+1))."""
    problem = systems.mass_spring_problem("derived")
    b = monomial_basis(1, 5)
    data = _phase_data(problem, _taylor_function(problem, b, 4), b, np.array([0.7]))
    r = np.geomspace(1e-2, 1e-1, 5)
    err = []
    for v in r:
        x = np.array([0.7, v])
        mon = b.monomials(x[1:])[0]
        err.append(max(np.max(np.abs(problem.system.drift(x) - data.F[0] @ mon)),
                       np.max(np.abs(problem.system.input_matrix(x) - data.G[0] @ mon))))
    assert abs(_slope(r, err) - 5) < 0.2


# --- (a) the HJE residual falls like |xa|^(d+1) ----------------------------------------------------------------
@pytest.mark.parametrize("key", ["mass-spring", "hopf3", "hopf4", "satellite"])
def test_hje_residual_order(solved, key):
    """max |H(x, dV_d/dx)| on spheres |xa| = r: slope d + 1 for d = 2..5 (the exact model, CasADi H)."""
    _, _, sol = solved[key]
    radii = np.geomspace(0.01, 0.08, 4)
    for d in (2, 3, 4, 5):
        prof = sol.truncated(d).residual_profile(radii, phases=12, directions=6)
        assert abs(prof["slope"] - (d + 1)) < 0.2, (key, d, prof)
    c = sol.certificate
    assert c.passed(1e-8) and c.tail_ratio < 1e-9, c
    assert max(c.induced_spectral_radius) < 1


# --- (b) the series is the Taylor expansion of the stable-manifold solution L ----------------------------------
LAMINATION = {"mass-spring": dict(phases=32, s_max=15.0, s_samples=121, xa_lower=[-0.95], xa_upper=[60.0]),
              "hopf3": dict(phases=16, directions=12, s_samples=61)}


@pytest.mark.parametrize("key", sorted(LAMINATION))
def test_series_matches_lamination(solved, key):
    """At the samples of L: |V_d - V_L| ~ |xa|^(d+1) and |dV_d/dx - p_L| ~ |xa|^d for d = 2..5."""
    problem, ric, sol = solved[key]
    lam = compute_lamination(ol.hamiltonian_system(problem), ric, **LAMINATION[key])
    x, p, V = lam.samples()
    r = np.linalg.norm(x[:, 1:], axis=1)
    edges = np.geomspace(0.02, 0.32, 6)
    for d in (2, 3, 4, 5):
        s = sol.truncated(d)
        eV, ep = np.abs(s.V(x) - V), np.linalg.norm(s.gradient(x) - p, axis=1)
        mids, EV, EP = [], [], []
        for lo, hi in zip(edges[:-1], edges[1:]):
            m = (r >= lo) & (r < hi)
            assert m.sum() >= 3
            mids.append(np.sqrt(lo * hi))
            EV.append(eV[m].max())
            EP.append(ep[m].max())
        assert abs(_slope(mids, EV) - (d + 1)) < 0.3, (key, d, EV)
        assert abs(_slope(mids, EP) - d) < 0.3, (key, d, EP)
    near = r < 0.05
    assert np.max(np.abs(sol.V(x[near]) - V[near])) < 1e-9  # degree 6 against L, close to the orbit


# --- (c) closed forms ------------------------------------------------------------------------------------------
def test_closed_form_cubic_value_function(solved):
    """examples.cubic_value_problem: V = 1/2 P x1^2 + 1/3 beta x1^3 exactly, so V_3 = beta/3 and V_4 = V_5 = 0."""
    problem, ric, sol = solved["cubic"]
    t = sol.nodes
    assert np.allclose(sol.coefficients[0][:, 0], 0.5 * (1 + 0.3 * np.sin(t)), atol=1e-10)
    assert np.allclose(sol.coefficients[1][:, 0], 0.5 * np.cos(t) / 3, atol=1e-10)
    assert np.max(np.abs(sol.coefficients[2])) < 1e-10 and np.max(np.abs(sol.coefficients[3])) < 1e-10
    x = np.array([[0.4, 0.5], [2.0, -0.6], [5.0, 0.3]])
    P, beta = 1 + 0.3 * np.sin(x[:, 0]), 0.5 * np.cos(x[:, 0])
    assert np.allclose(sol.feedback(x)[:, 0], -0.5 * (P * x[:, 1] + beta * x[:, 1] ** 2), atol=1e-9)
    assert np.max(np.abs(sol.hje_residual(x))) < 1e-9  # exact at finite distance, not only to O(|xa|^6)


def test_slopes_along_the_lamination_closed_form(solved):
    """SeriesSolution.slopes_along on the cubic closed form: V - V_2 = beta x1^3 / 3 exactly, so the median slope
    along L's trajectories is 3."""
    problem, ric, sol = solved["cubic"]
    lam = compute_lamination(ol.hamiltonian_system(problem), ric, phases=16, s_samples=61, radius=0.5, refine=0)
    slopes = sol.truncated(2).slopes_along(lam)
    assert len(slopes) == 32 and abs(np.median(slopes) - 3.0) < 0.05, slopes


def test_closed_form_quadratic_value_function():
    """A linear periodic transverse model with x0' = 1 has V = 1/2 xa^T P xa exactly: all V_j (j >= 3) vanish.

    n = 4 (three transverse states, two inputs) with a periodic A(x0); the PRE equals eq. (11) [p1Riccati] and
    H(x, dV_2/dx) = 1/2 xa^T (P' + A^T P + P A - P Rbar P + Q) xa = 0.
    """
    def drift(x):
        c, s = ca.cos(x[0]), ca.sin(x[0])
        A = [[0.2 * s, 1.0, 0.0], [-1.0 + 0.3 * c, 0.1, 0.5 * s], [0.0, 0.4 * c, -0.3]]
        return [1.0] + [sum(A[i][j] * x[1 + j] for j in range(3)) for i in range(3)]

    system = ol.TransverseSystem.from_callables(4, 2, 2 * np.pi, drift,
                                                lambda x: [[0.0, 0.0], [1.0, 0.0], [0.0, 0.0], [0.3, 1.0]])
    problem = ol.OrbitalProblem(system, ol.QuadraticCost(np.diag([1.0, 2.0, 0.5]), np.diag([1.0, 2.0])))
    sol = solve_series(problem, _pre(problem), degree=5)
    assert all(np.max(np.abs(c)) < 1e-11 for c in sol.coefficients[1:])
    x = np.array([1.0, 0.3, -0.2, 0.4])
    K = sol.riccati.gain(1.0)
    assert np.allclose(sol.feedback(x), -K @ x[1:], atol=1e-10)


# --- (d) closed-loop costs: series feedback vs the collocation optimum and the linear PRE feedback --------------
COST_STATES = {"hopf3": [(0.0, 0.1, 0.1), (2.0, 0.2, -0.2)],
               "hopf4": [(1.0, -0.1, 0.1, -0.1), (2.0, 0.2, -0.2, 0.1)]}


@pytest.mark.parametrize("key", sorted(COST_STATES))
def test_closed_loop_cost_matches_the_optimum(solved, key):
    """J(series feedback, d = 5) within 1e-3 (measured: ~1e-8) of the collocation optimum, below J(linear PRE)."""
    problem, ric, sol = solved[key]
    plant = Plant.from_transverse(problem)
    ocp = DirectCollocation(plant, scheme="hermite-simpson", knots=600, horizon=10.0, terminal=ric)
    for x0 in COST_STATES[key]:
        x0 = np.asarray(x0, dtype=float)
        J_opt = multistart(ocp, x0, ric).best.cost
        J_lin = converged_linear_cost(plant, ric, x0).cost
        J_ser = simulate_state_feedback(problem, sol, x0, 20.0).cost
        assert abs(J_ser / J_opt - 1) < 1e-3, (x0, J_ser, J_opt)
        assert J_ser < J_lin and J_lin / J_opt - 1 > 1e-5, (x0, J_ser, J_lin, J_opt)
        assert abs(J_ser / J_opt - 1) < 0.01 * (J_lin / J_opt - 1)  # two orders of magnitude closer than linear


# --- API -------------------------------------------------------------------------------------------------------
def test_truncation_equals_a_lower_degree_solve(solved):
    """V_j does not depend on the truncation degree d: truncated(3) equals solve_series(degree=3)."""
    problem, ric, sol = solved["hopf4"]
    low = solve_series(problem, ric, degree=3, phases=sol.certificate.phases)
    assert all(np.allclose(a, b, atol=1e-12) for a, b in zip(low.coefficients, sol.truncated(3).coefficients))
    x = np.array([[0.3, 0.1, 0.2, -0.1], [4.0, -0.2, 0.05, 0.1]])
    assert np.allclose(low.feedback(x), sol.truncated(3).feedback(x), atol=1e-12)


def test_degree_two_is_the_linear_feedback_to_first_order(solved):
    """d = 2: V = 1/2 xa^T P xa; the feedback ubar(x, dV/dx) differs from -K(x0) xa by O(|xa|^2)."""
    _, ric, sol = solved["mass-spring"]
    s2 = sol.truncated(2)
    err = []
    r = np.geomspace(1e-3, 1e-1, 5)
    for v in r:
        x = np.array([0.9, v])
        err.append(abs(s2.feedback(x)[0] + (ric.gain(0.9) @ x[1:])[0]))
        assert np.isclose(s2.V(x), 0.5 * ric(0.9)[0, 0] * v**2, rtol=1e-12)
    assert abs(_slope(r, err) - 2) < 0.1


def test_casadi_feedback_and_value(solved, tmp_path, monkeypatch):
    """The CasADi Functions reproduce V and the numpy feedback; the feedback generates C code."""
    problem, _, sol = solved["hopf4"]
    rng = np.random.default_rng(3)
    X = np.column_stack([rng.uniform(0, problem.period, 20), 0.2 * rng.normal(size=(20, 3))])
    fb, vf = sol.casadi_feedback(), sol.casadi_value()
    assert np.allclose(np.array(fb.map(20)(X.T)).T, sol.feedback(X), atol=1e-13)
    assert np.allclose(np.array(vf.map(20)(X.T)).ravel(), sol.V(X), atol=1e-13)
    e = 1e-6
    fd = np.array([(sol.V(X[0] + e * v) - sol.V(X[0] - e * v)) / (2 * e) for v in np.eye(4)])
    assert np.allclose(fd, sol.gradient(X[0]), atol=1e-8)
    monkeypatch.chdir(tmp_path)
    assert fb.generate("series_feedback.c", {"with_header": True}) == "series_feedback.c"
    assert (tmp_path / "series_feedback.c").stat().st_size > 1000 and (tmp_path / "series_feedback.h").exists()
    assert sol(X[0]).shape == (1,) and sol.feedback(X).shape == (20, 1)


def test_errors():
    """Typed errors: bad degree, a Riccati solution of another problem, a non-stabilizing P (not hyperbolic)."""
    problem = examples.hopf3_problem()
    ric = _pre(problem)
    with pytest.raises(SeriesInputError, match="degree"):
        solve_series(problem, ric, degree=1)
    with pytest.raises(SeriesInputError, match="does not belong"):
        solve_series(problem, _pre(systems.mass_spring_problem("derived")), degree=3)
    other = _pre(examples.hopf3_problem(a=0.5))
    with pytest.raises(SeriesInputError, match="differs"):
        solve_series(problem, other, degree=3)
    zero = PeriodicInterpolant(ric.period, np.zeros_like(ric.interpolant.cos_coeffs),
                               np.zeros_like(ric.interpolant.sin_coeffs))
    with pytest.raises(UnitCircleMultiplierError, match="not asymptotically stable"):
        solve_series(problem, replace(ric, interpolant=zero), degree=3)  # P = 0: the open loop is unstable (a > 0)
    sol = solve_series(problem, ric, degree=3)
    with pytest.raises(SeriesInputError, match="n = 3"):
        sol.V(np.zeros(4))
    with pytest.raises(OrbitlibError):
        sol.truncated(4)


def test_the_relative_residual_excludes_the_orbits_defect():
    """Near the orbit |H| is the computed orbit's defect F(x0, 0) - (1, 0) times the costate (linear in xa), which no
    series term can cancel: without the floor a converging closed loop would meet an "untrusted" band at |xa| ~ 1e-10
    (Van der Pol: |H| / l = 0.1 there). With it the series is trusted all the way in, and far out unchanged."""
    system = examples.van_der_pol_system()
    frame = ol.hale_frame(ol.find_periodic_orbit(system, [2.0, 0.0], 6.6))
    problem = ol.OrbitalProblem(ol.transverse_system(system, frame), ol.QuadraticCost([[1.0]], [[1.0]]))
    series = solve_series(problem, _pre(problem), degree=4)
    drift = problem.system.drift
    for x0 in np.linspace(0.0, problem.period, 5, endpoint=False):
        defect = drift(np.r_[x0, 0.0]) - [1.0, 0.0]
        x = np.r_[x0, 1e-10]
        p = series.gradient(x)
        assert abs(series.hje_residual(x) - p @ defect) < 1e-3 * abs(p @ defect) + 1e-30  # H is the defect's term
        assert series.hje_noise_floor(x) >= abs(series.hje_residual(x))
        for xa in (1e-11, 1e-10, 1e-9, 1e-7):
            assert series.trusted_at(np.r_[x0, xa]) is None
        far = np.r_[x0, 0.3]
        H, ell = abs(series.hje_residual(far)), problem.stage_cost(far, series.feedback(far))
        assert series.hje_noise_floor(far) < 1e-6 * H
        assert series.relative_hje_residual(far) == pytest.approx(H / ell, rel=1e-6)
