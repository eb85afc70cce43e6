"""The pointwise derivatives of the trapezoidal and Hermite-Simpson NLPs (orbitlib.control.pointwise) against CasADi's
own derivatives of the same transcription, expanded and differentiated whole (the construction they replace)."""

import casadi as ca
import numpy as np
import pytest

import orbitlib as ol
from orbitlib.control import collocation as C
from orbitlib.control.plant import Plant
from orbitlib.errors import InvalidSettingsError
from orbitlib.paper import systems


def _pre(problem):
    return ol.solve_periodic_riccati(ol.linearize(ol.hamiltonian_system(problem)).periodic_lq())


@pytest.fixture(scope="module")
def plants():
    ms = systems.mass_spring_plant()
    sat = systems.satellite_plant()
    transverse = Plant.from_transverse(systems.satellite_problem())
    return {"mass-spring": (ms, _pre(ms.problem)), "satellite": (sat, _pre(sat.problem)),
            "transverse satellite, no terminal cost": (transverse, None)}


def _reference(plant, terminal, scheme, knots, horizon):
    """The NLP as DirectCollocation built it before: the MX transcription, expanded, CasADi's derivatives."""
    return C.DirectCollocation(plant, scheme=scheme, knots=knots, horizon=horizon, terminal=terminal, tol=1e-10,
                               max_iter=200, derivatives="casadi").solver


def _dense(v):
    return np.array(ca.densify(v), dtype=float)


@pytest.mark.parametrize("scheme", sorted(C._POINTWISE))
@pytest.mark.parametrize("name", ["mass-spring", "satellite", "transverse satellite, no terminal cost"])
def test_pointwise_derivatives_are_casadis_to_rounding(plants, scheme, name):
    plant, ric = plants[name]
    ocp = C.DirectCollocation(plant, scheme=scheme, knots=7, horizon=3.0, terminal=ric)
    ref = _reference(plant, ric, scheme, 7, 3.0)
    rng = np.random.default_rng(7)
    nw, ng = ocp._lbx.size, ocp._ng
    for _ in range(3):
        w = 0.5 + np.abs(rng.standard_normal(nw))  # inside the satellite's bound r > 0.05
        lam, c, sigma = rng.standard_normal(ng), rng.uniform(0.5, 2.0), rng.uniform(0.5, 2.0)
        for fn, args in (("nlp_f", (w, c)), ("nlp_g", (w, c)), ("nlp_grad_f", (w, c)), ("nlp_jac_g", (w, c)),
                         ("nlp_hess_l", (w, c, sigma, lam))):
            got = ocp.solver.get_function(fn)(*args)
            want = ref.get_function(fn)(*args)
            got, want = (got if isinstance(got, (list, tuple)) else [got]), \
                (want if isinstance(want, (list, tuple)) else [want])
            for a, b in zip(got, want):
                a, b = _dense(a), _dense(b)
                assert a.shape == b.shape, fn
                assert np.allclose(a, b, rtol=1e-12, atol=1e-12 * max(1.0, np.max(np.abs(b)))), \
                    (fn, np.max(np.abs(a - b)))  # measured: at most 4e-16 of the largest entry


def test_the_hessian_is_the_upper_triangle_of_a_block_diagonal(plants):
    """Each point couples only its own state and input (no entry between two points), as IPOPT's triangle."""
    plant, ric = plants["satellite"]
    ocp = C.DirectCollocation(plant, scheme="hermite-simpson", knots=9, horizon=2.0, terminal=ric)
    sp = ocp.solver.get_function("nlp_hess_l").sparsity_out(0)
    rows, cols = (np.asarray(v) for v in sp.get_triplet())
    assert np.all(rows <= cols)
    n, m, K = plant.n, plant.m, 9
    point = {}  # variable -> its point: knot k or midpoint K + k
    for k in range(K):
        point.update({k * n + i: k for i in range(n)} | {n * K + k * m + j: k for j in range(m)})
    off = (n + m) * K
    for k in range(K - 1):
        point.update({off + k * n + i: K + k for i in range(n)} | {off + n * (K - 1) + k * m + j: K + k
                                                                    for j in range(m)})
    assert all(point[r] == point[c] for r, c in zip(rows, cols))


@pytest.mark.parametrize("scheme", sorted(C._POINTWISE))
def test_a_solve_reaches_the_reference_optimum(plants, scheme):
    plant, ric = plants["satellite"]
    s0 = plant.state_from_x(np.array([0.0, 0.3, -0.2]))
    ocp = C.DirectCollocation(plant, scheme=scheme, knots=101, horizon=10.0, terminal=ric, tol=1e-10)
    sol = ocp.solve(s0)
    ref = _reference(plant, ric, scheme, 101, 10.0)
    lbx, ubx = ocp._lbx.copy(), ocp._ubx.copy()
    lbx[:plant.n] = ubx[:plant.n] = s0
    w0 = ocp.guess_from_trajectory(np.array([0.0, 10.0]), np.vstack([s0, s0]), np.zeros((2, 1)))
    res = ref(x0=w0, p=1.0, lbx=lbx, ubx=ubx, lbg=0, ubg=0)
    assert ref.stats()["success"]
    assert abs(sol.cost - float(res["f"])) < 1e-9 * sol.cost
    assert np.max(np.abs(sol.w - np.array(res["x"]).ravel())) < 1e-6


def test_derivatives_are_chosen_by_scheme_and_refused_where_there_are_none(plants):
    plant, _ = plants["mass-spring"]
    assert C.DirectCollocation(plant, knots=5).solver.get_function("nlp_hess_l").name() == "hess_lag"
    assert C.DirectCollocation(plant, knots=5, derivatives="casadi").solver.get_function("nlp_hess_l").name() != \
        "hess_lag"
    for scheme, bad in (("legendre", "pointwise"), ("trapezoidal", "symbolic")):
        with pytest.raises(InvalidSettingsError, match="derivatives must be"):
            C.DirectCollocation(plant, knots=5, scheme=scheme, derivatives=bad)


@pytest.mark.parametrize("budget", [1, 150])
def test_chunked_and_point_by_point_maps_give_the_same_derivatives(plants, monkeypatch, budget):
    """A big model's per-point functions are mapped point by point (budget 1: no chunk expanded), a medium one's in
    small chunks with a remainder (budget 150: a few points per chunk, 27 points in all)."""
    from orbitlib.control import pointwise

    plant, ric = plants["satellite"]
    ref = _reference(plant, ric, "hermite-simpson", 14, 3.0)
    monkeypatch.setattr(pointwise, "CHUNK_INSTRUCTIONS", budget)
    ocp = C.DirectCollocation(plant, scheme="hermite-simpson", knots=14, horizon=3.0, terminal=ric)
    rng = np.random.default_rng(3)
    w, lam = 0.5 + np.abs(rng.standard_normal(ocp._lbx.size)), rng.standard_normal(ocp._ng)
    for fn, args in (("nlp_jac_g", (w, 1.0)), ("nlp_hess_l", (w, 1.0, 0.8, lam)), ("nlp_grad_f", (w, 1.0))):
        got, want = ocp.solver.get_function(fn)(*args), ref.get_function(fn)(*args)
        got, want = (got if isinstance(got, (list, tuple)) else [got]), (want if isinstance(want, (list, tuple))
                                                                          else [want])
        for a, b in zip(got, want):
            assert np.allclose(_dense(a), _dense(b), rtol=1e-12, atol=1e-12 * max(1.0, np.max(np.abs(_dense(b)))))
