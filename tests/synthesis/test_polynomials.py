"""Truncated polynomial algebra over a graded monomial basis (orbitlib.synthesis.polynomials), against evaluation."""

from math import comb

import numpy as np

from orbitlib.synthesis.polynomials import MonomialBasis, monomial_basis, monomial_count


def test_monomial_arithmetic():
    """Truncated products, derivatives, the induced operator C_j(Phi) and its tensor form agree with evaluation."""
    rng = np.random.default_rng(0)
    for k in (1, 2, 3):
        b = MonomialBasis(k, 5)
        xa = rng.normal(size=(6, k))
        mon = b.monomials(xa)
        A, B = rng.normal(size=(2, 6, b.size))
        A[:, b.degrees > 2] = 0.0
        B[:, b.degrees > 3] = 0.0
        assert np.allclose((A * mon).sum(1) * (B * mon).sum(1), (b.mul(A, B) * mon).sum(1), atol=1e-12)
        mon2, grads = b.monomials_and_gradients(xa)
        assert np.allclose(mon2, mon)
        for v in range(k):
            assert np.allclose(grads[:, v] @ A[0], (mon * b.diff(A[0], v)).sum(1), atol=1e-12)
        for j in range(1, 5):
            Phi = rng.normal(size=(6, k, k))
            sj = b.slice(j)
            c = rng.normal(size=(6, sj.stop - sj.start))
            C = b.induced(Phi, j)
            assert np.allclose(np.einsum("bij,bj->bi", C, c), b.compose(Phi, c, j), atol=1e-12)
            xi = rng.normal(size=(6, k))
            lhs = (b.monomials(np.einsum("bij,bj->bi", Phi, xi))[:, sj] * c).sum(1)
            assert np.allclose(lhs, (b.monomials(xi)[:, sj] * b.compose(Phi, c, j)).sum(1), atol=1e-10)
            # C_j(Phi1 Phi2) = C_j(Phi2) C_j(Phi1); eigenvalues = products of j eigenvalues of Phi
            assert np.allclose(b.induced(Phi[:1] @ Phi[1:2], j)[0], C[1] @ C[0], atol=1e-9)
            assert np.isclose(np.abs(np.linalg.eigvals(C[0])).max(), np.abs(np.linalg.eigvals(Phi[0])).max() ** j)


def test_the_graded_basis_counts_and_orders_its_monomials():
    for k in (1, 2, 3, 4):
        b = MonomialBasis(k, 4)
        assert b.size == sum(monomial_count(k, d) for d in range(5)) == comb(k + 4, 4)
        assert np.all(np.diff(b.degrees) >= 0)  # graded: degree never decreases
        assert b.exponents.sum(axis=1).tolist() == b.degrees.tolist()
    assert monomial_basis(2, 3) is monomial_basis(2, 3)  # built once, shared
