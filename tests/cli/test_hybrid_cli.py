"""A hybrid system file (guard and reset) through `python -m orbitlib analyse` and `orbitlib.analyse_system`: the
smooth system's JSON keys with the impacts, and the typed errors of half a hybrid system or an option it does not
take yet."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import orbitlib as ol
from orbitlib.examples import walkers

ROOT = Path(__file__).resolve().parents[2]


def _run(path, *extra, tmp_path):
    out = tmp_path / "out.json"
    proc = subprocess.run([sys.executable, "-m", "orbitlib", "analyse", str(path), "--json", str(out), "--quiet",
                           *extra], capture_output=True, text=True, cwd=ROOT, timeout=300)
    return proc, out


def test_the_compass_gait_file_gives_the_smooth_keys_and_its_impact(tmp_path):
    """The shipped compass-gait file: period, multipliers with the trivial 1 (matching the independent reference to
    1e-5), the Hamiltonian multipliers in reciprocal pairs, P(t) over the flight with its jump, and the impact with
    its saltation matrix; the three routes to the multipliers agree to 1e-7."""
    proc, out = _run(ROOT / "examples" / "compass_gait.py", tmp_path=tmp_path)
    assert proc.returncode == 0, proc.stderr
    res = json.loads(out.read_text())
    assert res["status"] == "ok" and res["hybrid"] is True
    assert abs(res["period"] - 0.734346) < 1e-5
    mult = np.array([complex(*v) if isinstance(v, list) else v for v in res["floquet_multipliers"]])
    assert abs(mult[0] - 1) < 1e-9 and abs(np.abs(mult[1]) - abs(-0.199726 + 0.544476j)) < 1e-5
    checks = res["multiplier_checks"]
    assert checks["poincare_map_difference"] < 1e-7 and checks["transverse_product_difference"] < 1e-7
    (impact,) = res["impacts"]
    Xi = np.array(impact["saltation"])
    assert Xi.shape == (4, 4) and impact["guard_speed"] < 0 and abs(impact["time"] - res["period"]) < 1e-12
    ric = res["riccati"]
    assert ric["trace_min"] <= ric["trace_mean"] <= ric["trace_max"] and ric["jump_residual"] < 1e-10
    assert all(np.hypot(*v) < 1 if isinstance(v, list) else abs(v) < 1 for v in ric["closed_loop_multipliers"])
    assert res["monodromy"]["reciprocal_pair"]["value"] < 1e-8


def test_half_a_hybrid_system_and_unsupported_options_are_refused(tmp_path):
    """A file with a guard and no reset is a SystemFileError (it was analysed as a smooth system before, silently);
    --continuation on a hybrid file is refused with a typed error, not ignored."""
    src = (ROOT / "examples" / "rimless_wheel.py").read_text()
    path = tmp_path / "half.py"
    path.write_text(src.replace("def reset(z):", "def _reset(z):"))
    proc, _ = _run(path, tmp_path=tmp_path)
    assert proc.returncode == 2 and "SystemFileError" in proc.stderr and "'reset'" in proc.stderr
    proc, _ = _run(ROOT / "examples" / "rimless_wheel.py", "--continuation", "0.1", tmp_path=tmp_path)
    assert proc.returncode == 2 and "not available for hybrid systems yet" in proc.stderr


def test_analyse_system_takes_a_hybrid_system():
    """The one pipeline: analyse_system on a HybridSystem returns a HybridAnalysis whose JSON matches the closed
    forms of the rimless wheel."""
    ref = walkers.rimless_wheel_reference()
    res = ol.analyse_system(walkers.rimless_wheel(), [ref.post_impact_state[0], 1.2], 0.5, [[1.0]], [[1.0]],
                            progress=False)
    assert type(res).__name__ == "HybridAnalysis"
    d = res.as_dict()
    assert abs(d["period"] - ref.period) < 1e-9 and abs(d["floquet_multipliers"][1] - ref.multiplier) < 1e-9
    with pytest.raises(ol.InvalidSettingsError, match="continuation"):
        ol.analyse_system(walkers.rimless_wheel(), [ref.post_impact_state[0], 1.2], 0.5, [[1.0]], [[1.0]],
                          continuation=[0.1], progress=False)


def test_names_the_command_line_does_not_read_are_named_in_a_warning(tmp_path):
    """A misspelt hybrid name (``gaurd``) would make the file a smooth system in silence: the run warns and names it;
    private helpers (``_name``) and imported modules are not named."""
    src = (ROOT / "examples" / "rayleigh.py").read_text() + "\n_helper = 3.0\n\ndef gaurd(z):\n    return z[0]\n"
    path = tmp_path / "typo.py"
    path.write_text(src)
    proc, _ = _run(path, tmp_path=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "warning:" in proc.stderr and "gaurd" in proc.stderr and "_helper" not in proc.stderr
    for shipped in ("rimless_wheel.py", "compass_gait.py", "simplest_walker.py", "rayleigh.py"):
        spec = __import__("orbitlib.cli", fromlist=["load_system_file"]).load_system_file(ROOT / "examples" / shipped)
        assert spec["unused"] == [], (shipped, spec["unused"])


def test_compare_from_gives_the_linear_the_optimal_and_the_nonlinear_feedback_cost(tmp_path):
    """--compare-from on the rimless wheel, 1e-2 off its gait: J_linear of the nonlinear hybrid closed loop (every
    impact located until the wheel is back on its gait) near V_lin = 1/2 xa^T P xa, and J_optimal of the multi-phase
    collocation with free impact times, verified (error bound <= 1e-5) and below J_linear: the linear feedback is
    measurably suboptimal (linear_vs_optimal measured 2.66e-3). J_nonlinear_feedback of the series across impacts
    (degree 4) lies between them and within 1e-5 of J_optimal (measured 6.6e-7), recovering >= 90 % of the gap
    (measured 99.97 %), with its certificate, degree and impact count in the JSON."""
    ref = walkers.rimless_wheel_reference()
    z = ref.post_impact_state + np.array([0.0, 1e-2])
    proc, out = _run(ROOT / "examples" / "rimless_wheel.py", "--compare-from", f"{float(z[0])!r},{float(z[1])!r}",
                     tmp_path=tmp_path)
    assert proc.returncode == 0, proc.stderr
    c = json.loads(out.read_text())["costs"]
    assert c["J_linear"] is not None and c["impacts"] >= 1 and c["final_distance"] <= 1e-9
    assert abs(c["J_linear"] / c["V_lin"] - 1) < 0.2  # measured 7e-2: O(|xa|)
    assert c["J_optimal_verified"] and c["J_optimal_bound"] <= 1e-5
    assert c["J_optimal"] <= c["J_linear"] and 1e-3 < c["linear_vs_optimal"] < 1e-2
    assert c["optimal_control"]["steps"] >= 4
    how = c["nonlinear_feedback"]
    assert how["method"] == "series across impacts" and how["degree"] == 4 and max(how["jump_residuals"]) < 1e-9
    assert max(how["order_residuals"]) < 1e-7 and c["nonlinear_impacts"] == c["impacts"]
    assert c["J_optimal"] <= c["J_nonlinear_feedback"] * (1 + c["J_optimal_bound"]) < c["J_linear"]
    assert abs(c["feedback_vs_optimal"]) < 1e-5 and c["gain_captured"] >= 0.9



def test_a_rank_deficient_reset_is_analysed_through_the_riccati_sweep():
    """The simplest walker's massless legs make the transverse jump Pi singular: the JSON has no Hamiltonian
    multipliers (null, with the reason) but the hybrid Riccati solution of the backward sweep, certified, with
    closed-loop multipliers inside the unit circle."""
    th, dth = 0.2, -0.2
    c = np.cos(2 * th)
    res = ol.analyse_system(walkers.simplest_walker(), [th, 2 * th, dth, c * (1 - c) * dth], 3.8, np.eye(3), [[1.0]],
                            progress=False).as_dict()
    assert res["hamiltonian_multipliers"] is None and "singular" in res["hamiltonian_multipliers_note"]
    ric = res["riccati"]
    assert ric["jump_residual"] < 1e-10 and ric["residual"] < 1e-8
    assert max(abs(complex(*v)) if isinstance(v, list) else abs(v) for v in ric["closed_loop_multipliers"]) < 1
    assert "sweep" in res["hypotheses"]["messages"][0]


def test_the_simplest_walker_file_prints_its_summary_without_a_hamiltonian_monodromy(tmp_path):
    """The shipped simplest-walker file through the CLI, summary printed: exit 0, the summary says there is no
    M_Ham (the singular jump) and gives P(t); the JSON has the swept Riccati solution."""
    out = tmp_path / "sw.json"
    proc = subprocess.run([sys.executable, "-m", "orbitlib", "analyse", str(ROOT / "examples" / "simplest_walker.py"),
                           "--json", str(out)], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "M_Ham: none" in proc.stdout and "singular" in proc.stdout and "P(t): trace" in proc.stdout
    res = json.loads(out.read_text())
    assert res["status"] == "ok" and res["hamiltonian_multipliers"] is None and res["riccati"]["jump_residual"] < 1e-10


def test_export_feedback_writes_the_controller_across_impacts(tmp_path):
    """--export-feedback on the rimless wheel file writes the C controller across impacts (five files), checked
    against Python by the export itself (phase and coordinates to 1e-10, u to 1e-9), and reported in the JSON and in
    the summary line; compiled from the folder, it returns the Python series feedback at a state after an impact."""
    from orbitlib.synthesis.hybrid_controller import ExportedHybridController, compile_hybrid_controller

    folder = tmp_path / "ctl"
    proc, out = _run(ROOT / "examples" / "rimless_wheel.py", "--export-feedback", str(folder), tmp_path=tmp_path)
    assert proc.returncode == 0, proc.stderr
    ex = json.loads(out.read_text())["exported_feedback"]
    ctl = ex["controller"]
    assert ex["method"] == "series across impacts" and ex["degree"] == 4
    assert sorted(p.name for p in folder.iterdir()) == sorted(
        f"hybrid_controller{s}" for s in (".h", ".c", "_data.h", "_model.c", "_model.h"))
    check = ctl["check"]
    assert check["max_phase_error"] <= 1e-10 and check["max_input_error"] <= 1e-9 and check["impact_pairs"] == 4
    ref = walkers.rimless_wheel_reference()
    exported = ExportedHybridController(ctl["name"], folder, tuple(Path(p) for p in ctl["files"]), ctl["n"], ctl["m"],
                                        ctl["degree"], ctl["period"], tuple(ctl["interval"]), ctl["pieces"],
                                        ctl["table_error"], ctl["derivative_error"], ctl["trust"])
    compiled = compile_hybrid_controller(exported)
    z = ref.post_impact_state + np.array([0.0, 1e-2])
    got = compiled(z)
    assert got.status == 0 and abs(got.x[0]) < 0.05 * ctl["period"]
    system = walkers.rimless_wheel()
    orbit = ol.find_hybrid_orbit(system, [ref.post_impact_state[0], 1.2], 0.5)
    series = ol.solve_hybrid_series(ol.hybrid_riccati(ol.hybrid_transverse(orbit, ol.QuadraticCost([[1.0]], [[1.0]]))),
                                    4)
    assert abs(got.x[0] - series.phase(z)) <= 1e-10 * ctl["period"]
    assert np.allclose(got.u, series.feedback(z), rtol=1e-8, atol=1e-12)
    proc = subprocess.run([sys.executable, "-m", "orbitlib", "analyse", str(ROOT / "examples" / "rimless_wheel.py"),
                           "--export-feedback", str(folder)], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "decided across the impact" in proc.stdout and "hybrid_controller.c" in proc.stdout
