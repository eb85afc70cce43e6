"""The lamination L (Proposition 5.4) by a generalised stable manifold method, and the HJE solution V on it.

``L = union over x0 of L(x0)``, ``L(x0) = W^ss(x0, 0)``: the states whose Hamiltonian trajectory converges to the
trajectory ``(x0 + t, 0)`` on Gamma_0. Near Gamma_0 the fibre ``L(x0)`` is tangent to ``N^s`` (Theorem B.1), so
points ``q(theta, v) = (theta, 0) + eps B_s(theta) v`` (``v`` a unit vector in ``N^s``) lie on ``L`` up to
``O(eps^2)``; integrating ``X_H`` *backward* in time from them sweeps out ``L``, because the flow maps fibres to
fibres. ``L`` is parametrised by ``(theta, v, s)`` with ``s`` the backward time; along each trajectory the
cost-to-go is ``V = 1/2 xa^T P xa (start) + int_0^s L ds`` (``dV/dt = -L`` forward), so ``V`` is computed with
``L`` itself.

Checks returned with the result: ``H = 0`` on ``L``; the Lagrangian property ``omega|L = 0`` from the tangent
vectors of the parametrisation; ``dV = p dx`` along the parametrisation (``p = dV/dx``); projectability
``det dx/d(params) != 0``, whose first sign change along each trajectory bounds the computed region.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .continuation import invariant_circle
from .errors import OrbitlibError
from .hamiltonian import HamiltonianSystem
from .integrate import _options
from .nhim import nhim_splitting

__all__ = ["Lamination", "LaminationError", "compute_lamination"]


class LaminationError(OrbitlibError):
    """The lamination could not be computed or lost projectability before covering the requested region."""


def _dtheta(arr: np.ndarray, period: float) -> np.ndarray:
    """Periodic derivative along axis 0 by fourth-order central differences (NaN stays local)."""
    h = period / arr.shape[0]
    r = lambda m: np.roll(arr, -m, axis=0)  # noqa: E731
    return (8 * (r(1) - r(-1)) - (r(2) - r(-2))) / (12 * h)


@dataclass(frozen=True)
class Lamination:
    """Samples of ``L`` on the grid ``(theta_i, v_j, s_k)`` with the cost-to-go and the accuracy checks.

    Attributes
    ----------
    q:
        ``(N_theta, N_v, N_s, 2n)`` states ``(x, p)``; ``NaN`` after a trajectory stopped (blow-up or exit).
    V:
        ``(N_theta, N_v, N_s)`` cost-to-go along ``L``.
    valid:
        ``(N_theta, N_v, N_s)``: inside the computed region (before the first sample along the trajectory where an
        accuracy check fails or the projection's Jacobian changes sign).
    max_H, max_omega, max_dV_mismatch:
        ``max |H|`` on the valid samples; ``max |omega(Q_a, Q_b)| / (|Q_a| |Q_b|)`` over pairs of tangent vectors;
        ``max |dV/dtheta - p . dx/dtheta| / (|p| |dx/dtheta|)``.
    """

    hamiltonian: HamiltonianSystem = field(repr=False)
    theta: np.ndarray = field(repr=False)
    directions: np.ndarray = field(repr=False)
    s: np.ndarray = field(repr=False)
    q: np.ndarray = field(repr=False)
    V: np.ndarray = field(repr=False)
    valid: np.ndarray = field(repr=False)
    epsilon: float
    max_H: float
    max_omega: float
    max_dV_mismatch: float
    boundary_s: np.ndarray = field(repr=False)

    @property
    def n(self) -> int:
        """``n``."""
        return self.hamiltonian.n

    @property
    def period(self) -> float:
        """``T``."""
        return self.hamiltonian.period

    def samples(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x, p, V)`` of the valid samples as flat arrays."""
        m = self.valid
        q = self.q[m]
        return q[:, :self.n], q[:, self.n:], self.V[m]


def compute_lamination(ham: HamiltonianSystem, riccati, *, phases: int = 256, directions: int = 8,
                       s_max: float | None = None, radius: float = 1.0, s_samples: int = 241, epsilon: float = 1e-5,
                       xa_lower=None, xa_upper=None, rtol: float = 1e-10, tol: float = 1e-4) -> Lamination:
    """Sweep out ``L`` backward in time from the linear stable fibres ``N^s`` of Gamma_0 (Proposition 5.4).

    Parameters
    ----------
    riccati:
        The stabilizing PRE solution (the starting value ``V = 1/2 xa^T P xa``).
    phases:
        Number of base phases ``theta`` on Gamma_0 (equispaced over one period).
    directions:
        Number of unit directions ``v`` in ``N^s`` (``n = 2``: always the two of ``+-``; ``n = 3``: equispaced
        angles on the circle; larger ``n``: a deterministic spherical design).
    s_max, radius, s_samples:
        Backward time (default: long enough for the slowest stable direction to grow from ``epsilon`` to ``radius``,
        from the stable multipliers) and number of samples along each trajectory.
    xa_lower, xa_upper:
        Stop a trajectory once ``xa`` leaves this box (sequences of ``n - 1`` bounds, ``None`` for none), e.g. where
        the coordinates or the model are singular.
    tol:
        Accuracy that bounds the computed region: along each trajectory the region ends at the first sample where
        ``|H| > tol``, ``dV = p dx`` fails by more than ``tol`` (relative; this also catches an under-resolved
        sheet), or the projection's Jacobian changes sign (projectability lost).
    """
    n = ham.n
    k = n - 1
    T = ham.period
    sp = nhim_splitting(ham, invariant_circle(ham, 0.0), segments=phases)
    if s_max is None:
        slowest = float(np.max(np.abs(sp.multipliers_stable)))
        s_max = T * np.log(radius / epsilon) / max(-np.log(slowest), 1e-3)
    theta = sp.times[:-1]
    Bs = sp.T_s[:-1]  # (N_theta, 2n, k)
    if k == 1:
        dirs = np.array([[1.0], [-1.0]])
    elif k == 2:
        ang = np.linspace(0, 2 * np.pi, directions, endpoint=False)
        dirs = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    else:
        rng = np.random.default_rng(0)
        dirs = rng.normal(size=(directions, k))
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    s_samples = 1 + 4 * ((s_samples - 1 + 3) // 4)
    s_grid = np.linspace(0.0, s_max, s_samples)
    q = ca.SX.sym("q", 2 * n)
    Vs = ca.SX.sym("V")
    problem = ham.problem
    ub = ham.ubar_fn(q)
    Lexpr = 0.5 * ca.mtimes([q[1:n].T, problem.Q_expr(q[0]), q[1:n]]) + ca.mtimes([ub.T, ca.DM(problem.R), ub])
    ode = ca.vertcat(-ham.vector_field_fn(q), Lexpr)
    per = 4  # samples per integrator call: a trajectory that leaves the region stops within 4 samples
    chunks = (s_samples - 1) // per
    opts = dict(_options(rtol, rtol * 1e-2), max_num_steps=20000)
    integ = ca.integrator("backward", "cvodes", {"x": ca.vertcat(q, Vs), "ode": ode}, 0.0,
                          s_grid[1:per + 1], opts)
    Pt = riccati(theta)  # (N_theta, k, k)
    lo = np.full(k, -np.inf) if xa_lower is None else np.array([-np.inf if v is None else v for v in xa_lower], float)
    hi = np.full(k, np.inf) if xa_upper is None else np.array([np.inf if v is None else v for v in xa_upper], float)
    NQ = np.full((len(theta), len(dirs), s_samples, 2 * n), np.nan)
    NV = np.full((len(theta), len(dirs), s_samples), np.nan)
    for i in range(len(theta)):
        for j, v in enumerate(dirs):
            q0 = np.r_[theta[i], np.zeros(2 * n - 1)] + epsilon * (Bs[i] @ v)
            xa = q0[1:n]
            state = np.r_[q0, 0.5 * xa @ Pt[i] @ xa]
            NQ[i, j, 0], NV[i, j, 0] = state[:-1], state[-1]
            for c in range(chunks):
                try:
                    out = np.array(integ(x0=state)["xf"], dtype=float)
                except RuntimeError:
                    break
                if not np.all(np.isfinite(out)):
                    break
                sl = slice(1 + c * per, 1 + (c + 1) * per)
                NQ[i, j, sl], NV[i, j, sl] = out[:-1].T, out[-1]
                state = out[:, -1]
                outside = np.any((out[1:n].T < lo) | (out[1:n].T > hi), axis=1) | (np.max(np.abs(out), axis=0) > 1e8)
                if outside.any():
                    idx = 1 + c * per + int(np.argmax(outside))
                    NQ[i, j, idx:], NV[i, j, idx:] = np.nan, np.nan
                    break
    return _checks(ham, theta, dirs, s_grid, NQ, NV, epsilon, tol)


def _checks(ham, theta, dirs, s_grid, NQ, NV, epsilon, tol) -> Lamination:
    n = ham.n
    T = ham.period
    finite = np.all(np.isfinite(NQ), axis=-1)
    # tangent vectors: d/dtheta, d/ds = -X_H, d/dv (n >= 3: periodic in the direction angle). x0 - theta is
    # periodic in theta (L(theta + T) = L(theta) shifted by T in x0), so it is differentiated and 1 added back.
    per = NQ.copy()
    per[..., 0] -= theta[:, None, None]
    Qth = _dtheta(per, T)
    Qth[..., 0] += 1.0
    flat = NQ.reshape(-1, 2 * n)
    ok = np.all(np.isfinite(flat), axis=1)
    XH = np.full_like(flat, np.nan)
    if ok.any():
        XH[ok] = np.array(ham.vector_field_fn.map(int(ok.sum()))(flat[ok].T), dtype=float).T
    Qs = -XH.reshape(NQ.shape)
    tangents = [Qth, Qs]
    if n >= 3 and dirs.shape[1] == 2:
        Nd = len(dirs)
        dphi = 2 * np.pi / Nd
        Qphi = (np.roll(NQ, -1, axis=1) - np.roll(NQ, 1, axis=1)) / (2 * dphi)
        tangents.append(Qphi)
    # Jacobian determinant of the projection (x-components), sign changes bound the region
    Jx = np.stack([t[..., :n] for t in tangents[:n]], axis=-1) if len(tangents) >= n else None
    det = np.linalg.det(np.nan_to_num(Jx)) if Jx is not None else np.ones(finite.shape)
    # pointwise accuracy: |H| small and dV = p dx along theta (which also fails where theta under-resolves the sheet)
    flatq = NQ.reshape(-1, 2 * n)
    okq = np.all(np.isfinite(flatq), axis=1)
    Hv = np.full(flatq.shape[0], np.nan)
    if okq.any():
        Hv[okq] = np.array(ham.H_fn.map(int(okq.sum()))(flatq[okq].T), dtype=float).ravel()
    Hv = Hv.reshape(finite.shape)
    dV = _dtheta(NV, T)
    p_dx = np.sum(NQ[..., n:] * Qth[..., :n], -1)
    pnorm = np.linalg.norm(NQ[..., n:], axis=-1)
    mis = np.abs(dV - p_dx) / np.maximum(pnorm * np.linalg.norm(Qth[..., :n], axis=-1), 1e-300)
    Lscale = np.maximum(np.abs(NV), 1e-300)
    accurate = finite & (np.abs(Hv) <= tol * np.maximum(1.0, Lscale)) & ((mis <= tol) | (pnorm < 1e-8))
    valid = np.zeros_like(finite)
    boundary = np.full(finite.shape[:2], s_grid[-1])
    for i in range(finite.shape[0]):
        for j in range(finite.shape[1]):
            d = det[i, j]
            good = accurate[i, j]
            ref = np.sign(d[1]) if good[1] else 0.0
            stop = np.where(~good | (np.sign(d) != ref))[0]
            stop = stop[stop > 0]
            end = stop[0] if stop.size else len(s_grid)
            valid[i, j, :end] = True
            boundary[i, j] = s_grid[end - 1]
    max_H = float(np.nanmax(np.abs(Hv[valid]))) if valid.any() else np.nan
    # omega between tangent vectors
    def omega(a, b):
        return np.sum(a[..., :n] * b[..., n:], -1) - np.sum(a[..., n:] * b[..., :n], -1)

    om = 0.0
    for ia in range(len(tangents)):
        for ib in range(ia + 1, len(tangents)):
            a, b = tangents[ia], tangents[ib]
            w = np.abs(omega(a, b)) / np.maximum(np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1), 1e-300)
            om = max(om, float(np.nanmax(w[valid])) if valid.any() else np.nan)
    inner = valid.copy()
    inner[:, :, 0] = False  # the starting points carry the O(eps) error of the linear fibre
    max_dV = float(np.nanmax(mis[inner])) if inner.any() else np.nan
    return Lamination(ham, theta, dirs, s_grid, NQ, NV, valid, float(epsilon), max_H, om, max_dV, boundary)
