"""orbitlib: optimal orbital stabilization of periodic orbits (Beck & Sakamoto), made computable.

The pipeline, one module per concept of the paper:

* :mod:`orbitlib.system` - ``z' = f(z) + g(z) u`` (eq. controlSys) and transverse form (eq. controlSys_transformed)
* :mod:`orbitlib.orbit` - the periodic orbit of the unforced system
* :mod:`orbitlib.frame` - Hale's moving orthonormal frame (eq. def_trafo_Hale)
* :mod:`orbitlib.problem` - the cost (eq. cost_new_coordinates) and Problem 1
* :mod:`orbitlib.conventions` - time/phase conventions and the paper's normalisation
* :mod:`orbitlib.hamiltonian` - ``H``, ``ubar`` and ``X_H`` (eq. hamiltoniansys), Lemma 3.1
* :mod:`orbitlib.linearization` - ``calH(t)`` (eq. lin_hamiltoniansys) and its blocks
* :mod:`orbitlib.monodromy` - ``DPhi_H(T)`` and ``M_Ham`` (Lemma 3.2, Proposition 3.2)
* :mod:`orbitlib.riccati` - the periodic Riccati equation (eq. p1Riccati, Proposition A.2)
* :mod:`orbitlib.hypotheses` - stabilizability / detectability (Theorem 5.5, Definition A.2)
* :mod:`orbitlib.examples` - the paper's examples and systems it does not treat
"""

from .errors import *  # noqa: F401,F403
from .system import ControlSystem, TransverseSystem
from .problem import OrbitalProblem, QuadraticCost
from .orbit import PeriodicOrbit, find_periodic_orbit
from .frame import MovingFrame, hale_frame, transverse_system
from .hamiltonian import HamiltonianSystem, hamiltonian_system
from .linearization import LinearizationAlongOrbit, linearize
from .monodromy import MonodromyResult, monodromy
from .riccati import PeriodicLQ, PeriodicRiccatiSolution, solve_periodic_riccati
from .hypotheses import HypothesisReport, check_hypotheses

__version__ = "0.1.0"

__all__ = [
    "ControlSystem", "TransverseSystem", "OrbitalProblem", "QuadraticCost", "PeriodicOrbit", "find_periodic_orbit",
    "MovingFrame", "hale_frame", "transverse_system", "HamiltonianSystem", "hamiltonian_system",
    "LinearizationAlongOrbit", "linearize", "MonodromyResult", "monodromy", "PeriodicLQ",
    "PeriodicRiccatiSolution", "solve_periodic_riccati", "HypothesisReport", "check_hypotheses",
]
