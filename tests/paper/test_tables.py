"""Tables 1-2, Figs. 4-5 and the cost maps: the optimum never above the linear controller, the printed states, Fig. 5."""

import csv
import os

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from orbitlib.errors import InvalidSettingsError

from orbitlib.paper.costmap import cost_ratio_map
from orbitlib.paper.registry import paper_fig5_data
from orbitlib.paper.tables import compute_table, write_tables
from orbitlib.paper.trajectories import fig5_identification, satellite_fig5_curves
from orbitlib.tools.parallel import parallel_map


@pytest.fixture(scope="module", params=["t1", "t2"])
def table(request):
    return request.param, compute_table(request.param, progress=False)


def test_optimal_cost_never_exceeds_the_linear_controllers(table):
    name, frames = table
    for setting, df in frames.items():
        ok = df["J_opt"].notna()
        assert ok.sum() >= len(df) - 1, f"{name} {setting}: collocation failed on several rows"
        assert (df.loc[ok, "J_opt"] <= df.loc[ok, "J_linear"] * (1 + 1e-9)).all(), (name, setting)


def test_the_linear_controller_stabilises_the_orbit_on_the_real_plant(table):
    name, frames = table
    for setting, df in frames.items():
        assert df["stabilised"].all(), (name, setting)
        assert (df["linear_final_distance"] < 1e-3).all()


def _printed(table, q, index):
    from orbitlib.paper.registry import load_registry

    reg = {r.id: r.paper_value for r in load_registry()}
    return np.array([reg[f"{table}.r{r:02d}.{q}"] for r in index])


def test_satellite_table_is_reproduced_by_the_identified_setting():
    rp = compute_table("t2", progress=False)["reproducing"]
    assert np.max(np.abs(rp["J_opt"].values / _printed("t2", "J_nonlinear", rp.index) - 1)) < 1e-4
    assert np.max(np.abs(rp["J_linear"].values / _printed("t2", "J_linear", rp.index) - 1)) < 1e-3


def test_table2_linear_rows_1_to_3_carry_ode45s_error():
    """E7: the printed J_lin of rows 1-3 is ode45 + trapz at default tolerances, not the exact integral."""
    rp = compute_table("t2", progress=False)["reproducing"].loc[[1, 2, 3]]
    printed = _printed("t2", "J_linear", rp.index)
    assert np.all(np.abs(rp["J_linear"].values / printed - 1) < 1e-4)
    assert np.all(np.abs(rp["J_linear_exact"].values / printed - 1) > 2e-3)


def test_satellite_optima_are_certified_infinite_horizon_values():
    frames = compute_table("t2", progress=False)
    for setting, df in frames.items():
        assert (df["truncation_bound"] <= 1e-6).all(), setting
        assert (df["horizon_certified"] >= 40).all()
        assert (np.abs(df["J_opt_upper"] / df["J_opt"] - 1) <= 1e-6).all()
    st = frames["stated"]
    too_low = st["J_opt_terminal_10s"] / st["J_opt"] - 1  # the 10-s value with the quadratic terminal cost
    assert (too_low < -1e-3).all() and (too_low > -2e-2).all()


def test_table1_is_reproduced_by_the_sampled_data_setting():
    rp = compute_table("t1", progress=False)["reproducing"]
    assert np.max(np.abs(rp["J_opt"].values / _printed("t1", "J_nonlinear", rp.index) - 1)) < 1e-4
    assert np.max(np.abs(rp["J_linear"].values / _printed("t1", "J_linear", rp.index) - 1)) < 1e-3
    st = compute_table("t1", progress=False)["stated"]
    assert st.loc[9, "distinct_optima"] and st.loc[9, "ratio_global"] < 0.95 < rp.loc[9, "ratio"]


def test_exact_circle_states():
    from orbitlib.errors import InvalidSettingsError
    from orbitlib.paper.tables import TableInput, exact_circle_state, table_inputs

    states = np.array([exact_circle_state(i) for i in table_inputs("t1")])
    assert np.allclose(np.hypot(*states.T), [10.0] * 6 + [0.5] * 6, rtol=1e-15)
    assert np.allclose(states[1], [5.0, 5.0 * np.sqrt(3.0)])
    with pytest.raises(InvalidSettingsError):
        exact_circle_state(TableInput("t1", 1, 0.1, 9.0, ""))


def test_ode45_port():
    from orbitlib.paper.ode45 import Ode45Options, ode45, trapz_cost

    res = ode45(lambda t, y: -y, [0.0, 10.0], [1.0])
    assert res.t[0] == 0.0 and res.t[-1] == 10.0 and len(res.t) == 4 * res.steps + 1  # Refine 4
    assert np.max(np.abs(res.y[:, 0] - np.exp(-res.t))) < 1e-3
    assert np.max(np.diff(res.t[:-4:4])) <= 1.0 + 1e-12  # MaxStep = 0.1 |tspan| (the last step may stretch by 10 %)
    first = res.t[4]  # MATLAB's initial step 0.8 rtol^(1/5) / max|f/y| for y' = -y
    assert first == pytest.approx(0.8 * 1e-3 ** 0.2, rel=1e-12)
    tight = ode45(lambda t, y: -y, [0.0, 10.0], [1.0], Ode45Options(rtol=1e-8, atol=1e-10))
    assert trapz_cost(tight.t, tight.y[:, 0]) == pytest.approx(1 - np.exp(-10.0), rel=1e-3)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.floats(-3, 3), st.floats(-3, 3)), min_size=1, max_size=6), st.floats(0.1, 3.0))
def test_ode45_many_gives_each_run_what_ode45_gives_it_alone(states, stiffness):
    """ode45_many's runs, each with its own step sequence (a van der Pol right-hand side, whose steps depend on the
    state), are bit for bit the single runs; a malformed batch and a bound on the attempts are refused."""
    from orbitlib.errors import IntegrationError
    from orbitlib.paper.ode45 import ode45, ode45_many

    def vdp(t, Y):
        return np.column_stack([Y[:, 1], stiffness * (1 - Y[:, 0] ** 2) * Y[:, 1] - Y[:, 0] + 0.1 * np.sin(t)])

    Y0 = np.array(states)
    many = ode45_many(vdp, [0.0, 8.0], Y0)
    for y0, res in zip(Y0, many):
        alone = ode45(lambda t, y: vdp(np.array([t]), y[None])[0], [0.0, 8.0], y0)
        assert (alone.steps, alone.failed_steps) == (res.steps, res.failed_steps)
        assert np.array_equal(alone.t, res.t) and np.array_equal(alone.y, res.y)
    with pytest.raises(InvalidSettingsError, match="shape"):
        ode45_many(vdp, [0.0, 8.0], Y0[0])
    with pytest.raises(IntegrationError, match="max_attempts"):
        ode45_many(vdp, [0.0, 8.0], Y0, max_attempts=3)


def test_ode45_ends_at_hmin_where_the_derivative_turns_nan_or_overflows():
    """A NaN error estimate shrinks the step as MATLAB's max ignores NaN, down to hmin (it once kept the step NaN and
    spun to the attempt bound, 266 s); so does an overflowing y' = 100 y."""
    from orbitlib.errors import IntegrationError
    from orbitlib.paper.ode45 import ode45

    with pytest.raises(IntegrationError, match="below hmin at t = 0.4"):
        ode45(lambda t, y: -y if t < 0.5 else np.full_like(y, np.nan), [0.0, 1.0], [1.0])
    with np.errstate(over="ignore", invalid="ignore"), pytest.raises(IntegrationError, match="below hmin"):
        ode45(lambda t, y: 100.0 * y, [0.0, 30.0], [1.0])


def test_fig5_is_table2_row7_with_the_identified_weights():
    best, second = fig5_identification()[:2]
    assert best.row == 7 and best.setting == "reproducing" and best.max_deviation < 1e-3
    assert second.max_deviation > 0.05
    curves = satellite_fig5_curves("reproducing")
    data = paper_fig5_data()
    for kind in ("linear", "nonlinear"):
        assert np.max(np.abs(np.interp(data[kind][:, 0], curves.t, curves.input(kind)) - data[kind][:, 1])) < 1e-3


def test_table_csv_files(tmp_path):
    paths = write_tables(tmp_path, progress=False)
    assert [p.name for p in paths] == ["table1_mass_spring.csv", "table2_satellite.csv"]
    rows = list(csv.DictReader(paths[0].open()))
    assert len(rows) == 12 and "J_nonlinear_paper" in rows[0] and "rel_err_stated_J_linear" in rows[0]
    assert len(list(csv.DictReader(paths[1].open()))) == 8


def test_cost_map_on_a_small_grid_with_another_joblib_backend(monkeypatch, tmp_path):
    monkeypatch.setenv("ORBITLIB_CACHE", "off")
    from orbitlib.tools import cache

    cache.memory.cache_clear()
    grid = (np.array([[0.0, 1.0], [0.3, 0.0]]), np.array([[0.5, 0.0], [-0.4, 3.0]]))
    m = cost_ratio_map("mass-spring", "stated", grid, backend="multiprocessing", progress=False)
    cache.memory.cache_clear()
    assert m.ratio.shape == (2, 2)
    assert np.all(m.ratio <= 1 + 1e-6) and np.all(m.ratio > 0.3)
    with pytest.raises(InvalidSettingsError, match="not thread-safe|threads"):
        cost_ratio_map("mass-spring", "stated", grid, backend="threading", progress=False)
    default = cost_ratio_map("mass-spring", "stated", grid, progress=False)
    assert np.array_equal(m.J_linear, default.J_linear) and np.allclose(m.ratio, default.ratio, rtol=1e-12)


def test_cost_map_on_a_dask_local_cluster_equals_the_default_backend(monkeypatch):
    from dask.distributed import LocalCluster

    from orbitlib.tools import cache

    monkeypatch.setenv("ORBITLIB_CACHE", "off")
    cache.memory.cache_clear()
    grid = (np.array([[0.0, 1.0]]), np.array([[0.5, -0.4]]))
    default = cost_ratio_map("mass-spring", "stated", grid, progress=False)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        monkeypatch.setenv("ORBITLIB_DASK_SCHEDULER", cluster.scheduler_address)  # as on a real cluster
        on_dask = cost_ratio_map("mass-spring", "stated", grid, progress=False)
    cache.memory.cache_clear()
    assert np.isfinite(on_dask.ratio).all()
    assert np.array_equal(on_dask.J_linear, default.J_linear)
    assert np.array_equal(on_dask.J_opt, default.J_opt)


def test_a_converged_cost_continues_its_loop_and_equals_one_long_simulation():
    """converged_linear_cost doubles the horizon by continuing the loop from its last state (the loop is autonomous):
    the joined loop has the cost, the tail and the end state of one simulation over the whole horizon."""
    from orbitlib.control.simulate import converged_linear_cost, simulate_linear_feedback
    from orbitlib.paper.tables import setup

    S = setup("t2").stated
    s0 = S.plant.state_from_x([0.0, 1.0, -1.0])
    res = converged_linear_cost(S.plant, S.riccati, s0, horizon=10.0, max_horizon=80.0, rel_tol=1e-30)
    assert res.horizon == 80.0 and np.all(np.diff(res.t) > 0) and res.t[-1] == pytest.approx(80.0)
    one = simulate_linear_feedback(S.plant, S.riccati, s0, 80.0)
    assert res.cost == pytest.approx(one.cost, rel=1e-8)
    assert res.tail() == pytest.approx(one.tail(), rel=1e-6, abs=1e-12 * one.cost)
    assert np.allclose(res.s[-1], one.s[-1], rtol=1e-7, atol=1e-9)


def test_parallel_map_runs_the_in_process_arguments_here_and_the_rest_in_workers():
    """``in_process`` (what the tables and cases use for stored results): those arguments run in this process, in their
    place among the results; the others in a worker; no worker when every argument runs here."""
    flags = iter([True, False, True])
    pids = parallel_map(os.getpid, [(), (), ()], n_jobs=2, progress=False, in_process=lambda: next(flags))
    assert pids[0] == pids[2] == os.getpid() and pids[1] != os.getpid()
    assert parallel_map(os.getpid, [(), ()], n_jobs=2, progress=False, in_process=lambda: True) == [os.getpid()] * 2


def test_an_unknown_table_is_a_typed_error_before_any_work():
    from orbitlib.paper.tables import compute_tables

    with pytest.raises(InvalidSettingsError, match="unknown table 't3'"):
        compute_tables(("t1", "t3"), progress=False)


def test_the_tables_screen_abandons_a_diverging_start_early_and_keeps_a_converging_one():
    """TABLE_OCP's guards: Table 2 row 2's free-motion start leaves the dynamics (its defects jump above 10) and then
    runs its multipliers away; it fails at the 50 iterations of the unguarded screen as well. The violation guard
    stops it first, the multiplier guard alone later and well before the limit (4 and 12 iterations when written);
    a converging start reaches the same optimum in the same iterations with both guards as without them."""
    from dataclasses import replace

    from orbitlib.control.collocation import collocation_solvers, initial_guesses
    from orbitlib.errors import IpoptError
    from orbitlib.paper.tables import TABLE_OCP, initial_state, setup, table_inputs

    S = setup("t2").stated
    s0 = initial_state("t2", table_inputs("t2")[1], S.plant)
    _, guarded = collocation_solvers(S.plant, S.riccati, TABLE_OCP)
    _, multipliers = collocation_solvers(S.plant, S.riccati, replace(TABLE_OCP, screen_violation=None))
    _, plain = collocation_solvers(S.plant, S.riccati, replace(TABLE_OCP, screen_divergence=None,
                                                               screen_violation=None))
    guesses = initial_guesses(guarded, s0, S.riccati, labels=("free motion", "gain x0.5"))
    with pytest.raises(IpoptError, match=r"violation max \|g\| stayed above 10 for two iterations") as left:
        guarded.solve(s0, guesses["free motion"])
    with pytest.raises(IpoptError, match="multipliers grew") as stopped:
        multipliers.solve(s0, guesses["free motion"])
    with pytest.raises(IpoptError) as exhausted:
        plain.solve(s0, guesses["free motion"])
    assert exhausted.value.status == "Maximum_Iterations_Exceeded"
    assert 0 < left.value.iterations < stopped.value.iterations <= TABLE_OCP.screen_max_iter // 2
    a, b = guarded.solve(s0, guesses["gain x0.5"]), plain.solve(s0, guesses["gain x0.5"])
    assert a.iterations == b.iterations and a.cost == pytest.approx(b.cost, rel=1e-12)
