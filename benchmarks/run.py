"""Benchmarks of orbitlib, as ratios against a baseline measured in the same process (``make benchmarks``).

1. Periodic Riccati equation: the Hamiltonian-monodromy construction (Proposition I.1, multiple shooting)
   against the classical backward integration of the Riccati ODE over many periods, both driven to the same
   residual certificate, for the paper's two examples and a 3-state system; and against the backward sweep a user
   writes with scipy (DOP853 at rtol 1e-10 and 1e-12, :func:`scipy_backward_sweep`).
2. Monodromy of a 3-state system at rtol 1e-10: time per call. Eigenvalues of a product of segment matrices with
   clustered moduli (:func:`orbitlib.core.periodic_qr.product_eigenvalues`): SLICOT's periodic Schur form against the
   orthogonal iteration. The periodic orbit's flow map (:func:`orbitlib.core.orbit.flow_map`) with
   ``d phi_h / dh = f(phi_h)`` against ``ca.jacobian`` in ``h``, per evaluation and for the whole
   :func:`orbitlib.find_periodic_orbit`, on the Stuart-Landau ring at n = 4 and 32.
3. The paper's tables: one optimal control problem at 1000 knots (median over the rows), both tables with all
   multi-starts by one pool (:func:`orbitlib.paper.tables.compute_tables`, cache off, 2 joblib workers), and
   collocation against shooting on the Hamiltonian system; the build of one table NLP with the pointwise
   derivatives (:mod:`orbitlib.control.pointwise`) against CasADi's differentiation of the expanded NLP; the
   integrations inside a row: the zero-order-hold loop of E6 by RK4 with step doubling against CVODES hold by hold,
   and the certificate's shooting segments by the variational equation against ``ca.jacobian`` of the flow.
4. Beyond the paper (orbitlib.paper.cases's cases): time to compute the lamination L (targets: < 30 s for n = 2,
   < 2 min for n = 3) and the interpolated feedback; one feedback evaluation against the baseline of solving the
   optimal control problem from that state (what the feedback replaces) and against the linear PRE feedback.

Times are medians over repeats (where two are compared, of the fastest batches of calls: :func:`interleaved_ratio`);
the ratio is what to compare across machines.
"""

from __future__ import annotations

import statistics
import sys
import time
import timeit
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import orbitlib as ol  # noqa: E402
from orbitlib import examples
from orbitlib.paper import systems  # noqa: E402
from orbitlib.core.riccati import solve_periodic_riccati, solve_periodic_riccati_backward  # noqa: E402


def median_time(fn, repeats: int = 5) -> tuple[float, object]:
    """Median wall time of ``fn()`` over ``repeats`` calls, and its last result."""
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def batch_time(timer: timeit.Timer, number: int, batches: int = 3) -> float:
    """Time per call of ``timer``'s function: the fastest of ``batches`` batches of ``number`` calls each, divided by
    ``number`` (``timeit``'s repeat; the garbage collector is off during each batch, for either side alike)."""
    return min(timer.repeat(repeat=batches, number=number)) / number


def interleaved_ratio(fast, slow, repeats: int = 3) -> tuple[float, float, float]:
    """``(t_fast, t_slow, ratio)``: the two timed in alternation, each by :func:`batch_time` in every round, the ratio
    the median of the rounds' ratios, so that a machine slowing down between them does not move it.

    Both sides are timed alike, as batches of calls that fill at least 0.2 s (``timeit``'s autorange picks the
    number of calls per batch, and its trial batches warm both sides up), so that each is timed at its steady
    state. A fixed count of calls is not: the best of three calls measured the PRE still warming up after the scipy
    sweep's 140 ms (its first calls took 3.5, 2.9, 2.5 and 2.1 ms, settling at 1.8 ms after about ten), and the best of
    many short calls against the best of a few long ones favours the short side (a 1-ms function against 70 calls of
    it came out at 87-112). :func:`timing_check` measures that case: 70 to within a few per cent."""
    timers = (timeit.Timer(fast), timeit.Timer(slow))
    numbers = [t.autorange()[0] for t in timers]
    pairs = [tuple(batch_time(t, n) for t, n in zip(timers, numbers)) for _ in range(repeats)]
    ratios = [b / a for a, b in pairs]
    return statistics.median(a for a, _ in pairs), statistics.median(b for _, b in pairs), statistics.median(ratios)


def timing_check(calls: int = 70) -> float:
    """The ratio :func:`interleaved_ratio` measures for a function of about a millisecond (a 2-state RK4 loop in
    Python) against ``calls`` calls of the same function: ``calls`` for an unbiased measurement."""
    def f():
        y, h = np.array([1.0, 0.0]), 1e-3
        A = np.array([[0.0, 1.0], [-1.0, -0.1]])
        for _ in range(100):
            k1 = A @ y
            k2 = A @ (y + 0.5 * h * k1)
            k3 = A @ (y + 0.5 * h * k2)
            y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + A @ (y + h * k3))
        return y

    return interleaved_ratio(f, lambda: [f() for _ in range(calls)])[2]


def _hopf3_problem(Q_scale: float = 1.0):
    system = examples.hopf_unstable_direction_system()
    orbit = ol.find_periodic_orbit(system, [1.0, 0.0, 0.0], 6.0)
    tsys = ol.transverse_system(system, ol.hale_frame(orbit))
    return ol.OrbitalProblem(tsys, ol.QuadraticCost(Q_scale * np.eye(2), [[1.0]]), "Hopf + unstable direction (n = 3)")


def scipy_backward_sweep(lq, *, rtol: float = 1e-10, tol: float = 1e-10, max_periods: int = 10000):
    """The periodic Riccati solution as a user writes it with scipy: eq. (11) [p1Riccati] integrated backward by DOP853
    from ``P(T) = 0`` one period at a time until ``P(0)`` changes by less than ``tol`` (relative), with ``A, Rbar, Q``
    from one CasADi function per right-hand side call; one more period with dense output gives ``P(t)``. Returns that
    period's ``solve_ivp`` solution (``sol.sol(t)`` is ``vec P(t)``)."""
    import casadi as ca
    from scipy.integrate import solve_ivp

    k, T = lq.k, lq.period
    t = ca.SX.sym("t")
    mats = ca.Function("mats", [t], [lq.A(t), lq.Rbar(t), lq.Q(t)])

    def rhs(tt, p):
        A, Rb, Q = (np.asarray(v) for v in mats(tt))
        P = p.reshape(k, k)
        return -(A.T @ P + P @ A - P @ Rb @ P + Q).ravel()

    P = np.zeros(k * k)
    for _ in range(max_periods):
        end = solve_ivp(rhs, (T, 0.0), P, method="DOP853", rtol=rtol, atol=1e-2 * rtol).y[:, -1]
        change = np.max(np.abs(end - P)) / max(1.0, np.max(np.abs(end)))
        P = end
        if change < tol:
            break
    return solve_ivp(rhs, (T, 0.0), P, method="DOP853", rtol=rtol, atol=1e-2 * rtol, dense_output=True)


def bench_riccati() -> list[dict]:
    cases = [("mass-spring (Sec. 6.1)", systems.mass_spring_problem()),
             ("satellite (Sec. 6.2)", systems.satellite_problem()),
             ("Hopf + unstable direction, n = 3", _hopf3_problem()),
             ("mass-spring, Q = 0.02 (slower decay)", systems.mass_spring_problem().with_cost(Q=[[0.02]])),
             ("mass-spring, Q = 1e-4 (multiplier near 1)", systems.mass_spring_problem().with_cost(Q=[[1e-4]]))]
    rows = []
    for name, problem in cases:
        lq = ol.linearize(ol.hamiltonian_system(problem)).periodic_lq()
        t_mono, sol = median_time(lambda: solve_periodic_riccati(lq))
        # the baseline on the same nodes, iterated until P(0) is periodic to 1e-12 (or stops improving)
        t_back, back = median_time(lambda: solve_periodic_riccati_backward(lq, samples=sol.segments, tol=1e-12), 3)
        scipy = {}
        for tol in (1e-10, 1e-12):  # the user's tolerance; at 1e-12 its P is as accurate as the PRE's certificate
            dense = scipy_backward_sweep(lq, rtol=tol, tol=tol)
            _, t_scipy, ratio = interleaved_ratio(lambda: solve_periodic_riccati(lq),
                                                  lambda: scipy_backward_sweep(lq, rtol=tol, tol=tol))
            P_scipy = np.moveaxis(dense.sol(sol.nodes), -1, 0).reshape(-1, lq.k, lq.k)
            scipy[tol] = (t_scipy, ratio, float(np.max(np.abs(P_scipy - sol.P_nodes)) / np.max(np.abs(sol.P_nodes))))
        rows.append({"case": name, "monodromy_s": t_mono, "backward_s": t_back, "ratio": t_back / t_mono,
                     "scipy": scipy,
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


def clustered_factors(d: int, N: int = 32, seed: int = 0) -> np.ndarray:
    """``N`` segment matrices ``expm((A + E_j) / N)`` whose product has ``d`` real log-moduli spread evenly over
    ``[-40, 40]`` (neighbours about ``80 / d`` apart, as the ring's of :mod:`benchmarks.scaling`: the unshifted
    iteration converges at their ratios) with random couplings ``E_j``."""
    import scipy.linalg as sla

    rng = np.random.default_rng(seed)
    V = np.linalg.qr(rng.normal(size=(d, d)))[0]
    A = V @ np.diag(np.linspace(-40.0, 40.0, d) + 0.05 * rng.normal(size=d)) @ V.T
    return np.stack([sla.expm((A + 0.3 * rng.normal(size=(d, d))) / N) for _ in range(N)])


def bench_product_eigenvalues() -> list[dict]:
    from orbitlib.core.periodic_qr import product_eigenvalues

    rows = []
    for d in (16, 62):  # at d = 126 the iteration takes 2-12 s a call
        F = clustered_factors(d)
        schur, iterated = product_eigenvalues(F), product_eigenvalues(F, method="iteration")
        t_schur, t_iter, ratio = interleaved_ratio(lambda: product_eigenvalues(F),
                                                   lambda: product_eigenvalues(F, method="iteration"))
        rows.append({"d": d, "method": schur.method, "schur_s": t_schur, "iteration_s": t_iter, "ratio": ratio,
                     "sweeps": iterated.sweeps, "max_dlog": float(np.max(np.abs(schur.log_modulus - iterated.log_modulus))),
                     "determinant_error": schur.determinant_error})
    return rows


def _flow_map_by_ca_jacobian(system, rtol: float):
    """The baseline of :func:`bench_flow_map`: the flow map with ``d phi / dh`` by ``ca.jacobian`` (a second CVODES
    sensitivity run), the construction before ``f(phi)``."""
    import casadi as ca

    from orbitlib.core.integrate import cvodes_integrator

    z, h = ca.SX.sym("z", system.n), ca.SX.sym("h")
    f_fn, _ = system.functions
    integ = cvodes_integrator("orbit_flow", {"x": z, "p": h, "ode": h * f_fn(z)}, 0.0, 1.0, rtol=rtol)
    zm, hm = ca.MX.sym("z", system.n), ca.MX.sym("h")
    out = integ(x0=zm, p=hm)["xf"]
    return ca.Function("phi", [zm, hm], [out, ca.jacobian(out, zm), ca.jacobian(out, hm)])


def bench_flow_map() -> list[dict]:
    """The orbit's flow map with ``d phi / dh = f(phi)`` against ``ca.jacobian`` in ``h``, both at the default rtol:
    one evaluation over an eighth of the period, and the whole shooting (the module's ``flow_map`` swapped for the
    baseline), on the Stuart-Landau ring at n = 4 and 32."""
    from orbitlib.core import orbit as orbit_module
    from orbitlib.core.integrate import DEFAULT_RTOL
    from orbitlib.examples.oscillator_ring import ring_reference, stuart_landau_ring

    rows, new_map = [], orbit_module.flow_map
    for N, nodes in ((2, [0]), (16, [0, 5, 10])):
        system, ref = stuart_landau_ring(N, nodes), ring_reference(N, nodes)
        new, old = new_map(system, DEFAULT_RTOL), _flow_map_by_ca_jacobian(system, DEFAULT_RTOL)
        z, h = np.asarray(ref.z0, dtype=float), ref.period / 8
        t_new, t_old, r_eval = interleaved_ratio(lambda: new(z, h), lambda: old(z, h))
        dh_difference = float(np.max(np.abs(np.array(new(z, h)[2]) - np.array(old(z, h)[2]))))

        def shoot(flow_map):
            orbit_module.flow_map = flow_map
            try:
                return ol.find_periodic_orbit(system, ref.z0 + 1e-3, 1.01 * ref.period)
            finally:
                orbit_module.flow_map = new_map

        t_orb_new, t_orb_old, r_orbit = interleaved_ratio(lambda: shoot(new_map),
                                                          lambda: shoot(_flow_map_by_ca_jacobian))
        T_new, T_old = shoot(new_map).period, shoot(_flow_map_by_ca_jacobian).period
        rows.append({"n": 2 * N, "eval_new_ms": t_new * 1e3, "eval_old_ms": t_old * 1e3, "eval_ratio": r_eval,
                     "orbit_new_s": t_orb_new, "orbit_old_s": t_orb_old, "orbit_ratio": r_orbit,
                     "dh_difference": dh_difference, "period_difference": abs(T_new - T_old),
                     "period_error": abs(T_new - ref.period) / ref.period})
    return rows


def bench_tables() -> dict:
    import os

    from orbitlib.tools import cache
    from orbitlib.control.collocation import collocation_solvers, initial_guesses, optimal_cost
    from orbitlib.control.shooting import cost_to_go_by_shooting
    from orbitlib.paper.tables import TABLE_OCP, compute_tables, initial_state, setup, table_inputs

    out = {}
    for table in ("t1", "t2"):
        S = getattr(setup(table), "stated" if table == "t1" else "reproducing")
        single, per_row = [], []
        for inp in table_inputs(table):
            s0 = initial_state(table, inp, S.plant)
            t0 = time.perf_counter()
            ms = optimal_cost(S.plant, S.riccati, s0, TABLE_OCP)
            per_row.append(time.perf_counter() - t0)
            single.append(ms.best.solve_time)  # the converged Hermite-Simpson solve at 1000 knots
        out[f"{table}_row_median_s"] = statistics.median(single)
        out[f"{table}_multistart_median_s"] = statistics.median(per_row)
    os.environ["ORBITLIB_CACHE"] = "off"
    cache.memory.cache_clear()
    t0 = time.perf_counter()
    compute_tables(("t1", "t2"), progress=False)
    out["both_tables_s"] = time.perf_counter() - t0
    # collocation vs shooting on the same row (Table 1 row 1)
    S = setup("t1").stated
    s0 = initial_state("t1", table_inputs("t1")[0], S.plant)
    ocp, _ = collocation_solvers(S.plant, S.riccati, TABLE_OCP)
    g = initial_guesses(ocp, s0, S.riccati)["linear closed loop"]
    t_col, sol = median_time(lambda: ocp.solve(s0, g), 5)  # Table 1 converges from the linear guess
    ham = ol.hamiltonian_system(S.plant.problem)
    t_sh, sh = median_time(lambda: cost_to_go_by_shooting(ham, S.riccati, S.plant.to_x(s0),
                                                          guess=(sol.t, sol.x, sol.u)), 3)
    out.update(collocation_s=t_col, shooting_s=t_sh, J_collocation=sol.cost, J_shooting=sh.cost)
    return out


def bench_nlp_build() -> list[dict]:
    """Building a table's NLP (Table 2 at 1000 knots, with the terminal cost): the pointwise derivatives
    (:mod:`orbitlib.control.pointwise`) against CasADi's differentiation of the whole expanded NLP, and one solve
    from the linear closed loop with each."""
    from orbitlib.control.collocation import DirectCollocation, initial_guesses
    from orbitlib.paper.tables import initial_state, setup, table_inputs

    S = setup("t2").stated
    s0 = initial_state("t2", table_inputs("t2")[3], S.plant)
    rows = []
    for scheme in ("trapezoidal", "hermite-simpson"):
        build = {kind: (lambda kind=kind: DirectCollocation(S.plant, scheme=scheme, knots=1000, terminal=S.riccati,
                                                            derivatives=kind)) for kind in ("pointwise", "casadi")}
        t_new, t_old, ratio = interleaved_ratio(build["pointwise"], build["casadi"])
        ocps = {kind: fn() for kind, fn in build.items()}
        guess = initial_guesses(ocps["casadi"], s0, S.riccati)["linear closed loop"]
        t_sn, t_so, r_solve = interleaved_ratio(lambda: ocps["pointwise"].solve(s0, guess),
                                                lambda: ocps["casadi"].solve(s0, guess))
        J = {kind: ocp.solve(s0, guess).cost for kind, ocp in ocps.items()}
        rows.append({"scheme": scheme, "build_pointwise_s": t_new, "build_casadi_s": t_old, "build_ratio": ratio,
                     "solve_pointwise_s": t_sn, "solve_casadi_s": t_so, "solve_ratio": r_solve,
                     "dJ": abs(J["pointwise"] - J["casadi"]) / J["casadi"]})
    return rows


def _segments_by_ca_jacobian(q, Jv, ode, n: int, h: float, rtol: float, K: int):
    """The baseline of :func:`bench_table_integrators`: the shooting segments with their Jacobians by ``ca.jacobian``
    of the CVODES flow (CasADi's sensitivities), the construction before the variational equation."""
    import casadi as ca

    from orbitlib.core.integrate import cvodes_integrator

    integ = cvodes_integrator("segment", {"x": ca.vertcat(q, Jv), "ode": ode}, 0.0, h, rtol=rtol, method="adams")
    qm = ca.MX.sym("q", 2 * n)
    out = integ(x0=ca.vertcat(qm, 0))["xf"]
    return ca.Function("seg", [qm], [out[:2 * n], ca.jacobian(out[:2 * n], qm)]).map(K)


def bench_table_integrators() -> dict:
    """The integrations inside a table row, each against its baseline in this process: Table 1's E6 loop (row 1,
    1998 holds of 10/999 s) by RK4 with step doubling against CVODES hold by hold at the same rtol = 1e-10, both
    against CVODES at 1e-13; 80 of Table 2's certificate segments of 1 s (the stated setting, from nodes along row
    5's 10-s optimum and its adjoint costate) by the variational equation against ``ca.jacobian`` of the flow, both
    against rtol = 1e-13."""
    from orbitlib.control import shooting, simulate
    from orbitlib.control.collocation import optimal_cost
    from orbitlib.paper.tables import TABLE_OCP, exact_circle_state, setup, table_inputs, initial_state

    out = {}
    S = setup("t1").reproducing
    P, dt = S.plant, S.sampled.sample_time
    N = int(round(S.sampled.horizon / dt))
    ode, u_fn = simulate._held_functions(P, S.feedback)
    y0 = np.r_[exact_circle_state(table_inputs("t1")[0]), 0.0]
    t_rk4, t_cv, ratio = interleaved_ratio(lambda: simulate._held_by_rk4(ode, u_fn, y0, N, dt, 1e-10),
                                           lambda: simulate._held_by_cvodes(ode, u_fn, y0, N, dt, 1e-10))
    ref, J_rk4, J_cv = (loop(ode, u_fn, y0, N, dt, rtol)[0][-1, -1] for loop, rtol in (
        (simulate._held_by_cvodes, 1e-13), (simulate._held_by_rk4, 1e-10), (simulate._held_by_cvodes, 1e-10)))
    out["zoh"] = {"rk4_s": t_rk4, "cvodes_s": t_cv, "ratio": ratio, "holds": N,
                  "rk4_error": abs(J_rk4 / ref - 1), "cvodes_error": abs(J_cv / ref - 1)}
    S = setup("t2").stated
    s0 = initial_state("t2", table_inputs("t2")[4], S.plant)
    best = optimal_cost(S.plant, S.riccati, s0, TABLE_OCP).best
    ham = ol.hamiltonian_system(S.plant.problem)
    n, K = ham.problem.n, 80
    p = shooting.adjoint_guess(ham, S.riccati, best.t, best.x, best.u)
    tk = np.linspace(0.0, best.t[-1], K, endpoint=False)  # 80 nodes along the 10-s optimum, each flowed for 1 s
    nodes = np.array([np.interp(tk, best.t, v) for v in np.column_stack([best.x, p]).T])
    q, Jv, f = shooting._cost_augmented_ode(ham)
    new = shooting._segment_flow(q, Jv, f, n, 1.0, S.certificate.rtol, K)
    old = _segments_by_ca_jacobian(q, Jv, f, n, 1.0, S.certificate.rtol, K)
    t_new, t_old, r_seg = interleaved_ratio(lambda: new(nodes), lambda: old(nodes))
    end_ref = np.array(_segments_by_ca_jacobian(q, Jv, f, n, 1.0, 1e-13, K)(nodes)[0])
    (end_new, jac_new), (end_old, jac_old) = ((np.array(v) for v in fn(nodes)) for fn in (new, old))
    out["segments"] = {"variational_s": t_new, "ca_jacobian_s": t_old, "ratio": r_seg, "segments": K,
                       "variational_error": float(np.max(np.abs(end_new - end_ref))),
                       "ca_jacobian_error": float(np.max(np.abs(end_old - end_ref))),
                       "jacobian_difference": float(np.max(np.abs(jac_new - jac_old)))}
    return out


def bench_beyond() -> list[dict]:
    from orbitlib.paper.cases import CASES
    from orbitlib.control.collocation import DirectCollocation
    from orbitlib.synthesis.feedback import lamination_feedback
    from orbitlib.synthesis.lamination import compute_lamination
    from orbitlib.control.plant import Plant

    rows = []
    for key, case in CASES.items():
        problem = case.problem()
        ham = ol.hamiltonian_system(problem)
        ric = solve_periodic_riccati(ol.linearize(ham).periodic_lq())
        t_lam, lam = median_time(lambda: compute_lamination(ham, ric, case.lamination), 1)
        t_fb, fb = median_time(lambda: lamination_feedback(lam, ric), 1)
        x0 = np.asarray(case.cost_states[0], dtype=float)
        K = lambda x: -0.5 * np.linalg.solve(problem.R, problem.system.input_matrix(x)[1:].T @ ric(x[0]) @ x[1:])  # noqa
        t_eval, _ = median_time(lambda: [fb(x0) for _ in range(200)])
        t_lin, _ = median_time(lambda: [K(x0) for _ in range(200)])
        ocp = DirectCollocation(Plant.from_transverse(problem), scheme="hermite-simpson", knots=600,
                                horizon=case.ocp.horizon, terminal=ric)
        t_ocp, _ = median_time(lambda: ocp.solve(x0), 3)
        rows.append({"case": key, "n": problem.n, "lamination_s": t_lam, "feedback_build_s": t_fb,
                     "eval_ms": t_eval / 200 * 1e3, "linear_eval_ms": t_lin / 200 * 1e3, "ocp_s": t_ocp})
    return rows


def main() -> int:
    print(f"Timing check (interleaved_ratio): a 1-ms function against 70 calls of it: {timing_check():.1f} (exact: 70)\n")
    print("Periodic Riccati equation: Hamiltonian monodromy (Prop. I.1) vs backward integration over periods")
    print(f"{'case':38s} {'monodromy':>10s} {'backward':>10s} {'ratio':>7s} {'res(mono)':>10s} {'res(back)':>10s}  periods")
    rows = bench_riccati()
    for r in rows:
        print(f"{r['case']:38s} {r['monodromy_s']:9.4f}s {r['backward_s']:9.4f}s {r['ratio']:6.1f}x "
              f"{r['residual_monodromy']:10.1e} {r['residual_backward']:10.1e}  {r['backward_periods']}"
              f"  (max |dP| {r['max_dP']:.1e})")
    print("\nthe same PRE against the backward sweep a user writes with scipy (DOP853 at rtol, period by period until "
          "P(0) changes by < rtol; goal >= 100x):")
    for r in rows:
        print(f"{r['case']:38s} {r['monodromy_s']:9.4f}s  " + "   ".join(
            f"rtol {tol:.0e}: {t:8.4f}s {ratio:6.1f}x (max |dP| / |P| {dP:.1e})"
            for tol, (t, ratio, dP) in r["scipy"].items()))
    m = bench_monodromy()
    print("\nMonodromy of the 3-state system (DPhi_H and M_Ham, 32 segments):")
    print(f"  rtol 1e-10: {m['time_per_call_ms']:.1f} ms per call (rtol 1e-12: {m['time_rtol_1e-12_ms']:.1f} ms; "
          f"relative difference {m['relative_error_vs_1e-12']:.1e})")
    print("\nEigenvalues of a product of 32 segment matrices, log-moduli spread over [-40, 40] (product_eigenvalues):")
    for r in bench_product_eigenvalues():
        print(f"  d = {r['d']:3d}: {r['method']} {r['schur_s']:.4f} s vs the orthogonal iteration {r['iteration_s']:.4f} s "
              f"({r['sweeps']} sweeps): {r['ratio']:.1f}x; log-moduli agree to {r['max_dlog']:.1e}, determinant "
              f"certificate {r['determinant_error']:.1e}")
    print("\nThe periodic orbit's flow map: d phi/dh = f(phi) against ca.jacobian in h (Stuart-Landau ring):")
    for r in bench_flow_map():
        print(f"  n = {r['n']:2d}: one evaluation {r['eval_new_ms']:.2f} ms vs {r['eval_old_ms']:.2f} ms "
              f"({r['eval_ratio']:.2f}x); find_periodic_orbit {r['orbit_new_s']:.3f} s vs {r['orbit_old_s']:.3f} s "
              f"({r['orbit_ratio']:.2f}x); d phi/dh columns differ by {r['dh_difference']:.1e}, the periods by "
              f"{r['period_difference']:.1e} (relative error {r['period_error']:.1e})")
    t = bench_tables()
    print("\nThe paper's tables (direct collocation, Hermite-Simpson, 1000 knots, 10 s):")
    print(f"  one OCP, median over rows: Table 1 {t['t1_row_median_s']:.3f} s, Table 2 {t['t2_row_median_s']:.3f} s "
          f"(a whole multi-start row: {t['t1_multistart_median_s']:.2f} s, {t['t2_multistart_median_s']:.2f} s)")
    print(f"  both tables, all multi-starts, cache off, 2 workers: {t['both_tables_s']:.1f} s")
    print(f"  Table 1 row 1: collocation {t['collocation_s']:.3f} s vs shooting on the Hamiltonian system "
          f"{t['shooting_s']:.3f} s (ratio {t['shooting_s'] / t['collocation_s']:.1f}x); "
          f"J {t['J_collocation']:.6f} vs {t['J_shooting']:.6f}")
    print("\nBuilding a table's NLP (Table 2 at 1000 knots): pointwise derivatives vs CasADi's differentiation of the "
          "expanded NLP")
    for r in bench_nlp_build():
        print(f"  {r['scheme']:16s} build {r['build_pointwise_s']:.3f} s vs {r['build_casadi_s']:.3f} s "
              f"({r['build_ratio']:.1f}x); one solve {r['solve_pointwise_s']:.3f} s vs {r['solve_casadi_s']:.3f} s "
              f"(ratio {r['solve_ratio']:.2f}); relative difference of the optima {r['dJ']:.1e}")
    r = bench_table_integrators()
    z, g = r["zoh"], r["segments"]
    print("\nIntegrations inside a table row:")
    print(f"  Table 1 E6 loop ({z['holds']} holds): RK4 with step doubling {z['rk4_s']:.3f} s vs CVODES hold by hold "
          f"{z['cvodes_s']:.3f} s ({z['ratio']:.1f}x), both at rtol 1e-10; cost off CVODES at 1e-13 by "
          f"{z['rk4_error']:.1e} vs {z['cvodes_error']:.1e}")
    print(f"  Table 2 certificate ({g['segments']} segments): variational equation {g['variational_s']:.3f} s vs "
          f"ca.jacobian of the flow {g['ca_jacobian_s']:.3f} s ({g['ratio']:.1f}x); ends off rtol 1e-13 by "
          f"{g['variational_error']:.1e} vs {g['ca_jacobian_error']:.1e}; Jacobians differ by "
          f"{g['jacobian_difference']:.1e}")
    print("\nBeyond the paper: lamination L, interpolated feedback u(x) = ubar(x, xi(x)) (Theorem 3)")
    print(f"{'case':12s} {'n':>2s} {'L':>8s} {'feedback':>9s} {'u(x)':>9s} {'linear':>9s} {'OCP solve':>10s} "
          f"{'OCP/u(x)':>9s} {'u(x)/linear':>11s}")
    for r in bench_beyond():
        print(f"{r['case']:12s} {r['n']:2d} {r['lamination_s']:7.1f}s {r['feedback_build_s']:8.1f}s "
              f"{r['eval_ms']:7.3f}ms {r['linear_eval_ms']:7.3f}ms {r['ocp_s']:9.3f}s "
              f"{r['ocp_s'] / (r['eval_ms'] * 1e-3):8.0f}x {r['eval_ms'] / r['linear_eval_ms']:10.1f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
