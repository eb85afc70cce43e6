"""Command line: ``python -m orbitlib analyse SYSTEM.py --json OUT.json`` (also the console script ``orbitlib``).

``SYSTEM.py`` is a plain Python file defining ``n``, ``m``, ``f(z)`` (a list of ``n`` expressions), ``g(z)``
(an ``n x m`` nested list), written with arithmetic and ``casadi`` functions; ``Q`` (``(n-1) x (n-1)``,
constant, acting on ``xa`` in Hale's orthonormal moving frame), ``R`` (``m x m``), ``z_guess`` (a state near
the orbit) and ``period_guess``. Conventions: physical time, cost ``int 1/2 xa^T Q xa + u^T R u dt``.

Options: ``--continuation e1,e2,...`` adds ``continuation``, the return times ``tau(e)`` of the invariant circles
``Gamma(e)`` on ``H = e`` (Proposition 3.3); ``--compare-from z1,...,zn`` adds ``costs`` from that state:
``J_linear`` (PRE feedback in closed loop), ``J_optimal`` (collocation, multi-start) and ``J_nonlinear_feedback``
(the feedback from the lamination L, closed loop; ``null`` with a reason outside its certified region).

The pipeline: periodic orbit (shooting) -> Hale frame (eq. def_trafo_Hale) -> transverse system
(eq. controlSys_transformed) -> ``H``, ``X_H`` (eq. hamiltoniansys) -> ``calH(t)`` (eq. lin_hamiltoniansys)
-> monodromy (Proposition 3.2) -> hypotheses of Theorem 5.5 -> periodic Riccati solution (Proposition A.2).
Errors in the file or a failing hypothesis print one line ``error: ...`` and exit with status 2.
"""

from __future__ import annotations

import argparse
import json
import runpy
import sys
import time
from pathlib import Path

import numpy as np

from .errors import OrbitlibError, SystemFileError

__all__ = ["main", "analyse", "load_system_file"]

REQUIRED = {
    "n": "the state dimension",
    "m": "the input dimension",
    "f": "f(z), the drift as a list of n expressions",
    "g": "g(z), the input matrix as an n x m nested list",
    "Q": "the (n-1) x (n-1) weight on the transverse coordinates xa",
    "R": "the m x m input weight",
    "z_guess": "a state near the periodic orbit",
    "period_guess": "a guess of the orbit's period",
}


def _complex_list(values) -> list:
    out = []
    for v in np.asarray(values).reshape(-1):
        v = complex(v)
        out.append(v.real if abs(v.imag) <= 1e-12 * max(1.0, abs(v)) else [v.real, v.imag])
    return out


def load_system_file(path: str | Path) -> dict:
    """Execute ``SYSTEM.py`` and return its definitions, validated for presence and basic types."""
    path = Path(path)
    if not path.is_file():
        raise SystemFileError(f"{path}: no such file")
    try:
        ns = runpy.run_path(str(path))
    except Exception as exc:
        raise SystemFileError(f"{path} could not be executed: {type(exc).__name__}: {exc}") from exc
    missing = [k for k in REQUIRED if k not in ns]
    if missing:
        raise SystemFileError(f"{path} does not define {', '.join(repr(k) for k in missing)} "
                              f"({'; '.join(REQUIRED[k] for k in missing)})")
    for k in ("n", "m"):
        if not isinstance(ns[k], (int, np.integer)) or ns[k] < 1:
            raise SystemFileError(f"{path}: {k} must be a positive integer, got {ns[k]!r}")
    for k in ("f", "g"):
        if not callable(ns[k]):
            raise SystemFileError(f"{path}: {k} must be a function of z")
    n, m = int(ns["n"]), int(ns["m"])
    try:
        Q = np.atleast_2d(np.asarray(ns["Q"], dtype=float))
        R = np.atleast_2d(np.asarray(ns["R"], dtype=float))
        z_guess = np.asarray(ns["z_guess"], dtype=float).reshape(-1)
        period = float(ns["period_guess"])
    except (TypeError, ValueError) as exc:
        raise SystemFileError(f"{path}: Q, R, z_guess and period_guess must be numeric ({exc})") from exc
    if Q.shape != (n - 1, n - 1):
        raise SystemFileError(f"{path}: Q must be {n - 1}x{n - 1} (it weights the n-1 transverse coordinates), "
                              f"got shape {Q.shape}")
    if R.shape != (m, m):
        raise SystemFileError(f"{path}: R must be {m}x{m}, got shape {R.shape}")
    if z_guess.size != n:
        raise SystemFileError(f"{path}: z_guess must have n = {n} entries, got {z_guess.size}")
    return {"n": n, "m": m, "f": ns["f"], "g": ns["g"], "Q": Q, "R": R, "z_guess": z_guess, "period_guess": period,
            "name": ns.get("name", path.stem)}


def _continuation(ham, energies: list[float]) -> list[dict]:
    """``tau(e)`` at the requested energies (Proposition 3.3), continuing from ``e = 0``."""
    from .synthesis.continuation import ContinuationError, continue_family, invariant_circle

    pos = [e for e in energies if e > 0]
    neg = [e for e in energies if e < 0]
    fam = continue_family(ham, max(pos) if pos else 0.0, e_min=min(neg) if neg else 0.0,
                          step=max(abs(e) for e in energies) / 4 if any(energies) else None, rtol=1e-10, tol=1e-9)
    out = []
    for e in energies:
        near = fam.circle(e)
        try:
            c = near if abs(near.e - e) < 1e-12 else invariant_circle(ham, e, guess=near, rtol=1e-10, tol=1e-9)
            if abs(near.e - e) > 0.25 * max(abs(e), 1e-12) and abs(e) > max(abs(fam.e.min()), abs(fam.e.max())):
                raise ContinuationError(f"beyond the computed family ({fam.stop_reason})")
            out.append({"e": e, "tau": c.tau, "residual": c.residual})
        except Exception as exc:  # noqa: BLE001 - reported per energy, the run goes on
            out.append({"e": e, "tau": None, "error": " ".join(str(exc).split())})
    return out


def _compare(frame, problem, sol, z_init) -> dict:
    """Costs from a state ``z``: linear PRE feedback, collocation optimum, nonlinear feedback from the lamination."""
    from .control.costs import compare_costs
    from .control.plant import Plant
    from .core.hamiltonian import hamiltonian_system
    from .errors import IntegrationError, LaminationError, OutsideTubeError
    from .synthesis.feedback import lamination_feedback
    from .synthesis.lamination import LaminationSettings, compute_lamination

    x_init = frame.to_x(np.asarray(z_init, dtype=float))
    feedback, fb_error = None, None
    if problem.n in (2, 3):
        try:
            half = frame.tube_radius / np.sqrt(problem.n - 1)  # the box |xa_i| < half lies inside the tube
            settings = LaminationSettings(phases=64, directions=32, s_samples=121, radius=3 * frame.tube_radius,
                                          xa_lower=(-half,) * (problem.n - 1), xa_upper=(half,) * (problem.n - 1))
            lam = compute_lamination(hamiltonian_system(problem), sol, settings)
            feedback = lamination_feedback(lam, sol)
        except (OutsideTubeError, IntegrationError, LaminationError) as exc:
            feedback, fb_error = None, " ".join(str(exc).split())
    else:
        fb_error = "the lamination feedback is implemented for n = 2 and n = 3"
    cmp = compare_costs(Plant.from_transverse(problem), sol, x_init, feedback=feedback, feedback_horizon=20.0)
    out = {"z0": list(map(float, z_init)), **{k: v for k, v in cmp.as_dict().items() if k != "z0"}}
    if fb_error is not None:
        out["J_nonlinear_feedback_error"] = fb_error
    return out


def analyse(spec: dict, *, progress: bool = True, continuation=None, compare_from=None, progress_file=None) -> dict:
    """Run the pipeline on a loaded system specification; returns the JSON-ready result.

    Raises an :class:`~orbitlib.errors.OrbitlibError` subclass when a step fails (the partial result is
    attached as ``exc.partial``).
    """
    from tqdm import tqdm

    from . import (ControlSystem, OrbitalProblem, QuadraticCost, check_hypotheses, find_periodic_orbit, hale_frame,
                   hamiltonian_system, linearize, monodromy, solve_periodic_riccati, transverse_system)

    result: dict = {"system": spec["name"], "n": spec["n"], "m": spec["m"],
                    "conventions": "physical time; cost int 1/2 xa^T Q xa + u^T R u dt; xa in Hale's frame"}
    steps = ["periodic orbit", "moving frame", "Hamiltonian system", "monodromy", "hypotheses", "periodic Riccati"]
    bar = tqdm(total=len(steps), desc="analyse", unit="step", disable=not progress, file=progress_file or sys.stderr,
               leave=False)
    timings = {}
    t_start = time.perf_counter()

    def step(i):
        bar.set_description(steps[i])
        timings[steps[i]] = time.perf_counter()

    def done(i):
        timings[steps[i]] = time.perf_counter() - timings[steps[i]]
        bar.update(1)

    try:
        step(0)
        system = ControlSystem(spec["f"], spec["g"], spec["n"], spec["m"], spec["name"])
        orbit = find_periodic_orbit(system, spec["z_guess"], spec["period_guess"])
        result["period"] = orbit.period
        result["floquet_multipliers"] = _complex_list(orbit.floquet_multipliers)
        result["orbit_closure_error"] = orbit.closure_error
        done(0)
        step(1)
        frame = hale_frame(orbit)
        tsys = transverse_system(system, frame)
        lemma = tsys.lemma_2_1_report()
        result["frame"] = {"tube_radius": frame.tube_radius, "orthonormality_error": frame.orthonormality_error,
                           "holonomy_angle": frame.holonomy_angle,
                           "lemma_2_1": {"f0_on_orbit": lemma.f0_on_orbit, "fa_on_orbit": lemma.fa_on_orbit,
                                         "dfa_on_orbit": lemma.dfa_on_orbit}}
        done(1)
        step(2)
        problem = OrbitalProblem(tsys, QuadraticCost(spec["Q"], spec["R"]), spec["name"])
        lin = linearize(hamiltonian_system(problem))
        done(2)
        step(3)
        mono = monodromy(lin)
        result["hamiltonian_multipliers"] = _complex_list(mono.multipliers.direct)
        result["symplecticity_error"] = mono.symplecticity_error_Ham
        result["monodromy"] = {"block_triangular_error": mono.block_triangular_error,
                               "trivial_multiplier_error": mono.trivial_multiplier_error,
                               "reciprocal_pair_error": mono.multipliers.reciprocal_pair_error,
                               "symplecticity_error_full": mono.symplecticity_error}
        done(3)
        step(4)
        lq = lin.periodic_lq()
        report = check_hypotheses(lq)
        result["hypotheses"] = report.as_dict()
        done(4)
        report.raise_for_failure()
        step(5)
        sol = solve_periodic_riccati(lq)
        tmin, tmax, tmean = sol.trace_stats()
        result["riccati"] = {"trace_min": tmin, "trace_max": tmax, "trace_mean": tmean, "residual": sol.residual,
                             "periodicity_error": sol.periodicity_error, "segments": sol.segments,
                             "closed_loop_multipliers": _complex_list(sol.closed_loop_multipliers),
                             "P0": sol(0.0).tolist()}
        done(5)
        if continuation:
            bar.set_description("continuation")
            result["continuation"] = _continuation(lin.hamiltonian, list(continuation))
        if compare_from is not None:
            bar.set_description("costs")
            result["costs"] = _compare(frame, problem, sol, compare_from)
    except OrbitlibError as exc:
        exc.partial = result
        raise
    finally:
        bar.close()
    result["timings_s"] = {k: round(v, 4) for k, v in timings.items()}
    result["total_time_s"] = round(time.perf_counter() - t_start, 4)
    return result


def _summary(res: dict) -> str:
    fmt = lambda vals: ", ".join(f"{v:.6g}" if not isinstance(v, list) else f"{v[0]:.6g}{v[1]:+.6g}j" for v in vals)  # noqa: E731
    lines = [f"system {res['system']} (n = {res['n']}, m = {res['m']})",
             f"  period T = {res['period']:.10g}   Floquet multipliers: {fmt(res['floquet_multipliers'])}",
             f"  M_Ham multipliers: {fmt(res['hamiltonian_multipliers'])}   symplecticity error "
             f"{res['symplecticity_error']:.2e}"]
    lines += ["  " + m for m in res["hypotheses"]["messages"]]
    r = res.get("riccati")
    if r:
        lines.append(f"  P(t): trace in [{r['trace_min']:.6g}, {r['trace_max']:.6g}], mean {r['trace_mean']:.6g}; "
                     f"residual {r['residual']:.2e}; closed-loop multipliers {fmt(r['closed_loop_multipliers'])}")
    for c in res.get("continuation", []):
        lines.append(f"  Gamma(e = {c['e']:g}): tau = {c['tau']:.10g}" if c["tau"] is not None
                     else f"  Gamma(e = {c['e']:g}): not computed ({c['error']})")
    if "costs" in res:
        c = res["costs"]
        show = lambda v: "n/a" if v is None else f"{v:.6g}"  # noqa: E731
        lines.append(f"  costs from z = {c['z0']}: linear {show(c.get('J_linear'))}, optimal {show(c.get('J_optimal'))}, "
                     f"nonlinear feedback {show(c.get('J_nonlinear_feedback'))}")
    return "\n".join(lines)


def _floats(text: str, what: str) -> list[float]:
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError as exc:
        raise SystemFileError(f"{what} takes comma-separated numbers, got {text!r}") from exc


class _quiet_stderr:
    """Silence diagnostics written while analysing (CasADi's dumps of a failed integration during a Newton line
    search, SUNDIALS messages), at the Python and the C level, so that the CLI prints only its own lines.

    ``terminal`` stays connected to the real stderr for the progress bar.
    """

    def __enter__(self):
        import io
        import os

        sys.stderr.flush()
        self.py_stderr = sys.stderr
        self.saved = os.dup(2)
        self.devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(self.devnull, 2)
        self.terminal = os.fdopen(os.dup(self.saved), "w", buffering=1)
        sys.stderr = io.StringIO()
        return self

    def __exit__(self, *exc):
        import os

        sys.stderr = self.py_stderr
        self.terminal.close()
        os.dup2(self.saved, 2)
        os.close(self.saved)
        os.close(self.devnull)
        return False


def main(argv=None) -> int:
    """Entry point of ``python -m orbitlib`` and the ``orbitlib`` console script."""
    parser = argparse.ArgumentParser(prog="orbitlib", description="Optimal orbital stabilization, computed.")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("analyse", aliases=["analyze"], help="analyse a user's system file (see orbitlib.cli)")
    p.add_argument("system", help="SYSTEM.py defining n, m, f, g, Q, R, z_guess, period_guess")
    p.add_argument("--json", dest="json_out", help="write the results as JSON to this file")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--continuation", metavar="E1,E2,...",
                   help="return times tau(e) of the invariant circles Gamma(e) at these values of H (Prop. 3.3)")
    p.add_argument("--compare-from", metavar="Z1,Z2,...",
                   help="costs from this initial state z: linear PRE feedback, collocation optimum, nonlinear feedback")
    args = parser.parse_args(argv)
    try:
        spec = load_system_file(args.system)
        energies = _floats(args.continuation, "--continuation") if args.continuation else None
        z_cmp = _floats(args.compare_from, "--compare-from") if args.compare_from else None
        if z_cmp is not None and len(z_cmp) != spec["n"]:
            raise SystemFileError(f"--compare-from needs n = {spec['n']} numbers, got {len(z_cmp)}")
        with _quiet_stderr() as quiet:
            res = analyse(spec, progress=not args.quiet, continuation=energies, compare_from=z_cmp,
                          progress_file=quiet.terminal)
    except OrbitlibError as exc:
        partial = getattr(exc, "partial", None)
        if args.json_out and partial:
            partial["error"] = f"{type(exc).__name__}: {exc}"
            Path(args.json_out).write_text(json.dumps(partial, indent=2))
        msg = " ".join(str(exc).split())
        print(f"error: {type(exc).__name__}: {msg}", file=sys.stderr)
        return 2
    except Exception as exc:  # an unexpected failure: still one line, never a traceback
        msg = " ".join(str(exc).split())
        print(f"error: unexpected {type(exc).__name__} while analysing {args.system}: {msg} "
              "(please report this with the system file)", file=sys.stderr)
        return 2
    print(_summary(res))
    if args.json_out:
        Path(args.json_out).write_text(json.dumps(res, indent=2))
        print(f"  results written to {args.json_out}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
