"""orbitlib: optimal orbital stabilization of periodic orbits (Beck & Sakamoto), made computable.

The package is layered; each layer imports only the ones below it (checked by import-linter in the tests):

1. :mod:`orbitlib.core` - the generic theory along one orbit: system (eq. (1) [controlSys]), orbit, Hale frame
   (eq. (3) [def_trafo_Hale]), cost and Problem 1, ``H`` and ``X_H`` (eq. (7) [hamiltoniansys]), ``calH(t)``
   (eq. (8) [lin_hamiltoniansys]), monodromy (Proposition 1), periodic Riccati equation (eq. (11) [p1Riccati]),
   hypotheses (Theorem 3);
2. :mod:`orbitlib.synthesis` - the nonlinear feedback: continuation of ``Gamma(e)`` (Proposition 2), NHIM
   (Theorem 1), lamination ``L`` (Proposition 3), feedback and HJE residual (Theorem 3), shooting;
   :mod:`orbitlib.control` - plants, closed-loop simulation, direct collocation, cost comparisons;
3. :mod:`orbitlib.examples` - systems the paper does not treat;
4. :mod:`orbitlib.paper` - the paper's examples, registry, tables, figures, errata and cases;
   :mod:`orbitlib.analysis` - the whole pipeline for your own system in one call (:func:`~orbitlib.analysis.analyse_system`);
5. :mod:`orbitlib.cli` (``python -m orbitlib analyse``, a thin shell around :func:`~orbitlib.analysis.analyse_system`) and
   :mod:`orbitlib.reproduction` (the make targets).

Everything a user of their own system needs is importable from here (``import orbitlib as ol``); every exception
is a subclass of :class:`~orbitlib.errors.OrbitlibError` defined in :mod:`orbitlib.errors`.
"""

import os as _os
import signal as _signal
import sys as _sys

_argv = list(getattr(_sys, "orig_argv", _sys.argv))  # the interpreter's own options come before -m
if ("-m" in _argv and _argv[_argv.index("-m") + 1:][:1] == ["orbitlib"]) or \
        _os.path.basename(_sys.argv[0] if _sys.argv else "") == "orbitlib":
    # the command line (`python -m orbitlib`, the `orbitlib` script): Ctrl-C during the imports below (numpy, scipy,
    # CasADi: about a second) ends the run with one line and status 130, as at every later stage (orbitlib.cli)
    def _interrupted_at_start_up(signum, frame):  # pragma: no cover - exercised by a subprocess test
        _os.write(2, b"error: interrupted (Ctrl-C) during start-up; no results written\n")
        _os._exit(130)

    _signal.signal(_signal.SIGINT, _interrupted_at_start_up)
del _argv

from .errors import *  # noqa: F401,F403,E402
from .errors import __all__ as _errors_all
from .core.system import ControlSystem, TransverseSystem
from .core.problem import OrbitalProblem, QuadraticCost
from .core.orbit import PeriodicOrbit, find_periodic_orbit, orbit_from_function
from .core.frame import MovingFrame, hale_frame, transverse_system
from .core.hamiltonian import HamiltonianSystem, hamiltonian_system
from .core.linearization import LinearizationAlongOrbit, linearize
from .core.monodromy import MonodromyResult, monodromy
from .core.riccati import PeriodicLQ, PeriodicRiccatiSolution, solve_periodic_riccati
from .core.hypotheses import HypothesisReport, check_hypotheses
from .core.hybrid import HybridOrbit, HybridSystem, find_hybrid_orbit, poincare_multipliers, saltation_matrix
from .core.hybrid_riccati import HybridRiccati, HybridTransverse, hybrid_riccati, hybrid_transverse
from .synthesis.continuation import InvariantCircle, OrbitFamily, continue_family, invariant_circle
from .synthesis.nhim import NHIMSplitting, nhim_splitting
from .synthesis.lamination import Lamination, LaminationRegion, LaminationSettings, compute_lamination
from .synthesis.feedback import LaminationFeedback, hje_residual, lamination_feedback
from .synthesis.hybrid_series import HybridSeriesSolution, solve_hybrid_series
from .synthesis.series import SeriesSolution, solve_series
from .control.shooting import ShootingSolution, cost_to_go_by_shooting
from .control.plant import Plant
from .control.simulate import (ClosedLoopResult, converged_linear_cost, simulate_feedback, simulate_linear_feedback,
                               simulate_state_feedback)
from .control.collocation import DirectCollocation, MultiStartResult, OCPSettings, OCPSolution, multistart
from .control.costs import CostComparison, compare_costs
from .analysis import HybridAnalysis, SystemAnalysis, analyse_system

__version__ = "0.2.0"

__all__ = [
    # core
    "ControlSystem", "TransverseSystem", "OrbitalProblem", "QuadraticCost", "PeriodicOrbit", "find_periodic_orbit",
    "orbit_from_function", "MovingFrame", "hale_frame", "transverse_system", "HamiltonianSystem",
    "hamiltonian_system", "LinearizationAlongOrbit", "linearize", "MonodromyResult", "monodromy", "PeriodicLQ",
    "PeriodicRiccatiSolution", "solve_periodic_riccati", "HypothesisReport", "check_hypotheses",
    # hybrid orbits (impacts)
    "HybridSystem", "HybridOrbit", "find_hybrid_orbit", "saltation_matrix", "poincare_multipliers",
    "HybridTransverse", "hybrid_transverse", "HybridRiccati", "hybrid_riccati", "HybridSeriesSolution",
    "solve_hybrid_series",
    # synthesis
    "InvariantCircle", "OrbitFamily", "continue_family", "invariant_circle", "NHIMSplitting", "nhim_splitting",
    "Lamination", "LaminationRegion", "LaminationSettings", "compute_lamination", "LaminationFeedback",
    "lamination_feedback", "hje_residual", "SeriesSolution", "solve_series", "ShootingSolution", "cost_to_go_by_shooting",
    # control
    "Plant", "ClosedLoopResult", "simulate_feedback", "simulate_linear_feedback", "simulate_state_feedback",
    "converged_linear_cost", "DirectCollocation", "OCPSettings", "OCPSolution", "MultiStartResult", "multistart",
    "CostComparison", "compare_costs",
    # the whole pipeline in one call
    "SystemAnalysis", "HybridAnalysis", "analyse_system",
    # errors
    *_errors_all,
]
