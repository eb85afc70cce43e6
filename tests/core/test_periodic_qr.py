"""Eigenvalues of products of matrices (orbitlib.core.periodic_qr): the three routes against products whose spectrum is
known by construction, against each other, and their failure paths."""

import warnings

import numpy as np
import pytest
import scipy.linalg as sla
from hypothesis import given, settings, strategies as st

from orbitlib.core import periodic_qr as pq
from orbitlib.core.floquet import _largest_angle
from orbitlib.errors import MultiplierAccuracyError


def _product_with_spectrum(rng, spectrum, N: int, coupling: float = 0.5) -> np.ndarray:
    """``N`` factors ``Q_{j+1} B_j Q_j^T`` (``Q_N = Q_0``) whose product is similar to ``prod B_j``: block upper
    triangular, with diagonal blocks whose products are the eigenvalues of ``spectrum`` (``(log modulus, angle)``;
    an angle in ``(0, pi)`` is a complex pair, 0 or pi a real multiplier) and random couplings above them."""
    sizes = [2 if 0 < a < np.pi else 1 for _, a in spectrum]
    d = sum(sizes)
    Qs = [np.linalg.qr(rng.normal(size=(d, d)))[0] for _ in range(N)]
    Qs.append(Qs[0])
    F = []
    for j in range(N):
        B = np.triu(coupling * rng.normal(size=(d, d)), 1)
        i = 0
        for (lm, a), s in zip(spectrum, sizes):
            r = np.exp(lm / N)
            if s == 2:
                c, sn = np.cos(a / N), np.sin(a / N)
                B[i:i + 2, i:i + 2] = r * np.array([[c, -sn], [sn, c]])
                B[i + 1, i] = r * sn  # the block's lower entry (np.triu left it zero)
            else:
                B[i, i] = -r if (a == np.pi and j == 0) else r
            i += s
        F.append(Qs[j + 1] @ B @ Qs[j].T)
    return np.stack(F)


def _expected(spectrum) -> list[tuple[float, float]]:
    out = []
    for lm, a in spectrum:
        out += [(lm, a), (lm, -a)] if 0 < a < np.pi else [(lm, a)]
    return out


def _assert_spectrum(sp, spectrum, tol):
    """Every expected eigenvalue (log modulus, angle) matched by a distinct computed one within ``tol``."""
    got = list(zip(sp.log_modulus, sp.angle))
    assert len(got) == len(_expected(spectrum))
    for lm, a in _expected(spectrum):
        dist = [abs(g - lm) / max(1.0, abs(lm)) + abs(np.angle(np.exp(1j * (h - a)))) for g, h in got]
        j = int(np.argmin(dist))
        assert dist[j] < tol, (lm, a, got[j], sp.method)
        got.pop(j)


@st.composite
def spectra(draw):
    """Up to 6 real multipliers and complex pairs, log-moduli in [-60, 60] at least 0.05 apart (closer ones are as
    ill-conditioned as a Jordan block, whatever the method)."""
    count = draw(st.integers(1, 6))
    logs = draw(st.lists(st.floats(-60, 60), min_size=count, max_size=count,
                         unique_by=lambda v: round(v / 0.1)))
    logs = sorted(logs)
    if any(b - a < 0.05 for a, b in zip(logs, logs[1:])):
        logs = [i * 0.7 - 2.0 for i in range(count)]
    kinds = draw(st.lists(st.sampled_from([0.0, np.pi, 1.0, 2.5]), min_size=count, max_size=count))
    return list(zip(logs, kinds))


@settings(max_examples=60, deadline=None)
@given(spectra(), st.integers(1, 40), st.integers(0, 2 ** 16))
def test_every_route_finds_the_constructed_multipliers(spectrum, N, seed):
    """The default route (formed product, else SLICOT's periodic Schur form) and the orthogonal iteration both return
    the constructed log-moduli and angles, with the determinant certificate at rounding level. Each factor spans at
    most ``e^4`` (a factor spanning more carries its own rounding, ``eps |Phi_j|``, into its small multipliers: no
    method over the factors can undo that)."""
    spread = max(lm for lm, _ in spectrum) - min(lm for lm, _ in spectrum)
    N = max(N, int(np.ceil(spread / 4.0)))
    F = _product_with_spectrum(np.random.default_rng(seed), spectrum, N)
    auto = pq.product_eigenvalues(F)
    iterated = pq.product_eigenvalues(F, method="iteration")
    if spread > np.log(1e4) + 10:  # beyond the formed product's reach whatever the couplings
        assert auto.method in ("periodic Schur", "orthogonal iteration")  # the latter where SLICOT's form is refused
        assert iterated.method == "orthogonal iteration"
    if auto.method == "formed product":
        assert iterated.method == "formed product"  # both take it where it suffices
    for sp in (auto, iterated):
        _assert_spectrum(sp, spectrum, 1e-9)
        assert sp.determinant_error < 1e-11
        assert np.all(np.diff(sp.log_modulus) <= 0)


def test_periodic_schur_keeps_a_small_multiplier_beside_a_large_one():
    """SLICOT's own eigenvalue output (MB03WD, job 'E') loses the 4.3e-13 beside 2.3e12 (-7.6e-6, or 0, by the
    rounding path); read off the diagonals of the Schur factors, as here, it is kept to rounding."""
    import slycot

    spectrum = [(np.log(2.3e12), 0.0), (np.log(4.3e-13), 0.0)]
    F = _product_with_spectrum(np.random.default_rng(3), spectrum, 64)
    sp = pq.periodic_schur_spectrum(F)
    assert sp.method == "periodic Schur" and sp.blocks == (1, 1)
    assert np.allclose(sp.log_modulus, [lm for lm, _ in spectrum], rtol=0, atol=1e-11)
    A = np.array(F[::-1].transpose(1, 2, 0), order="F")
    H, _ = slycot.mb03vd(2, 1, 2, A)
    _, _, W = slycot.mb03wd("E", "N", 2, 1, 2, 1, 2, H, np.zeros_like(H))
    # the eigenvalue output the spectrum does not use: -7.6e-6 here, 0 on OpenBLAS's generic kernels; lost either way
    assert not 0.5 < np.min(np.abs(W)) / 4.3e-13 < 2.0


def test_an_early_deflation_of_slicot_is_caught_and_the_iteration_runs_instead():
    """On this product MB03WD sets a subdiagonal entry of T_1 to zero that is 2.7e-9 of its factor; the multiplier 1
    beside e^20 then comes out as e^(1.4e-9). The recomputed similarity shows it: periodic_schur_spectrum refuses the
    form, and product_eigenvalues returns the orthogonal iteration's multipliers, accurate to rounding."""
    spectrum = [(0.0, 0.0), (20.0, 0.0)]
    F = _product_with_spectrum(np.random.default_rng(5), spectrum, 7)
    with pytest.raises(MultiplierAccuracyError, match="SCHUR_RESIDUAL_LIMIT"):
        pq.periodic_schur_spectrum(F)
    sp = pq.product_eigenvalues(F)
    assert sp.method == "orthogonal iteration"
    assert np.allclose(sp.log_modulus, [20.0, 0.0], rtol=0, atol=1e-12)


@pytest.mark.parametrize("how", ["error", "warning"])
def test_a_slicot_failure_falls_back_to_the_orthogonal_iteration(monkeypatch, how):
    """MB03WD without convergence (slycot 0.7 raises SlycotError for its INFO > 0; a warning counts as a failure
    too): product_eigenvalues returns the orthogonal iteration's result, periodic_schur_spectrum a
    MultiplierAccuracyError naming the routine."""
    from slycot.exceptions import SlycotError, SlycotResultWarning

    def failing(*args, **kwargs):
        if how == "error":
            raise SlycotError("Caught unhandled nonzero INFO value 4", 4)
        warnings.warn(SlycotResultWarning("failed to compute all the eigenvalues", 0, 1))
        return None, None, None

    spectrum = [(30.0, 0.0), (1.0, 2.5), (-30.0, np.pi)]
    F = _product_with_spectrum(np.random.default_rng(5), spectrum, 20)
    assert pq.product_eigenvalues(F).method == "periodic Schur"
    monkeypatch.setattr(pq.slycot, "mb03wd", failing)
    sp = pq.product_eigenvalues(F)
    assert sp.method == "orthogonal iteration" and sp.sweeps > 0
    _assert_spectrum(sp, spectrum, 1e-9)
    with pytest.raises(MultiplierAccuracyError, match="MB03WD"):
        pq.periodic_schur_spectrum(F)


def test_a_start_with_a_bad_certificate_is_retried_from_the_identity(monkeypatch):
    """Where the iteration from the formed product's eigenvectors returns a determinant certificate above
    SCHUR_DETERMINANT_LIMIT, it runs again from the identity and the better result is returned; where the certificate
    is good, it runs once. (The failing start is simulated: the hard random products on which either start fails
    fail from one or the other at random under 1e-14 perturbations, so none makes a test that holds on every
    machine.)"""
    spectrum = [(30.0, 0.0), (1.0, 2.5), (-30.0, np.pi)]
    F = _product_with_spectrum(np.random.default_rng(5), spectrum, 20)
    original = pq._orthogonal_iteration
    calls = []

    def recorded(*a):
        calls.append(len(a) > 6 and a[6] is not None)
        return original(*a)

    monkeypatch.setattr(pq, "_orthogonal_iteration", recorded)
    _assert_spectrum(pq.product_eigenvalues(F, method="iteration"), spectrum, 1e-9)
    assert calls == [True]  # a good certificate: no second run

    def failing_from_the_start(*a):
        out = recorded(*a)
        return pq.ProductSpectrum(out.log_modulus + 1.0, out.angle, out.blocks, out.sweeps, 1e-2, out.method) \
            if calls[-1] else out

    calls.clear()
    monkeypatch.setattr(pq, "_orthogonal_iteration", failing_from_the_start)
    sp = pq.product_eigenvalues(F, method="iteration")
    assert calls == [True, False]  # from the eigenvectors, then from the identity
    _assert_spectrum(sp, spectrum, 1e-9)
    assert sp.determinant_error < 1e-11


def test_a_singular_factor_gives_a_zero_multiplier_and_no_certificate():
    """A factor of rank 1: the product's second multiplier is 0 (log -inf), the first the product's trace, and the
    determinant certificate is inf (nothing to compare), not NaN, without a warning."""
    F = np.stack([np.array([[2.0, 1.0], [0.0, 0.5]]), np.array([[1.0, 0.0], [0.0, 0.0]]), np.eye(2) * 3.0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sp = pq.product_eigenvalues(F)
    assert sp.log_modulus[1] == -np.inf and sp.determinant_error == np.inf
    assert sp.log_modulus[0] == pytest.approx(np.log(abs(np.trace(pq.ordered_product(F)))), rel=1e-14)


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="method"):
        pq.product_eigenvalues(np.eye(2)[None], method="slicot")
    with pytest.raises(ValueError, match="finite"):
        pq.periodic_schur_spectrum(np.full((3, 2, 2), np.nan))
    with pytest.raises(ValueError, match="finite"):
        pq.periodic_schur_spectrum(np.ones((3, 2, 3)))


@given(st.integers(1, 3000), st.integers(0, 2 ** 16))
def test_the_rescaled_product_is_the_product_without_overflow(N, seed):
    """``exp(log_scale) acc`` is the ordered product; 3000 factors of size 1e10 (1e30000 in all) stay finite."""
    rng = np.random.default_rng(seed)
    B = rng.normal(size=(N, 2, 2)) * 1e10
    acc, log_scale = pq._rescaled_product(B)
    assert np.all(np.isfinite(acc)) and np.isfinite(log_scale) and np.max(np.abs(acc)) == pytest.approx(1.0)
    if N <= 20:
        exact = pq.ordered_product(B)
        assert np.allclose(np.exp(log_scale) * acc, exact, rtol=1e-10, atol=1e-10 * np.max(np.abs(exact)))


@given(st.integers(2, 12), st.integers(0, 2 ** 16), st.floats(1e-12, 1.0))
def test_the_largest_angle_is_scipys_subspace_angle(d, seed, size):
    rng = np.random.default_rng(seed)
    k = int(rng.integers(1, d))
    S = np.linalg.qr(rng.normal(size=(d, k)))[0]
    S2 = np.linalg.qr(S + size * rng.normal(size=(d, k)))[0]
    ref = float(np.max(sla.subspace_angles(S, S2)))
    assert _largest_angle(S, S2) == pytest.approx(ref, rel=1e-6, abs=1e-14)


def test_the_iteration_keeps_its_groups_for_the_stable_subspace():
    """Moduli e^8, e^0.5 and e^-8 (beyond the formed product's margin) over 65 factors of 3 x 3: the orthogonal
    iteration finds them in a sweep or two (to the rounding the factors and the groups of condition number up to 1e4
    carry: 4.4e-13 on the small one's log, 1.8e-13 on OpenBLAS's generic kernels, up to 2.9e-12 under 1e-14
    perturbations of the factors, which move the spectrum by as much) and keeps its grouped factors; the stable
    subspace from them is the one computed without them."""
    from orbitlib.core.floquet import stable_subspace

    spectrum = [(8.0, 0.0), (0.5, 0.0), (-8.0, 0.0)]
    F = _product_with_spectrum(np.random.default_rng(5), spectrum, 65, coupling=2.0)
    sp = pq.product_eigenvalues(F, method="iteration")
    assert sp.method == "orthogonal iteration" and sp.sweeps <= 2 and sp.grouped is not None
    assert np.allclose(sp.log_modulus, [lm for lm, _ in spectrum], rtol=0, atol=2e-11)
    assert sp.determinant_error < 1e-12
    assert sp.grouped.shape[0] < F.shape[0]
    assert np.allclose(pq.ordered_product(sp.grouped), pq.ordered_product(F), rtol=1e-12, atol=1e-12 * np.exp(8))
    with_groups, without = stable_subspace(F, 1, spectrum=sp), stable_subspace(F, 1)
    assert _largest_angle(with_groups, without) < 1e-14
    M = pq.ordered_product(F)
    assert np.linalg.norm(M @ with_groups - with_groups * np.exp(-8.0)) < 1e-12 * np.linalg.norm(M)


@pytest.mark.parametrize("spectrum, scale, route", [
    ([(3.0, 0.0), (-3.0, 0.0)], 1.0, "formed product"),
    ([(8.0, 0.0), (-8.0, 0.0)], 1.0, "orthogonal iteration"),  # the compiled 2 x 2 iteration
    ([(8.0, 0.0), (0.0, 0.0), (-8.0, 0.0)], 1.0, "periodic Schur"),
    ([(8.0, 0.0), (-8.0, 0.0)], 1e10, None)])
def test_the_spectrum_keeps_the_formed_product_for_the_stable_subspace(monkeypatch, spectrum, scale, route):
    """The formed product ``M`` that product_eigenvalues takes comes with its spectrum on every route (the formed
    product's, the 2 x 2 iteration's, SLICOT's), bit for bit ordered_product(F), and None where it leaves the range
    of a double (65 factors scaled by 1e10: M of 1e650); stable_subspace starts from it instead of forming it again,
    and its basis is bit for bit the one it computes without it."""
    from orbitlib.core import floquet

    F = _product_with_spectrum(np.random.default_rng(len(spectrum)), spectrum, 65, coupling=2.0) * scale
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # the scaled product overflows
        sp = pq.product_eigenvalues(F)
        M = pq.ordered_product(F)
    if route is None:
        assert sp.product is None and not np.all(np.isfinite(M))
        return
    assert sp.method == route and sp.product is not None and np.array_equal(sp.product, M)
    assert not np.shares_memory(pq.product_eigenvalues(F[:1]).product, F)  # one factor: a copy, not a view (review)
    k = int(np.sum(sp.log_modulus < 0))
    calls = []
    original = floquet.ordered_product
    monkeypatch.setattr(floquet, "ordered_product", lambda *a: calls.append(a) or original(*a))
    reused = floquet.stable_subspace(F, k, spectrum=sp)
    assert calls == []
    assert np.array_equal(reused, floquet.stable_subspace(F, k, spectrum=pq.ProductSpectrum(
        sp.log_modulus, sp.angle, sp.blocks, sp.sweeps, sp.determinant_error, sp.method, sp.grouped)))
    assert len(calls) == 1


def test_groups_beyond_the_range_of_a_double_are_not_formed():
    """Three multipliers e^800, e^799, e^798 over 65 well-conditioned factors: every partial product is well
    conditioned, but the product of all overflows; group_factors then returns the factors as they are, and both
    routes find the moduli (before, the overflowed group ended the iteration with LinAlgError)."""
    spectrum = [(800.0, 0.0), (799.0, 0.0), (798.0, 0.0)]
    F = _product_with_spectrum(np.random.default_rng(3), spectrum, 65)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # the formed product overflows: not resolvable from it
        assert np.all(np.isfinite(pq.group_factors(F)))
        for method in ("auto", "iteration"):
            _assert_spectrum(pq.product_eigenvalues(F, method=method), spectrum, 1e-9)


def test_the_closed_form_two_by_two_condition_number_is_numpys():
    """The condition numbers group_factors tests its 2 x 2 partial products with, against numpy's SVD: from 1e-300 to
    1e300 in scale and up to cond 1e8 (beyond, both are far above any grouping bound); singular and non-finite
    matrices are inf."""
    rng = np.random.default_rng(11)
    F = rng.normal(size=(600, 2, 2)) * np.exp(rng.uniform(-690, 690, size=(600, 1, 1)))
    F[::5, 1] = F[::5, 0] * (1 + np.exp(rng.uniform(-15, -2, size=(120, 1))))  # nearly dependent rows
    ref = np.linalg.cond(F / np.max(np.abs(F), axis=(1, 2), keepdims=True))  # numpy's, where it does not overflow
    keep = ref < 1e8
    assert keep.sum() >= 480
    got = np.array([pq._cond_2x2(A) for A in F[keep]])
    assert np.allclose(got, ref[keep], rtol=1e-10, atol=0)
    for A in ([[1.0, 2.0], [2.0, 4.0]], [[0.0, 0.0], [0.0, 0.0]], [[np.inf, 1.0], [0.0, 1.0]], [[np.nan, 1.0], [0.0, 1.0]]):
        assert pq._cond_2x2(np.array(A)) == np.inf


@given(st.integers(2, 120), st.integers(0, 2 ** 16), st.floats(-600, 600))
@settings(max_examples=40, deadline=None)
def test_the_grouping_of_two_by_two_factors_is_the_svds(N, seed, log_scale):
    """group_factors, testing its 2 x 2 partial products by the closed form, cuts where testing them by numpy's SVD
    cuts (the reference below), for factors growing by up to e^1.5 each, their product scaled by up to e^600 either
    way; a factor of 1e-100 I before a product of condition number 1.5e4 is a group of its own (no underflow in the
    closed form)."""
    rng = np.random.default_rng(seed)
    F = np.exp(log_scale / N) * np.stack([np.diag(np.exp(rng.uniform(-1.5, 1.5, 2))) @ np.linalg.qr(rng.normal(size=(2, 2)))[0]
                                      for _ in range(N)])
    groups, acc = [], F[0]
    for P in F[1:]:
        if np.linalg.cond(P @ acc) > 1e4:
            groups.append(acc)
            acc = P
        else:
            acc = P @ acc
    groups.append(acc)
    got, ref = pq.group_factors(F), np.stack(groups)
    assert got.shape == ref.shape and np.array_equal(got, ref)
    assert pq.group_factors(np.stack([1e-100 * np.eye(2), np.diag([1.0, 1.0 / 1.5e4])])).shape[0] == 2


def _exact_2x2(F):
    """The exact product of real 2 x 2 float factors (rationals), its log-moduli (to 60 digits) and its unit
    eigenvector of the smaller modulus: the reference of the 2 x 2 routes (real multipliers only)."""
    from decimal import Decimal, localcontext
    from fractions import Fraction

    a, b, c, d = Fraction(1), Fraction(0), Fraction(0), Fraction(1)
    for P in F:
        p, q, r, s = (Fraction(float(v)) for v in P.ravel())
        a, b, c, d = p * a + q * c, p * b + q * d, r * a + s * c, r * b + s * d
    with localcontext() as ctx:
        ctx.prec = 60
        D = lambda x: Decimal(x.numerator) / Decimal(x.denominator)  # noqa: E731
        tr, det = D(a + d), D(a * d - b * c)
        root = (tr * tr - 4 * det).sqrt()
        big = (tr + root) / 2 if tr > 0 else (tr - root) / 2
        small = det / big  # no cancellation
        u, v = (D(b), small - D(a)), (small - D(d), D(c))
        w = u if abs(u[0]) + abs(u[1]) > abs(v[0]) + abs(v[1]) else v
        norm = (w[0] * w[0] + w[1] * w[1]).sqrt()
        return (np.array([float(abs(big).ln()), float(abs(small).ln())]),
                np.array([float(w[0] / norm), float(w[1] / norm)]))


@given(st.integers(1, 150), st.integers(0, 2 ** 16))
@settings(max_examples=30, deadline=None)
def test_the_compiled_two_by_two_sweep_is_numpys_qr_iteration(N, seed):
    """One compiled forward sweep (sweep_2x2) against the QR steps with numpy's QR: the same last direction and the
    same sums of log |R_j[i, i]|; its count of negative R_j[1, 1] is the count of negative det Phi_j (the rotations
    Q_j leave the determinant's sign on R_j[1, 1]). The backward sweep's direction is that of the solves
    ``Phi_j^{-1} s``. (The directions differ by up to 2.3e-13 over 3000 draws, 7.1e-13 on OpenBLAS's generic kernels:
    bound 1e-11.)"""
    rng = np.random.default_rng(seed)
    F = np.stack([np.diag(np.exp(rng.uniform(-1, 1, 2))) @ np.linalg.qr(rng.normal(size=(2, 2)))[0]
                  for _ in range(N)])
    q = np.linalg.qr(rng.normal(size=(2, 2)))[0][:, 0]
    p0, p1, l0, l1, negatives = pq.sweep_2x2(N)(np.r_[F.reshape(-1), q])
    Q, logs = np.column_stack([q, [-q[1], q[0]]]), np.zeros(2)
    for P in F:
        Q, R = pq._qr_positive(P @ Q)
        logs += np.log(np.diag(R))
    assert np.allclose([p0, p1], Q[:, 0], rtol=0, atol=1e-11)
    assert np.allclose([l0, l1], logs, rtol=0, atol=1e-13 * N)
    assert negatives == np.count_nonzero(np.linalg.det(F) < 0)
    s = q
    for P in F[::-1]:
        s = np.linalg.solve(P, s)
        s /= np.linalg.norm(s)
    back = pq.sweep_2x2(N, backward=True)(np.r_[F[::-1].reshape(-1), q])
    assert abs(back[0] * s[1] - back[1] * s[0]) < 1e-11  # the same direction (of either sign)


@pytest.mark.parametrize("signs", [(0.0, 0.0), (np.pi, 0.0), (np.pi, np.pi)])
def test_two_by_two_products_take_the_ungrouped_compiled_iteration(signs):
    """Moduli e^8 and e^-8 over 65 well-conditioned 2 x 2 factors (as the mass-spring's Hamiltonian monodromy,
    beyond the formed product's margin): the compiled iteration over every factor, two sweeps from the formed
    product's dominant eigenvector (the second one's change bounds the error). Against the exact product of the
    float factors: log-moduli to 2e-14 (measured 0 to 5.3e-15, also under 1e-14 perturbations of the factors and
    on OpenBLAS's generic kernels; over groups of condition number up to 1e4 the same factors gave 9.4e-14 to
    2.1e-12), the signs of the multipliers, the determinant certificate (measured up to 3.3e-16) and
    the stable direction to 1e-14 (measured up to 1.5e-16)."""
    from orbitlib.core.floquet import stable_subspace

    F = _product_with_spectrum(np.random.default_rng(5), [(8.0, signs[0]), (-8.0, signs[1])], 65, coupling=2.0)
    assert np.max(np.linalg.cond(F)) < pq.GROWTH
    sp = pq.product_eigenvalues(F)
    assert sp.method == "orthogonal iteration" and sp.grouped is None and sp.sweeps == 2 and sp.blocks == (1, 1)
    logs, stable = _exact_2x2(F)
    assert np.allclose(sp.log_modulus, logs, rtol=0, atol=2e-14)
    assert np.array_equal(sp.angle, signs)
    assert sp.determinant_error < 3e-15
    S = stable_subspace(F, 1, spectrum=sp)
    assert S.shape == (2, 1) and abs(S[0, 0] * stable[1] - S[1, 0] * stable[0]) < 1e-14


def test_the_two_by_two_iteration_leaves_hard_products_to_the_periodic_qr_algorithm(monkeypatch):
    """Factors of condition number above GROWTH (each QR step would carry eps * cond into the small multiplier) do not
    take the compiled iteration; where the moduli's ratio exceeds RATIO_2X2 (a complex pair: equal moduli, whose Z
    never decouples) it gives up, and the periodic QR algorithm with shifts answers."""
    calls = []
    original = pq._iteration_2x2
    monkeypatch.setattr(pq, "_iteration_2x2", lambda *a: calls.append(a) or original(*a))
    shear = np.array([[1.0, 1e3], [0.0, 1.0]])
    F = np.stack([shear @ np.diag([np.exp(0.15), np.exp(-0.15)]) @ np.linalg.inv(shear)] * 65)
    assert np.min(np.linalg.cond(F)) > pq.GROWTH
    assert pq.product_eigenvalues(F).method != "formed product" and calls == []
    rotation = _product_with_spectrum(np.random.default_rng(2), [(0.5, 1.0)], 20)
    lam, V = np.linalg.eig(pq.ordered_product(rotation))
    start = np.linalg.qr(np.column_stack([V[:, 0].real, V[:, 0].imag]))[0]
    assert original(rotation, np.linalg.slogdet(rotation)[1], start[:, 0], 200, 1e-13) is None


@given(st.lists(st.floats(0.01, 100.0), min_size=1, max_size=200), st.integers(0, 2 ** 16))
def test_scalar_factors_give_their_product(values, seed):
    """1 x 1 factors (the closed loop of one transverse coordinate): the multiplier is the product, its log-modulus
    the sum of the logs (numpy's pairwise sum within 16 ulps of the sum of their moduli; measured 3), its sign the
    parity of the negative factors, its determinant certificate exactly 0 (the multiplier is the determinant); a
    zero factor is a zero multiplier with no certificate (inf), without a warning."""
    rng = np.random.default_rng(seed)
    F = np.array(values) * rng.choice([-1.0, 1.0], size=len(values))
    sp = pq.product_eigenvalues(F[:, None, None])
    exact = float(np.sum([np.log(v) for v in values]))  # numpy's pairwise sum, against the correctly rounded one
    assert sp.log_modulus.shape == (1,) and sp.blocks == (0,)
    assert abs(sp.log_modulus[0] - exact) <= 16 * np.spacing(np.sum(np.abs(np.log(values))) + 1.0)
    assert sp.angle[0] == (np.pi if np.count_nonzero(F < 0) % 2 else 0.0)
    assert sp.determinant_error == 0.0
    F[rng.integers(len(values))] = 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        zero = pq.product_eigenvalues(F[:, None, None])
    assert zero.log_modulus[0] == -np.inf and zero.determinant_error == np.inf


def test_the_two_by_two_iteration_stops_on_converged_log_moduli_not_on_the_coupling():
    """The coupling ``Z[1, 0]`` after one sweep is blind to the start's error times the product's non-normality
    (review): on these products of norm 1.1e3-1.3e3 |lambda_1| one sweep from the formed product's eigenvector left
    2.5e-11 in the log-moduli although its coupling was below 1e-13. The iteration runs until the change between
    sweeps bounds what remains: against the exact log-moduli of the float factors within 1e-11 (measured 7.1e-13 and
    2.5e-13, the products' own sensitivity to one ulp of the factors 1.1e-12 and 2.2e-13)."""
    for seed in (2402, 2953):
        rng = np.random.default_rng(seed)
        F = []
        for _ in range(int(rng.integers(2, 80))):  # rotations (some reflected), scalings up to e^1.5, rotations
            th = rng.uniform(-np.pi, np.pi)
            R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
            R = R @ np.diag([1.0, -1.0]) if rng.random() < 0.3 else R
            F.append(R @ np.diag(np.exp(rng.uniform(-1.5, 1.5, 2))) @ np.linalg.qr(rng.normal(size=(2, 2)))[0])
        F = np.stack(F)
        sp = pq.product_eigenvalues(F)
        assert sp.method == "orthogonal iteration" and sp.grouped is None and sp.sweeps >= 2
        logs, _ = _exact_2x2(F)
        assert np.allclose(sp.log_modulus, logs, rtol=0, atol=1e-11)


def _nonnormal_2x2_factors(seed):
    """``Q_{j+1} [[a, c u_j], [0, b]] Q_j^T`` over random rotations ``Q_j`` (``Q_N = Q_0``): moduli ``e^top`` and
    ``e^(top - gap)``, a strongly non-normal product (``c`` up to 90 per factor)."""
    rng = np.random.default_rng(seed)
    gap, N, c = float(rng.uniform(0.69, 3)), int(rng.integers(5, 200)), float(rng.choice([10.0, 30.0, 90.0]))
    top = rng.uniform(-3, 3)
    Q = [np.linalg.qr(rng.normal(size=(2, 2)))[0] for _ in range(N)]
    Q.append(Q[0])
    a, b = np.exp(top / N), np.exp((top - gap) / N)
    return np.stack([Q[j + 1] @ np.array([[a, c * rng.uniform(0.5, 1)], [0, b]]) @ Q[j].T for j in range(N)])


def test_the_two_by_two_iteration_accepts_log_moduli_at_the_products_rounding_floor():
    """A product of norm 7.5e3 |lambda_1| over 194 factors of condition number up to 8e3 (ratio of the moduli 0.29):
    the log-moduli's own sensitivity to one ulp of the factors is 3.5e-10, and the change between sweeps levels off
    near 1e-10, far above the tolerance. The iteration accepts it there (FLOOR_2X2; before, it gave up and SLICOT
    answered 5.4e-9 off): within 2e-9 of the exact log-moduli of the float factors (measured 1.6e-11, and up to
    2.1e-10 under 1e-14 perturbations of the factors, all by the iteration, in 7 to 12 sweeps)."""
    F = _nonnormal_2x2_factors(94)
    assert F.shape == (194, 2, 2) and np.max(np.linalg.cond(F)) < pq.GROWTH
    logs, _ = _exact_2x2(F)
    sp = pq.product_eigenvalues(F)
    assert sp.method == "orthogonal iteration" and sp.grouped is None and sp.sweeps > 2
    assert np.max(np.abs(sp.log_modulus - logs)) < 2e-9


def test_overflowing_groups_leave_no_warning():
    """Factors scaled by 1e10 (65 of them: their products overflow, the range test refuses the groups): no overflow
    warning escapes group_factors, and the log-moduli are the unscaled ones shifted by 65 log(1e10)."""
    F = _product_with_spectrum(np.random.default_rng(5), [(8.0, 0.0), (-8.0, 0.0)], 65, coupling=2.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        grouped = pq.group_factors(F * 1e10)
        sp = pq.product_eigenvalues(F * 1e10)
    assert grouped.shape == F.shape
    assert np.allclose(sp.log_modulus, pq.product_eigenvalues(F).log_modulus + 65 * np.log(1e10), rtol=0, atol=1e-11)


def test_close_moduli_of_two_by_two_factors_go_to_the_shifted_qr_algorithm(monkeypatch):
    """Moduli e^{+-0.03} (ratio 0.94) over 200 factors of condition number 9.8e3, a product of norm 2e4: the unshifted
    iteration would need hundreds of sweeps, and one sweep whose coupling was 1.4e-14 left 4.7e-9 in the log-moduli
    (review). Ratios above RATIO_2X2 are SLICOT's: the same answer as the route without the 2 x 2 iteration."""
    rng = np.random.default_rng(12)
    Q = np.linalg.qr(rng.normal(size=(2, 2)))[0]
    r = np.exp(0.03 / 200)
    F = np.stack([Q @ np.array([[r * (1 + 1e-9 * rng.normal()), 99.0], [1e-12 * rng.normal(), 1 / r]]) @ Q.T
                  for _ in range(200)])
    assert np.max(np.linalg.cond(F)) < pq.GROWTH
    sp = pq.product_eigenvalues(F)
    monkeypatch.setattr(pq, "_two_by_two", lambda *a: None)
    without = pq.product_eigenvalues(F)
    assert sp.method == without.method == "periodic Schur"
    assert np.array_equal(sp.log_modulus, without.log_modulus)


@pytest.mark.parametrize("scale", [1e-158, 1e-130, 1e130, 1e158])
def test_two_by_two_factors_near_the_range_of_a_double_leave_the_compiled_sweeps(monkeypatch, scale):
    """Factors of entries near 1e-158 made the compiled sweep's squares subnormal: 7e-11 left in the log-moduli,
    below the determinant certificate's limit (review); near 1e158 they overflow. Such factors take the other routes
    (the compiled ones refuse them; group_factors does not form groups that leave the range either: before, a group
    of factors of 1e-158 underflowed to zero and the log-moduli to -inf), and every route gives the log-moduli of the
    unscaled factors shifted by N log(scale)."""
    F = _product_with_spectrum(np.random.default_rng(5), [(8.0, 0.0), (-8.0, 0.0)], 65, coupling=2.0)
    base = pq.product_eigenvalues(F)
    calls = []
    original = pq._iteration_2x2
    monkeypatch.setattr(pq, "_iteration_2x2", lambda *a: calls.append(a) or original(*a))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # the formed product of the scaled factors over- or underflows
        sp = pq.product_eigenvalues(F * scale)
    refused = pq.sweep_2x2_norms(F * scale) is None
    assert refused == (scale in (1e-158, 1e158)) and (calls == [] or not refused)
    assert np.allclose(sp.log_modulus, base.log_modulus + 65 * np.log(scale), rtol=0, atol=1e-9)  # measured 1.8e-11


def test_a_subnormal_formed_product_is_not_taken():
    """Ordinary factors (entries up to 4e-5, condition numbers up to 19) whose product is subnormal (7e-322): LAPACK's
    eigenvalues of that product were 10 off in the log-moduli, returned with a determinant certificate of 7e-3
    (review). The formed product is taken only within the normal range and with its certificate below
    SCHUR_DETERMINANT_LIMIT; the iteration's log-moduli are the exact ones to 1e-11 (measured 3.4e-13)."""
    rng = np.random.default_rng(1)
    base = _product_with_spectrum(rng, [(rng.uniform(0, 10), np.pi), (-rng.uniform(0, 10), 0.0)], 65, coupling=2.0)
    F = base * np.exp(-745 / 65)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        assert 0 < np.max(np.abs(pq.ordered_product(F))) < 1e-300
        sp = pq.product_eigenvalues(F)
    logs, _ = _exact_2x2(F)
    assert sp.method != "formed product" and sp.determinant_error < 1e-12
    assert np.allclose(sp.log_modulus, logs, rtol=0, atol=1e-11)
