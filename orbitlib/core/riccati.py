"""The periodic Riccati differential equation (eq. (11) [p1Riccati], Appendix A) and its stabilizing solution.

``P' + A(t)^T P + P A(t) - P Rbar(t) P + Q(t) = 0`` with ``A, Rbar, Q`` periodic, ``Rbar, Q >= 0``.
:func:`solve_periodic_riccati` constructs the stabilizing periodic solution by Proposition I.1:
``P(t) = Y_s(t) X_s(t)^{-1}`` from the stable invariant subspace of the monodromy of
``Ham(t) = [[A, -Rbar], [-Q, -A^T]]``. The transition matrices are computed segment-wise (multiple
shooting over ``N`` segments), the stable subspace at ``t = 0`` by an ordered Schur form, and the nodes
``P(t_j)`` by propagating the graph ``[I; P]`` *backward* through the segments, the direction in which the
stable subspace is attracting, so that long periods and large multipliers keep their accuracy. The nodes
are joined by a trigonometric interpolant; its Riccati residual at the segment midpoints is the
certificate, and the segment count doubles until the residual meets the tolerance.

:func:`solve_periodic_riccati_backward` is the classical alternative (integrate the Riccati ODE backward
over many periods until it is periodic), kept as a baseline for benchmarks and tests.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property, lru_cache

import casadi as ca
import numpy as np

from ..errors import (InvalidCostError, InvalidSystemError, NotStabilizableError, OrbitlibError,
                      RiccatiAccuracyError, UnitCircleMultiplierError)
from .expressions import loop_caller
from .floquet import MultiplierSplit, multipliers, split_multipliers, stable_subspace
from .fourier import PeriodicInterpolant, uniform_nodes
from .integrate import (DEFAULT_RTOL, TransitionMatrices, checked, cvodes_integrator, evaluate_many,
                        segment_transition_matrices, transition_matrices)
from .warp import PeriodWarp, WarpedInterpolant, rate_profile, rate_warp, segments_for_growth

__all__ = [
    "PeriodicLQ",
    "PeriodicRiccatiSolution",
    "solve_periodic_riccati",
    "solve_periodic_riccati_backward",
    "riccati_residual",
    "relative_riccati_residual",
]


def _as_time_function(value, name: str, error=InvalidSystemError) -> ca.Function:
    """``value`` (a CasADi function of ``t``, a callable of a CasADi symbol, or a constant matrix) as a function of
    ``t``; ``error`` (an :class:`~orbitlib.errors.OrbitlibError` subclass) when it cannot be one."""
    t = ca.SX.sym("t")
    if isinstance(value, ca.Function):
        return value
    try:
        if callable(value):
            expr = value(t)
            if not isinstance(expr, (ca.SX, ca.MX, ca.DM)):
                from .expressions import as_matrix

                rows = len(expr)
                cols = len(expr[0]) if isinstance(expr[0], (list, tuple, np.ndarray)) else 1
                expr = as_matrix(expr, rows, cols, name)
            return ca.Function(name, [t], [ca.SX(expr) if isinstance(expr, ca.DM) else expr])
        arr = np.atleast_2d(np.asarray(value, dtype=float))
    except OrbitlibError:
        raise
    except Exception as exc:
        raise error(f"{name} must be a matrix, a function of t or a CasADi Function, got {value!r} ({exc})") from exc
    if arr.ndim != 2:
        raise error(f"{name} must be a matrix, got shape {arr.shape}")
    return ca.Function(name, [t], [ca.SX(ca.DM(arr))])


@dataclass(frozen=True)
class PeriodicLQ:
    """The data of eq. (11) [p1Riccati]: ``T``-periodic ``A(t)``, ``Rbar(t)``, ``Q(t)`` as CasADi functions of ``t``.

    ``input_gain(t)`` (optional) maps ``P(t) xa`` to the input: the linear feedback is
    ``u = -input_gain(t) P(t) xa`` (for the paper's problems ``input_gain = 1/2 R^{-1} ga(t)^T``). The constructor
    checks the shapes, finiteness, symmetry and semidefiniteness of ``Rbar`` and ``Q`` at sample times, and the
    period.

    Attributes
    ----------
    A, Rbar, Q : casadi.Function
        ``t -> k x k`` matrices.
    period : float
        ``T > 0``.
    input_gain : casadi.Function or None
        ``t -> m x k``.
    """

    A: ca.Function = field(repr=False)
    Rbar: ca.Function = field(repr=False)
    Q: ca.Function = field(repr=False)
    period: float
    input_gain: ca.Function | None = field(default=None, repr=False)

    def __post_init__(self):
        T = self.period
        if isinstance(T, bool) or not isinstance(T, (int, float, np.floating, np.integer)) or not np.isfinite(T) \
                or T <= 0:
            raise InvalidSystemError(f"period must be a positive finite number, got {T!r}")
        for name in ("A", "Rbar", "Q"):
            fn = getattr(self, name)
            if not isinstance(fn, ca.Function) or fn.n_in() != 1 or fn.numel_in(0) != 1:
                raise InvalidSystemError(f"{name} must be a CasADi Function of the scalar time (use from_callables)")
        k = self.A.size1_out(0)
        for name in ("A", "Rbar", "Q"):
            shape = getattr(self, name).size_out(0)
            if shape != (k, k):
                raise (InvalidSystemError if name == "A" else InvalidCostError)(
                    f"{name}(t) must be {k}x{k} like A(t), got {shape[0]}x{shape[1]}")
        if self.input_gain is not None and self.input_gain.size2_out(0) != k:
            raise InvalidSystemError(f"input_gain(t) must have {k} columns, got {self.input_gain.size_out(0)}")
        times = np.linspace(0.0, float(T), 8, endpoint=False)
        A, Rbar, Q = self.matrices(times)
        if not np.all(np.isfinite(A)):
            raise InvalidSystemError("A(t) is not finite at every sampled time")
        for name, M in (("Rbar", Rbar), ("Q", Q)):
            if not np.all(np.isfinite(M)):
                raise InvalidCostError(f"{name}(t) is not finite at every sampled time")
            scale = max(1.0, float(np.max(np.abs(M))))
            if np.max(np.abs(M - np.swapaxes(M, 1, 2))) > 1e-10 * scale:
                raise InvalidCostError(f"{name}(t) must be symmetric")
            if min(np.linalg.eigvalsh(0.5 * (X + X.T)).min() for X in M) < -1e-10 * scale:
                raise InvalidCostError(f"{name}(t) must be positive semidefinite "
                                       "(eq. (11) [p1Riccati] needs Rbar, Q >= 0)")

    @classmethod
    def from_callables(cls, A, B, Q, R, period: float) -> "PeriodicLQ":
        """From ``A(t)``, ``B(t)``, ``Q(t)`` (callables of a CasADi time symbol, or constant arrays) and ``R``.

        Uses the paper's scaling for the cost ``1/2 x^T Q x + u^T R u``: ``Rbar = 1/2 B R^{-1} B^T`` and the
        feedback gain ``1/2 R^{-1} B^T``.

        Parameters
        ----------
        A, B, Q : array_like or callable
            ``k x k``, ``k x m`` and ``k x k`` (constant, or functions of the CasADi time symbol).
        R : array_like
            ``m x m`` symmetric positive definite.
        period : float
            ``T > 0``.

        Returns
        -------
        PeriodicLQ
            The data of eq. (11) [p1Riccati].

        Raises
        ------
        InvalidSystemError
            ``A`` or ``B`` malformed, shapes that do not fit, or a period that is not positive.
        InvalidCostError
            ``Q`` or ``R`` malformed, ``R`` not positive definite, ``Q`` not positive semidefinite.
        """
        from .problem import as_weight, check_symmetric_psd

        A_fn = _as_time_function(A, "A")
        B_fn = _as_time_function(B, "B")
        Q_fn = _as_time_function(Q, "Q", InvalidCostError)
        Rm = as_weight(R, "R")
        check_symmetric_psd(Rm, "R", definite=True)
        k = A_fn.size1_out(0)
        if A_fn.size_out(0) != (k, k):
            raise InvalidSystemError(f"A(t) must be square, got {A_fn.size_out(0)}")
        if B_fn.size_out(0) != (k, Rm.shape[0]):
            raise InvalidSystemError(f"B(t) must be {k}x{Rm.shape[0]} (A is {k}x{k}, R is {Rm.shape[0]}x"
                                     f"{Rm.shape[0]}), got {B_fn.size_out(0)}")
        Rinv = ca.DM(np.linalg.inv(Rm))
        t = ca.SX.sym("t")
        Bt = B_fn(t)
        return cls(A_fn, ca.Function("Rbar", [t], [0.5 * ca.mtimes([Bt, Rinv, Bt.T])]), Q_fn, period,
                   ca.Function("input_gain", [t], [0.5 * ca.mtimes(Rinv, Bt.T)]))

    @property
    def k(self) -> int:
        """Dimension of ``A`` (``n - 1`` for the paper's problems)."""
        return self.A.size1_out(0)

    @cached_property
    def Ham_fn(self) -> ca.Function:
        """``t -> Ham(t) = [[A, -Rbar], [-Q, -A^T]]``."""
        t = ca.SX.sym("t")
        A = self.A(t)
        return ca.Function("Ham", [t], [ca.vertcat(ca.horzcat(A, -self.Rbar(t)), ca.horzcat(-self.Q(t), -A.T))])

    @cached_property
    def growth_profile(self) -> tuple[np.ndarray, np.ndarray]:
        """The :func:`~orbitlib.core.warp.rate_profile` of ``Ham(t)``, computed once per problem (the monodromy, the
        hypotheses and the Riccati solver each size their segments by it).

        4096 samples up to ``2k = 32``; beyond, fewer in proportion to ``(32 / 2k)^2`` (at least 512), since each
        costs an evaluation of ``Ham`` and an eigenvalue problem of its size (a large system's fast parts are still
        resolved by hundreds of samples; the relaxation oscillations that need thousands are small systems).

        Returns
        -------
        tuple of numpy.ndarray
            The sample times and the spectral radii of ``Ham`` there.
        """
        d = 2 * self.k
        samples = 4096 if d <= 32 else max(512, int(4096 * (32 / d) ** 2))
        return rate_profile(self.Ham_fn, self.period, samples)

    @cached_property
    def warp(self) -> PeriodWarp:
        """The :func:`~orbitlib.core.warp.rate_warp` of :attr:`growth_profile`, computed once per problem: where the
        periodic Riccati solver places its nodes (the identity unless ``Ham(t)`` has fast parts)."""
        return rate_warp(self.Ham_fn, self.period, profile=self.growth_profile)

    def hamiltonian_rate(self, samples: int = 64) -> float:
        """``max_t rho(Ham(t))``: the fastest rate (1/time) of the linear Hamiltonian ``Ham(t)``, eq. (9).

        Scaling ``Q`` and ``R`` together leaves it unchanged; their ratio sets it (``sqrt(|Q| |Rbar|)`` for large
        weights), and with it the stiffness of every variational and Riccati integration over a period.

        Parameters
        ----------
        samples : int, optional
            Equispaced phases sampled.

        Returns
        -------
        float
            The largest spectral radius of ``Ham(t)`` over the samples.
        """
        t = uniform_nodes(self.period, samples)
        H = np.array(self.Ham_fn.map(samples)(t[None, :]), dtype=float).reshape(2 * self.k, samples, 2 * self.k)
        return float(max(np.max(np.abs(np.linalg.eigvals(H[:, j, :]))) for j in range(samples)))

    def check_integrable(self, segments: int, where: str, max_growth: float = 1e5) -> None:
        """Refuse weights whose scale makes the Hamiltonian too stiff to integrate over a period, naming the scale.

        The rate is the largest of :attr:`growth_profile` (computed once per problem).

        Parameters
        ----------
        segments : int
            Segments the period will be integrated in.
        where : str
            The calling function, for the message.
        max_growth : float, optional
            Largest ``rate * T`` accepted: an integrator resolves the unstable modes ``exp(+rate t)`` with about that
            many steps (CVODES' adaptive ones, or the Gauss-Legendre method's equal ones), and each segment may grow by
            at most ``exp(rate T / segments)``.

        Raises
        ------
        InvalidCostError
            ``rate * T > max_growth`` or ``rate * T / segments > 600`` (the double range).
        """
        rate = float(np.max(self.growth_profile[1]))  # the spectral radii of Ham at the profile's samples
        growth = rate * self.period
        if not (np.isfinite(growth) and growth <= max_growth and growth / segments <= 600.0):
            _, Rb, Q = self.matrices(uniform_nodes(self.period, 64))
            raise InvalidCostError(
                f"{where}: the weights' scale makes the Hamiltonian too stiff to integrate: its fastest rate is "
                f"{rate:.3g} per unit time, {growth:.3g} over one period (|Q| = {np.abs(Q).max():.3g}, |Rbar| = "
                f"{np.abs(Rb).max():.3g}; the rate is about sqrt(|Q| |Rbar|)). Scaling Q and R together changes "
                "nothing; bring their ratio closer to 1 (a closed-loop bandwidth near the orbit's frequency), or use "
                f"more segments (growth {growth / segments:.3g} per segment, at most 600)")

    def matrices(self, times) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``A, Rbar, Q`` at ``times``, each of shape ``(len(times), k, k)``.

        Parameters
        ----------
        times : float or array_like
            The times.

        Returns
        -------
        tuple of numpy.ndarray
            ``(A, Rbar, Q)``.
        """
        return evaluate_many(self.A, times), evaluate_many(self.Rbar, times), evaluate_many(self.Q, times)


def riccati_residual(A, Rbar, Q, P, Pdot) -> np.ndarray:
    """``P' + A^T P + P A - P Rbar P + Q`` (eq. (11) [p1Riccati]), batched over a leading axis.

    Parameters
    ----------
    A, Rbar, Q, P, Pdot : numpy.ndarray
        The matrices at the same times, shape ``(..., k, k)``; ``Pdot`` is ``P'``.

    Returns
    -------
    numpy.ndarray
        The residual matrices, shape ``(..., k, k)``.
    """
    At = np.swapaxes(A, -1, -2)
    return Pdot + At @ P + P @ A - P @ Rbar @ P + Q


def relative_riccati_residual(A, Rbar, Q, P, Pdot) -> np.ndarray:
    """Residual of eq. (11) [p1Riccati] relative to the size of its terms (Frobenius norms), per time.

    Parameters
    ----------
    A, Rbar, Q, P, Pdot : numpy.ndarray
        The matrices at the same times, shape ``(..., k, k)``; ``Pdot`` is ``P'``.

    Returns
    -------
    numpy.ndarray
        ``|residual| / sum of |terms|``, shape ``(...)``.
    """
    Pdot, AtP, PA, PRP, Q = np.broadcast_arrays(Pdot, np.swapaxes(A, -1, -2) @ P, P @ A, P @ Rbar @ P, Q)
    # the residual as riccati_residual forms it, and every norm from one call
    norms = np.linalg.norm(np.stack([Pdot + AtP + PA - PRP + Q, Pdot, AtP, PA, PRP, Q]), axis=(-2, -1))
    scale = norms[1] + norms[2] + norms[3] + norms[4] + norms[5]
    return norms[0] / np.maximum(scale, np.finfo(float).tiny)


@dataclass(frozen=True)
class PeriodicRiccatiSolution:
    """Stabilizing ``T``-periodic solution of eq. (11) [p1Riccati] with its accuracy certificate.

    Attributes
    ----------
    lq : PeriodicLQ
        The data of eq. (11) [p1Riccati].
    nodes, P_nodes : numpy.ndarray
        The ``N`` nodes ``t_j = j T / N`` (or ``t(j T / N)`` of a :class:`~orbitlib.core.warp.PeriodWarp` when
        ``Ham(t)`` has fast parts) and ``P(t_j)`` (shape ``(N, k, k)``).
    interpolant : PeriodicInterpolant or WarpedInterpolant
        Trigonometric interpolant of ``P`` in ``t`` (or in the warped time; value and derivative at any ``t``).
    multipliers : MultiplierSplit
        Multipliers of the monodromy of ``Ham`` (reciprocal pairs, Proposition 1).
    closed_loop_multipliers : numpy.ndarray
        Floquet multipliers of ``A(t) - Rbar(t) P(t)`` (inside the unit circle for the stabilizing solution).
    residual : float
        Max relative residual of eq. (11) [p1Riccati] of the interpolant at the segment midpoints.
    periodicity_error : float
        ``|P(T) - P(0)| / max(1, |P(0)|)`` after propagating once around the period.
    symmetry_error : float
        Max ``|P - P^T| / max(1, |P|)`` before symmetrisation (rounding only where the segment matrices are
        symplectic, as the Gauss-Legendre method's are: then no measure of the integration's accuracy).
    segments : int
        The number ``N`` of shooting segments (of nodes).
    method : str
        How ``P`` was computed (``"hamiltonian-monodromy"`` or ``"backward (k periods)"``).
    """

    lq: PeriodicLQ = field(repr=False)
    nodes: np.ndarray = field(repr=False)
    P_nodes: np.ndarray = field(repr=False)
    interpolant: PeriodicInterpolant | WarpedInterpolant = field(repr=False)
    multipliers: MultiplierSplit
    closed_loop_multipliers: np.ndarray
    residual: float
    periodicity_error: float
    symmetry_error: float
    segments: int
    method: str = "hamiltonian-monodromy"

    @property
    def period(self) -> float:
        """Period ``T``."""
        return self.lq.period

    def __call__(self, t) -> np.ndarray:
        """``P(t)`` (shape ``(k, k)``, or ``(len(t), k, k)`` for an array)."""
        return self.interpolant(t)

    @property
    def warp(self) -> PeriodWarp:
        """The warp of the period whose nodes ``P`` was sampled at (the identity: equally spaced nodes)."""
        if isinstance(self.interpolant, WarpedInterpolant):
            return self.interpolant.warp
        return PeriodWarp.identity(self.period)

    def derivative(self, t) -> np.ndarray:
        """``P'(t)`` of the interpolant.

        Parameters
        ----------
        t : float or array_like
            Time(s).

        Returns
        -------
        numpy.ndarray
            Shape ``(k, k)``, or ``(len(t), k, k)`` for an array.
        """
        return self.interpolant(t, derivative=1)

    def gain(self, t) -> np.ndarray:
        """Feedback gain ``K(t) = input_gain(t) P(t)``; the linear PRE controller is ``u = -K(t) xa``.

        Parameters
        ----------
        t : float or array_like
            Time(s).

        Returns
        -------
        numpy.ndarray
            Shape ``(m, k)``, or ``(len(t), m, k)`` for an array.

        Raises
        ------
        ValueError
            The :class:`PeriodicLQ` carries no ``input_gain``.
        """
        if self.lq.input_gain is None:
            raise ValueError("this PeriodicLQ carries no input_gain (build it with from_callables or from a problem)")
        t_arr = np.atleast_1d(np.asarray(t, dtype=float))
        G = evaluate_many(self.lq.input_gain, t_arr)
        K = G @ self(t_arr)
        return K[0] if np.ndim(t) == 0 else K

    def residual_at(self, t) -> np.ndarray:
        """Relative residual of eq. (11) [p1Riccati] at times ``t``.

        Parameters
        ----------
        t : float or array_like
            Time(s).

        Returns
        -------
        numpy.ndarray
            One relative residual per time, shape ``(len(t),)``.
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        A, Rbar, Q = self.lq.matrices(t)
        return relative_riccati_residual(A, Rbar, Q, self(t), self.derivative(t))

    def trace_stats(self, samples: int = 1001) -> tuple[float, float, float]:
        """``(min, max, time-average)`` of ``trace P(t)`` over one period.

        Parameters
        ----------
        samples : int, optional
            Number of equally spaced sample times for the minimum and maximum (the average is exact).

        Returns
        -------
        tuple of float
            ``(min, max, mean)``.
        """
        t = np.linspace(0.0, self.period, samples, endpoint=False)
        tr = np.trace(self(t), axis1=1, axis2=2)
        return float(tr.min()), float(tr.max()), float(np.trace(self.interpolant.mean()))


#: Up to this ``k`` the backward sweep runs as one compiled CasADi loop with a closed-form solve of ``X`` (cofactors;
#: as accurate as LAPACK's pivoted LU for 1 x 1 and 2 x 2, and 20x faster than the Python loop at N = 65). Beyond
#: it the Python loop over numpy's LU: CasADi's symbolic solve does not pivot (k = 4 lost 7e-9 where LU kept 5e-13),
#: and its compiled loop with LAPACK was slower than numpy's for k >= 8 and slow to build at every doubling of N.
_COMPILED_SWEEP_DIM = 2


@lru_cache(maxsize=8)  # small k only: a few kB of buffers each
def _sweep_function(k: int, N: int):
    """The backward sweep through ``N`` segments as one compiled CasADi call (``mapaccum``, expanded to SX up to
    :data:`~orbitlib.core.expressions.EXPAND_LIMIT` segments) of ``k x k`` steps.

    Its one input is ``P(T)`` and the column halves ``top_j, bottom_j`` (``2k x k`` each, last segment first) of the
    inverse transition matrices, flattened; its output the symmetrized ``P`` and the raw ``Y X^{-1}`` after each
    step, flattened.
    """
    P, top, bottom = ca.SX.sym("P", k, k), ca.SX.sym("top", 2 * k, k), ca.SX.sym("bottom", 2 * k, k)
    XY = top + ca.mtimes(bottom, P)
    raw = ca.mtimes(XY[k:, :], ca.inv(XY[:k, :]))  # Y X^{-1} by cofactors
    step = ca.Function("sweep_step", [P, top, bottom], [0.5 * (raw + raw.T), raw])
    run = step.mapaccum("sweep", N)
    v = ca.MX.sym("v", k * k + 4 * k * k * N)
    tops = ca.reshape(v[k * k:k * k + 2 * k * k * N], 2 * k, k * N)
    bottoms = ca.reshape(v[k * k + 2 * k * k * N:], 2 * k, k * N)
    sym, raws = run(ca.reshape(v[:k * k], k, k), tops, bottoms)
    return loop_caller(ca.Function("sweep_flat", [v], [ca.vertcat(ca.vec(sym), ca.vec(raws))]), N)


def _sweep_steps(inv: np.ndarray, P_end: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The ``N`` sequential steps of the sweep (``inv``: the inverse transition matrices in node order): the
    symmetrized and the raw ``P`` at nodes ``0..N-1``, compiled for small ``k``, else a Python loop."""
    N, k = inv.shape[0], P_end.shape[0]
    if k <= _COMPILED_SWEEP_DIM:
        rev = inv[::-1]  # the last segment first, column-major blocks side by side as CasADi stacks them
        tops = rev[:, :, :k].transpose(0, 2, 1).reshape(-1)
        bottoms = rev[:, :, k:].transpose(0, 2, 1).reshape(-1)
        flat = _sweep_function(k, N)(np.concatenate([P_end.T.reshape(-1), tops, bottoms]))
        seq = flat.reshape(2, N, k, k).transpose(0, 1, 3, 2)[:, ::-1]  # back to node order
        return seq[0], seq[1]
    top, bottom = inv[:, :, :k], inv[:, :, k:]  # [X; Y] = inv[:, :, :k] + inv[:, :, k:] @ P
    sym, raw = np.empty((N, k, k)), np.empty((N, k, k))
    P = P_end
    for j in range(N - 1, -1, -1):
        XY = top[j] + bottom[j] @ P
        raw[j] = R = np.linalg.solve(XY[:k].T, XY[k:].T).T  # Y X^{-1}
        sym[j] = P = 0.5 * (R + R.T)
    return sym, raw


def _sweep(tm: TransitionMatrices, P_end: np.ndarray) -> tuple[np.ndarray, float]:
    """Propagate ``P(T) = P_end`` backward to every node; returns ``P`` at nodes ``0..N`` and the asymmetry.

    Each step pulls the graph ``[I; P]`` back by ``Phi_j^{-1}`` (all inverses in one batched call: the segments'
    growth is bounded on average by :func:`~orbitlib.core.warp.segments_for_growth`, and an explicit inverse was as
    accurate as a solve up to condition numbers of 3e10) and reads ``P = Y X^{-1}`` off it."""
    N = tm.count
    try:
        sym, raw = _sweep_steps(np.linalg.inv(tm.segments), P_end)
    except (np.linalg.LinAlgError, RuntimeError) as exc:
        raise RiccatiAccuracyError(f"the backward sweep of the periodic Riccati equation met a singular X ({exc}); "
                                   "check the hypotheses with check_hypotheses(), or raise the segments") from exc
    if not (np.all(np.isfinite(sym)) and np.all(np.isfinite(raw))):
        raise RiccatiAccuracyError("the backward sweep of the periodic Riccati equation met a singular X (the "
                                   "pulled-back graph [I; P] is not a graph over xa at some node); check the "
                                   "hypotheses with check_hypotheses(), or raise the segments")
    out = np.empty((N + 1,) + P_end.shape)
    out[:N], out[N] = sym, P_end
    scale = np.maximum(1.0, np.max(np.abs(raw), axis=(1, 2)))
    asym = float(np.max(np.max(np.abs(raw - np.swapaxes(raw, 1, 2)), axis=(1, 2)) / scale))
    return out, asym


def _closed_loop_multipliers(tm: TransitionMatrices, P_nodes: np.ndarray) -> np.ndarray:
    """Multipliers of ``A - Rbar P`` from the segments: on the graph ``[I; P]`` the flow of ``Ham`` is the closed loop."""
    k = P_nodes.shape[1]
    S = tm.segments
    return multipliers(S[:, :k, :k] + S[:, :k, k:] @ P_nodes[:tm.count]).values


def _midpoint_residual(lq: PeriodicLQ, interp) -> float:
    """The max relative residual of eq. (11) [p1Riccati] halfway (in the warped time) between the interpolant's nodes
    (the times, ``P`` and ``P'`` there by one inverse FFT of its coefficients: its ``midpoints()``)."""
    k = lq.k
    mid, P, dP = interp.midpoints()
    H = evaluate_many(lq.Ham_fn, mid)  # [[A, -Rbar], [-Q, -A^T]]: the three matrices from one mapped call
    A, Rbar, Q = H[:, :k, :k], -H[:, :k, k:], -H[:, k:, :k]
    return float(np.max(relative_riccati_residual(A, Rbar, Q, P, dP)))


def _interpolant(P_nodes: np.ndarray, T: float, warp: PeriodWarp):
    """``P`` through its samples at the warp's nodes: a Fourier series in ``t``, or in the warped time ``s``."""
    series = PeriodicInterpolant.from_samples(P_nodes, T)
    return series if warp.is_identity else WarpedInterpolant(series, warp)


def solve_periodic_riccati(lq: PeriodicLQ, *, segments: int | None = None, tol: float = 1e-9,
                           rtol: float = DEFAULT_RTOL, max_segments: int = 8447, sweeps: int = 3
                           ) -> PeriodicRiccatiSolution:
    """Stabilizing periodic solution of eq. (11) [p1Riccati] by Proposition I.1 with multiple shooting.

    Parameters
    ----------
    lq : PeriodicLQ
        ``A(t), Rbar(t), Q(t)``.
    segments : int or None, optional
        Initial number of segments (odd; None: 65; raised where ``Ham(t)`` is fast, by
        :func:`~orbitlib.core.warp.segments_for_growth`, and placed by :func:`~orbitlib.core.warp.rate_warp`);
        doubled (``2N + 1``) until the residual certificate meets ``tol``
        (or, once the interpolant resolves ``P``, stops improving by 10 % per doubling: the residual's floor is set by
        the integration tolerance ``rtol``); never more than ``max_segments``.
    tol : float, optional
        Required max relative Riccati residual at the segment midpoints.
    rtol : float, optional
        Relative tolerance of the segment transition matrices
        (:func:`~orbitlib.core.integrate.transition_matrices`: the Gauss-Legendre method's step-doubling test up to
        ``2k = GAUSS_MAX_DIM``; CVODES' beyond, or where the Gauss-Legendre method would need too many steps).
    max_segments : int, optional
        Bound on the number of segments. Where ``Ham(t)`` has fast parts the nodes follow a
        :class:`~orbitlib.core.warp.PeriodWarp`: Van der Pol's relaxation oscillation, whose ``P(t)`` has sharp
        corners, needs 8447 equally spaced nodes at ``mu = 5`` and is left at a residual of 5e-4 by them at
        ``mu = 10``; on the warp's nodes a few thousand suffice at both.
    sweeps : int, optional
        Most backward sweeps through the segments that refine ``P(0)`` until it is periodic.

    Returns
    -------
    PeriodicRiccatiSolution
        ``P(t)`` with its multipliers and certificate.

    Raises
    ------
    UnitCircleMultiplierError
        ``M_Ham(T, 0)`` has multipliers on the unit circle (no hyperbolic splitting).
    NotStabilizableError
        The stable subspace is not a graph over the ``xa``-space (``X_s`` singular), which by Proposition I.1
        means ``(A, Rbar)`` is not stabilizable.
    RiccatiAccuracyError
        The residual stays above ``tol`` at ``max_segments``.
    IntegrationError
        The variational equation of ``Ham`` could not be integrated.
    InvalidCostError
        The weights' scale makes ``Ham`` too stiff to integrate over a period (:meth:`PeriodicLQ.check_integrable`).
    InvalidSystemError
        ``Ham(t)`` is not finite at some phase (named).
    """
    k = lq.k
    T = lq.period
    profile = lq.growth_profile  # for the segment count (no segment growing too much) and the warp
    N = min(segments_for_growth(lq.Ham_fn, T, int(segments or 65), profile=profile), max_segments)
    if N % 2 == 0:
        N += 1 if N < max_segments else -1
    lq.check_integrable(max(N, max_segments), "solve_periodic_riccati")
    warp = lq.warp  # the identity unless Ham(t) has fast parts (a relaxation oscillation)
    previous = np.inf
    while True:
        tm = transition_matrices(lq.Ham_fn, T, N, rtol=rtol, nodes=None if warp.is_identity else warp.nodes(N),
                                 profile=profile)
        split = split_multipliers(tm)
        if not split.hyperbolic:
            raise UnitCircleMultiplierError(
                "the monodromy of Ham(t) has multipliers on the unit circle "
                f"({np.array2string(split.on_unit_circle, precision=8)}): Proposition I.1 needs none. Typically "
                "(Q, A) is not detectable on the unit circle (Theorem I.1); add weight on the undamped directions",
                split.on_unit_circle)
        basis = stable_subspace(tm, k, spectrum=split.spectrum)
        X, Y = basis[:k], basis[k:]
        cond = np.linalg.cond(X)
        if not np.isfinite(cond) or cond > 1e10:
            raise NotStabilizableError(
                f"the stable subspace of M_Ham(T, 0) is not a graph over xa (cond X_s = {cond:.3g}); by Proposition "
                "I.1 the pair (A(t), Rbar(t)) is not stabilizable. Check the hypotheses with check_hypotheses()")
        P0 = np.linalg.solve(X.T, Y.T).T
        P0 = 0.5 * (P0 + P0.T)
        for _ in range(max(1, sweeps)):
            P_all, asym = _sweep(tm, P0)
            periodicity = float(np.max(np.abs(P_all[0] - P0)) / max(1.0, np.max(np.abs(P0))))
            P0 = P_all[0]
            if periodicity < 1e-3 * tol:
                break
        interp = _interpolant(P_all[:N], T, warp)
        residual = _midpoint_residual(lq, interp)
        resolved = interp.tail_ratio() < 1e-8  # before that the residual may plateau (a sharp P(t) under-resolved)
        if residual <= tol or 2 * N + 1 > max_segments or (resolved and residual > 0.9 * previous):
            break
        previous = residual
        N = 2 * N + 1
    if not np.isfinite(residual) or residual > tol:
        raise RiccatiAccuracyError(f"periodic Riccati residual {residual:.3g} > tol {tol:.3g} with {N} segments "
                                   "(it stopped improving or reached max_segments); tighten rtol, raise max_segments "
                                   "or loosen tol")
    cl = _closed_loop_multipliers(tm, P_all)
    return PeriodicRiccatiSolution(lq, tm.nodes[:N], P_all[:N], interp, split, cl, residual, periodicity, asym, N)


def solve_periodic_riccati_backward(lq: PeriodicLQ, *, samples: int = 129, tol: float = 1e-12,
                                    rtol: float = DEFAULT_RTOL, max_periods: int = 10000) -> PeriodicRiccatiSolution:
    """Classical baseline: integrate eq. (11) [p1Riccati] backward from ``P(T) = 0`` period after period until periodic.

    Stops when ``P(0)`` changes by less than ``tol`` (relative) over one period, or when the change has stopped
    decreasing for three periods below ``1e-8`` (the integration's noise floor). Converges, for a stabilizable and
    detectable problem, at the rate of the squared largest stable multiplier per period.

    Parameters
    ----------
    lq : PeriodicLQ
        ``A(t), Rbar(t), Q(t)``.
    samples : int, optional
        Number of nodes of ``P`` over one period (made odd).
    tol : float, optional
        Relative change of ``P(0)`` over one period that stops the iteration.
    rtol : float, optional
        CVODES relative tolerance.
    max_periods : int, optional
        Bound on the number of periods integrated.

    Returns
    -------
    PeriodicRiccatiSolution
        The same result type as :func:`solve_periodic_riccati` (``method='backward (k periods)'``).

    Raises
    ------
    IntegrationError
        The Riccati equation blew up or could not be integrated.
    """
    k = lq.k
    T = lq.period
    N = samples if samples % 2 else samples + 1
    sigma = ca.SX.sym("sigma")
    Pv = ca.SX.sym("P", k * k)
    P = ca.reshape(Pv, k, k)
    t = T - sigma
    A = lq.A(t)
    rhs = ca.mtimes(A.T, P) + ca.mtimes(P, A) - ca.mtimes([P, lq.Rbar(t), P]) + lq.Q(t)
    grid = T - uniform_nodes(T, N)[::-1][:-1]  # sigma values of t_{N-1}, ..., t_1 ; then sigma = T (t = 0)
    grid = np.r_[grid, T]
    integ = cvodes_integrator("riccati_backward", {"x": Pv, "t": sigma, "ode": ca.vec(rhs)}, 0.0, grid, rtol=rtol)
    P_T = np.zeros((k, k))
    periods = stalled = 0
    change = best = np.inf
    while periods < max_periods:
        out = checked(integ(x0=P_T.reshape(-1, order="F"))["xf"], "backward Riccati")
        P_0 = out[:, -1].reshape(k, k, order="F")
        change = float(np.max(np.abs(P_0 - P_T)) / max(1.0, np.max(np.abs(P_0))))
        P_T = 0.5 * (P_0 + P_0.T)
        periods += 1
        stalled = stalled + 1 if (change >= 0.9 * best and change < 1e-8) else 0
        best = min(best, change)
        if change < tol or stalled >= 3:
            break
    # nodes t_0 = 0 (last output), t_1..t_{N-1} (outputs in reverse order)
    vals = [out[:, j].reshape(k, k, order="F") for j in range(out.shape[1])]
    P_nodes = np.stack([vals[-1]] + vals[:-1][::-1])
    P_nodes = 0.5 * (P_nodes + np.swapaxes(P_nodes, 1, 2))
    interp = PeriodicInterpolant.from_samples(P_nodes, T)
    residual = _midpoint_residual(lq, interp)
    tm = segment_transition_matrices(lq.Ham_fn, T, N, rtol=rtol)
    split = split_multipliers(tm)
    cl = _closed_loop_multipliers(tm, np.concatenate([P_nodes, P_nodes[:1]]))
    return PeriodicRiccatiSolution(lq, uniform_nodes(T, N), P_nodes, interp, split, cl, residual, change, 0.0, N,
                                   method=f"backward ({periods} periods)")
