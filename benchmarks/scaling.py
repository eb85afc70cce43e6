"""Benchmark: the cost model of the linear analysis as n grows, on a family with closed-form answers.

The family is the ring of Stuart-Landau oscillators with complex inputs on a few nodes
(:mod:`orbitlib.examples.oscillator_ring`): its uniform oscillation is a relative equilibrium, so its period, Floquet
multipliers and ``trace P`` (constant along the orbit) come from constant matrices in the rotating frame, with no
integration along the orbit. For each ``n`` the whole linear analysis (:func:`orbitlib.analyse_system`: orbit, Hale's
frame, Hamiltonian linearization, monodromy, hypotheses, periodic Riccati solution) runs in a fresh process with the
cache off, and the benchmark prints

* each stage's wall time and the process's peak resident memory;
* the fitted exponent ``p`` of ``time ~ n^p`` per stage between successive sizes, next to the stage's expected
  asymptotic cost (dense ``n x n`` linear algebra per evaluation of the model on the orbit, ``O(n^3)``; the
  variational equations of ``2n`` states integrate ``(2n)^2`` columns, ``O(n^3)`` per step in all);
* the accuracy against the references: the period, the multipliers (absolute, and their moduli relative: the radial
  ones are as small as ``e^(-2 mu T)``), ``trace P`` and the certificates (reciprocal pairs, symplecticity, the
  Riccati residual).

Then (``--feedback 16``, the default) the series feedback of degree ``--degree`` (3) at that ``n``: its time and
certificate, and its closed-loop cost from a state ``--offset`` (0.15) off the orbit against the linear feedback's and
the collocation optimum's (a sparse NLP of Hermite-Simpson collocation).

Usage: ``python benchmarks/scaling.py [--sizes 4,8,16,32,64] [--budget SECONDS] [--feedback N]``; a size is skipped (and said so)
once the previous one took more than the budget (default 600 s). ``make benchmarks`` runs it with sizes up to 32.
The ratio the goals are stated in is the time at ``n`` against the time at ``n = 4`` in the same run.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

#: The actuated nodes of the ring of N = n / 2 oscillators (m = 2 per node), as in the measurements that motivated it.
NODES = {2: [0], 4: [0, 2], 8: [0, 4], 16: [0, 5, 10], 32: [0, 8, 16, 24]}
#: The expected asymptotic cost of each stage in n (the exponent p of n^p), and why.
EXPECTED = {"periodic orbit": (3, "shooting: Newton on n states with n x n sensitivities"),
            "moving frame": (3, "transport of n x (n - 1) columns; Lemma 1's check, O(n^3) per model evaluation"),
            "Hamiltonian system": (3, "the blocks on the orbit: two n x n solves per evaluation"),
            "monodromy": (3, "(2n)^2 variational states, O(n^3) per step"),
            "hypotheses": (3, "(n - 1)^2 variational states; no Gramian for a stable orbit"),
            "periodic Riccati": (3, "(2n - 2)^2 variational states, O(n^3) per step")}

CHILD = r"""
import json, os, resource, sys, time
os.environ["ORBITLIB_CACHE"] = "off"
import numpy as np
sys.path.insert(0, {root!r})
import orbitlib as ol
from orbitlib.examples.oscillator_ring import ring_reference, stuart_landau_ring
N, nodes = {N}, {nodes}
system, ref = stuart_landau_ring(N, nodes), ring_reference(N, nodes)
start = time.perf_counter()
res = ol.analyse_system(system, ref.z0 + 1e-3, 1.01 * ref.period, np.eye(2 * N - 1), np.eye(system.m), progress=False)
total = time.perf_counter() - start
d = res.as_dict()
mult = np.array([complex(*v) if isinstance(v, list) else v for v in d["floquet_multipliers"]])
out = {{"n": 2 * N, "m": system.m, "total": total, "stages": d["timings"]["stages_s"],
       "period_error": abs(d["period"] - ref.period) / ref.period,
       "multiplier_error": float(np.abs(np.sort_complex(mult) - np.sort_complex(ref.floquet_multipliers)).max()),
       "modulus_error": float(np.max(np.abs(np.sort(np.abs(mult)) / np.sort(np.abs(ref.floquet_multipliers)) - 1))),
       "trace_error": max(abs(d["riccati"]["trace_min"] - ref.trace_P), abs(d["riccati"]["trace_max"] - ref.trace_P))
                      / ref.trace_P,
       "reciprocal_pair": d["monodromy"]["reciprocal_pair"]["value"], "symplecticity": d["symplecticity_error"],
       "riccati_residual": d["riccati"]["residual"],
       "peak_rss_GiB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20}}  # Linux: kB
print("RESULT " + json.dumps(out))
"""


FEEDBACK_CHILD = r"""
import json, os, sys, time
os.environ["ORBITLIB_CACHE"] = "off"
import numpy as np
sys.path.insert(0, {root!r})
import orbitlib as ol
from orbitlib.examples.oscillator_ring import ring_reference, stuart_landau_ring
N, nodes = {N}, {nodes}
system, ref = stuart_landau_ring(N, nodes), ring_reference(N, nodes)
z = ref.z0 + {offset} * np.random.default_rng(0).standard_normal(2 * N)
start = time.perf_counter()
res = ol.analyse_system(system, ref.z0 + 1e-3, 1.01 * ref.period, np.eye(2 * N - 1), np.eye(system.m), degree={degree},
                        compare_from=z, progress=False)
total = time.perf_counter() - start
d = res.as_dict()
c, cert = d["costs"], res.series.certificate
print("RESULT " + json.dumps({{"n": 2 * N, "m": system.m, "degree": {degree}, "total": total,
                               "stages": d["timings"]["stages_s"], "series_s": cert.seconds,
                               "series_phases": cert.phases, "order_residual": cert.max_order_residual,
                               "J_linear": c["J_linear"], "J_optimal": c["J_optimal"],
                               "J_feedback": c["J_nonlinear_feedback"], "verified": c["J_optimal_verified"],
                               "knots": c["optimal_control"]["knots"],
                               "notes": {{k: v for k, v in c.items() if k.endswith(("_note", "_error"))}}}}))
"""


def run_feedback(n: int, degree: int, offset: float, timeout: float) -> dict:
    """The whole analysis of the ring with ``n`` states with the series feedback of ``degree`` and the cost comparison
    from a state ``offset`` away from the orbit (random direction), in a fresh process."""
    N = n // 2
    code = FEEDBACK_CHILD.format(root=str(ROOT), N=N, nodes=NODES[N], degree=degree, offset=offset)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout)
    for line in proc.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    raise RuntimeError(f"n = {n}: the feedback analysis failed:\n{proc.stderr[-2000:]}")


def report_feedback(n: int, degree: int, offset: float, timeout: float) -> None:
    """Print the series feedback's cost at ``n`` (time, certificate, costs against the collocation optimum)."""
    r = run_feedback(n, degree, offset, timeout)
    if any(r[key] is None for key in ("J_linear", "J_optimal", "J_feedback")) \
            or "J_nonlinear_feedback_note" in r["notes"]:  # a missing or a truncated cost: no ratio
        print(f"\nseries feedback of degree {degree} at n = {n}: a cost is missing ({r['notes']}); whole analysis "
              f"{r['total']:.1f} s, the series {r['series_s']:.1f} s")
        return
    gap = r["J_linear"] - r["J_optimal"]
    print(f"\nseries feedback of degree {degree} at n = {n} (m = {r['m']}), from a state {offset:g} off the orbit: whole "
          f"analysis {r['total']:.1f} s (goal for the series: under 60 s), of it the series {r['series_s']:.1f} s "
          f"({r['series_phases']} phases, order residual {r['order_residual']:.1e}) and the costs stage "
          f"{r['stages']['costs']:.1f} s (series, collocation at {r['knots']} knots, closed loops)")
    print(f"  J_linear {r['J_linear']:.10g}, J_optimal {r['J_optimal']:.10g} (verified: {r['verified']}), "
          f"J_series {r['J_feedback']:.10g}: linear {r['J_linear'] / r['J_optimal'] - 1:.2e} above the optimum, "
          f"the series {r['J_feedback'] / r['J_optimal'] - 1:.2e} (it closes "
          f"{(r['J_linear'] - r['J_feedback']) / gap:.0%} of the gap)" if gap > 0 else
          f"  J_linear {r['J_linear']:.10g}, J_optimal {r['J_optimal']:.10g}, J_series {r['J_feedback']:.10g}")
    for k, v in r["notes"].items():
        print(f"  {k}: {v}")


def run(n: int, timeout: float) -> dict:
    """The linear analysis of the ring with ``n`` states in a fresh process (its peak memory is its own)."""
    N = n // 2
    code = CHILD.format(root=str(ROOT), N=N, nodes=NODES[N])
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout)
    for line in proc.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    raise RuntimeError(f"n = {n}: the analysis failed:\n{proc.stderr[-2000:]}")


def main() -> None:
    """Run the sizes, print the table, the exponents and the accuracy."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="4,8,16,32,64")
    ap.add_argument("--budget", type=float, default=600.0)
    ap.add_argument("--feedback", type=int, default=16, help="n of the series feedback's measurement (0: none)")
    ap.add_argument("--degree", type=int, default=3)
    ap.add_argument("--offset", type=float, default=0.15)
    args = ap.parse_args()
    sizes = [int(v) for v in args.sizes.split(",")]
    rows = []
    for n in sizes:
        if rows and rows[-1]["total"] > args.budget:
            print(f"n = {n}: skipped (n = {rows[-1]['n']} took {rows[-1]['total']:.0f} s > budget {args.budget:g} s)")
            continue
        t = time.perf_counter()
        rows.append(run(n, timeout=max(4 * args.budget, 600.0)))
        r = rows[-1]
        print(f"n = {n:3d}, m = {r['m']}: {r['total']:7.1f} s, peak memory {r['peak_rss_GiB']:.2f} GiB "
              f"(wall {time.perf_counter() - t:.1f} s with start-up); errors: period {r['period_error']:.1e}, "
              f"multipliers {r['multiplier_error']:.1e} (moduli relative {r['modulus_error']:.1e}), trace P "
              f"{r['trace_error']:.1e}; certificates: reciprocal "
              f"pairs {r['reciprocal_pair']:.1e}, symplecticity {r['symplecticity']:.1e}, Riccati residual "
              f"{r['riccati_residual']:.1e}", flush=True)
    print("\nstage times (s) and fitted exponents p of time ~ n^p between successive sizes (expected in brackets)")
    header = "stage".ljust(20) + "".join(f"{'n = ' + str(r['n']):>12}" for r in rows)
    print(header + "   exponents")
    for stage, (p, why) in EXPECTED.items():
        times = [r["stages"][stage] for r in rows]
        slopes = [np.log(times[i + 1] / times[i]) / np.log(rows[i + 1]["n"] / rows[i]["n"])
                  for i in range(len(rows) - 1)]
        print(stage.ljust(20) + "".join(f"{v:12.2f}" for v in times) + "   "
              + ", ".join(f"{s:.1f}" for s in slopes) + f"   [{p}: {why}]")
    totals = [r["total"] for r in rows]
    print("total".ljust(20) + "".join(f"{v:12.2f}" for v in totals) + f"   ratios to n = {rows[0]['n']}: "
          + ", ".join(f"{v / totals[0]:.1f}" for v in totals))
    goals = {32: 30.0, 64: 120.0}
    for r in rows:
        if r["n"] in goals:
            print(f"goal n = {r['n']} under {goals[r['n']]:g} s: {'met' if r['total'] < goals[r['n']] else 'NOT met'} "
                  f"({r['total']:.1f} s); memory under 4 GiB: {'met' if r['peak_rss_GiB'] < 4 else 'NOT met'}; "
                  f"accuracy 1e-8: {'met' if max(r['multiplier_error'], r['trace_error']) < 1e-8 else 'NOT met'}")
    if args.feedback:
        report_feedback(args.feedback, args.degree, args.offset, timeout=max(4 * args.budget, 600.0))


if __name__ == "__main__":
    main()
