"""Periodic power-series solution of the HJE (orbital Al'brekht method), for any state dimension ``n``.

Near the orbit the solution of the HJE ``H(x, dV/dx) = 0`` (eq. (6) [HJE_newCordinate]) whose differential is the
Lagrangian submanifold ``L`` of Proposition 3 has the Taylor expansion in the transverse coordinates

``V(x0, xa) = 1/2 xa^T P(x0) xa + sum_{j=3..d} V_j(x0, xa) + O(|xa|^(d+1))``,

``V_j`` homogeneous of degree ``j`` in ``xa`` (``n - 1`` variables) with ``T``-periodic coefficients in the phase
``x0``; ``P`` is the stabilizing solution of the periodic Riccati equation (eq. (11) [p1Riccati]). The optimal feedback of
Theorem 3 is ``u = ubar(x, dV/dx) = -1/2 R^{-1} G(x)^T dV/dx``. orbitlib's conventions hold (physical time,
``x0' = 1`` on the orbit; :mod:`orbitlib.core.conventions`).

**Equations per order.** Write ``F = (1 + f0, A xa + fa)`` and ``G = (g0; ga)`` (eq. (4) [controlSys_transformed]),
``Rbar = 1/2 ga R^{-1} ga^T`` and ``A_cl = A - Rbar P`` on the orbit. ``p0 = dV/dx0`` is ``O(|xa|^2)`` and
``pa = dV/dxa`` is ``O(|xa|)``; so in ``H = p0 (1 + f0) + pa^T Fa - 1/4 (G^T p)^T R^{-1} (G^T p) + 1/2 xa^T Q xa``
the degree-2 terms are ``1/2 xa^T (P' + A^T P + P A - P Rbar P + Q) xa`` (eq. (11) [p1Riccati]) and, for ``j >= 3``,
``V_j`` enters the degree-``j`` terms only through the linear operator

``L_j V_j = dV_j/dx0 + dV_j/dxa . A_cl(x0) xa``.

Hence, with ``V^{<j} = V_2 + ... + V_{j-1}``, the homological equation of order ``j`` is

``L_j V_j = r_j := -[H(x, dV^{<j}/dx)]_j``        (degree-``j`` part),

a linear ``T``-periodic ODE for the coefficients of ``V_j``, driven by the lower orders.

**Periodic solution.** ``L_j`` is the derivative along the closed loop ``xa' = A_cl xa``: with ``Phi`` its
transition matrix, ``V_j(t, xi) = V_j(t + h, Phi(t + h, t) xi) - int_t^{t+h} r_j(s, Phi(s, t) xi) ds``. On the
grid ``t_i = i T / N`` this is ``c_i = C_j(Phi_i) c_{i+1} - w_i`` for the coefficient vectors, where ``C_j(Phi)`` is
the matrix of the substitution ``xa -> Phi xa`` on degree-``j`` polynomials (induced operator) and ``w_i`` is a
Gauss-Legendre quadrature of the transported source. This recursion runs *backward* in time, its stable direction:
the monodromy ``C_j(M_cl)`` of the induced operator has the eigenvalues ``mu^alpha`` (products of ``j`` closed-loop
multipliers, ``|alpha| = j``), all inside the unit circle when the PRE feedback is stabilizing, so
``(I - C_j(M_cl)) c_0 = z_0`` is well conditioned (no multiplier product equals 1) and gives the unique periodic
solution; one backward sweep then gives ``c_i`` at every node.

**Representation.** Coefficients of ``V_j`` in the monomial basis ``xa^alpha``, ``|alpha| = j`` (``binom(n-2+j, j)``
per degree: 35 for ``n = 4, j = 4``, 210 for ``n = 6, j = 6``), sampled at ``N`` equispaced phases and stored as a
trigonometric interpolant (:class:`~orbitlib.core.fourier.PeriodicInterpolant`, spectral in ``x0``). ``F``, ``G`` are
expanded about ``xa = 0`` by automatic differentiation (CasADi, one directional derivative per monomial), the
polynomial arithmetic of ``H`` is truncated at degree ``d`` and vectorised over the phase samples.

**Certificate.** At phases *between* the nodes the degree-``j`` Taylor coefficients of ``H(x, dV/dx)``
(``j = 2..d``, with spectral ``x0``-derivatives) are evaluated from scratch: they vanish up to the resolution and the
Riccati residual, so that ``H(x, dV/dx) = O(|xa|^(d+1))`` (:attr:`SeriesCertificate.order_residuals`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

from ..core.fourier import PeriodicInterpolant, uniform_nodes
from ..core.hamiltonian import hamiltonian_system
from ..core.integrate import DEFAULT_RTOL, checked, cvodes_integrator
from ..core.problem import OrbitalProblem
from ..core.riccati import PeriodicRiccatiSolution
from ..errors import SeriesAccuracyError, SeriesInputError, UnitCircleMultiplierError
from .hje_taylor import PhaseData, gauss_legendre, hamiltonian_terms, order_residuals, quadratic_poly, taylor_matrix
from .polynomials import MonomialBasis, monomial_basis

__all__ = ["SeriesCertificate", "SeriesSolution", "solve_series"]

#: Within ``max |xa_i|`` below this a state counts as on the orbit, where :meth:`SeriesSolution.relative_hje_residual`
#: is 0: ``H`` and ``l`` vanish there together and their ratio is the orbit's and the rounding's noise.
ON_ORBIT = 1e-12
#: The relative rounding of ``F(x)`` in :meth:`SeriesSolution.hje_noise_floor`.
HJE_ROUNDING = 1e-14

#: Largest degree accepted by :func:`solve_series` (bounds the work; ``binom(n-2+d, d)`` coefficients per degree).
MAX_DEGREE = 12




# --------------------------------------------------------------------------------------------------------------
# Taylor coefficients of F, G about xa = 0 by automatic differentiation
# --------------------------------------------------------------------------------------------------------------
def _taylor_function(problem: OrbitalProblem, basis: MonomialBasis, order: int) -> ca.Function:
    """CasADi function ``x0 -> (F, G)`` Taylor coefficients in ``xa`` up to degree ``order``: ``F`` as an
    ``n x size`` matrix, ``G`` (``vec``, column-major ``n x m``) as an ``(n m) x size`` matrix (zero columns above
    ``order``), by :func:`taylor_matrix`."""
    n = problem.n
    x0 = ca.SX.sym("x0")
    xa = ca.SX.sym("xa", n - 1)
    x = ca.vertcat(x0, xa)
    E = ca.vertcat(problem.system.drift_fn(x), ca.vec(problem.system.input_fn(x)))
    M = taylor_matrix(E, xa, basis, order)
    return ca.Function("taylor", [x0], [M[:n, :], M[n:, :]])


def _phase_data(problem, taylor: ca.Function, basis: MonomialBasis, t: np.ndarray) -> PhaseData:
    n, m, k = problem.n, problem.m, problem.n - 1
    N = len(t)
    Fm, Gm = taylor.map(N)(ca.DM(t).T)
    # mapped outputs are concatenated horizontally: column i * size + c is phase i, monomial c
    F = np.array(Fm, dtype=float).reshape(n, N, basis.size).transpose(1, 0, 2)
    G = np.array(Gm, dtype=float).reshape(n * m, N, basis.size).transpose(1, 0, 2)
    G = G.reshape(N, m, n, basis.size).transpose(0, 2, 1, 3)  # vec is column-major: entry (i, u) at u * n + i
    s = ca.SX.sym("s")
    Qf = ca.Function("Q", [s], [problem.Q_expr(s)])
    Q = np.array(Qf.map(N)(ca.DM(t).T), dtype=float).reshape(k, N, k).transpose(1, 0, 2)
    if not (np.all(np.isfinite(F)) and np.all(np.isfinite(G)) and np.all(np.isfinite(Q))):
        raise SeriesInputError("the Taylor coefficients of F, G or Q about the orbit are not finite at some phase: "
                               "the model is not smooth at xa = 0")
    return PhaseData(t, F, G, 0.5 * (Q + np.swapaxes(Q, 1, 2)))


def _closed_loop_fn(riccati: PeriodicRiccatiSolution) -> ca.Function:
    """``t -> A_cl(t) = A(t) - Rbar(t) P(t)`` (eq. (14) [closed_loop]) with ``P`` the PRE interpolant."""
    t = ca.SX.sym("t")
    lq = riccati.lq
    return ca.Function("A_cl", [t], [lq.A(t) - ca.mtimes(lq.Rbar(t), riccati.interpolant.casadi(t))])


def _closed_loop_transitions(Acl: ca.Function, T: float, N: int, sigma: np.ndarray, rtol: float):
    """``Phi(t_i + h sigma_q, t_i)`` (``(N, Q, k, k)``) and ``Phi_i = Phi(t_{i+1}, t_i)`` (``(N, k, k)``), every segment
    from the identity (forward: the closed loop's stable direction), all segments in one mapped CVODES call."""
    k = Acl.size1_out(0)
    h = T / N
    s, t0 = ca.SX.sym("s"), ca.SX.sym("t0")
    Y = ca.SX.sym("Y", k, k)
    grid = [float(h * v) for v in sigma] + [h]
    integ = cvodes_integrator("closed_loop_transition",
                              {"x": ca.vec(Y), "t": s, "p": t0, "ode": ca.vec(ca.mtimes(Acl(t0 + s), Y))},
                              0.0, grid, rtol=rtol, method="adams")
    nodes = uniform_nodes(T, N)
    out = integ.map(N)(x0=ca.repmat(ca.vec(ca.DM.eye(k)), 1, N), p=ca.DM(nodes).T)
    xf = checked(out["xf"], "closed-loop transition matrices")  # (k k, N * (Q + 1))
    # column i * (Q + 1) + g is segment i at grid point g; row a + k b is entry (a, b) (vec is column-major)
    mats = xf.reshape(k, k, N, len(grid)).transpose(2, 3, 1, 0)
    return mats[:, :-1], mats[:, -1]


# --------------------------------------------------------------------------------------------------------------
# results
# --------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SeriesCertificate:
    """A-posteriori accuracy of the series.

    Attributes
    ----------
    order_residuals : tuple
        For ``j = 2..d``: ``max |[H(x, dV/dx)]_j|`` over the degree-``j`` Taylor coefficients at ``phases``
        check phases between the nodes, relative to the size of the HJE's terms (``j = 2`` is the Riccati residual
        of eq. (11) [p1Riccati]). All small means ``H(x, dV/dx) = O(|xa|^(d+1))``.
    periodicity_errors : tuple
        For ``j = 3..d``: ``|c_0 - c_N| / max(1, |c_0|)`` after the backward sweep of the homological equation.
    tail_ratio : float
        Spectral resolution of the coefficients in ``x0``
        (:meth:`~orbitlib.core.fourier.PeriodicInterpolant.tail_ratio`).
    phases, quadrature_points : int
        Phase samples ``N`` and Gauss points per segment.
    closed_loop_multipliers : numpy.ndarray
        Floquet multipliers of ``A_cl`` (from the computed transition matrices).
    induced_spectral_radius : tuple
        For ``j = 3..d``: the spectral radius ``max |mu|^j`` of the induced monodromy ``C_j(M_cl)`` (< 1: hyperbolic).
    seconds : float
        Wall time of :func:`solve_series`.
    """

    order_residuals: tuple
    periodicity_errors: tuple
    tail_ratio: float
    phases: int
    quadrature_points: int
    closed_loop_multipliers: np.ndarray = field(repr=False)
    induced_spectral_radius: tuple = ()
    seconds: float = 0.0

    @property
    def max_order_residual(self) -> float:
        """``max(order_residuals)``."""
        return float(max(self.order_residuals))

    def passed(self, tol: float = 1e-7) -> bool:
        """All order residuals and periodicity errors below ``tol``.

        Parameters
        ----------
        tol : float, optional
            The bound.

        Returns
        -------
        bool
            True if the certificate passes.
        """
        return self.max_order_residual <= tol and max(self.periodicity_errors, default=0.0) <= tol


@dataclass(frozen=True)
class SeriesSolution:
    """``V = 1/2 xa^T P(x0) xa + sum_{j=3..d} V_j(x0, xa)``, a truncated solution of eq. (6) [HJE_newCordinate].

    The feedback of Theorem 3 is :meth:`feedback`.

    Attributes
    ----------
    degree : int
        The truncation degree ``d``.
    coefficients : tuple of numpy.ndarray
        ``coefficients[j - 2]``: the coefficients of ``V_j`` in the monomials ``exponents[j - 2]`` (``xa^alpha``) at
        the phases ``nodes``, shape ``(N, binom(n-2+j, j))``.
    exponents : tuple of numpy.ndarray
        The exponents ``alpha`` of the degree-``j`` monomials, ``j = 2..d``.
    nodes : numpy.ndarray
        The ``N`` equispaced phases.
    period : float
        The orbit's period ``T``.
    riccati : PeriodicRiccatiSolution
        The stabilizing solution ``P`` of eq. (11) [p1Riccati] (``V_2 = 1/2 xa^T P xa``).
    certificate : SeriesCertificate
        The a-posteriori accuracy.
    problem : OrbitalProblem
        The problem whose HJE is solved.
    interpolant : PeriodicInterpolant
        Trigonometric interpolant of the coefficients over the whole graded basis of degree ``<= d``.
    """

    degree: int
    coefficients: tuple = field(repr=False)
    exponents: tuple = field(repr=False)
    nodes: np.ndarray = field(repr=False)
    period: float
    riccati: PeriodicRiccatiSolution = field(repr=False)
    certificate: SeriesCertificate
    problem: OrbitalProblem = field(repr=False)
    interpolant: PeriodicInterpolant = field(repr=False)

    @property
    def n(self) -> int:
        """State dimension ``n``."""
        return self.problem.n

    @property
    def basis(self) -> MonomialBasis:
        """The graded monomial basis in ``xa`` of degree ``<= degree``."""
        return monomial_basis(self.n - 1, self.degree)

    @cached_property
    def _hamiltonian(self):
        return hamiltonian_system(self.problem)

    def truncated(self, degree: int) -> "SeriesSolution":
        """The same series truncated at ``degree`` (``2 <= degree <= self.degree``): ``V_j`` do not depend on ``d``.

        Parameters
        ----------
        degree : int
            The new truncation degree.

        Returns
        -------
        SeriesSolution
            The truncated series with its truncated certificate.

        Raises
        ------
        SeriesInputError
            ``degree`` outside ``[2, self.degree]``.
        """
        if not 2 <= degree <= self.degree:
            raise SeriesInputError(f"degree must lie in [2, {self.degree}], got {degree}")
        b = monomial_basis(self.n - 1, degree)
        cert = self.certificate
        cert = SeriesCertificate(cert.order_residuals[:degree - 1], cert.periodicity_errors[:degree - 2],
                                 cert.tail_ratio, cert.phases, cert.quadrature_points, cert.closed_loop_multipliers,
                                 cert.induced_spectral_radius[:degree - 2], cert.seconds)
        ip = self.interpolant
        interp = PeriodicInterpolant(ip.period, ip.cos_coeffs[:, :b.size], ip.sin_coeffs[:, :b.size])
        return SeriesSolution(degree, self.coefficients[:degree - 1], self.exponents[:degree - 1], self.nodes,
                              self.period, self.riccati, cert, self.problem, interp)

    def _prepare(self, x):
        try:
            x = np.asarray(x, dtype=float)
        except (TypeError, ValueError):
            raise SeriesInputError(f"states must be arrays of n = {self.n} numbers, got {x!r:.80}") from None
        single = x.ndim == 1
        X = np.atleast_2d(x)
        if X.ndim != 2 or X.shape[-1] != self.n:
            raise SeriesInputError(f"states must have n = {self.n} entries, got shape {x.shape}")
        if not np.all(np.isfinite(X)):
            raise SeriesInputError("states must be finite, got NaN or inf entries")
        return X, single

    def V(self, x):
        """``V(x)`` (eq. (6) [HJE_newCordinate]'s solution, truncated at degree ``d``).

        Parameters
        ----------
        x : array_like
            Transverse state(s), shape ``(n,)`` or ``(B, n)``.

        Returns
        -------
        float or numpy.ndarray
            ``V``, a float or shape ``(B,)``.

        Raises
        ------
        SeriesInputError
            States without ``n`` entries.
        """
        X, single = self._prepare(x)
        val = np.einsum("bi,bi->b", self._coefficients_at(X[:, 0])[0], self.basis.monomials(X[:, 1:]))
        return float(val[0]) if single else val

    @cached_property
    def _fourier(self):
        ip = self.interpolant
        K = ip.modes
        w = 2.0 * np.pi / ip.period * np.arange(1, K + 1)
        return w, ip.cos_coeffs[0], ip.cos_coeffs[1:], ip.sin_coeffs

    def _coefficients_at(self, x0: np.ndarray):
        """Coefficients and their ``x0``-derivatives at the phases ``x0`` (one evaluation of the harmonics)."""
        w, a0, a, b = self._fourier
        ph = np.multiply.outer(x0, w)
        cs, sn = np.cos(ph), np.sin(ph)
        c = a0 + cs @ a + sn @ b
        dc = (cs * w) @ b - (sn * w) @ a
        return c, dc

    def gradient(self, x):
        """The costate ``p = dV/dx = (dV/dx0, dV/dxa)`` (the graph of ``L``, Proposition 3).

        Parameters
        ----------
        x : array_like
            Transverse state(s), shape ``(n,)`` or ``(B, n)``.

        Returns
        -------
        numpy.ndarray
            ``p``, shape ``(n,)`` or ``(B, n)``.

        Raises
        ------
        SeriesInputError
            States without ``n`` entries.
        """
        X, single = self._prepare(x)
        c, dc = self._coefficients_at(X[:, 0])
        mon, grads = self.basis.monomials_and_gradients(X[:, 1:])
        p0 = np.einsum("bi,bi->b", dc, mon)
        pa = np.einsum("bi,bli->bl", c, grads)
        p = np.column_stack([p0, pa])
        return p[0] if single else p

    def feedback(self, x):
        """``u = ubar(x, dV/dx) = -1/2 R^{-1} G(x)^T dV/dx`` (Theorem 3).

        Parameters
        ----------
        x : array_like
            Transverse state(s), shape ``(n,)`` or ``(B, n)``.

        Returns
        -------
        numpy.ndarray
            ``u``, shape ``(m,)`` or ``(B, m)``.

        Raises
        ------
        SeriesInputError
            States without ``n`` finite entries.
        OutsideTubeError
            A state beyond the coordinates' singular set (past the centre of curvature), where no control means
            anything; :meth:`trusted_at` says where the series itself stops describing ``L``.
        """
        X, single = self._prepare(x)
        self.problem.system.check_in_tube(X, min_domain=0.0)  # no control where the coordinates fold over
        p = np.atleast_2d(self.gradient(X))
        G = self._input_matrices(X)
        u = -0.5 * np.einsum("uv,biv,bi->bu", self.problem.R_inv, G, p)
        return u[0] if single else u

    def slopes_along(self, lamination, *, r_min: float = 0.03, r_max: float = 0.25, floor: float = 1e-13,
                     min_points: int = 4) -> np.ndarray:
        """Per trajectory of ``L``, the log-log slope of ``|V - V_L|`` against ``|xa|`` (Proposition 3: ``d + 1``).

        The truncation at degree ``d`` differs from the stable-manifold solution by ``O(|xa|^(d+1))``; along one
        trajectory of the lamination the direction of ``xa`` changes little, so the least-squares slope of
        ``log |V_d - V_L|`` over ``log |xa|`` estimates the order without mixing directions.

        Parameters
        ----------
        lamination : Lamination
            The samples of ``L`` (:func:`orbitlib.synthesis.lamination.compute_lamination`).
        r_min, r_max : float, optional
            The band of ``|xa|`` fitted.
        floor : float, optional
            Differences below it (rounding level) are left out.
        min_points : int, optional
            Trajectories with fewer samples in the band are skipped.

        Returns
        -------
        numpy.ndarray
            One slope per trajectory with enough samples.
        """
        n = self.n
        slopes = []
        for q, V in zip(lamination.q.reshape(-1, *lamination.q.shape[2:]),
                        lamination.V.reshape(-1, lamination.V.shape[-1])):
            ok = np.isfinite(V)
            r = np.linalg.norm(q[ok, 1:n], axis=1)
            err = np.abs(self.V(q[ok, :n]) - V[ok])
            m = (r > r_min) & (r < r_max) & (err > floor)
            if m.sum() >= min_points:
                slopes.append(np.polyfit(np.log(r[m]), np.log(err[m]), 1)[0])
        return np.array(slopes)

    def __call__(self, x):
        """:meth:`feedback` (so that a solution can be passed to
        :func:`orbitlib.control.simulate.simulate_state_feedback`)."""
        return self.feedback(x)

    def _input_matrices(self, X: np.ndarray) -> np.ndarray:
        sys = self.problem.system
        if X.shape[0] == 1:
            return np.array(sys.input_fn(X[0]), dtype=float).reshape(1, self.n, self.problem.m)
        G = np.array(sys.input_fn.map(X.shape[0])(X.T), dtype=float)  # n x (B m), column b m + u
        return G.reshape(self.n, X.shape[0], self.problem.m).transpose(1, 0, 2)

    def hje_residual(self, x):
        """``H(x, dV/dx)`` (eq. (6) [HJE_newCordinate]) with the exact model: ``O(|xa|^(d+1))``.

        Parameters
        ----------
        x : array_like
            Transverse state(s), shape ``(n,)`` or ``(B, n)``.

        Returns
        -------
        float or numpy.ndarray
            The residual, a float or shape ``(B,)``.

        Raises
        ------
        SeriesInputError
            States without ``n`` entries.
        """
        X, single = self._prepare(x)
        q = np.hstack([X, np.atleast_2d(self.gradient(X))])
        H = np.array(self._hamiltonian.H_fn.map(q.shape[0])(q.T), dtype=float).ravel()
        return float(H[0]) if single else H

    def relative_hje_residual(self, x) -> float:
        """``|H(x, dV/dx)|`` above its noise floor, relative to ``l(x, u(x))`` (eq. (6) [HJE_newCordinate]).

        On the stable manifold ``H = 0`` while its terms are of the size of ``l``; a relative residual of order 1
        means the truncated series no longer describes ``L`` there.

        The floor is the computed orbit's defect. Lemma 1 has ``F(x0, 0) = (1, 0)``; the tabled orbit and frame
        meet it to ``d(x0) = F(x0, 0) - (1, 0)``, about 1e-12. That defect enters ``H`` as the degree-1 term
        ``p . d``, which no term of the series (degree >= 2) can cancel. Near the orbit it dominates: for Van der Pol,
        ``|H| = 5e-22`` against ``l = 5e-21`` at ``|xa| = 1e-10``, so a closed loop converging to the orbit would find
        the series "untrusted" there. So ``|p| (|d(x0)| + 1e-14 |F(x)|)`` is subtracted from ``|H|`` before dividing
        (the second term is the rounding of ``F`` itself). The floor is a bound, never an estimate with a sign, and
        far from the orbit it is negligible against ``l``.

        Parameters
        ----------
        x : array_like
            One transverse state, shape ``(n,)``.

        Returns
        -------
        float
            ``max(|H| - floor, 0) / l`` (``inf`` where ``l = 0`` and ``H`` exceeds the floor, ``0`` where both vanish).
        """
        X, _ = self._prepare(x)
        if X.shape[0] != 1 or not np.all(np.isfinite(X)):
            raise SeriesInputError(f"one finite state of n = {self.n} entries is needed, got {np.asarray(x)!r}")
        if np.max(np.abs(X[0, 1:])) <= ON_ORBIT:  # on the orbit H and l vanish together (their ratio is rounding)
            return 0.0
        H = abs(float(self.hje_residual(X[0])))
        ell = self.problem.stage_cost(X[0], self.feedback(X[0]))
        if not np.isfinite(H):
            return float("inf")
        excess = max(H - self.hje_noise_floor(X[0]), 0.0)
        return excess / ell if ell > 0 else (0.0 if excess == 0 else float("inf"))

    def hje_noise_floor(self, x) -> float:
        """The part of ``|H(x, dV/dx)|`` the series cannot resolve: ``|p| (|F(x0, 0) - (1, 0)| + 1e-14 |F(x)|)``.

        The orbit's defect from Lemma 1 (``F(x0, 0) = (1, 0)``) times the costate, plus the rounding of ``F``
        (:meth:`relative_hje_residual`).

        Parameters
        ----------
        x : array_like
            One transverse state, shape ``(n,)``.

        Returns
        -------
        float
            The floor.
        """
        x = np.asarray(x, dtype=float).reshape(-1)
        drift = self.problem.system.drift
        defect = drift(np.r_[x[0], np.zeros(self.n - 1)]) - np.eye(self.n)[0]
        p = np.asarray(self.gradient(x), dtype=float)
        return float(np.linalg.norm(p) * (np.linalg.norm(defect) + HJE_ROUNDING * np.linalg.norm(drift(x))))

    def trusted_at(self, x, rtol: float = 0.1) -> str | None:
        """Why the series feedback is not trusted at ``x`` (``None`` where it is): a relative HJE residual above ``rtol``.

        The relative residual measures the costate's error against the size of the HJE's terms; the closed-loop cost
        is second-order insensitive to it, so at ``rtol = 0.1`` the cost is still within about 1 % of what the exact
        costate would give, while far outside (``1e3`` from the orbit: a relative residual of ``2e4``) the series
        describes nothing.

        Parameters
        ----------
        x : array_like
            One transverse state.
        rtol : float, optional
            Largest relative residual (:meth:`relative_hje_residual`) at which the series' costate is trusted.

        Returns
        -------
        str or None
            The reason, naming the residual and the distance ``|xa|`` from the orbit.
        """
        rel = self.relative_hje_residual(x)
        if rel <= rtol:
            return None
        xa = float(np.linalg.norm(np.asarray(x, dtype=float)[1:]))
        return (f"the state lies outside the series' region of validity: its relative HJE residual is {rel:.2e} > "
                f"{rtol:g} at |xa| = {xa:.3g} (the degree-{self.degree} series describes L only closer to the orbit)")

    def residual_profile(self, radii, *, phases: int = 16, directions: int = 8, seed: int = 0) -> dict:
        """``max |H(x, dV/dx)|`` on spheres ``|xa| = r`` and its order of decay.

        The maximum is over ``phases x directions`` states with ``|xa| = r`` for every ``r`` in ``radii``; the slope is the
        least-squares slope of ``log max|H|`` against ``log r`` (``d + 1`` where the truncation error dominates).

        Parameters
        ----------
        radii : array_like
            The radii ``r > 0``.
        phases : int, optional
            Equispaced phases per radius.
        directions : int, optional
            Random unit directions in the ``xa``-space per phase.
        seed : int, optional
            Seed of the directions.

        Returns
        -------
        dict
            ``{"radii", "max_abs_residual", "slope"}``.
        """
        radii = np.asarray(radii, dtype=float)
        rng = np.random.default_rng(seed)
        k = self.n - 1
        dirs = rng.normal(size=(directions, k))
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        x0 = np.linspace(0.0, self.period, phases, endpoint=False)
        res = []
        for r in radii:
            X = np.array([np.r_[a, r * d] for a in x0 for d in dirs])
            res.append(float(np.max(np.abs(self.hje_residual(X)))))
        res = np.array(res)
        slope = float(np.polyfit(np.log(radii), np.log(res), 1)[0]) if len(radii) >= 2 else np.nan
        return {"radii": radii, "max_abs_residual": res, "slope": slope}

    def casadi_value(self) -> ca.Function:
        """CasADi ``x -> V(x)`` (the coefficients' trigonometric series and the monomials as expressions).

        Returns
        -------
        casadi.Function
            ``series_V`` with input ``x`` (``n x 1``) and output ``V``.
        """
        x = ca.SX.sym("x", self.n)
        return ca.Function("series_V", [x], [self._V_expr(x)], ["x"], ["V"])

    def _V_expr(self, x):
        c = self.interpolant.casadi(x[0])
        return ca.dot(c, self.basis.casadi_monomials(x[1:]))

    def casadi_feedback(self) -> ca.Function:
        """CasADi ``x -> u = -1/2 R^{-1} G(x)^T dV/dx`` (Theorem 3), ready for ``Function.generate`` (C code).

        Returns
        -------
        casadi.Function
            ``series_feedback`` with input ``x`` (``n x 1``) and output ``u`` (``m x 1``).
        """
        x = ca.SX.sym("x", self.n)
        p = ca.gradient(self._V_expr(x), x)
        u = -0.5 * ca.mtimes([ca.DM(self.problem.R_inv), self.problem.system.input_fn(x).T, p])
        return ca.Function("series_feedback", [x], [u], ["x"], ["u"])


# --------------------------------------------------------------------------------------------------------------
# the solver
# --------------------------------------------------------------------------------------------------------------
def _check_inputs(problem, riccati, degree, phases, quadrature_points):
    if not isinstance(problem, OrbitalProblem):
        raise SeriesInputError(f"problem must be an OrbitalProblem, got {type(problem).__name__}")
    if not isinstance(riccati, PeriodicRiccatiSolution):
        raise SeriesInputError("riccati must be the PeriodicRiccatiSolution of the problem (solve_periodic_riccati)")
    if not (isinstance(degree, (int, np.integer)) and 2 <= degree <= MAX_DEGREE):
        raise SeriesInputError(f"degree must be an integer in [2, {MAX_DEGREE}], got {degree!r}")
    k = problem.n - 1
    if riccati.lq.k != k or abs(riccati.period - problem.period) > 1e-9 * problem.period:
        raise SeriesInputError(f"the Riccati solution (k = {riccati.lq.k}, T = {riccati.period:.6g}) does not belong "
                               f"to this problem (n - 1 = {k}, T = {problem.period:.6g})")
    if phases is not None and (int(phases) < 5):
        raise SeriesInputError(f"phases must be >= 5, got {phases}")
    if not 1 <= int(quadrature_points) <= 20:
        raise SeriesInputError(f"quadrature_points must lie in [1, 20], got {quadrature_points}")


def _check_riccati_residual(problem, t, P, dP, A, Rbar, rtol: float = 1e-6) -> float:
    """The PRE residual (eq. (11) [p1Riccati]) of ``P`` with this problem's ``A``, ``Rbar``, ``Q`` at the phases ``t``:
    a solution of another problem (other weights, the same orbit) is refused with :class:`SeriesInputError`."""
    k = P.shape[1]
    Q = np.stack([problem.cost.Q_at(float(v), k) for v in t])
    AtP = np.swapaxes(A, 1, 2) @ P
    PRP = P @ Rbar @ P
    res = dP + AtP + np.swapaxes(AtP, 1, 2) - PRP + Q
    scale = max(float(np.abs(Q).max()), float(np.abs(PRP).max()), float(np.abs(AtP).max()), 1e-300)
    err = float(np.abs(res).max()) / scale
    if not err <= rtol:
        raise SeriesInputError(f"the Riccati solution does not solve this problem's periodic Riccati equation "
                               f"(relative residual {err:.2e} > {rtol:g}): it belongs to another problem (other "
                               "weights Q, R?); pass solve_periodic_riccati(linearize(hamiltonian_system(problem))"
                               ".periodic_lq())")
    return err


def _solve_on_grid(problem, riccati, basis, taylor, degree, N, quad, rtol, chunk_bytes):
    """One pass of the order-by-order solution on ``N`` equispaced phases; returns node coefficients and stats."""
    k = problem.n - 1
    T = problem.period
    h = T / N
    t = uniform_nodes(T, N)
    data = _phase_data(problem, taylor, basis, t)
    Rinv = problem.R_inv
    # linear data from the Taylor coefficients: A (degree-1 part of Fa), ga0, Rbar, A_cl
    lin = basis.slice(1)
    A = data.F[:, 1:, lin]                                  # (N, k, k): Fa_l = sum_m A_lm x_m
    ga0 = data.G[:, 1:, :, 0]                               # (N, k, m)
    Rbar = 0.5 * np.einsum("niu,uv,njv->nij", ga0, Rinv, ga0)
    P = riccati(t)
    dP = riccati.derivative(t)
    Acl = A - Rbar @ P
    lq_A = np.stack([np.array(riccati.lq.A(v), dtype=float).reshape(k, k) for v in t[:: max(1, N // 8)]])
    if np.max(np.abs(lq_A - A[:: max(1, N // 8)])) > 1e-6 * max(1.0, np.max(np.abs(A))):
        raise SeriesInputError("the Riccati solution's A(t) differs from the problem's linearization: pass the PRE "
                               "solution of this problem (linearize(hamiltonian_system(problem)).periodic_lq())")
    sigma, omega = gauss_legendre(quad)
    Phi_q, Phi_seg = _closed_loop_transitions(_closed_loop_fn(riccati), T, N, sigma, rtol)
    M_cl = np.eye(k)
    for i in range(N):
        M_cl = Phi_seg[i] @ M_cl
    mult = np.linalg.eigvals(M_cl)
    rho = float(np.max(np.abs(mult)))
    if not rho < 1.0 - 1e-12:
        raise UnitCircleMultiplierError(
            f"the PRE closed loop A - Rbar P is not asymptotically stable (largest multiplier modulus {rho:.6g}): the "
            "induced operators of the homological equations have a multiplier product 1 or larger. Pass the "
            "*stabilizing* Riccati solution (Theorem 3 needs (A, Rbar) stabilizable and (Q, A) detectable)", mult)
    _check_riccati_residual(problem, t, P, dP, A, Rbar)  # a stabilizing P of other weights
    # A_cl xa as k degree-1 polynomials: (N, k, size)
    Acl_poly = np.zeros((N, k, basis.size))
    Acl_poly[:, :, lin] = Acl
    V = quadratic_poly(basis, P)        # (N, size): V_2
    p0 = quadratic_poly(basis, dP)      # dV/dx0 so far
    coeffs = [V[:, basis.slice(2)].copy()]
    periodicity, radii = [], []
    gauss_t = (t[:, None] + h * sigma[None, :]).ravel()
    for j in range(3, degree + 1):
        sj = basis.slice(j)
        pa = np.stack([basis.diff(V, v) for v in range(k)], axis=1)
        H, _ = hamiltonian_terms(basis, data, Rinv, p0, pa, j)
        r = -H[:, sj]                                                       # (N, M_j): L_j V_j = r_j
        rq = PeriodicInterpolant.from_samples(r, T)(gauss_t).reshape(N, quad, -1)
        Mj = r.shape[1]
        per = max(1, int(chunk_bytes // (24 * k ** j * quad)))             # segments per chunk (tensor memory)
        w = np.zeros((N, Mj))
        for a in range(0, N, per):
            b = min(N, a + per)
            y = basis.compose(Phi_q[a:b].reshape(-1, k, k), rq[a:b].reshape(-1, Mj), j).reshape(b - a, quad, Mj)
            w[a:b] = h * np.einsum("q,iqb->ib", omega, y)
        CM = basis.induced(M_cl[None], j)[0]                                # C_j(M_cl): eigenvalues mu^alpha
        radii.append(rho ** j)
        z = np.zeros(Mj)
        for i in range(N - 1, -1, -1):                                      # backward: the stable direction
            z = basis.compose(Phi_seg[i:i + 1], z[None], j)[0] - w[i]
        c0 = np.linalg.solve(np.eye(Mj) - CM, z)
        c = np.empty((N + 1, Mj))
        c[N] = c0
        for i in range(N - 1, -1, -1):
            c[i] = basis.compose(Phi_seg[i:i + 1], c[i + 1][None], j)[0] - w[i]
        periodicity.append(float(np.max(np.abs(c[0] - c0)) / max(1.0, np.max(np.abs(c0)))))
        cj = c[:N]
        coeffs.append(cj)
        Vj = np.zeros((N, basis.size))
        Vj[:, sj] = cj
        # dV_j/dx0 from the homological equation itself: r_j - dV_j/dxa . A_cl xa
        adv = sum(basis.mul(basis.diff(Vj, v), Acl_poly[:, v], j) for v in range(k))
        dVj = np.zeros((N, basis.size))
        dVj[:, sj] = r - adv[:, sj]
        V = V + Vj
        p0 = p0 + dVj
    return t, coeffs, periodicity, mult, radii


def _order_residuals(problem, basis, taylor, interp: PeriodicInterpolant, degree: int, t_check: np.ndarray):
    """:func:`~orbitlib.synthesis.hje_taylor.order_residuals` at the check phases, from the interpolant alone."""
    data = _phase_data(problem, taylor, basis, t_check)
    return order_residuals(basis, data, problem.R_inv, interp(t_check), interp(t_check, derivative=1), degree)


def solve_series(problem: OrbitalProblem, riccati: PeriodicRiccatiSolution, degree: int = 4, *,
                 phases: int | None = None, quadrature_points: int = 6, tail_tol: float = 1e-10,
                 max_phases: int = 1025, rtol: float = DEFAULT_RTOL, chunk_bytes: float = 64e6) -> SeriesSolution:
    """Periodic power-series solution of the HJE (eq. (6) [HJE_newCordinate]) up to degree ``degree`` in ``xa``.

    Solves the homological equations ``L_j V_j = -[H(x, dV^{<j}/dx)]_j``, ``j = 3..degree``, for the unique
    ``T``-periodic ``V_j`` (module docstring), starting from ``V_2 = 1/2 xa^T P xa`` with ``P`` the stabilizing
    solution of eq. (11) [p1Riccati]. The truncated ``V`` satisfies ``H(x, dV/dx) = O(|xa|^(degree+1))`` and its
    feedback ``ubar(x, dV/dx)`` approximates the optimal feedback of Theorem 3 to ``O(|xa|^degree)``.

    Parameters
    ----------
    problem : OrbitalProblem
        The problem.
    riccati : PeriodicRiccatiSolution
        The stabilizing PRE solution of its linearization
        (``solve_periodic_riccati(linearize(hamiltonian_system(problem)).periodic_lq())``).
    degree : int, optional
        ``d >= 2`` (``d = 2`` is the quadratic value function of the linear PRE feedback).
    phases : int or None, optional
        Number ``N`` of equispaced phase samples (odd; default ``max(65, riccati.segments)``); doubled to ``2N + 1``
        while the coefficients' trigonometric tail exceeds ``tail_tol``, at most to ``max_phases``.
    quadrature_points : int, optional
        Gauss-Legendre points per segment for the transported source.
    tail_tol : float, optional
        Trigonometric tail of the coefficients that counts as resolved.
    max_phases : int, optional
        Bound on ``N``.
    rtol : float, optional
        CVODES tolerance of the closed-loop transition matrices.
    chunk_bytes : float, optional
        Memory budget (bytes) of the tensors of one chunk of segments.

    Returns
    -------
    SeriesSolution
        The truncated value function with its certificate.

    Raises
    ------
    SeriesInputError
        Bad arguments, or a Riccati solution of another problem, or a model that is not smooth at ``xa = 0``.
    UnitCircleMultiplierError
        The PRE closed loop is not asymptotically stable (the homological equations are then not uniquely solvable).
    SeriesAccuracyError
        The coefficients are not resolved in ``x0`` with ``max_phases`` phases.
    """
    t_start = time.perf_counter()
    _check_inputs(problem, riccati, degree, phases, quadrature_points)
    k = problem.n - 1
    basis = monomial_basis(k, degree)
    taylor = _taylor_function(problem, basis, degree - 1)
    N = int(phases or max(65, riccati.segments))
    N += 1 - N % 2
    T = problem.period
    for _ in range(8):  # bounded: N -> 2N + 1 at most 8 times
        t, coeffs, periodicity, mult, radii = _solve_on_grid(problem, riccati, basis, taylor, degree, N,
                                                             int(quadrature_points), rtol, chunk_bytes)
        full = np.concatenate(coeffs, axis=1)  # degrees 2..d
        nodes_all = np.zeros((N, basis.size))
        nodes_all[:, basis.offsets[2]:] = full
        interp = PeriodicInterpolant.from_samples(nodes_all, T)
        tail = _coefficient_tail(interp, basis, degree)
        if tail <= tail_tol or 2 * N + 1 > max_phases:
            break
        N = 2 * N + 1
    if not np.isfinite(tail) or tail > max(tail_tol, 1e-6):
        raise SeriesAccuracyError(f"the series coefficients are not resolved in x0 (trigonometric tail {tail:.3g} with "
                                  f"{N} phases, max_phases = {max_phases}); raise max_phases or loosen tail_tol")
    t_check = t + 0.5 * T / N
    res = _order_residuals(problem, basis, taylor, interp, degree, t_check[:: max(1, N // 33)])
    cert = SeriesCertificate(res, tuple(periodicity), tail, N, int(quadrature_points), mult, tuple(radii),
                             time.perf_counter() - t_start)
    exps = tuple(basis.exponents_by_degree[j] for j in range(2, degree + 1))
    return SeriesSolution(int(degree), tuple(coeffs), exps, t, T, riccati, cert, problem, interp)


def _coefficient_tail(interp: PeriodicInterpolant, basis: MonomialBasis, degree: int) -> float:
    """Largest trigonometric tail ratio over the degrees ``3..d``: the top quarter of harmonics relative to the
    degree's own size; degrees whose size is below ``1e-6`` times that of ``P`` (e.g. ``V_j = 0``) are skipped."""
    out = 0.0
    K = interp.modes
    q = max(1, K // 4)
    floor = 0.0
    for j in range(2, degree + 1):
        sj = basis.slice(j)
        a, b = interp.cos_coeffs[:, sj], interp.sin_coeffs[:, sj]
        amp = np.sqrt(np.sum(a[1:] ** 2, axis=1) + np.sum(b ** 2, axis=1))
        scale = max(float(np.max(np.abs(a[0]))), float(amp.max()))
        if j == 2:
            floor = 1e-6 * scale
            continue
        if scale > floor:  # a degree that vanishes (numerically) is not resolved, it is zero
            out = max(out, float(amp[-q:].max() / scale))
    return out
