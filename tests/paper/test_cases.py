"""Every theorem of the paper end to end on its cases (the two examples and a 3-state system): tau(e), NHIM rates,
L, the HJE residual and the closed-loop costs; and the feedback from Table 1's printed states."""

import numpy as np
import pytest

from orbitlib.paper.cases import CASES, analyse_case


def test_the_feedback_at_table_1s_states_reaches_the_optimum_where_it_is_defined():
    """The nonlinear feedback from Table 1's printed states: on every row it can run, its closed-loop cost is the
    optimum (measured <= 1.3e-5), never above the linear controller's; every other row says why it has no cost."""
    from orbitlib.paper.table_feedback import table_feedback

    res = table_feedback("t1")
    ran = [r for r in res.rows if r.J_feedback is not None]
    assert len(ran) >= 8
    for r in ran:
        assert abs(r.feedback_vs_optimal) < 1e-4, r
        assert r.J_feedback <= r.J_linear * (1 + 1e-9), r
    for r in res.rows:
        if r.J_feedback is None:
            assert r.reason, r
            if r.left_at is not None:  # left the region later, or started outside it
                assert r.left_time > 0 or r.reach < np.linalg.norm(r.x[1:]), r


@pytest.mark.parametrize("case", sorted(CASES))
def test_the_paper_end_to_end(case):
    """Issue acceptance for both paper examples and a 3-state system: tau(e), NHIM rates, L with max|omega|,
    the HJE residual and the closed-loop costs (nonlinear feedback vs collocation optimum vs linear PRE feedback)."""
    s = analyse_case(case).summary
    T = s["period"]
    fam = s["continuation"]["family"]
    e = np.array([f["e"] for f in fam])
    assert e.min() < 0 < e.max() and np.all(np.diff(e) > 0)
    assert abs(fam[int(np.argmin(np.abs(e)))]["tau"] - T) < 1e-9  # tau(0) = T (Gamma_0 itself)
    # consistency: the Newton tolerance is 1e-10; the residuals sit at the shooting's noise floor (<= 3e-11 under
    # rounding-level perturbations), so the bound stands 10x above it
    assert max(f["residual"] for f in fam) <= 3e-10
    assert all(min(abs(np.array(f["normal_multipliers_abs"]) - 1)) > 1e-3 for f in fam)  # hyperbolic members
    if case == "satellite":  # the continuation finds its own limit for e > 0
        assert "normal hyperbolicity lost" in s["continuation"]["stop_reason"]
    g0 = s["nhim"]["gamma0"]
    assert 0 < g0["a"] < 1 and g0["closure_angle"] < 1e-8
    assert g0["stable_p0_component_max"] < 1e-8 and g0["stablesubspace_projection_min_sigma"] > 0.05
    for name in ("e_min", "e_max"):
        assert s["nhim"][name]["a"] < 1
    lam = s["lamination"]
    assert lam["max_H"] < 1e-6 * max(1.0, lam["V_max"]) and lam["max_omega"] < 1e-2
    assert lam["valid_fraction"] > 0.4 and "accuracy" not in lam["boundary_reason"]  # L ends for a located reason
    hje = s["hje_residual"]
    assert hje["coverage"] > 0.5 and hje["max_excess"] <= 1.5
    for row in s["costs"]:
        assert row["inside_region"] and row["J_optimal_verified"]
        assert abs(row["feedback_vs_optimal"]) < 1e-2  # within 1 % of the collocation optimum
        assert row["J_nonlinear_feedback"] <= row["J_linear"] * (1 + 1e-6)
