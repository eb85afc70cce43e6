"""Benchmark: the nonlinear feedback across impacts (orbitlib.synthesis.hybrid_series) on the compass gait (n = 4,
Q = 10 I, R = 0.1) and the rimless wheel (n = 2), against baselines measured in the same process.

1. Building the series of degree 4 (the Taylor data along the flight, the closed loop's transitions, the jump
   matrices by automatic differentiation, the order-by-order solve and its certificate) against the hybrid Riccati
   solution it starts from (goal: the compass gait's series under 30 s).
2. One evaluation of the series feedback u(z, s) from Python against one evaluation of the linear feedback of the
   hybrid Riccati solution at the same state (goal: under 0.5 ms).

Times are medians over repeats; the ratios are what to compare across machines.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import orbitlib as ol  # noqa: E402
from orbitlib.control.hybrid_loop import hybrid_linear_feedback  # noqa: E402
from orbitlib.examples import walkers  # noqa: E402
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


def main() -> None:
    """Both walkers."""
    gait = ol.find_hybrid_orbit(walkers.compass_gait(), [-0.22, 0.32, 1.1, 0.38], 0.73)
    case("compass gait (n = 4)", gait, 10 * np.eye(3), [[0.1]], 30.0)
    ref = walkers.rimless_wheel_reference()
    wheel = ol.find_hybrid_orbit(walkers.rimless_wheel(), [ref.post_impact_state[0], 1.2], 0.5)
    case("rimless wheel (n = 2)", wheel, [[1.0]], [[1.0]], None)


if __name__ == "__main__":
    main()
