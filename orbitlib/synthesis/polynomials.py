"""Truncated polynomial algebra over a graded monomial basis: the coefficients of the periodic power series of the
HJE (:mod:`orbitlib.synthesis.series`) are arrays over :class:`MonomialBasis`, with products, derivatives,
compositions with linear maps and evaluation done on those arrays (leading axes, e.g. phase samples, broadcast).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache
from itertools import combinations_with_replacement
from math import comb, factorial

import casadi as ca
import numpy as np
import scipy.sparse as sps

__all__ = ["MonomialBasis", "monomial_basis", "monomial_count"]


def monomial_count(variables: int, degree: int) -> int:
    """Number of monomials of exactly ``degree`` in ``variables`` variables, ``binom(variables - 1 + degree, degree)``.

    Parameters
    ----------
    variables : int
        Number of variables.
    degree : int
        The degree.

    Returns
    -------
    int
        The count.
    """
    return comb(variables - 1 + degree, degree)


# --------------------------------------------------------------------------------------------------------------
# monomial bookkeeping and truncated polynomial arithmetic (coefficients over a graded monomial basis)
# --------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class MonomialBasis:
    """Graded basis ``xa^alpha``, ``0 <= |alpha| <= degree``, in ``k`` variables (graded lexicographic order).

    A polynomial is an array ``(..., size)`` of coefficients; leading axes (phase samples) broadcast. ``exponents``
    has shape ``(size, k)``; ``offsets[j]:offsets[j+1]`` are the monomials of degree ``j``.

    Attributes
    ----------
    k : int
        Number of variables (``n - 1``).
    degree : int
        Highest degree.
    """

    k: int
    degree: int

    @cached_property
    def _tables(self):
        k, D = self.k, self.degree
        exps = [np.array([np.bincount(c, minlength=k) for c in combinations_with_replacement(range(k), j)],
                         dtype=np.int64).reshape(-1, k) for j in range(D + 1)]
        return exps

    @property
    def exponents_by_degree(self) -> list[np.ndarray]:
        """Exponent arrays per degree ``j`` (shape ``(binom(k-1+j, j), k)``)."""
        return self._tables

    @cached_property
    def exponents(self) -> np.ndarray:
        """All exponents, shape ``(size, k)``."""
        return np.vstack(self._tables)

    @cached_property
    def offsets(self) -> np.ndarray:
        """Start index of each degree (length ``degree + 2``)."""
        return np.r_[0, np.cumsum([len(e) for e in self._tables])]

    @property
    def size(self) -> int:
        """Number of monomials of degree ``<= degree``."""
        return int(self.offsets[-1])

    def slice(self, j: int) -> slice:
        """Index range of the degree-``j`` monomials.

        Parameters
        ----------
        j : int
            A degree ``0 <= j <= degree``.

        Returns
        -------
        slice
            ``offsets[j]:offsets[j+1]``.
        """
        return slice(int(self.offsets[j]), int(self.offsets[j + 1]))

    @cached_property
    def _codes(self) -> tuple[np.ndarray, np.ndarray]:
        base = (self.degree + 1) ** np.arange(self.k)
        codes = self.exponents @ base
        order = np.argsort(codes)
        return codes[order], order

    def index_of(self, exps: np.ndarray) -> np.ndarray:
        """Global indices of exponent vectors (last axis ``k``); all must have degree ``<= degree``.

        Parameters
        ----------
        exps : numpy.ndarray
            Exponent vectors, shape ``(..., k)``.

        Returns
        -------
        numpy.ndarray
            Their indices in the basis, shape ``(...)``.
        """
        base = (self.degree + 1) ** np.arange(self.k)
        codes, order = self._codes
        c = np.asarray(exps) @ base
        pos = np.searchsorted(codes, c)
        return order[pos]

    @cached_property
    def degrees(self) -> np.ndarray:
        """Degree of every basis monomial."""
        return self.exponents.sum(axis=1)

    @cached_property
    def _product(self):
        """Pairs ``(a, b)`` with ``deg a + deg b <= degree``, sorted by the product's degree, and the sparse matrices
        ``S_j`` (pairs of product degree ``<= j`` -> basis) used by :meth:`mul`."""
        D = self.degree
        rows, cols, outs, deg = [], [], [], []
        for s in range(D + 1):
            for da in range(s + 1):
                db = s - da
                ea, eb = self._tables[da], self._tables[db]
                ia = np.arange(len(ea)) + self.offsets[da]
                ib = np.arange(len(eb)) + self.offsets[db]
                A, B = np.meshgrid(ia, ib, indexing="ij")
                E = ea[:, None, :] + eb[None, :, :]
                rows.append(A.ravel())
                cols.append(B.ravel())
                outs.append(self.index_of(E.reshape(-1, self.k)))
                deg.append(np.full(A.size, s))
        rows, cols, outs, deg = (np.concatenate(v) for v in (rows, cols, outs, deg))
        counts = np.searchsorted(deg, np.arange(D + 1), side="right")
        mats = [sps.csr_matrix((np.ones(c), (np.arange(c), outs[:c])), shape=(c, self.size)) for c in counts]
        return rows, cols, counts, mats

    def mul(self, a: np.ndarray, b: np.ndarray, upto: int | None = None) -> np.ndarray:
        """Product truncated at degree ``upto`` (default ``degree``); leading axes broadcast.

        Parameters
        ----------
        a, b : numpy.ndarray
            Coefficient arrays, shape ``(..., size)``.
        upto : int or None, optional
            Truncation degree (None: ``degree``).

        Returns
        -------
        numpy.ndarray
            The coefficients of ``a b``, shape ``(..., size)``.
        """
        upto = self.degree if upto is None else min(int(upto), self.degree)
        rows, cols, counts, mats = self._product
        c = counts[upto]
        a, b = np.broadcast_arrays(a, b)
        lead = a.shape[:-1]
        prod = (a[..., rows[:c]] * b[..., cols[:c]]).reshape(-1, c)
        out = (mats[upto].T @ prod.T).T
        return np.asarray(out).reshape(*lead, self.size)

    @cached_property
    def _derivative(self):
        tabs = []
        E = self.exponents
        for v in range(self.k):
            src = np.flatnonzero(E[:, v] > 0)
            e = E[src].copy()
            e[:, v] -= 1
            tabs.append((src, self.index_of(e), E[src, v].astype(float)))
        return tabs

    def diff(self, a: np.ndarray, var: int) -> np.ndarray:
        """``d a / d xa_var``.

        Parameters
        ----------
        a : numpy.ndarray
            Coefficient array, shape ``(..., size)``.
        var : int
            Index of the variable, ``0 <= var < k``.

        Returns
        -------
        numpy.ndarray
            The coefficients of the derivative, shape ``(..., size)``.
        """
        src, dst, fac = self._derivative[var]
        out = np.zeros_like(a)
        out[..., dst] = a[..., src] * fac
        return out

    def _powers(self, xa: np.ndarray) -> np.ndarray:
        """``xa_l^e`` for ``e = 0..degree``, shape ``(B, k, degree + 1)``."""
        return np.asarray(xa, dtype=float)[..., :, None] ** np.arange(self.degree + 1)

    def monomials(self, xa: np.ndarray) -> np.ndarray:
        """``xa^alpha`` for all basis monomials.

        Parameters
        ----------
        xa : numpy.ndarray
            Points, shape ``(B, k)``.

        Returns
        -------
        numpy.ndarray
            Shape ``(B, size)``.
        """
        pw = self._powers(np.atleast_2d(xa))
        return np.prod(pw[:, np.arange(self.k)[None, :], self.exponents], axis=-1)

    def monomials_and_gradients(self, xa: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``xa^alpha`` (``(B, size)``) and ``d xa^alpha / d xa_l`` (``(B, k, size)``) in one pass.

        Parameters
        ----------
        xa : numpy.ndarray
            Points, shape ``(B, k)``.

        Returns
        -------
        tuple of numpy.ndarray
            The monomials and their gradients.
        """
        pw = self._powers(np.atleast_2d(xa))
        E = self.exponents
        cols = np.arange(self.k)[None, :]
        fac = pw[:, cols, E]                                   # (B, size, k)
        mon = np.prod(fac, axis=-1)
        grads = np.empty((fac.shape[0], self.k, self.size))
        for v in range(self.k):
            dl = fac.copy()
            dl[:, :, v] = E[:, v] * pw[:, v, np.maximum(E[:, v] - 1, 0)]
            grads[:, v] = np.prod(dl, axis=-1)
        return mon, grads

    def monomial_gradients(self, xa: np.ndarray) -> np.ndarray:
        """``d xa^alpha / d xa_l``, shape ``(B, k, size)``.

        Parameters
        ----------
        xa : numpy.ndarray
            Points, shape ``(B, k)``.

        Returns
        -------
        numpy.ndarray
            The gradients of the monomials.
        """
        return self.monomials_and_gradients(xa)[1]

    def casadi_monomials(self, xa) -> ca.SX:
        """The basis monomials of the CasADi column ``xa`` (built by one multiplication each).

        Parameters
        ----------
        xa : casadi.SX
            Column of ``k`` symbols.

        Returns
        -------
        casadi.SX
            The ``size`` monomials as a column.
        """
        vals = [ca.SX(1.0)]
        for j in range(1, self.degree + 1):
            for e in self._tables[j]:
                v = int(np.flatnonzero(e)[0])
                parent = e.copy()
                parent[v] -= 1
                vals.append(vals[int(self.index_of(parent[None])[0])] * xa[v])
        return ca.vertcat(*vals)

    @lru_cache(maxsize=None)
    def _induced_tables(self, j: int):
        """For degree ``j``: the first variable ``l`` of each monomial, the local index of ``alpha - e_l`` in degree
        ``j - 1``, and for each variable ``m`` the local index of ``beta + e_m`` (``beta`` of degree ``j - 1``)."""
        Ej, Ep = self._tables[j], self._tables[j - 1]
        first = np.argmax(Ej > 0, axis=1)
        parent = Ej.copy()
        parent[np.arange(len(Ej)), first] -= 1
        loc = lambda E, d: self.index_of(E) - self.offsets[d]  # noqa: E731
        shift = []
        for m in range(self.k):
            e = Ep.copy()
            e[:, m] += 1
            shift.append(loc(e, j))
        return first, loc(parent, j - 1), shift

    def induced(self, Phi: np.ndarray, j: int) -> np.ndarray:
        """Matrices ``C_j(Phi)`` of ``V(xa) -> V(Phi xa)`` on degree-``j`` coefficients.

        ``C[b, beta, alpha]`` is the coefficient of ``xa^beta`` in ``(Phi_b xa)^alpha``. ``C_j(Phi1 Phi2) = C_j(Phi2)
        C_j(Phi1)``; the eigenvalues of ``C_j(Phi)`` are the products ``mu^alpha`` of ``j`` eigenvalues of ``Phi``.

        Parameters
        ----------
        Phi : numpy.ndarray
            Linear maps, shape ``(B, k, k)``.
        j : int
            The degree.

        Returns
        -------
        numpy.ndarray
            Shape ``(B, M_j, M_j)`` with ``M_j`` the number of degree-``j`` monomials.
        """
        Phi = np.asarray(Phi, dtype=float)
        B = Phi.shape[0]
        if j == 0:
            return np.ones((B, 1, 1))
        Y = Phi.copy()  # degree 1: Y[b, alpha = e_l, beta = e_m] = Phi[b, l, m]
        for a in range(2, j + 1):
            first, parent, shift = self._induced_tables(a)
            Yp = Y[:, parent, :]  # (B, M_a, M_{a-1})
            Yn = np.zeros((B, len(first), len(self._tables[a])))
            for m in range(self.k):
                Yn[:, :, shift[m]] += Phi[:, first, m][:, :, None] * Yp
            Y = Yn
        return np.swapaxes(Y, 1, 2)

    @lru_cache(maxsize=None)
    def _tensor_tables(self, j: int):
        """Symmetric-tensor form of degree ``j``: for each of the ``k^j`` multi-indices the local monomial index, the
        multinomial coefficients ``j! / alpha!`` and one (sorted) multi-index per monomial."""
        k = self.k
        flat = np.indices((k,) * j).reshape(j, -1).T                       # (k^j, j)
        E = np.zeros((flat.shape[0], k), dtype=np.int64)
        for pos in range(j):
            np.add.at(E, (np.arange(flat.shape[0]), flat[:, pos]), 1)
        idx = self.index_of(E) - self.offsets[j]
        Ej = self._tables[j]
        multin = np.array([factorial(j) / np.prod([factorial(int(v)) for v in e]) for e in Ej])
        canon = np.array([np.ravel_multi_index(tuple(np.repeat(np.arange(k), e)), (k,) * j) for e in Ej]
                         if j > 0 else [0], dtype=np.int64)
        return idx, multin, canon

    def compose(self, Phi: np.ndarray, coeffs: np.ndarray, j: int) -> np.ndarray:
        """Coefficients of ``xi -> r_b(Phi_b xi)``: ``C_j(Phi_b) r_b`` without forming ``C_j``.

        Through the symmetric tensor of ``r`` (Kronecker form, as in Al'brekht's method in Kronecker products): ``j``
        mode products with ``Phi^T``, ``O(j k^(j+1))`` per polynomial, then back to monomial coefficients.

        Parameters
        ----------
        Phi : numpy.ndarray
            Linear maps, shape ``(B, k, k)``.
        coeffs : numpy.ndarray
            Degree-``j`` coefficient vectors ``r_b``, shape ``(B, M_j)``.
        j : int
            The degree.

        Returns
        -------
        numpy.ndarray
            The composed coefficients, shape ``(B, M_j)``.
        """
        Phi = np.asarray(Phi, dtype=float)
        coeffs = np.asarray(coeffs, dtype=float)
        B, k = Phi.shape[0], self.k
        if j == 0:
            return coeffs.copy()
        idx, multin, canon = self._tensor_tables(j)
        T = (coeffs / multin)[:, idx]                                        # (B, k^j), symmetric
        PhT = np.swapaxes(Phi, 1, 2)
        for _ in range(j):  # contract the leading index with Phi, move the new index to the end
            T = np.matmul(PhT, T.reshape(B, k, -1))
            T = np.swapaxes(T, 1, 2).reshape(B, -1)
        return T[:, canon] * multin


@lru_cache(maxsize=None)
def monomial_basis(k: int, degree: int) -> MonomialBasis:
    """The :class:`MonomialBasis` in ``k`` variables up to ``degree``, built once per process.

    Parameters
    ----------
    k : int
        Number of variables.
    degree : int
        Largest degree.

    Returns
    -------
    MonomialBasis
        The basis (shared: it is immutable).
    """
    return MonomialBasis(k, degree)
