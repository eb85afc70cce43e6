"""MATLAB's ``ode45`` with its default options, and ``trapz`` over its output: how the paper integrated Table 2's J_lin.

The printed ``J_linear`` of Table 2 (Section 6.2) and the linear curve of Fig. 5 are reproduced by integrating the
linear closed loop of the two-state model ``(x1, x2)`` with MATLAB's ``ode45`` at its default tolerances
(``RelTol = 1e-3``, ``AbsTol = 1e-6``, ``Refine = 4``, ``MaxStep = 0.1 |tspan|``) and summing the cost by the
trapezoidal rule over the returned points (errata entry E7). :func:`ode45` is a line-by-line port of ``ode45.m``
and ``ntrp45.m`` (Dormand-Prince 5(4), MATLAB's initial step, error norm and step-size rules; no events, no
``NormControl``, no ``NonNegative``) so that the same inaccurate integral can be computed here.

Nothing in this module reads a printed value.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import IntegrationError, InvalidSettingsError

__all__ = ["Ode45Options", "Ode45Result", "ode45", "trapz_cost"]

_C = np.array([1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0, 1.0])
_B = np.array([
    [1 / 5, 3 / 40, 44 / 45, 19372 / 6561, 9017 / 3168, 35 / 384],
    [0, 9 / 40, -56 / 15, -25360 / 2187, -355 / 33, 0],
    [0, 0, 32 / 9, 64448 / 6561, 46732 / 5247, 500 / 1113],
    [0, 0, 0, -212 / 729, 49 / 176, 125 / 192],
    [0, 0, 0, 0, -5103 / 18656, -2187 / 6784],
    [0, 0, 0, 0, 0, 11 / 84],
    [0, 0, 0, 0, 0, 0]])
_E = np.array([71 / 57600, 0, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40])
_BI = np.array([
    [1, -183 / 64, 37 / 12, -145 / 128], [0, 0, 0, 0], [0, 1500 / 371, -1000 / 159, 1000 / 371],
    [0, -125 / 32, 125 / 12, -375 / 64], [0, 9477 / 3392, -729 / 106, 25515 / 6784], [0, -11 / 7, 11 / 3, -55 / 28],
    [0, 3 / 2, -4, 5 / 2]])


@dataclass(frozen=True)
class Ode45Options:
    """``odeset('RelTol', rtol, 'AbsTol', atol, 'Refine', refine)``; the defaults are MATLAB's."""

    rtol: float = 1e-3
    atol: float = 1e-6
    refine: int = 4

    def __post_init__(self):
        if not (self.rtol > 0 and self.atol > 0 and self.refine >= 1):
            raise InvalidSettingsError(f"ode45 options need rtol > 0, atol > 0, refine >= 1, got {self}")


@dataclass(frozen=True)
class Ode45Result:
    """``[t, y] = ode45(...)``: the output times (steps and refined points) and states, and the number of steps."""

    t: np.ndarray
    y: np.ndarray
    steps: int
    failed_steps: int


def _ntrp45(tinterp, t, y, h, f):
    s = (np.atleast_1d(tinterp) - t) / h
    return y[:, None] + f @ (h * _BI) @ np.cumprod(np.vstack([s, s, s, s]), axis=0)


def _initial_step(f0, y, t0, hmax, htspan, opts: Ode45Options) -> float:
    threshold = opts.atol / opts.rtol
    absh = min(hmax, htspan)
    rh = np.max(np.abs(f0 / np.maximum(np.abs(y), threshold))) / (0.8 * opts.rtol ** 0.2)
    if absh * rh > 1:
        absh = 1 / rh
    return max(absh, 16 * np.spacing(t0))


def ode45(fun: Callable, tspan, y0, options: Ode45Options = Ode45Options()) -> Ode45Result:
    """``[t, y] = ode45(fun, [t0, tfinal], y0, options)`` with ``fun(t, y)`` returning ``y'`` (output: refined steps).

    Parameters
    ----------
    fun : callable
        ``fun(t, y)``: the right-hand side, returning ``y'`` as an array of the shape of ``y``.
    tspan : sequence of float
        ``[t0, tfinal]`` (only the first and last entries are used; ``tfinal > t0``).
    y0 : array_like
        The initial state.
    options : Ode45Options, optional
        ``RelTol``, ``AbsTol`` and ``Refine`` (default MATLAB's; ``rtol`` is raised to at least ``100 eps``).

    Returns
    -------
    Ode45Result
        The output times (every step's end and ``refine - 1`` interpolated points inside it), the states, and the
        numbers of successful and failed steps.

    Raises
    ------
    InvalidSettingsError
        If ``tspan[-1] <= tspan[0]``.
    IntegrationError
        When the step size falls below MATLAB's ``hmin``.
    """
    t0, tfinal = float(tspan[0]), float(tspan[-1])
    if not tfinal > t0:
        raise InvalidSettingsError("ode45 here integrates forward: need tspan[-1] > tspan[0]")
    rtol = max(options.rtol, 100 * np.finfo(float).eps)
    opts = Ode45Options(rtol, options.atol, options.refine)
    threshold = opts.atol / rtol
    y = np.asarray(y0, dtype=float).copy()
    htspan = tfinal - t0
    hmax = 0.1 * htspan
    f = np.zeros((y.size, 7))
    f[:, 0] = fun(t0, y)
    t = t0
    absh = _initial_step(f[:, 0], y, t0, hmax, htspan, opts)
    S = np.arange(1, opts.refine) / opts.refine
    tout, yout = [t0], [y.copy()]
    steps = failed = 0
    done = False
    while not done:
        hmin = 16 * np.spacing(t)
        absh = min(hmax, max(hmin, absh))
        h = absh
        if 1.1 * absh >= tfinal - t:
            h = absh = tfinal - t
            done = True
        nofailed = True
        while True:
            hC, hB = h * _C, h * _B
            for j in range(5):
                f[:, j + 1] = fun(t + hC[j], y + f @ hB[:, j])
            tnew = tfinal if done else t + hC[5]
            h = tnew - t
            ynew = y + f @ hB[:, 5]
            f[:, 6] = fun(tnew, ynew)
            err = absh * np.max(np.abs((f @ _E) / np.maximum(np.maximum(np.abs(y), np.abs(ynew)), threshold)))
            if err <= rtol:
                break
            failed += 1
            if absh <= hmin:
                raise IntegrationError(f"ode45: step size {absh:.3g} below hmin at t = {t:.6g}")
            if nofailed:
                nofailed = False
                absh = max(hmin, absh * max(0.1, 0.8 * (rtol / err) ** 0.2))
            else:
                absh = max(hmin, 0.5 * absh)
            h = absh
            done = False
        steps += 1
        if opts.refine > 1:
            yi = _ntrp45(t + (tnew - t) * S, t, y, h, f)
            tout += list(t + (tnew - t) * S)
            yout += [yi[:, i] for i in range(yi.shape[1])]
        tout.append(tnew)
        yout.append(ynew.copy())
        if done:
            break
        if nofailed:
            temp = 1.25 * (err / rtol) ** 0.2
            absh = absh / temp if temp > 0.2 else 5.0 * absh
        t, y = tnew, ynew
        f[:, 0] = f[:, 6]
    return Ode45Result(np.array(tout), np.array(yout), steps, failed)


def trapz_cost(t: np.ndarray, running_cost: np.ndarray) -> float:
    """MATLAB's ``trapz(t, L)``: the trapezoidal sum of the running cost over the output points.

    Parameters
    ----------
    t : numpy.ndarray
        The output times (``Ode45Result.t``).
    running_cost : numpy.ndarray
        The running cost ``L`` at those times.

    Returns
    -------
    float
        ``sum(diff(t) * (L[1:] + L[:-1]) / 2)``.
    """
    t, L = np.asarray(t, dtype=float), np.asarray(running_cost, dtype=float)
    return float(np.sum(0.5 * np.diff(t) * (L[1:] + L[:-1])))
