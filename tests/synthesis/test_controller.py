"""The deployable controller u = feedback(z) (orbitlib.synthesis.controller): the compiled C against Python.

References: ``MovingFrame.to_x`` (the nearest-point projection), ``SeriesSolution.feedback`` and
``relative_hje_residual``, the linear PRE gain, and the closed loops of Python's own simulation (CVODES on the
transverse model, ``simulate_feedback``); the pure-C RK4 loop against them at two steps (its fourth order).
"""

import re
import shutil
import subprocess

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import orbitlib as ol
from orbitlib import examples
from orbitlib.errors import ControllerExportError, InvalidSettingsError, OutsideTubeError
from orbitlib.synthesis.controller import compile_controller, export_controller
from orbitlib.synthesis.series import solve_series

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")


def _pipeline(system, z_guess, period_guess, Q, degree=4, orbit=None):
    orbit = orbit or ol.find_periodic_orbit(system, z_guess, period_guess)
    frame = ol.hale_frame(orbit)
    problem = ol.OrbitalProblem(ol.transverse_system(orbit.system, frame), ol.QuadraticCost(Q, [[1.0]]))
    ric = ol.solve_periodic_riccati(ol.linearize(ol.hamiltonian_system(problem)).periodic_lq())
    return frame, problem, ric, solve_series(problem, ric, degree=degree)


@pytest.fixture(scope="module")
def vdp(tmp_path_factory):
    frame, problem, ric, series = _pipeline(examples.van_der_pol_system(), [2.0, 0.0], 6.6, [[1.0]])
    exported = export_controller(tmp_path_factory.mktemp("vdp"), frame, problem, ric, series=series, name="vdp_ctl")
    return frame, problem, ric, series, exported, compile_controller(exported)


@pytest.fixture(scope="module")
def vdp_linear(vdp, tmp_path_factory):
    frame, problem, ric, *_ = vdp
    exported = export_controller(tmp_path_factory.mktemp("vdp_lin"), frame, problem, ric, name="vdp_lin")
    return frame, problem, ric, None, exported, compile_controller(exported)


@pytest.fixture(scope="module")
def cartpole(tmp_path_factory):
    frame, problem, ric, series = _pipeline(None, None, None, np.eye(3), orbit=examples.cartpole_orbit(amplitude=1.0))
    exported = export_controller(tmp_path_factory.mktemp("cp"), frame, problem, ric, series=series, name="cp_ctl")
    return frame, problem, ric, series, exported, compile_controller(exported)


def _cartpole_starts():
    """The four disturbances of notebook 13 (physical states)."""
    mu = examples.CARTPOLE_PARAMETERS["pole_mass"] / examples.CARTPOLE_PARAMETERS["cart_mass"]

    def at_rest(theta, shift=0.0):
        return np.array([shift - mu * np.sin(theta) / (1 + mu), theta, 0.0, 0.0])
    return [at_rest(1.25), at_rest(0.8), at_rest(1.0, 0.3), at_rest(1.0) + [0, 0, 0.1, 0]]


def _vdp_starts(frame):
    """Four states at distances 0.2-0.35 inside and outside the cycle, given in z."""
    T = frame.period
    return [frame.to_z(x) for x in ([0.1 * T, 0.3], [0.35 * T, -0.2], [0.6 * T, 0.35], [0.85 * T, -0.3])]


def _wrapped(dx, T):
    dx = np.array(dx, dtype=float)
    dx[0] = (dx[0] + 0.5 * T) % T - 0.5 * T
    return dx


# -- the export checks itself ------------------------------------------------------------------------------------
@pytest.mark.parametrize("case", ["vdp", "cartpole"])
def test_the_export_reports_its_own_check(case, request):
    *_, exported, _ = request.getfixturevalue(case)
    check = exported.check
    assert check["states"] == 12 and check["calls"] == 24
    assert check["max_coordinates_error"] < 1e-12 and check["max_input_error"] < 1e-12
    assert check["max_hje_residual_error"] < 1e-6
    assert exported.modes["gain_table_error"] <= 1e-11
    assert {p.name for p in exported.files} >= {f"{exported.name}{s}" for s in (".h", ".c", "_data.h", "_model.c",
                                                                                   "_sim.c")}


# -- coordinates -------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("case", ["vdp", "cartpole"])
@settings(max_examples=25, deadline=None)
@given(phase=st.floats(0.0, 1.0, exclude_max=True), radius=st.floats(0.0, 0.9), seed=st.integers(0, 2**16))
def test_coordinates_match_the_nearest_point_projection(case, phase, radius, seed, request):
    frame, *_, compiled = request.getfixturevalue(case)
    d = np.random.default_rng(seed).normal(size=frame.n - 1)
    x = np.r_[phase * frame.period, radius * frame.tube_radius * d / np.linalg.norm(d)]
    z = frame.to_z(x)
    x_ref = frame.to_x(z)
    cold = compiled(z)
    assert cold.status == 0 and cold.scanned
    assert np.max(np.abs(_wrapped(cold.x - x_ref, frame.period))) < 1e-11
    state = compiled.new_state()
    compiled(frame.to_z(x_ref + np.r_[0.01 * frame.period, 0.0 * x_ref[1:]]), state)  # a warm start nearby
    warm = compiled(z, state)
    assert warm.status == 0 and not warm.scanned and warm.iterations <= 6
    assert np.max(np.abs(_wrapped(warm.x - x_ref, frame.period))) < 1e-11


def test_states_without_coordinates_get_a_status_not_a_number(vdp):
    """On a grid over and around the cycle: where MovingFrame.to_x refuses, the C returns status 2, elsewhere the
    same coordinates."""
    frame, *_, compiled = vdp
    refused = 0
    for z in np.array(np.meshgrid(np.linspace(-3, 3, 13), np.linspace(-3.5, 3.5, 13))).reshape(2, -1).T:
        out = compiled(z)
        try:
            x = frame.to_x(z)
        except OutsideTubeError:
            refused += 1
            assert out.status == 2 and np.all(out.u == 0) and np.all(np.isnan(out.x)), z
            continue
        assert out.status in (0, 1), z
        assert np.max(np.abs(_wrapped(out.x - x, frame.period))) < 1e-10, z
    assert refused >= 1  # the centre (0, 0): two nearest points at once
    state = compiled.new_state()
    compiled(_vdp_starts(frame)[0], state)
    assert compiled(np.zeros(2), state).status == 2 and state.warm == 0  # a failure drops the warm start
    for bad in ([np.nan, 1.0], [np.inf, 0.0]):
        out = compiled(np.array(bad))
        assert out.status == 3 and np.all(out.u == 0)
    with pytest.raises(ControllerExportError, match="n = 2 entries"):
        compiled(np.zeros(3))


@pytest.mark.parametrize("case", ["vdp", "vdp_linear", "cartpole"])
@settings(max_examples=40, deadline=None)
@given(exponent=st.floats(-2.0, 308.0), seed=st.integers(0, 2**16), warm=st.booleans())
def test_a_number_is_returned_only_as_a_finite_one(case, exponent, seed, warm, request):
    """States of every magnitude up to the overflow of their squared distance (1e154) and beyond: a status <= 1 comes
    with finite coordinates and input, anything else with status 2 and u = 0, cold or warm-started."""
    frame, *_, compiled = request.getfixturevalue(case)
    d = np.random.default_rng(seed).normal(size=frame.n)
    z = 10.0 ** exponent * d / np.linalg.norm(d)
    state = compiled.new_state()
    if warm:
        compiled(frame.to_z(np.r_[0.37 * frame.period, np.zeros(frame.n - 1)]), state)
    out = compiled(z, state)
    if out.status <= 1:
        assert np.all(np.isfinite(out.u)) and np.all(np.isfinite(out.x)) and np.isfinite(out.hje_residual)
    else:
        assert out.status == 2 and np.all(out.u == 0) and np.all(np.isnan(out.x)), (z, out)
    if exponent > 160:
        assert out.status == 2  # the distances overflow: no nearest point can be told


def test_the_phase_wraps_and_a_bad_sample_keeps_the_warm_start(vdp):
    frame, *_, compiled = vdp
    T = frame.period
    state = compiled.new_state()
    for k in range(400):  # twice around, warm-started: the phase stays in [0, T) (or within 1e-12 T below 0)
        x = np.r_[(k * T / 200) % T, 0.2 * np.sin(k / 7.0)]
        out = compiled(frame.to_z(x), state)
        assert out.status == 0 and -1e-12 * T <= out.x[0] < T
        assert np.max(np.abs(_wrapped(out.x - frame.to_x(frame.to_z(x)), T))) < 1e-11
    assert compiled(np.array([np.nan, 0.0]), state).status == 3
    assert state.warm == 1 and np.all(np.isnan(state.x))  # a NaN sensor sample: no coordinates, the warm start kept
    after = compiled(frame.to_z(np.r_[0.01 * T, 0.1]), state)
    assert after.status == 0 and not after.scanned


# -- the feedback ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("case", ["vdp", "cartpole"])
def test_the_input_and_the_residual_are_the_series(case, request):
    frame, problem, ric, series, exported, compiled = request.getfixturevalue(case)
    rng = np.random.default_rng(3)
    for _ in range(12):
        d = rng.normal(size=frame.n - 1)
        x = np.r_[rng.uniform(0, frame.period), rng.uniform(0.05, 1.5) * frame.tube_radius * d / np.linalg.norm(d)]
        try:
            x = frame.to_x(frame.to_z(x))
        except OutsideTubeError:
            continue
        out = compiled(frame.to_z(x))
        rel = series.relative_hje_residual(x)
        assert abs(out.hje_residual - rel) <= 1e-7 * max(rel, 1e-3)
        if rel <= exported.trust:
            assert out.status == 0
            np.testing.assert_allclose(out.u, series.feedback(x), rtol=1e-10, atol=1e-12)
        else:
            assert out.status == 1 and np.all(out.u == 0)


def test_untrusted_states_return_the_saturated_linear_feedback_if_asked(vdp, tmp_path):
    frame, problem, ric, series, *_ = vdp
    strict = compile_controller(export_controller(tmp_path, frame, problem, ric, series=series, name="strict",
                                                  trust=1e-6, check=False))
    x = np.r_[0.3 * frame.period, 0.5 * frame.tube_radius]
    assert series.relative_hje_residual(x) > 1e-6
    z = frame.to_z(x)
    u_lin = -ric.gain(x[0]) @ x[1:]
    assert strict(z).status == 1 and np.all(strict(z).u == 0)
    out = strict(z, strict.new_state(fallback=True))
    assert out.status == 1
    np.testing.assert_allclose(out.u, u_lin, rtol=1e-10)
    bound = 0.5 * abs(u_lin[0])
    out = strict(z, strict.new_state(fallback=True, u_max=bound))
    np.testing.assert_allclose(out.u, np.sign(u_lin) * bound, rtol=1e-14)


def test_the_linear_controller_is_the_pre_gain(vdp, tmp_path):
    frame, problem, ric, *_ = vdp
    linear = export_controller(tmp_path, frame, problem, ric, name="lin")
    assert linear.method == "linear" and linear.degree is None and linear.check["max_input_error"] < 1e-12
    compiled = compile_controller(linear)
    for z in _vdp_starts(frame):
        x = frame.to_x(z)
        out = compiled(z)
        assert out.status == 0 and out.hje_residual == 0
        np.testing.assert_allclose(out.u, -ric.gain(x[0]) @ x[1:], rtol=1e-10, atol=1e-13)


def test_states_are_independent_so_loops_can_run_side_by_side(cartpole):
    frame, *_, compiled = cartpole
    starts = _cartpole_starts()
    paths = [[frame.to_z(frame.to_x(z) + np.r_[0.01 * k, 0, 0, 0]) for k in range(20)] for z in starts[:2]]
    alone = [[compiled(z, s).u for z in path] for path, s in zip(paths, (compiled.new_state(), compiled.new_state()))]
    a, b = compiled.new_state(), compiled.new_state()
    for k in range(20):
        np.testing.assert_array_equal(compiled(paths[0][k], a).u, alone[0][k])
        np.testing.assert_array_equal(compiled(paths[1][k], b).u, alone[1][k])
    assert not a.scanned and not b.scanned  # warm along their own paths


# -- closed loops ------------------------------------------------------------------------------------------------
def _starts(case, frame):
    return _vdp_starts(frame) if case == "vdp" else _cartpole_starts()


@pytest.mark.parametrize("case", ["vdp", "cartpole"])
def test_closed_loop_costs_agree_with_python(case, request):
    """The plant in z with the compiled controller against Python's closed loop in transverse coordinates."""
    frame, problem, ric, series, exported, compiled = request.getfixturevalue(case)
    plant = ol.Plant.from_transverse(problem)
    u_series = series.casadi_feedback()
    for z in _starts(case, frame):
        reference = ol.simulate_feedback(plant, lambda s: u_series(s), frame.to_x(z), 20.0, rtol=1e-11)
        loop = compiled.simulate(frame.orbit.system, z, 20.0)
        assert loop.worst_status == 0
        assert abs(loop.cost / reference.cost - 1) < 1e-6, (z, loop.cost, reference.cost)
        assert np.linalg.norm(loop.x[-1, 1:]) < 0.05 * np.linalg.norm(loop.x[0, 1:])  # it converges to the orbit


@pytest.mark.parametrize("case, steps", [("vdp", 3200), ("cartpole", 1000)])
def test_the_pure_c_closed_loop_reaches_the_same_cost_at_fourth_order(case, steps, request):
    frame, problem, ric, series, exported, compiled = request.getfixturevalue(case)
    z = _starts(case, frame)[0]
    u_series = series.casadi_feedback()
    J = ol.simulate_feedback(ol.Plant.from_transverse(problem), lambda s: u_series(s), frame.to_x(z), 20.0,
                             rtol=1e-12).cost
    (_, J1, s1), (_, J2, s2) = (compiled.closed_loop_rk4(z, 20.0 / k, k) for k in (steps, 2 * steps))
    assert s1 == s2 == 0
    e1, e2 = abs(J1 - J), abs(J2 - J)
    assert e2 < 1e-7 * J and 10 < e1 / e2 < 24  # the error falls 16x per halving: RK4's order
    assert abs(J2 + (J2 - J1) / 15 - J) < 1e-9 * J  # Richardson's estimate agrees with Python's cost


# -- the code ----------------------------------------------------------------------------------------------------
def test_the_code_allocates_nothing_and_writes_no_static_data(cartpole, tmp_path):
    *_, exported, _ = cartpole
    for path in (*exported.sources, exported.directory / f"{exported.name}_data.h"):
        text = path.read_text()
        assert not re.search(r"\b(malloc|calloc|realloc|free)\s*\(", text), path
        assert not re.search(r"^\s*static\s+(?!const\b)[\w\s\*]*\b\w+\s*(\[[^\]]*\])*\s*(=|;)", text, re.M), path
    main = exported.directory / f"{exported.name}.c"
    cmd = ["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2", "-c", main.name, "-o",
           str(tmp_path / "ctl.o")]
    proc = subprocess.run(cmd, cwd=exported.directory, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    header = (exported.directory / f"{exported.name}.h").read_text()
    for word in ("physical", "period", "status", "thread-safe", "gcc -O2 -c", "UNTRUSTED", "OUTSIDE_TUBE"):
        assert word in header


def test_the_readme_build_links_into_a_control_loop(cartpole, tmp_path):
    """``gcc -O2 -c <name>.c <name>_model.c``, linked with -lm into a program of its own (no Python, no ctypes):
    the same input and status as the loaded library, along a warm-started sequence of states."""
    frame, *_, exported, compiled = cartpole
    name = exported.name
    Z = [frame.to_z([frame.period * k / 7, 0.05 * k, -0.02, 0.01 * k]) for k in range(7)]
    rows = ", ".join("{" + ", ".join(repr(float(v)) for v in z) + "}" for z in Z)
    loop = tmp_path / "loop.c"
    loop.write_text(f"""#include <stdio.h>
#include "{name}.h"
static const double Z[{len(Z)}][{exported.n}] = {{{rows}}};
int main(void) {{
  {name}_state s;
  double u[{exported.m}];
  {name}_init(&s);
  for (int k = 0; k < {len(Z)}; ++k) {{
    int status = {name}(&s, Z[k], u);
    printf("%d %.17g %.17g\\n", status, u[0], s.x[0]);
  }}
  return 0;
}}
""")
    for cmd in (["gcc", "-O2", "-c", *(str(p) for p in exported.sources)],  # the objects land in tmp_path
                ["gcc", "-O2", "-I", str(exported.directory), "loop.c", f"{name}.o", f"{name}_model.o", "-lm", "-o",
                 "loop"]):
        proc = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0, proc.stderr
    out = subprocess.run([str(tmp_path / "loop")], capture_output=True, text=True, timeout=60, check=True).stdout
    state = compiled.new_state()
    for line, z in zip(out.splitlines(), Z, strict=True):
        status, u, x0 = line.split()
        ref = compiled(z, state)
        assert int(status) == ref.status == 0
        assert abs(float(u) - ref.u[0]) <= 1e-13 * max(1.0, abs(ref.u[0]))
        assert abs(float(x0) - ref.x[0]) <= 1e-12 * frame.period


# -- bad input ---------------------------------------------------------------------------------------------------
def test_bad_inputs_are_named(vdp, cartpole, tmp_path):
    frame, problem, ric, series, *_ = vdp
    cp_frame, cp_problem, cp_ric, cp_series, *_ = cartpole
    hopf = examples.hopf3_problem()
    with pytest.raises(ControllerExportError, match="MovingFrame"):
        export_controller(tmp_path, hopf.system, problem, ric)
    with pytest.raises(ControllerExportError, match="not posed on this frame"):
        export_controller(tmp_path, frame, cp_problem, cp_ric)
    with pytest.raises(ControllerExportError, match="another problem"):
        export_controller(tmp_path, frame, problem, ric, series=cp_series)
    for bad in ("1 bad", "_x", 3, ""):
        with pytest.raises(ControllerExportError, match="C identifier"):
            export_controller(tmp_path, frame, problem, ric, name=bad)
    for taken in ("lu", "finite", "sin", "int", "R", "orb", "ORB_X", "casadi_f0", "closed_loop"):
        # lu, sin, int, R: the C's own code, libm, keywords, tables; finite_state: a function of it; orb: its macros
        with pytest.raises(ControllerExportError, match="taken in the generated C"):
            export_controller(tmp_path, frame, problem, ric, name=taken, check=False)
    for bad in (-1.0, 0.0, float("nan"), True, "0.1"):
        with pytest.raises(ControllerExportError, match="positive number"):
            export_controller(tmp_path, frame, problem, ric, trust=bad)
    assert export_controller(tmp_path, frame, problem, ric, trust=np.float32(0.2), check=False).trust == \
        pytest.approx(0.2)
    pushed_sideways = ol.ControlSystem(lambda z: [z[1], (1 - z[0] ** 2) * z[1] - z[0]], lambda z: [[1.0], [0.0]], 2, 1)
    other = ol.OrbitalProblem(ol.transverse_system(pushed_sideways, frame), ol.QuadraticCost([[1.0]], [[1.0]]))
    with pytest.raises(ControllerExportError, match="not the system of this frame"):
        export_controller(tmp_path, frame, other, ric)
    with pytest.raises(ControllerExportError, match="ExportedController"):
        compile_controller("not an export")
    *_, compiled = vdp
    z0 = _vdp_starts(frame)[0]
    for u_max in ([1.0, 2.0], [np.nan], [-1.0], 0.0):
        with pytest.raises(InvalidSettingsError, match="u_max"):
            compiled.new_state(fallback=True, u_max=u_max)
    system = frame.orbit.system
    for kwargs, word in ((dict(horizon=-1.0), "horizon"), (dict(horizon=np.nan), "horizon"),
                         (dict(horizon=1.0, samples=0), "samples"), (dict(horizon=1.0, rtol=0.0), "rtol"),
                         (dict(horizon=1.0, max_calls=1.5), "max_calls")):
        with pytest.raises(InvalidSettingsError, match=word):
            compiled.simulate(system, z0, **kwargs)
    with pytest.raises(InvalidSettingsError, match="ControlSystem"):
        compiled.simulate(cp_frame.orbit.system, z0, 1.0)
    for h, steps, word in ((np.nan, 10, "h must"), (-0.1, 10, "h must"), (0.1, 0, "steps"), (0.1, 2.0, "steps")):
        with pytest.raises(InvalidSettingsError, match=word):
            compiled.closed_loop_rk4(z0, h, steps)
