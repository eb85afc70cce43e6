"""The nonlinear feedback as deployable code: a CasADi Function and generated C that gcc compiles and that agrees with
the Python feedback to 1e-12."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import orbitlib as ol
from orbitlib import examples
from orbitlib.synthesis.series import solve_series
from orbitlib.tools.codegen import compile_exported, export_feedback

ROOT = Path(__file__).resolve().parents[2]
GCC = shutil.which("gcc")


@pytest.fixture(scope="module")
def series4():
    problem = examples.hopf4_problem()
    ric = ol.solve_periodic_riccati(ol.linearize(ol.hamiltonian_system(problem)).periodic_lq())
    return problem, solve_series(problem, ric, degree=4)


@pytest.mark.skipif(GCC is None, reason="gcc is on every machine of this project; skipped elsewhere")
def test_generated_c_compiles_and_agrees_with_the_python_feedback(tmp_path, series4):
    problem, ser = series4
    ex = export_feedback(ser.casadi_feedback(), tmp_path, name="orbit_feedback")
    compiled = compile_exported(ex, flags=("-O2",), timeout=120)  # through <name>_eval of the loop header
    rng = np.random.default_rng(0)
    X = np.column_stack([rng.uniform(0, problem.period, 20), 0.3 * rng.normal(size=(20, problem.n - 1))])
    U_c = compiled(X)
    U_py = np.vstack([ser.feedback(x) for x in X])
    assert U_c.shape == (20, problem.m)
    assert np.max(np.abs(U_c - U_py)) <= 1e-12 * max(1.0, np.max(np.abs(U_py)))


def test_the_serialized_function_loads_and_agrees(tmp_path, series4):
    problem, ser = series4
    ex = export_feedback(ser.casadi_feedback(), tmp_path, name="orbit_feedback")
    fn = ca.Function.load(str(ex.serialized))
    x = np.r_[1.0, 0.1, -0.2, 0.05]
    assert np.allclose(np.array(fn(x)).ravel(), ser.feedback(x), rtol=0, atol=1e-14)


def test_export_refuses_a_function_with_two_outputs(tmp_path):
    x = ca.SX.sym("x", 2)
    with pytest.raises(ol.InvalidSettingsError):
        export_feedback(ca.Function("f", [x], [x, x]), tmp_path)


def test_cli_exports_the_feedback_for_a_four_state_system(tmp_path):
    system = tmp_path / "hopf4.py"
    system.write_text(
        "import casadi\nname = 'hopf4'\nn, m = 4, 1\n"
        "def f(z):\n    r2 = z[0]**2 + z[1]**2\n"
        "    return [z[0] - z[1] - z[0]*r2, z[0] + z[1] - z[1]*r2, 0.3*z[2] + 0.5*z[0]*z[2], -0.5*z[3] + z[2]**2 + 0.3*z[0]*z[3]]\n"
        "def g(z):\n    return [[0], [0], [1], [0.5]]\n"
        "Q = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\nR = [[1.0]]\nz_guess = [1.0, 0.0, 0.0, 0.0]\nperiod_guess = 6.3\n")
    out = tmp_path / "out.json"
    proc = subprocess.run([sys.executable, "-m", "orbitlib", "analyse", str(system), "--quiet", "--json", str(out),
                           "--compare-from", "1.1,0.1,0.1,-0.1", "--export-feedback", str(tmp_path / "fb")],
                          capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert proc.returncode == 0, proc.stderr
    res = json.loads(out.read_text())
    c = res["costs"]
    assert c["nonlinear_feedback"] == {"method": "series", "degree": 4, **{k: c["nonlinear_feedback"][k]
                                                                           for k in ("hje_residual_at_state", "relative_hje_residual_at_state")}}
    assert c["J_nonlinear_feedback"] <= c["J_linear"] and abs(c["feedback_vs_optimal"]) < 1e-3
    assert all(Path(f).exists() for f in res["exported_feedback"]["files"])
    ctl = res["exported_feedback"]["controller"]  # the controller of the measured state z, checked when exported
    assert ctl["input"] == "z, the plant's state" and ctl["method"] == "series" and ctl["degree"] == 4
    assert all(Path(f).exists() for f in ctl["files"]) and "gcc -O2 -c orbit_controller.c" in ctl["build"]
    if shutil.which("gcc"):
        assert ctl["check"]["max_coordinates_error"] < 1e-12 and ctl["check"]["max_input_error"] < 1e-12

