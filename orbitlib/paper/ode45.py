"""MATLAB's ``ode45`` with its default options, and ``trapz`` over its output: how the paper integrated Table 2's J_lin.

The printed ``J_linear`` of Table 2 (Section 6.2) and the linear curve of Fig. 5 are reproduced by integrating the
linear closed loop of the two-state model ``(x1, x2)`` with MATLAB's ``ode45`` at its default tolerances
(``RelTol = 1e-3``, ``AbsTol = 1e-6``, ``Refine = 4``, ``MaxStep = 0.1 |tspan|``) and summing the cost by the
trapezoidal rule over the returned points (errata entry E7). :func:`ode45` is a line-by-line port of ``ode45.m``
and ``ntrp45.m`` (Dormand-Prince 5(4), MATLAB's initial step, error norm and step-size rules; no events, no
``NormControl``, no ``NonNegative``) so that the same inaccurate integral can be computed here. :func:`ode45_many`
runs it from several initial states at once, each run with its own steps and the same arithmetic as alone (the
rounding box of a printed state in :func:`orbitlib.paper.tables.ode45_rounding_range`: one mapped evaluation per
stage instead of one per run); :func:`ode45` is its batch of one.

Nothing in this module reads a printed value.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import IntegrationError, InvalidSettingsError

__all__ = ["Ode45Options", "Ode45Result", "ode45", "ode45_many", "trapz_cost"]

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


def _ntrp45(S, t, tnew, h, Y, f):
    """``ntrp45.m`` for a batch of steps: the times ``t + (tnew - t) S`` inside each step, ``(K, len(S))``, and the
    states there, ``(K, n, len(S))``."""
    tinterp = t[:, None] + (tnew - t)[:, None] * S[None, :]
    s = (tinterp - t[:, None]) / h[:, None]
    powers = np.cumprod(np.stack([s, s, s, s], axis=1), axis=1)  # (K, 4, len(S))
    return tinterp, Y[:, :, None] + (f @ (h[:, None, None] * _BI)) @ powers


def _combine(f: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """``sum_i f[:, :, i] weights[:, i]`` in the order ``i = 0..6`` for every run (elementwise, so each run's sum is
    the same whatever the other runs: a batch of one gives what a batch of many gives for that run)."""
    out = f[:, :, 0] * weights[:, 0, None]
    for i in range(1, f.shape[2]):
        out = out + f[:, :, i] * weights[:, i, None]
    return out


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
        When the step size falls below MATLAB's ``hmin`` (a NaN or overflowing derivative ends so too), or after
        :func:`ode45_many`'s bound on the attempted steps.
    """
    y0 = np.asarray(y0, dtype=float).reshape(-1)
    return ode45_many(lambda t, Y: np.asarray(fun(t[0], Y[0]), dtype=float).reshape(1, -1), tspan, y0[None],
                      options)[0]


def ode45_many(fun: Callable, tspan, Y0, options: Ode45Options = Ode45Options(), *,
               max_attempts: int = 1_000_000) -> list[Ode45Result]:
    """:func:`ode45` from every row of ``Y0`` at once, each run with its own steps: one call of ``fun`` per stage for
    all runs (a mapped function evaluates them together), the runs' arithmetic the same as one run's alone. Used for
    Table 2's J_linear over the rounding box of a printed state (errata E7).

    Parameters
    ----------
    fun : callable
        ``fun(t, Y)`` with ``t`` of shape ``(K,)`` and ``Y`` of shape ``(K, n)``, returning the ``K`` derivatives
        ``(K, n)``; runs that have finished are evaluated too (at the stages of their last step) and ignored.
    tspan : sequence of float
        ``[t0, tfinal]`` for all runs (``tfinal > t0``).
    Y0 : array_like
        The initial states, shape ``(K, n)``.
    options : Ode45Options, optional
        As for :func:`ode45`.
    max_attempts : int, optional
        Bound on the attempted steps of the longest run.

    Returns
    -------
    list of Ode45Result
        One per row of ``Y0``, as :func:`ode45` returns it.

    Raises
    ------
    InvalidSettingsError
        If ``tspan[-1] <= tspan[0]`` or ``Y0`` is not a nonempty ``(K, n)`` array.
    IntegrationError
        When a run's step size falls below MATLAB's ``hmin`` (a NaN or overflowing derivative ends so too), or the
        runs need more than ``max_attempts`` steps.
    """
    t0, tfinal = float(tspan[0]), float(tspan[-1])
    if not tfinal > t0:
        raise InvalidSettingsError("ode45 here integrates forward: need tspan[-1] > tspan[0]")
    Y = np.array(Y0, dtype=float)
    if Y.ndim != 2 or Y.shape[0] == 0:
        raise InvalidSettingsError(f"ode45_many needs initial states of shape (K, n), got {Y.shape}")
    K, n = Y.shape
    rtol = max(options.rtol, 100 * np.finfo(float).eps)
    threshold = options.atol / rtol
    htspan = tfinal - t0
    hmax = 0.1 * htspan
    f = np.zeros((K, n, 7))
    t = np.full(K, t0)
    f[:, :, 0] = fun(t, Y)
    # MATLAB's initial step, run by run
    rh = np.max(np.abs(f[:, :, 0] / np.maximum(np.abs(Y), threshold)), axis=1) / (0.8 * rtol ** 0.2)
    absh = np.full(K, min(hmax, htspan))
    absh = np.where(absh * rh > 1, 1 / np.where(rh > 0, rh, 1.0), absh)
    absh = np.maximum(absh, 16 * np.spacing(t0))
    S = np.arange(1, options.refine) / options.refine
    tout = [[t0] for _ in range(K)]
    yout = [[Y[k].copy()] for k in range(K)]
    steps, failed = np.zeros(K, dtype=int), np.zeros(K, dtype=int)
    finished, fresh = np.zeros(K, dtype=bool), np.ones(K, dtype=bool)
    done, nofailed = np.zeros(K, dtype=bool), np.ones(K, dtype=bool)
    h, hmin = np.zeros(K), np.zeros(K)
    for _ in range(max_attempts):
        active = ~finished
        new = active & fresh  # a new step (else a retry with the h its failure set)
        hmin[new] = 16 * np.spacing(t[new])
        absh[new] = np.fmin(hmax, np.fmax(hmin[new], absh[new]))  # fmin/fmax skip a NaN, as MATLAB's min/max do
        h[new] = absh[new]
        last = new & (1.1 * absh >= tfinal - t)
        h[last] = absh[last] = tfinal - t[last]
        done[new] = last[new]
        nofailed[new] = True
        hC, hB = h[:, None] * _C, h[:, None, None] * _B
        for j in range(5):
            f[:, :, j + 1] = fun(t + hC[:, j], Y + _combine(f, hB[:, :, j]))
        tnew = np.where(done, tfinal, t + hC[:, 5])
        h = tnew - t
        Ynew = Y + _combine(f, hB[:, :, 5])
        f[:, :, 6] = fun(tnew, Ynew)
        scale = np.maximum(np.maximum(np.abs(Y), np.abs(Ynew)), threshold)
        err = absh * np.max(np.abs(_combine(f, np.broadcast_to(_E, (K, 7))) / scale), axis=1)
        ok = active & (err <= rtol)
        bad = active & ~ok
        if bad.any():
            failed[bad] += 1
            if np.any(absh[bad] <= hmin[bad]):
                k = int(np.flatnonzero(bad & (absh <= hmin))[0])
                raise IntegrationError(f"ode45: step size {absh[k]:.3g} below hmin at t = {t[k]:.6g}")
            first = bad & nofailed
            with np.errstate(divide="ignore", invalid="ignore"):  # a NaN error (a NaN derivative) shrinks by 10
                absh[first] = np.fmax(hmin[first], absh[first] * np.fmax(0.1, 0.8 * (rtol / err[first]) ** 0.2))
            again = bad & ~first
            absh[again] = np.fmax(hmin[again], 0.5 * absh[again])
            nofailed[bad] = False
            h[bad] = absh[bad]
            done[bad] = False
            fresh[bad] = False
        accepted = np.flatnonzero(ok)
        steps[accepted] += 1
        if options.refine > 1 and accepted.size:
            ti, Yi = _ntrp45(S, t[accepted], tnew[accepted], h[accepted], Y[accepted], f[accepted])
        for j, k in enumerate(accepted):
            if options.refine > 1:
                tout[k] += ti[j].tolist()
                yout[k] += list(Yi[j].T)
            tout[k].append(tnew[k])
            yout[k].append(Ynew[k].copy())
        finished |= ok & done
        grow = ok & ~done
        ok_nf = grow & nofailed
        temp = 1.25 * (err[ok_nf] / rtol) ** 0.2
        absh[ok_nf] = np.where(temp > 0.2, absh[ok_nf] / np.where(temp > 0.2, temp, 1.0), 5.0 * absh[ok_nf])
        t[grow], Y[grow] = tnew[grow], Ynew[grow]
        f[grow, :, 0] = f[grow, :, 6]
        fresh[ok] = True
        if finished.all():
            break
    else:
        raise IntegrationError(f"ode45: the runs took more than max_attempts = {max_attempts} steps")
    return [Ode45Result(np.array(tout[k]), np.array(yout[k]), int(steps[k]), int(failed[k])) for k in range(K)]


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
