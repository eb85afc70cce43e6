"""CasADi conversion helpers shared by the core layer: a user's ``f(z)``, ``g(z)``, weights or coordinate change turned
into SX columns and matrices with the shape checked, NaN-everywhere expressions caught, and large expressions with their
common subexpressions shared.

They sit below :mod:`orbitlib.core.system` (eq. (1) [controlSys]) and are used by it, by the cost weights
(:mod:`orbitlib.core.problem`), the Hamiltonian (:mod:`orbitlib.core.hamiltonian`) and the plant
(:mod:`orbitlib.control.plant`).
"""

from __future__ import annotations

import threading

import casadi as ca
import numpy as np

from ..errors import InvalidSystemError

__all__ = ["as_column", "as_matrix", "check_not_nan_everywhere", "shared_subexpressions", "compile_state_functions",
           "numeric_caller", "loop_caller", "EXPAND_LIMIT"]


def as_column(value, rows: int, what: str) -> ca.SX:
    """Turn a list / array / CasADi value into an ``rows x 1`` SX column.

    Parameters
    ----------
    value : array_like or casadi.SX or casadi.MX or casadi.DM
        The ``rows`` entries (a row vector is transposed).
    rows : int
        The expected number of entries.
    what : str
        What the value is (e.g. ``"f(z)"``), for the error message.

    Returns
    -------
    casadi.SX
        The ``rows x 1`` column.

    Raises
    ------
    InvalidSystemError
        The value cannot be turned into a vector, or it does not have ``rows`` entries.
    """
    try:
        if isinstance(value, (ca.SX, ca.MX, ca.DM)):
            expr = ca.SX(value) if isinstance(value, ca.DM) else value
        else:
            seq = list(np.asarray(value, dtype=object).reshape(-1)) if not isinstance(value, (list, tuple)) else list(value)
            expr = ca.vertcat(*[ca.SX(v) if not isinstance(v, ca.SX) else v for v in seq])
    except Exception as exc:  # pragma: no cover - message path
        raise InvalidSystemError(f"{what}: could not turn the returned value into a vector ({exc})") from exc
    if expr.shape == (1, rows) and rows > 1:
        expr = expr.T
    if expr.shape != (rows, 1):
        raise InvalidSystemError(f"{what} must return {rows} entries, got shape {expr.shape}")
    return expr


def as_matrix(value, rows: int, cols: int, what: str) -> ca.SX:
    """Turn a nested list / array / CasADi value into a ``rows x cols`` SX matrix.

    Parameters
    ----------
    value : array_like or casadi.SX or casadi.MX or casadi.DM
        A nested list of ``rows`` rows with ``cols`` entries each, or a CasADi matrix.
    rows, cols : int
        The expected shape.
    what : str
        What the value is (e.g. ``"g(z)"``), for the error message.

    Returns
    -------
    casadi.SX
        The ``rows x cols`` matrix.

    Raises
    ------
    InvalidSystemError
        The value cannot be turned into a matrix, or its shape is not ``rows x cols``.
    """
    if isinstance(value, (ca.SX, ca.MX, ca.DM)):
        expr = ca.SX(value) if isinstance(value, ca.DM) else value
        if expr.shape == (rows * cols, 1) and cols == 1:
            expr = expr
    else:
        try:
            rows_list = list(value)
            mat_rows = []
            for r in rows_list:
                if isinstance(r, (list, tuple, np.ndarray)):
                    mat_rows.append(ca.horzcat(*[ca.SX(v) if not isinstance(v, ca.SX) else v for v in list(r)]))
                else:
                    mat_rows.append(ca.SX(r) if not isinstance(r, ca.SX) else r)
            expr = ca.vertcat(*mat_rows)
        except Exception as exc:  # pragma: no cover - message path
            raise InvalidSystemError(f"{what}: could not turn the returned value into a matrix ({exc})") from exc
    if expr.shape != (rows, cols):
        raise InvalidSystemError(f"{what} must return a {rows}x{cols} matrix (nested list of {rows} rows "
                                 f"with {cols} entries each), got shape {expr.shape}")
    return expr


def check_not_nan_everywhere(fn: ca.Function, what: str, seed: int = 0) -> None:
    """Raise InvalidSystemError if an output entry of ``fn`` is NaN at every one of several random states.

    ``math.sin(z)`` of a CasADi symbol silently returns ``nan`` (the symbol is converted to a float);
    this catches such expressions, which are NaN everywhere, without rejecting ones with a restricted domain.

    Parameters
    ----------
    fn : casadi.Function
        A function of one vector argument (the state).
    what : str
        What ``fn`` is (e.g. ``"f(z)"``), for the error message.
    seed : int, optional
        Seed of the random states (six normal samples shifted by 0.5).

    Raises
    ------
    InvalidSystemError
        Some output entry is NaN at all sampled states.
    """
    rng = np.random.default_rng(seed)
    n = fn.size1_in(0)
    vals = np.stack([np.array(fn(rng.normal(size=n) + 0.5), dtype=float).reshape(-1) for _ in range(6)])
    bad = np.all(np.isnan(vals), axis=0)
    if np.any(bad):
        raise InvalidSystemError(
            f"{what} is NaN for every state (entries {np.flatnonzero(bad).tolist()}): a math or numpy function "
            "probably turned a CasADi symbol into a number; write the model with casadi functions "
            "(casadi.sin, casadi.sqrt, ...)")


def shared_subexpressions(expr, threshold: int = 2000, limit: int = 100000):
    """``expr`` with its common subexpressions evaluated once (``casadi.cse``) when it is large, but not huge.

    Expressions through a numerically computed frame, whose Fourier series appear many times, are large; small
    (closed-form) expressions are left as they are. So are huge ones: the Stuart-Landau ring's transverse model at
    ``n = 64`` (1.1e5 and 3.3e5 instructions) took 4.4 s to simplify, for 1 % fewer instructions.

    Parameters
    ----------
    expr : casadi.SX
        The expression.
    threshold : int, optional
        The number of instructions above which ``casadi.cse`` is applied.
    limit : int, optional
        The number of instructions above which it is not.

    Returns
    -------
    casadi.SX
        ``expr`` itself, or the same expression with shared subexpressions.
    """
    size = ca.Function("e", ca.symvar(expr), [expr]).n_instructions()
    return ca.cse(expr) if threshold < size <= limit else expr


def compile_state_functions(n: int, builders: dict, advice: str) -> tuple:
    """A user's model functions of the state, evaluated once on CasADi symbols and compiled, with their typed errors.

    Parameters
    ----------
    n : int
        The state dimension.
    builders : dict
        ``{"f(z)": z -> SX, ...}``: each label (the function's name before ``(``) and how to build its expression
        (e.g. ``as_column(user_f(z), n, "f(z)")``).
    advice : str
        The casadi functions to suggest in the error message (``"casadi.sin, casadi.sqrt, ..."``).

    Returns
    -------
    tuple of casadi.Function
        One function ``z -> expression`` per builder, in order, named by its label.

    Raises
    ------
    InvalidSystemError
        A builder raised (the model is not evaluable on symbols, or of the wrong shape), or an output is NaN
        everywhere (:func:`check_not_nan_everywhere`).
    """
    z = ca.SX.sym("z", n)
    names = [label.split("(")[0] for label in builders]
    try:
        exprs = [build(z) for build in builders.values()]
    except InvalidSystemError:
        raise
    except Exception as exc:
        raise InvalidSystemError(
            f"evaluating {' or '.join(names)} on CasADi symbols failed ({type(exc).__name__}: {exc}); write them with "
            f"arithmetic and casadi functions ({advice}), not numpy/math functions") from exc
    fns = tuple(ca.Function(name, [z], [expr]) for name, expr in zip(names, exprs))
    for fn, label in zip(fns, builders):
        check_not_nan_everywhere(fn, label)
    return fns


#: The longest compiled loop (a CasADi ``mapaccum`` of that many steps) that :func:`loop_caller` expands to one SX
#: function: 2-3x faster per call (a 2 x 2 QR sweep over 65 factors in 6.5 us against 16 us), the same values bit for
#: bit, but its build grows with the steps (the 2 x 2 Riccati sweep: 5 ms at 65 steps, 13 ms at 263, 216 ms at 4207)
#: where the loop's own build takes a millisecond or two at any length.
EXPAND_LIMIT = 300


def loop_caller(fn: ca.Function, steps: int):
    """:func:`numeric_caller` of a compiled loop of ``steps`` steps, expanded to SX up to :data:`EXPAND_LIMIT`.

    Parameters
    ----------
    fn : casadi.Function
        One dense input and one dense output (an MX function around a ``mapaccum``).
    steps : int
        The loop's length.

    Returns
    -------
    callable
        As :func:`numeric_caller`.
    """
    return numeric_caller(fn.expand() if steps <= EXPAND_LIMIT else fn)


def numeric_caller(fn: ca.Function):
    """``v -> fn(v)`` on numpy vectors through a preallocated CasADi buffer: for many calls of a small function.

    A plain call converts its argument to a ``DM`` and its result back (about 25 us); the buffer avoids both (about
    2 us), which matters in the Python loops of an explicit integrator such as :func:`orbitlib.paper.ode45.ode45`.

    Parameters
    ----------
    fn : casadi.Function
        One dense input and one dense output.

    Returns
    -------
    callable
        ``v -> numpy.ndarray``: ``fn`` at the vector ``v`` (``fn.nnz_in(0)`` entries), as a new flat array.

    Raises
    ------
    ValueError
        ``fn`` does not have exactly one dense input and one dense output.

    Notes
    -----
    The caller raises ``RuntimeError`` where the evaluation fails (CasADi's return flag; the buffer would otherwise
    keep the previous values) and ``ValueError`` for an input of another length. While its buffer is in use (another
    thread, or a callback inside ``fn`` calling it again) it falls back to a plain call.
    """
    if fn.n_in() != 1 or fn.n_out() != 1:
        raise ValueError(f"numeric_caller needs one dense input and one dense output, {fn.name()} has "
                         f"{fn.n_in()} inputs and {fn.n_out()} outputs")
    if not (fn.sparsity_in(0).is_dense() and fn.sparsity_out(0).is_dense()):
        raise ValueError(f"numeric_caller needs one dense input and one dense output, {fn.name()}'s are sparse; "
                         "wrap it with casadi.densify")
    arg, res = np.zeros(fn.nnz_in(0)), np.zeros(fn.nnz_out(0))
    buffer, trigger = fn.buffer()
    buffer.set_arg(0, memoryview(arg))
    buffer.set_res(0, memoryview(res))

    lock = threading.Lock()  # one buffer: a call that finds it in use evaluates plainly

    def call(v):
        v = np.asarray(v, dtype=float).reshape(arg.shape)  # a wrong length is an error, not a broadcast
        if not lock.acquire(blocking=False):  # busy (another thread, or a callback inside fn): a plain call
            return np.array(fn(v), dtype=float).reshape(-1, order="F")  # column by column, as the buffer
        try:
            arg[:] = v
            trigger()
            if buffer.ret():  # a failed evaluation leaves the previous call's values in res
                raise RuntimeError(f"{fn.name()}: the evaluation failed")
            return res.copy()
        finally:
            lock.release()

    call.buffer, call.function = buffer, fn  # both must live as long as the caller
    call.lock = lock  # held while the buffer is in use
    return call
