"""Benchmark: the nonlinear feedback across impacts (orbitlib.synthesis.hybrid_series) on the compass gait (n = 4,
Q = 10 I, R = 0.1) and the rimless wheel (n = 2), against baselines measured in the same process.

1. Building the series of degree 4 (the Taylor data along the flight, the closed loop's transitions, the jump
   matrices by automatic differentiation, the order-by-order solve and its certificate) against the hybrid Riccati
   solution it starts from (goal: the compass gait's series under 30 s).
2. One evaluation of the series feedback u(z, s) from Python against one evaluation of the linear feedback of the
   hybrid Riccati solution at the same state (goal: under 0.5 ms).
3. The exported C controller across impacts (orbitlib.synthesis.hybrid_controller: the phase decided from the state,
   the piecewise Chebyshev tables, the series feedback with its HJE residual): one call timed in C (a loop of calls
   compiled with it, gcc -O2, over states around the flight and after the impact) and through ctypes, against the
   Python evaluation of item 2 (goal: under 20 us per call).

Times are medians over repeats; the ratios are what to compare across machines.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import orbitlib as ol  # noqa: E402
from orbitlib.control.hybrid_loop import hybrid_linear_feedback  # noqa: E402
from orbitlib.examples import walkers  # noqa: E402
from orbitlib.synthesis.hybrid_controller import compile_hybrid_controller, export_hybrid_controller  # noqa: E402
from run import median_time  # noqa: E402  (benchmarks/run.py, the one timing helper)


def case(label: str, orbit, Q, R, build_goal: float | None) -> None:
    """Print the build and evaluation times of one walker's series feedback with their ratios."""
    tr = ol.hybrid_transverse(orbit, ol.QuadraticCost(Q, R))
    t_ric, ric = median_time(lambda: ol.hybrid_riccati(tr), 3)
    t_ser, sol = median_time(lambda: ol.solve_hybrid_series(ric, 4), 3)
    fb = hybrid_linear_feedback(ric)
    z = orbit.z0 + 0.01 * np.ones(orbit.system.n) / np.sqrt(orbit.system.n)
    s = fb.phase(z)
    sol.input(z, s)  # compile once
    t_lin, _ = median_time(lambda: fb(z), 200)
    t_eval, _ = median_time(lambda: sol.input(z, s), 200)
    print(f"{label}: series of degree 4 built in {t_ser:.2f} s ({t_ser / t_ric:.1f} x the hybrid Riccati solution, "
          f"{t_ric:.2f} s; {sol.certificate.nodes} Chebyshev nodes)")
    print(f"  one feedback evaluation u(z, s): {1e6 * t_eval:.0f} us ({t_eval / t_lin:.2f} x the linear feedback's "
          f"u(z), {1e6 * t_lin:.0f} us, whose phase search is included)")
    if build_goal is not None:
        print(f"  goals: build under {build_goal:g} s: {'met' if t_ser < build_goal else 'NOT met'}; evaluation under "
              f"0.5 ms: {'met' if t_eval < 5e-4 else 'NOT met'}")
    if shutil.which("gcc") is None:
        print("  C controller: not measured (no gcc)")
        return
    with tempfile.TemporaryDirectory(prefix="bench-hybrid-controller-") as tmp:
        t_exp, exported = median_time(lambda: export_hybrid_controller(tmp, sol, name="bench_ctl"), 1)
        compiled = compile_hybrid_controller(exported)
        states = _states(orbit.system, sol)
        t_c = _c_loop_time(exported, states)
        state = compiled.new_state()
        t_ctypes, _ = median_time(lambda: compiled(z, state), 2000)
    print(f"  C controller across impacts: exported and checked in {t_exp:.2f} s ({exported.pieces} pieces of "
          f"{exported.as_dict()['coefficients_per_piece']} coefficients); one call {1e6 * t_c:.1f} us in C "
          f"({t_eval / t_c:.0f} x faster than u(z, s) from Python), {1e6 * t_ctypes:.1f} us through ctypes; "
          f"goal under 20 us: {'met' if t_c < 2e-5 else 'NOT met'}")


def _states(system, sol) -> np.ndarray:
    """32 states at 1 % of the orbit's size over the continued flight, and the resets of 8 states on the guard."""
    rng = np.random.default_rng(5)
    a, b = sol.interval
    size = float(np.abs(sol.scan[1]).max())
    rows = []
    for s in np.linspace(a, b, 34)[1:-1]:
        d = rng.normal(size=sol.n - 1)
        rows.append(sol.gamma(s) + sol.frames(s) @ (0.01 * size * d / np.linalg.norm(d)))
    for _ in range(8):
        d = rng.normal(size=sol.n - 1)
        xa = 0.01 * size * d / np.linalg.norm(d)
        s_minus = sol.nonlinear_jump(xa)[0]
        rows.append(system.reset_state(sol.gamma(s_minus) + sol.frames(s_minus) @ xa))
    return np.array(rows)


_HARNESS = r"""
#include <stdio.h>
#include <time.h>
#include "bench_ctl.h"
static const double states[] = {%s};
int main(void) {
  enum { COUNT = %d, N = BENCH_CTL_N, M = BENCH_CTL_M };
  bench_ctl_state st; bench_ctl_init(&st);
  double u[M], acc = 0.0, best = 1e300;
  for (int rep = 0; rep < 7; ++rep) {
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (int k = 0; k < 2000; ++k) for (int i = 0; i < COUNT; ++i) { bench_ctl(&st, states + i * N, u); acc += u[0]; }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    double per = ((t1.tv_sec - t0.tv_sec) + 1e-9 * (t1.tv_nsec - t0.tv_nsec)) / (2000.0 * COUNT);
    if (per < best) best = per;
  }
  printf("%%.9g %%g\n", best, acc);
  return 0;
}
"""


def _c_loop_time(exported, states: np.ndarray) -> float:
    """Seconds per call of the exported C, the best of 7 loops over ``states`` (a harness compiled with it, -O2)."""
    d = exported.directory
    (d / "bench_main.c").write_text(_HARNESS % (", ".join(repr(float(v)) for v in states.ravel()), len(states)))
    exe = d / "bench"
    subprocess.run(["gcc", "-O2", "-o", str(exe), "bench_main.c", *(p.name for p in exported.sources), "-lm"],
                   cwd=d, check=True, capture_output=True, timeout=300)
    out = subprocess.run([str(exe)], capture_output=True, text=True, check=True, timeout=600).stdout.split()
    return float(out[0])


def main() -> None:
    """Both walkers."""
    gait = ol.find_hybrid_orbit(walkers.compass_gait(), [-0.22, 0.32, 1.1, 0.38], 0.73)
    case("compass gait (n = 4)", gait, 10 * np.eye(3), [[0.1]], 30.0)
    ref = walkers.rimless_wheel_reference()
    wheel = ol.find_hybrid_orbit(walkers.rimless_wheel(), [ref.post_impact_state[0], 1.2], 0.5)
    case("rimless wheel (n = 2)", wheel, [[1.0]], [[1.0]], None)


if __name__ == "__main__":
    main()
