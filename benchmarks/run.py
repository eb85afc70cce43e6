"""Benchmarks of orbitlib, as ratios against a baseline measured in the same process (``make benchmarks``).

1. Periodic Riccati equation: the Hamiltonian-monodromy construction (Proposition A.2, multiple shooting)
   against the classical backward integration of the Riccati ODE over many periods, both driven to the same
   residual certificate, for the paper's two examples and a 3-state system.
2. Monodromy of a 3-state system at rtol 1e-10: time per call.
3. The paper's tables: one optimal control problem at 1000 knots (median over the rows), both tables with all
   multi-starts (cache off, 2 joblib workers), and collocation against shooting on the Hamiltonian system.

Times are medians over repeats; the ratio is what to compare across machines.
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import orbitlib as ol  # noqa: E402
from orbitlib import examples  # noqa: E402
from orbitlib.riccati import solve_periodic_riccati, solve_periodic_riccati_backward  # noqa: E402


def median_time(fn, repeats: int = 5) -> tuple[float, object]:
    """Median wall time of ``fn()`` over ``repeats`` calls, and its last result."""
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def _hopf3_problem(Q_scale: float = 1.0):
    system = examples.hopf_unstable_direction_system()
    orbit = ol.find_periodic_orbit(system, [1.0, 0.0, 0.0], 6.0)
    tsys = ol.transverse_system(system, ol.hale_frame(orbit))
    return ol.OrbitalProblem(tsys, ol.QuadraticCost(Q_scale * np.eye(2), [[1.0]]), "Hopf + unstable direction (n = 3)")


def bench_riccati() -> list[dict]:
    cases = [("mass-spring (Sec. 6.1)", examples.mass_spring_problem()),
             ("satellite (Sec. 6.2)", examples.satellite_problem()),
             ("Hopf + unstable direction, n = 3", _hopf3_problem()),
             ("mass-spring, Q = 0.02 (slower decay)", examples.mass_spring_problem().with_cost(Q=[[0.02]])),
             ("mass-spring, Q = 1e-4 (multiplier near 1)", examples.mass_spring_problem().with_cost(Q=[[1e-4]]))]
    rows = []
    for name, problem in cases:
        lq = ol.linearize(ol.hamiltonian_system(problem)).periodic_lq()
        t_mono, sol = median_time(lambda: solve_periodic_riccati(lq))
        # the baseline on the same nodes, iterated until P(0) is periodic to 1e-12 (or stops improving)
        t_back, back = median_time(lambda: solve_periodic_riccati_backward(lq, samples=sol.segments, tol=1e-12), 3)
        rows.append({"case": name, "monodromy_s": t_mono, "backward_s": t_back, "ratio": t_back / t_mono,
                     "residual_monodromy": sol.residual, "residual_backward": back.residual,
                     "backward_periods": back.method, "max_dP": float(np.max(np.abs(back.P_nodes - sol.P_nodes)))})
    return rows


def bench_monodromy() -> dict:
    lin = ol.linearize(ol.hamiltonian_system(_hopf3_problem()))
    ol.monodromy(lin, rtol=1e-10)  # warm-up
    t, mono = median_time(lambda: ol.monodromy(lin, rtol=1e-10), 7)
    t_ref, ref = median_time(lambda: ol.monodromy(lin, rtol=1e-12), 3)
    err = float(np.max(np.abs(mono.M_Ham - ref.M_Ham)) / np.max(np.abs(ref.M_Ham)))
    return {"time_per_call_ms": 1e3 * t, "time_rtol_1e-12_ms": 1e3 * t_ref, "relative_error_vs_1e-12": err}


def bench_tables() -> dict:
    import os

    from orbitlib import cache
    from orbitlib.collocation import initial_guesses
    from orbitlib.stable_manifold import cost_to_go_by_shooting
    from orbitlib.tables import compute_table, initial_state, setup, table_inputs

    from orbitlib.collocation import multistart

    out = {}
    for table in ("t1", "t2"):
        S = setup(table)["stated" if table == "t1" else "reproducing"]
        single, per_row = [], []
        for inp in table_inputs(table):
            s0 = initial_state(table, inp, S["plant"])
            t0 = time.perf_counter()
            ms = multistart(S["ocp"], s0, S["riccati"], screen=S["screen"])
            per_row.append(time.perf_counter() - t0)
            single.append(ms.best.solve_time)  # the converged Hermite-Simpson solve at 1000 knots
        out[f"{table}_row_median_s"] = statistics.median(single)
        out[f"{table}_multistart_median_s"] = statistics.median(per_row)
    os.environ["ORBITLIB_CACHE"] = "off"
    cache.memory.cache_clear()
    t0 = time.perf_counter()
    for table in ("t1", "t2"):
        compute_table(table, progress=False)
    out["both_tables_s"] = time.perf_counter() - t0
    # collocation vs shooting on the same row (Table 1 row 1)
    S = setup("t1")["stated"]
    s0 = initial_state("t1", table_inputs("t1")[0], S["plant"])
    g = initial_guesses(S["ocp"], s0, S["riccati"])["linear closed loop"]
    t_col, sol = median_time(lambda: S["ocp"].solve(s0, g), 5)  # Table 1 converges from the linear guess
    ham = ol.hamiltonian_system(S["plant"].problem)
    t_sh, sh = median_time(lambda: cost_to_go_by_shooting(ham, S["riccati"], S["plant"].to_x(s0),
                                                          guess=(sol.t, sol.x, sol.u)), 3)
    out.update(collocation_s=t_col, shooting_s=t_sh, J_collocation=sol.cost, J_shooting=sh.cost)
    return out


def main() -> int:
    print("Periodic Riccati equation: Hamiltonian monodromy (Prop. A.2) vs backward integration over periods")
    print(f"{'case':38s} {'monodromy':>10s} {'backward':>10s} {'ratio':>7s} {'res(mono)':>10s} {'res(back)':>10s}  periods")
    for r in bench_riccati():
        print(f"{r['case']:38s} {r['monodromy_s']:9.4f}s {r['backward_s']:9.4f}s {r['ratio']:6.1f}x "
              f"{r['residual_monodromy']:10.1e} {r['residual_backward']:10.1e}  {r['backward_periods']}"
              f"  (max |dP| {r['max_dP']:.1e})")
    m = bench_monodromy()
    print("\nMonodromy of the 3-state system (DPhi_H and M_Ham, 32 segments):")
    print(f"  rtol 1e-10: {m['time_per_call_ms']:.1f} ms per call (rtol 1e-12: {m['time_rtol_1e-12_ms']:.1f} ms; "
          f"relative difference {m['relative_error_vs_1e-12']:.1e})")
    t = bench_tables()
    print("\nThe paper's tables (direct collocation, Hermite-Simpson, 1000 knots, 10 s):")
    print(f"  one OCP, median over rows: Table 1 {t['t1_row_median_s']:.3f} s, Table 2 {t['t2_row_median_s']:.3f} s "
          f"(a whole multi-start row: {t['t1_multistart_median_s']:.2f} s, {t['t2_multistart_median_s']:.2f} s)")
    print(f"  both tables, all multi-starts, cache off, 2 workers: {t['both_tables_s']:.1f} s")
    print(f"  Table 1 row 1: collocation {t['collocation_s']:.3f} s vs shooting on the Hamiltonian system "
          f"{t['shooting_s']:.3f} s (ratio {t['shooting_s'] / t['collocation_s']:.1f}x); "
          f"J {t['J_collocation']:.6f} vs {t['J_shooting']:.6f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
