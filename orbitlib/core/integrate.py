"""ODE integration with CVODES (through CasADi): flows and segment-wise transition matrices.

Transition matrices of a linear periodic system ``y' = A(t) y`` are computed segment by segment, each
segment from the identity (multiple shooting), so that large Floquet multipliers do not destroy the
accuracy of the individual factors. The monodromy matrix is their ordered product.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from ..errors import IntegrationError
from ..tools.interrupt import interruptible
from .expressions import numeric_caller
from .periodic_qr import ordered_product

__all__ = [
    "DEFAULT_RTOL",
    "cvodes_options",
    "cvodes_integrator",
    "SegmentMap",
    "segment_map",
    "checked",
    "TransitionMatrices",
    "segment_transition_matrices",
    "gauss_transition_matrices",
    "transition_matrices",
    "evaluate_many",
    "GAUSS_STAGES",
    "GAUSS_MAX_DIM",
    "integrate",
    "failure_reason",
]

#: Relative tolerance of CVODES used throughout unless stated otherwise.
DEFAULT_RTOL = 1e-12


def cvodes_options(rtol: float, atol: float | None = None, method: str = "bdf") -> dict:
    """The CVODES options used throughout: tolerances, a step bound, and failures as errors rather than C-level chatter.

    Parameters
    ----------
    rtol : float
        Relative tolerance.
    atol : float or None, optional
        Absolute tolerance (default ``rtol * 1e-2``).
    method : str, optional
        ``"bdf"`` (stiff, the default) or ``"adams"`` (non-stiff multistep, no Jacobian).

    Returns
    -------
    dict
        Options for ``casadi.integrator(..., "cvodes", ...)``.

    Raises
    ------
    ValueError
        An unknown ``method``.
    """
    opts = {
        "reltol": rtol,
        "abstol": atol if atol is not None else rtol * 1e-2,
        "max_num_steps": 200000,
        "show_eval_warnings": False,
        "disable_internal_warnings": True,  # failures surface as IntegrationError, not as C-level chatter
    }
    if method == "adams":
        opts.update(linear_multistep_method="adams", nonlinear_solver_iteration="functional")
    elif method != "bdf":
        raise ValueError(f"method must be 'adams' or 'bdf', got {method!r}")
    return opts


_CVODES_FLAGS = {
    "CV_TOO_MUCH_WORK": "more than max_num_steps steps were needed (a stiff or exploding solution, or a very long span)",
    "CV_CONV_FAILURE": "the step size fell below its minimum (the solution blows up or the model is singular there)",
    "CV_ERR_FAILURE": "the step size fell below its minimum (the solution blows up or the model is singular there)",
    "CV_RHSFUNC_FAIL": "the right-hand side could not be evaluated (NaN, or outside the model's domain)",
    "CV_TOO_CLOSE": "the integration interval is too short",
}


def failure_reason(exc: Exception) -> str:
    """One line saying why a CasADi integrator (CVODES) call failed, from the error text it raised.

    Parameters
    ----------
    exc : Exception
        The error raised by the integrator call.

    Returns
    -------
    str
        The meaning of the CVODES flag, or the last line of the error text (at most 300 characters).
    """
    text = str(exc)
    for flag, meaning in _CVODES_FLAGS.items():
        if flag in text:
            return f"CVODES stopped: {meaning} [{flag}]"
    lines = [ln.strip() for ln in text.splitlines() if ln.strip() and "Error in Function::call" not in ln]
    return " ".join((lines[-1] if lines else text).split())[:300]


def cvodes_integrator(name: str, dae: dict, t0: float, grid, *, rtol: float, atol: float | None = None,
                      method: str = "bdf", **options) -> ca.Function:
    """``casadi.integrator(name, "cvodes", dae, t0, grid, ...)`` with :func:`cvodes_options` and extra ``options``.

    Parameters
    ----------
    name : str
        Name of the CasADi function.
    dae : dict
        ``{"x": ..., "ode": ...}`` and optionally ``"p"``, ``"t"`` (CasADi's problem dict).
    t0 : float
        Initial time.
    grid : float or array_like
        Output time(s).
    rtol : float
        Relative tolerance.
    atol : float or None, optional
        Absolute tolerance (default ``rtol * 1e-2``).
    method : str, optional
        ``"bdf"`` or ``"adams"``.
    **options
        Further CVODES options, overriding the defaults (e.g. ``max_num_steps``, ``error_on_fail``).

    Returns
    -------
    casadi.Function
        The integrator.
    """
    return ca.integrator(name, "cvodes", dae, t0, grid, {**cvodes_options(rtol, atol, method), **options})


def checked(values, what: str) -> np.ndarray:
    """``values`` as a float array, or :class:`~orbitlib.errors.IntegrationError` if any is NaN or infinite.

    Parameters
    ----------
    values : array_like
        An integrator's output.
    what : str
        What was integrated (for the message).

    Returns
    -------
    numpy.ndarray
        The values.

    Raises
    ------
    IntegrationError
        The integration returned NaN or inf (the solution blew up).
    """
    out = np.array(values, dtype=float)
    if not np.all(np.isfinite(out)):
        raise IntegrationError(f"{what}: the integration returned NaN/inf (the solution blew up); "
                               "shorten the horizon or check the model near this state")
    return out


@dataclass(frozen=True)
class TransitionMatrices:
    """Transition matrices ``Phi_j = M(t_{j+1}, t_j)`` over a grid of one period (uniform, or a warp's nodes).

    Attributes
    ----------
    nodes : numpy.ndarray
        ``t_0 = 0 < t_1 < ... < t_N = T``.
    segments : numpy.ndarray
        Array of shape ``(N, d, d)`` with ``segments[j] = M(t_{j+1}, t_j)``.
    """

    nodes: np.ndarray
    segments: np.ndarray

    @property
    def period(self) -> float:
        """The period ``T = t_N``."""
        return float(self.nodes[-1])

    @property
    def count(self) -> int:
        """Number of segments ``N``."""
        return self.segments.shape[0]

    def monodromy(self, start: int = 0) -> np.ndarray:
        """Monodromy ``M(t_start + T, t_start)`` as the cyclic product of the segment matrices.

        Parameters
        ----------
        start : int, optional
            Index of the node ``t_start`` the product starts (and ends) at.

        Returns
        -------
        numpy.ndarray
            The monodromy matrix, shape ``(d, d)``.
        """
        return ordered_product(np.roll(self.segments, -start, axis=0))

    def fundamental(self) -> np.ndarray:
        """``M(t_j, 0)`` for every node, shape ``(N + 1, d, d)``.

        Forward products; ill-conditioned for large multipliers.

        Returns
        -------
        numpy.ndarray
            The fundamental matrices at the nodes, the identity first.
        """
        d = self.segments.shape[1]
        out = np.empty((self.count + 1, d, d))
        out[0] = np.eye(d)
        for j in range(self.count):
            out[j + 1] = self.segments[j] @ out[j]
        return out


def segment_transition_matrices(matrix, period: float, segments: int, *, rtol: float = DEFAULT_RTOL,
                                atol: float | None = None, t_start: float = 0.0,
                                method: str = "adams", nodes=None) -> TransitionMatrices:
    """Transition matrices of ``y' = matrix(t) y`` on ``segments`` equal segments of ``[t_start, t_start + period]``
    (or between given ``nodes``).

    ``matrix`` is a CasADi function of the scalar time returning a square matrix. Every segment is
    integrated from the identity by CVODES (Adams by default: the variational equations here are not stiff;
    ``method='bdf'`` for stiff ones); all segments run in one mapped call.

    Parameters
    ----------
    matrix : casadi.Function
        ``t -> d x d`` coefficient matrix.
    period : float
        Length of the interval.
    segments : int
        Number of equal segments ``N >= 1``.
    rtol : float, optional
        Relative tolerance of CVODES.
    atol : float or None, optional
        Absolute tolerance (None: the default derived from ``rtol``).
    t_start : float, optional
        Start of the interval.
    method : str, optional
        ``"adams"`` (falls back to BDF where it fails) or ``"bdf"``.
    nodes : array_like or None, optional
        ``segments + 1`` increasing times from ``t_start`` to ``t_start + period`` (a
        :class:`~orbitlib.core.warp.PeriodWarp`'s); None: equally spaced.

    Returns
    -------
    TransitionMatrices
        The nodes and the ``N`` segment matrices.

    Raises
    ------
    ValueError
        ``segments < 1`` or an unknown ``method``.
    IntegrationError
        The variational equation could not be integrated (nor by BDF).
    """
    given = nodes is not None
    nodes = _checked_nodes(period, segments, t_start, nodes)
    d = matrix.size1_out(0)
    # MX: the right-hand side calls the compiled matrix function instead of inlining its expression graph (an SX
    # graph of d^2 states made CVODES' construction cost seconds at d = 30; the values are the same)
    s = ca.MX.sym("s")
    t0 = ca.MX.sym("t0")
    Y = ca.MX.sym("Y", d, d)
    if not given:
        h = period / segments
        p, rhs, end, values = t0, ca.mtimes(matrix(t0 + s), Y), h, ca.DM(nodes[:-1]).T
    else:  # segment j as s in [0, 1]: y' = h_j M(t_j + h_j s) y
        hj = ca.MX.sym("h")
        p, rhs, end = ca.vertcat(t0, hj), hj * ca.mtimes(matrix(t0 + hj * s), Y), 1.0
        values = ca.DM(np.vstack([nodes[:-1], np.diff(nodes)]))
    x0 = ca.repmat(ca.vec(ca.DM.eye(d)), 1, segments)
    last = None
    for m in (method, "bdf") if method != "bdf" else ("bdf",):  # a stiff variational equation: BDF where Adams fails
        integ = cvodes_integrator("transition", {"x": ca.vec(Y), "t": s, "p": p, "ode": ca.vec(rhs)}, 0.0, end,
                                  rtol=rtol, atol=atol, method=m)
        try:
            with interruptible():
                out = segment_map(integ, segments, d)(x0=x0, p=values)
            xf = checked(out["xf"], "transition matrices")
            break
        except (RuntimeError, IntegrationError) as exc:  # CVODES failure
            last = exc
    else:
        raise IntegrationError(f"the variational equation could not be integrated: {failure_reason(last)}") from last
    mats = np.stack([xf[:, j].reshape(d, d, order="F") for j in range(segments)])
    return TransitionMatrices(nodes=nodes, segments=mats)


def _usable_cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not Linux
        return os.cpu_count() or 1


#: Threads over which :func:`segment_transition_matrices` and the orbit's shooting integrate their segments (CasADi's
#: thread map: one CVODES memory per thread), for ``d`` of at least ``SEGMENT_THREADS_MIN_DIM``; below, one thread (a
#: small system's segments take microseconds each). At most 2, and no more than the CPUs this process may use.
SEGMENT_THREADS = max(1, min(2, _usable_cpus()))
SEGMENT_THREADS_MIN_DIM = 16


class SegmentMap:
    """``fn`` over ``segments`` segments on ``threads`` threads, ``threads`` segments per CasADi call.

    CVODES in CasADi's worker threads does not see Ctrl-C, and Python's handler runs only once the call returns: one
    call over every segment would hold an interrupt for the whole period (seconds to tens of seconds at ``n = 64``),
    a call per ``threads`` segments holds it for one segment's integration. Called like the ``casadi.Function`` that
    ``fn.map(segments)`` would be, with every input positional or every one by keyword: each input is one segment's
    size (shared by all segments) or ``segments`` such blocks side by side (a vector for a ``1 x 1`` input may be a
    row or a column, as CasADi takes it); the outputs are the same.

    Parameters
    ----------
    fn : casadi.Function
        One segment's function, with at least one input and one output.
    segments : int
        Number of segments.
    threads : int
        Threads (and segments per call).

    Raises
    ------
    ValueError
        ``fn`` has no input or no output, or fewer than one segment or thread.
    """

    def __init__(self, fn: ca.Function, segments: int, threads: int):
        if fn.n_in() < 1 or fn.n_out() < 1 or int(segments) < 1 or int(threads) < 1:
            raise ValueError("SegmentMap needs a function with inputs and outputs, and at least one segment and thread")
        self.fn, self.segments, self.threads = fn, int(segments), int(threads)
        self._maps: dict = {}

    def _mapped(self, count: int) -> ca.Function:
        if count not in self._maps:
            self._maps[count] = self.fn.map(count, "thread", min(self.threads, count))
        return self._maps[count]

    def _checked(self, i: int, value):
        """Input ``i`` as a CasADi matrix of one segment's or of all segments' size (a ValueError otherwise)."""
        value = ca.DM(value) if not isinstance(value, (ca.DM, ca.MX, ca.SX)) else value
        r, c = self.fn.size1_in(i), self.fn.size2_in(i)
        if value.size2() == 1 and value.size1() in (c, c * self.segments) and r == 1 and value.size1() != r:
            value = value.T  # a column vector for a 1 x 1 input: CasADi transposes it
        if value.size1() != r or value.size2() not in (c, c * self.segments):
            raise ValueError(f"input {self.fn.name_in(i)!r} of {self.fn.name()!r} mapped over {self.segments} "
                             f"segments must be {r} x {c} or {r} x {c * self.segments}, got {value.size1()} x "
                             f"{value.size2()}")
        return value

    def _chunk(self, i: int, value, a: int, b: int):
        """Input ``i``'s columns of segments ``a .. b - 1`` (an input of one segment's size is shared)."""
        c = self.fn.size2_in(i)
        return value[:, a * c:b * c] if value.size2() == c * self.segments and self.segments > 1 else value

    def __call__(self, *args, **kwargs):
        if args and kwargs:
            raise SyntaxError("SegmentMap: give every input positionally or every one by keyword, as casadi.Function")
        named = bool(kwargs)
        index = [self.fn.index_in(k) for k in kwargs] if named else list(range(len(args)))
        values = [self._checked(i, v) for i, v in zip(index, kwargs.values() if named else args)]
        parts = []
        with interruptible():
            for a in range(0, self.segments, self.threads):
                b = min(a + self.threads, self.segments)
                chunk = [self._chunk(i, v, a, b) for i, v in zip(index, values)]
                out = self._mapped(b - a)(**dict(zip(kwargs, chunk))) if named else self._mapped(b - a)(*chunk)
                parts.append(out)
        if named or not args:  # CasADi returns a dict for a call without arguments too
            return {k: ca.horzcat(*[p[k] for p in parts]) for k in parts[0]}
        if self.fn.n_out() == 1:
            return ca.horzcat(*parts)
        return tuple(ca.horzcat(*[p[j] for p in parts]) for j in range(self.fn.n_out()))


def segment_map(fn: ca.Function, segments: int, d: int):
    """``fn`` mapped over ``segments`` independent segments: serially, or over ``SEGMENT_THREADS`` threads for a system
    of dimension ``d >= SEGMENT_THREADS_MIN_DIM`` (CasADi's thread map, one memory per thread; a
    :class:`SegmentMap`, so that Ctrl-C ends it within one segment's integration).

    Parameters
    ----------
    fn : casadi.Function
        One segment's function (an integrator, a flow map).
    segments : int
        Number of segments.
    d : int
        Dimension of the system (decides the threads).

    Returns
    -------
    casadi.Function or SegmentMap
        The mapped function: inputs and outputs side by side, one column block per segment.
    """
    if SEGMENT_THREADS > 1 and d >= SEGMENT_THREADS_MIN_DIM and segments > 1:
        return SegmentMap(fn, segments, SEGMENT_THREADS)
    return fn.map(segments)


#: Stages of the Gauss-Legendre method of :func:`gauss_transition_matrices` (order ``2 s = 8``).
GAUSS_STAGES = 4
# the first steps' error constant, optimistic by design: (s!)^4 / ((2s)!^3 (2s + 1)) = 5.6e-10 (the quadrature's); the
# error of m steps over a segment is ~C (size h)^9 / m^8 with C = 3.9e-8 for a constant matrix (the [4/4] Pade
# approximant's (s!)^2 / ((2s)! (2s + 1)!)) and 1.7e-6 measured on y' = cos(t) y. Too few first steps cost one more
# pass (the error estimate then sets the steps), too many a multiple of the work: on the Stuart-Landau ring at n = 64
# the periodic Riccati stage took 11.5 s with this guess and 47 s with C = 2e-6.
_GAUSS_ERROR_CONSTANT = 5.6e-10
_GAUSS_DOUBLINGS = 12  # a segment's steps are doubled at most this many times


@lru_cache(maxsize=4)
def _gauss_tableau(stages: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nodes ``c``, weights ``b`` and matrix ``A`` of the ``stages``-stage Gauss-Legendre Runge-Kutta method:
    ``a_ij`` is the integral from 0 to ``c_i`` of the ``j``-th Lagrange polynomial on ``c``."""
    x, w = np.polynomial.legendre.leggauss(stages)
    c, b = (x + 1) / 2, w / 2
    P = np.polynomial.polynomial
    A = np.empty((stages, stages))
    for j in range(stages):
        lagrange = P.polyfromroots(np.delete(c, j))
        A[:, j] = P.polyval(c, P.polyint(lagrange / P.polyval(c[j], lagrange)))
    return c, b, A


def _checked_nodes(period: float, segments: int, t_start: float, nodes) -> np.ndarray:
    """``segments + 1`` increasing nodes from ``t_start`` to ``t_start + period``: equally spaced, or ``nodes`` checked."""
    if segments < 1:
        raise ValueError("segments must be >= 1")
    if nodes is None:
        return t_start + np.arange(segments + 1) * (period / segments)
    nodes = np.asarray(nodes, dtype=float)
    if nodes.shape != (segments + 1,) or not np.all(np.diff(nodes) > 0) or \
            abs(nodes[0] - t_start) > 1e-12 * period or abs(nodes[-1] - t_start - period) > 1e-12 * period:
        raise ValueError(f"nodes must be {segments + 1} increasing times from t_start to t_start + period")
    return nodes


#: Mapped evaluations of :func:`evaluate_many`, keyed by the function's identity and the number of times (the
#: function is kept with its entry so that its id is not reused); bounded, the oldest go first.
_MAPPED: dict = {}
_MAPPED_SIZE = 64
_MAPPED_MAX_ENTRIES = 2 ** 17  # outputs up to 1 MB are evaluated through a kept buffer

#: An SX function of the time is evaluated ``B`` times per call of CasADi's serial map, those ``B`` calls expanded
#: into one SX function (a power of two up to 16, with at most this many instructions): the map's overhead per call,
#: about 0.1 us, is many times the cost of a small ``Ham(t)`` (9 instructions for the mass-spring's; 520 times in 150 us
#: one by one, in 28 us by blocks of 16, the same values bit for bit). Building a block takes about 1 ms.
_BLOCK_INSTRUCTIONS = 4096
_BLOCK_MAX = 16


def _dense(fn: ca.Function) -> ca.Function:
    """``fn`` with a dense output (an SX wrapper for an SX function, MX otherwise)."""
    if fn.sparsity_out(0).is_dense():
        return fn
    t = ca.SX.sym("t") if fn.is_a("SXFunction") else ca.MX.sym("t")
    return ca.Function(f"{fn.name()}_dense", [t], [ca.densify(fn(t))])


def _dense_block(fn: ca.Function, count: int) -> tuple[ca.Function, int]:
    """``(block, B)``: :func:`_dense` ``fn`` at ``B <= count`` times per call (``1 x B -> rows x (cols B)``), expanded
    into one SX function; ``B = 1`` for an MX function."""
    dense = _dense(fn)
    if not fn.is_a("SXFunction"):
        return dense, 1
    B = _BLOCK_MAX
    while B > 1 and (B > count or B * max(1, fn.n_instructions()) > _BLOCK_INSTRUCTIONS):
        B //= 2
    return (dense.map(B).expand() if B > 1 else dense), B


def _mapped_caller(fn: ca.Function, count: int):
    """``times -> flat values``: ``fn`` at ``count`` times, the ``rows x (cols count)`` output column by column,
    through a preallocated buffer (:func:`~orbitlib.core.expressions.numeric_caller`) and in blocks of
    :func:`_dense_block` (the times padded with the last one to a whole number of blocks)."""
    key = (id(fn), count)
    hit = _MAPPED.get(key)
    if hit is None:
        if len(_MAPPED) >= _MAPPED_SIZE:
            _MAPPED.pop(next(iter(_MAPPED)), None)
        block, B = _dense_block(fn, count)
        blocks = -(-count // B)
        call = numeric_caller(block.map(blocks))
        pad, size = blocks * B - count, fn.size1_out(0) * fn.size2_out(0) * count
        if not pad:
            evaluate = call
        else:
            def evaluate(times):
                times = np.asarray(times, dtype=float).reshape(-1)
                return call(np.concatenate([times, np.full(pad, times[-1])]))[:size]
        hit = _MAPPED[key] = (fn, evaluate)
    return hit[1]


def evaluate_many(fn: ca.Function, times) -> np.ndarray:
    """Evaluate a CasADi function of the scalar time at many ``times``: array ``(len(times), rows, cols)``.

    One mapped call through a buffer, a small SX function evaluated in expanded blocks of up to 16 times (about 8 us
    for the mass-spring's ``Ham(t)`` at 65 times, 28 us at 520, against 300 us for building the map and converting
    its ``DM``); the mapped function is kept for the next call with as many times. Outputs of
    more than ``2**17`` entries (a growth profile of a large system) take a plain mapped call and keep nothing.

    Parameters
    ----------
    fn : casadi.Function
        ``t -> rows x cols`` matrix.
    times : float or array_like
        The times.

    Returns
    -------
    numpy.ndarray
        The values, shape ``(len(times), rows, cols)``.
    """
    times = np.atleast_1d(np.asarray(times, dtype=float)).reshape(-1)
    r, c = fn.size1_out(0), fn.size2_out(0)
    if r * c * times.size > _MAPPED_MAX_ENTRIES:  # a large output (a growth profile at n = 64): no buffer kept
        out = np.array(fn.map(times.size)(ca.DM(times).T), dtype=float)  # r x (c N)
        return out.reshape(r, times.size, c).transpose(1, 0, 2)
    flat = _mapped_caller(fn, times.size)(times)  # the r x (c N) output, column by column
    return flat.reshape(times.size, c, r).transpose(0, 2, 1)


def _matrices_at(matrix: ca.Function, times: np.ndarray) -> np.ndarray:
    """:func:`evaluate_many` of a square ``matrix``, or IntegrationError if a value is not finite."""
    out = evaluate_many(matrix, times)
    if not np.all(np.isfinite(out)):
        raise IntegrationError("the coefficient matrix is not finite at some time of the period; check the model there")
    return out


def gauss_transition_matrices(matrix, period: float, segments: int, *, rtol: float = DEFAULT_RTOL,
                              t_start: float = 0.0, nodes=None, profile=None,
                              max_steps: int = 1 << 20) -> TransitionMatrices:
    """Transition matrices of ``y' = matrix(t) y`` on the segments of a period by the Gauss-Legendre method, with
    error control by step doubling.

    The same result as :func:`segment_transition_matrices` for small systems, at a fraction of its cost: every step
    of every segment is one batched linear solve (``GAUSS_STAGES`` stages, order 8), with ``matrix`` evaluated at all
    the stages' times by one mapped call, and the steps of a segment multiplied pairwise (a matrix that is the same at
    every stage, bit for bit, takes one solve per distinct step length: the satellite's ``Ham``). The method is
    symplectic: for a Hamiltonian ``matrix(t)`` every segment matrix is symplectic to rounding (so symplecticity is
    then no measure of its accuracy).

    Segment ``j`` starts with ``m_j`` equal steps (a power of two) such that ``size_j h_j / m_j <= min(1,
    (rtol / 5.6e-10)^(1/9))``, an optimistic guess (the error of ``m`` steps over a segment is about
    ``C (size h)^9 / m^8``, with ``C = 3.9e-8`` for a constant matrix and ``1.7e-6`` measured on
    ``y' = cos(t) y``); ``size_j`` is the largest of ``matrix``'s 2-norm at the segment's ends and midpoint, the
    rate at which it varies (from its second difference there) and the ``profile``'s rates over the segment. Each
    segment is then computed with ``m_j`` and ``2 m_j`` steps; where the two differ by more than ``rtol`` (relative
    to ``max(1, |Phi_j|)``; at least 100 times the rounding unit) its steps are raised by the factor the difference
    asks for (at least 2; the error falls like ``m^-8``), and the ``2 m_j``-step matrix (about ``2^8`` times more
    accurate than the estimate) is returned.
    Variation faster than every step's Gauss points can still escape this control (as it can an adaptive
    integrator's); the periodic Riccati solver certifies its result by the Riccati equation's residual.

    Parameters
    ----------
    matrix : casadi.Function
        ``t -> d x d`` coefficient matrix.
    period : float
        Length of the interval.
    segments : int
        Number of segments ``N >= 1``.
    rtol : float, optional
        Largest accepted difference between the ``m``- and the ``2 m``-step matrix of a segment.
    t_start : float, optional
        Start of the interval.
    nodes : array_like or None, optional
        ``segments + 1`` increasing times from ``t_start`` to ``t_start + period``; None: equally spaced.
    profile : tuple of numpy.ndarray or None, optional
        ``(times, rates)``: local rates of ``matrix`` (e.g. :func:`~orbitlib.core.warp.rate_profile`'s spectral
        radii at many times of the period, relative to ``t_start``) that size the first steps where they exceed the
        probes'.
    max_steps : int, optional
        Bound on the total number of steps of the finer computation.

    Returns
    -------
    TransitionMatrices
        The nodes and the ``N`` segment matrices.

    Raises
    ------
    ValueError
        ``segments < 1`` or malformed ``nodes``.
    IntegrationError
        ``matrix`` is not finite somewhere, or the segments need more than ``max_steps`` steps.
    """
    nodes = _checked_nodes(period, segments, t_start, nodes)
    d = matrix.size1_out(0)
    h = np.diff(nodes)
    with interruptible():
        probe = _matrices_at(matrix, np.concatenate([nodes, nodes[:-1] + 0.5 * h]))
        floor = _profile_maxima(profile, nodes - t_start) if profile is not None else np.zeros(segments)
        order = 2 * GAUSS_STAGES
        # an optimistic first guess, one step's error C (size h)^9 at rtol; the doubling below corrects it
        rate = min(1.0, (rtol / _GAUSS_ERROR_CONSTANT) ** (1.0 / (order + 1)))
        # the Frobenius norms bound the sizes from above (raised by 1e-12: a rank-1 matrix's computed 2-norm may exceed
        # its computed Frobenius norm by an ulp or two): where the bound asks for one step, so do the 2-norms
        size = _segment_sizes(probe, h, floor, _frobenius_norms, np.sqrt(d)) * (1.0 + 1e-12)
        if np.any(_first_steps(size, h, rate) > 1.0):
            size = _segment_sizes(probe, h, floor, _spectral_norms, 1.0)
        steps_f = _first_steps(size, h, rate)
        if not np.all(np.isfinite(steps_f)) or 2 * steps_f.sum() > max_steps:  # before any cast: no overflow
            raise IntegrationError(f"the Gauss-Legendre transition matrices need more than max_steps = {max_steps} "
                                   f"steps: the coefficients reach a rate of {np.max(size):.3g}")
        steps = steps_f.astype(np.int64)
        accept = max(rtol, 100 * np.finfo(float).eps)
        out = np.empty((segments, d, d))
        pending = np.arange(segments)
        # the m- and the 2m-step matrices of every segment from one evaluation of the matrix and one batched solve
        both = _gauss_by_steps(matrix, nodes, h, np.concatenate([pending, pending]), np.concatenate([steps, 2 * steps]),
                               d)
        coarse, fine = both[:segments], both[segments:]
        for attempt in range(_GAUSS_DOUBLINGS):
            scale = np.maximum(1.0, np.max(np.abs(fine), axis=(1, 2)))
            excess = np.max(np.abs(fine - coarse), axis=(1, 2)) / (accept * scale)
            ok = excess <= 1.0
            out[pending[ok]] = fine[ok]
            pending, fine, excess = pending[~ok], fine[~ok], excess[~ok]
            if not pending.size or attempt == _GAUSS_DOUBLINGS - 1:
                break
            # the error falls like m^-8: the factor the difference asks for (at least 2), as a power of two
            excess = np.where(np.isfinite(excess), excess, np.inf)  # a blown-up difference asks for the most
            with np.errstate(over="ignore", invalid="ignore"):
                factor = 2.0 ** np.ceil(np.log2(np.clip(excess ** (1.0 / order), 2.0, float(max_steps))))
            doubled = factor == 2.0  # their 2m-step matrices are the next coarse ones
            steps[pending] = (steps[pending] * factor).astype(np.int64)
            if 2 * int(steps.sum()) > max_steps:
                break
            # the next 2m-step matrices and the m-step ones not at hand, again in one evaluation and one solve
            redo = pending[~doubled]
            both = _gauss_by_steps(matrix, nodes, h, np.concatenate([pending, redo]),
                                   np.concatenate([2 * steps[pending], steps[redo]]), d)
            coarse = np.empty_like(fine)
            coarse[doubled] = fine[doubled]
            coarse[~doubled] = both[pending.size:]
            fine = both[:pending.size]
        if pending.size:
            raise IntegrationError(f"the Gauss-Legendre transition matrices did not reach rtol = {rtol:g} on "
                                   f"{pending.size} of {segments} segments within {_GAUSS_DOUBLINGS} doublings and "
                                   f"max_steps = {max_steps} steps")
    return TransitionMatrices(nodes=nodes, segments=checked(out, "transition matrices"))


def _segment_sizes(probe: np.ndarray, h: np.ndarray, floor: np.ndarray, norms, slack: float) -> np.ndarray:
    """``size_j`` of :func:`gauss_transition_matrices`: the largest ``norms`` of ``matrix`` at segment ``j``'s ends and
    midpoint (``probe``: the nodes, then the midpoints), the rate at which it varies there, and ``floor`` (the
    profile's rates). ``norms`` may be an upper bound of the 2-norms within the factor ``slack``: the result is then
    an upper bound of the 2-norms' sizes."""
    segments = h.size
    n = norms(probe)
    size = np.maximum(np.maximum(n[:-1 - segments], n[1:segments + 1]), n[segments + 1:])
    # the rate at which M varies over a segment, from its second difference: |M''| ~ 4 |M_a - 2 M_mid + M_b| / h^2
    second = norms(probe[:segments] - 2 * probe[segments + 1:] + probe[1:segments + 1])
    denominator = h ** 2 * np.maximum(size / slack, np.finfo(float).tiny)  # 0 on a segment shorter than 1e-146
    with np.errstate(divide="ignore", over="ignore"):  # a rate past a double: inf, and too many steps
        variation = np.divide(4 * second, denominator, out=np.zeros_like(second), where=second > 0)  # none: no rate
    size = np.maximum(size, np.sqrt(variation))
    return np.maximum(size, floor)


def _first_steps(size: np.ndarray, h: np.ndarray, rate: float) -> np.ndarray:
    """The first step counts, powers of two (as floats: no overflow for huge sizes) with ``size h / steps <= rate``."""
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        return 2.0 ** np.ceil(np.log2(np.maximum(1.0, size * h / rate)))


def _frobenius_norms(stack: np.ndarray) -> np.ndarray:
    """The Frobenius norms of a stack of real matrices: at least their 2-norms, at most ``sqrt(d)`` times them (each
    matrix scaled by its largest entry first, so that the squares neither under- nor overflow)."""
    scale = np.max(np.abs(stack), axis=(1, 2))
    with np.errstate(invalid="ignore"):  # an infinite entry: NaN in the scaled matrix, and an infinite norm
        unit = stack / np.where(scale > 0, scale, 1.0)[:, None, None]
        return np.where(np.isfinite(scale), scale * np.sqrt(np.einsum("nij,nij->n", unit, unit)), np.inf)


def _spectral_norms(stack: np.ndarray) -> np.ndarray:
    """The 2-norms of a stack of real matrices as the square roots of their Gram matrices' largest eigenvalues: the
    same values as ``numpy.linalg.norm(stack, 2, axis=(1, 2))`` (to a few rounding units), faster for small matrices
    (measured: 0.3-0.4 of its time at d = 2, 0.6-0.7 at d = 4-8, about equal from d = 64), whose batched SVDs cost
    microseconds each. Each matrix is scaled by its largest entry first, so that the Gram matrix neither under- nor
    overflows; an infinite entry gives an infinite norm."""
    if np.iscomplexobj(stack):
        raise ValueError("_spectral_norms takes real matrices (the Gram matrix of a complex one is A^H A)")
    scale = np.max(np.abs(stack), axis=(1, 2))
    out = scale.astype(float)  # 0 for a zero matrix, inf for an infinite entry
    ok = np.isfinite(scale) & (scale > 0)
    if ok.any():
        unit = stack[ok] / scale[ok, None, None]
        gram = np.swapaxes(unit, 1, 2) @ unit
        if gram.shape[1] == 2:  # the larger root of the 2 x 2 characteristic polynomial (no cancellation)
            p, q, r = gram[:, 0, 0], gram[:, 0, 1], gram[:, 1, 1]
            top = 0.5 * (p + r) + np.hypot(0.5 * (p - r), q)
        else:
            top = np.linalg.eigvalsh(gram)[:, -1]
        out[ok] = scale[ok] * np.sqrt(np.maximum(top, 0.0))
    return out


def _profile_maxima(profile, offsets: np.ndarray) -> np.ndarray:
    """The largest rate of ``profile = (times, rates)`` over each interval ``[offsets_j, offsets_j+1]``: its samples
    inside and the nearest one on either side (zeros for an empty profile)."""
    times, rates = (np.asarray(v, dtype=float) for v in profile)
    if not times.size:
        return np.zeros(offsets.size - 1)
    lo = np.clip(np.searchsorted(times, offsets[:-1], side="right") - 1, 0, times.size - 1)
    hi = np.clip(np.searchsorted(times, offsets[1:], side="left"), 0, times.size - 1)
    # the samples lo_j .. hi_j: reduceat covers lo_j .. lo_{j+1} - 1 (the last one to the end), then the two ends
    out = np.maximum(np.maximum.reduceat(rates[:hi[-1] + 1], lo), rates[hi])
    out[:-1] = np.maximum(out[:-1], rates[lo[1:]])
    return out


def _gauss_by_steps(matrix: ca.Function, nodes: np.ndarray, h: np.ndarray, which: np.ndarray, steps: np.ndarray,
                    d: int) -> np.ndarray:
    """The matrices of the segments ``which``, segment ``which[i]`` by ``steps[i]`` equal steps (a power of two; a
    segment may come twice, with two step counts): all the steps from one evaluation of ``matrix`` and one batched
    solve, in chunks of whole segments whose ``(s d) x (s d)`` step systems take at most ~64 MB."""
    out = np.empty((which.size, d, d))
    limit = max(1, int(64e6 // (8 * (GAUSS_STAGES * d) ** 2)))  # steps per chunk
    ends = np.cumsum(steps)
    a = 0
    while a < which.size:  # at least one segment per chunk: bounded by which.size
        b = max(a + 1, int(np.searchsorted(ends, ends[a] - steps[a] + limit, side="right")))
        out[a:b] = _gauss_segments(matrix, nodes[which[a:b]], h[which[a:b]], steps[a:b], d)
        a = b
    return out


def _gauss_segments(matrix: ca.Function, starts: np.ndarray, h: np.ndarray, m, d: int) -> np.ndarray:
    """The transition matrices over the segments ``[starts_j, starts_j + h_j]``, segment ``j`` by ``m_j`` (a power of
    two; one count for all, or one per segment) equal Gauss-Legendre steps: shape ``(len(starts), d, d)``."""
    c, b, A = _gauss_tableau(GAUSS_STAGES)
    s = GAUSS_STAGES
    m = np.broadcast_to(np.asarray(m, dtype=np.int64), starts.shape)
    hs = np.repeat(h / m, m)  # the steps of these segments, in order
    first = np.cumsum(m) - m  # each segment's first step
    t0 = np.repeat(starts, m) + (np.arange(hs.size) - np.repeat(first, m)) * hs
    Hs = _matrices_at(matrix, (t0[:, None] + c[None, :] * hs[:, None]).ravel()).reshape(-1, s, d, d)
    if Hs.shape[0] > 1 and np.all(Hs == Hs[:1, :1]):
        # a time-invariant matrix (the same at every stage, bit for bit: the satellite's Ham in its frame): a step's
        # matrix depends on its length only, and equal lengths give equal matrices, so one solve per distinct length
        lengths, which = np.unique(hs, return_inverse=True)
        X = _gauss_steps(Hs[:lengths.size], lengths, A, b)[which]
    else:
        X = _gauss_steps(Hs, hs, A, b)
    out = np.empty((starts.size, d, d))
    for count in np.unique(m):  # the segments of each step count: later step times earlier one, pairwise
        sel = np.flatnonzero(m == count)
        Y = X[(first[sel, None] + np.arange(count)[None, :]).ravel()].reshape(sel.size, count, d, d)
        while Y.shape[1] > 1:
            Y = Y[:, 1::2] @ Y[:, 0::2]
        out[sel] = Y[:, 0]
    return out


def _gauss_steps(Hs: np.ndarray, hs: np.ndarray, A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The Gauss-Legendre step matrices ``I + h sum_i b_i K_i`` of ``y' = H(t) y`` for the steps ``hs``, with ``Hs``
    (``(steps, s, d, d)``) the matrix at each step's stages: the stage derivatives ``K_i = H_i (I + h sum_j a_ij K_j)``
    by one ``(s d) x (s d)`` solve per step."""
    s, d = Hs.shape[1], Hs.shape[2]
    L = np.eye(s * d) - (hs[:, None, None, None, None] * A[None, :, None, :, None]
                         * Hs[:, :, :, None, :]).reshape(-1, s * d, s * d)
    try:
        K = np.linalg.solve(L, Hs.reshape(-1, s * d, d)).reshape(-1, s, d, d)
    except np.linalg.LinAlgError as exc:  # a step too long for the coefficients: the caller falls back to CVODES
        raise IntegrationError(f"a Gauss-Legendre step system is singular ({exc})") from exc
    return np.eye(d) + hs[:, None, None] * np.einsum("i,nikl->nkl", b, K)


#: Largest dimension for which :func:`transition_matrices` uses the batched Gauss-Legendre method (measured with
#: step doubling: the periodic Riccati solution 3-4x faster than with CVODES at 2k = 2, the stage 2.2-2.6x at 2k = 126).
GAUSS_MAX_DIM = 128


def transition_matrices(matrix, period: float, segments: int, *, rtol: float = DEFAULT_RTOL, nodes=None,
                        profile=None, max_steps_per_segment: int = 64) -> TransitionMatrices:
    """The segment transition matrices of ``y' = matrix(t) y`` by the faster integrator for their size.

    :func:`gauss_transition_matrices` up to :data:`GAUSS_MAX_DIM`, unless it needs more than
    ``max_steps_per_segment`` steps per segment on average (coefficients that equal steps resolve poorly);
    otherwise :func:`segment_transition_matrices` (CVODES, adaptive).

    Parameters
    ----------
    matrix : casadi.Function
        ``t -> d x d`` coefficient matrix.
    period : float
        Length of the interval ``[0, period]``.
    segments : int
        Number of segments ``N >= 1``.
    rtol : float, optional
        Relative tolerance.
    nodes : array_like or None, optional
        ``segments + 1`` increasing times from 0 to ``period``; None: equally spaced.
    profile : tuple of numpy.ndarray or None, optional
        ``(times, rates)`` of ``matrix`` for the first steps of :func:`gauss_transition_matrices`.
    max_steps_per_segment : int, optional
        Average Gauss-Legendre steps per segment above which CVODES takes over.

    Returns
    -------
    TransitionMatrices
        The nodes and the ``N`` segment matrices.

    Raises
    ------
    ValueError
        ``segments < 1`` or malformed ``nodes``.
    IntegrationError
        The variational equation could not be integrated.
    """
    if matrix.size1_out(0) <= GAUSS_MAX_DIM:
        try:
            return gauss_transition_matrices(matrix, period, segments, rtol=rtol, nodes=nodes, profile=profile,
                                             max_steps=max_steps_per_segment * segments)
        except IntegrationError:
            pass  # too many steps, or not finite: CVODES adapts its steps (and reports what fails)
    return segment_transition_matrices(matrix, period, segments, rtol=rtol, nodes=nodes)


def integrate(rhs, x0, times, *, parameters=None, rtol: float = DEFAULT_RTOL, atol: float | None = None,
              time_dependent: bool = False, max_num_steps: int | None = None) -> np.ndarray:
    """States of ``x' = rhs(x[, p])`` (or ``rhs(t, x[, p])`` if ``time_dependent``) at ``times`` (first = start).

    Parameters
    ----------
    rhs : callable
        Right-hand side, called once on CasADi symbols ``(x)``, ``(x, p)``, ``(t, x)`` or ``(t, x, p)``.
    x0 : array_like
        Initial state, shape ``(dim,)``.
    times : array_like
        Output times, at least two; the first is the initial time.
    parameters : array_like or None, optional
        Parameter vector ``p`` passed to ``rhs``; None for none.
    rtol : float, optional
        Relative tolerance of CVODES (BDF).
    atol : float or None, optional
        Absolute tolerance (None: the default derived from ``rtol``).
    time_dependent : bool, optional
        Whether ``rhs`` takes the time as its first argument.
    max_num_steps : int or None, optional
        CVODES' step budget per output interval (None: :func:`cvodes_options`' default).

    Returns
    -------
    numpy.ndarray
        Shape ``(len(times), dim)``; the first row is ``x0``.

    Raises
    ------
    ValueError
        Fewer than two times.
    IntegrationError
        CVODES failed or the solution blew up (NaN/inf).
    """
    times = np.asarray(times, dtype=float)
    x0 = np.asarray(x0, dtype=float).reshape(-1)
    dim = x0.size
    x = ca.SX.sym("x", dim)
    t = ca.SX.sym("t")
    args = [t, x] if time_dependent else [x]
    dae = {"x": x, "t": t}
    if parameters is not None:
        p = ca.SX.sym("p", np.size(parameters))
        args.append(p)
        dae["p"] = p
    dae["ode"] = rhs(*args)
    if times.size < 2:
        raise ValueError("need at least a start and an end time")
    budget = {} if max_num_steps is None else {"max_num_steps": int(max_num_steps)}
    integ = cvodes_integrator("flow", dae, float(times[0]), times[1:], rtol=rtol, atol=atol, **budget)
    kwargs = {"x0": x0}
    if parameters is not None:
        kwargs["p"] = np.asarray(parameters, dtype=float).reshape(-1)
    try:
        with interruptible():
            out = integ(**kwargs)
    except RuntimeError as exc:
        raise IntegrationError(f"the flow could not be integrated from {np.array2string(x0, precision=4)} over "
                               f"[{times[0]:.4g}, {times[-1]:.4g}]: {failure_reason(exc)}") from exc
    xf = checked(out["xf"], "flow")
    return np.vstack([x0[None, :], xf.T])
