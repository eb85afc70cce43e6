"""Proposition 3: the lamination L swept from the stable fibres (H = 0, omega|L = 0, dV = p dx), its time
reparametrisation, its extension and its adaptive seeding."""

import numpy as np

import orbitlib as ol
from orbitlib.paper.cases import CASES
from orbitlib.synthesis.lamination import _box_factor


def test_lamination_checks(ms_lamination):
    """Proposition 3: H = 0 on L, omega|L = 0, dV = p dx, projectable region."""
    lam, _ = ms_lamination
    x, p, V = lam.samples()
    assert lam.max_H < 1e-6 * max(1.0, V.max()) and lam.max_omega < 1e-3 and lam.max_dV_mismatch <= 1e-4
    assert np.all(V >= -1e-14)
    assert x[:, 1].min() < -0.5 and x[:, 1].max() > 1.0  # the region reaches well beyond the linear regime
    near = (np.abs(x[:, 1]) < 2e-3) & (np.abs(x[:, 1]) > 1e-4)
    assert near.any()
    lam_ric = ol.solve_periodic_riccati(ol.linearize(lam.hamiltonian).periodic_lq())
    V_lin = 0.5 * lam_ric(x[near, 0])[:, 0, 0] * x[near, 1] ** 2  # V = 1/2 P x1^2 + O(x1^3) near the orbit
    assert np.max(np.abs(V[near] / V_lin - 1)) < 1e-2


def test_box_factor_freezes_trajectories_at_the_faces():
    """The time reparametrisation of the backward sweep: 1 inside, 0 on the faces of the box."""
    import casadi as ca

    q = ca.SX.sym("q", 4)
    fn = ca.Function("phi", [q], [_box_factor(q, 2, np.array([-1.0]), np.array([2.0]), 1e3, 1e-2)])
    assert abs(float(fn([0, 0.5, 0, 0])) - 1.0) < 1e-12
    assert float(fn([0, -1.0, 0, 0])) == 0.0 and float(fn([0, 2.0, 0, 0])) == 0.0
    assert 0.0 < float(fn([0, 1.995, 0, 0])) < 0.3


def test_an_extended_sweep_continues_its_trajectories():
    """L's sweep that ends before the requested radius is extended by continuing its trajectories from their last
    samples (the reparametrised flow is autonomous): the same samples as one sweep over the whole grid."""
    from dataclasses import replace

    from orbitlib.synthesis.lamination import _sweep, compute_lamination

    c = CASES["mass-spring"]
    ham = ol.hamiltonian_system(c.problem())
    ric = ol.solve_periodic_riccati(ol.linearize(ham).periodic_lq())
    lam = compute_lamination(ham, ric, c.lamination)
    assert lam.refinements == 1 and lam.s[-1] > 1.9 * c.lamination.s_max  # it was extended once
    ref, _ = _sweep(ham, ric, replace(c.lamination, s_max=lam.s[-1], s_samples=lam.q.shape[2]), None, None)
    assert np.array_equal(np.isfinite(lam.V), np.isfinite(ref.V))
    both = np.isfinite(lam.V)
    assert np.max(np.abs(lam.V[both] - ref.V[both])) <= 1e-9 * np.max(ref.V[both])
    assert np.max(np.abs(lam.q[both] - ref.q[both])) <= 1e-9


def test_seeds_are_added_where_neighbouring_trajectories_drift_apart():
    """The adaptive seeding's rule on made-up trajectories: a midpoint between neighbours whose x0 or |xa| drift apart
    by more than twice the base spacing, none where they stay together or beyond the cap, the largest first."""
    from orbitlib.synthesis.lamination import _seeds_to_add

    T, phases, fine = 2 * np.pi, 64, 256  # seeds every 4 fine phases, a midpoint is 2 fine phases on
    h0 = T / phases
    idx = np.arange(0, fine, 4)
    s = np.linspace(0, 1, 5)
    q = np.zeros((len(idx), 1, len(s), 4))
    q[..., 0] = (idx * T / fine)[:, None, None]
    q[..., 1] = 0.1 + s  # all at the same |xa|: no drift
    q[3, 0, :, 0] += 3 * h0 * s  # seed 3 runs away in x0 from seeds 2 and 4
    q[6, 0, :, 1] *= 1 + s  # seed 6 grows faster than its neighbours (by half at the end: 5 h0)
    got = _seeds_to_add(q, idx, 2, fine, T, h0, cap=10.0, budget=10)
    assert set(got) == {idx[2] + 2, idx[3] + 2, idx[5] + 2, idx[6] + 2}
    assert len(_seeds_to_add(q, idx, 2, fine, T, h0, cap=10.0, budget=1)) == 1
    assert _seeds_to_add(q, idx, 2, fine, T, h0, cap=0.05, budget=10).size == 0  # all beyond the cap
    assert _seeds_to_add(q, idx, 1, fine, T, h0, cap=10.0, budget=10).size == 0  # no interval of that spacing


def test_adaptive_seeding_reaches_farther_where_the_sweep_stretches(ms):
    """Table 1's mass-spring at radius 100: the backward flow stretches the seeds' ring where the input has little
    authority (x0 near 0 and pi); adaptive seeds in theta extend the feedback's region there, and L's checks hold on
    the added trajectories."""
    from orbitlib.synthesis.feedback import lamination_feedback
    from orbitlib.synthesis.lamination import LaminationSettings, compute_lamination

    problem, ham, ric = ms
    base = LaminationSettings(phases=64, s_samples=201, radius=100.0)
    reach = {}
    for adapt in (0, 3):
        lam = compute_lamination(ham, ric, base, adapt=adapt, max_seeds=256)
        assert np.all(np.diff(lam.theta) > 0) and lam.theta.size == (64 if adapt == 0 else 256)
        # measured: max_H 2e-8 / 4e-8, max_omega 1e-10 / 2e-7 (the added seeds are where the flow stretches most)
        assert lam.max_H < 1e-6 and lam.max_omega < 1e-5 and lam.max_dV_mismatch < 1e-4, lam
        reach[adapt] = lamination_feedback(lam, ric).reach([0.0, 1.0])
    assert reach[3] > 1.5 * reach[0], reach
