import numpy as np
import pytest

from femmelan.fem import band_to_sparse
from femmelan.linalg import BandedLowRank, LinAlgFailure


def random_band(n, kd, rng, shift):
    band = rng.standard_normal((n, kd + 1))
    band[:, kd] = shift + np.abs(band[:, kd])
    for d in range(1, kd + 1):
        band[:d, kd - d] = 0.0  # outside the matrix
    return band


@pytest.mark.parametrize("shift", [20.0, -0.3])  # SPD (Cholesky) and indefinite (LU fallback)
def test_woodbury_matches_dense_solve(shift):
    rng = np.random.default_rng(3)
    n, kd = 60, 7
    band = random_band(n, kd, rng, shift)
    b = rng.standard_normal((2, n))
    kc = 3.7
    op = BandedLowRank(band, b, kc)
    dense = band_to_sparse(band).toarray() + kc * b.T @ b
    r = rng.standard_normal(n)
    x = op.solve(r)
    np.testing.assert_allclose(x, np.linalg.solve(dense, r), rtol=1e-10, atol=1e-10 * np.abs(x).max())
    np.testing.assert_allclose(op.matvec(x), r, rtol=0, atol=1e-10 * np.abs(r).max())


def test_singular_band_raises():
    n, kd = 10, 2
    band = np.zeros((n, kd + 1))
    with pytest.raises(LinAlgFailure):
        BandedLowRank(band, np.zeros((2, n)), 1.0).solve(np.ones(n))


def test_band_cholesky_matches_scipy():
    import scipy.linalg as sl

    from femmelan.linalg import band_cholesky

    rng = np.random.default_rng(7)
    n, kd = 41, 7
    band = random_band(n, kd, rng, 20.0)
    c = band.copy()
    assert band_cholesky(c, np.zeros(kd + 1))
    U = sl.cholesky_banded(np.ascontiguousarray(band.T))  # LAPACK dpbtrf, upper form (kd+1, n)
    expected = U.T.copy()
    expected[:, kd] = 1.0 / expected[:, kd]  # our diagonal holds 1 / U[j, j]
    np.testing.assert_allclose(c, expected, rtol=1e-12, atol=1e-14)
    # an indefinite matrix is reported, not factored
    band[10, kd] = -50.0
    assert not band_cholesky(band.copy(), np.zeros(kd + 1))


def test_woodbury_with_four_weighted_vectors():
    """Distinct weights per low-rank row (e.g. cables plus a damping matrix's rank-two part)."""
    rng = np.random.default_rng(8)
    n, kd = 50, 15
    band = random_band(n, kd, rng, 30.0)
    b = rng.standard_normal((4, n))
    kc = np.array([3.7, 0.0, 12.5, 0.4])
    op = BandedLowRank(band, b, kc)
    dense = band_to_sparse(band).toarray() + b.T @ np.diag(kc) @ b
    r = rng.standard_normal(n)
    np.testing.assert_allclose(op.solve(r), np.linalg.solve(dense, r), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(op.matvec(r), dense @ r, rtol=1e-12, atol=1e-12 * np.abs(dense @ r).max())


@pytest.mark.parametrize("kd", [7, 13])
@pytest.mark.parametrize("columns", [1, 3, 5, 6])
def test_fixed_bandwidth_kernels_are_the_generic_ones(kd, columns):
    """The kernels compiled for the models' half-bandwidths (7, 13) give the generic kernel's
    bits (same operations, same order) and solve the system (dense solve), also on
    matrices shorter than the band."""
    from femmelan.banded import _factor_any, _solve_any, band_cholesky, band_cholesky_solve

    rng = np.random.default_rng(kd + columns)
    for n in (5 * kd, 5 * kd + 1, kd + 1, kd + 2, kd - 2):
        band = random_band(n, kd, rng, 40.0)
        c, c_any = band.copy(), band.copy()
        assert band_cholesky(c, np.zeros(kd + 1)) and _factor_any(c_any, np.zeros(kd + 1))
        assert np.array_equal(c, c_any)
        R = rng.standard_normal((n, columns))
        X, X_any = R.copy(), R.copy()
        band_cholesky_solve(c, X)
        _solve_any(c_any, X_any)
        assert np.array_equal(X, X_any)
        dense = np.zeros((n, n))
        for j in range(n):
            for i in range(max(0, j - kd), j + 1):
                dense[i, j] = dense[j, i] = band[j, kd + i - j]
        np.testing.assert_allclose(dense @ X, R, rtol=0, atol=1e-11 * np.abs(R).max())


def test_unrolled_factorizations_are_the_generator_output():
    """``femmelan/banded_pivots.py`` is what ``scripts/gen_banded_pivots.py`` writes (no hand
    edit, no stale copy); its bits are checked against the generic kernel above."""
    import importlib.util
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "scripts" / "gen_banded_pivots.py"
    spec = importlib.util.spec_from_file_location("gen_banded_pivots", script)
    generator = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(generator)
    assert generator.TARGET.read_text() == generator.source()


@pytest.mark.parametrize("rank", [2, 4])
def test_a_kept_factor_solves_new_low_rank_rows_and_right_hand_side(rank):
    """``solve_lowrank_factored`` with the Cholesky factor ``factor_solve_lowrank`` left for a
    band solves ``(B + Σ kcᵢ bᵢ bᵢᵀ) x = r`` for other rows, weights and ``r`` on the same band:
    the dense solve to 1e-10, and bit for bit what a new factorization of that band gives."""
    from femmelan.linalg import OK, LinearWorkspace, factor_solve_lowrank, solve_lowrank_factored

    rng = np.random.default_rng(11)
    n, kd = 48, 7
    band = random_band(n, kd, rng, 20.0)
    ws = LinearWorkspace(n, kd, rank).as_tuple()
    x0 = np.zeros(n)
    assert factor_solve_lowrank(band, np.full(rank, 2.0), rng.standard_normal((rank, n)), rng.standard_normal(n),
                                x0, *ws) == OK
    b, kc, r = rng.standard_normal((rank, n)), rng.uniform(0.5, 5.0, rank), rng.standard_normal(n)
    chol, rhs, small = ws[0], ws[3], ws[7]
    x = np.zeros(n)
    assert solve_lowrank_factored(chol, kc, b, r, x, rhs, small) == OK
    dense = band_to_sparse(band).toarray() + b.T @ np.diag(kc) @ b
    np.testing.assert_allclose(x, np.linalg.solve(dense, r), rtol=1e-10, atol=1e-10 * np.abs(x).max())
    fresh = np.zeros(n)
    factor_solve_lowrank(band, kc, b, r, fresh, *LinearWorkspace(n, kd, rank).as_tuple())
    assert np.array_equal(x, fresh)


@pytest.mark.parametrize("kd", [7, 13, 3])
def test_band_quadratic_forms_are_half_the_dense_forms(kd):
    """``½ xᵀ A_p x`` of a stack of bands in one call, against the dense matrices (entry
    ``A[j − d, j] = A[j, j − d] = band[j, kd − d]``), for the model's half-bandwidths and
    another; a band with fewer rows than its width included (n = 5)."""
    from femmelan.linalg import band_quadratic_forms

    rng = np.random.default_rng(kd)
    for n in (5, 40):
        bands = np.array([random_band(n, kd, rng, shift) for shift in (0.0, 1.0, 3.0)])
        x = rng.standard_normal(n)
        out = np.full(len(bands), np.nan)
        band_quadratic_forms(bands, x, out)
        dense = []
        for band in bands:
            A = np.diag(band[:, kd])
            for d in range(1, min(kd, n - 1) + 1):
                A += np.diag(band[d:, kd - d], d) + np.diag(band[d:, kd - d], -d)
            dense.append(0.5 * x @ A @ x)
        np.testing.assert_allclose(out, dense, rtol=1e-13, atol=0)
