"""Benchmark: a user's own system with a numerically computed frame against one whose frame is as cheap as a closed form.

The whole command-line run ``analyse SYSTEM --continuation=-0.001,0.001,0.01 --compare-from z`` (orbit, frame,
linear theory, three invariant circles, the collocation optimum, the linear and the nonlinear feedback's closed
loops) for the Van der Pol oscillator (its orbit has ~60 harmonics, its frame ~200) and for the Hopf oscillator of
``examples/hopf.py`` (a circle: one harmonic), the state 0.1 inside each orbit at phase 0. Printed: the times and their
ratio (goals: Van der Pol under 30 s on a 2-core machine, ratio at most 2), and the per-stage times.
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

RUNS = {"Van der Pol (numerical frame)": ("examples/vanderpol.py", "1.90861986087485,0"),
        "Hopf circle (one-harmonic frame)": ("examples/hopf.py", "0.9,0")}


def run(system: str, state: str) -> tuple[float, dict]:
    """Wall time of one CLI run and its JSON."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out.json"
        t0 = time.perf_counter()
        code = main(["analyse", str(ROOT / system), "--quiet", "--json", str(out), "--continuation=-0.001,0.001,0.01",
                     "--compare-from", state])
        elapsed = time.perf_counter() - t0
        if code != 0:
            raise SystemExit(f"{system}: exit status {code}")
        return elapsed, json.loads(out.read_text())


def bench() -> dict:
    """Both runs (each once, after a warm-up of the imports)."""
    return {name: run(*args) for name, args in RUNS.items()}


def report(results: dict) -> None:
    """Print times, the ratio and the stages."""
    (name_v, (t_v, res_v)), (name_h, (t_h, res_h)) = results.items()
    print("Your own system: analyse --continuation (3 values) --compare-from (one state)")
    for name, (t, res) in results.items():
        c = res["costs"]
        ratio = c["feedback_vs_optimal"]
        print(f"  {name:34s} {t:6.1f} s   J_opt {c['J_optimal']:.6g}, J_nonlinear/J_opt - 1 = "
              + (f"{ratio:.1e}" if ratio is not None else f"n/a ({c.get('J_nonlinear_feedback_note', 'no cost')})"))
        print("      stages: " + ", ".join(f"{k} {v:.1f} s" for k, v in res["timings"]["stages_s"].items()))
    print(f"  ratio {name_v} / {name_h}: {t_v / t_h:.2f}  (goals: < 30 s and <= 2)")


if __name__ == "__main__":
    report(bench())
