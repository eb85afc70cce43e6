"""Hypotheses of Theorem 3: stabilizability, detectability, Gramians (Definition I.2)."""

import numpy as np
import pytest

import orbitlib as ol
from orbitlib.errors import NotDetectableError, NotStabilizableError
from orbitlib.core.hypotheses import controllability_gramian
from orbitlib.core.riccati import PeriodicLQ


def test_mass_spring_gramian_is_the_printed_integral(ms_lin):
    """Section 6.1: W_c(t0, t1) = 1/4 int sin^4; over one period 3 pi / 16; over [0, pi/2] 3 pi / 64."""
    lq = ms_lin.periodic_lq()
    assert np.isclose(controllability_gramian(lq, 0, 2 * np.pi)[0, 0], 3 * np.pi / 16, rtol=1e-9)
    assert np.isclose(controllability_gramian(lq, 0, np.pi / 2)[0, 0], 3 * np.pi / 64, rtol=1e-9)
    rep = ol.check_hypotheses(lq)
    assert rep.ok and rep.stabilizable and rep.detectable


def test_satellite_double_multiplier_one_is_controllable(sat_lin):
    """A = [[0, 1], [-1, 0]] has M_A = I; W_c(0, 2 pi) = 1/4 int e^{As} e2 e2^T e^{A^T s} ds = (pi/4) I."""
    rep = ol.check_hypotheses(sat_lin.periodic_lq())
    assert np.allclose(rep.open_loop_multipliers, 1.0, atol=1e-9)
    assert np.allclose(rep.controllability_gramian, np.pi / 4 * np.eye(2), atol=1e-9)
    assert rep.ok


def test_uncontrollable_unstable_multiplier_is_reported():
    lq = PeriodicLQ.from_callables(np.diag([0.5, -1.0]), np.array([[0.0], [1.0]]), np.eye(2), [[1.0]], 2.0)
    rep = ol.check_hypotheses(lq)
    assert not rep.stabilizable and rep.detectable
    (lam, measure), = rep.uncontrollable
    assert np.isclose(lam, np.exp(0.5 * 2.0), rtol=1e-8) and measure < 1e-9
    assert "NOT stabilizable" in rep.messages()[0]
    with pytest.raises(NotStabilizableError) as exc:
        rep.raise_for_failure()
    assert np.isclose(exc.value.uncontrollable_multipliers[0], np.exp(1.0), rtol=1e-8)


def test_uncontrollable_stable_multiplier_is_harmless():
    lq = PeriodicLQ.from_callables(np.diag([-0.5, 0.2]), np.array([[0.0], [1.0]]), np.eye(2), [[1.0]], 2.0)
    assert ol.check_hypotheses(lq).stabilizable


def test_unobservable_unstable_multiplier_is_reported():
    lq = PeriodicLQ.from_callables(np.diag([0.3, -1.0]), np.eye(2), np.diag([0.0, 1.0]), np.eye(2), 2.0)
    rep = ol.check_hypotheses(lq)
    assert rep.stabilizable and not rep.detectable
    with pytest.raises(NotDetectableError):
        rep.raise_for_failure()


def test_three_state_example_is_open_loop_unstable_but_stabilizable(hopf3):
    rep = ol.check_hypotheses(hopf3["lin"].periodic_lq())
    assert np.max(np.abs(rep.open_loop_multipliers)) > 1.5
    assert rep.ok


def test_weights_decades_apart_are_named_before_any_integration():
    """Q = 1e12, R = 1e-12: the segments a growth of sqrt(|Q| |Rbar|) ~ 1e12 per unit time would need are not
    attempted; the weights' scale is named (InvalidCostError), at once."""
    from orbitlib.errors import InvalidCostError

    lq = PeriodicLQ.from_callables(np.diag([0.3, -1.0]), np.array([[0.0], [1.0]]), 1e12 * np.eye(2), [[1e-12]], 2.0)
    with pytest.raises(InvalidCostError, match="weights' scale"):
        ol.check_hypotheses(lq)
