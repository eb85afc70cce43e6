"""Command line: ``python -m orbitlib analyse SYSTEM.py --json OUT.json`` (also the console script ``orbitlib``).

``SYSTEM.py`` is a plain Python file defining ``n``, ``m``, ``f(z)`` (a list of ``n`` expressions), ``g(z)``
(an ``n x m`` nested list), written with arithmetic and ``casadi`` functions; ``Q`` (``(n-1) x (n-1)``,
constant, acting on ``xa`` in Hale's orthonormal moving frame), ``R`` (``m x m``), ``z_guess`` (a state near
the orbit) and ``period_guess``. Conventions: physical time, cost ``int 1/2 xa^T Q xa + u^T R u dt``.

A file that also defines ``guard(z)`` (positive during the flow, 0 at the impact) and ``reset(z)`` (the state just
after the impact from the one just before) is a hybrid system with impacts (:class:`orbitlib.core.hybrid.HybridSystem`;
``z_guess`` then a state just after an impact, ``period_guess`` the flight time): the JSON has the same keys
(``period``, ``floquet_multipliers`` with the trivial 1, ``hamiltonian_multipliers``, ``riccati``) plus ``impacts``
(time, states before and after, guard speed, saltation matrix), ``multiplier_checks`` and ``transverse_jump``;
``--compare-from`` gives ``J_linear`` of the linear hybrid closed loop, ``J_optimal`` (multi-phase collocation with
free impact times, certified) and ``J_nonlinear_feedback`` (the series feedback across impacts of degree
``--degree``, :mod:`orbitlib.synthesis.hybrid_series`), every impact of the closed loops located and counted;
``--export-feedback DIR`` writes the C controller across impacts (``hybrid_controller.h`` documents it,
:mod:`orbitlib.synthesis.hybrid_controller`).

Options: ``--continuation e1,e2,...`` adds ``continuation``, the return times ``tau(e)`` of the invariant circles
``Gamma(e)`` on ``H = e`` (Proposition 2; negative values may be given as ``--continuation=-0.1,0.1`` or
``--continuation -0.1,0.1``); ``--compare-from z1,...,zn`` adds ``costs`` from that state: ``J_linear`` (PRE
feedback in closed loop), ``J_optimal`` (collocation, multi-start) and ``J_nonlinear_feedback`` (the feedback from
the lamination L, closed loop; ``null`` with a reason outside its certified region). A state outside the moving
coordinates' domain keeps the analysis and reports the refused part. ``--no-timings`` leaves the wall-clock times out
of the JSON, so that reruns are byte-identical. ``multiplier_checks`` of a smooth system compares two routes to the
nontrivial multipliers (the orbit's variational equation and the transverse linearization ``A(t)``), absolute and
relative, with a ``note`` where they do not agree to ``1e-8`` relative (a spread of the multipliers over many decades). ``--time-budget S`` bounds the continuation (default 120 s).

The pipeline: periodic orbit (shooting) -> Hale frame (eq. (3) [def_trafo_Hale]) -> transverse system
(eq. (4) [controlSys_transformed]) -> ``H``, ``X_H`` (eq. (7) [hamiltoniansys]) -> ``calH(t)``
(eq. (8) [lin_hamiltoniansys])
-> monodromy (Proposition 1) -> hypotheses of Theorem 3 -> periodic Riccati solution (Proposition I.1).
Errors in the file or a failing hypothesis print one line ``error: ...`` and exit with status 2; Ctrl-C prints one
line and exits with status 130 at any stage. ``--json`` is checked before anything is computed, written atomically
(strict JSON: no NaN or Infinity), carries ``"status"`` (``ok``, ``partial`` or ``error``), and no earlier file
survives a failed or interrupted run.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import runpy
import signal
import sys
import types
from pathlib import Path

import numpy as np

from .core.integrate import DEFAULT_RTOL
from .errors import IntegrationError, MultiplierAccuracyError, OrbitlibError, RiccatiAccuracyError, SystemFileError
from .analysis import EXPORT_FILES
from .tools.outputs import OutputFile, check_export_directory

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

#: Optional, together: a hybrid system with impacts (z_guess is then a state just after an impact).
HYBRID = {
    "guard": "guard(z), positive during the flow and 0 at the impact",
    "reset": "reset(z), the state just after the impact from the one just before",
}


def load_system_file(path: str | Path) -> dict:
    """Execute ``SYSTEM.py`` and return its definitions, validated for presence, types and shapes.

    Parameters
    ----------
    path : str or pathlib.Path
        The system file.

    Returns
    -------
    dict
        ``n, m, f, g, Q, R, z_guess, period_guess, name``.

    Raises
    ------
    SystemFileError
        The file is missing, is a directory, does not run, or defines a name with the wrong type or shape.
    """
    path = Path(path)
    if path.is_dir():
        raise SystemFileError(f"{path} is a directory; give the path of a SYSTEM.py file")
    if not path.is_file():
        raise SystemFileError(f"{path}: no such file")
    try:
        ns = runpy.run_path(str(path))
    except SystemExit as exc:
        raise SystemFileError(f"{path} called sys.exit({exc.code!r}) while it was executed; a system file should only "
                              "define n, m, f, g, Q, R, z_guess and period_guess") from None
    except KeyboardInterrupt:
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:  # no handler of ours: a real Ctrl-C
            raise
        raise SystemFileError(f"{path} raised KeyboardInterrupt itself while it was executed (a Ctrl-C is handled "
                              "by orbitlib and never reaches the file)") from None
    except Exception as exc:
        raise SystemFileError(f"{path} could not be executed: {type(exc).__name__}: {exc}") from exc
    missing = [k for k in REQUIRED if k not in ns]
    if missing:
        raise SystemFileError(f"{path} does not define {', '.join(repr(k) for k in missing)} "
                              f"({'; '.join(REQUIRED[k] for k in missing)})")
    for k in ("n", "m"):
        if isinstance(ns[k], bool) or not isinstance(ns[k], (int, np.integer)) or ns[k] < 1:
            raise SystemFileError(f"{path}: {k} must be a positive integer, got {ns[k]!r}")
    if ns["n"] < 2:
        raise SystemFileError(f"{path}: a periodic orbit needs n >= 2 states, got n = {ns['n']}")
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
    for k, v in (("Q", Q), ("R", R), ("z_guess", z_guess), ("period_guess", np.array(period))):
        if not np.all(np.isfinite(v)):
            raise SystemFileError(f"{path}: {k} must be finite, got {ns[k]!r}")
    if Q.shape != (n - 1, n - 1):
        raise SystemFileError(f"{path}: Q must be {n - 1}x{n - 1} (it weights the n-1 transverse coordinates), "
                              f"got shape {Q.shape}")
    if R.shape != (m, m):
        raise SystemFileError(f"{path}: R must be {m}x{m}, got shape {R.shape}")
    if z_guess.size != n:
        raise SystemFileError(f"{path}: z_guess must have n = {n} entries, got {z_guess.size}")
    if period <= 0:
        raise SystemFileError(f"{path}: period_guess must be positive, got {period:g}")
    spec = {"n": n, "m": m, "f": ns["f"], "g": ns["g"], "Q": Q, "R": R, "z_guess": z_guess, "period_guess": period,
            "name": str(ns.get("name", path.stem))}
    hybrid = [k for k in HYBRID if k in ns]
    if hybrid:
        if len(hybrid) != len(HYBRID):
            raise SystemFileError(f"{path} defines {hybrid[0]!r} but not {next(k for k in HYBRID if k not in ns)!r}: a "
                                  f"hybrid system needs both ({'; '.join(HYBRID.values())})")
        for k in HYBRID:
            if not callable(ns[k]):
                raise SystemFileError(f"{path}: {k} must be a function of z")
        spec.update({k: ns[k] for k in HYBRID})
    spec["unused"] = _unused_names(ns)
    return spec


def _unused_names(ns: dict) -> list[str]:
    """The public names the file defines that the command line does not read (modules and imported objects aside):
    a misspelt ``guard`` or ``period_guess`` would otherwise be ignored in silence."""
    known = set(REQUIRED) | set(HYBRID) | {"name"}
    return sorted(k for k, v in ns.items() if not k.startswith("_") and k not in known
                  and not isinstance(v, types.ModuleType)
                  and not (callable(v) and getattr(v, "__module__", "<run_path>") != "<run_path>"))


def analyse(spec: dict, *, progress: bool = True, continuation=None, compare_from=None, progress_file=None,
            time_budget: float = 120.0, on_stage=None, feedback: str = "series", degree: int = 4,
            export_dir=None, segments: int = 32, rtol: float = DEFAULT_RTOL, transient: float = 0.0) -> dict:
    """Run the pipeline on a loaded system specification; returns the JSON-ready result.

    Parameters
    ----------
    spec : dict
        What :func:`load_system_file` returns.
    progress : bool, optional
        Show a progress bar (only on a terminal).
    continuation : sequence of float, optional
        Energies ``e`` for ``tau(e)`` (Proposition 2).
    compare_from : sequence of float, optional
        A state ``z`` for the cost comparison.
    progress_file : object, optional
        Where the progress bar goes (default ``sys.stderr``).
    time_budget : float, optional
        Seconds the continuation may take.
    on_stage : callable, optional
        Called with the name of each stage as it starts (the CLI uses it for its Ctrl-C message).
    feedback : str, optional
        The nonlinear feedback of the cost comparison: ``"series"`` (the periodic power series of the HJE, any n) or
        ``"lamination"`` (L, n = 2 and 3, with its region).
    degree : int, optional
        Degree of the series.
    export_dir : path-like, optional
        Write the series feedback there as a CasADi Function and C code (:func:`orbitlib.tools.codegen.export_feedback`)
        and as the C controller of the measured state (:func:`orbitlib.synthesis.controller.export_controller`); for
        a hybrid system, the C controller across impacts
        (:func:`orbitlib.synthesis.hybrid_controller.export_hybrid_controller`).

    segments : int, optional
        Segments of the monodromy and of the hypotheses' variational equations (``--segments``).
    rtol : float, optional
        CVODES relative tolerance of every integration (``--rtol``).
    transient : float, optional
        Guessed periods integrated before the orbit search, to fall onto a stable cycle (``--transient``).

    Returns
    -------
    dict
        :meth:`orbitlib.analysis.SystemAnalysis.as_dict` of :func:`orbitlib.analysis.analyse_system` (``timings``
        holds the wall-clock times of the stages).

    Raises
    ------
    OrbitlibError
        A step failed; the partial result is attached as ``exc.partial``.
    """
    from .analysis import analyse_system
    from .core.system import ControlSystem

    system = ControlSystem(spec["f"], spec["g"], spec["n"], spec["m"], spec["name"])
    if "guard" in spec:
        from .core.hybrid import HybridSystem

        system = HybridSystem(system, spec["guard"], spec["reset"], spec["name"])
    return analyse_system(system, spec["z_guess"], spec["period_guess"], spec["Q"], spec["R"], name=spec["name"],
                          continuation=continuation, compare_from=compare_from, feedback=feedback, degree=degree,
                          export_dir=export_dir, segments=segments, rtol=rtol, transient=transient,
                          time_budget=time_budget, progress=progress, progress_file=progress_file,
                          on_stage=on_stage).as_dict()


def _summary(res: dict) -> str:
    fmt = lambda vals: ", ".join(f"{v:.6g}" if not isinstance(v, list) else f"{v[0]:.6g}{v[1]:+.6g}j" for v in vals)  # noqa: E731
    lines = [f"system {res['system']} (n = {res['n']}, m = {res['m']})",
             f"  period T = {res['period']:.10g}   Floquet multipliers: {fmt(res['floquet_multipliers'])}"]
    if res.get("orbit_note"):
        lines.append(f"  note: {res['orbit_note']}")
    mc = res.get("multiplier_checks", {})
    if "transverse_vs_orbit_relative" in mc:
        lines.append(f"  multipliers checked by the transverse linearization A(t) to "
                     f"{mc['transverse_vs_orbit_relative']:.1e} relative" + (f"; note: {mc['note']}" if "note" in mc else ""))
    if res.get("hamiltonian_multipliers") is None:  # a singular transverse jump: no Hamiltonian monodromy
        lines.append(f"  M_Ham: none ({res.get('hamiltonian_multipliers_note', 'not computed')})")
    else:
        lines.append(f"  M_Ham multipliers: {fmt(res['hamiltonian_multipliers'])}   (reciprocal pairs to "
                     f"{res['monodromy']['reciprocal_pair']['value']:.1e}; symplecticity error "
                     f"{res['symplecticity_error']:.2e})")
    lines += ["  " + m for m in res["hypotheses"]["messages"]]
    r = res.get("riccati")
    if r:
        lines.append(f"  P(t): trace in [{r['trace_min']:.6g}, {r['trace_max']:.6g}], mean {r['trace_mean']:.6g}; "
                     f"residual {r['residual']:.2e}; closed-loop multipliers {fmt(r['closed_loop_multipliers'])}")
    for imp in res.get("impacts", []):
        lines.append(f"  impact at t = {imp['time']:.10g}: guard speed {imp['guard_speed']:.4g}, transversality "
                     f"{imp['transversality']:.3g}; multipliers checked by a Poincare map to "
                     f"{res['multiplier_checks']['poincare_map_difference']:.1e}")
    for c in res.get("continuation", {}).get("circles", []):
        lines.append(f"  Gamma(e = {c['e']:g}): tau = {c['tau']:.10g}" if c["tau"] is not None
                     else f"  Gamma(e = {c['e']:g}): not computed ({c['error']})")
    if "costs" in res:
        c = res["costs"]
        show = lambda v: "n/a" if v is None else f"{v:.6g}"  # noqa: E731
        if "error" in c:
            lines.append(f"  costs from z = {c['z0']}: not computed ({c['error']})")
        else:
            how = c.get("nonlinear_feedback", {})
            label = f"{how.get('method', '')}{' d = ' + str(how['degree']) if 'degree' in how else ''}"
            tail = f", nonlinear feedback ({label}) {show(c.get('J_nonlinear_feedback'))}" \
                if "J_nonlinear_feedback" in c else f" ({c['J_optimal_reason']})" if "J_optimal_reason" in c else ""
            lines.append(f"  costs from z = {c['z0']}: linear {show(c.get('J_linear'))}, optimal "
                         f"{show(c.get('J_optimal'))}{tail}")
    ex = res.get("exported_feedback")
    if ex:
        ctl = ex.get("controller", {})
        check = ctl.get("check")
        hybrid = ex.get("method") == "series across impacts"
        how = (f"checked against Python at {check['states']} states{'' if hybrid else ', cold and warm'}, "
               f"coordinates to {check['max_coordinates_error']:.0e}, u to {check['max_input_error']:.0e}"
               if isinstance(check, dict) else check or "unchecked")
        where = ("the controller u = feedback(z), its phase decided across the impact, in" if hybrid else
                 f"u(x) in {Path(ex['files'][1]).name}; the controller u = feedback(z) in")
        lines.append(f"  exported: {where} {ctl.get('name', '?')}.c ({how}); build: {ctl.get('build', '')}")
    return "\n".join(lines)


def _floats(text: str, what: str) -> list[float]:
    """Comma-separated finite numbers (at least one, no empty items)."""
    items = text.split(",")
    if any(not v.strip() for v in items):
        raise SystemFileError(f"{what} takes comma-separated numbers with no empty items, got {text!r}")
    try:
        vals = [float(v) for v in items]
    except ValueError as exc:
        raise SystemFileError(f"{what} takes comma-separated numbers, got {text!r}") from exc
    if not vals:
        raise SystemFileError(f"{what} takes comma-separated numbers, got {text!r}")
    bad = [v for v in vals if not math.isfinite(v)]
    if bad:
        raise SystemFileError(f"{what}: every value must be finite, got {bad}")
    return vals


_NUMBER_LIST = re.compile(r"^-[0-9.]")


def _join_negative_values(argv: list[str]) -> list[str]:
    """``--continuation -0.1,0.1`` -> ``--continuation=-0.1,0.1`` (argparse takes a leading minus for an option)."""
    out, i = [], 0
    while i < len(argv):
        if argv[i] in ("--continuation", "--compare-from") and i + 1 < len(argv) and _NUMBER_LIST.match(argv[i + 1]):
            out.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
        else:
            out.append(argv[i])
            i += 1
    return out


def _strict(obj):
    """A copy with every non-finite float replaced by ``None`` (strict JSON has no NaN or Infinity)."""
    if isinstance(obj, dict):
        return {k: _strict(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_strict(v) for v in obj]
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.ndarray):
        return _strict(obj.tolist())
    return obj


class _quiet_stderr:
    """Silence diagnostics written while analysing (CasADi's dumps of a failed integration during a Newton line
    search, SUNDIALS messages), at the Python and the C level, so that the CLI prints only its own lines.

    ``terminal`` stays connected to the real stderr for the progress bar and the CLI's own messages.
    """

    def __enter__(self):
        import io

        sys.stderr.flush()
        self.py_stderr = sys.stderr
        self.saved = os.dup(2)
        self.devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(self.devnull, 2)
        self.terminal = os.fdopen(os.dup(self.saved), "w", buffering=1)
        sys.stderr = io.StringIO()
        return self

    def __exit__(self, *exc):
        sys.stderr = self.py_stderr
        self.terminal.close()
        os.dup2(self.saved, 2)
        os.close(self.saved)
        os.close(self.devnull)
        return False


def _error_record(message: str, partial: dict | None = None) -> str:
    """The JSON of a failed run: ``status: error`` and the message (and the stages' results before it)."""
    return json.dumps(_strict({**(partial or {}), "status": "error", "error": message}), indent=2,
                      allow_nan=False) + "\n"


def _interrupted(target: OutputFile, state: dict) -> str:
    """After Ctrl-C: the error record in place of an earlier result, and the one line to print."""
    what = f"interrupted (Ctrl-C) during {state.get('stage', 'start-up')}"
    target.fail(_error_record(what))
    return f"error: {what}; no results written"


def _on_ctrl_c(target: OutputFile, state: dict, terminal_fd: int):
    """A SIGINT handler that ends the run at once, at any stage (also inside CasADi): one line, status 130."""

    def handler(signum, frame):
        os.write(terminal_fd, (_interrupted(target, state) + "\n").encode())
        os._exit(130)

    return handler


def _parser() -> argparse.ArgumentParser:
    """The command line: ``analyse SYSTEM.py`` and its options."""
    parser = argparse.ArgumentParser(prog="orbitlib", description="Optimal orbital stabilization, computed.")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("analyse", aliases=["analyze"], help="analyse a user's system file (see orbitlib.cli)")
    p.add_argument("system", help="SYSTEM.py defining n, m, f, g, Q, R, z_guess, period_guess")
    p.add_argument("--json", dest="json_out", help="write the results as JSON to this file")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--continuation", metavar="E1,E2,...",
                   help="return times tau(e) of the invariant circles Gamma(e) at these values of H (Prop. 2)")
    p.add_argument("--compare-from", metavar="Z1,Z2,...",
                   help="costs from this initial state z: linear PRE feedback, collocation optimum, nonlinear feedback")
    p.add_argument("--time-budget", type=float, default=120.0, metavar="S",
                   help="seconds the continuation may take (default 120)")
    p.add_argument("--no-timings", action="store_true", help="leave wall-clock times out of the JSON (byte-identical reruns)")
    p.add_argument("--feedback", choices=["series", "lamination"], default="series",
                   help="the nonlinear feedback of --compare-from: the power series of the HJE (any n, default) or the "
                        "lamination L (n = 2, 3; reports where L's region ends and why)")
    p.add_argument("--degree", type=int, default=4, help="degree of the series (default 4)")
    p.add_argument("--segments", type=int, default=32, metavar="N",
                   help="segments of the monodromy and the hypotheses (default 32; more for stiff or strongly unstable "
                        "orbits)")
    p.add_argument("--rtol", type=float, default=DEFAULT_RTOL, metavar="R",
                   help=f"relative tolerance of every integration (default {DEFAULT_RTOL:g})")
    p.add_argument("--transient", type=float, default=0.0, metavar="PERIODS",
                   help="guessed periods to integrate before the orbit search, to fall onto a stable cycle (default 0)")
    p.add_argument("--export-feedback", metavar="DIR",
                   help="write the series feedback: u(x) as a CasADi Function and C code, and the deployable C "
                        "controller u = feedback(z) of the measured state (phase search, Hale's coordinates, status "
                        "codes; orbit_controller.h documents it); for a hybrid system the C controller across "
                        "impacts, which decides the phase from the state (hybrid_controller.h documents it)")
    return parser


def _checked_options(args, n: int) -> tuple:
    """The options' values checked (``SystemFileError`` with the option's name): ``(energies, z_compare)``."""
    energies = _floats(args.continuation, "--continuation") if args.continuation is not None else None
    z_cmp = _floats(args.compare_from, "--compare-from") if args.compare_from is not None else None
    if z_cmp is not None and len(z_cmp) != n:
        raise SystemFileError(f"--compare-from needs n = {n} numbers, got {len(z_cmp)}")
    if not (math.isfinite(args.time_budget) and args.time_budget > 0):
        raise SystemFileError(f"--time-budget must be a positive number of seconds, got {args.time_budget}")
    if not 2 <= args.degree <= 12:
        raise SystemFileError(f"--degree must lie in [2, 12], got {args.degree}")
    if not 2 <= args.segments <= 4096:
        raise SystemFileError(f"--segments must lie in [2, 4096], got {args.segments}")
    if not (math.isfinite(args.rtol) and 1e-14 <= args.rtol <= 1e-4):
        raise SystemFileError(f"--rtol must lie in [1e-14, 1e-4], got {args.rtol}")
    if not (math.isfinite(args.transient) and 0 <= args.transient <= 1e4):
        raise SystemFileError(f"--transient must be a number of periods in [0, 1e4], got {args.transient}")
    return energies, z_cmp


def _report_error(exc, target: OutputFile) -> int:
    """An orbitlib error as one line on stderr and an error record in the JSON (with the finished stages, if any)."""
    msg = " ".join(str(exc).split())
    if isinstance(exc, (MultiplierAccuracyError, RiccatiAccuracyError, IntegrationError)):
        msg += " (command line: --segments N, --rtol R)"
    partial = getattr(exc, "partial", None)
    record = _error_record(f"{type(exc).__name__}: {msg}", partial)
    if partial:  # the stages that finished, with the error
        try:
            target.write(record)
        except OSError:
            target.discard()
    else:
        target.fail(record)
    print(f"error: {type(exc).__name__}: {msg}", file=sys.stderr)
    return 2


def main(argv=None) -> int:
    """Entry point of ``python -m orbitlib`` and the ``orbitlib`` console script.

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        0 on success, 2 on an error (one line ``error: ...``), 130 on Ctrl-C.
    """
    parser = _parser()
    args = parser.parse_args(_join_negative_values(list(sys.argv[1:] if argv is None else argv)))
    target = OutputFile(args.json_out, inputs=(args.system,), option="--json")
    state: dict = {}
    previous = signal.signal(signal.SIGINT, _on_ctrl_c(target, state, os.dup(2)))
    try:
        target.check()
        check_export_directory(args.export_feedback, inputs=(args.system,), names=EXPORT_FILES)
        spec = load_system_file(args.system)
        if spec["unused"]:
            print(f"warning: {args.system} defines names the command line does not use: {', '.join(spec['unused'])} "
                  "(a misspelt name is ignored; start helpers' names with '_' to silence this)", file=sys.stderr)
        energies, z_cmp = _checked_options(args, spec["n"])
        with _quiet_stderr() as quiet:
            res = analyse(spec, progress=not args.quiet, continuation=energies, compare_from=z_cmp,
                          progress_file=quiet.terminal, time_budget=args.time_budget,
                          on_stage=lambda name: state.__setitem__("stage", name), feedback=args.feedback,
                          degree=args.degree, export_dir=args.export_feedback, segments=args.segments,
                          rtol=args.rtol, transient=args.transient)
        partial = "error" in res.get("costs", {}) or any(
            c.get("tau") is None for c in res.get("continuation", {}).get("circles", []))
        res["status"] = "partial" if partial else "ok"
        if args.no_timings:
            res.pop("timings", None)
        target.write(json.dumps(_strict(res), indent=2, allow_nan=False) + "\n")
    except OrbitlibError as exc:
        return _report_error(exc, target)
    except KeyboardInterrupt:
        print(_interrupted(target, state), file=sys.stderr)
        return 130
    except Exception as exc:  # an unexpected failure: still one line, never a traceback
        msg = " ".join(str(exc).split())
        target.fail(_error_record(f"unexpected {type(exc).__name__}: {msg}"))
        print(f"error: unexpected {type(exc).__name__} while analysing {args.system}: {msg} "
              "(please report this with the system file)", file=sys.stderr)
        return 2
    finally:
        signal.signal(signal.SIGINT, previous)
    print(_summary(res))
    if target.path is not None:
        print(f"  results written to {target.path}")
    return 0
