"""Argument checks shared by the public functions: a typed error that names the argument, never a builtin one.

Each check returns the value in the form the caller uses (an ``int``, a ``float``, a float array) or raises
:class:`~orbitlib.errors.InvalidSettingsError` (or the error class the caller passes), with the function's name,
what was given and what is needed. ``bool`` is never taken for a number (``True`` is not a period).
"""

from __future__ import annotations

import numbers

import numpy as np

from ..errors import InvalidSettingsError

__all__ = ["require_instance", "positive_int", "positive_float", "nonnegative_float", "finite_vector"]


def require_instance(value, cls, name: str, where: str, error=InvalidSettingsError):
    """``value`` if it is an instance of ``cls``, else a typed error naming what was given.

    Parameters
    ----------
    value : object
        The argument.
    cls : type or tuple of type
        What it must be.
    name, where : str
        The argument's and the function's names, for the message.
    error : type, optional
        The error class raised.

    Returns
    -------
    object
        ``value``.
    """
    if not isinstance(value, cls):
        want = " or ".join(c.__name__ for c in (cls if isinstance(cls, tuple) else (cls,)))
        raise error(f"{where}: {name} must be a {want}, got {type(value).__name__} {value!r:.80}")
    return value


def _is_real(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def positive_int(value, name: str, where: str, minimum: int = 1) -> int:
    """``value`` as an ``int >= minimum`` (integral floats such as ``8.0`` are accepted).

    Parameters
    ----------
    value : object
        The argument.
    name, where : str
        The argument's and the function's names.
    minimum : int, optional
        The smallest accepted value.

    Returns
    -------
    int
        The value.
    """
    ok = _is_real(value) and np.isfinite(value) and float(value) == int(value) and int(value) >= minimum
    if not ok:
        raise InvalidSettingsError(f"{where}: {name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _real_at_least(value, name: str, where: str, strict: bool) -> float:
    ok = _is_real(value) and np.isfinite(value) and (value > 0 if strict else value >= 0)
    if not ok:
        want = "a positive finite number" if strict else "a finite number >= 0"
        raise InvalidSettingsError(f"{where}: {name} must be {want}, got {value!r}")
    return float(value)


def positive_float(value, name: str, where: str) -> float:
    """``value`` as a finite ``float > 0``.

    Parameters
    ----------
    value : object
        The argument.
    name, where : str
        The argument's and the function's names.

    Returns
    -------
    float
        The value.
    """
    return _real_at_least(value, name, where, strict=True)


def nonnegative_float(value, name: str, where: str) -> float:
    """``value`` as a finite ``float >= 0``.

    Parameters
    ----------
    value : object
        The argument.
    name, where : str
        The argument's and the function's names.

    Returns
    -------
    float
        The value.
    """
    return _real_at_least(value, name, where, strict=False)


def finite_vector(value, size: int, name: str, where: str, error=InvalidSettingsError) -> np.ndarray:
    """``value`` as a finite float vector of ``size`` entries.

    Parameters
    ----------
    value : array_like
        The argument.
    size : int
        The number of entries needed.
    name, where : str
        The argument's and the function's names.
    error : type, optional
        The error class raised.

    Returns
    -------
    numpy.ndarray
        Shape ``(size,)``.
    """
    try:
        v = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise error(f"{where}: {name} must be {size} numbers, got {value!r:.80}") from None
    if v.size != size:
        raise error(f"{where}: {name} must have {size} entries, got {v.size}")
    if not np.all(np.isfinite(v)):
        raise error(f"{where}: {name} must be finite, got {np.array2string(v, precision=4)}")
    return v
