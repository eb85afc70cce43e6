"""The C controller across impacts (orbitlib.synthesis.hybrid_controller): compiled, against the Python series
feedback at states over the whole continued flight, at states on the guard and at their resets (the phase decided
across the impact from the state alone), in the closed loop through the impacts, and at bad inputs."""

import numpy as np
import pytest

from orbitlib.control.hybrid_loop import simulate_hybrid_feedback
from orbitlib.errors import ControllerExportError
from orbitlib.synthesis.hybrid_controller import (PIECE_COEFFICIENTS, TABLE_RTOL, compile_hybrid_controller,
                                                  export_hybrid_controller)

pytestmark = pytest.mark.skipif(__import__("shutil").which("gcc") is None, reason="needs gcc")


@pytest.fixture(scope="module")
def controllers(wheel, gait, tmp_path_factory):
    out = {}
    for case, objs in (("wheel", wheel), ("gait", gait)):
        exported = export_hybrid_controller(tmp_path_factory.mktemp(case), objs[-1], name=f"{case}_ctl")
        out[case] = (objs, exported, compile_hybrid_controller(exported))
    return out


@pytest.mark.parametrize("case", ["wheel", "gait"])
def test_the_export_checks_itself_against_python(case, controllers):
    """The export's own check: 44 states (both ends of the continued flight, both sides of 0 and T, the tables' piece
    ends, 4 pairs on the guard and after the reset), phase and coordinates to 1e-10 (measured 1e-12 and 1e-14), the
    series' input to 1e-9 at every state (measured 1e-11), the linear fallback's where the series is not trusted
    (measured 2e-13; trusted at half the states or more), the HJE residual to 1e-4; the tables resolve the series to
    TABLE_RTOL with a power-of-two number of pieces."""
    _, exported, _ = controllers[case]
    check = exported.check
    assert check["states"] == 44 and check["impact_pairs"] == 4
    assert check["trusted"] >= 22 and check["trusted"] + check["compared_fallback"] + check["refused_by_both"] == 44
    assert check["max_phase_error"] <= 1e-10 and check["max_coordinates_error"] <= 1e-10
    assert check["max_input_error"] <= 1e-9 and check["max_fallback_error"] <= 1e-9
    assert check["max_hje_residual_error"] <= 1e-4
    assert exported.table_error <= TABLE_RTOL and exported.pieces & (exported.pieces - 1) == 0
    assert {p.name for p in exported.files} >= {f"{case}_ctl.c", f"{case}_ctl.h", f"{case}_ctl_data.h"}
    assert exported.as_dict()["coefficients_per_piece"] == PIECE_COEFFICIENTS


@pytest.mark.parametrize("case", ["wheel", "gait"])
def test_the_phase_is_decided_across_the_impact(case, controllers):
    """States meeting the guard early and late (|xa-| from 0.5 % to 2 % of the orbit's size, 6 directions) get phases
    near T, on the side where they strike, and their resets phases near 0: the same as Python's phase to 1e-10 T,
    with no state carried between the calls (one fresh state each)."""
    (system, orbit, ric, fb, series), _, compiled = controllers[case]
    T = orbit.period
    size = float(np.abs(series.scan[1]).max())
    rng = np.random.default_rng(11)
    sides = set()
    for r in (0.005, 0.008, 0.011, 0.014, 0.017, 0.02):
        d = rng.normal(size=series.n - 1)
        xa = r * size * d / np.linalg.norm(d)
        s_minus = series.nonlinear_jump(xa)[0]
        z_minus = series.gamma(s_minus) + series.frames(s_minus) @ xa
        z_plus = system.reset_state(z_minus)
        before, after = compiled(z_minus), compiled(z_plus)
        assert before.status in (0, 1) and after.status in (0, 1)
        assert abs(before.x[0] - series.phase(z_minus)) <= 1e-10 * T and abs(before.x[0] - T) < 0.05 * T
        assert abs(after.x[0] - series.phase(z_plus)) <= 1e-10 * T and abs(after.x[0]) < 0.05 * T
        assert abs(before.guard) < 1e-8 and after.guard > 0
        sides.add(bool(before.x[0] > T))
    assert sides == {True, False}  # both late and early strikes were among them


def test_the_compiled_closed_loop_costs_what_the_python_series_costs(controllers):
    """The compass gait from a 1 % start: the hybrid closed loop with the compiled controller as the feedback (every
    impact located by the same event function) costs what the Python series feedback's loop costs, to 1e-7 (measured
    1.7e-9; the loops differ only in how the phase is found), with the same number of impacts."""
    (system, orbit, ric, fb, series), _, compiled = controllers["gait"]
    z0 = orbit.z0 + 0.01 * np.array([0.214244, 0.509361, 0.204854, -0.80789])
    ref = simulate_hybrid_feedback(system, series, z0, 40, gait=fb, converged=1e-7, rtol=1e-10)
    got = simulate_hybrid_feedback(system, compiled.feedback, z0, 40, gait=fb, converged=1e-7, rtol=1e-10)
    assert not ref.fell and not got.fell and ref.steps == got.steps >= 3
    assert abs(got.cost / ref.cost - 1) < 1e-7


def test_bad_input_untrusted_states_and_bad_settings(controllers, tmp_path):
    """NaN: status 3, u = 0, no coordinates. A state far from the orbit: status 2 and u = 0. A state where the series
    is not trusted: status 1 with u = 0, or with the fallback the linear feedback -K(s) xa of the same Riccati
    solution (to 1e-9), clipped to u_max. The plant is the model's. A bad name or a non-series input is refused."""
    (system, orbit, ric, fb, series), exported, compiled = controllers["gait"]
    out = compiled(np.full(4, np.nan))
    assert out.status == 3 and np.all(out.u == 0) and np.all(np.isnan(out.x))
    far = compiled(orbit.z0 + 10.0)
    assert far.status == 2 and np.all(far.u == 0)
    s = 0.5 * orbit.period
    z = series.gamma(s) + series.frames(s) @ np.array([0.05, -0.05, 0.1])
    plain = compiled(z)
    assert plain.status == 1 and plain.hje_residual > exported.trust and np.all(plain.u == 0)
    fallback = compiled(z, compiled.new_state(fallback=True))
    s_ref, xa = series.coordinates(z)
    u_lin = -series.linear_gain(s_ref) @ xa
    assert fallback.status == 1 and np.allclose(fallback.u, u_lin, rtol=1e-9, atol=1e-12)
    clipped = compiled(z, compiled.new_state(fallback=True, u_max=0.5 * abs(u_lin[0])))
    assert abs(clipped.u[0]) == pytest.approx(0.5 * abs(u_lin[0]))
    u = np.array([0.3])
    assert np.allclose(compiled.plant(z, u), system.flow.rhs(z, u), rtol=1e-13, atol=1e-13)
    with pytest.raises(ControllerExportError, match="C identifier"):
        export_hybrid_controller(tmp_path, series, name="1bad")
    with pytest.raises(ControllerExportError, match="taken"):
        export_hybrid_controller(tmp_path, series, name="phase")
    with pytest.raises(ControllerExportError, match="HybridSeriesSolution"):
        export_hybrid_controller(tmp_path, ric)


def test_two_inputs_low_degree_and_the_interval_s_ends(tmp_path):
    """A rimless wheel with two inputs (m = 2, state-dependent g) exports at degrees 2 and 4 and passes its own check
    (the tables of K(s) = 1/2 R^-1 (Z^T g)^T P hold m rows); at states whose foot point lies at or just inside the
    ends of the continued flight, the C and Python agree: the same phase and input, or both refuse the state."""
    import casadi as ca

    import orbitlib as ol
    from orbitlib.core.hybrid import HybridSystem
    from orbitlib.core.system import ControlSystem
    from orbitlib.errors import OutsideTubeError
    from orbitlib.examples import walkers
    from orbitlib.synthesis.hybrid_series import solve_hybrid_series

    ref = walkers.rimless_wheel_reference()
    half, slope = np.pi / 8, 0.08
    flow = ControlSystem(lambda z: [z[1], 9.81 * ca.sin(z[0])],
                         lambda z: [[0.3 + 0.2 * z[1], 0.0], [1.0, 0.5 * ca.cos(z[0])]], 2, 2, "wheel, two inputs")
    system = HybridSystem(flow, lambda z: slope + half - z[0], lambda z: [z[0] - 2 * half, np.cos(2 * half) * z[1]])
    orbit = ol.find_hybrid_orbit(system, [ref.post_impact_state[0], 1.2], 0.5)
    ric = ol.hybrid_riccati(ol.hybrid_transverse(orbit, ol.QuadraticCost([[1.0]], np.diag([1.0, 2.0]))))
    for degree in (2, 4):
        series = solve_hybrid_series(ric, degree)
        exported = export_hybrid_controller(tmp_path / f"d{degree}", series, name="two_inputs")
        assert exported.m == 2 and exported.check["max_input_error"] <= 1e-9
        assert exported.check["max_fallback_error"] <= 1e-9
    compiled = compile_hybrid_controller(exported)
    a, b = series.interval
    for s in (a, a + 1e-9 * (b - a), b - 1e-9 * (b - a), b):
        for xa in (-0.01, 0.01):
            z = series.gamma(s) + series.frames(s) @ np.array([xa])
            out = compiled(z)
            try:
                s_ref = series.phase(z)
            except OutsideTubeError:
                assert out.status == 2
                continue
            assert out.status in (0, 1) and abs(out.x[0] - s_ref) <= 1e-10 * (b - a)
            if out.status == 0:
                assert np.allclose(out.u, series.input(z, s_ref), rtol=1e-9, atol=1e-12)
