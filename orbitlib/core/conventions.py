"""Time and phase conventions: the one place that states them, and the conversion to the paper's normalisation.

**orbitlib's convention (physical time).** Time ``t`` is the physical time of ``z' = f(z) + g(z) u``. The
orbit has physical period ``T``. The phase ``x0`` is measured in time units along the orbit: on the orbit
``x0(t) = x0(0) + t``, so the transverse system (eq. (4) [controlSys_transformed]) reads ``x0' = 1 + f0 + g0 u``
and is ``T``-periodic in ``x0``. The cost is ``J = int 1/2 xa^T Q(x0) xa + u^T R u dt`` in physical time.
The linearization ``calH(t)``, ``P(t)`` and every monodromy matrix refer to this time, over one period ``T``.

**The paper's convention.** Sections 2-5 normalise the period to 1 ("By normalizing time, the period is set to
1"); the examples of Section 6 keep ``T = 2 pi``. Writing ``s = x0 / T`` and ``tau = t / T``:

* ``ds/dtau = 1 + f0 + g0 u`` (unchanged), ``dxa/dtau = T (A xa + fa + ga u)``;
* ``J = int 1/2 xa^T (T Q) xa + u^T (T R) u dtau``, so ``Q_1 = T Q(T s)`` and ``R_1 = T R``;
* the value function is unchanged, ``V_1(s, xa) = V(T s, xa)``; hence ``P_1(s) = P(T s)`` and the
  Floquet multipliers are the same, while ``H_1 = T H`` and ``p_s = T p0``.

:func:`normalise` builds the normalised problem; the tests check these relations.

**Hybrid orbits (impacts).** A hybrid periodic orbit (:mod:`orbitlib.core.hybrid`) is timed from ``0+``, just after
an impact, to ``T-``, just before the next; ``T`` is the flight time. Hale's frame ``Z(t)`` is transported along the
flight from ``Z(0+)`` (an orthonormal basis of ``f(z(0+))``'s complement) to ``Z(T-)``; the two ends are
different frames, joined by the **transverse jump**

* ``xa(0+) = Pi xa(T-)``, ``Pi = Z(0+)^T Xi Z(T-)`` with ``Xi`` the saltation matrix of the impact (the part of
  ``Xi`` along ``f+`` is the impact-time shift, a change of phase, and drops out);
* for the costate ``pa(0+) = Pi^-T pa(T-)`` (the jump is symplectic), so ``P(T-) = Pi^T P(0+) Pi``.

Manchester et al. (IJRR 2011) align the section at the impact with the guard instead: the open-loop multipliers
agree, ``P`` and the gains do not, since ``Q`` then weighs other coordinates (:mod:`orbitlib.core.hybrid_riccati`).
"""

from __future__ import annotations

from .problem import OrbitalProblem

__all__ = ["normalise", "to_normalised_time", "to_physical_time"]


def to_normalised_time(t, period: float):
    """``tau = t / T`` (also ``s = x0 / T`` for phases).

    Parameters
    ----------
    t : float or numpy.ndarray
        Physical time(s) or phase(s).
    period : float
        The orbit's physical period ``T``.

    Returns
    -------
    float or numpy.ndarray
        ``t / T``, of the shape of ``t``.
    """
    return t / period


def to_physical_time(tau, period: float):
    """``t = T tau`` (also ``x0 = T s`` for phases).

    Parameters
    ----------
    tau : float or numpy.ndarray
        Normalised time(s) or phase(s).
    period : float
        The orbit's physical period ``T``.

    Returns
    -------
    float or numpy.ndarray
        ``T tau``, of the shape of ``tau``.
    """
    return tau * period


def normalise(problem: OrbitalProblem) -> OrbitalProblem:
    """The problem in the paper's normalised time (period 1), as stated in this module's docstring.

    The same as :meth:`orbitlib.core.problem.OrbitalProblem.normalised`.

    Parameters
    ----------
    problem : OrbitalProblem
        A problem of any period ``T``.

    Returns
    -------
    OrbitalProblem
        The same problem in ``tau = t / T``, with period 1.
    """
    return problem.normalised()
