"""Benchmark: the deployable controller u = feedback(z) in C (orbitlib.synthesis.controller), per call.

For Van der Pol (n = 2, numerically computed frame) and the cart-pole (n = 4), with the series feedback of degree 4
and with the linear PRE feedback, the exported C is compiled at -O2 with a timing main. It is called at the states
of a closed-loop trajectory (Python's series closed loop from a disturbed state, 2001 samples over 10 time units):

* cold: every call starts from ``<name>_init`` (the scan of the orbit, then Newton);
* warm: the calls follow the trajectory with one state, as a control loop does (Newton from the previous phase).

The baseline, timed in the same C program, is the feedback of transverse coordinates that
``--export-feedback`` wrote before (``export_feedback``: CasADi-generated C of u(x), which needs x from Python). The
Python pipeline that the controller replaces (``MovingFrame.to_x`` and then ``SeriesSolution.feedback``) is timed
as well. Goals: a cold call < 20 us and a warm call < 5 us for n <= 4.

Run with ``make benchmarks`` (or ``python benchmarks/controller.py``).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import orbitlib as ol  # noqa: E402
from orbitlib import examples  # noqa: E402
from orbitlib.synthesis.controller import export_controller  # noqa: E402
from orbitlib.synthesis.series import solve_series  # noqa: E402
from orbitlib.tools.codegen import export_feedback  # noqa: E402
from run import median_time  # noqa: E402  (benchmarks/run.py, beside this script)

TIMING_C = r"""
#include <stdio.h>
#include <time.h>
#include "ctl.h"
#include "base_loop.h"
static const double Z[%(count)d][%(n)d] = {%(Z)s};
static const double X[%(count)d][%(n)d] = {%(X)s};
static double now(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec + 1e-9 * t.tv_nsec; }
int main(void) {
  ctl_state s;
  double u[%(m)d], acc = 0.0, best[3] = {1e9, 1e9, 1e9};
  int bad = 0;
  for (int round = 0; round < %(rounds)d; ++round) {
    double a = now();
    for (int k = 0; k < %(count)d; ++k) { ctl_init(&s); bad |= ctl(&s, Z[k], u); acc += u[0]; }
    double b = now();
    ctl_init(&s);
    for (int k = 0; k < %(count)d; ++k) { bad |= ctl(&s, Z[k], u); acc += u[0]; }
    double c = now();
    for (int k = 0; k < %(count)d; ++k) { bad |= base_eval(X[k], u); acc += u[0]; }
    double d = now();
    double t[3] = {b - a, c - b, d - c};
    for (int i = 0; i < 3; ++i) if (t[i] < best[i]) best[i] = t[i];
  }
  printf("%%.6e %%.6e %%.6e %%d %%.17g\n", best[0] / %(count)d, best[1] / %(count)d, best[2] / %(count)d, bad, acc);
  return 0;
}
"""


def van_der_pol():
    """Van der Pol (mu = 1), its frame, Problem 1 with Q = R = 1, the PRE and the degree-4 series."""
    system = examples.van_der_pol_system()
    frame = ol.hale_frame(ol.find_periodic_orbit(system, [2.0, 0.0], 6.6))
    return frame, ol.OrbitalProblem(ol.transverse_system(system, frame), ol.QuadraticCost([[1.0]], [[1.0]])), \
        np.array([2.4, 0.3])


def cartpole():
    """The cart-pole swinging at 1 rad, Q = I, R = 1, released at rest at 1.25 rad."""
    frame = ol.hale_frame(examples.cartpole_orbit(amplitude=1.0))
    problem = ol.OrbitalProblem(ol.transverse_system(frame.orbit.system, frame), ol.QuadraticCost(np.eye(3), [[1.0]]))
    return frame, problem, np.array([-0.1 * np.sin(1.25) / 1.1, 1.25, 0.0, 0.0])


def _c_rows(A: np.ndarray) -> str:
    return ", ".join("{" + ", ".join(repr(float(v)) for v in row) + "}" for row in A)


def time_case(frame, problem, z_start, gcc: str, degree: int | None = 4, rounds: int = 20) -> dict:
    """Per-call times of the controller (cold, warm), the x-input baseline (C) and the Python pipeline."""
    ric = ol.solve_periodic_riccati(ol.linearize(ol.hamiltonian_system(problem)).periodic_lq())
    series = solve_series(problem, ric, degree=4)
    x_start = frame.to_x(z_start)
    loop = ol.simulate_feedback(ol.Plant.from_transverse(problem), lambda s: series.casadi_feedback()(s), x_start, 10.0)
    X = loop.x
    Z = np.array([frame.to_z(x) for x in X])
    with tempfile.TemporaryDirectory() as tmp:
        export_controller(tmp, frame, problem, ric, series=series if degree else None, name="ctl")
        base = series.casadi_feedback() if degree else None
        if base is None:  # the linear feedback as a CasADi function of x, the baseline of the linear controller
            import casadi as ca
            x = ca.SX.sym("x", problem.n)
            base = ca.Function("lin", [x], [-ca.mtimes(ric.lq.input_gain(x[0]) @ ric.interpolant.casadi(x[0]), x[1:])])
        export_feedback(base, tmp, name="base")
        Path(tmp, "main.c").write_text(TIMING_C % {"count": len(Z), "n": problem.n, "m": problem.m, "rounds": rounds,
                                                   "Z": _c_rows(Z), "X": _c_rows(X)})
        subprocess.run([gcc, "-O2", "-o", "bench", "main.c", "ctl.c", "ctl_model.c", "base.c", "-lm"], cwd=tmp,
                       check=True, capture_output=True, timeout=600)
        out = subprocess.run([str(Path(tmp, "bench"))], capture_output=True, text=True, check=True, timeout=600)
    cold, warm, baseline, bad = out.stdout.split()[:4]
    sample = Z[::50]
    if degree:
        python = median_time(lambda: [series.feedback(frame.to_x(z)) for z in sample], repeats=3)[0] / len(sample)
    else:
        python = median_time(lambda: [ric.gain((x := frame.to_x(z))[0]) @ x[1:] for z in sample], repeats=3)[0] \
            / len(sample)
    return {"cold": float(cold), "warm": float(warm), "baseline": float(baseline), "python": python,
            "status": int(bad)}


def main() -> int:
    gcc = shutil.which("gcc")
    if gcc is None:
        print("no gcc on the PATH: nothing to time")
        return 0
    print("== the deployable controller u = feedback(z), one call (timed in C, -O2) ==")
    print(f"  {'case':34s} {'cold':>9s} {'warm':>9s} {'u(x) C':>9s} {'Python':>9s}  warm/u(x)  Python/warm")
    for label, make in (("Van der Pol (n = 2)", van_der_pol), ("cart-pole (n = 4)", cartpole)):
        frame, problem, z_start = make()
        for degree in (4, None):
            r = time_case(frame, problem, z_start, gcc, degree)
            what = f"{label}, {'series d = 4' if degree else 'linear'}"
            print(f"  {what:34s} {r['cold'] * 1e6:7.2f}us {r['warm'] * 1e6:7.2f}us {r['baseline'] * 1e6:7.2f}us "
                  f"{r['python'] * 1e6:7.0f}us  {r['warm'] / r['baseline']:9.2f}  {r['python'] / r['warm']:11.0f}"
                  + ("" if r["status"] == 0 else f"   (a call returned status {r['status']})"))
    print("  goals: cold < 20 us, warm < 5 us for n <= 4")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
