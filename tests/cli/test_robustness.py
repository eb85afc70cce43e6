"""Every answer is right (with its own certificate) or a clear, typed refusal: unusual inputs to the CLI and the API.

The CLI cases run the real command in a subprocess and check the exit status, the single ``error:`` line, a time
bound (a hang fails by timeout) and the files left behind.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import orbitlib as ol
from orbitlib.core.riccati import PeriodicLQ
from perturbation import assert_tolerance_above_noise, spread_under_perturbation
from processes import wait_for_cpu_seconds

ROOT = Path(__file__).resolve().parents[2]
HOPF = (ROOT / "examples" / "hopf.py").read_text()


def _hopf(a: float, radial: bool = False) -> str:
    """``r' = a r (1 - r^2)``, ``theta' = 1``: the unit circle with Floquet multiplier ``exp(-4 pi a)``."""
    g = "[[z[0] / (z[0] ** 2 + z[1] ** 2) ** 0.5], [z[1] / (z[0] ** 2 + z[1] ** 2) ** 0.5]]" if radial else "[[0], [1]]"
    return textwrap.dedent(f"""
        name = "Hopf a = {a}"
        n, m = 2, 1
        def f(z):
            r2 = z[0] ** 2 + z[1] ** 2
            return [{a} * (1 - r2) * z[0] - z[1], {a} * (1 - r2) * z[1] + z[0]]
        def g(z):
            return {g}
        Q = [[1.0]]
        R = [[1.0]]
        z_guess = [1.0, 0.0]
        period_guess = 6.3
        """)


def _cli(tmp_path, source, *args, timeout=120, json_name="out.json"):
    path = tmp_path / "system.py"
    path.write_text(source)
    out = tmp_path / json_name
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "orbitlib", "analyse", str(path), "--json", str(out), "--quiet",
                           *args], capture_output=True, text=True, cwd=ROOT, timeout=timeout)
    return proc, out, time.perf_counter() - t0


def _one_error_line(proc) -> str:
    lines = [ln for ln in proc.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:"), proc.stderr
    assert "Traceback" not in proc.stderr
    return lines[0]


def _strict_json(path: Path) -> dict:
    def refuse(name):
        raise AssertionError(f"non-strict JSON constant {name}")
    return json.loads(path.read_text(), parse_constant=refuse)


# --- 1. strongly attracting / repelling cycles: multipliers over ~54 decades -------------------------------------

@pytest.mark.parametrize("a", [5.0, -5.0], ids=["attracting", "repelling"])
def test_strong_cycles_give_certified_reciprocal_multipliers(tmp_path, a):
    proc, out, _ = _cli(tmp_path, _hopf(a))
    assert proc.returncode == 0, proc.stderr
    res = _strict_json(out)
    floquet = np.array(res["floquet_multipliers"], dtype=float)
    expected = math.exp(-4 * math.pi * a)  # closed form: the linearization of r' = a r (1 - r^2) is -2a
    # the shooting's variational equation (CVODES, rtol 1e-12) over a log-growth of 63 bounds the accuracy to ~1e-8
    assert abs(floquet[0] - 1) < 1e-7 and abs(floquet[1] / expected - 1) < 1e-7
    lu, ls = res["hamiltonian_multipliers_log10_abs"]
    assert lu > 27 and abs(10 ** (lu + ls) - 1) <= 1e-8  # the pair multiplies to 1 (in log form)
    # an independent value: the stable multiplier is the closed-loop multiplier of the PRE feedback, exp(int A - Rbar P)
    cl = res["riccati"]["closed_loop_multipliers"][0]
    assert abs(math.log10(cl) - ls) < 1e-8 * abs(ls)
    assert res["symplecticity_error"] < 1e-8 and res["monodromy"]["reciprocal_pair"]["value"] <= 1e-8


def test_strong_cycle_with_radial_input_matches_the_closed_form_of_M_Ham():
    """With ``g`` radial, ``Ham`` is constant in Hale's frame: ``lambda = exp(+-T sqrt(A^2 + Rbar Q))``."""
    ns: dict = {}
    exec(_hopf(5.0, radial=True), ns)
    system = ol.ControlSystem(ns["f"], ns["g"], 2, 1)
    orbit = ol.find_periodic_orbit(system, [1.0, 0.0], 6.3)
    problem = ol.OrbitalProblem(ol.transverse_system(system, ol.hale_frame(orbit)), ol.QuadraticCost([[1.0]], [[1.0]]))
    mono = ol.monodromy(ol.linearize(ol.hamiltonian_system(problem)))
    rate = math.sqrt(10.0 ** 2 + 0.5 * 1.0) * 2 * math.pi  # A = -2a, Rbar = ga^2 / (2R) = 1/2, Q = 1
    lu, ls = mono.multipliers.spectrum.log_modulus
    assert abs(lu / rate - 1) < 1e-9 and abs(ls / rate + 1) < 1e-9
    assert mono.multipliers.reciprocal_pair_error < 1e-8
    assert abs(mono.multipliers.stable_direct[0] / math.exp(-rate) - 1) < 2e-8  # measured spread 1.4e-9


def test_the_periodic_qr_keeps_the_small_eigenvalue_that_slycot_lost():
    """A 2x2 product of 64 factors with eigenvalues 2.3e12 and 4.3e-13 (the case the issue measured)."""
    from orbitlib.core.periodic_qr import product_eigenvalues

    rng = np.random.default_rng(3)
    logs = np.log([2.3e12, 4.3e-13])
    Qs = [np.linalg.qr(rng.normal(size=(2, 2)))[0] for _ in range(64)]
    Qs.append(Qs[0])
    F = [Qs[j + 1] @ np.array([[math.exp(logs[0] / 64), rng.normal()], [0, math.exp(logs[1] / 64)]]) @ Qs[j].T
         for j in range(64)]
    sp = product_eigenvalues(np.stack(F))
    # the log-moduli +-28.5 carry ~1e-12 of rounding from their 64 terms (measured 2.1e-12 over 40 draws of 1e-14
    # perturbations of the factors); the determinant certificate is relative to the size of those sums
    spread = spread_under_perturbation(lambda f: np.r_[product_eigenvalues(f).log_modulus,
                                                       product_eigenvalues(f).determinant_error], (np.stack(F),))
    assert_tolerance_above_noise(3e-11, spread.absolute, what="log-moduli")
    assert np.allclose(sp.log_modulus, logs, rtol=0, atol=3e-11)
    assert sp.determinant_error < 1e-12  # relative: measured <= 2.7e-14 over 40 draws (was 1.5e-12 absolute)


# --- 2. a period guess near a multiple of the period ---------------------------------------------------------------

@pytest.mark.parametrize("factor", [2, 3, 6])
def test_a_multiple_cover_returns_the_prime_period_and_says_so(factor, rayleigh):
    from orbitlib import examples

    orbit = ol.find_periodic_orbit(examples.rayleigh_system(), [0.0, 1.2], 6.6 * factor)
    assert abs(orbit.period - rayleigh["orbit"].period) < 1e-9
    assert f"{factor}-fold cover" in orbit.cover_note
    assert abs(orbit.floquet_multipliers[1] / rayleigh["orbit"].floquet_multipliers[1] - 1) < 1e-6


@pytest.mark.parametrize("guess", [0.5, 1e4])
def test_far_period_guesses_end_in_a_typed_error_or_the_orbit(guess, rayleigh):
    from orbitlib import examples

    try:
        orbit = ol.find_periodic_orbit(examples.rayleigh_system(), [0.0, 1.2], guess)
    except ol.OrbitlibError as exc:
        assert isinstance(exc, (ol.OrbitNotClosedError, ol.OrbitIsEquilibriumError))
    else:
        assert abs(orbit.period - rayleigh["orbit"].period) < 1e-9


@pytest.mark.parametrize("guess, k", [(50.0, 8), (100.0, 15)])
def test_a_high_cover_is_recognised(guess, k, rayleigh):
    """A guess of ~k periods converges to the k-fold cover; the prime orbit comes back. k = 15: the dense sampling
    resolves the first return only to a step, so T / t_return is not near an integer; k = 8 = segments: all the
    shooting nodes coincide (they alias the cover), which is not a period that shrank to a fixed point."""
    from orbitlib import examples

    orbit = ol.find_periodic_orbit(examples.rayleigh_system(), [0.0, 1.2], guess)
    assert abs(orbit.period - rayleigh["orbit"].period) < 1e-9
    assert f"{k}-fold cover" in orbit.cover_note


def test_cli_reports_the_cover(tmp_path):
    proc, out, _ = _cli(tmp_path, HOPF.replace("period_guess = 6.3", "period_guess = 12.6"))
    assert proc.returncode == 0, proc.stderr
    res = _strict_json(out)
    assert abs(res["period"] - 2 * math.pi) < 1e-9 and "2-fold cover" in res["orbit_note"]


# --- 3. non-isolated orbits --------------------------------------------------------------------------------------

HARMONIC = textwrap.dedent("""
    n, m = 2, 1
    def f(z):
        return [z[1], -z[0]]
    def g(z):
        return [[0], [1]]
    Q = [[1.0]]
    R = [[1.0]]
    z_guess = [1.0, 0.0]
    period_guess = 6.3
    """)


def test_a_conservative_system_is_refused_quickly_with_the_remedy(tmp_path):
    proc, out, seconds = _cli(tmp_path, HARMONIC, timeout=60)
    assert proc.returncode == 2 and seconds < 30
    line = _one_error_line(proc)
    assert "NonIsolatedOrbitError" in line and "condition=" in line and "orbit_from_function" in line
    assert not out.exists() or _strict_json(out)["status"] == "error"  # never a file that looks like a success


def test_a_condition_selects_one_orbit_of_the_family():
    system = ol.ControlSystem(lambda z: [z[1], -z[0]], lambda z: [[0.0], [1.0]], 2, 1)
    orbit = ol.find_periodic_orbit(system, [1.5, 0.0], 6.0, condition=lambda z: 0.5 * (z[0] ** 2 + z[1] ** 2) - 1)
    assert abs(orbit.period - 2 * math.pi) < 1e-10
    radius = np.hypot(*orbit.gamma(np.linspace(0, orbit.period, 17)).T)
    assert np.allclose(radius, math.sqrt(2), atol=1e-10)
    with pytest.raises(ol.NonIsolatedOrbitError, match="condition="):
        ol.find_periodic_orbit(system, [1.5, 0.0], 6.0)


# --- 4. hangs and Ctrl-C -------------------------------------------------------------------------------------------

def test_an_infinite_energy_is_refused_at_once(tmp_path):
    proc, out, seconds = _cli(tmp_path, HOPF, "--continuation", "inf", timeout=60)
    assert proc.returncode == 2 and seconds < 20 and "finite" in _one_error_line(proc) and not out.exists()


def test_a_far_energy_is_bounded_by_the_time_budget(tmp_path):
    proc, out, seconds = _cli(tmp_path, HOPF, "--continuation", "1000", "--time-budget", "5", timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert seconds < 60
    res = _strict_json(out)
    (c,) = res["continuation"]["circles"]
    assert c["tau"] is None and "beyond the family's reach" in c["error"] and res["status"] == "partial"


def test_ctrl_c_ends_any_stage_with_status_130_and_no_result(tmp_path):
    path = tmp_path / "system.py"
    path.write_text((ROOT / "examples" / "rayleigh.py").read_text())
    out = tmp_path / "out.json"
    out.write_text('{"status": "ok"}')  # an earlier run's result must not survive
    proc = subprocess.Popen([sys.executable, "-m", "orbitlib", "analyse", str(path), "--json", str(out), "--quiet",
                             "--continuation", "0.5,1,2"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=ROOT, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    wait_for_cpu_seconds(proc.pid, 6.0)  # well inside the continuation, however loaded the machine is
    t0 = time.perf_counter()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130 and time.perf_counter() - t0 < 5
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: interrupted") and "continuation" in lines[0]
    res = _strict_json(out)  # the earlier result is replaced by the error record, and no temporary file is left
    assert res["status"] == "error" and "interrupted" in res["error"] and not list(tmp_path.glob(".out.json*"))


def test_ctrl_c_inside_casadi_reaches_the_library_caller():
    """CVODES turns the interrupt into a failed step; interruptible() turns it back into KeyboardInterrupt."""
    code = textwrap.dedent("""
        import os, signal, threading, casadi as ca
        from orbitlib.tools.interrupt import interruptible
        x = ca.SX.sym("x", 2)
        integ = ca.integrator("i", "cvodes", {"x": x, "ode": ca.vertcat(x[1], -x[0] + 1e3 * (1 - x[0] ** 2) * x[1])},
                              0, 1e9, {"max_num_steps": 10 ** 9})
        threading.Timer(1.0, lambda: os.kill(os.getpid(), signal.SIGINT)).start()
        try:
            with interruptible():
                integ(x0=[2, 0])
        except KeyboardInterrupt:
            print("KeyboardInterrupt")
        """)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                          preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    assert proc.stdout.strip() == "KeyboardInterrupt", proc.stderr


# --- 5. --json -----------------------------------------------------------------------------------------------------

def test_an_unwritable_json_path_is_refused_before_computing(tmp_path):
    proc, _, seconds = _cli(tmp_path, HOPF, json_name="missing/dir/out.json", timeout=60)
    assert proc.returncode == 2 and seconds < 10 and "does not exist" in _one_error_line(proc)
    proc, _, _ = _cli(tmp_path, HOPF, json_name=".", timeout=60)
    assert proc.returncode == 2 and "is a directory" in _one_error_line(proc)


def test_a_failed_run_leaves_no_earlier_result(tmp_path):
    """An earlier result is replaced by the error record (never unlinked, never left looking like a success)."""
    (tmp_path / "out.json").write_text('{"status": "ok", "period": 1}')
    proc, out, _ = _cli(tmp_path, HOPF.replace("n, m = 2, 1", "n, m = 2.5, 1"))
    assert proc.returncode == 2
    res = _strict_json(out)
    assert res["status"] == "error" and "SystemFileError" in res["error"] and "period" not in res
    out.unlink()
    proc, out, _ = _cli(tmp_path, HOPF.replace("n, m = 2, 1", "n, m = 2.5, 1"))
    assert proc.returncode == 2 and not out.exists()  # no target before: none after a failure
    proc, out, _ = _cli(tmp_path, HARMONIC)  # fails in the analysis: the JSON says so
    assert proc.returncode == 2
    res = _strict_json(out)
    assert res["status"] == "error" and "NonIsolatedOrbitError" in res["error"] and "period" not in res


def test_json_is_strict_and_reruns_are_byte_identical_without_timings(tmp_path):
    proc, out, _ = _cli(tmp_path, HOPF, "--no-timings")
    assert proc.returncode == 0, proc.stderr
    first = out.read_bytes()
    res = _strict_json(out)
    assert res["status"] == "ok" and "timings" not in res
    proc, out, _ = _cli(tmp_path, HOPF, "--no-timings")
    assert out.read_bytes() == first
    proc, out, _ = _cli(tmp_path, HOPF)
    assert "total_s" in _strict_json(out)["timings"]


# --- 6. typed errors from the public API ----------------------------------------------------------------------------

junk = st.one_of(st.none(), st.text(max_size=3), st.floats(allow_nan=True, allow_infinity=True),
                 st.integers(-3, 3), st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=3),
                 st.lists(st.lists(st.floats(-1e3, 1e3), min_size=1, max_size=3), min_size=1, max_size=3))


@given(Q=junk, R=junk)
def test_malformed_costs_raise_a_typed_error(Q, R):
    tsys = ol.TransverseSystem.from_callables(2, 1, 6.0, lambda x: [1.0, -x[1]], lambda x: [[0.0], [1.0]])
    try:
        problem = ol.OrbitalProblem(tsys, ol.QuadraticCost(Q, R))
    except ol.OrbitlibError:
        return
    # accepted: then it is a valid cost (1x1 Q >= 0, 1x1 R > 0)
    assert problem.R.shape == (1, 1) and problem.R[0, 0] > 0
    assert np.all(np.isfinite(np.atleast_2d(np.asarray(Q, dtype=float))))


@given(n=junk, m=junk)
def test_malformed_dimensions_raise_a_typed_error(n, m):
    with pytest.raises(ol.OrbitlibError):
        ol.ControlSystem(lambda z: [z[1], -z[0]], lambda z: [[0.0], [1.0]], n, m)


@given(A=junk, B=junk, Q=junk, R=junk, period=st.one_of(st.floats(allow_nan=True, allow_infinity=True), junk))
def test_malformed_periodic_lq_raises_a_typed_error(A, B, Q, R, period):
    try:
        lq = PeriodicLQ.from_callables(A, B, Q, R, period)
    except ol.OrbitlibError:
        return
    assert lq.period > 0 and np.isfinite(lq.period)
    Rm = np.atleast_2d(np.asarray(R, dtype=float))
    assert np.all(np.linalg.eigvalsh(0.5 * (Rm + Rm.T)) > 0)


@given(period=st.one_of(st.floats(max_value=0.0), st.just(float("nan")), st.just(float("inf")), st.text(max_size=2)),
       z=st.one_of(st.lists(st.floats(allow_nan=True), min_size=0, max_size=4), st.none()))
def test_malformed_orbit_guesses_raise_a_typed_error(period, z):
    system = ol.ControlSystem(lambda v: [v[1], -v[0] + (1 - v[1] ** 2) * v[1]], lambda v: [[0.0], [1.0]], 2, 1)
    with pytest.raises(ol.OrbitlibError):
        ol.find_periodic_orbit(system, z, period)


def test_every_exception_class_lives_in_errors_and_is_exported():
    import inspect
    import pkgutil

    import orbitlib
    from orbitlib import errors

    for mod in pkgutil.walk_packages(orbitlib.__path__, "orbitlib."):
        if mod.name.endswith("__main__"):
            continue
        module = __import__(mod.name, fromlist=["_"])
        for name, obj in vars(module).items():
            if inspect.isclass(obj) and issubclass(obj, BaseException) and obj.__module__ == mod.name:
                assert mod.name == "orbitlib.errors", f"{mod.name}.{name} is defined outside orbitlib.errors"
    for name in errors.__all__:
        assert getattr(ol, name) is getattr(errors, name)
        assert issubclass(getattr(errors, name), errors.OrbitlibError)


# --- 7. smaller ones -----------------------------------------------------------------------------------------------

def test_negative_energies_and_empty_lists(tmp_path):
    proc, out, _ = _cli(tmp_path, HOPF, "--continuation", "-0.001,0.001")
    assert proc.returncode == 0, proc.stderr
    taus = [c["tau"] for c in _strict_json(out)["continuation"]["circles"]]
    assert all(t is not None for t in taus) and taus[0] < taus[1]
    proc, _, _ = _cli(tmp_path, HOPF, "--continuation", ",")
    assert proc.returncode == 2 and "comma-separated" in _one_error_line(proc)


def test_a_state_outside_the_coordinates_keeps_the_analysis(tmp_path):
    proc, out, _ = _cli(tmp_path, HOPF, "--compare-from", "0,0")  # the centre: every orbit point is nearest
    assert proc.returncode == 0, proc.stderr
    res = _strict_json(out)
    assert res["status"] == "partial" and "not unique" in res["costs"]["error"] and res["riccati"]["residual"] < 1e-8


@pytest.mark.parametrize("source, message", [
    (HOPF.replace("n, m = 2, 1", "n, m = 1, 1").replace("Q = [[1.0]]", "Q = [[1.0]]"), "n >= 2"),
    (HOPF.replace("R = [[1.0]]", "R = [[float('nan')]]"), "finite"),
])
def test_clear_messages_for_common_mistakes(tmp_path, source, message):
    proc, _, _ = _cli(tmp_path, source)
    assert proc.returncode == 2 and message in _one_error_line(proc)


def test_a_directory_is_not_reported_as_a_missing_file(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "orbitlib", "analyse", str(tmp_path), "--quiet"], capture_output=True,
                          text=True, cwd=ROOT, timeout=60)
    assert proc.returncode == 2 and "is a directory" in _one_error_line(proc)


def test_progress_bars_write_no_carriage_returns_into_logs(tmp_path):
    path = tmp_path / "system.py"
    path.write_text(HOPF)
    proc = subprocess.run([sys.executable, "-m", "orbitlib", "analyse", str(path)], capture_output=True, text=True,
                          cwd=ROOT, timeout=120, env=dict(os.environ))
    assert proc.returncode == 0 and "\r" not in proc.stderr and "\r" not in proc.stdout
