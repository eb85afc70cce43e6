"""Chebyshev interpolation of smooth functions on an interval: the non-periodic counterpart of
:mod:`orbitlib.core.fourier`.

On a hybrid orbit the coefficients of the value function, the orbit ``gamma`` and Hale's frame ``Z``
(eq. (3) [def_trafo_Hale]) are smooth along the flight but not periodic (the impact joins the flight's ends by a
jump), so they are interpolated in Chebyshev polynomials through the Chebyshev-Lobatto points of an interval ``[a, b]``. For
an analytic function the interpolant and its derivatives converge geometrically inside the interval; its
derivatives at interior points (the orbit's impact ``T`` and the start ``0`` inside a slightly longer interval) are
as accurate as its values. The same series is available as a CasADi expression (Clenshaw's recurrence).
"""

from __future__ import annotations

from dataclasses import dataclass
from math import factorial

import casadi as ca
import numpy as np
from numpy.polynomial import chebyshev as C

from ..errors import InvalidSettingsError

__all__ = ["chebyshev_nodes", "ChebyshevInterpolant"]


def chebyshev_nodes(a: float, b: float, count: int) -> np.ndarray:
    """The ``count`` Chebyshev-Lobatto points of ``[a, b]``, increasing, both ends included.

    Parameters
    ----------
    a, b : float
        The interval, ``a < b``.
    count : int
        Number of points (at least 2).

    Returns
    -------
    numpy.ndarray
        ``a + (b - a) (1 - cos(pi j / (count - 1))) / 2``, ``j = 0..count-1``.

    Raises
    ------
    InvalidSettingsError
        ``a >= b`` or fewer than 2 points.
    """
    if not (np.isfinite(a) and np.isfinite(b) and a < b) or int(count) < 2:
        raise InvalidSettingsError(f"chebyshev_nodes needs a < b and count >= 2, got [{a}, {b}] and {count}")
    N = int(count) - 1
    return a + (b - a) * 0.5 * (1.0 - np.cos(np.pi * np.arange(N + 1) / N))


@dataclass(frozen=True)
class ChebyshevInterpolant:
    """``F(t) = sum_k c_k T_k(x)``, ``x = (2 t - a - b) / (b - a)``, through samples at :func:`chebyshev_nodes`.

    Attributes
    ----------
    a, b : float
        The interval.
    coeffs : numpy.ndarray
        ``c_0..c_N``, shape ``(N + 1, *shape)``.
    """

    a: float
    b: float
    coeffs: np.ndarray

    @classmethod
    def from_samples(cls, samples, a: float, b: float) -> "ChebyshevInterpolant":
        """The interpolant through samples taken at ``chebyshev_nodes(a, b, len(samples))`` (a discrete cosine
        transform of type I).

        Parameters
        ----------
        samples : array_like
            Shape ``(N + 1, *shape)``, ``N >= 1``.
        a, b : float
            The interval.

        Returns
        -------
        ChebyshevInterpolant
            The interpolant.
        """
        f = np.asarray(samples, dtype=float)
        N = f.shape[0] - 1
        chebyshev_nodes(a, b, N + 1)  # validates
        j = np.arange(N + 1)
        # T_k(x_j) at the increasing nodes x_j = -cos(pi j / N): (-1)^k cos(pi k j / N)
        Tkj = np.cos(np.pi * np.outer(j, j) / N) * ((-1.0) ** j)[:, None]
        w = np.full(N + 1, 1.0)
        w[0] = w[-1] = 0.5
        c = (2.0 / N) * np.tensordot(Tkj * w[None, :], f, axes=(1, 0))
        c[0] *= 0.5
        c[-1] *= 0.5
        return cls(float(a), float(b), c)

    @property
    def shape(self) -> tuple[int, ...]:
        """The shape of one value."""
        return self.coeffs.shape[1:]

    @property
    def degree(self) -> int:
        """The polynomial degree ``N``."""
        return self.coeffs.shape[0] - 1

    def _x(self, t):
        return (2.0 * np.asarray(t, dtype=float) - self.a - self.b) / (self.b - self.a)

    def __call__(self, t, derivative: int = 0) -> np.ndarray:
        """The interpolant (or its ``derivative``-th derivative in ``t``) at ``t``.

        Parameters
        ----------
        t : float or array_like
            Times (beyond ``[a, b]`` the polynomial is extrapolated).
        derivative : int, optional
            Order of the derivative.

        Returns
        -------
        numpy.ndarray
            Shape ``(*t.shape, *shape)``.
        """
        c = self.coeffs.reshape(self.coeffs.shape[0], -1)
        if derivative:
            c = C.chebder(c, m=int(derivative), axis=0) * (2.0 / (self.b - self.a)) ** int(derivative)
        t = np.asarray(t, dtype=float)
        val = C.chebval(self._x(t), c)  # (M, *t.shape)
        return np.moveaxis(val, 0, -1).reshape(t.shape + self.shape)

    def taylor(self, t0: float, order: int) -> np.ndarray:
        """The Taylor coefficients ``F^(k)(t0) / k!``, ``k = 0..order``, at ``t0``.

        Parameters
        ----------
        t0 : float
            The expansion point.
        order : int
            The highest order.

        Returns
        -------
        numpy.ndarray
            Shape ``(order + 1, *shape)``.
        """
        return np.stack([self(t0, derivative=k) / factorial(k) for k in range(int(order) + 1)])

    def casadi(self, t) -> ca.SX:
        """The interpolant at the CasADi scalar ``t`` (flattened values as a column, Clenshaw's recurrence).

        Parameters
        ----------
        t : casadi.SX or casadi.MX
            A scalar expression.

        Returns
        -------
        casadi.SX or casadi.MX
            The column ``F(t)`` (row-major flattening of ``shape``).
        """
        c = self.coeffs.reshape(self.coeffs.shape[0], -1)
        x = (2.0 * t - self.a - self.b) / (self.b - self.a)
        b1 = b2 = ca.DM.zeros(c.shape[1], 1)
        for k in range(c.shape[0] - 1, 0, -1):
            b1, b2 = 2.0 * x * b1 - b2 + ca.DM(c[k]), b1
        return x * b1 - b2 + ca.DM(c[0])

    def tail_ratio(self) -> float:
        """The top eighth of the coefficients relative to the largest (small: resolved).

        Returns
        -------
        float
            ``max |c_k|`` over the last eighth divided by ``max |c_k|`` over all.
        """
        amp = np.abs(self.coeffs.reshape(self.coeffs.shape[0], -1)).max(axis=1)
        q = max(1, len(amp) // 8)
        return float(amp[-q:].max() / max(amp.max(), 1e-300))
