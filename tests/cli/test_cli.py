"""`python -m orbitlib analyse SYSTEM.py --json OUT.json`: results and one-line errors with exit status 2."""

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]

RAYLEIGH = (ROOT / "examples" / "rayleigh.py").read_text()  # the shipped example file


def _run(tmp_path, source, *extra):
    path = tmp_path / "system.py"
    path.write_text(textwrap.dedent(source))
    out = tmp_path / "out.json"
    proc = subprocess.run([sys.executable, "-m", "orbitlib", "analyse", str(path), "--json", str(out), "--quiet",
                           *extra], capture_output=True, text=True, cwd=ROOT, timeout=300)
    return proc, out


def test_rayleigh_analysis_writes_the_documented_json(tmp_path, rayleigh):
    proc, out = _run(tmp_path, RAYLEIGH)
    assert proc.returncode == 0, proc.stderr
    res = json.loads(out.read_text())
    for key in ("period", "floquet_multipliers", "hamiltonian_multipliers", "riccati", "hypotheses",
                "symplecticity_error"):
        assert key in res
    assert abs(res["period"] - rayleigh["orbit"].period) < 1e-9
    assert len(res["floquet_multipliers"]) == 2 and abs(res["floquet_multipliers"][0] - 1) < 1e-8
    ham = np.array(res["hamiltonian_multipliers"], dtype=float)
    assert ham.size == 2 and abs(np.prod(ham) - 1) < 1e-8  # a reciprocal pair
    assert res["status"] == "ok" and res["monodromy"]["reciprocal_pair"]["value"] < 1e-8
    ric = res["riccati"]
    assert ric["trace_min"] <= ric["trace_mean"] <= ric["trace_max"]
    assert ric["residual"] < 1e-8 and all(abs(v) < 1 for v in ric["closed_loop_multipliers"])
    assert ric["warp_centres"] == []  # a smooth orbit: equally spaced nodes
    assert res["hypotheses"]["stabilizable"] and res["hypotheses"]["detectable"]
    assert "period T" in proc.stdout


def test_console_script_is_installed():
    exe = Path(sys.executable).with_name("orbitlib")
    assert exe.exists()
    proc = subprocess.run([str(exe), "--help"], capture_output=True, text=True)
    assert proc.returncode == 0 and "analyse" in proc.stdout


@pytest.mark.parametrize("source, message", [
    (RAYLEIGH.replace("Q = [[1.0]]", ""), "does not define 'Q'"),
    (RAYLEIGH.replace("Q = [[1.0]]", "Q = [[1.0, 0.0]]"), "Q must be 1x1"),
    (RAYLEIGH.replace("R = [[1.0]]", "R = [[-1.0]]"), "positive definite"),
    (RAYLEIGH.replace("return [[0], [1]]", "return [[0, 1], [1, 0]]"), "2x1"),
    ("import math\n" + RAYLEIGH.replace("(1 - z[1] ** 2)", "math.sin(z[1])"), "casadi functions"),
    (RAYLEIGH.replace("z_guess = [0.0, 1.2]", "z_guess = [0.0, 0.0]"), "equilibrium"),
    (RAYLEIGH.replace("-z[0] + (1 - z[1] ** 2) * z[1]", "-z[0] - 0.5 * z[1]"), "Orbit"),
    # the time-reversed Rayleigh cycle is unstable; with no input it cannot be stabilized
    (RAYLEIGH.replace("return [z[1], -z[0] + (1 - z[1] ** 2) * z[1]]", "return [-z[1], z[0] - (1 - z[1] ** 2) * z[1]]")
     .replace("return [[0], [1]]", "return [[0], [0]]"), "NOT stabilizable"),
    ("this is not python", "could not be executed"),
])
def test_bad_files_give_one_line_and_status_2(tmp_path, source, message):
    assert source != RAYLEIGH  # the edit applied to the shipped example
    proc, _ = _run(tmp_path, source)
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    lines = [ln for ln in proc.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:"), proc.stderr
    assert message in lines[0]
    assert "Traceback" not in proc.stderr


def test_continuation_and_cost_comparison_flags(tmp_path):
    """--continuation adds tau(e); --compare-from adds the three costs (examples/hopf.py: a circular limit cycle)."""
    out = tmp_path / "hopf.json"
    proc = subprocess.run([sys.executable, "-m", "orbitlib", "analyse", str(ROOT / "examples" / "hopf.py"), "--json",
                           str(out), "--quiet", "--continuation=0.05", "--compare-from", "1.2,0.1"],
                          capture_output=True, text=True, cwd=ROOT, timeout=900)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.strip() == "", proc.stderr  # no C-level chatter reaches the terminal
    res = json.loads(out.read_text())
    (c,) = res["continuation"]["circles"]
    assert c["e"] == 0.05 and abs(c["tau"] - res["period"]) < 0.5 and c["tau"] > res["period"]
    costs = res["costs"]
    assert costs["J_optimal"] <= costs["J_linear"] * (1 + 1e-9)
    assert abs(costs["J_nonlinear_feedback"] / costs["J_optimal"] - 1) < 1e-2
