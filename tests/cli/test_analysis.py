"""The one-call pipeline (orbitlib.analyse_system): its stages' objects, the command line's JSON, partial results."""

import numpy as np
import pytest

import orbitlib as ol
from orbitlib.cli import analyse


def _vdp():
    return ol.ControlSystem(f=lambda z: [z[1], (1 - z[0] ** 2) * z[1] - z[0]], g=lambda z: [[0.0], [1.0]], n=2, m=1,
                            name="Van der Pol")


def test_the_stages_objects_and_the_json_agree():
    run = ol.analyse_system(_vdp(), [2.0, 0.0], 6.6, Q=[[1.0]], R=[[1.0]], progress=False)
    assert run.hypotheses.ok and run.riccati.residual < 1e-8
    out = run.as_dict()
    assert out["period"] == run.orbit.period and out["riccati"]["P0"] == run.riccati(0.0).tolist()
    assert list(out["timings"]["stages_s"]) == list(ol.analysis.STAGES)
    # the command line's analysis is this call's JSON
    spec = {"name": "Van der Pol", "n": 2, "m": 1, "f": lambda z: [z[1], (1 - z[0] ** 2) * z[1] - z[0]],
            "g": lambda z: [[0.0], [1.0]], "Q": np.array([[1.0]]), "R": np.array([[1.0]]),
            "z_guess": np.array([2.0, 0.0]), "period_guess": 6.6}
    cli = analyse(spec, progress=False)
    for key in ("period", "floquet_multipliers", "hamiltonian_multipliers", "hypotheses", "riccati", "frame"):
        assert cli[key] == out[key], key


def test_a_failing_stage_carries_the_stages_that_finished():
    with pytest.raises(ol.InvalidCostError) as err:
        ol.analyse_system(_vdp(), [2.0, 0.0], 6.6, Q=[[-1.0]], R=[[1.0]], progress=False)
    partial = err.value.partial
    assert "frame" in partial and "period" in partial and "riccati" not in partial and "timings" not in partial
