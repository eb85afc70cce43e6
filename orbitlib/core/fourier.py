"""Trigonometric interpolation of smooth periodic functions.

The orbit ``gamma(x0)``, the moving frame ``Z(x0)`` (eq. (3) [def_trafo_Hale]) and the periodic Riccati
solution ``P(t)`` (eq. (11) [p1Riccati]) are smooth and periodic, so a truncated Fourier series through equally
spaced samples converges spectrally and has exact, periodic derivatives. The same series is available
as a CasADi expression, so that automatic differentiation can go through ``gamma`` and ``Z``.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

__all__ = ["PeriodicInterpolant", "uniform_nodes"]


def uniform_nodes(period: float, count: int) -> np.ndarray:
    """The ``count`` equally spaced nodes ``t_j = j * period / count``, ``j = 0..count-1``.

    Parameters
    ----------
    period : float
        The period ``T``.
    count : int
        Number of nodes (odd for :meth:`PeriodicInterpolant.from_samples`).

    Returns
    -------
    numpy.ndarray
        The nodes, shape ``(count,)``.
    """
    return np.arange(count) * (period / count)


@dataclass(frozen=True)
class PeriodicInterpolant:
    """Real trigonometric interpolant ``F(t) = a0 + sum_k a_k cos(k w t) + b_k sin(k w t)``, ``w = 2 pi / T``.

    Attributes
    ----------
    period : float
        The period ``T``.
    cos_coeffs : numpy.ndarray
        ``a_0..a_K``, shape ``(K + 1, *shape)``.
    sin_coeffs : numpy.ndarray
        ``b_1..b_K``, shape ``(K, *shape)``.
    """

    period: float
    cos_coeffs: np.ndarray
    sin_coeffs: np.ndarray

    @classmethod
    def from_samples(cls, samples, period: float) -> "PeriodicInterpolant":
        """Interpolate samples taken at :func:`uniform_nodes` (an odd number of them, so no Nyquist term).

        Parameters
        ----------
        samples : array_like
            Values at the nodes ``t_j = j T / N``, shape ``(N, *shape)`` with ``N`` odd.
        period : float
            The period ``T``.

        Returns
        -------
        PeriodicInterpolant
            The interpolant with ``K = (N - 1) / 2`` harmonics.

        Raises
        ------
        ValueError
            An even number (or fewer than 3) of samples, or samples that are not finite.
        """
        samples = np.asarray(samples, dtype=float)
        count = samples.shape[0]
        if count % 2 == 0 or count < 3:
            raise ValueError(f"need an odd number (>= 3) of equally spaced samples, got {count}")
        if not np.all(np.isfinite(samples)):
            raise ValueError("samples contain NaN or inf")
        c = np.fft.rfft(samples, axis=0) / count
        cos_coeffs = np.concatenate([c[:1].real, 2.0 * c[1:].real], axis=0)
        sin_coeffs = -2.0 * c[1:].imag
        return cls(float(period), cos_coeffs, sin_coeffs)

    @property
    def shape(self) -> tuple[int, ...]:
        """Shape of one value ``F(t)``."""
        return tuple(self.cos_coeffs.shape[1:])

    @property
    def modes(self) -> int:
        """Highest harmonic ``K``."""
        return self.sin_coeffs.shape[0]

    def _omega(self) -> float:
        return 2.0 * np.pi / self.period

    def __call__(self, t, derivative: int = 0) -> np.ndarray:
        """Value (or ``derivative``-th time derivative) at ``t`` (scalar or array); shape ``(*t.shape, *shape)``."""
        t = np.asarray(t, dtype=float)
        k = np.arange(1, self.modes + 1)
        w = self._omega()
        phase = np.multiply.outer(t, k * w)  # (*t.shape, K)
        c, s = np.cos(phase), np.sin(phase)
        # d^j/dt^j [a cos + b sin] = (k w)^j [a cos(. + j pi/2) + b sin(. + j pi/2)]
        scale = (k * w) ** derivative
        j = derivative % 4
        cj, sj = [(c, s), (-s, c), (-c, -s), (s, -c)][j]
        a = self.cos_coeffs[1:]
        b = self.sin_coeffs
        out = np.tensordot(cj * scale, a, axes=(-1, 0)) + np.tensordot(sj * scale, b, axes=(-1, 0))
        if derivative == 0:
            out = out + self.cos_coeffs[0]
        return out

    def value_and_derivative(self, t) -> tuple[np.ndarray, np.ndarray]:
        """``F(t)`` and ``F'(t)`` from one evaluation of the harmonics (a fast path for feedbacks and residuals).

        Parameters
        ----------
        t : float or array_like
            The time(s).

        Returns
        -------
        tuple of numpy.ndarray
            ``(F(t), F'(t))``, each of shape ``(*t.shape, *shape)``; the same values as ``self(t)`` and
            ``self(t, 1)`` to rounding.
        """
        t = np.asarray(t, dtype=float)
        kw = np.arange(1, self.modes + 1) * self._omega()
        phase = np.multiply.outer(t, kw)
        c, s = np.cos(phase), np.sin(phase)
        a, b = self.cos_coeffs[1:].reshape(self.modes, -1), self.sin_coeffs.reshape(self.modes, -1)
        value = self.cos_coeffs[0].reshape(-1) + c @ a + s @ b
        slope = (c * kw) @ b - (s * kw) @ a
        return value.reshape(t.shape + self.shape), slope.reshape(t.shape + self.shape)

    def midpoints(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The times ``t_j = (j + 1/2) T / N`` halfway between the ``N = 2K + 1`` nodes of :meth:`from_samples`, and
        ``F`` and ``F'`` there, by one inverse FFT of the coefficients shifted by half a node: ``F(t_j) = Re sum_k C_k
        e^{i k w T / 2N} e^{2 pi i k j / N}`` with ``C_0 = a_0``, ``C_k = a_k - i b_k`` (``N log N`` operations instead
        of the ``N K`` cosines and sines of :meth:`value_and_derivative`, which it equals there to rounding).

        Returns
        -------
        tuple of numpy.ndarray
            ``(t_j, F(t_j), F'(t_j))``: shapes ``(N,)``, ``(N, *shape)`` and ``(N, *shape)``.
        """
        count, w = 2 * self.modes + 1, self._omega()
        kw = np.arange(self.modes + 1) * w
        C = np.concatenate([self.cos_coeffs[:1], self.cos_coeffs[1:] - 1j * self.sin_coeffs]).reshape(self.modes + 1, -1)
        X = C * (np.exp(0.5j * kw * self.period / count) * np.where(kw > 0, 0.5 * count, count))[:, None]
        value = np.fft.irfft(X, n=count, axis=0)
        slope = np.fft.irfft(X * (1j * kw)[:, None], n=count, axis=0)
        t = uniform_nodes(self.period, count) + 0.5 * self.period / count
        return t, value.reshape((count,) + self.shape), slope.reshape((count,) + self.shape)

    def casadi(self, t, derivative: int = 0):
        """The same series as a CasADi expression of the scalar symbol ``t``, shaped as a matrix.

        Values of shape ``(r,)`` give an ``r x 1`` column, ``(r, c)`` an ``r x c`` matrix.

        Parameters
        ----------
        t : casadi.SX or casadi.MX
            The scalar time symbol.
        derivative : int, optional
            Order of the time derivative of the series (0: the series itself).

        Returns
        -------
        casadi.SX or casadi.MX
            ``F(t)`` or its ``derivative``-th derivative.
        """
        k = np.arange(1, self.modes + 1)
        w = self._omega()
        scale = (k * w) ** derivative
        basis_c = ca.cos(ca.DM(k * w) * t)
        basis_s = ca.sin(ca.DM(k * w) * t)
        j = derivative % 4
        bc, bs = [(basis_c, basis_s), (-basis_s, basis_c), (-basis_c, -basis_s), (basis_s, -basis_c)][j]
        flat_a = self.cos_coeffs[1:].reshape(self.modes, -1) * scale[:, None]
        flat_b = self.sin_coeffs.reshape(self.modes, -1) * scale[:, None]
        expr = ca.mtimes(ca.DM(flat_a.T), bc) + ca.mtimes(ca.DM(flat_b.T), bs)
        if derivative == 0:
            expr = expr + ca.DM(self.cos_coeffs[0].reshape(-1))
        shape = self.shape
        if len(shape) <= 1:
            return expr
        # numpy is row-major, casadi.reshape column-major: reshape to (c, r) and transpose.
        return ca.reshape(expr, shape[1], shape[0]).T

    def mean(self) -> np.ndarray:
        """The time average ``a_0`` over one period.

        Returns
        -------
        numpy.ndarray
            ``a_0``, of :attr:`shape`.
        """
        return self.cos_coeffs[0]

    def amplitudes(self) -> np.ndarray:
        """``sqrt(|a_k|^2 + |b_k|^2)`` of every harmonic ``k = 1..K`` (summed over the value's entries).

        Returns
        -------
        numpy.ndarray
            The ``K`` amplitudes.
        """
        return np.sqrt(np.sum(self.cos_coeffs[1:].reshape(self.modes, -1) ** 2, axis=1)
                       + np.sum(self.sin_coeffs.reshape(self.modes, -1) ** 2, axis=1))

    def trimmed(self, tol: float = 1e-15) -> "PeriodicInterpolant":
        """The same series without its top harmonics whose amplitudes are all below ``tol`` times the largest
        coefficient: the same function to that accuracy, cheaper to evaluate (every CasADi expression built on it has
        fewer terms).

        Parameters
        ----------
        tol : float, optional
            Relative amplitude below which a tail of harmonics is dropped.

        Returns
        -------
        PeriodicInterpolant
            The trimmed series (``self`` when nothing can be dropped).
        """
        amp = self.amplitudes()
        scale = max(float(np.max(np.abs(self.cos_coeffs[0]))), float(amp.max()) if amp.size else 0.0)
        big = np.flatnonzero(amp > tol * scale)
        keep = int(big.max()) + 1 if big.size else 0
        if keep >= self.modes:
            return self
        return PeriodicInterpolant(self.period, self.cos_coeffs[:keep + 1].copy(), self.sin_coeffs[:keep].copy())

    def tail_ratio(self) -> float:
        """Largest amplitude among the highest quarter of harmonics relative to the largest coefficient.

        A spectral resolution check: small (~1e-13) when the samples resolve the function.

        Returns
        -------
        float
            The ratio (0 for a zero function).
        """
        amp = self.amplitudes()
        scale = max(float(np.max(np.abs(self.cos_coeffs[0]))), float(amp.max()))
        quarter = max(1, self.modes // 4)
        return float(amp[-quarter:].max() / scale) if scale > 0 else 0.0
