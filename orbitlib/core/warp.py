"""An analytic warp of the period for orbits with fast and slow parts: where the nodes of eq. (11) [p1Riccati] go.

A relaxation oscillation (Van der Pol at ``mu = 10``) crosses its fast part in a few hundredths of its period.
There the Hamiltonian ``Ham(t)`` of eq. (9) is 5-10 times faster than elsewhere and ``P(t)`` turns sharply, so a
Fourier series on equally spaced times converges only algebraically: 8447 nodes leave a Riccati residual of 5e-4.
Sampled instead at equally spaced values of a warped time ``s``, ``P`` is smooth in ``s`` and its series converges
spectrally again (2079 nodes, residual 1.9e-10).

The warp is a sum of periodic Poisson kernels, closed form and analytic (so a series in ``s`` keeps its spectral
accuracy as a function of ``t``)::

    ds/dt = 1 + sum_j a_j (P_{r_j}(theta_j) - 1),   P_r(theta) = (1 - r^2) / (1 - 2 r cos theta + r^2),
    s(t)  = t + W(t) - W(0),   W(t) = sum_j a_j (T / pi) atan2(r_j sin theta_j, 1 - r_j cos theta_j),

with ``theta_j = 2 pi (t - t_j) / T``. Each kernel puts a share ``a_j`` of the nodes within about ``w_j`` of its
centre ``t_j`` (``1 - r_j = 2 pi w_j / T``); ``s(t + T) = s(t) + T``, and ``ds/dt >= 1 - sum_j a_j > 0``. The
centres are the peaks of the spectral radius of ``Ham(t)`` above :data:`RATE_PEAK` times its median, the widths
:data:`WIDTH_RATE` over the peak rate. An orbit without such peaks gets the identity warp, and its computation is the
uniform one, unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..errors import InvalidSystemError
from .fourier import PeriodicInterpolant, uniform_nodes
from .integrate import evaluate_many

__all__ = ["PeriodWarp", "WarpedInterpolant", "rate_profile", "rate_warp", "segments_for_growth", "RATE_PEAK",
           "WIDTH_RATE", "WARP_WEIGHT", "SEGMENT_GROWTH", "MAX_KERNELS"]

#: A peak of the spectral radius of ``Ham(t)`` above this multiple of its median gets nodes of its own.
RATE_PEAK = 5.0
#: The width of a peak's kernel, in units of the inverse peak rate.
WIDTH_RATE = 10.0
#: The share of all nodes given to the peaks together (the rest keeps at least ``1 - WARP_WEIGHT`` of the density).
WARP_WEIGHT = 0.6
#: The growth ``int rho(Ham) dt`` allowed per segment of a variational integration (see :func:`segments_for_growth`).
SEGMENT_GROWTH = 2.5
#: At most this many kernels (the highest peaks; runs closer than a kernel's width are one peak).
MAX_KERNELS = 16
_BISECTIONS = 64  # t(s) by bisection on [s - T, s + T]: 2T / 2^64 is below the rounding of t


def rate_profile(matrix: ca.Function, period: float, samples: int = 4096) -> tuple[np.ndarray, np.ndarray]:
    """The spectral radius of ``M(t)`` at ``samples`` equally spaced times: the local rate of ``y' = M(t) y``.

    Scaling ``Q`` and ``R`` together leaves it unchanged (as
    :meth:`~orbitlib.core.riccati.PeriodicLQ.hamiltonian_rate` does).

    Parameters
    ----------
    matrix : casadi.Function
        ``t -> d x d`` (here ``Ham(t)``, eq. (9)).
    period : float
        The period ``T``.
    samples : int, optional
        Number of equally spaced sample times.

    Returns
    -------
    tuple of numpy.ndarray
        The times and the rates, each of shape ``(samples,)``.

    Raises
    ------
    InvalidSystemError
        ``M(t)`` is not finite at a sample time.
    """
    t = uniform_nodes(period, samples)
    return t, _rates(matrix, t)


def _rates(matrix: ca.Function, t: np.ndarray) -> np.ndarray:
    M = evaluate_many(matrix, t)
    bad = ~np.all(np.isfinite(M), axis=(1, 2))
    if bad.any():
        raise InvalidSystemError(f"the Hamiltonian matrix Ham(t) is not finite at t = {t[np.argmax(bad)]:.6g}: "
                                 "check the model and the weights along the orbit")
    return np.max(np.abs(np.linalg.eigvals(M)), axis=1)


def segments_for_growth(matrix: ca.Function, period: float, segments: int, samples: int = 4096,
                        profile: tuple[np.ndarray, np.ndarray] | None = None) -> int:
    """``segments``, or more so that no segment of equal length grows by more than ``exp(SEGMENT_GROWTH)`` on average.

    CVODES integrates a variational equation segment by segment from the identity; over a segment in which
    ``int rho(M) dt`` is large it needs many more steps than over several short ones (Van der Pol at ``mu = 10``: 32
    segments do not finish in 5 minutes, 128 take 33 s).

    Parameters
    ----------
    matrix : casadi.Function
        ``t -> d x d``.
    period : float
        The period ``T``.
    segments : int
        The requested number of segments.
    samples : int, optional
        Sample times of the rate profile.
    profile : tuple of numpy.ndarray or None, optional
        The :func:`rate_profile` of ``matrix`` when already computed (None: computed here).

    Returns
    -------
    int
        ``max(segments, ceil(int_0^T rho(M(t)) dt / SEGMENT_GROWTH))``, ``rho`` the spectral radius.

    Raises
    ------
    InvalidSystemError
        ``M(t)`` is not finite at a sample time.
    """
    _, rho = profile if profile is not None else rate_profile(matrix, period, samples)
    return max(int(segments), int(np.ceil(float(np.mean(rho)) * period / SEGMENT_GROWTH)))


@dataclass(frozen=True)
class PeriodWarp:
    """The warp ``s(t)`` of the module docstring: Poisson kernels at ``centres`` with radii ``radii``, ``weights``.

    Attributes
    ----------
    period : float
        The period ``T`` (of both ``t`` and ``s``).
    centres, radii, weights : numpy.ndarray
        ``t_j``, ``r_j`` in ``(0, 1)`` and ``a_j > 0`` with ``sum a_j < 1``; empty for the identity.
    """

    period: float
    centres: np.ndarray
    radii: np.ndarray
    weights: np.ndarray

    def __post_init__(self):
        sizes = {np.size(self.centres), np.size(self.radii), np.size(self.weights)}
        if not (np.isfinite(self.period) and self.period > 0 and len(sizes) == 1
                and np.all((self.radii > 0) & (self.radii < 1)) and np.all(self.weights > 0)
                and float(np.sum(self.weights)) < 1 and np.all(np.isfinite(self.centres))):
            raise ValueError("a PeriodWarp needs a positive period, radii in (0, 1), positive weights summing to less "
                             "than 1 and finite centres, one of each per kernel")

    @classmethod
    def identity(cls, period: float) -> "PeriodWarp":
        """``s = t``.

        Parameters
        ----------
        period : float
            The period ``T``.

        Returns
        -------
        PeriodWarp
            The warp without kernels.
        """
        return cls(float(period), np.zeros(0), np.zeros(0), np.zeros(0))

    @property
    def is_identity(self) -> bool:
        """True without kernels."""
        return self.centres.size == 0

    def _theta(self, t) -> np.ndarray:
        return 2.0 * np.pi * (np.asarray(t, dtype=float)[..., None] - self.centres) / self.period

    def _W(self, t) -> np.ndarray:
        th = self._theta(t)
        r = self.radii
        return np.sum(self.weights * (self.period / np.pi) * np.arctan2(r * np.sin(th), 1.0 - r * np.cos(th)), axis=-1)

    def s(self, t) -> np.ndarray:
        """The warped time ``s(t)``, with ``s(0) = 0`` and ``s(t + T) = s(t) + T``.

        Parameters
        ----------
        t : float or array_like
            Time(s).

        Returns
        -------
        numpy.ndarray
            ``s`` of the shape of ``t``.
        """
        t = np.asarray(t, dtype=float)
        return t if self.is_identity else t + self._W(t) - self._W(0.0)

    def ds(self, t) -> np.ndarray:
        """``ds/dt`` (positive, at least ``1 - sum a_j``).

        Parameters
        ----------
        t : float or array_like
            Time(s).

        Returns
        -------
        numpy.ndarray
            ``ds/dt`` of the shape of ``t``.
        """
        t = np.asarray(t, dtype=float)
        if self.is_identity:
            return np.ones_like(t)
        th, r = self._theta(t), self.radii
        return 1.0 + np.sum(self.weights * ((1.0 - r ** 2) / (1.0 - 2.0 * r * np.cos(th) + r ** 2) - 1.0), axis=-1)

    def t_of(self, s) -> np.ndarray:
        """The inverse ``t(s)``, by bisection (``s(t)`` is increasing and ``|s(t) - t| < T``).

        Parameters
        ----------
        s : float or array_like
            Warped time(s).

        Returns
        -------
        numpy.ndarray
            ``t`` of the shape of ``s``.
        """
        s = np.asarray(s, dtype=float)
        if self.is_identity:
            return s
        lo, hi = s - self.period, s + self.period
        for _ in range(_BISECTIONS):
            mid = 0.5 * (lo + hi)
            above = self.s(mid) > s
            lo, hi = np.where(above, lo, mid), np.where(above, mid, hi)
        return 0.5 * (lo + hi)

    def nodes(self, count: int) -> np.ndarray:
        """The ``count + 1`` times ``t_j = t(j T / count)``: ``t_0 = 0``, ``t_count = T`` exactly.

        Parameters
        ----------
        count : int
            Number of segments.

        Returns
        -------
        numpy.ndarray
            Increasing nodes, shape ``(count + 1,)``.
        """
        t = self.t_of(uniform_nodes(self.period, count))
        t[0] = 0.0
        return np.r_[t, self.period]

    def casadi_s(self, t):
        """``s(t)`` as a CasADi expression of the scalar ``t``.

        Parameters
        ----------
        t : casadi.SX or casadi.MX
            The time.

        Returns
        -------
        casadi.SX or casadi.MX
            ``s(t)``.
        """
        if self.is_identity:
            return t
        out = t - float(self._W(0.0))
        for tj, r, a in zip(self.centres, self.radii, self.weights):
            th = 2.0 * np.pi * (t - float(tj)) / self.period
            out = out + float(a * self.period / np.pi) * ca.atan2(float(r) * ca.sin(th), 1.0 - float(r) * ca.cos(th))
        return out

    def casadi_ds(self, t):
        """``ds/dt`` as a CasADi expression of the scalar ``t``.

        Parameters
        ----------
        t : casadi.SX or casadi.MX
            The time.

        Returns
        -------
        casadi.SX or casadi.MX
            ``ds/dt``.
        """
        out = 1.0 + 0.0 * t
        for tj, r, a in zip(self.centres, self.radii, self.weights):
            th = 2.0 * np.pi * (t - float(tj)) / self.period
            out = out + float(a) * ((1.0 - float(r) ** 2) / (1.0 - 2.0 * float(r) * ca.cos(th) + float(r) ** 2) - 1.0)
        return out


def rate_warp(matrix: ca.Function, period: float, samples: int = 4096,
              profile: tuple[np.ndarray, np.ndarray] | None = None) -> PeriodWarp:
    """The warp whose kernels sit on the peaks of the rate of ``M(t)`` above :data:`RATE_PEAK` times its median.

    Each run of samples above that level (runs closer than a kernel's width merged) gives one kernel at its largest
    rate ``rho_j``, located on a finer local grid, of width ``WIDTH_RATE / rho_j``; the :data:`MAX_KERNELS` highest
    take :data:`WARP_WEIGHT` of the nodes together. No peak (or a rate that vanishes on half the period): the identity.

    Parameters
    ----------
    matrix : casadi.Function
        ``t -> d x d`` (``Ham(t)``, eq. (9)).
    period : float
        The period ``T``.
    samples : int, optional
        Sample times of the rate profile.
    profile : tuple of numpy.ndarray or None, optional
        The :func:`rate_profile` of ``matrix`` when already computed (None: computed here).

    Returns
    -------
    PeriodWarp
        The warp (the identity for an orbit without fast parts).

    Raises
    ------
    InvalidSystemError
        ``M(t)`` is not finite at a sample time.
    """
    t, rho = profile if profile is not None else rate_profile(matrix, period, samples)
    samples = t.size
    level = RATE_PEAK * float(np.median(rho))
    above = np.flatnonzero(rho > level)
    if level <= 0 or above.size == 0:
        return PeriodWarp.identity(period)
    h = period / samples
    centres, rates = [], []
    for run in _runs(above, samples, gap=max(1, int(WIDTH_RATE / (rho[above].max() * h)))):
        j = run[np.argmax(rho[run])]
        local = t[j] + np.linspace(-h, h, 65)  # the peak between the samples
        local_rho = _rates(matrix, local)
        centres.append(float(np.mod(local[np.argmax(local_rho)], period)))
        rates.append(float(local_rho.max()))
    keep = np.argsort(rates)[::-1][:MAX_KERNELS]
    centres, rates = np.array(centres)[keep], np.array(rates)[keep]
    radii = np.exp(-2.0 * np.pi * np.minimum(WIDTH_RATE / rates, period) / period)
    return PeriodWarp(float(period), centres, radii, np.full(centres.size, WARP_WEIGHT / centres.size))


def _runs(indices: np.ndarray, count: int, gap: int) -> list[np.ndarray]:
    """Runs of sorted sample ``indices`` of a periodic grid of ``count``: gaps of at most ``gap`` samples joined, a run
    across the end of the period with the one at its start."""
    runs = np.split(indices, np.flatnonzero(np.diff(indices) > gap) + 1)
    if len(runs) > 1 and runs[0][0] + count - runs[-1][-1] <= gap:
        runs = [np.r_[runs[-1], runs[0]]] + runs[1:-1]
    return runs


@dataclass(frozen=True)
class WarpedInterpolant:
    """``F(s(t))``: a trigonometric interpolant in the warped time ``s`` of a :class:`PeriodWarp`, read in ``t``.

    The same interface as :class:`~orbitlib.core.fourier.PeriodicInterpolant` for values and first derivatives.

    Attributes
    ----------
    series : PeriodicInterpolant
        ``F`` through samples at equally spaced ``s``.
    warp : PeriodWarp
        The warp ``s(t)``.
    """

    series: PeriodicInterpolant
    warp: PeriodWarp

    @property
    def period(self) -> float:
        """The period ``T``."""
        return self.series.period

    @property
    def shape(self) -> tuple[int, ...]:
        """Shape of one value."""
        return self.series.shape

    @property
    def modes(self) -> int:
        """Highest harmonic of the series in ``s``."""
        return self.series.modes

    def __call__(self, t, derivative: int = 0) -> np.ndarray:
        """Value (``derivative = 0``) or time derivative (``1``) at ``t``; shape ``(*t.shape, *shape)``."""
        s = self.warp.s(t)
        if derivative == 0:
            return self.series(s)
        if derivative != 1:
            raise ValueError(f"a warped interpolant has values and first derivatives only, not derivative={derivative}")
        ds = self.warp.ds(t).reshape(np.shape(t) + (1,) * len(self.shape))
        return self.series(s, derivative=1) * ds

    def value_and_derivative(self, t) -> tuple[np.ndarray, np.ndarray]:
        """``F(s(t))`` and its time derivative, from one evaluation of the series' harmonics.

        Parameters
        ----------
        t : float or array_like
            The time(s).

        Returns
        -------
        tuple of numpy.ndarray
            The value and the derivative, each of shape ``(*t.shape, *shape)``.
        """
        value, dF = self.series.value_and_derivative(self.warp.s(t))
        return value, dF * np.asarray(self.warp.ds(t), dtype=float).reshape(np.shape(t) + (1,) * len(self.shape))

    def midpoints(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The times ``t_j = t(s_j)`` halfway (in ``s``) between the series' nodes, ``s_j = (j + 1/2) T / N``, and ``F``
        and its time derivative there (:meth:`~orbitlib.core.fourier.PeriodicInterpolant.midpoints`, by one inverse
        FFT).

        Returns
        -------
        tuple of numpy.ndarray
            ``(t_j, F(t_j), dF/dt(t_j))``: shapes ``(N,)``, ``(N, *shape)`` and ``(N, *shape)``.
        """
        s, value, dF = self.series.midpoints()
        t = self.warp.t_of(s)
        return t, value, dF * np.asarray(self.warp.ds(t), dtype=float).reshape((s.size,) + (1,) * len(self.shape))

    def casadi(self, t, derivative: int = 0):
        """The value (or first time derivative) as a CasADi expression of the scalar ``t``.

        Parameters
        ----------
        t : casadi.SX or casadi.MX
            The time.
        derivative : int, optional
            0 or 1.

        Returns
        -------
        casadi.SX or casadi.MX
            ``F(s(t))`` or its time derivative.
        """
        s = self.warp.casadi_s(t)
        if derivative == 0:
            return self.series.casadi(s)
        if derivative != 1:
            raise ValueError(f"a warped interpolant has values and first derivatives only, not derivative={derivative}")
        return self.series.casadi(s, derivative=1) * self.warp.casadi_ds(t)

    def tail_ratio(self) -> float:
        """The resolution check of the series in ``s`` (:meth:`~orbitlib.core.fourier.PeriodicInterpolant.tail_ratio`).

        Returns
        -------
        float
            The ratio.
        """
        return self.series.tail_ratio()

    def mean(self) -> np.ndarray:
        """The time average ``(1/T) int_0^T F(s(t)) dt = (1/T) int_0^T F(s) w(s) ds``, ``w = dt/ds``.

        Exact for the series: the products of its harmonics with those of ``w`` (whose mean is 1), whose series
        (sampled at ``4 K + 1`` points and more, until its top quarter is below 1e-15) converges geometrically.

        Returns
        -------
        numpy.ndarray
            The average, of :attr:`shape`.
        """
        K = self.modes
        count = 4 * K + 1
        for _ in range(8):  # bounded: each doubling resolves kernels twice as narrow
            s = uniform_nodes(self.period, count)
            w = PeriodicInterpolant.from_samples(1.0 / self.warp.ds(self.warp.t_of(s)), self.period)
            if w.tail_ratio() < 1e-15:
                break
            count = 2 * count + 1
        F = self.series
        return (F.cos_coeffs[0]  # times the mean of w: (1/T) int_0^T dt/ds ds = 1 exactly
                + 0.5 * np.tensordot(w.cos_coeffs[1:K + 1], F.cos_coeffs[1:], axes=(0, 0))
                + 0.5 * np.tensordot(w.sin_coeffs[:K], F.sin_coeffs, axes=(0, 0)))
