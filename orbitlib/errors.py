"""Typed errors of :mod:`orbitlib`.

Every failure a user can cause with bad input, or that a hypothesis of the paper can cause, is raised as
a subclass of :class:`OrbitlibError` with a message that says what is wrong and what to do. Numerical
routines never return a silent NaN.
"""

from __future__ import annotations

__all__ = [
    "OrbitlibError",
    "InvalidSystemError",
    "InvalidCostError",
    "OrbitNotClosedError",
    "OrbitIsEquilibriumError",
    "OutsideTubeError",
    "UnitCircleMultiplierError",
    "NotStabilizableError",
    "NotDetectableError",
    "RiccatiAccuracyError",
    "IntegrationError",
    "IpoptError",
    "ImpactError",
    "GrazingImpactError",
    "ZenoError",
    "SingularResetError",
    "CompilationError",
    "ControllerExportError",
    "ShootingError",
    "ContinuationError",
    "OutsideRegionError",
    "LaminationError",
    "SystemFileError",
    "OutputFileError",
    "InvalidSettingsError",
    "NotebookError",
    "MultiplierAccuracyError",
    "NonIsolatedOrbitError",
    "SeriesError",
    "SeriesInputError",
    "SeriesAccuracyError",
]


class OrbitlibError(Exception):
    """Base class of all errors raised by orbitlib."""


class InvalidSystemError(OrbitlibError, ValueError):
    """The control system ``z' = f(z) + g(z) u`` (eq. (1) [controlSys]) is malformed (shapes, symbols, NaN)."""


class InvalidCostError(OrbitlibError, ValueError):
    """The cost weights violate the paper's standing assumptions (Q(x0) >= 0, R > 0, shapes)."""


class OrbitNotClosedError(OrbitlibError):
    """Shooting did not find a closed orbit near the guess: the flow does not return to its start."""

    def __init__(self, message: str, closure_error: float | None = None):
        super().__init__(message)
        self.closure_error = closure_error


class ImpactError(OrbitlibError):
    """A hybrid system's impact is not where a hybrid orbit needs it: the guard is never reached within the bounded
    time, the flow crosses the guard before the orbit's impact, or the reset lands where ``guard <= 0``."""


class GrazingImpactError(ImpactError):
    """The flow meets the guard tangentially (``Dguard f -> 0``): the saltation matrix is unbounded."""


class ZenoError(ImpactError):
    """Impacts accumulate: the flight times between them shrink geometrically towards 0 (Zeno behaviour)."""


class SingularResetError(ImpactError):
    """The transverse jump ``Pi`` of a hybrid orbit is (near) singular, so the jump of the Hamiltonian system
    ``(xa, pa) -> (Pi xa, Pi^-T pa)`` does not exist (a rank-deficient reset, e.g. massless legs)."""


class OrbitIsEquilibriumError(OrbitlibError):
    """The orbit search converged to an equilibrium (``f(z) = 0``), not to a periodic orbit."""


class OutsideTubeError(OrbitlibError, ValueError):
    """A state lies outside the tube around the orbit on which eq. (3) [def_trafo_Hale] is one-to-one."""


class UnitCircleMultiplierError(OrbitlibError):
    """The monodromy matrix of Ham(t) has multipliers on the unit circle (Proposition I.1 does not apply)."""

    def __init__(self, message: str, multipliers=None):
        super().__init__(message)
        self.multipliers = multipliers


class NotStabilizableError(OrbitlibError):
    """The pair (A(t), Rbar(t)) is not stabilizable (Definition I.2 (iii)); names the uncontrollable multipliers."""

    def __init__(self, message: str, uncontrollable_multipliers=None):
        super().__init__(message)
        self.uncontrollable_multipliers = uncontrollable_multipliers


class NotDetectableError(OrbitlibError):
    """The pair (Q(t), A(t)) is not detectable (Definition I.2 (iv)); names the unobservable multipliers."""

    def __init__(self, message: str, unobservable_multipliers=None):
        super().__init__(message)
        self.unobservable_multipliers = unobservable_multipliers


class RiccatiAccuracyError(OrbitlibError):
    """The periodic Riccati solution did not reach the requested residual with the allowed segments."""


class IntegrationError(OrbitlibError):
    """An ODE integration (CVODES) failed or returned non-finite values."""


class IpoptError(OrbitlibError):
    """IPOPT did not solve the optimal control problem; ``status`` is IPOPT's return status."""

    def __init__(self, message: str, status: str = "", iterations: int = -1):
        super().__init__(message)
        self.status = status
        self.iterations = iterations


class CompilationError(OrbitlibError):
    """Exported C code could not be compiled or loaded (no compiler, a compiler error or timeout, a library that
    does not load)."""


class ControllerExportError(OrbitlibError):
    """The deployable controller ``u = feedback(z)`` cannot be exported for these inputs (no Hale frame, a problem
    built on another frame, a gain that its table does not resolve), or its compiled C does not reproduce the Python
    coordinates and feedback at the check states."""


class ShootingError(OrbitlibError):
    """Shooting on the Hamiltonian system (the stable-manifold boundary value problem) did not converge."""


class ContinuationError(OrbitlibError):
    """The continuation of Gamma(e) failed (the Newton corrector did not converge, the step collapsed)."""


class OutsideRegionError(OrbitlibError, ValueError):
    """The state lies outside the region where the lamination L was computed (the feedback is not defined there)."""


class LaminationError(OrbitlibError):
    """The lamination could not be computed or lost projectability before covering the requested region."""


class SystemFileError(OrbitlibError, ValueError):
    """The system file is missing a name or defines one with the wrong type or shape."""


class OutputFileError(OrbitlibError, ValueError):
    """An output target (``--json FILE``, ``--export-feedback DIR``) cannot be written safely: empty, the system file
    itself, a directory, a device, a FIFO or socket, or not writable. Checked before any computation."""


class InvalidSettingsError(OrbitlibError, ValueError):
    """A settings object or keyword of a computation (a lamination, an optimal control problem) is malformed."""


class NotebookError(OrbitlibError):
    """A notebook of the book failed to execute (the message holds each failing cell's error and traceback)."""


class MultiplierAccuracyError(OrbitlibError):
    """Floquet or Hamiltonian multipliers could not be computed to their stated accuracy (reciprocal pairs, trivial
    multiplier, symplecticity or the determinant check failed); ``certificate`` holds the measured values."""

    def __init__(self, message: str, certificate=None):
        super().__init__(message)
        self.certificate = certificate


class NonIsolatedOrbitError(OrbitlibError):
    """The orbit is not isolated: its trivial Floquet multiplier 1 is not simple, so it belongs to a continuous family
    (a conservative system); select one by a condition or give it in closed form (``orbit_from_function``)."""

    def __init__(self, message: str, floquet_multipliers=None):
        super().__init__(message)
        self.floquet_multipliers = floquet_multipliers


class SeriesError(OrbitlibError):
    """Base class of the errors of the power-series solution."""


class SeriesInputError(SeriesError, ValueError):
    """Bad arguments to :func:`~orbitlib.synthesis.series.solve_series` (degree, phases, a Riccati solution of another problem)."""


class SeriesAccuracyError(SeriesError):
    """The series coefficients are not resolved in ``x0`` with the allowed number of phases."""
