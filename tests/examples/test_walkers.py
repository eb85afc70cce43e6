"""Walkers (orbitlib.examples.walkers): the rimless wheel and the compass gait against an independent scipy reference.

The reference below uses scipy only (no orbitlib solver): plain-numpy models written from the sources (Drake's
``rimless_wheel.cc`` and ``compass_gait.cc``; the compass gait's impact by Drake's floating-base formula, not the
angular-momentum form of the module), ``solve_ivp`` (DOP853, rtol = atol = 1e-12) with the guard as a terminal
event crossed downwards, the reset, and Newton with central finite differences on a Poincare section. The numbers
checked are those of /work/shared/notes/hybrid.md and the closed forms of the rimless wheel.
"""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import casadi as ca

from orbitlib.core.hybrid import HybridSystem
from orbitlib.examples import walkers

TOL = dict(method="DOP853", rtol=1e-12, atol=1e-12)

# ---------------------------------------------------------------------------------------------------------------
# the independent reference: numpy models, one step by solve_ivp, Newton with central differences
# ---------------------------------------------------------------------------------------------------------------


def step(rhs, guard, reset, z0, t_max=10.0):
    """One step from ``z0``: flow to the guard's downward zero, then reset. Returns ``(T, z-, z+)``."""
    def event(t, z):
        return guard(z)
    event.terminal, event.direction = True, -1
    sol = solve_ivp(lambda t, z: rhs(z), (0.0, t_max), np.asarray(z0, dtype=float), events=event, **TOL)
    assert sol.status == 1 and len(sol.t_events[0]) == 1, "no impact"
    z_minus = sol.y_events[0][0]
    return sol.t_events[0][0], z_minus, np.asarray(reset(z_minus), dtype=float)


def fd_jacobian(F, y, h):
    """Central differences, ``(F(y + h e_j) - F(y - h e_j)) / (2 h)``."""
    y = np.asarray(y, dtype=float)
    cols = []
    for j in range(y.size):
        e = np.zeros_like(y)
        e[j] = h
        cols.append((np.asarray(F(y + e)) - np.asarray(F(y - e))) / (2 * h))
    return np.column_stack(cols)


def newton_fixed_point(F, y0, h=1e-6, tol=1e-11, max_iter=12):
    """Solve ``F(y) = y`` by Newton with the central-difference Jacobian of ``F``."""
    y = np.asarray(y0, dtype=float)
    for _ in range(max_iter):
        J = fd_jacobian(F, y, h)
        dy = np.linalg.solve(J - np.eye(y.size), -(np.asarray(F(y)) - y))
        y = y + dy
        if np.max(np.abs(dy)) < tol:
            return y
    raise AssertionError(f"Newton did not converge (last step {np.max(np.abs(dy)):.2e})")


# rimless wheel (Drake's RimlessWheel, defaults l = 1, g = 9.81, 8 spokes, slope 0.08)
RW = dict(length=1.0, gravity=9.81, spokes=8, slope=0.08)


def rw_numpy(length, gravity, spokes, slope):
    a = np.pi / spokes
    return (lambda z: np.array([z[1], gravity / length * np.sin(z[0])]), lambda z: np.array([[0.0], [1.0]]),
            lambda z: slope + a - z[0], lambda z: np.array([z[0] - 2 * a, np.cos(2 * a) * z[1]]))


# compass gait (Goswami et al. 1998 / Drake's CompassGait; l = a + b)
CG = dict(m=5.0, m_hip=10.0, a=0.5, b=0.5, slope=np.deg2rad(3.0), gravity=9.81)
CG_POST_IMPACT = np.array([-0.218669, 0.323389, 1.092384, 0.377374])
CG_PERIOD = 0.734346
CG_MULTIPLIERS = np.array([-0.199726 + 0.544476j, -0.199726 - 0.544476j, 0.131573])


def cg_numpy(m, m_hip, a, b, slope, gravity):
    """Drake's MassMatrix, DynamicsBiasTerm (M q'' + bias = B u), FootCollision and CollisionDynamics, in numpy."""
    l = a + b

    def mass(z):
        c = np.cos(z[1] - z[0])
        return np.array([[m_hip * l * l + m * (l * l + a * a), -m * l * b * c], [-m * l * b * c, m * b * b]])

    def rhs(z):
        st, sw, vst, vsw = z
        s = np.sin(st - sw)
        bias = np.array([-m * l * b * vsw ** 2 * s - (m_hip * l + m * (a + l)) * gravity * np.sin(st),
                         m * l * b * vst ** 2 * s + m * b * gravity * np.sin(sw)])
        return np.r_[vst, vsw, np.linalg.solve(mass(z), -bias)]

    def g(z):
        return np.r_[0.0, 0.0, np.linalg.solve(mass(z), [-1.0, 1.0])].reshape(4, 1)

    def guard(z):
        return max(2 * slope - z[0] - z[1], z[1] - z[0])

    def reset(z):
        st, sw, vst, vsw = z
        cst, csw, sst, ssw, c = np.cos(st), np.cos(sw), np.sin(st), np.sin(sw), np.cos(sw - st)
        k = m * a + m * l + m_hip * l
        M = np.array([[2 * m + m_hip, 0, k * cst, -m * b * csw], [0, 2 * m + m_hip, -k * sst, m * b * ssw],
                      [k * cst, -k * sst, m * a * a + (m + m_hip) * l * l, -m * l * b * c],
                      [-m * b * csw, m * b * ssw, -m * l * b * c, m * b * b]])
        J = np.array([[1, 0, l * cst, -l * csw], [0, 1, -l * sst, l * ssw]])
        v = np.array([0.0, 0.0, vst, vsw])
        MiJt = np.linalg.solve(M, J.T)
        v_post = v - MiJt @ np.linalg.solve(J @ MiJt, J @ v)
        return np.array([sw, st, v_post[3], v_post[2]])

    def energy(z):
        st, sw, vst, vsw = z
        kinetic = (0.5 * (m_hip * l * l + m * a * a) * vst ** 2 + 0.5 * m * (l * l * vst ** 2 + b * b * vsw ** 2)
                   - m * l * b * vst * vsw * np.cos(sw - st))
        potential = m * gravity * a * np.cos(st) + m_hip * gravity * l * np.cos(st) + m * gravity * (
            l * np.cos(st) - b * np.cos(sw))
        return kinetic + potential

    return rhs, g, guard, reset, energy


@pytest.fixture(scope="module")
def rw_gait():
    """The rimless wheel's fixed point: the section theta = slope - a (the reset's image), the map 1-D in the rate."""
    rhs, _, guard, reset = rw_numpy(**RW)
    theta0 = RW["slope"] - np.pi / RW["spokes"]

    def P(y):
        return step(rhs, guard, reset, [theta0, y[0]])[2][1:]

    rate = newton_fixed_point(P, [1.0])
    T, _, z_plus = step(rhs, guard, reset, [theta0, rate[0]])
    # central differences with Richardson extrapolation (h = 2e-3, 1e-3): the truncation error is O(h^4) ~ 1e-13 and
    # the integration error (~1e-13) is divided by h only
    D1, D2 = fd_jacobian(P, rate, 2e-3)[0, 0], fd_jacobian(P, rate, 1e-3)[0, 0]
    return dict(rate=rate[0], period=T, z_plus=z_plus, multiplier=(4 * D2 - D1) / 3)


@pytest.fixture(scope="module")
def cg_gait():
    """The compass gait's fixed point on the section stance + swing = 2 slope (the reset's image of the guard)."""
    rhs, _, guard, reset, _ = cg_numpy(**CG)
    slope = CG["slope"]

    def lift(y):  # section coordinates (swing, stance', swing') -> state
        return np.array([2 * slope - y[0], y[0], y[1], y[2]])

    def P(y):
        return step(rhs, guard, reset, lift(y))[2][1:]

    y = newton_fixed_point(P, CG_POST_IMPACT[1:])
    z = lift(y)
    T, z_minus, z_plus = step(rhs, guard, reset, z)

    def P4(z):  # the step map on R^4 (time to impact free)
        return step(rhs, guard, reset, z)[2]

    return dict(z=z, period=T, z_minus=z_minus, z_plus=z_plus, J3=fd_jacobian(P, y, 1e-5),
                J4=fd_jacobian(P4, z, 1e-5))


def sort_eig(w):
    return np.array(sorted(w, key=lambda x: (round(x.real, 6), x.imag)))


# ---------------------------------------------------------------------------------------------------------------
# the models: casadi-evaluable, equal to the numpy references
# ---------------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["rimless", "compass"])
def test_models_compile_and_match_numpy(name):
    """f, g, guard, reset evaluate on CasADi symbols (HybridSystem construction) and agree with numpy at random
    states (for the compass gait's reset: the angular-momentum form vs Drake's floating-base formula)."""
    if name == "rimless":
        hs, ref, n = walkers.rimless_wheel(**RW), rw_numpy(**RW), 2
    else:
        hs, ref, n = walkers.compass_gait(**CG), cg_numpy(**CG)[:4], 4
    assert isinstance(hs, HybridSystem) and (hs.n, hs.m) == (n, 1)
    z = ca.SX.sym("z", n)
    for fn in (hs.flow.f, hs.flow.g, hs.guard, hs.reset):  # the raw callables on SX symbols give SX expressions
        entries = np.atleast_1d(np.array(fn(z), dtype=object)).ravel()
        assert any(isinstance(e, ca.SX) and not e.is_constant() for e in entries) or fn is hs.flow.g
    rhs, g, guard, reset = ref
    rng = np.random.default_rng(7)
    for _ in range(20):
        zr = rng.uniform(-1.0, 1.0, n) * np.r_[np.full(n // 2, 0.8), np.full(n // 2, 3.0)]
        assert np.allclose(hs.flow.drift(zr), rhs(zr), rtol=1e-12, atol=1e-12)
        assert np.allclose(hs.flow.input_matrix(zr), g(zr), rtol=1e-12, atol=1e-12)
        assert hs.guard_value(zr) == pytest.approx(guard(zr), abs=1e-14)
        assert np.allclose(hs.reset_state(zr), reset(zr), rtol=1e-12, atol=1e-12)


def test_parameters_are_checked():
    with pytest.raises(ValueError):
        walkers.rimless_wheel(spokes=4)
    with pytest.raises(ValueError):
        walkers.rimless_wheel_reference(slope=0.0)
    with pytest.raises(ValueError):
        walkers.compass_gait(m=0.0)


# ---------------------------------------------------------------------------------------------------------------
# rimless wheel
# ---------------------------------------------------------------------------------------------------------------


def test_rimless_wheel_closed_forms():
    ref = walkers.rimless_wheel_reference(**RW)
    a = np.pi / 8
    assert ref.rate == pytest.approx(1.0954628396, abs=1e-10)
    assert ref.rate == pytest.approx(np.sqrt(4 * 9.81 * np.sin(a) * np.sin(0.08)) / np.tan(2 * a), rel=1e-15)
    assert ref.multiplier == pytest.approx(0.5, abs=1e-15)
    assert np.allclose(ref.post_impact_state, [0.08 - a, ref.rate], rtol=0, atol=1e-15)
    assert ref.period_method == "elliptic"


def test_rimless_wheel_gait_against_scipy(rw_gait):
    """Post-impact rate 1.0954628396 and multiplier cos^2(2a) = 0.5 to 1e-9; the period to 1e-9."""
    ref = walkers.rimless_wheel_reference(**RW)
    assert abs(rw_gait["rate"] - 1.0954628396) < 1e-9
    assert abs(rw_gait["rate"] - ref.rate) < 1e-9
    assert abs(rw_gait["multiplier"] - 0.5) < 1e-9
    assert np.max(np.abs(rw_gait["z_plus"] - ref.post_impact_state)) < 1e-9
    assert abs(rw_gait["period"] - ref.period) < 1e-9


def test_rimless_wheel_period_quadrature_branch():
    """A steep ramp with 5 spokes (slope > a, C < 0): the quadrature period agrees with a simulated step."""
    params = dict(length=1.0, gravity=9.81, spokes=5, slope=1.4)
    ref = walkers.rimless_wheel_reference(**params)
    assert ref.period_method == "quadrature"
    rhs, _, guard, reset = rw_numpy(**params)
    T, z_minus, z_plus = step(rhs, guard, reset, ref.post_impact_state)
    assert abs(T - ref.period) < 1e-9
    assert np.max(np.abs(z_plus - ref.post_impact_state)) < 1e-9
    assert np.max(np.abs(z_minus - ref.pre_impact_state)) < 1e-9


# ---------------------------------------------------------------------------------------------------------------
# compass gait
# ---------------------------------------------------------------------------------------------------------------


def test_compass_gait_fixed_point_and_period(cg_gait):
    assert np.max(np.abs(cg_gait["z"] - CG_POST_IMPACT)) < 1e-5
    assert np.max(np.abs(cg_gait["z_plus"] - cg_gait["z"])) < 1e-10
    assert abs(cg_gait["period"] - CG_PERIOD) < 1e-5
    # heel strike, not scuffing: the swing foot ahead, stance + swing = 2 slope, crossed transversally
    st, sw, vst, vsw = cg_gait["z_minus"]
    assert sw < st and abs(st + sw - 2 * CG["slope"]) < 1e-10 and vst + vsw > 0


def test_compass_gait_multipliers(cg_gait):
    """-0.199726 +- 0.544476i and 0.131573 to 1e-5.

    The step map P4: R^4 -> R^4 (from any state, flow to heel strike, reset) is constant along the flow,
    P4(phi_t(z)) = P4(z), so DP4 f(z*) = 0: its FD Jacobian has the eigenvalue 0 (eigenvector f(z*)) besides the
    three multipliers. Its image lies in the section stance + swing = 2 slope (the reset's image of the guard), and
    the map restricted to the section in the coordinates (swing, stance', swing') is 3-D with exactly the three
    non-trivial multipliers. (The trivial multiplier 1 belongs to the monodromy Xi Phi(T-, 0+), not to the step
    map.)"""
    w3 = sort_eig(np.linalg.eigvals(cg_gait["J3"]))
    assert np.max(np.abs(w3 - sort_eig(CG_MULTIPLIERS))) < 1e-5
    w4 = np.linalg.eigvals(cg_gait["J4"])
    i0 = np.argmin(np.abs(w4))
    assert abs(w4[i0]) < 1e-6
    assert np.max(np.abs(sort_eig(np.delete(w4, i0)) - w3)) < 1e-6
    rhs = cg_numpy(**CG)[0]
    f = rhs(cg_gait["z"])
    assert np.linalg.norm(cg_gait["J4"] @ f) < 1e-6 * np.linalg.norm(f)


def test_compass_gait_flow_conserves_drake_energy(cg_gait):
    """The model's flow (u = 0) conserves Drake's DoCalcKineticEnergy + DoCalcPotentialEnergy over the step."""
    hs = walkers.compass_gait(**CG)
    energy = cg_numpy(**CG)[4]
    sol = solve_ivp(lambda t, z: hs.flow.drift(z), (0.0, cg_gait["period"]), cg_gait["z"], **TOL)
    E = [energy(z) for z in sol.y.T]
    assert np.max(np.abs(np.array(E) - E[0])) < 1e-9 * abs(E[0])
    assert np.max(np.abs(sol.y[:, -1] - cg_gait["z_minus"])) < 1e-9
