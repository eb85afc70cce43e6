"""Control systems and transverse coordinates: validation, closed-form transformations, Lemma 1."""

import math

import casadi as ca
import numpy as np
import pytest

import orbitlib as ol
from orbitlib.paper import systems
from orbitlib.errors import InvalidSystemError, OutsideTubeError
from orbitlib.core.integrate import integrate


def test_control_system_rejects_wrong_shapes_and_numpy_functions():
    with pytest.raises(InvalidSystemError, match="must return 2 entries"):
        ol.ControlSystem(lambda z: [z[1]], lambda z: [[0], [1]], 2, 1)
    with pytest.raises(InvalidSystemError, match="2x1"):
        ol.ControlSystem(lambda z: [z[1], -z[0]], lambda z: [[0, 1], [1, 0]], 2, 1)
    with pytest.raises(InvalidSystemError, match="casadi functions"):
        ol.ControlSystem(lambda z: [math.sin(z[1]), -z[0]], lambda z: [[0], [1]], 2, 1)


def test_transverse_system_requires_the_x0_axis_to_be_the_orbit():
    with pytest.raises(InvalidSystemError, match=r"x0' = 1"):
        ol.TransverseSystem.from_callables(2, 1, 1.0, lambda x: [2.0, 0.0], lambda x: [[0], [1]])
    with pytest.raises(InvalidSystemError, match="period"):
        ol.TransverseSystem.from_callables(2, 1, -1.0, lambda x: [1.0, 0.0], lambda x: [[0], [1]])


def test_mass_spring_derived_model_matches_the_hand_derivation():
    """x0 = -arctan(z2/z1), x1 = |z|^2/2 - 1 give x0' = 1 - cos(x0) u / r, x1' = -r sin(x0) u, r = sqrt(2(x1+1))."""
    sys_d = systems.mass_spring_derived()
    rng = np.random.default_rng(1)
    for _ in range(20):
        x = np.r_[rng.uniform(0, 2 * np.pi), rng.uniform(-0.5, 0.5)]
        r = np.sqrt(2 * (x[1] + 1))
        assert np.allclose(sys_d.drift(x), [1.0, 0.0], atol=1e-14)
        assert np.allclose(sys_d.input_matrix(x), [[-np.cos(x[0]) / r], [-r * np.sin(x[0])]], atol=1e-13)


def test_mass_spring_printed_model_is_not_the_derived_one():
    printed, derived = systems.mass_spring_printed(), systems.mass_spring_derived()
    x = np.array([0.4, 0.0])
    assert not np.allclose(printed.input_matrix(x), derived.input_matrix(x), atol=1e-3)


def test_satellite_printed_model_equals_the_one_derived_from_the_polar_equations():
    printed, derived = systems.satellite_printed(), systems.satellite_derived()
    rng = np.random.default_rng(2)
    for _ in range(20):
        x = np.r_[rng.uniform(0, 7), rng.uniform(-0.5, 0.5, size=2)]
        assert np.allclose(printed.drift(x), derived.drift(x), atol=1e-13)
        assert np.allclose(printed.input_matrix(x), derived.input_matrix(x), atol=1e-13)


def test_from_embedding_reproduces_the_z_trajectory():
    """Simulate z' = f + g u and x' = F + G u independently; psi(x(t)) must equal z(t)."""
    sys_z = systems.mass_spring_system()
    sys_x = systems.mass_spring_derived()
    u = 0.3
    x0 = np.array([0.2, 0.1])
    z0 = sys_x.to_z(x0)
    times = np.linspace(0, 1.5, 7)
    zt = integrate(lambda z: sys_z.functions[0](z) + sys_z.functions[1](z) * u, z0, times)
    xt = integrate(lambda x: sys_x.drift_fn(x) + sys_x.input_fn(x) * u, x0, times)
    assert np.allclose([sys_x.to_z(x) for x in xt], zt, atol=1e-9)


@pytest.mark.parametrize("model", ["printed", "derived", "hale"])
def test_lemma_1_holds_for_the_mass_spring_models(model):
    rep = systems.mass_spring_problem(model).system.periodic_lemma_report()
    assert rep.passed(1e-9), rep


def test_lemma_1_holds_in_hale_frames(rayleigh, hopf3):
    for case in (rayleigh, hopf3):
        rep = case["tsys"].periodic_lemma_report()
        assert rep.passed(1e-9), rep


def test_transverse_parts_reassemble_the_drift(hopf3):
    tsys = hopf3["tsys"]
    x = np.array([1.1, 0.02, -0.03])
    p = tsys.parts(x)
    F = tsys.drift(x)
    assert np.isclose(F[0], 1 + p.f0)
    assert np.allclose(F[1:], p.A @ x[1:] + p.fa, atol=1e-14)
    assert np.allclose(tsys.input_matrix(x), np.vstack([p.g0, p.ga]))


# --- Hale's frame --------------------------------------------------------------------------------------------
def test_hale_frame_is_orthonormal_periodic_and_normal_to_the_orbit(hopf3):
    fr = hopf3["frame"]
    T = fr.period
    for x0 in np.linspace(0, T, 23):
        E = np.column_stack([fr.e0(x0), fr.Z(x0)])
        assert np.allclose(E.T @ E, np.eye(3), atol=1e-10)
    assert np.allclose(fr.Z(T), fr.Z(0.0), atol=1e-12)
    assert np.allclose(fr.Z(T, 1), fr.Z(0.0, 1), atol=1e-10)


def _twisted_hopf():
    """A planar Hopf cycle bent by z3 = w + h(u, v), h = u v (1 + u) / 2: a chiral space curve, so transport has holonomy."""
    def f(z):
        u, v = z[0], z[1]
        w = z[2] - 0.5 * u * v * (1 + u)
        r2 = u * u + v * v
        F0, F1, F2 = u - v - u * r2, u + v - v * r2, -w
        return [F0, F1, F2 + 0.5 * (F0 * v * (1 + 2 * u) + u * (1 + u) * F1)]
    return ol.ControlSystem(f, lambda z: [[0.0], [0.0], [1.0]], 3, 1, "twisted Hopf")


def test_frame_closes_when_minimal_rotation_transport_has_holonomy():
    system = _twisted_hopf()
    orbit = ol.find_periodic_orbit(system, [1.0, 0.0, 0.0], 6.3)
    assert abs(orbit.period - 2 * np.pi) < 1e-8
    fr = ol.hale_frame(orbit)
    assert fr.holonomy_angle > 1e-3  # the transported frame alone would not close
    assert fr.orthonormality_error < 1e-9
    assert np.allclose(fr.Z(orbit.period), fr.Z(0.0), atol=1e-12)
    assert ol.transverse_system(system, fr).periodic_lemma_report().passed(1e-8)


def test_trimming_drops_harmonics_below_the_frames_own_accuracy():
    """The n = 3 frame of the twisted Hopf cycle: with the default trim the frame and the orbit have fewer harmonics and agree with the untrimmed
    ones to the frame's own tolerance (``tol = 1e-11``), and the orthonormality error reported is that of the trimmed
    frame (measured here anew)."""
    orbit = ol.find_periodic_orbit(_twisted_hopf(), [1.0, 0.0, 0.0], 6.3)
    full, fr = ol.hale_frame(orbit, trim=0.0), ol.hale_frame(orbit)
    assert fr.Z.modes < full.Z.modes and fr.gamma.modes < full.gamma.modes
    t = np.linspace(0.0, orbit.period, 997)
    assert np.max(np.abs(fr.Z(t) - full.Z(t))) < 1e-11 and np.max(np.abs(fr.gamma(t) - full.gamma(t))) < 1e-12
    d = fr.gamma(t, 1)
    E = np.concatenate([(d / np.linalg.norm(d, axis=1, keepdims=True))[:, :, None], fr.Z(t)], axis=2)
    assert np.max(np.abs(np.swapaxes(E, 1, 2) @ E - np.eye(3))) <= 10 * fr.orthonormality_error
    assert fr.orthonormality_error < 1e-11
    coarse = ol.hale_frame(orbit, trim=1e-6)  # trimming Z that much would break the tolerance: Z is kept whole
    assert coarse.orthonormality_error < 1e-11 and coarse.Z.modes >= fr.Z.modes


def test_an_unresolved_transported_frame_is_refused():
    """n = 3 on Van der Pol's relaxation oscillation (mu = 5, with a decoupled stable third state): the transported
    frame cannot follow the sharp turns within the allowed samples; a typed error, not a frame off by 1e-4."""
    from orbitlib.errors import OrbitNotClosedError

    vdp3 = ol.ControlSystem(lambda z: [z[1], 5.0 * (1 - z[0] ** 2) * z[1] - z[0], -z[2]],
                            lambda z: [[0.0], [1.0], [0.0]], 3, 1)
    orbit = ol.find_periodic_orbit(vdp3, [2.0, 0.0, 0.0], 11.5)
    with pytest.raises(OrbitNotClosedError, match="frame is not resolved"):
        ol.hale_frame(orbit, max_samples=2500)


@pytest.mark.parametrize("mu", [1.0, 5.0])
def test_the_planar_frame_is_the_closed_form_normal_however_sharp_the_turns(mu):
    """n = 2: ``Z`` is ``e0`` turned by +90 degrees in closed form (orthonormal to rounding on Van der Pol's relaxation
    oscillation, where an interpolant sampled uniformly in time was off by 2e-4 at mu = 5); its derivatives agree with
    central differences and with the CasADi expression that ``psi`` uses, and the interpolated frame (fixed samples)
    converges to it."""
    vdp = ol.ControlSystem(f=lambda z: [z[1], mu * (1 - z[0] ** 2) * z[1] - z[0]], g=lambda z: [[0.0], [1.0]], n=2, m=1)
    orbit = ol.find_periodic_orbit(vdp, z_guess=[2.0, 0.0], period_guess=6.6 if mu == 1 else 11.5)
    fr = ol.hale_frame(orbit)
    assert isinstance(fr.Z, ol.core.frame.PlanarNormal)
    t = np.linspace(0.0, orbit.period, 1201)
    E = np.concatenate([fr.e0(t)[:, :, None], fr.Z(t)], axis=2)
    assert np.max(np.abs(np.swapaxes(E, 1, 2) @ E - np.eye(2))) < 1e-14 and fr.orthonormality_error < 1e-14
    assert np.linalg.det(E).min() > 0  # turned by +90 degrees
    h = 1e-5
    for d in (1, 2):
        fd = (fr.Z(t + h, d - 1) - fr.Z(t - h, d - 1)) / (2 * h)
        scale = np.max(np.abs(fr.Z(t, d)))
        assert np.max(np.abs(fd - fr.Z(t, d))) < 1e-5 * scale
    import casadi as ca
    s = ca.SX.sym("s")
    for d in (0, 1, 2):
        fn = ca.Function("z", [s], [fr.Z.casadi(s, d)])
        assert np.max(np.abs(np.array(fn(0.37)).ravel() - fr.Z(0.37, d).ravel())) < 1e-12 * max(1.0, scale)
    if mu == 1:
        sampled = ol.hale_frame(orbit, samples=401)
        assert np.max(np.abs(sampled.Z(t) - fr.Z(t))) < 1e-9


def test_nearest_point_projection_inverts_the_embedding_over_the_whole_period(hopf3):
    fr = hopf3["frame"]
    rng = np.random.default_rng(3)
    for x0 in np.r_[np.linspace(0, fr.period, 13, endpoint=False), fr.period - 1e-9, 1e-9]:
        xa = rng.uniform(-1, 1, size=2) * 0.4 * fr.tube_radius
        x = np.r_[x0, xa]
        back = fr.to_x(fr.to_z(x))
        dphase = (back[0] - x0 + fr.period / 2) % fr.period - fr.period / 2
        assert abs(dphase) < 1e-10 and np.allclose(back[1:], xa, atol=1e-10)


@pytest.mark.parametrize("case", ["rayleigh", "hopf3"])
def test_Dpsi_is_the_jacobian_of_the_embedding(case, request):
    """MovingFrame.Dpsi against central differences of to_z (step 1e-5: error ~1e-10), and det Dpsi(x0, 0) = |gamma'|
    for an orthonormal frame normal to the orbit."""
    fr = request.getfixturevalue(case)["frame"]
    rng = np.random.default_rng(5)
    h = 1e-5
    for x0 in np.linspace(0, fr.period, 5, endpoint=False):
        x = np.r_[x0, rng.uniform(-0.3, 0.3, size=fr.n - 1) * fr.tube_radius]
        fd = np.column_stack([(fr.to_z(x + h * e) - fr.to_z(x - h * e)) / (2 * h) for e in np.eye(fr.n)])
        assert np.max(np.abs(fr.Dpsi(x) - fd)) < 1e-8
        on = np.r_[x0, np.zeros(fr.n - 1)]
        assert abs(abs(np.linalg.det(fr.Dpsi(on))) - np.linalg.norm(fr.gamma(x0, 1))) < 1e-8


def test_projection_raises_outside_the_tube(hopf3):
    fr = hopf3["frame"]
    with pytest.raises(OutsideTubeError, match="not unique"):
        fr.to_x(np.array([0.0, 0.0, 0.0]))  # the centre of the circle: every point is a foot point


def test_embedded_models_and_used_hamiltonians_pickle(hopf3):
    """The disk cache pickles results that hold models: a model derived through Hale's frame (which keeps its source
    model's compiled f, g, Df for the orbit formulas), its Hamiltonian system after its functions were built, and the
    linearization with its cached periodic LQ data round-trip through pickle and evaluate to the same numbers."""
    import pickle

    lin = hopf3["lin"]
    ham = lin.hamiltonian
    q = np.r_[0.3, 0.01, -0.02, 0.0, 0.1, 0.2]
    before = (ham.vector_field(q), ham.H(q), lin.calH(0.3), lin.periodic_lq().growth_profile[1][:5])
    copy = pickle.loads(pickle.dumps(lin))
    assert copy.hamiltonian.problem.system.model_fns is not None and copy.route == "orbit formulas"
    after = (copy.hamiltonian.vector_field(q), copy.hamiltonian.H(q), copy.calH(0.3),
             copy.periodic_lq().growth_profile[1][:5])
    for a, b in zip(before, after):
        assert np.array_equal(np.asarray(a), np.asarray(b))


def test_coordinate_domain_is_the_determinant_ratio_on_both_branches():
    """c(x) = det Dpsi(x) / det Dpsi(x0, 0) against numpy's determinant of the numeric Jacobian: for Hale's coordinates
    of a ring with n = 8 (psi affine in xa: the one-solve formula) and for a psi that is nonlinear in xa (the
    symbolic determinant). A sign error or a wrong column would show at these states, where c ranges over ~0.6..1.4."""
    import casadi as ca

    from orbitlib.examples.oscillator_ring import ring_reference, stuart_landau_ring

    system, ref = stuart_landau_ring(4, [0]), ring_reference(4, [0])
    orbit = ol.find_periodic_orbit(system, ref.z0 + 1e-3, 1.01 * ref.period)
    hale = ol.transverse_system(system, ol.hale_frame(orbit))
    circle = ol.ControlSystem(lambda z: [-z[1] + z[0] * (1 - z[0] ** 2 - z[1] ** 2),
                                         z[0] + z[1] * (1 - z[0] ** 2 - z[1] ** 2)], lambda z: [[z[0]], [z[1]]], 2, 1)
    # z = rho(x1) (cos x0, sin x0) with rho = 1 + x1 + x1^2: det Dpsi = rho rho' is nonlinear in xa
    polar = ol.TransverseSystem.from_embedding(
        circle, lambda x: [(1 + x[1] + x[1] ** 2) * ca.cos(x[0]), (1 + x[1] + x[1] ** 2) * ca.sin(x[0])], 2 * np.pi)
    rng = np.random.default_rng(3)
    for tsys, scale, affine in ((hale, 0.3, True), (polar, 0.4, False)):
        x = ca.SX.sym("x", tsys.n)
        jac = ca.Function("Dpsi", [x], [ca.jacobian(tsys.embedding_fn(x), x)])
        # the branch this case takes: Dpsi's columns 2..n independent of xa (one solve) or not (the determinant)
        assert ca.depends_on(ca.jacobian(tsys.embedding_fn(x), x)[:, 1:], x[1:]) is not affine
        X = np.column_stack([rng.uniform(0, tsys.period, 6), scale * rng.uniform(-1, 1, (6, tsys.n - 1))])
        c = np.array(tsys.coordinate_domain_fn.map(6)(X.T), dtype=float).ravel()
        ref_c = [np.linalg.det(np.array(jac(xi))) / np.linalg.det(np.array(jac(np.r_[xi[0], np.zeros(tsys.n - 1)])))
                 for xi in X]
        assert np.ptp(c) > 0.1 and np.max(np.abs(c - ref_c)) < 1e-12


def test_jacobian_solve_refines_as_far_as_the_frames_orthonormality_needs():
    """MovingFrame.jacobian_solve against numpy's solve of Dpsi off the orbit (|xa| half the tube radius), on a
    non-planar orbit: on frames from few samples (eps 5e-4, and 1e-2 beyond JACOBIAN_SOLVE_MAX_ERROR) the default
    (more refinements, or the LU) is exact to rounding where one refinement leaves about eps^2 and none eps."""
    from orbitlib.core.frame import JACOBIAN_SOLVE_MAX_ERROR

    system = ol.ControlSystem(lambda z: [z[1], (1 - z[0] ** 2) * z[1] - z[0], -z[2] + z[0] ** 2],
                              lambda z: [[0.0], [1.0], [0.0]], 3, 1, "Van der Pol with a slaved third state")
    orbit = ol.find_periodic_orbit(system, [2.0, 0.0, 2.0], 6.66)
    f, g = system.functions
    rng = np.random.default_rng(0)
    for samples, (lo, hi) in ((101, (1e-4, 1e-3)), (61, (JACOBIAN_SOLVE_MAX_ERROR, 1e-1))):
        frame = ol.hale_frame(orbit, samples=samples)
        assert lo < frame.orthonormality_error < hi
        x = ca.SX.sym("x", 3)
        z = frame.psi_expr(x)
        D, rhs = ca.jacobian(z, x), ca.horzcat(f(z), g(z))
        fn = ca.Function("solves", [x], [D, rhs] + [frame.jacobian_solve(x, D, rhs, refinements=k) for k in (None, 1, 0)])
        errors = np.zeros(3)
        for _ in range(20):
            xa = rng.standard_normal(2)
            point = np.r_[rng.uniform(0.0, frame.period), 0.5 * frame.tube_radius * xa / np.linalg.norm(xa)]
            Dv, R, *solves = (np.array(v) for v in fn(point))
            exact = np.linalg.solve(Dv, R)
            errors = np.maximum(errors, [np.max(np.abs(s - exact)) / np.max(np.abs(exact)) for s in solves])
        eps = frame.orthonormality_error
        assert errors[0] < 1e-14, errors
        assert errors[1] > 1e-3 * eps ** 2 and errors[2] > 1e-2 * eps, (errors, eps)


def test_the_symbolic_embedding_is_the_numeric_one_also_for_a_sampled_planar_frame(rayleigh):
    """``psi_expr`` (what the transformed model is built from) equals ``to_z`` (what the projections and the controller
    use) for n = 2: with the closed-form planar normal and with a frame sampled at fixed ``samples``, whose
    interpolated Z is 1e-2 off the normal (psi_expr took the closed form there while to_z took the interpolant)."""
    orbit = rayleigh["orbit"]
    x = ca.SX.sym("x", 2)
    rng = np.random.default_rng(4)
    points = np.column_stack([rng.uniform(0.0, orbit.period, 25), rng.uniform(-0.1, 0.1, 25)])
    for frame in (rayleigh["frame"], ol.hale_frame(orbit, samples=31)):
        fn = ca.Function("psi", [x], [frame.psi_expr(x)])
        gap = max(np.max(np.abs(np.array(fn(p)).ravel() - frame.to_z(p))) for p in points)
        assert gap < 1e-13, gap
    normal = rayleigh["frame"].Z(points[:, 0])
    assert np.max(np.abs(ol.hale_frame(orbit, samples=31).Z(points[:, 0]) - normal)) > 1e-3
