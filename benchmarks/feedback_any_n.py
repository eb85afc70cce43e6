"""Benchmark: the nonlinear feedback for any n: building it, evaluating it, and the lamination's growth.

Printed, each against a baseline run in the same process:

1. building the degree-4 power series (:func:`orbitlib.synthesis.series.solve_series`) for n = 2 (the paper's
   mass-spring), n = 3 (``examples.hopf3_problem``) and n = 4 (``examples.hopf4_problem`` and the cart-pole of
   ``examples.cartpole_problem``); goal: seconds; ratios against n = 2;
2. one evaluation of the n = 4 series feedback: generated C compiled with gcc (timed in C over many calls; goal
   under 20 us), the CasADi Function called from Python, the Python ``SeriesSolution.feedback`` (the baseline), and
   the collocation solve (the optimal control problem the feedback replaces);
3. the lamination L (stable-manifold sweep, Proposition 3) with one common sampling for n = 2, 3, 4: wall time and
   the peak memory of its arrays (tracemalloc), ratios against n = 2 (the measurement notebook 13 narrates; the
   cart-pole's sweep halts where Hale's coordinates end, as in ``examples.cartpole_lamination``).

Run with ``make benchmarks`` (or ``python benchmarks/feedback_any_n.py``).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import orbitlib as ol  # noqa: E402
from orbitlib import examples  # noqa: E402
from orbitlib.control.collocation import OCPSettings, optimal_cost  # noqa: E402
from orbitlib.paper import systems  # noqa: E402
from orbitlib.synthesis.lamination import LaminationSettings, compute_lamination  # noqa: E402
from orbitlib.synthesis.series import solve_series  # noqa: E402
from orbitlib.tools.codegen import export_feedback  # noqa: E402
from run import median_time  # noqa: E402  (benchmarks/run.py, beside this script)

PROBLEMS = {"n = 2 mass-spring": lambda: systems.mass_spring_problem("derived"),
            "n = 3 hopf3": examples.hopf3_problem,
            "n = 4 hopf4": examples.hopf4_problem,
            "n = 4 cart-pole": examples.cartpole_problem}
LAMINATION = LaminationSettings(phases=8, directions=8, s_samples=41, radius=0.3)

TIMING_C = r"""
#include <stdio.h>
#include <time.h>
#include "bench_feedback_loop.h"
int main(void) {
  double x[%(n)d] = {%(x)s}, u[%(m)d], acc = 0.0;
  struct timespec a, b;
  long calls = %(calls)d;
  clock_gettime(CLOCK_MONOTONIC, &a);
  for (long i = 0; i < calls; ++i) { x[1] += 1e-12; if (bench_feedback_eval(x, u)) return 2; acc += u[0]; }
  clock_gettime(CLOCK_MONOTONIC, &b);
  printf("%%.6e %%.17g\n", ((b.tv_sec - a.tv_sec) + 1e-9 * (b.tv_nsec - a.tv_nsec)) / calls, acc);
  return 0;
}
"""


def _riccati(problem):
    return ol.solve_periodic_riccati(ol.linearize(ol.hamiltonian_system(problem)).periodic_lq())


def bench_series() -> dict:
    """Degree-4 series build times (the problem and its PRE solution built beforehand)."""
    out = {}
    for key, make in PROBLEMS.items():
        problem = make()
        ric = _riccati(problem)
        t, sol = median_time(lambda: solve_series(problem, ric, degree=4), repeats=3)
        out[key] = (t, problem, ric, sol)
    return out


def compiled_eval_time(series, x: np.ndarray, calls: int = 200000) -> float | None:
    """Seconds per call of the generated C feedback, timed in C (None without gcc)."""
    gcc = shutil.which("gcc")
    if gcc is None:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        ex = export_feedback(series.casadi_feedback(), tmp, name="bench_feedback")
        Path(tmp, "main.c").write_text(TIMING_C % {"n": x.size, "m": 1, "calls": calls,
                                                   "x": ", ".join(f"{v:.17g}" for v in x)})
        subprocess.run([gcc, "-O2", "-o", "bench", "main.c", ex.source.name, "-lm"], cwd=tmp, check=True,
                       capture_output=True, timeout=300)
        out = subprocess.run([str(Path(tmp, "bench"))], capture_output=True, text=True, check=True, timeout=300)
        return float(out.stdout.split()[0])


def bench_evaluation(problem, ric, sol) -> dict:
    """One feedback evaluation at a state 0.2 off the orbit, four ways."""
    x = np.r_[0.7, 0.2 * np.ones(problem.n - 1) / np.sqrt(problem.n - 1)]
    fn = sol.casadi_feedback()
    python = median_time(lambda: [sol.feedback(x) for _ in range(200)], repeats=3)[0] / 200
    casadi_call = median_time(lambda: [fn(x) for _ in range(2000)], repeats=3)[0] / 2000
    plant = ol.Plant.from_transverse(problem)
    settings = OCPSettings(scheme="hermite-simpson", knots=300, horizon=10.0, screen_scheme=None,
                           guesses=("linear closed loop",))
    ocp = median_time(lambda: optimal_cost(plant, ric, x, settings), repeats=1)[0]
    return {"compiled C (timed in C)": compiled_eval_time(sol, x), "CasADi Function from Python": casadi_call,
            "Python SeriesSolution.feedback (baseline)": python, "collocation solve (what it replaces)": ocp}


def bench_lamination() -> dict:
    """The lamination with one common sampling for n = 2, 3, 4: time and peak traced memory."""
    out = {}
    for key in PROBLEMS:
        problem = PROBLEMS[key]()
        ham, ric = ol.hamiltonian_system(problem), _riccati(problem)
        tracemalloc.start()
        t0 = time.perf_counter()
        # the cart-pole's numerically computed frame has a domain: halt there (notebook 13, examples.cartpole_lamination)
        domain = problem.system.coordinate_domain_fn if key == "n = 4 cart-pole" else None
        lam = compute_lamination(ham, ric, LAMINATION, refine=0, domain=domain)
        elapsed = time.perf_counter() - t0
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        out[key] = (elapsed, peak, int(np.isfinite(lam.V).sum()))
    return out


def main() -> int:
    print("== degree-4 power series of the HJE (orbitlib.synthesis.series.solve_series) ==")
    series = bench_series()
    base = series["n = 2 mass-spring"][0]
    for key, (t, *_rest) in series.items():
        print(f"  {key:22s} {t:8.3f} s   ratio to n = 2: {t / base:6.2f}")
    print("\n== one evaluation of the n = 4 (cart-pole) series feedback ==")
    _, problem, ric, sol = series["n = 4 cart-pole"]
    ev = bench_evaluation(problem, ric, sol)
    base = ev["Python SeriesSolution.feedback (baseline)"]
    for key, t in ev.items():
        if t is None:
            print(f"  {key:42s}  (no gcc)")
        else:
            print(f"  {key:42s} {1e6 * t:12.2f} us   ratio to Python: {t / base:10.3g}")
    print("\n== the lamination L, one sampling (8 phases x 8 directions x 41 samples), n = 2, 3, 4 ==")
    lam = bench_lamination()
    t2, m2, _ = lam["n = 2 mass-spring"]
    for key, (t, peak, count) in lam.items():
        print(f"  {key:22s} {t:8.2f} s ({t / t2:6.2f} x)   peak memory {peak / 2**20:8.2f} MiB ({peak / m2:6.2f} x)"
              f"   samples {count}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
