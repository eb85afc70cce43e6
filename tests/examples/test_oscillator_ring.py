"""The ring of Stuart-Landau oscillators (orbitlib.examples.oscillator_ring): its rotating-frame references against
closed forms, and the whole linear analysis against the references (the family the scaling benchmark runs)."""

import os

import numpy as np
import pytest

import orbitlib as ol
from orbitlib.core.hybrid import multiplier_distance
from orbitlib.examples.oscillator_ring import ring_reference, stuart_landau_ring


def test_one_oscillator_has_its_closed_form_multiplier_and_period():
    """N = 1: the period 2 pi / (w - b mu) and the radial multiplier exp(-2 mu T) of the Stuart-Landau oscillator, to
    1e-12 relative; the trivial multiplier is 1."""
    mu, w, b = 0.7, 1.3, 0.4
    ref = ring_reference(1, mu=mu, w=w, b=b)
    T = 2 * np.pi / (w - b * mu)
    assert abs(ref.period - T) < 1e-12 * T
    assert abs(ref.floquet_multipliers[0] - 1) < 1e-12
    assert abs(ref.floquet_multipliers[1] - np.exp(-2 * mu * T)) < 1e-12 * np.exp(-2 * mu * T)


def test_the_reference_riccati_solution_is_stabilizing_and_its_hamiltonian_reciprocal():
    """N = 4 with inputs on two nodes: the closed loop of P_ARE is stable, and the Hamiltonian's multipliers pair with
    their reciprocals (sorted, the i-th smallest times the i-th largest is 1 to 1e-10); the stable half are the closed
    loop's multipliers."""
    ref = ring_reference(4, [0, 2])
    assert np.all(np.abs(ref.closed_loop_multipliers) < 1)
    lam = np.sort(np.abs(ref.hamiltonian_multipliers))
    assert np.abs(lam * lam[::-1] - 1).max() < 1e-10
    k = len(ref.closed_loop_multipliers)
    assert np.allclose(lam[:k], np.sort(np.abs(ref.closed_loop_multipliers)), rtol=1e-8, atol=0)
    with pytest.raises(ValueError, match="node"):
        stuart_landau_ring(4, [4])


def test_the_linear_analysis_matches_the_rotating_frame_at_n_8(monkeypatch):
    """n = 8, m = 4, cache off: the period to 1e-10, the Floquet multipliers to 1e-8 and trace P(t) (constant along the
    orbit) to 1e-8 of trace P_ARE. (This ring once stopped in scipy's sorted Schur form of the Hamiltonian monodromy,
    whose multipliers span 20 decades: the stable subspace now falls back to orthogonal iteration.) The orbit is
    stable, so the hypotheses hold with no Gramian to compute."""
    monkeypatch.setenv("ORBITLIB_CACHE", "off")
    N, nodes = 4, [0, 2]
    system, ref = stuart_landau_ring(N, nodes), ring_reference(N, nodes)
    res = ol.analyse_system(system, ref.z0 + 1e-3, 1.01 * ref.period, np.eye(2 * N - 1), np.eye(system.m),
                            progress=False)
    d = res.as_dict()
    assert abs(d["period"] - ref.period) < 1e-10 * ref.period
    mult = np.array([complex(*v) if isinstance(v, list) else v for v in d["floquet_multipliers"]])
    assert np.abs(np.sort_complex(mult) - np.sort_complex(ref.floquet_multipliers)).max() < 1e-8
    assert abs(d["riccati"]["trace_min"] - ref.trace_P) < 1e-8 * ref.trace_P
    assert abs(d["riccati"]["trace_max"] - ref.trace_P) < 1e-8 * ref.trace_P
    hyp = res.hypotheses
    assert hyp.ok and hyp.controllability_gramian is None and d["hypotheses"]["controllability_gramian_eigenvalues"] is None
    assert os.environ["ORBITLIB_CACHE"] == "off"
    # the JSON's own accuracy measure (two routes to the multipliers) is consistent with the reference's verdict
    checks = d["multiplier_checks"]
    assert checks["transverse_vs_orbit_relative"] < 1e-8 and "note" not in checks
    assert multiplier_distance(ref.floquet_multipliers[1:], mult[1:], relative=True) < 1e-8


def test_the_json_says_when_a_spread_of_multipliers_limits_their_accuracy(monkeypatch):
    """n = 4 at rtol 1e-10: the nontrivial multipliers span 11 decades (down to 3e-18) and the smallest is resolved
    only to ~1e-7 relative. The JSON's two routes (the orbit's variational equation, the transverse A(t)) disagree
    by more than 1e-8 relative and a note names the spread; the reference confirms that 1e-8 is not reached, so the
    note is no false alarm. At the default tolerance neither the note nor the error appears."""
    monkeypatch.setenv("ORBITLIB_CACHE", "off")
    system, ref = stuart_landau_ring(2, [0]), ring_reference(2, [0])
    for rtol, noted in ((1e-10, True), (None, False)):
        kw = {} if rtol is None else {"rtol": rtol}
        d = ol.analyse_system(system, ref.z0 + 1e-3, 1.01 * ref.period, np.eye(3), np.eye(system.m), progress=False,
                              **kw).as_dict()
        mult = np.array([complex(*v) if isinstance(v, list) else v for v in d["floquet_multipliers"]])
        true_rel = multiplier_distance(ref.floquet_multipliers[1:], mult[1:], relative=True)
        checks = d["multiplier_checks"]
        assert ("note" in checks) is noted and (checks["transverse_vs_orbit_relative"] > 1e-8) is noted
        assert (true_rel > 1e-8) is noted, true_rel
        if noted:
            assert "spread" in checks["note"] and "3.44e-18" in checks["note"]


def test_a_slowly_contracting_stable_subspace_is_followed_to_the_end(monkeypatch):
    """n = 24 with one actuated node and weak coupling (k = 0.1): the backward orthogonal iteration for the stable
    subspace contracts by less than half per sweep. It used to stop after a sweep that did not halve the move, and
    the Riccati solver then failed its certificate at 8447 segments; iterated until the move stops shrinking, trace P
    matches the rotating-frame ARE to 1e-8 (measured 3e-13)."""
    monkeypatch.setenv("ORBITLIB_CACHE", "off")
    N, nodes = 12, [0]
    system, ref = stuart_landau_ring(N, nodes, k=0.1), ring_reference(N, nodes, k=0.1)
    d = ol.analyse_system(system, ref.z0 + 1e-3, 1.01 * ref.period, np.eye(2 * N - 1), np.eye(system.m),
                          progress=False).as_dict()
    assert abs(d["riccati"]["trace_max"] - ref.trace_P) < 1e-8 * ref.trace_P
    assert abs(d["riccati"]["trace_min"] - ref.trace_P) < 1e-8 * ref.trace_P


def test_the_multiplier_note_says_when_the_routes_disagree_outright(monkeypatch):
    """The note blames the spread only where the large multipliers agree in absolute terms: with the transverse
    route's multipliers off by 1 % (a model or frame error, not a spread), it says that the routes disagree."""
    from dataclasses import replace

    monkeypatch.setenv("ORBITLIB_CACHE", "off")
    system, ref = stuart_landau_ring(2, [0]), ring_reference(2, [0])
    res = ol.analyse_system(system, ref.z0 + 1e-3, 1.01 * ref.period, np.eye(3), np.eye(system.m), progress=False)
    off = replace(res, hypotheses=replace(res.hypotheses, open_loop_multipliers=1.01 * res.hypotheses.open_loop_multipliers))
    checks = off.as_dict()["multiplier_checks"]
    assert "not even in absolute terms" in checks["note"] and "spread" not in checks["note"]
    assert "note" not in res.as_dict()["multiplier_checks"]
