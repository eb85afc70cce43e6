"""The bad-input probe, as tests: each class of unusual input found by a wide probe of the CLI and the API stays fixed.

Classes: outputs that never destroy data; costs that mean something; typed errors for bad arguments. Each CLI case
runs the real command and checks the exit status, the single ``error:`` line and every file it could have touched.
"""

from __future__ import annotations

import functools
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

from orbitlib.errors import OutputFileError
from orbitlib.tools.outputs import OutputFile, check_export_directory

ROOT = Path(__file__).resolve().parents[2]
HOPF = (ROOT / "examples" / "hopf.py").read_text()


def _run(cwd: Path, *args, timeout=120):
    return subprocess.run([sys.executable, "-m", "orbitlib", "analyse", *map(str, args), "--quiet"],
                          capture_output=True, text=True, cwd=cwd, timeout=timeout)


def _error_line(proc) -> str:
    lines = [ln for ln in proc.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    return lines[0]


def _snapshot(folder: Path) -> dict:
    """Every entry of ``folder``: kind, size, content (regular files), link target."""
    out = {}
    for p in sorted(folder.iterdir()):
        st = os.lstat(p)
        entry = (st.st_mode, st.st_ino, st.st_nlink)
        if p.is_symlink():
            entry += (os.readlink(p),)
        elif p.is_file():
            entry += (p.read_bytes(),)
        out[p.name] = entry
    return out


# --- outputs that never destroy data -----------------------------------------------------------------------------

def _special(folder: Path, kind: str) -> str:
    """A target of one unsafe kind in ``folder`` (its name)."""
    if kind == "system-file":
        return "victim.py"
    if kind == "hard-link":
        os.link(folder / "victim.py", folder / "hard.py")
        return "hard.py"
    if kind == "link-to-system-file":
        os.symlink("victim.py", folder / "link.py")
        return "link.py"
    if kind == "fifo":
        os.mkfifo(folder / "fifo")
        return "fifo"
    if kind == "device":
        os.mknod(folder / "null", 0o666 | 0o020000, os.makedev(1, 3))  # a copy of /dev/null
        return "null"
    if kind == "directory":
        (folder / "sub").mkdir()
        return "sub"
    if kind == "empty":
        return ""
    raise AssertionError(kind)


@pytest.mark.parametrize("kind", ["system-file", "hard-link", "link-to-system-file", "fifo", "device", "directory",
                                  "empty"])
def test_an_unsafe_json_target_is_refused_and_nothing_is_touched(tmp_path, kind):
    (tmp_path / "victim.py").write_text(HOPF)
    if kind == "device" and os.geteuid() != 0:
        pytest.skip("making a device node needs root")
    name = _special(tmp_path, kind)
    before = _snapshot(tmp_path)
    proc = _run(tmp_path, "victim.py", "--json", name, timeout=60)
    assert proc.returncode == 2 and "OutputFileError" in _error_line(proc), proc.stderr
    assert _snapshot(tmp_path) == before  # not one file touched, no temporary file left


def test_dev_null_itself_is_refused_untouched(tmp_path):
    (tmp_path / "victim.py").write_text(HOPF)
    st = os.stat("/dev/null")
    proc = _run(tmp_path, "victim.py", "--json", "/dev/null", timeout=60)
    assert proc.returncode == 2 and "character device" in _error_line(proc)
    assert os.stat("/dev/null").st_ino == st.st_ino and Path("/dev/null").is_char_device()


def test_a_symlink_is_written_through_to_its_target(tmp_path):
    (tmp_path / "victim.py").write_text(HOPF)
    (tmp_path / "real.json").write_text("stale")
    os.symlink("real.json", tmp_path / "link.json")
    proc = _run(tmp_path, "victim.py", "--json", "link.json", "--no-timings")
    assert proc.returncode == 0, proc.stderr
    assert os.readlink(tmp_path / "link.json") == "real.json"  # the link stays
    assert json.loads((tmp_path / "real.json").read_text())["status"] == "ok"  # and its target has the result
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.json", "real.json", "victim.py"]


def test_an_unsafe_export_directory_is_refused_before_computing(tmp_path):
    (tmp_path / "victim.py").write_text(HOPF)
    before = _snapshot(tmp_path)
    for target, words in (("victim.py", "not a directory"), ("", "empty"), ("missing/deeper", "does not exist")):
        proc = _run(tmp_path, "victim.py", "--export-feedback", target, timeout=60)
        assert proc.returncode == 2 and "OutputFileError" in _error_line(proc) and words in proc.stderr, proc.stderr
    assert _snapshot(tmp_path) == before


def test_an_export_that_would_overwrite_the_system_file_is_refused(tmp_path):
    (tmp_path / "orbit_feedback.c").write_text(HOPF)
    with pytest.raises(OutputFileError, match="overwrite the system file"):
        check_export_directory(str(tmp_path), inputs=(tmp_path / "orbit_feedback.c",), names=("orbit_feedback.c",))


def test_writability_is_tested_by_creating_the_temporary_file(tmp_path, monkeypatch):
    """``os.access`` says yes to root on a read-only mount: only creating the file tells (simulated here)."""
    def refuse(*args, **kwargs):
        raise PermissionError(13, "Read-only file system")

    monkeypatch.setattr(tempfile, "mkstemp", refuse)
    with pytest.raises(OutputFileError, match="cannot be written"):
        OutputFile(str(tmp_path / "out.json")).check()
    with pytest.raises(OutputFileError, match="cannot be written"):
        check_export_directory(str(tmp_path / "export"))


def test_an_output_keeps_the_mode_of_the_file_it_replaces(tmp_path):
    out = tmp_path / "out.json"
    out.write_text("old")
    os.chmod(out, 0o640)
    target = OutputFile(str(out))
    target.check()
    assert len(list(tmp_path.iterdir())) == 2  # the target and the temporary file
    target.write("new")
    assert out.read_text() == "new" and (os.stat(out).st_mode & 0o777) == 0o640
    assert [p.name for p in tmp_path.iterdir()] == ["out.json"]


# --- costs that mean something -----------------------------------------------------------------------------------

def _costs(tmp_path, source: str, z: str) -> dict:
    (tmp_path / "system.py").write_text(source)
    proc = _run(tmp_path, "system.py", f"--compare-from={z}", "--json", "out.json", "--no-timings", timeout=300)
    assert proc.returncode == 0, proc.stderr
    return json.loads((tmp_path / "out.json").read_text())["costs"]


def test_a_state_on_the_orbit_costs_zero_and_has_no_ratios(tmp_path):
    c = _costs(tmp_path, HOPF, "0.0,1.0")
    assert c["J_linear"] == c["J_optimal"] == c["J_nonlinear_feedback"] == 0.0
    assert c["linear_vs_optimal"] is None and c["feedback_vs_optimal"] is None and "on the orbit" in c["ratios_note"]


def test_zero_weights_give_undefined_ratios_not_minus_one(tmp_path):
    c = _costs(tmp_path, HOPF.replace("Q = [[1.0]]", "Q = [[0.0]]"), "1.2,0.0")
    assert c["linear_vs_optimal"] is None and c["feedback_vs_optimal"] is None
    assert "resolution" in c["ratios_note"] and abs(c["J_linear"]) < 1e-12


def test_a_feedback_far_outside_its_validity_is_not_reported_as_a_cost(tmp_path):
    c = _costs(tmp_path, HOPF, "1000,0")
    assert c["J_nonlinear_feedback"] is None and c["feedback_vs_optimal"] is None
    assert "outside the series' region of validity" in c["J_nonlinear_feedback_error"]
    assert c["nonlinear_feedback"]["relative_hje_residual_at_state"] > 1e3


def test_a_verified_optimum_never_costs_more_than_a_feasible_feedback(tmp_path):
    """A stiff cycle (rate 30): the mesh is refined until it resolves the transient, and the certificate holds."""
    from orbitlib.control.costs import CERTIFICATE_RTOL

    stiff = HOPF.replace("z[0] - z[1] - z[0] * r2", "15 * (1 - r2) * z[0] - z[1]").replace(
        "z[0] + z[1] - z[1] * r2", "15 * (1 - r2) * z[1] + z[0]")
    c = _costs(tmp_path, stiff, "1.2,0.3")
    assert c["optimal_control"]["knots"] > 300  # refined from the CLI's 300
    feasible = min(J for J in (c["J_linear"], c["J_nonlinear_feedback"]) if J is not None)
    assert c["J_optimal_verified"] == (c["J_optimal"] <= feasible * (1 + CERTIFICATE_RTOL) + 1e-12)
    assert c["J_optimal_verified"], c.get("J_optimal_verified_note")


def test_an_optimum_above_a_feasible_cost_is_reported_unverified(monkeypatch, rayleigh):
    """The certificate can fail: a collocation optimum that costs more than the linear feedback (after the one mesh
    refinement) is reported with ``optimal_verified = False`` and the reason."""
    import orbitlib as ol
    from types import SimpleNamespace

    from orbitlib.control import costs
    from orbitlib.control.collocation import OCPSettings
    from orbitlib.control.plant import Plant

    problem = rayleigh["problem"]
    ric = ol.solve_periodic_riccati(rayleigh["lin"].periodic_lq())
    plant = Plant.from_transverse(problem)
    s0 = np.array([0.3, 0.05])  # the plant of the transverse system: its state is x
    J_lin = costs.converged_linear_cost(plant, ric, s0).cost
    calls = []

    def too_high(plant, riccati, s0, settings):
        calls.append(settings.knots)
        return SimpleNamespace(best=SimpleNamespace(cost=J_lin * 1.01), verified=True)

    monkeypatch.setattr(costs, "optimal_cost", too_high)
    cmp = costs.compare_costs(plant, ric, s0, settings=OCPSettings(knots=200, screen_scheme=None))
    assert calls == [200, 400]  # refined once
    assert cmp.optimal_verified is False and "exceeds the cost" in cmp.notes["verified"]
    assert cmp.as_dict()["J_optimal_verified_note"] == cmp.notes["verified"]


# --- Ctrl-C from the first instant, and a system file that exits --------------------------------------------------

def _cpu_seconds_of(code: str) -> float:
    """CPU seconds of ``python -c code`` up to its end, in a fresh interpreter (the second of two runs, so that
    compiling the bytecode does not count)."""
    code += "; import os; t = os.times(); print(t.user + t.system)"
    runs = [float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                                 timeout=120).stdout) for _ in range(2)]
    return runs[-1]


@functools.cache
def _start_up_and_imports() -> tuple[float, float]:
    """CPU seconds of the interpreter's start-up and of ``import orbitlib.cli`` on this machine (0.04 s and 0.3-0.5 s
    with compiled bytecode, 1 s without)."""
    return _cpu_seconds_of("pass"), _cpu_seconds_of("import orbitlib.cli")


@pytest.mark.parametrize("fraction", [0.3, 0.55, 0.8])
def test_ctrl_c_during_the_imports_prints_one_line_and_exits_130(tmp_path, fraction):
    """Ctrl-C while numpy, scipy and CasADi are imported: one line, status 130. The instants lie at fractions of the
    imports measured on this machine, between the interpreter's own start-up (before which no code of the package
    runs) and the end of the imports: fixed instants fell past the whole run where the bytecode is compiled and the
    disk cache warm (the HOPF run then takes 0.8 s of CPU, and a signal in the interpreter's teardown meets the
    default handler). They are measured in the process's own CPU time, so a loaded machine does not move them."""
    import signal

    from processes import wait_for_cpu_seconds

    start_up, imports = _start_up_and_imports()
    if imports - start_up < 0.05:
        pytest.skip(f"the imports take {imports - start_up:.3f} s of CPU here: too short to place an instant in")
    cpu_seconds = start_up + fraction * (imports - start_up)

    (tmp_path / "victim.py").write_text(HOPF)
    proc = subprocess.Popen([sys.executable, "-m", "orbitlib", "analyse", "victim.py", "--quiet"], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    wait_for_cpu_seconds(proc.pid, cpu_seconds)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert proc.returncode == 130 and len(lines) == 1 and lines[0].startswith("error: interrupted"), err


@pytest.mark.parametrize("body, words", [("import sys\nsys.exit(0)\n", "sys.exit(0)"),
                                         ("import sys\nsys.exit(3)\n", "sys.exit(3)"),
                                         ("raise KeyboardInterrupt\n", "raised KeyboardInterrupt itself")])
def test_a_system_file_that_exits_is_a_system_file_error(tmp_path, body, words):
    (tmp_path / "bad.py").write_text(body)
    proc = _run(tmp_path, "bad.py", timeout=60)
    assert proc.returncode == 2 and "SystemFileError" in _error_line(proc) and words in proc.stderr


# --- options -------------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("value", ["1,,2", ",1", "1,", "1, ,2"])
def test_a_list_with_empty_items_is_refused(tmp_path, value):
    (tmp_path / "victim.py").write_text(HOPF)
    proc = _run(tmp_path, "victim.py", f"--continuation={value}", timeout=60)
    assert proc.returncode == 2 and "no empty items" in _error_line(proc)


@pytest.mark.parametrize("energy", ["-50", "1e6"])
def test_an_energy_beyond_the_family_is_partial_not_ok(tmp_path, energy):
    (tmp_path / "victim.py").write_text(HOPF)
    proc = _run(tmp_path, "victim.py", f"--continuation={energy}", "--time-budget", "3", "--json", "out.json",
                timeout=120)
    assert proc.returncode == 0, proc.stderr
    res = json.loads((tmp_path / "out.json").read_text())
    (c,) = res["continuation"]["circles"]
    assert res["status"] == "partial" and c["tau"] is None and "beyond the family's reach" in c["error"]


# --- every public function checks its arguments ------------------------------------------------------------------

@pytest.fixture(scope="module")
def hopf_objects():
    import orbitlib as ol

    system = ol.ControlSystem(lambda z: [z[0] - z[1] - z[0] * (z[0] ** 2 + z[1] ** 2),
                                         z[0] + z[1] - z[1] * (z[0] ** 2 + z[1] ** 2)],
                              lambda z: [[0.0], [1.0]], 2, 1, "Hopf")
    orbit = ol.find_periodic_orbit(system, [1.0, 0.0], 6.3)
    frame = ol.hale_frame(orbit)
    problem = ol.OrbitalProblem(ol.transverse_system(system, frame), ol.QuadraticCost([[1.0]], [[1.0]]))
    ham = ol.hamiltonian_system(problem)
    lin = ol.linearize(ham)
    ric = ol.solve_periodic_riccati(lin.periodic_lq())
    return {"system": system, "orbit": orbit, "frame": frame, "problem": problem, "ham": ham, "lin": lin, "ric": ric}


def _api_cases():
    import orbitlib as ol
    from orbitlib.control.simulate import simulate_state_feedback
    from orbitlib.synthesis.continuation import invariant_circle
    from orbitlib.synthesis.series import solve_series

    u0 = lambda x: [0.0]  # noqa: E731
    return [
        ("monodromy(None)", lambda o: ol.monodromy(None), ol.InvalidSettingsError, "lin must be"),
        ("monodromy(segments=0)", lambda o: ol.monodromy(o["lin"], segments=0), ol.InvalidSettingsError, "segments"),
        ("hale_frame(None)", lambda o: ol.hale_frame(None), ol.InvalidSettingsError, "orbit must be"),
        ("hale_frame(samples=-5)", lambda o: ol.hale_frame(o["orbit"], samples=-5), ol.InvalidSettingsError,
         "samples"),
        ("check_hypotheses('x')", lambda o: ol.check_hypotheses("x"), ol.InvalidSettingsError, "PeriodicLQ"),
        ("to_x([nan, 0])", lambda o: o["frame"].to_x([np.nan, 0.0]), ol.InvalidSettingsError, "finite"),
        ("to_x(3 entries)", lambda o: o["frame"].to_x([1.0, 0.0, 0.0]), ol.InvalidSettingsError, "2 entries"),
        ("find_periodic_orbit(segments=0)", lambda o: ol.find_periodic_orbit(o["system"], [1, 0], 6.3, segments=0),
         ol.InvalidSettingsError, "segments"),
        ("find_periodic_orbit(tol=nan)", lambda o: ol.find_periodic_orbit(o["system"], [1, 0], 6.3, tol=np.nan),
         ol.InvalidSettingsError, "tol"),
        ("find_periodic_orbit(tol=-1)", lambda o: ol.find_periodic_orbit(o["system"], [1, 0], 6.3, tol=-1.0),
         ol.InvalidSettingsError, "tol"),
        ("find_periodic_orbit(rtol=0)", lambda o: ol.find_periodic_orbit(o["system"], [1, 0], 6.3, rtol=0.0),
         ol.InvalidSettingsError, "rtol"),
        ("find_periodic_orbit(transient_periods=-1)",
         lambda o: ol.find_periodic_orbit(o["system"], [1, 0], 6.3, transient_periods=-1),
         ol.InvalidSettingsError, "transient_periods"),
        ("find_periodic_orbit(period_guess=True)", lambda o: ol.find_periodic_orbit(o["system"], [1, 0], True),
         ol.InvalidSettingsError, "period_guess"),
        ("find_periodic_orbit(NaN condition)",
         lambda o: ol.find_periodic_orbit(o["system"], [1, 0], 6.3, condition=lambda z: 0 * z[0] + np.nan),
         ol.InvalidSettingsError, "condition"),
        ("orbit_from_function(NaN samples)",
         lambda o: ol.orbit_from_function(o["system"], lambda t: [np.nan, 0.0], 6.3), ol.InvalidSystemError,
         "finite"),
        ("simulate_state_feedback(horizon=nan)",
         lambda o: simulate_state_feedback(o["problem"], u0, [0.0, 0.1], np.nan), ol.InvalidSettingsError,
         "horizon"),
        ("simulate_state_feedback(horizon=-1)",
         lambda o: simulate_state_feedback(o["problem"], u0, [0.0, 0.1], -1.0), ol.InvalidSettingsError, "horizon"),
        ("simulate_state_feedback(wrong feedback shape)",
         lambda o: simulate_state_feedback(o["problem"], lambda x: [0.0, 1.0], [0.0, 0.1], 1.0),
         ol.InvalidSettingsError, "1 finite inputs"),
        ("simulate_state_feedback(through the centre)",
         lambda o: simulate_state_feedback(o["problem"], u0, [0.0, 1.2], 1.0), ol.OutsideTubeError, "tube"),
        ("invariant_circle(inf)", lambda o: invariant_circle(o["ham"], np.inf), ol.InvalidSettingsError, "finite"),
        ("solve_series(other weights)",
         lambda o: solve_series(o["problem"].with_cost(Q=[[5.0]]), o["ric"], degree=3), ol.SeriesInputError,
         "another problem"),
    ]


@pytest.mark.parametrize("label", [c[0] for c in _api_cases()])
def test_a_bad_argument_gets_a_typed_error(hopf_objects, label):
    _, call, error, words = next(c for c in _api_cases() if c[0] == label)
    with pytest.raises(error, match=words):
        call(hopf_objects)


# --- the textbook systems: relaxation oscillations, periods far off --------------------------------------------------

def _vdp(mu: float):
    import orbitlib as ol

    return ol.ControlSystem(lambda z: [z[1], mu * (1 - z[0] ** 2) * z[1] - z[0]], lambda z: [[0.0], [1.0]], 2, 1,
                            f"Van der Pol mu = {mu:g}")


def _scipy_period_and_multiplier(mu: float):
    """An independent reference: Radau (scipy) with event location over settled returns to ``z2 = 0`` (``z1 > 0``),
    and the Floquet multiplier ``exp(int div f dt) = exp(int mu (1 - z1^2) dt)`` (Liouville) over the last period."""
    from scipy.integrate import solve_ivp

    def rhs(t, y):
        return [y[1], mu * (1 - y[0] ** 2) * y[1] - y[0], mu * (1 - y[0] ** 2)]

    def jac(t, y):
        return [[0.0, 1.0, 0.0], [-2 * mu * y[0] * y[1] - 1.0, mu * (1 - y[0] ** 2), 0.0], [-2 * mu * y[0], 0.0, 0.0]]

    def crossing(t, y):
        return y[1]
    crossing.direction = -1.0
    # four periods: the cycle attracts by exp(-35) or more per period, so the last two returns are on it
    sol = solve_ivp(rhs, [0, 4 * (3 + 1.6 * mu)], [2.0, 0.0, 0.0], method="Radau", rtol=1e-12, atol=1e-12,
                    events=crossing, jac=jac)
    t_ev, y_ev = sol.t_events[0], sol.y_events[0]
    return float(t_ev[-1] - t_ev[-2]), float(np.exp(y_ev[-1][2] - y_ev[-2][2]))


@functools.lru_cache(maxsize=None)
def _vdp_orbit(mu: float, period_guess: float):
    import orbitlib as ol

    return ol.find_periodic_orbit(_vdp(mu), [2.0, 0.0], period_guess)


@pytest.mark.parametrize("mu, period_guess", [(3.0, 9.0), (5.0, 11.5), (10.0, 19.0)])
def test_van_der_pol_relaxation_oscillations_are_found(mu, period_guess):
    """Van der Pol up to mu = 10: the period and the Floquet multiplier against scipy's Radau and Liouville's formula
    (a guess that shooting closes: the orbit's sampling with its fast and slow parts is what is tested)."""
    orbit = _vdp_orbit(mu, period_guess)
    T_ref, mult_ref = _scipy_period_and_multiplier(mu)
    assert abs(orbit.period - T_ref) < 1e-8 * T_ref
    mult = orbit.floquet_multipliers[1].real
    assert abs(np.log(mult) - np.log(mult_ref)) < 1e-6 * abs(np.log(mult_ref))  # multipliers down to 1e-136
    assert abs(orbit.floquet_multipliers[0] - 1) < 1e-6
    assert orbit.interpolation_error < 1e-8


@pytest.mark.parametrize("mu, period_guess", [(5.0, 11.5), (10.0, 19.0)])
def test_van_der_pol_relaxation_periodic_riccati_is_resolved(mu, period_guess):
    """mu = 5 and 10: the whole linear analysis. The closed-form planar frame; the monodromy with its certificates
    (segments short enough for the fast part: 32 do not finish at mu = 10); the periodic Riccati equation on the
    nodes of the warp (its sharp corners resolved: 8447 equally spaced nodes leave a residual of 5e-4 at mu = 10),
    residual below 1e-9. Against an independent reference: the Riccati ODE integrated backward over whole periods
    from P(T) = 0 (no interpolation, no warp), at its own nodes; and the closed loop's multiplier is the stable one
    of M_Ham."""
    import orbitlib as ol
    from orbitlib.core.riccati import solve_periodic_riccati_backward
    from orbitlib.core.warp import WarpedInterpolant

    system = _vdp(mu)
    frame = ol.hale_frame(_vdp_orbit(mu, period_guess))
    assert frame.orthonormality_error < 1e-14
    tsys = ol.transverse_system(system, frame)
    lin = ol.linearize(ol.hamiltonian_system(ol.OrbitalProblem(tsys, ol.QuadraticCost([[1.0]], [[1.0]]))))
    mono = ol.monodromy(lin)
    if mu == 10.0:
        assert mono.segments > 32
    lq = lin.periodic_lq()
    sol = ol.solve_periodic_riccati(lq)
    assert isinstance(sol.interpolant, WarpedInterpolant) and sol.residual < 1e-9
    assert sol.warp.centres.size == 2  # one kernel on each of the two fast parts (the orbit is symmetric)
    t_dense = np.linspace(0.0, sol.period, 100001)[:-1]
    assert abs(sol.trace_stats()[2] - np.mean(np.trace(sol(t_dense), axis1=1, axis2=2))) < 1e-10
    ref = solve_periodic_riccati_backward(lq, samples=129)
    t = ref.nodes
    assert np.max(np.abs(sol(t) - ref.P_nodes)) < 1e-7 * np.max(np.abs(ref.P_nodes))
    log_stable = np.log(sol.multipliers.stable[0].real)
    assert abs(np.log(sol.closed_loop_multipliers[0].real) - log_stable) < 1e-6 * abs(log_stable)
    assert abs(np.log(mono.multipliers.stable[0].real) - log_stable) < 1e-6 * abs(log_stable)


def _hopf_f(z):
    r2 = z[0] ** 2 + z[1] ** 2
    return [z[0] - z[1] - z[0] * r2, z[0] + z[1] - z[1] * r2]


#: At a pole that lies on the orbit, whether the sample nearest it evaluates to a huge g(z) ("nearly singular") or to
#: an infinite one ("not finite") is a rounding accident: the unit circle's sample at phase pi has z1 = -1 to the last
#: bit or not, depending on the orbit's Newton path (seen to flip when the shooting's period column moved by 5e-12).
#: Either message names the state and the phase.
_AT_THE_POLE = "(?:nearly singular|not finite)"


@pytest.mark.parametrize("f, g, words", [
    (lambda z: [_hopf_f(z)[0] * (z[0] + 0.5) ** 0.5, _hopf_f(z)[1]], lambda z: [[0.0], [1.0]],
     r"f\(z\) is not finite at z = \[-0\.5"),
    (_hopf_f, lambda z: [[0.0], [1 / z[1]]], rf"g\(z\) is {_AT_THE_POLE} at z = \[ ?1\.0+e\+00"),
    (_hopf_f, lambda z: [[0.0], [1 / (z[0] + 1)]], rf"g\(z\) is {_AT_THE_POLE} at z = \[-1\.0+e\+00"),
    (_hopf_f, lambda z: [[0.0], [ca_log(z[0] + 0.9)]], r"g\(z\) is not finite at z = \[-0\.9\d* +[-0-9.e+]+\] on the orbit"),
])
def test_a_model_singular_on_the_orbit_is_named_with_the_state(f, g, words):
    """f undefined where the orbit passes (z1 < -0.5), g with a pole on the orbit (at z2 = 0, at z1 = -1) or undefined
    on part of it (log(z1 + 0.9)): an
    InvalidSystemError naming the state where the model breaks, not an equilibrium, a CVODES failure or a cost error."""
    import orbitlib as ol

    with pytest.raises(ol.InvalidSystemError, match=words):
        ol.find_periodic_orbit(ol.ControlSystem(f, g, 2, 1), [1.0, 0.0], 6.3)


def test_a_pole_in_one_input_column_is_found_at_its_state():
    """m = 2, the pole in the second column only (at z1 = -1): the state named is the pole's, whatever the layout of
    the evaluated input matrices."""
    import orbitlib as ol

    g = lambda z: [[0.0, 0.0], [1.0, 1 / (z[0] + 1)]]  # noqa: E731
    with pytest.raises(ol.InvalidSystemError, match=rf"{_AT_THE_POLE} at z = \[-1\.0+e\+00 .*phase x0 = 3\.14159"):
        ol.find_periodic_orbit(ol.ControlSystem(_hopf_f, g, 2, 2), [1.0, 0.0], 6.3)


def ca_log(x):
    import casadi as ca

    return ca.log(x)


@pytest.mark.parametrize("factor", [0.5, 1e4 / 6.283185307179586])
def test_a_period_guess_far_off_is_corrected_by_the_flow(factor):
    """A period guess of 0.5 T or 1e4 on an attracting cycle: the flow's own return time finds the orbit, and says so."""
    import orbitlib as ol

    hopf = ol.ControlSystem(lambda z: [z[0] - z[1] - z[0] * (z[0] ** 2 + z[1] ** 2),
                                       z[0] + z[1] - z[1] * (z[0] ** 2 + z[1] ** 2)], lambda z: [[0.0], [1.0]], 2, 1)
    orbit = ol.find_periodic_orbit(hopf, [1.0, 0.0], factor * 2 * np.pi)
    assert abs(orbit.period - 2 * np.pi) < 1e-10 and "return time" in orbit.cover_note


@pytest.mark.parametrize("Q, R", [("1e12", "1e-12"), ("1e12", "1.0")])
def test_weights_over_many_decades_are_refused_naming_their_scale(tmp_path, Q, R):
    (tmp_path / "w.py").write_text(HOPF.replace("Q = [[1.0]]", f"Q = [[{Q}]]").replace("R = [[1.0]]", f"R = [[{R}]]"))
    proc = _run(tmp_path, "w.py", timeout=120)
    assert proc.returncode == 2 and "InvalidCostError" in _error_line(proc) and "weights' scale" in proc.stderr


def test_weights_scaled_together_give_the_same_feedback(hopf_objects):
    """Scaling Q and R by the same factor (1e6) scales P and leaves the gain: the weights' ratio is what matters."""
    import orbitlib as ol

    lq = hopf_objects["lin"].periodic_lq()
    scaled = ol.linearize(ol.hamiltonian_system(hopf_objects["problem"].with_cost(Q=[[1e6]], R=[[1e6]])))
    P1, P2 = hopf_objects["ric"], ol.solve_periodic_riccati(scaled.periodic_lq())
    assert abs(lq.hamiltonian_rate() - scaled.periodic_lq().hamiltonian_rate()) < 1e-9 * lq.hamiltonian_rate()
    assert np.allclose(P2(0.7), 1e6 * P1(0.7), rtol=1e-8) and np.allclose(P2.gain(0.7), P1.gain(0.7), rtol=1e-8)


def test_a_feedback_cost_runs_until_its_tail_is_negligible_or_says_it_is_truncated(monkeypatch, rayleigh):
    """The given feedback (here the linear one, as a numpy state feedback) runs past a short first horizon until the
    cost still to come is negligible, so it equals the converged linear cost; with no doublings allowed the truncated
    cost carries a note, is lower than the converged one, no longer bounds the optimum and has no ratio."""
    import orbitlib as ol
    from types import SimpleNamespace

    from orbitlib.control import costs
    from orbitlib.control.collocation import OCPSettings
    from orbitlib.control.plant import Plant

    problem = rayleigh["problem"]
    ric = ol.solve_periodic_riccati(rayleigh["lin"].periodic_lq())
    plant = Plant.from_transverse(problem)
    s0 = np.array([0.3, 0.05])
    J_lin = costs.converged_linear_cost(plant, ric, s0).cost
    R = np.asarray(problem.cost.R, dtype=float)

    def linear(x):
        ga = problem.system.input_matrix(x)[1:]
        return -0.5 * np.linalg.solve(R, ga.T @ ric(x[0]) @ x[1:])

    monkeypatch.setattr(costs, "optimal_cost",
                        lambda *a: SimpleNamespace(best=SimpleNamespace(cost=J_lin * (1 - 1e-7)), verified=True))
    first = 1.0
    full = costs.compare_costs(plant, ric, s0, settings=OCPSettings(knots=200, screen_scheme=None), feedback=linear,
                               feedback_horizon=first)
    assert "J_feedback" not in full.notes and abs(full.J_feedback / J_lin - 1) < 1e-6
    monkeypatch.setattr(costs, "FEEDBACK_HORIZON_DOUBLINGS", 0)
    cut = costs.compare_costs(plant, ric, s0, settings=OCPSettings(knots=200, screen_scheme=None), feedback=linear,
                              feedback_horizon=first)
    assert "understates" in cut.notes["J_feedback"] and cut.J_feedback < J_lin * (1 - 1e-3)
    assert cut.optimal_verified  # the optimum above a truncated cost is no discretization error
    assert cut.feedback_vs_optimal is None and full.feedback_vs_optimal is not None
    assert cut.as_dict()["J_nonlinear_feedback_note"] == cut.notes["J_feedback"]


def test_a_failed_continuation_keeps_the_cost_so_far_with_its_note(monkeypatch, rayleigh):
    """The feedback's loop is continued from its last state; when that continuation fails (here: it leaves the tube),
    the cost of the first horizon is kept, with a note that says why it stops there, and it has no ratio."""
    import orbitlib as ol
    from types import SimpleNamespace

    from orbitlib.control import costs
    from orbitlib.control.collocation import OCPSettings
    from orbitlib.control.plant import Plant
    from orbitlib.errors import OutsideTubeError

    problem = rayleigh["problem"]
    ric = ol.solve_periodic_riccati(rayleigh["lin"].periodic_lq())
    plant = Plant.from_transverse(problem)
    s0 = np.array([0.3, 0.05])
    R = np.asarray(problem.cost.R, dtype=float)
    linear = lambda x: -0.5 * np.linalg.solve(R, problem.system.input_matrix(x)[1:].T @ ric(x[0]) @ x[1:])  # noqa
    original, calls = costs.simulate_state_feedback, []

    def fails_second(*args, **kwargs):
        calls.append(1)
        if len(calls) > 1:
            raise OutsideTubeError("the state left the tube")
        return original(*args, **kwargs)

    monkeypatch.setattr(costs, "simulate_state_feedback", fails_second)
    monkeypatch.setattr(costs, "optimal_cost", lambda *a: SimpleNamespace(best=SimpleNamespace(cost=1.0), verified=True))
    first = original(problem, linear, s0, 1.0).cost
    cmp = costs.compare_costs(plant, ric, s0, settings=OCPSettings(knots=200, screen_scheme=None), feedback=linear,
                              feedback_horizon=1.0)
    assert len(calls) == 2 and cmp.J_feedback == first and "J_feedback" not in cmp.errors
    assert "continuing the loop failed" in cmp.notes["J_feedback"] and "left the tube" in cmp.notes["J_feedback"]
    assert cmp.feedback_vs_optimal is None
