"""Control systems ``z' = f(z) + g(z) u`` (eq. (1) [controlSys]), transverse form (eq. (4) [controlSys_transformed]).

Time and phase convention (used everywhere in orbitlib, see also :mod:`orbitlib.core.conventions`):
physical time ``t``; the phase ``x0`` is measured in time units along the orbit, so ``x0' = 1`` on the
orbit and every function is ``T``-periodic in ``x0`` with ``T`` the orbit's physical period. The paper
normalises ``T = 1`` in Sections 2-5 and keeps ``T = 2 pi`` in its examples; both are the special cases
``period=1`` and ``period=2*pi`` here.

User functions ``f(z)``, ``g(z)`` (and ``psi(x)`` for a coordinate change) are plain Python callables
written with arithmetic and ``casadi`` functions (``casadi.sin``, ``casadi.sqrt``, ...), which work on
floats and on CasADi symbols. They are evaluated once on symbols and compiled, so automatic
differentiation applies.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Callable

import casadi as ca
import numpy as np

from ..errors import InvalidSystemError, OutsideTubeError
from .expressions import as_column, as_matrix, check_not_nan_everywhere, compile_state_functions, shared_subexpressions

MIN_DOMAIN = 0.05  # the smallest det Dpsi ratio at which the moving coordinates are trusted (MovingFrame.to_x)

__all__ = ["ControlSystem", "TransverseSystem", "TransverseParts", "PeriodicLemmaReport"]


@dataclass(frozen=True)
class ControlSystem:
    """The control-affine system ``z' = f(z) + g(z) u`` of eq. (1) [controlSys], ``z`` in R^n, ``u`` in R^m.

    The constructor compiles ``f`` and ``g`` on CasADi symbols and checks their shapes.

    Attributes
    ----------
    f : callable
        ``f(z)`` returning ``n`` expressions (list, array or CasADi column), written with arithmetic and casadi
        functions.
    g : callable
        ``g(z)`` returning an ``n x m`` nested list (or CasADi matrix).
    n, m : int
        State and input dimensions (``n >= 2``, ``m >= 1``).
    name : str
        A label used in reports.

    Raises
    ------
    InvalidSystemError
        Dimensions that are not integers or too small, ``f``/``g`` not callable, of the wrong shape, not evaluable on
        CasADi symbols or NaN everywhere.
    """

    f: Callable
    g: Callable
    n: int
    m: int
    name: str = "system"

    def __post_init__(self):
        for name, low in (("n", 2), ("m", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
                raise InvalidSystemError(f"{name} must be an integer, got {v!r} ({type(v).__name__})")
        if self.n < 2:
            raise InvalidSystemError(f"a periodic orbit needs n >= 2 states, got n = {self.n}")
        if self.m < 1:
            raise InvalidSystemError(f"need at least one input (m >= 1), got m = {self.m}")
        for name in ("f", "g"):
            if not callable(getattr(self, name)):
                raise InvalidSystemError(f"{name} must be a function of z, got {type(getattr(self, name)).__name__}")
        _ = self.functions  # validates shapes once

    @cached_property
    def functions(self) -> tuple[ca.Function, ca.Function]:
        """Compiled CasADi functions ``(f, g)`` of the state."""
        return compile_state_functions(self.n, {"f(z)": lambda z: as_column(self.f(z), self.n, "f(z)"),
                                                "g(z)": lambda z: as_matrix(self.g(z), self.n, self.m, "g(z)")},
                                       "casadi.sin, casadi.sqrt, ...")

    @cached_property
    def drift_jacobian_fn(self) -> ca.Function:
        """``z -> Df(z)``, the Jacobian of the unforced vector field (``n x n``)."""
        z = ca.SX.sym("z", self.n)
        return ca.Function("Df", [z], [ca.jacobian(self.functions[0](z), z)])

    def drift(self, z) -> np.ndarray:
        """``f(z)`` as a numpy vector.

        Parameters
        ----------
        z : array_like
            State, shape ``(n,)``.

        Returns
        -------
        numpy.ndarray
            ``f(z)``, shape ``(n,)``.
        """
        return np.array(self.functions[0](np.asarray(z, dtype=float)), dtype=float).reshape(-1)

    def input_matrix(self, z) -> np.ndarray:
        """``g(z)`` as a numpy ``n x m`` array.

        Parameters
        ----------
        z : array_like
            State, shape ``(n,)``.

        Returns
        -------
        numpy.ndarray
            ``g(z)``, shape ``(n, m)``.
        """
        return np.array(self.functions[1](np.asarray(z, dtype=float)), dtype=float).reshape(self.n, self.m)

    def rhs(self, z, u) -> np.ndarray:
        """``f(z) + g(z) u``, the right-hand side of eq. (1) [controlSys].

        Parameters
        ----------
        z : array_like
            State, shape ``(n,)``.
        u : array_like
            Input, shape ``(m,)``.

        Returns
        -------
        numpy.ndarray
            ``z'``, shape ``(n,)``.
        """
        return self.drift(z) + self.input_matrix(z) @ np.asarray(u, dtype=float).reshape(-1)


@dataclass(frozen=True)
class TransverseParts:
    """The pieces of eq. (4) [controlSys_transformed] at a state: ``f0, fa, A, g0, ga`` and ``f0tilde`` (Lemma 1 (iv)).

    Attributes
    ----------
    f0 : float
        ``f0(x)``, the deviation of ``x0'`` from 1 without input.
    fa : numpy.ndarray
        ``fa(x) = F_a(x) - A(x0) xa``, the nonlinear part of the transverse drift, shape ``(n - 1,)``.
    A : numpy.ndarray
        ``A(x0)``, the linearization of the transverse drift on the orbit, shape ``(n - 1, n - 1)``.
    g0 : numpy.ndarray
        First row of ``G(x)``, shape ``(m,)``.
    ga : numpy.ndarray
        Transverse rows of ``G(x)``, shape ``(n - 1, m)``.
    f0tilde : numpy.ndarray
        ``f0tilde(x0)`` with ``f0 = f0tilde^T xa + O(|xa|^2)``, shape ``(n - 1,)``.
    """

    f0: float
    fa: np.ndarray
    A: np.ndarray
    g0: np.ndarray
    ga: np.ndarray
    f0tilde: np.ndarray


@dataclass(frozen=True)
class PeriodicLemmaReport:
    """Numerical check of Lemma 1 (i)-(iv) for a transverse system (maxima over sampled phases).

    Attributes
    ----------
    periodicity_error : float
        (i): ``|F(x0 + T, xa) - F(x0, xa)|`` and the same for ``G``.
    f0_on_orbit : float
        (ii): ``|f0|`` at ``xa = 0``.
    fa_on_orbit, dfa_on_orbit : float
        (iii): ``|fa|`` and ``|d fa / d xa|`` at ``xa = 0``.
    f0_linear_remainder : float
        ``|f0 - f0tilde^T xa| / |xa|^2``, bounded by (iv).
    x0_rate_error : float
        ``|x0' - 1|`` on the orbit.
    """

    periodicity_error: float
    f0_on_orbit: float
    fa_on_orbit: float
    dfa_on_orbit: float
    f0_linear_remainder: float
    x0_rate_error: float

    def passed(self, tol: float = 1e-8) -> bool:
        """Whether every item of Lemma 1 holds to ``tol``.

        Parameters
        ----------
        tol : float, optional
            Bound on the errors of (i)-(iii) and on ``x0_rate_error``; (iv) needs a finite remainder.

        Returns
        -------
        bool
            True if every item holds.
        """
        return (max(self.periodicity_error, self.f0_on_orbit, self.fa_on_orbit, self.dfa_on_orbit,
                    self.x0_rate_error) <= tol and np.isfinite(self.f0_linear_remainder))


@dataclass(frozen=True)
class TransverseSystem:
    """A system in coordinates ``x = (x0, xa)`` adapted to a periodic orbit (eq. (4) [controlSys_transformed]).

    ``x' = F(x) + G(x) u`` with ``F = (1 + f0, A(x0) xa + fa)`` and ``G = (g0; ga)``; the ``x0``-axis
    (``xa = 0``) is the orbit, traversed with ``x0' = 1``; everything is ``period``-periodic in ``x0``.

    Build one with :meth:`from_callables` (a model stated in transverse coordinates, as the paper prints its
    examples) or :meth:`from_embedding` (derived from ``z' = f(z) + g(z) u`` through a coordinate change
    ``z = psi(x)``, e.g. Hale's frame of eq. (3) [def_trafo_Hale], see :func:`orbitlib.core.frame.transverse_system`).

    Attributes
    ----------
    n, m : int
        State and input dimensions.
    period : float
        Period ``T`` of the orbit in the phase ``x0``.
    drift_fn : casadi.Function
        ``x -> F(x)``, ``n x 1``.
    input_fn : casadi.Function
        ``x -> G(x)``, ``n x m``.
    name : str
        A label used in reports.
    source : str
        How the model was obtained (stated directly or derived through ``z = psi(x)``).
    embedding_fn : casadi.Function
        ``x -> z = psi(x)``, or None for a model stated in transverse coordinates.
    model_fns : tuple of casadi.Function or None
        ``(f, g, Df)`` of ``z' = f(z) + g(z) u`` for a model derived through ``z = psi(x)`` (:meth:`from_embedding`;
        compiled, so the model pickles), else None: with them, the model's linear part on the orbit has closed forms
        (:attr:`on_orbit_fn`).

    Raises
    ------
    InvalidSystemError
        The period is not positive, or the unforced drift on ``xa = 0`` is not ``(1, 0, ..., 0)`` (Remark 2, Lemma 1
        (ii)-(iii)).
    """

    n: int
    m: int
    period: float
    drift_fn: ca.Function = field(repr=False)
    input_fn: ca.Function = field(repr=False)
    name: str = "transverse system"
    source: str = ""
    embedding_fn: ca.Function | None = field(default=None, repr=False)
    model_fns: tuple | None = field(default=None, repr=False)

    def __post_init__(self):
        if not (np.isfinite(self.period) and self.period > 0):
            raise InvalidSystemError(f"period must be a positive number, got {self.period}")
        phases = np.linspace(0.0, self.period, 17)[:-1]
        err = max(np.max(np.abs(self.drift(np.r_[x0, np.zeros(self.n - 1)]) - np.r_[1.0, np.zeros(self.n - 1)]))
                  for x0 in phases)
        if not np.isfinite(err) or err > 1e-6:
            raise InvalidSystemError(
                f"{self.name}: on xa = 0 the unforced drift must be (1, 0, ..., 0) (the x0-axis is the orbit, "
                f"traversed with x0' = 1; Remark 2 and Lemma 1 (ii)-(iii)), but it deviates by {err:.3g}")

    # -- constructors -------------------------------------------------------------------------------
    @classmethod
    def from_callables(cls, n: int, m: int, period: float, drift: Callable, input_matrix: Callable, *,
                       name: str = "transverse system", source: str = "stated in transverse coordinates"):
        """A model given directly in transverse coordinates: ``drift(x)`` (n entries) and ``input_matrix(x)`` (n x m).

        Parameters
        ----------
        n, m : int
            State and input dimensions.
        period : float
            Period ``T`` in the phase ``x0``.
        drift : callable
            ``F(x)`` of eq. (4) [controlSys_transformed], written with arithmetic and casadi functions.
        input_matrix : callable
            ``G(x)``, an ``n x m`` nested list or CasADi matrix.
        name : str, optional
            A label used in reports.
        source : str, optional
            How the model was obtained.

        Returns
        -------
        TransverseSystem
            The compiled model.

        Raises
        ------
        InvalidSystemError
            ``drift`` or ``input_matrix`` has the wrong shape, cannot be evaluated on CasADi symbols or is NaN everywhere,
            or the model does not have the orbit as its ``x0``-axis.
        """
        x = ca.SX.sym("x", n)
        try:
            F = as_column(drift(x), n, "drift(x)")
            G = as_matrix(input_matrix(x), n, m, "input_matrix(x)")
        except InvalidSystemError:
            raise
        except Exception as exc:
            raise InvalidSystemError(f"evaluating the transverse model on CasADi symbols failed: {exc}") from exc
        F_fn, G_fn = ca.Function("F", [x], [F]), ca.Function("G", [x], [G])
        check_not_nan_everywhere(F_fn, "drift(x)")
        check_not_nan_everywhere(G_fn, "input_matrix(x)")
        return cls(n, m, float(period), F_fn, G_fn, name, source)

    @classmethod
    def from_embedding(cls, system: ControlSystem, psi: Callable, period: float, *, name: str | None = None,
                       source: str = "derived from z' = f(z) + g(z) u through z = psi(x)",
                       solve: Callable | None = None):
        """Transform ``z' = f(z) + g(z) u`` by ``z = psi(x)``: ``x' = Dpsi(x)^{-1} (f(psi(x)) + g(psi(x)) u)``.

        This is the derivation of eq. (4) [controlSys_transformed] from eq. (1) [controlSys] ([Hale], p. 217)
        for any local diffeomorphism ``psi`` whose ``x0``-axis parametrises the orbit by time.

        Parameters
        ----------
        system : ControlSystem
            The system in the original coordinates ``z``.
        psi : callable
            ``psi(x)`` returning ``n`` expressions, a local diffeomorphism with ``psi(x0, 0)`` on the orbit.
        period : float
            Period ``T`` of the orbit.
        name : str or None, optional
            A label; None names it after ``system``.
        source : str, optional
            How the model was obtained.
        solve : callable or None, optional
            ``(x, Dpsi, rhs) -> Dpsi^{-1} rhs`` as a CasADi expression, for an embedding whose Jacobian has a structure
            to exploit (Hale's frame: :meth:`orbitlib.core.frame.MovingFrame.jacobian_solve`); None: ``casadi.solve``,
            a symbolic LU whose expression grows like ``n^3``.

        Returns
        -------
        TransverseSystem
            The transformed system, with ``embedding_fn = psi``.

        Raises
        ------
        InvalidSystemError
            ``psi`` has the wrong shape, or the transformed drift on ``xa = 0`` is not ``(1, 0, ..., 0)``.
        """
        n, m = system.n, system.m
        x = ca.SX.sym("x", n)
        z = as_column(psi(x), n, "psi(x)")
        Dpsi = ca.jacobian(z, x)
        f_fn, g_fn = system.functions
        inverse = (lambda rhs: ca.solve(Dpsi, rhs)) if solve is None else (lambda rhs: solve(x, Dpsi, rhs))
        F, G = shared_subexpressions(inverse(f_fn(z))), shared_subexpressions(inverse(g_fn(z)))
        return cls(n, m, float(period), ca.Function("F", [x], [F]), ca.Function("G", [x], [G]),
                   name or f"{system.name} (transverse)", source, ca.Function("psi", [x], [z]),
                   (f_fn, g_fn, system.drift_jacobian_fn))

    # -- evaluation ---------------------------------------------------------------------------------
    def drift(self, x) -> np.ndarray:
        """``F(x) = (1 + f0(x), A(x0) xa + fa(x))``.

        Parameters
        ----------
        x : array_like
            State ``(x0, xa)``, shape ``(n,)``.

        Returns
        -------
        numpy.ndarray
            ``F(x)``, shape ``(n,)``.
        """
        return np.array(self.drift_fn(np.asarray(x, dtype=float)), dtype=float).reshape(-1)

    def input_matrix(self, x) -> np.ndarray:
        """``G(x) = (g0(x); ga(x))``, shape ``n x m``.

        Parameters
        ----------
        x : array_like
            State ``(x0, xa)``, shape ``(n,)``.

        Returns
        -------
        numpy.ndarray
            ``G(x)``, shape ``(n, m)``.
        """
        return np.array(self.input_fn(np.asarray(x, dtype=float)), dtype=float).reshape(self.n, self.m)

    def rhs(self, x, u) -> np.ndarray:
        """``F(x) + G(x) u``, the right-hand side of eq. (4) [controlSys_transformed].

        Parameters
        ----------
        x : array_like
            State ``(x0, xa)``, shape ``(n,)``.
        u : array_like
            Input, shape ``(m,)``.

        Returns
        -------
        numpy.ndarray
            ``x'``, shape ``(n,)``.
        """
        return self.drift(x) + self.input_matrix(x) @ np.asarray(u, dtype=float).reshape(-1)

    def to_z(self, x) -> np.ndarray:
        """``z = psi(x)`` for a system built by :meth:`from_embedding`.

        Parameters
        ----------
        x : array_like
            State ``(x0, xa)``, shape ``(n,)``.

        Returns
        -------
        numpy.ndarray
            ``z``, shape ``(n,)``.

        Raises
        ------
        ValueError
            The system was stated in transverse coordinates and has no embedding.
        """
        if self.embedding_fn is None:
            raise ValueError(f"{self.name} was stated in transverse coordinates; it has no embedding z = psi(x)")
        return np.array(self.embedding_fn(np.asarray(x, dtype=float)), dtype=float).reshape(-1)

    @cached_property
    def coordinate_domain_fn(self) -> ca.Function | None:
        """``c(x) = det Dpsi(x) / det Dpsi(x0, 0)`` for a system derived through ``z = psi(x)``: 1 on the orbit, and
        the coordinates are a local diffeomorphism where it stays positive (``None`` for a model stated directly in
        transverse coordinates).

        Where ``psi`` is affine in ``xa`` (Hale's coordinates ``psi(x) = gamma(x0) + Z(x0) xa``,
        eq. (3) [def_trafo_Hale]) only the first column of ``Dpsi`` varies off the orbit, so
        ``c(x) = det(D0^{-1} Dpsi(x))`` is the first entry of ``D0^{-1} dpsi/dx0``: one ``n x n`` solve, where the
        symbolic determinant's cofactor expansion grows like ``n!`` (it took minutes at ``n = 16``)."""
        if self.embedding_fn is None:
            return None
        n = self.n
        x = ca.SX.sym("x", n)
        on_orbit = ca.vertcat(x[0], ca.SX.zeros(n - 1))
        Dpsi = ca.jacobian(self.embedding_fn(x), x)
        if n > 1 and not ca.depends_on(Dpsi[:, 1:], x[1:]):
            ratio = ca.solve(ca.substitute(Dpsi, x, on_orbit), Dpsi[:, 0])[0]
        else:
            det = ca.det(Dpsi)
            ratio = det / ca.substitute(det, x, on_orbit)
        return ca.Function("coordinate_domain", [x], [ca.cse(ratio)])

    def check_in_tube(self, X, t=None, min_domain: float = MIN_DOMAIN) -> None:
        """Raise :class:`~orbitlib.errors.OutsideTubeError` at the first state outside the tube of the coordinates.

        For a system derived through ``z = psi(x)`` (eq. (3) [def_trafo_Hale]) the transverse coordinates are one-to-one
        where :attr:`coordinate_domain_fn` stays above ``min_domain``; beyond it (past the centre of curvature) a state
        has run into another chart and neither the dynamics nor the cost in ``x`` mean anything. A model stated
        directly in transverse coordinates is not checked.

        Parameters
        ----------
        X : array_like
            Transverse states, shape ``(N, n)``.
        t : array_like, optional
            Their times (for the message).
        min_domain : float, optional
            Smallest accepted ratio (as :meth:`orbitlib.core.frame.MovingFrame.to_x`).
        """
        fn = self.coordinate_domain_fn
        X = np.atleast_2d(np.asarray(X, dtype=float))
        if fn is None or len(X) == 0:
            return
        c = np.array(fn.map(len(X))(X.T), dtype=float).ravel()
        bad = np.flatnonzero(~(c > min_domain))
        if bad.size:
            i = int(bad[0])
            when = f" at t = {np.asarray(t, dtype=float)[i]:.4g}" if t is not None else ""
            raise OutsideTubeError(f"the state x = {np.array2string(X[i], precision=4)}{when} lies outside the tube of "
                                   f"the moving coordinates (det Dpsi ratio {c[i]:.3g} <= {min_domain:g}): there eq. "
                                   "(3) [def_trafo_Hale] is not one-to-one and neither the dynamics nor the cost in x "
                                   "mean anything; start closer to the orbit")

    @cached_property
    def parts_fn(self) -> ca.Function:
        """CasADi function ``x -> (f0, fa, A(x0), g0, ga, f0tilde(x0))``: eq. (4) [controlSys_transformed], Lemma 1."""
        n = self.n
        x = ca.SX.sym("x", n)
        x0, xa = x[0], x[1:]
        F = self.drift_fn(x)
        G = self.input_fn(x)
        on_orbit = ca.vertcat(x0, ca.SX.zeros(n - 1))
        A = ca.substitute(ca.jacobian(F[1:], xa), x, on_orbit)
        f0 = F[0] - 1
        f0tilde = ca.substitute(ca.jacobian(f0, xa), x, on_orbit).T
        fa = F[1:] - ca.mtimes(A, xa)
        return ca.Function("parts", [x], [f0, fa, A, G[0, :], G[1:, :], f0tilde],
                           ["x"], ["f0", "fa", "A", "g0", "ga", "f0tilde"])

    @cached_property
    def on_orbit_fn(self) -> ca.Function:
        """CasADi function ``x0 -> (A(x0), g0, ga, f0tilde(x0))``: the linear part of eq. (4) [controlSys_transformed]
        on the orbit (``xa = 0``), as :attr:`parts_fn` gives it there.

        For a model derived through ``z = psi(x)`` it is evaluated from closed forms instead of by differentiating the
        transformed model (whose symbolic linear solve grows like ``n^3`` per entry): with ``z0 = psi(x0, 0)``,
        ``D0 = Dpsi(x0, 0)`` and ``F0 = D0^{-1} f(z0)``, ``dF/dxa = D0^{-1} (Df(z0) dpsi/dxa - d(Dpsi F0)/dxa)`` and
        ``G = D0^{-1} g(z0)``: two ``n x n`` solves per evaluation. ``A`` and ``f0tilde`` are the rows ``1..n-1`` and
        ``0`` of ``dF/dxa``.
        """
        n = self.n
        if self.model_fns is None or self.embedding_fn is None:
            x0 = ca.SX.sym("x0")
            out = self.parts_fn(ca.vertcat(x0, ca.SX.zeros(n - 1)))
            return ca.Function("on_orbit", [x0], [out[2], out[3], out[4], out[5]],
                               ["x0"], ["A", "g0", "ga", "f0tilde"])
        x, w = ca.SX.sym("x", n), ca.SX.sym("w", n)
        on_orbit = ca.vertcat(x[0], ca.SX.zeros(n - 1))
        Dpsi = ca.jacobian(self.embedding_fn(x), x)
        psi0 = ca.Function("psi0", [x[0]], [ca.substitute(self.embedding_fn(x), x, on_orbit)])
        D0 = ca.Function("Dpsi0", [x[0]], [ca.substitute(Dpsi, x, on_orbit)])
        S = ca.Function("dDpsi", [x[0], w], [ca.substitute(ca.jacobian(ca.mtimes(Dpsi, w), x[1:]), x, on_orbit)])
        f_fn, g_fn, Df_fn = self.model_fns
        t = ca.SX.sym("x0")
        z0, D = psi0(t), D0(t)
        m, k = self.m, n - 1
        # one solve for f, g and Df dpsi/dxa together, one for the second-derivative term (it needs F0)
        X = ca.solve(D, ca.horzcat(f_fn(z0), g_fn(z0), ca.mtimes(Df_fn(z0), D[:, 1:])))
        F0, G = X[:, 0], X[:, 1:1 + m]
        DF = X[:, 1 + m:1 + m + k] - ca.solve(D, S(t, F0))
        return ca.Function("on_orbit", [t], [DF[1:, :], G[0, :], G[1:, :], DF[0, :].T],
                           ["x0"], ["A", "g0", "ga", "f0tilde"])

    def parts(self, x) -> TransverseParts:
        """``f0, fa, A, g0, ga, f0tilde`` at the state ``x`` (``A`` and ``f0tilde`` at its phase).

        Parameters
        ----------
        x : array_like
            State ``(x0, xa)``, shape ``(n,)``.

        Returns
        -------
        TransverseParts
            The pieces of eq. (4) [controlSys_transformed] at ``x``.
        """
        out = self.parts_fn(np.asarray(x, dtype=float))
        k = self.n - 1
        return TransverseParts(
            f0=float(out[0]), fa=np.array(out[1], dtype=float).reshape(k),
            A=np.array(out[2], dtype=float).reshape(k, k), g0=np.array(out[3], dtype=float).reshape(self.m),
            ga=np.array(out[4], dtype=float).reshape(k, self.m), f0tilde=np.array(out[5], dtype=float).reshape(k))

    def periodic_lemma_report(self, phases: int = 32, radius: float = 1e-3, seed: int = 0) -> PeriodicLemmaReport:
        """Check Lemma 1 (i)-(iv) numerically at ``phases`` sample phases and states with ``|xa| <= radius``.

        Parameters
        ----------
        phases : int, optional
            Number of equally spaced phases in ``[0, T)``.
        radius : float, optional
            ``|xa|`` of the random transverse states at which (i) and (iv) are checked.
        seed : int, optional
            Seed of the random directions.

        Returns
        -------
        PeriodicLemmaReport
            The maxima of the errors over the sampled phases.
        """
        rng = np.random.default_rng(seed)
        n, k, T = self.n, self.n - 1, self.period
        x0 = np.linspace(0.0, T, phases, endpoint=False)
        xa = rng.normal(size=(phases, k))
        xa *= radius / np.linalg.norm(xa, axis=1, keepdims=True)
        # (iii)'s derivative along the coordinate directions, or along 8 random orthonormal ones where k > 8 (the
        # model's cost per evaluation grows with n, and 2 k evaluations per phase would dominate the analysis)
        dirs = np.eye(k) if k <= 8 else np.linalg.qr(rng.normal(size=(k, 8)))[0].T
        eps = 1e-5
        on = np.c_[x0, np.zeros((phases, k))]
        states = [np.c_[x0, xa], np.c_[x0 + T, xa], on]
        states += [np.c_[x0, np.broadcast_to(s * eps * d, (phases, k))] for d in dirs for s in (1.0, -1.0)]
        X = np.concatenate(states)  # one mapped evaluation of F, G at every state
        F = np.array(self.drift_fn.map(len(X))(X.T), dtype=float).T.reshape(len(states), phases, n)
        G = np.array(self.input_fn.map(len(X))(X.T), dtype=float).reshape(n, len(X), self.m).reshape(
            n, len(states), phases, self.m)
        A, _, _, f0tilde = (np.array(v, dtype=float) for v in self.on_orbit_fn.map(phases)(x0[None, :]))
        A = A.reshape(k, phases, k).transpose(1, 0, 2)  # (phases, k, k)
        f0tilde = f0tilde.reshape(k, phases).T
        per = max(float(np.max(np.abs(F[1] - F[0]))), float(np.max(np.abs(G[:, 1] - G[:, 0]))))
        f0o = rate = float(np.max(np.abs(F[2, :, 0] - 1.0)))  # f0 on the orbit is x0' - 1
        fao = float(np.max(np.abs(F[2, :, 1:])))
        dfao = 0.0
        for i, d in enumerate(dirs):  # fa = F_a - A xa: its central difference along d is that of F_a minus A d
            dF = (F[3 + 2 * i, :, 1:] - F[4 + 2 * i, :, 1:]) / (2 * eps)
            dfao = max(dfao, float(np.max(np.abs(dF - A @ d))))
        rem = float(np.max(np.abs(F[0, :, 0] - 1.0 - np.sum(f0tilde * xa, axis=1)))) / radius**2
        return PeriodicLemmaReport(float(per), float(f0o), float(fao), float(dfao), float(rem), float(rate))
