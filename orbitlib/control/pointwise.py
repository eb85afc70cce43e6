"""Exact derivatives of a pointwise collocation NLP, assembled from one small function per point.

The trapezoidal and Hermite-Simpson transcriptions of :mod:`orbitlib.control.collocation` are *pointwise*: with
``z_p = (s_p, u_p)`` the variables at a point ``p`` (a knot or a midpoint), their defects and cost are

``g(w) = A w + B vec(F(z_1), ..., F(z_P))``,   ``J(w) = sum_p a_p L(z_p) + c V(s_T)``,

``A`` and ``B`` constant sparse matrices, ``F = f + g u`` the plant's right-hand side, ``L`` the running cost and
``V`` the terminal cost with the weight ``c`` (an NLP parameter). So ``dg/dw = A + B blockdiag(dF/dz_p) S``, ``S`` the
selection of the ``z_p`` from ``w``, and the Hessian of the Lagrangian ``sigma J + lambda^T g`` is
``S^T blockdiag(hess(sigma a_p L + mu_p^T F)(z_p)) S + sigma c hess V``, ``mu = B^T lambda``. Each block comes from
one function of the ``n + m`` variables of a point, mapped over the points; where its entries go in the large
matrices is a fixed index map, computed here once (:func:`pointwise_derivatives`).

CasADi's ``nlpsol`` would instead differentiate the whole NLP, expanded to scalar expressions: for the paper's plants
0.3-1.3 s at 1000 knots (Hermite-Simpson: 8000 variables), built once per process for each transcription; the
pointwise derivatives are built in 0.04-0.11 s, and for the cart-pole's Hale-frame plant (11,000 instructions per
right-hand side, mapped point by point) in 0.2 s against 0.8 s at 300 knots. They give the same values to rounding
(tests/control/test_pointwise.py compares them with CasADi's own derivatives).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.sparse as sparse

__all__ = ["PointwiseNLP", "pointwise_derivatives"]


@dataclass(frozen=True)
class PointwiseNLP:
    """The linear structure of a pointwise transcription (module docstring).

    Attributes
    ----------
    index : numpy.ndarray
        ``(n + m, P)`` integers: column ``p`` lists the variables of ``z_p`` in ``w``, the state first.
    A : scipy.sparse.csc_matrix
        ``(ng, nw)``: the defects' linear part.
    B : scipy.sparse.csc_matrix
        ``(ng, n P)``: the defects' coefficients of ``vec(F(z_1), ..., F(z_P))``.
    a : numpy.ndarray
        ``(P,)``: the quadrature weights of the running cost.
    terminal : numpy.ndarray
        ``(n,)`` integers: the variables of the final state ``s_T``.
    """

    index: np.ndarray
    A: sparse.csc_matrix
    B: sparse.csc_matrix
    a: np.ndarray
    terminal: np.ndarray


def _dm(M) -> ca.DM:
    """A scipy sparse matrix as a CasADi DM with the same sparsity."""
    M = sparse.csc_matrix(M)
    M.sort_indices()
    return ca.DM(ca.Sparsity(M.shape[0], M.shape[1], M.indptr.tolist(), M.indices.tolist()), M.data.tolist())


def _pattern(rows: np.ndarray, cols: np.ndarray, shape: tuple) -> tuple[ca.Sparsity, np.ndarray]:
    """The compressed-column sparsity of the entries ``(rows, cols)`` (repeats merged) and each entry's nonzero."""
    key, position = np.unique(cols.astype(np.int64) * shape[0] + rows, return_inverse=True)
    r, c = key % shape[0], key // shape[0]
    colptr = np.searchsorted(c, np.arange(shape[1] + 1))
    return ca.Sparsity(int(shape[0]), int(shape[1]), colptr.tolist(), r.tolist()), position


def _assembly(position: np.ndarray, source: np.ndarray, coefficient: np.ndarray, nnz: int, nvals: int) -> ca.DM:
    """The constant sparse matrix taking the values to the nonzeros: ``nz[position] += coefficient * v[source]``."""
    return _dm(sparse.csc_matrix((coefficient, (position, source)), shape=(nnz, nvals)))


#: Instructions per expanded call of a per-point function: CasADi's map costs about 70 ns per call, five times a small
#: model's arithmetic per point, so the points are taken in chunks, each one call of the function expanded over the
#: chunk; a chunk holds at most this many instructions (and 64 points), so that a big model (the cart-pole's Hale frame:
#: 76,000 in its point Hessian) is mapped point by point instead of expanded (7 s and 4.7 M instructions per chunk).
CHUNK_INSTRUCTIONS = 20000
CHUNK_POINTS = 64


def _over_points(fn: ca.Function, P: int):
    """``fn`` (one point: inputs of one column each) applied to inputs of ``P`` columns, in chunks of up to
    :data:`CHUNK_POINTS` points and :data:`CHUNK_INSTRUCTIONS` instructions (one expanded function per chunk size;
    a map of ``fn`` itself where one point is already that big)."""
    chunk = min(CHUNK_POINTS, CHUNK_INSTRUCTIONS // max(1, fn.n_instructions()))
    if chunk <= 1:
        return fn.map(P)
    q, r = divmod(P, chunk)
    parts = [(fn.map(chunk).expand().map(q), 0, q * chunk)] if q else []
    if r:
        parts.append((fn.map(r).expand(), q * chunk, P))

    def apply(*args):
        outs = [mapped(*[a[:, i0:i1] for a in args]) for mapped, i0, i1 in parts]
        return outs[0] if len(outs) == 1 else ca.horzcat(*outs)
    return apply


def _triplet(expr) -> tuple[np.ndarray, np.ndarray]:
    """The rows and columns of the structural nonzeros of ``expr``, in the order of :func:`_nonzeros`."""
    rows, cols = expr.sparsity().get_triplet()
    return np.asarray(rows, dtype=int), np.asarray(cols, dtype=int)


def _nonzeros(expr) -> ca.SX:
    """The structural nonzeros of ``expr`` as a column."""
    return ca.vertcat(*expr.nonzeros()) if expr.nnz() else ca.SX(0, 1)


def pointwise_derivatives(structure: PointwiseNLP, f: ca.Function, L: ca.Function, V: ca.Function | None) -> tuple:
    """The NLP and IPOPT's derivative functions of a pointwise transcription (module docstring).

    Parameters
    ----------
    structure : PointwiseNLP
        Where the points' variables are and the linear parts of the defects and the cost.
    f, L : casadi.Function
        ``(s, u) -> F(s, u)`` (``n`` values) and ``(s, u) -> L(s, u)`` (one value).
    V : casadi.Function or None
        ``s -> V(s)``, the terminal cost (weighted by the NLP's parameter), or None.

    Returns
    -------
    tuple
        ``(nlp, derivatives, J)``: ``{"x", "p", "f", "g"}`` for ``nlpsol``, ``{"grad_f", "jac_g", "hess_lag"}`` for
        its options and the function ``w -> (running cost, V(s_T))``.
    """
    index, A, B, a = structure.index, sparse.csc_matrix(structure.A), sparse.csc_matrix(structure.B), structure.a
    d, P = index.shape
    n = f.size1_out(0)
    ng, nw = A.shape
    w, c = ca.MX.sym("w", nw), ca.MX.sym("c")
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", ng)
    Z = ca.reshape(w[index.ravel(order="F").tolist()], d, P)
    z, ap, mu = ca.SX.sym("z", d), ca.SX.sym("a"), ca.SX.sym("mu", n)
    Fz, Lz = f(z[:n], z[n:]), L(z[:n], z[n:])
    running = ca.mtimes(_over_points(ca.Function("L", [z], [Lz]), P)(Z), ca.DM(a))
    sT = w[structure.terminal.tolist()]
    term = V(sT) if V is not None else ca.MX(0)
    g = ca.mtimes(_dm(A), w) + ca.mtimes(_dm(B), ca.vec(_over_points(ca.Function("F", [z], [Fz]), P)(Z)))

    dF, dL = ca.jacobian(Fz, z), ca.gradient(Lz, z)
    HL = ca.hessian(ap * Lz + ca.dot(mu, Fz), z)[0]
    sym = ca.SX.sym("s", n)
    Vs = V(sym) if V is not None else ca.SX(0)
    dV, HV = ca.gradient(Vs, sym), ca.hessian(Vs, sym)[0]
    term_nz = ca.Function("terminal_derivatives", [sym], [_nonzeros(dV), _nonzeros(HV)])
    dVv, HVv = term_nz(sT)

    # the constraint Jacobian: A's entries, then B's column (n p + i) times entry (i, j) of point p's dF/dz
    r, col = _triplet(dF)
    q = (np.arange(P)[:, None] * n + r[None, :]).ravel()
    cols = index[col].T.ravel()
    start, count = B.indptr[q], np.diff(B.indptr)[q]
    ragged = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count) + np.repeat(start, count)
    A_coo = A.tocoo()
    rows_all = np.r_[A_coo.row, B.indices[ragged]]
    cols_all = np.r_[A_coo.col, np.repeat(cols, count)]
    sp_jac, pos = _pattern(rows_all, cols_all, (ng, nw))
    nA = A_coo.nnz
    c0 = np.bincount(pos[:nA], weights=A_coo.data, minlength=sp_jac.nnz())
    M_jac = _assembly(pos[nA:], np.repeat(np.arange(q.size), count), B.data[ragged], sp_jac.nnz(), q.size)
    jac_vals = ca.vec(_over_points(ca.Function("point_jacobian", [z], [_nonzeros(dF)]), P)(Z))
    jac = ca.sparsity_cast(ca.DM(c0) + ca.mtimes(M_jac, jac_vals), sp_jac)

    # the objective's gradient: a_p dL/dz_p at the points' variables, c dV/ds at s_T
    rg, rv = _triplet(dL)[0], _triplet(dV)[0]
    g_rows = np.r_[index[rg].T.ravel(), structure.terminal[rv]]
    M_grad = _assembly(g_rows, np.arange(g_rows.size), np.ones(g_rows.size), nw, g_rows.size)
    grad_vals = ca.vertcat(ca.vec(_over_points(ca.Function("point_gradient", [z, ap], [_nonzeros(ap * dL)]), P)(
        Z, ca.DM(a).T)), c * dVv)
    grad = ca.densify(ca.mtimes(M_grad, grad_vals))

    # the Lagrangian's Hessian (upper triangle): each point's block, then the terminal cost's
    (hr, hc), (vr, vc) = _triplet(HL), _triplet(HV)
    h_rows = np.r_[index[hr].T.ravel(), structure.terminal[vr]]
    h_cols = np.r_[index[hc].T.ravel(), structure.terminal[vc]]
    upper = h_rows <= h_cols
    sp_hess, pos_h = _pattern(h_rows[upper], h_cols[upper], (nw, nw))
    M_hess = _assembly(pos_h, np.flatnonzero(upper), np.ones(int(upper.sum())), sp_hess.nnz(), h_rows.size)
    mu_p = ca.reshape(ca.mtimes(_dm(B.T), lam_g), n, P)
    hess_vals = ca.vertcat(ca.vec(_over_points(ca.Function("point_hessian", [z, ap, mu], [_nonzeros(HL)]), P)(
        Z, lam_f * ca.DM(a).T, mu_p)), lam_f * c * HVv)
    hess = ca.sparsity_cast(ca.mtimes(M_hess, hess_vals), sp_hess)

    objective = running + c * term
    derivatives = {"grad_f": ca.Function("grad_f", [w, c], [objective, grad]),
                   "jac_g": ca.Function("jac_g", [w, c], [g, jac]),
                   "hess_lag": ca.Function("hess_lag", [w, c, lam_f, lam_g], [hess])}
    return {"x": w, "p": c, "f": objective, "g": g}, derivatives, ca.Function("J", [w], [running, term])
