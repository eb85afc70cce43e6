"""Benchmark: the whole command-line analysis of hybrid orbits (the compass gait, n = 4, and the rimless wheel, n = 2,
one impact per step) against a smooth orbit (the Rayleigh oscillator, n = 2, numerically computed frame), in the same
process.

``analyse examples/compass_gait.py``: the orbit with the impact time as an unknown, the multipliers three ways (the
finite-difference Poincare map at three steps is the largest part), Hale's frame along the flight, the transverse
jump and the hybrid Riccati solution with its backward sweep. Printed: each run's wall time, the per-stage times
and the ratio of the compass gait's to the smooth baseline's (goal: the compass gait's whole run under 10 s on a
2-core machine, imports included in neither).
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from orbitlib.cli import main  # noqa: E402

RUNS = {"compass gait (hybrid, n = 4)": "examples/compass_gait.py",
        "rimless wheel (hybrid, n = 2)": "examples/rimless_wheel.py",
        "Rayleigh oscillator (smooth, n = 2)": "examples/rayleigh.py"}


def run(system: str) -> tuple[float, dict]:
    """Wall time of one CLI run and its JSON."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out.json"
        t0 = time.perf_counter()
        code = main(["analyse", str(ROOT / system), "--quiet", "--json", str(out)])
        elapsed = time.perf_counter() - t0
        if code != 0:
            raise SystemExit(f"{system}: exit status {code}")
        return elapsed, json.loads(out.read_text())


def main_bench() -> None:
    """Run each system once (after a warm-up of the imports) and print the times and ratios."""
    run(RUNS["Rayleigh oscillator (smooth, n = 2)"])  # warm-up: imports and CasADi's first compilations
    results = {name: run(path) for name, path in RUNS.items()}
    base = results["Rayleigh oscillator (smooth, n = 2)"][0]
    print("Hybrid orbits: analyse SYSTEM (no options)")
    for name, (t, res) in results.items():
        stages = ", ".join(f"{k} {v:.2f} s" for k, v in res["timings"]["stages_s"].items())
        print(f"  {name:38s} {t:6.2f} s  ({t / base:4.1f} x the smooth baseline)   {stages}")
    t_cg = results["compass gait (hybrid, n = 4)"][0]
    print(f"  goal: compass gait under 10 s: {'met' if t_cg < 10 else 'NOT met'} ({t_cg:.2f} s)")


if __name__ == "__main__":
    main_bench()
