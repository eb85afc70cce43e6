"""A system the paper does not treat, end to end from the command line: the Van der Pol oscillator.

From 0.1 and 0.3 inside and 0.5 outside the orbit at phase 0, the nonlinear feedback's closed-loop cost lies within
1e-3 of the collocation optimum (and not above the linear PRE feedback's); with ``--feedback lamination`` the JSON
says where L's computed region ends and why.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
VDP = ROOT / "examples" / "vanderpol.py"
PHASE0 = 2.00861986087485  # gamma(0), from the analysis itself (checked below)


def _analyse(tmp_path, *args):
    out = tmp_path / "vdp.json"
    proc = subprocess.run([sys.executable, "-m", "orbitlib", "analyse", str(VDP), "--quiet", "--json", str(out),
                           *args], capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return json.loads(out.read_text())


@pytest.mark.parametrize("xa", [0.5, -0.1, -0.3], ids=["0.5 outside", "0.1 inside", "0.3 inside"])
def test_van_der_pol_costs_from_inside_and_outside(tmp_path, xa):
    res = _analyse(tmp_path, "--compare-from", f"{PHASE0 + xa!r},0")
    c = res["costs"]
    assert abs(c["x0"][1] - xa) < 1e-9 and min(c["x0"][0], res["period"] - c["x0"][0]) < 1e-9  # phase 0
    assert c["J_optimal_verified"]
    assert abs(c["J_nonlinear_feedback"] / c["J_optimal"] - 1) < 1e-3
    assert c["J_nonlinear_feedback"] <= c["J_linear"] * (1 + 1e-9)
    assert c["nonlinear_feedback"]["method"] == "series"


def test_the_lamination_region_and_its_end_are_reported(tmp_path):
    res = _analyse(tmp_path, "--compare-from", f"{PHASE0 - 0.1!r},0", "--feedback", "lamination")
    lam = res["costs"]["lamination"]
    assert len(lam["region"]) == 2 and lam["boundary_reason"]
    outward, inward = lam["region"]
    assert outward["xa_reach_median"] > 0.2 and inward["xa_reach_median"] > 0.1
    assert sum(outward["reasons"].values()) == sum(inward["reasons"].values())
    assert res["costs"]["nonlinear_feedback"]["method"] in ("lamination", "series")
    assert abs(res["costs"]["J_nonlinear_feedback"] / res["costs"]["J_optimal"] - 1) < 1e-3
