"""The plant that controllers act on and optimal control problems are posed for, in its own coordinates.

A :class:`Plant` is ``s' = F(s) + G(s) u`` in some coordinates ``s`` together with the map ``x = phi(s)`` to
the transverse coordinates ``(x0, xa)`` in which the cost eq. (5) [cost_new_coordinates] and every feedback law
of the paper are written. Two kinds:

* :meth:`Plant.from_transverse`: ``s = x`` (a model stated in transverse coordinates, or one derived from
  ``z``-dynamics and valid where the coordinates are);
* :meth:`Plant.from_system`: the original ``z' = f(z) + g(z) u`` with an explicit ``x = phi(z)``, e.g. the
  mass-spring's stated coordinates ``x0 = -arctan(z2/z1)``, ``x1 = |z|^2/2 - 1``. Optimal control in ``z``
  avoids the coordinate singularity at ``z = 0``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import casadi as ca
import numpy as np

from ..core.problem import OrbitalProblem
from ..core.expressions import as_column
from ..core.system import ControlSystem

__all__ = ["Plant"]


@dataclass(frozen=True)
class Plant:
    """``s' = F(s) + G(s) u`` with transverse coordinates ``x = phi(s)`` and the cost of ``problem``.

    Attributes
    ----------
    problem : OrbitalProblem
        The problem whose cost (and periodic Riccati data) the plant carries.
    n, m : int
        State and input dimensions of the plant.
    rhs_fn : casadi.Function
        ``(s, u) -> s'``.
    to_x_fn : casadi.Function
        ``s -> x = (x0, xa)``.
    name : str
        A label used in reports.
    from_x : callable
        ``x -> s`` (numpy), for initial states given in transverse coordinates; None if there is none.
    lower, upper : tuple
        Bounds on ``s`` that optimal control keeps (e.g. a positive radius); None for no bounds.
    """

    problem: OrbitalProblem = field(repr=False)
    n: int
    m: int
    rhs_fn: ca.Function = field(repr=False)        # (s, u) -> s'
    to_x_fn: ca.Function = field(repr=False)       # s -> x = (x0, xa)
    name: str = "plant"
    from_x: Callable | None = field(default=None, repr=False)   # x -> s (numpy), for initial states
    lower: tuple | None = None   # bounds on s that optimal control keeps (e.g. a positive radius)
    upper: tuple | None = None

    @classmethod
    def from_transverse(cls, problem: OrbitalProblem, *, name: str | None = None) -> "Plant":
        """The transverse model of ``problem`` itself (``s = x``).

        Parameters
        ----------
        problem : OrbitalProblem
            The problem.
        name : str or None, optional
            A label; None uses the system's name.

        Returns
        -------
        Plant
            The plant with ``phi`` the identity.
        """
        sys = problem.system
        s = ca.SX.sym("s", sys.n)
        u = ca.SX.sym("u", sys.m)
        rhs = sys.drift_fn(s) + ca.mtimes(sys.input_fn(s), u)
        return cls(problem, sys.n, sys.m, ca.Function("rhs", [s, u], [rhs]), ca.Function("phi", [s], [s]),
                   name or sys.name, lambda x: np.asarray(x, dtype=float))

    @classmethod
    def from_system(cls, problem: OrbitalProblem, system: ControlSystem, phi: Callable, *,
                    from_x: Callable | None = None, name: str | None = None, lower=None, upper=None) -> "Plant":
        """The original dynamics ``z' = f(z) + g(z) u`` with transverse coordinates ``x = phi(z)`` (CasADi-compatible).

        ``lower``/``upper`` (sequences with ``None`` or ``+-inf`` for no bound) restrict the states that optimal
        control may visit, e.g. a positive radius where the model is singular at ``z1 = 0``.

        Parameters
        ----------
        problem : OrbitalProblem
            The problem in transverse coordinates whose cost the plant carries.
        system : ControlSystem
            The original dynamics.
        phi : callable
            ``phi(z)`` returning the ``n`` transverse coordinates ``(x0, xa)``.
        from_x : callable or None, optional
            ``x -> z`` (numpy); None uses the embedding of ``problem``'s system if it has one.
        name : str or None, optional
            A label; None uses the system's name.
        lower, upper : sequence of float, optional
            Bounds on ``z`` for optimal control.

        Returns
        -------
        Plant
            The plant in the original coordinates.

        Raises
        ------
        InvalidSystemError
            ``phi(z)`` does not return ``n`` entries.
        """
        z = ca.SX.sym("z", system.n)
        u = ca.SX.sym("u", system.m)
        f_fn, g_fn = system.functions
        x = as_column(phi(z), problem.n, "phi(z)")
        if from_x is None and problem.system.embedding_fn is not None:
            emb = problem.system.embedding_fn
            from_x = lambda xv: np.array(emb(np.asarray(xv, dtype=float)), dtype=float).reshape(-1)  # noqa: E731
        return cls(problem, system.n, system.m, ca.Function("rhs", [z, u], [f_fn(z) + ca.mtimes(g_fn(z), u)]),
                   ca.Function("phi", [z], [x]), name or system.name, from_x,
                   tuple(lower) if lower is not None else None, tuple(upper) if upper is not None else None)

    def with_problem(self, problem: OrbitalProblem) -> "Plant":
        """The same dynamics with the cost (and PRE data) of another problem, e.g. other weights.

        Parameters
        ----------
        problem : OrbitalProblem
            The other problem (same transverse coordinates).

        Returns
        -------
        Plant
            A copy with ``problem`` replaced.
        """
        from dataclasses import replace

        return replace(self, problem=problem)

    # -- evaluation -----------------------------------------------------------------------------------------
    def to_x(self, s) -> np.ndarray:
        """Transverse coordinates ``x = phi(s)`` (for an array of states, row by row).

        Parameters
        ----------
        s : array_like
            A plant state, shape ``(n,)``, or states, shape ``(N, n)``.

        Returns
        -------
        numpy.ndarray
            ``x``, of the shape of ``s``.
        """
        s = np.asarray(s, dtype=float)
        if s.ndim == 1:
            return np.array(self.to_x_fn(s), dtype=float).reshape(-1)
        return np.array(self.to_x_fn.map(s.shape[0])(s.T), dtype=float).T

    def state_from_x(self, x) -> np.ndarray:
        """The plant state with transverse coordinates ``x``.

        Parameters
        ----------
        x : array_like
            Transverse coordinates ``(x0, xa)``, shape ``(n,)``.

        Returns
        -------
        numpy.ndarray
            The plant state ``s``, shape ``(n,)``.

        Raises
        ------
        ValueError
            The plant has no inverse map ``from_x``.
        """
        if self.from_x is None:
            raise ValueError(f"{self.name}: no map from transverse coordinates to the plant state; give from_x")
        return np.asarray(self.from_x(x), dtype=float).reshape(-1)

    def stage_cost_expr(self, s, u):
        """``1/2 xa^T Q(x0) xa + u^T R u`` at ``x = phi(s)`` (eq. (5) [cost_new_coordinates]) as a CasADi expression.

        Parameters
        ----------
        s : casadi.SX or casadi.MX
            Plant state symbol, ``n x 1``.
        u : casadi.SX or casadi.MX
            Input symbol, ``m x 1``.

        Returns
        -------
        casadi.SX or casadi.MX
            The running cost.
        """
        x = self.to_x_fn(s)
        xa = x[1:]
        return 0.5 * ca.mtimes([xa.T, self.problem.Q_expr(x[0]), xa]) + ca.mtimes([u.T, ca.DM(self.problem.R), u])

    def feedback_expr(self, s, riccati):
        """The linear PRE feedback ``u = -K(x0) xa`` (``K = 1/2 R^{-1} ga^T P``) at ``x = phi(s)``, as an expression.

        Parameters
        ----------
        s : casadi.SX or casadi.MX
            Plant state symbol, ``n x 1``.
        riccati : PeriodicRiccatiSolution
            The periodic Riccati solution ``P`` of the plant's problem.

        Returns
        -------
        casadi.SX or casadi.MX
            The input, ``m x 1``.
        """
        x = self.to_x_fn(s)
        gain = riccati.lq.input_gain(x[0])
        return -ca.mtimes([gain, riccati.interpolant.casadi(x[0]), x[1:]])
