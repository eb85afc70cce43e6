"""One call for your own system: orbit, moving frame, Hamiltonian system, monodromy, hypotheses, periodic Riccati
solution, and on request the family Gamma(e), the cost comparison and the exported feedback (:func:`analyse_system`).

The stages, in the paper's order: periodic orbit (shooting) -> Hale frame (eq. (3) [def_trafo_Hale]) -> transverse
system (eq. (4) [controlSys_transformed]) -> ``H``, ``X_H`` (eq. (7) [hamiltoniansys]) -> ``calH(t)``
(eq. (8) [lin_hamiltoniansys]) -> monodromy (Proposition 1) -> hypotheses of Theorem 3 -> periodic Riccati solution
(eq. (11) [p1Riccati], Proposition I.1); then ``tau(e)`` (Proposition 2), the costs from a state (linear PRE feedback,
collocation optimum, the nonlinear feedback of Theorem 3) and the series feedback as C code. The command line
(:mod:`orbitlib.cli`) parses a system file and its options, calls :func:`analyse_system` and writes
:meth:`SystemAnalysis.as_dict`.
"""

from __future__ import annotations

import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .control.collocation import OCPSettings
from .core.integrate import DEFAULT_RTOL
from .core.hybrid import multiplier_distance
from .errors import IntegrationError, InvalidSettingsError, OrbitlibError

__all__ = ["SystemAnalysis", "HybridAnalysis", "analyse_system", "COMPARE_OCP", "EXPORT_NAME", "EXPORT_FILES",
           "MULTIPLIER_RTOL"]

CONVENTIONS = "physical time; cost int 1/2 xa^T Q xa + u^T R u dt; xa in Hale's frame"
STAGES = ("periodic orbit", "moving frame", "Hamiltonian system", "monodromy", "hypotheses", "periodic Riccati")
#: How closely the three routes to a hybrid orbit's multipliers must agree (the monodromy, a finite-difference Poincare
#: map, the transverse product; measured 6e-8 at worst on the walkers).
MULTIPLIER_AGREEMENT = 1e-6
#: The stages of a hybrid system (one impact per period).
HYBRID_STAGES = ("hybrid orbit", "multipliers three ways", "transverse jump", "hybrid Riccati")
#: The hybrid linear closed loop of ``--compare-from``: at most this many steps, stopped once a post-impact state is
#: within ``HYBRID_CONVERGED`` of the gait.
HYBRID_MAX_STEPS = 60
HYBRID_CONVERGED = 1e-9
HYBRID_CONVENTIONS = (CONVENTIONS + "; time from 0+ just after the impact to T- just before the next; "
                      "xa(0+) = Pi xa(T-), Pi = Z(0+)^T Xi Z(T-)")


def _complex_list(values) -> list:
    out = []
    for v in np.asarray(values).reshape(-1):
        v = complex(v)
        out.append(v.real if abs(v.imag) <= 1e-12 * max(1.0, abs(v)) else [v.real, v.imag])
    return out



def _continuation(ham, energies: list[float], time_budget: float) -> dict:
    """``tau(e)`` at the requested energies (Proposition 2), continuing from ``e = 0`` within ``time_budget`` s."""
    from .errors import ContinuationError
    from .synthesis.continuation import continue_family, invariant_circle

    pos = [e for e in energies if e > 0]
    neg = [e for e in energies if e < 0]
    fam = continue_family(ham, max(pos) if pos else 0.0, e_min=min(neg) if neg else 0.0,
                          step=min(max(abs(e) for e in energies) / 4, 0.25) if any(energies) else None, rtol=1e-10,
                          tol=1e-9,
                          time_budget=time_budget)
    out = []
    for e in energies:
        near = fam.circle(e)
        try:
            if abs(near.e - e) > 0.25 * max(abs(e), 1e-12) and (e > fam.e.max() or e < fam.e.min()):
                raise ContinuationError(f"beyond the family's reach: the computed family ends at e = {near.e:.4g} "
                                        f"({fam.stop_reason})")
            c = near if abs(near.e - e) < 1e-12 else invariant_circle(ham, e, guess=near, rtol=1e-10, tol=1e-9)
            out.append({"e": e, "tau": c.tau, "residual": c.residual})
        except (OrbitlibError, RuntimeError) as exc:  # reported per energy, the run goes on
            out.append({"e": e, "tau": None, "error": " ".join(str(exc).split())})
    return {"circles": out, "family_e_range": [float(fam.e.min()), float(fam.e.max())], "stop_reason": fam.stop_reason}


#: The optimal control problem of ``--compare-from``: Hermite-Simpson, 300 knots over 10 s with the PRE terminal cost,
#: started from the linear closed loop, free motion and the closed loop with half the gain (no screen).
COMPARE_OCP = OCPSettings(scheme="hermite-simpson", knots=300, horizon=10.0, screen_scheme=None,
                      guesses=("linear closed loop", "free motion", "gain x0.5"))


def _lamination_feedback(frame, problem, sol, x_init):
    """The lamination L (n = 2, 3) as far as the coordinates allow (their domain, no box), out to a little beyond the
    state, its region report and its interpolated feedback."""
    from .core.hamiltonian import hamiltonian_system
    from .synthesis.feedback import lamination_feedback
    from .synthesis.lamination import LaminationSettings, compute_lamination

    radius = max(1.5 * float(np.linalg.norm(x_init[1:])), frame.tube_radius)
    settings = LaminationSettings(phases=64, directions=32, s_samples=121, radius=radius)
    lam = compute_lamination(hamiltonian_system(problem), sol, settings, domain=problem.system.coordinate_domain_fn,
                             domain_check=frame.in_domain)
    region = lam.region().summary()
    report = {"region": region["directions"], "boundary_reason": region["boundary_reason"]}
    return lamination_feedback(lam, sol), report


def _compare(frame, problem, sol, z_init, method: str = "series", degree: int = 4) -> tuple[dict, object]:
    """Costs from a state ``z``: linear PRE feedback, collocation optimum and the nonlinear feedback of Theorem 3,
    from the periodic power series of the HJE (any n; ``method="series"``) or from the lamination L (n = 2, 3;
    ``"lamination"``, with L's region and why it ends; outside its certified region the series is used).
    Returns the JSON part and the series solution (for ``--export-feedback``)."""
    from .control.costs import compare_costs
    from .control.plant import Plant
    from .errors import LaminationError, OutsideTubeError, SeriesError, UnitCircleMultiplierError
    from .synthesis.series import solve_series

    try:
        x_init = frame.to_x(np.asarray(z_init, dtype=float))
    except OutsideTubeError as exc:  # the analysis stands; only this part is refused
        return {"z0": list(map(float, z_init)), "error": " ".join(str(exc).split())}, None
    extra: dict = {}
    feedback, series, info, check = None, None, {}, None
    try:
        series = solve_series(problem, sol, degree=degree)
        info = {"method": "series", "degree": degree,
                "hje_residual_at_state": float(np.abs(series.hje_residual(x_init)).max()),
                "relative_hje_residual_at_state": series.relative_hje_residual(x_init)}
        feedback, check = series, series.trusted_at
    except (SeriesError, UnitCircleMultiplierError) as exc:
        extra["series_error"] = " ".join(str(exc).split())
    if method == "lamination":
        if problem.n not in (2, 3):
            extra["lamination_error"] = "the lamination L is computed for n = 2 and n = 3; the series is used"
        else:
            try:
                lam_fb, extra["lamination"] = _lamination_feedback(frame, problem, sol, x_init)
                if lam_fb.inside(x_init):
                    feedback, info, check = lam_fb, {"method": "lamination"}, None
                else:
                    extra["lamination_note"] = "the state lies outside L's certified region; the series is used"
            except (OutsideTubeError, IntegrationError, LaminationError) as exc:
                extra["lamination_error"] = " ".join(str(exc).split())
    cmp = compare_costs(Plant.from_transverse(problem), sol, x_init, settings=COMPARE_OCP, feedback=feedback,
                        feedback_horizon=20.0, feedback_check=check)
    out = {"z0": list(map(float, z_init)), **{k: v for k, v in cmp.as_dict().items() if k != "z0"}}
    out["nonlinear_feedback"] = info
    if feedback is None and "J_nonlinear_feedback_error" not in out:
        out["J_nonlinear_feedback_error"] = extra.get("series_error", "no nonlinear feedback could be built")
    out.update(extra)
    return out, series


EXPORT_NAME = "orbit_feedback"
CONTROLLER_NAME = "orbit_controller"
HYBRID_CONTROLLER_NAME = "hybrid_controller"
EXPORT_FILES = (*(f"{EXPORT_NAME}{ext}" for ext in (".casadi", ".c", ".h", "_loop.h")),
                *(f"{CONTROLLER_NAME}{ext}" for ext in (".h", ".c", "_data.h", "_model.c", "_model.h", "_sim.c")),
                *(f"{HYBRID_CONTROLLER_NAME}{ext}" for ext in (".h", ".c", "_data.h", "_model.c", "_model.h")))
"""What ``--export-feedback`` may write: for a smooth system the feedback of x and the controller of z (``_export``),
for a hybrid one the controller of z across impacts (``_hybrid_export``)."""


def _export(frame, problem, sol, series, degree: int, directory) -> dict:
    """The series feedback (eq. (6) [HJE_newCordinate], Theorem 3) as a CasADi Function and generated C code of the
    transverse state ``x``, and as the deployable controller ``u = feedback(z)`` of the measured state
    (:func:`~orbitlib.synthesis.controller.export_controller`, checked against Python where gcc is found)."""
    import shutil

    from .synthesis.controller import export_controller
    from .synthesis.series import solve_series
    from .tools.codegen import export_feedback

    series = series or solve_series(problem, sol, degree=degree)
    ex = export_feedback(series.casadi_feedback(), directory, name=EXPORT_NAME,
                         doc=f"u = k(x): the degree-{degree} series feedback in transverse coordinates "
                             f"x = (x0, xa) of Hale's frame, n = {problem.n}, m = {problem.m}")
    gcc = shutil.which("gcc") is not None
    controller = export_controller(directory, frame, problem, sol, series=series, name=CONTROLLER_NAME, check=gcc,
                                   description=f"{problem.system.name}: the degree-{degree} series feedback, "
                                               f"n = {problem.n}, m = {problem.m}").as_dict()
    if not gcc:
        controller["check"] = "not run: no C compiler (gcc) on the PATH"
    return {"method": "series", "degree": degree, "input": "x = (x0, xa), transverse coordinates",
            "files": [str(ex.serialized), str(ex.source), str(ex.header), str(ex.loop_header)],
            "controller": controller}


@dataclass(frozen=True, kw_only=True)
class SystemAnalysis:
    """The stages of :func:`analyse_system`, each with its result object (None where the stage was not asked for).

    Attributes
    ----------
    name : str
        The system's name.
    system : ControlSystem
        ``z' = f(z) + g(z) u`` (eq. (1) [controlSys]).
    orbit : PeriodicOrbit
        The periodic orbit of the unforced system and its Floquet multipliers.
    frame : MovingFrame
        Hale's moving orthonormal frame (eq. (3) [def_trafo_Hale]).
    transverse : TransverseSystem
        The transformed system (eq. (4) [controlSys_transformed]).
    periodic_lemma : PeriodicLemmaReport
        Lemma 1 checked on it.
    problem : OrbitalProblem
        Problem 1 with the cost ``Q``, ``R``.
    linearization : LinearizationAlongOrbit
        ``calH(t)`` along Gamma_0 (eq. (8) [lin_hamiltoniansys]).
    monodromy : MonodromyResult
        The monodromy and its multipliers (Proposition 1), with their certificate.
    hypotheses : HypothesisReport
        Stabilizability and detectability (Theorem 3).
    riccati : PeriodicRiccatiSolution
        The stabilizing periodic Riccati solution (eq. (11) [p1Riccati]).
    continuation, costs, exported : dict or None
        ``tau(e)`` of the circles Gamma(e), the cost comparison from a state and the exported feedback's files
        (JSON-ready; None unless asked for).
    series : SeriesSolution or None
        The series feedback built for the costs or the export.
    settings : dict
        ``segments``, ``rtol``, ``transient_periods``.
    timings : dict
        Wall-clock seconds per stage and in all.
    """

    name: str
    system: object = field(repr=False)
    orbit: object = field(repr=False)
    frame: object = field(repr=False)
    transverse: object = field(repr=False)
    periodic_lemma: object = field(repr=False)
    problem: object = field(repr=False)
    linearization: object = field(repr=False)
    monodromy: object = field(repr=False)
    hypotheses: object = field(repr=False)
    riccati: object = field(repr=False)
    continuation: dict | None = None
    costs: dict | None = None
    exported: dict | None = None
    series: object = field(default=None, repr=False)
    settings: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        """The JSON of ``python -m orbitlib analyse`` (without its ``status``).

        Returns
        -------
        dict
            JSON-ready: numbers, lists and strings.
        """
        return _as_dict(vars(self))


#: The relative accuracy of the multipliers a computation is expected to reach; below it the JSON says why not.
MULTIPLIER_RTOL = 1e-8


def _multiplier_checks(orbit, transverse) -> dict:
    """Two independent routes to the nontrivial Floquet multipliers compared: the orbit's variational equation in
    ``z`` (periodic QR of its segment Jacobians) and the transverse linearization ``A(t)`` in Hale's frame (the
    hypotheses' ``M_A``). Their difference measures the multipliers' accuracy; where it exceeds
    :data:`MULTIPLIER_RTOL` relative, a note says why: the multipliers' spread where the largest agree in absolute
    terms, a disagreement of the routes otherwise."""
    mu = np.asarray(orbit.floquet_multipliers[1:], dtype=complex)
    out = {"transverse_vs_orbit_difference": multiplier_distance(mu, transverse),
           "transverse_vs_orbit_relative": multiplier_distance(mu, transverse, relative=True),
           "trivial_multiplier_error": orbit.trivial_multiplier_error, "relative_bound": MULTIPLIER_RTOL}
    if mu.size and out["transverse_vs_orbit_relative"] > MULTIPLIER_RTOL:
        mod = np.abs(mu)
        agree = (f"the two routes to the multipliers agree to {out['transverse_vs_orbit_difference']:.1e} absolute, "
                 f"{out['transverse_vs_orbit_relative']:.1e} relative: not to {MULTIPLIER_RTOL:g}")
        if out["transverse_vs_orbit_difference"] <= MULTIPLIER_RTOL * mod.max():  # the large ones agree: a spread
            out["note"] = (f"{agree}. Their moduli spread from {mod.min():.3g} to {mod.max():.3g} (a factor "
                           f"{mod.max() / max(mod.min(), 1e-300):.3g}); the smallest are resolved only to the "
                           "absolute accuracy of the products they come from. Tighten rtol for more digits")
        else:
            out["note"] = (f"{agree}, and not even in absolute terms (largest modulus {mod.max():.3g}): the orbit or "
                           "the frame is not resolved; tighten rtol, or check the orbit's closure and the frame")
    return out


def _as_dict(parts: dict) -> dict:
    """The JSON of the stages in ``parts`` (those computed so far: also the partial result of a failed run)."""
    system = parts["system"]
    out: dict = {"system": parts["name"], "n": system.n, "m": system.m, "conventions": CONVENTIONS}
    orbit = parts.get("orbit")
    if orbit is not None:
        out["settings"] = parts["settings"]
        out["period"] = orbit.period
        out["floquet_multipliers"] = _complex_list(orbit.floquet_multipliers)
        out["orbit_closure_error"] = orbit.closure_error
        if orbit.cover_note:
            out["orbit_note"] = orbit.cover_note
    frame, lemma = parts.get("frame"), parts.get("periodic_lemma")
    if frame is not None and lemma is not None:
        out["frame"] = {"tube_radius": frame.tube_radius, "orthonormality_error": frame.orthonormality_error,
                        "holonomy_angle": frame.holonomy_angle,
                        "lemma_periodic": {"f0_on_orbit": lemma.f0_on_orbit, "fa_on_orbit": lemma.fa_on_orbit,
                                           "dfa_on_orbit": lemma.dfa_on_orbit}}
    mono = parts.get("monodromy")
    if mono is not None:
        split = mono.multipliers
        out["hamiltonian_multipliers"] = _complex_list(np.r_[split.unstable, split.stable_direct])
        out["hamiltonian_multipliers_log10_abs"] = [float(v) for v in split.spectrum.log10_modulus]
        out["symplecticity_error"] = max(mono.symplecticity_error_Ham, mono.symplecticity_error)
        out["monodromy"] = {k: {"value": v, "bound": b} for k, (v, b) in mono.certificate().items()}
    if parts.get("hypotheses") is not None:
        out["hypotheses"] = parts["hypotheses"].as_dict()
        if orbit is not None:
            out["multiplier_checks"] = _multiplier_checks(orbit, parts["hypotheses"].open_loop_multipliers)
    sol = parts.get("riccati")
    if sol is not None:
        tmin, tmax, tmean = sol.trace_stats()
        out["riccati"] = {"trace_min": tmin, "trace_max": tmax, "trace_mean": tmean, "residual": sol.residual,
                          "periodicity_error": sol.periodicity_error, "segments": sol.segments,
                          "warp_centres": sol.warp.centres.tolist(),
                          "closed_loop_multipliers": _complex_list(sol.closed_loop_multipliers),
                          "P0": sol(0.0).tolist()}
    for key, name in (("continuation", "continuation"), ("costs", "costs"), ("exported", "exported_feedback")):
        if parts.get(key) is not None:
            out[name] = parts[key]
    if parts.get("timings"):
        out["timings"] = parts["timings"]
    return out


class _StageClock:
    """The stages' progress bar (on a terminal only), the caller's ``on_stage`` hook and each stage's wall time."""

    def __init__(self, total: int, progress: bool, stream, on_stage):
        from tqdm import tqdm

        from .tools.progress import is_terminal

        self._bar = tqdm(total=total, desc="analyse", unit="step", file=stream, leave=False,
                         disable=not (progress and is_terminal(stream)))
        self._on_stage, self._seconds, self._start = on_stage, {}, time.perf_counter()

    @contextmanager
    def __call__(self, label: str):
        """Time the stage ``label``; a stage that raises is not recorded."""
        self._bar.set_description(label)
        if self._on_stage is not None:
            self._on_stage(label)
        t0 = time.perf_counter()
        yield
        self._seconds[label] = time.perf_counter() - t0
        self._bar.update(1)

    def close(self) -> None:
        """Remove the bar."""
        self._bar.close()

    def timings(self) -> dict:
        """``{"stages_s": {stage: seconds}, "total_s": seconds}`` (rounded to 0.1 ms)."""
        return {"stages_s": {k: round(v, 4) for k, v in self._seconds.items()},
                "total_s": round(time.perf_counter() - self._start, 4)}


def analyse_system(system, z_guess, period_guess, Q, R, *, name: str | None = None, continuation=None,
                   compare_from=None, feedback: str = "series", degree: int = 4, export_dir=None,
                   segments: int = 32, rtol: float = DEFAULT_RTOL, transient: float = 0.0,
                   time_budget: float = 120.0, progress: bool = True, progress_file=None,
                   on_stage: Callable | None = None) -> SystemAnalysis:
    """Analyse ``z' = f(z) + g(z) u`` about its periodic orbit, stage by stage in the paper's order (Sections 2-5).

    Parameters
    ----------
    system : ControlSystem or HybridSystem
        The system (eq. (1) [controlSys]), or a hybrid system with impacts
        (:class:`~orbitlib.core.hybrid.HybridSystem`: its orbit, multipliers, transverse jump and hybrid Riccati
        solution are computed, :class:`HybridAnalysis`).
    z_guess : array_like
        A state near the periodic orbit (for a hybrid system: just after an impact).
    period_guess : float
        A guess of its period.
    Q, R : array_like
        The weights of the cost ``int 1/2 xa^T Q xa + u^T R u dt`` (``Q`` on ``xa`` in Hale's frame).
    name : str, optional
        Name of the analysis (default the system's).
    continuation : sequence of float, optional
        Energies ``e`` for ``tau(e)`` of the invariant circles Gamma(e) (Proposition 2).
    compare_from : sequence of float, optional
        A state ``z`` for the cost comparison: linear PRE feedback, collocation optimum, nonlinear feedback.
    feedback : str, optional
        The nonlinear feedback of the comparison: ``"series"`` (the periodic power series of the HJE, any n) or
        ``"lamination"`` (L, n = 2 and 3, with its region).
    degree : int, optional
        Degree of the series.
    export_dir : path-like, optional
        Write the series feedback there as a CasADi Function and C code, and as the C controller of the measured
        state (for a hybrid system: the controller across impacts,
        :func:`~orbitlib.synthesis.hybrid_controller.export_hybrid_controller`).
    segments : int, optional
        Segments of the monodromy and of the hypotheses' variational equations.
    rtol : float, optional
        CVODES relative tolerance of every integration.
    transient : float, optional
        Guessed periods integrated before the orbit search, to fall onto a stable cycle.
    time_budget : float, optional
        Seconds the continuation may take.
    progress : bool, optional
        Show a progress bar (only on a terminal).
    progress_file : object, optional
        Where the progress bar goes (default ``sys.stderr``).
    on_stage : callable, optional
        Called with the name of each stage as it starts.

    Returns
    -------
    SystemAnalysis or HybridAnalysis
        Every stage's result; ``as_dict()`` gives the JSON of the command line.

    Raises
    ------
    OrbitlibError
        A stage failed; the JSON of the stages that finished is attached as ``exc.partial``.
    """
    from .core.frame import hale_frame, transverse_system
    from .core.hamiltonian import hamiltonian_system
    from .core.hypotheses import check_hypotheses
    from .core.linearization import linearize
    from .core.monodromy import monodromy
    from .core.orbit import find_periodic_orbit
    from .core.problem import OrbitalProblem, QuadraticCost
    from .core.riccati import solve_periodic_riccati

    from .core.hybrid import HybridSystem

    if isinstance(system, HybridSystem):
        _no_hybrid_options(continuation=continuation, transient=transient or None)
        if feedback != "series" and compare_from is not None:
            raise InvalidSettingsError(f"feedback={feedback!r}: a hybrid system's nonlinear feedback is the series "
                                       "across impacts (feedback='series')")
        return _analyse_hybrid(system, z_guess, period_guess, Q, R, name=name, segments=segments, rtol=rtol,
                               progress=progress, progress_file=progress_file, on_stage=on_stage,
                               compare_from=compare_from, degree=degree, export_dir=export_dir)
    parts: dict = {"name": name or system.name, "system": system,
                   "settings": {"segments": segments, "rtol": rtol, "transient_periods": transient}}
    clock = _StageClock(len(STAGES), progress, progress_file or sys.stderr, on_stage)
    try:
        with clock(STAGES[0]):
            parts["orbit"] = find_periodic_orbit(system, z_guess, period_guess, rtol=rtol, transient_periods=transient)
        with clock(STAGES[1]):
            parts["frame"] = hale_frame(parts["orbit"])
            parts["transverse"] = transverse_system(system, parts["frame"])
            parts["periodic_lemma"] = parts["transverse"].periodic_lemma_report()
        with clock(STAGES[2]):
            parts["problem"] = OrbitalProblem(parts["transverse"], QuadraticCost(Q, R), parts["name"])
            parts["linearization"] = linearize(hamiltonian_system(parts["problem"]))
        with clock(STAGES[3]):
            parts["monodromy"] = monodromy(parts["linearization"], segments=segments, rtol=rtol)
        with clock(STAGES[4]):
            lq = parts["linearization"].periodic_lq()
            parts["hypotheses"] = check_hypotheses(lq, segments=segments, rtol=rtol,
                                                   hamiltonian=parts["monodromy"].multipliers)
        parts["hypotheses"].raise_for_failure()
        with clock(STAGES[5]):
            parts["riccati"] = solve_periodic_riccati(lq, rtol=rtol)
        if continuation:
            with clock("continuation"):
                parts["continuation"] = _continuation(parts["linearization"].hamiltonian, list(continuation),
                                                      time_budget)
        if compare_from is not None:
            with clock("costs"):
                parts["costs"], parts["series"] = _compare(parts["frame"], parts["problem"], parts["riccati"],
                                                           compare_from, feedback, degree)
        if export_dir is not None:
            with clock("export"):
                parts["exported"] = _export(parts["frame"], parts["problem"], parts["riccati"], parts.get("series"),
                                            degree, export_dir)
    except OrbitlibError as exc:
        exc.partial = _as_dict(parts)
        raise
    finally:
        clock.close()
    parts["timings"] = clock.timings()
    return SystemAnalysis(**parts)


def _no_hybrid_options(**options) -> None:
    """:class:`~orbitlib.errors.InvalidSettingsError` for the options a hybrid system does not take yet."""

    given = sorted(k for k, v in options.items() if v is not None and v is not False)
    if given:
        raise InvalidSettingsError(f"{', '.join(given)}: not available for hybrid systems yet (the orbit, its "
                                   "multipliers, the transverse jump, the hybrid Riccati solution, the costs and the "
                                   "exported controller are)")


@dataclass(frozen=True)
class HybridAnalysis:
    """The stages of :func:`analyse_system` for a hybrid system with one impact per period.

    Attributes
    ----------
    name : str
        The system's name.
    system : HybridSystem
        The flow, the guard and the reset.
    orbit : HybridOrbit
        The hybrid periodic orbit, its impact (saltation matrix) and its monodromy ``Xi Phi``.
    poincare_multipliers : numpy.ndarray
        The multipliers of a finite-difference Poincare map (the independent check).
    transverse : HybridTransverse
        Hale's frame on both sides of the impact, the transverse jump ``Pi`` and the hybrid Hamiltonian monodromy.
    riccati : HybridRiccati
        The stabilizing solution of the hybrid periodic Riccati equation with its jump.
    costs : dict or None
        From ``compare_from``: ``J_linear``, the linear feedback's cost in closed loop on the hybrid system (every
        impact located, until the walker is back on its gait), its steps, the state's phase and ``xa`` and the
        quadratic value ``V_lin = 1/2 xa^T P xa``, ``J_optimal`` (certified multi-phase collocation) and
        ``J_nonlinear_feedback`` (the series across impacts).
    series : HybridSeriesSolution or None
        The series feedback across impacts (:mod:`orbitlib.synthesis.hybrid_series`), built for the costs or the
        export.
    exported : dict or None
        From ``export_dir``: the C controller across impacts
        (:func:`~orbitlib.synthesis.hybrid_controller.export_hybrid_controller`), its files and its check.
    settings : dict
        ``segments``, ``shooting_segments``, ``rtol``.
    timings : dict
        Wall-clock seconds per stage and in all.
    """

    name: str
    system: object = field(repr=False)
    orbit: object = field(repr=False)
    poincare_multipliers: object = field(repr=False)
    transverse: object = field(repr=False)
    riccati: object = field(repr=False)
    costs: dict | None = None
    series: object = field(default=None, repr=False)
    exported: dict | None = None
    settings: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        """The JSON of ``python -m orbitlib analyse`` for a hybrid system file (without its ``status``).

        Returns
        -------
        dict
            The keys of a smooth system's JSON (``period``, ``floquet_multipliers``, ``hamiltonian_multipliers``,
            ``riccati``) and ``impacts``, ``multiplier_checks``, ``transverse_jump``.
        """
        return _hybrid_as_dict(vars(self))


def _impact_dict(impact) -> dict:
    return {"time": impact.time, "z_minus": impact.z_minus.tolist(), "z_plus": impact.z_plus.tolist(),
            "guard_speed": impact.guard_speed, "transversality": impact.transversality,
            "saltation": impact.saltation.tolist()}


def _hybrid_as_dict(parts: dict) -> dict:
    """The JSON of the hybrid stages in ``parts`` (those computed so far)."""
    system = parts["system"]
    out: dict = {"system": parts["name"], "n": system.n, "m": system.m, "hybrid": True,
                 "conventions": HYBRID_CONVENTIONS, "settings": parts["settings"]}
    orbit = parts.get("orbit")
    if orbit is not None:
        out["period"] = orbit.period
        out["floquet_multipliers"] = _complex_list(orbit.floquet_multipliers)
        out["orbit_closure_error"] = orbit.closure_error
        if orbit.cover_note:
            out["orbit_note"] = orbit.cover_note
        out["impacts"] = [_impact_dict(orbit.impact)]
    tr, fd = parts.get("transverse"), parts.get("poincare_multipliers")
    if tr is not None:
        mono = orbit.floquet_multipliers[1:]
        k = system.n - 1
        out["multiplier_checks"] = {"poincare_map_difference": multiplier_distance(fd, mono),
                                    "transverse_product_difference": multiplier_distance(tr.transverse_multipliers,
                                                                                         mono),
                                    "trivial_eigenvector_error": orbit.trivial_multiplier_error,
                                    "bound": MULTIPLIER_AGREEMENT}
        out["transverse_jump"] = {"Pi": tr.jump.tolist(), "frame_error": tr.frame_error}
        out["symplecticity_error"] = tr.symplecticity_error
        if tr.hamiltonian_monodromy is None:  # a rank-deficient reset: the Riccati equation is solved by the sweep
            out["hamiltonian_multipliers"] = None
            out["hamiltonian_multipliers_note"] = tr.singular_jump
        else:
            lam = tr.hamiltonian_multipliers
            out["hamiltonian_multipliers"] = _complex_list(lam)
            out["monodromy"] = {"reciprocal_pair": {"value": float(np.abs(np.abs(lam[:k]) * np.abs(lam[::-1][:k])
                                                                          - 1).max()), "bound": 1e-8}}
    ric = parts.get("riccati")
    if ric is not None:
        tr_P = ric.trace
        out["riccati"] = {"trace_min": float(tr_P.min()), "trace_max": float(tr_P.max()),
                          "trace_mean": float(np.trapezoid(tr_P, ric.times) / ric.times[-1]),
                          "jump_residual": ric.jump_residual, "residual": ric.sweep_difference,
                          "flight_difference": ric.flight_difference, "route": ric.route,
                          "backward_sweeps": ric.sweeps,
                          "closed_loop_multipliers": _complex_list(ric.closed_loop_multipliers),
                          "P0": ric.P[0].tolist(), "P_minus": ric.P[-1].tolist()}
        how = (f"the backward sweep converged to the same P(0+) from P = 0 and from a large P, with the closed loop's "
               f"multipliers inside the unit circle ({ric.route})" if ric.route != "stable subspace" else
               "the stable subspace of the hybrid Hamiltonian monodromy is a graph over xa")
        out["hypotheses"] = {"messages": [f"stabilizable and detectable across the impact: {how}"]}
    if parts.get("costs") is not None:
        out["costs"] = parts["costs"]
    if parts.get("exported") is not None:
        out["exported_feedback"] = parts["exported"]
    if parts.get("timings"):
        out["timings"] = parts["timings"]
    return out


def _check_three_ways(orbit, fd, transverse) -> None:
    """:class:`~orbitlib.errors.MultiplierAccuracyError` unless the three routes to the multipliers agree to
    ``MULTIPLIER_AGREEMENT``."""
    from .errors import MultiplierAccuracyError

    mono = orbit.floquet_multipliers[1:]
    gaps = {"finite-difference Poincare map": multiplier_distance(fd, mono),
            "transverse product Pi Phi_a": multiplier_distance(transverse.transverse_multipliers, mono)}
    bad = {k: v for k, v in gaps.items() if not v <= MULTIPLIER_AGREEMENT}
    if bad:
        raise MultiplierAccuracyError("the hybrid orbit's multipliers disagree between routes: " + ", ".join(
            f"{k} {v:.1e} from eig(Xi Phi)" for k, v in bad.items()) + f" (bound {MULTIPLIER_AGREEMENT:g}); use more "
            "segments or a tighter rtol")


def _hybrid_costs(system, riccati, z_start, degree: int = 4) -> tuple[dict, object]:
    """``J_linear``: the linear feedback of the hybrid Riccati solution in closed loop on the nonlinear hybrid system
    from ``z_start``, every impact located; ``J_optimal``: the certified multi-phase collocation with free impact
    times (:func:`~orbitlib.control.hybrid_collocation.certified_hybrid_optimum`); ``J_nonlinear_feedback``: the
    series feedback across impacts (:func:`~orbitlib.synthesis.hybrid_series.solve_hybrid_series`) in the same
    closed loop; all in the same cost. Returns the JSON part and the series (None if it failed)."""
    from .control.hybrid_loop import hybrid_linear_feedback, simulate_hybrid_feedback

    fb = hybrid_linear_feedback(riccati)
    loop = simulate_hybrid_feedback(system, fb, z_start, HYBRID_MAX_STEPS, converged=HYBRID_CONVERGED, rtol=1e-10)
    t, xa = fb.coordinates(np.asarray(z_start, dtype=float))
    out = {"z0": [float(v) for v in z_start], "x0": float(t), "xa": xa.tolist(), "V_lin": fb.value(t, xa),
           "J_linear": float(loop.cost) if not loop.fell and loop.distances[-1] <= 1e-6 else None,
           "steps": loop.steps, "impacts": loop.steps, "final_distance": float(loop.distances[-1])}
    if out["J_linear"] is None:
        out["error"] = (f"the linear hybrid closed loop did not return to the gait within {HYBRID_MAX_STEPS} steps "
                        f"({loop.fell or f'distance {loop.distances[-1]:.1e}'})")
    out.update(_hybrid_optimum_dict(system, fb, z_start, xa, out["J_linear"]))
    series_part, series = _hybrid_series_dict(system, fb, riccati, z_start, t, xa, degree, out)
    out.update(series_part)
    return out, series


def _hybrid_series_dict(system, fb, riccati, z_start, t, xa, degree: int, costs: dict) -> tuple[dict, object]:
    """The JSON of ``J_nonlinear_feedback`` on a hybrid orbit: the series feedback across impacts in closed loop
    (every impact located, counted), its certificate, ``feedback_vs_optimal`` and the share of the linear feedback's
    excess cost it recovers (``gain_captured``); a failure is reported as ``J_nonlinear_feedback_error``. Returns the
    JSON part and the series (None where it could not be built)."""
    from .control.hybrid_loop import simulate_hybrid_feedback
    from .synthesis.hybrid_series import solve_hybrid_series

    try:
        series = solve_hybrid_series(riccati, degree)
    except OrbitlibError as exc:
        return {"J_nonlinear_feedback": None, "J_nonlinear_feedback_error": " ".join(str(exc).split())}, None
    cert = series.certificate
    info = {"method": "series across impacts", "degree": int(degree),
            "order_residuals": list(cert.order_residuals), "jump_residuals": list(cert.jump_residuals),
            "chebyshev_nodes": cert.nodes, "seconds": cert.seconds}
    try:
        H, l = series.hje_residual(t, xa)
    except OrbitlibError as exc:  # the state's phase lies beyond the series' interval
        return {"J_nonlinear_feedback": None, "J_nonlinear_feedback_error": " ".join(str(exc).split())}, series
    info["relative_hje_residual_at_state"] = abs(H) / l if l > 0 else 0.0
    loop = simulate_hybrid_feedback(system, series, z_start, HYBRID_MAX_STEPS, gait=fb, converged=HYBRID_CONVERGED,
                                    rtol=1e-10)
    ok = not loop.fell and loop.distances[-1] <= 1e-6
    out = {"J_nonlinear_feedback": float(loop.cost) if ok else None, "nonlinear_feedback": info,
           "nonlinear_impacts": loop.steps}
    if not ok:
        out["J_nonlinear_feedback_error"] = (f"the series feedback's closed loop did not return to the gait within "
                                             f"{HYBRID_MAX_STEPS} steps ({loop.fell or f'distance {loop.distances[-1]:.1e}'})")
        return out, series
    J_opt, J_lin = costs.get("J_optimal"), costs.get("J_linear")
    if costs.get("J_optimal_verified") and J_opt and costs.get("linear_vs_optimal") is not None and J_lin > J_opt:
        out["feedback_vs_optimal"] = float(loop.cost / J_opt - 1.0)
        out["gain_captured"] = float((J_lin - loop.cost) / (J_lin - J_opt))
    else:
        out["feedback_vs_optimal"] = None
    return out, series


def _hybrid_optimum_dict(system, fb, z_start, xa, J_lin) -> dict:
    """The JSON of ``J_optimal`` on a hybrid orbit: the value, its error bound and whether it is verified, and
    ``linear_vs_optimal``; a state on the orbit costs 0 (ratios null with the reason); an IPOPT failure is reported
    as ``J_optimal_error``."""
    from .control.hybrid_collocation import HYBRID_REL_TOL, certified_hybrid_optimum

    if float(np.linalg.norm(xa)) <= 1e-12 * max(1.0, float(np.linalg.norm(z_start))):
        return {"J_optimal": 0.0, "J_optimal_verified": True, "linear_vs_optimal": None,
                "ratios_note": "the state lies on the orbit: every cost is 0 and their ratios are undefined"}
    try:
        opt = certified_hybrid_optimum(system, fb, z_start)
    except OrbitlibError as exc:
        return {"J_optimal": None, "J_optimal_verified": False, "linear_vs_optimal": None,
                "J_optimal_error": str(exc).splitlines()[0]}
    out = {"J_optimal": opt.value, "J_optimal_bound": opt.bound,
           "optimal_control": {"scheme": "hermite-simpson, one phase per step, free impact times",
                               "steps": opt.steps, "knots_per_step": opt.solution.knots,
                               "terminal_cost": "V_lin at the last impact", "upper_bound": opt.upper}}
    notes = []
    if not opt.bound <= HYBRID_REL_TOL:
        notes.append(f"the error bound {opt.bound:.1e} exceeds {HYBRID_REL_TOL:g} (the meshes or the horizons "
                     "disagree)")
    if J_lin is not None and not opt.value <= J_lin * (1 + max(opt.bound, 1e-12)):
        notes.append(f"J_optimal = {opt.value:.10g} exceeds the feasible J_linear = {J_lin:.10g}")
    out["J_optimal_verified"] = not notes
    if notes:
        out["J_optimal_verified_note"] = "; ".join(notes)
    floor = 1e-14
    ratio = J_lin / opt.value - 1.0 if J_lin is not None and opt.value > floor else None
    if ratio is None:
        out["ratios_note"] = ("J_linear is not available" if J_lin is None else
                              f"J_optimal = {opt.value:.3g} is below the resolution {floor:g}")
    elif notes:
        ratio, out["ratios_note"] = None, "J_optimal is not verified: its ratio to J_linear is not reported"
    elif abs(ratio) <= opt.bound * (1 + abs(ratio)):
        out["ratios_note"] = (f"J_linear / J_optimal - 1 = {ratio:.1e} is within J_optimal's bound {opt.bound:.1e}: "
                              "the linear feedback is optimal to that accuracy")
        ratio = None
    out["linear_vs_optimal"] = ratio
    return out


def _hybrid_export(riccati, series, degree: int, directory) -> tuple[object, dict]:
    """The series feedback across impacts (built here unless the costs built it) as the deployable controller
    ``u = feedback(z)`` that decides the phase across the impact
    (:func:`~orbitlib.synthesis.hybrid_controller.export_hybrid_controller`, checked against Python where gcc is
    found)."""
    import shutil

    from .synthesis.hybrid_controller import export_hybrid_controller
    from .synthesis.hybrid_series import solve_hybrid_series

    series = series or solve_hybrid_series(riccati, degree)
    gcc = shutil.which("gcc") is not None
    orbit = riccati.transverse.orbit
    controller = export_hybrid_controller(directory, series, name=HYBRID_CONTROLLER_NAME, check=gcc,
                                          description=f"{orbit.system.name}: the degree-{series.degree} series "
                                                      f"feedback across impacts, n = {orbit.system.n}, "
                                                      f"m = {orbit.system.m}").as_dict()
    if not gcc:
        controller["check"] = "not run: no C compiler (gcc) on the PATH"
    return series, {"method": "series across impacts", "degree": series.degree,
                    "input": "z, the plant's state (the phase is decided across the impact)",
                    "files": controller["files"], "controller": controller}


def _analyse_hybrid(system, z_guess, period_guess, Q, R, *, name, segments, rtol, progress, progress_file,
                    on_stage, compare_from=None, degree: int = 4, export_dir=None) -> HybridAnalysis:
    """The hybrid stages of :func:`analyse_system` (``HYBRID_STAGES``), the costs and the export."""
    from .core.hybrid import find_hybrid_orbit, poincare_multipliers
    from .core.hybrid_riccati import hybrid_riccati, hybrid_transverse
    from .core.problem import QuadraticCost

    shooting = max(4, segments // 4)
    parts: dict = {"name": name or system.name, "system": system,
                   "settings": {"segments": segments, "shooting_segments": shooting, "rtol": rtol}}
    clock = _StageClock(len(HYBRID_STAGES) + (compare_from is not None) + (export_dir is not None), progress,
                        progress_file or sys.stderr, on_stage)
    try:
        with clock(HYBRID_STAGES[0]):
            parts["orbit"] = find_hybrid_orbit(system, z_guess, period_guess, segments=shooting, rtol=rtol)
        with clock(HYBRID_STAGES[1]):
            parts["poincare_multipliers"] = poincare_multipliers(parts["orbit"], rtol=rtol)
        with clock(HYBRID_STAGES[2]):
            parts["transverse"] = hybrid_transverse(parts["orbit"], QuadraticCost(Q, R), rtol=rtol)
        _check_three_ways(parts["orbit"], parts["poincare_multipliers"], parts["transverse"])
        with clock(HYBRID_STAGES[3]):
            parts["riccati"] = hybrid_riccati(parts["transverse"], rtol=rtol)
        if compare_from is not None:
            with clock("costs"):
                parts["costs"], parts["series"] = _hybrid_costs(system, parts["riccati"], compare_from, degree)
        if export_dir is not None:
            with clock("export"):
                parts["series"], parts["exported"] = _hybrid_export(parts["riccati"], parts.get("series"), degree,
                                                                    export_dir)
    except OrbitlibError as exc:
        exc.partial = _hybrid_as_dict(parts)
        raise
    finally:
        clock.close()
    parts["timings"] = clock.timings()
    return HybridAnalysis(**parts)
