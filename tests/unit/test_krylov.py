"""Our GMRES against scipy's (same algorithm and stopping rule), and every numba
kernel of it against its numpy twin."""

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.linalg import LinearOperator
from scipy.sparse.linalg import gmres as scipy_gmres

from pde_powder.stepping import krylov


def _system(n, seed=3):
    """A non-symmetric, diagonally dominant banded matrix (a 1D advection-diffusion
    stencil with a far coupling), a Jacobi preconditioner and a right-hand side."""
    rng = np.random.default_rng(seed)
    A = sp.diags([rng.uniform(2.5, 6.0, n), -np.ones(n - 1), -1.3 * np.ones(n - 1),
                  0.4 * np.ones(n - 7), -0.6 * np.ones(n - 7)], [0, 1, -1, 7, -7]).tocsr()
    return A, 1.0 / A.diagonal(), rng.standard_normal(n)


@pytest.mark.parametrize("n", [5, 1000, 50_000])  # fewer, as many, more than the blocks
def test_kernels_equal_their_numpy_twins(n):
    rng = np.random.default_rng(n)
    basis = rng.standard_normal((11, n))
    w = rng.standard_normal(n)
    for m in (1, 6, 11):
        out, ref = np.empty(11), np.empty(11)
        krylov.basis_dots(basis, m, w, out)
        krylov.basis_dots_numpy(basis, m, w, ref)
        np.testing.assert_allclose(out[:m], ref[:m], rtol=1e-12, atol=1e-12 * np.sqrt(n))
        h = rng.standard_normal(11)
        w1, w2 = w.copy(), w.copy()
        s1 = krylov.subtract_projection(basis, m, h, w1)
        s2 = krylov.subtract_projection_numpy(basis, m, h, w2)
        np.testing.assert_allclose(w1, w2, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(w2, w - h[:m] @ basis[:m], rtol=1e-12, atol=1e-12)
        assert s1 == pytest.approx(s2, rel=1e-12) and s2 == pytest.approx(w2 @ w2, rel=1e-12)
        x1, x2 = w.copy(), w.copy()
        a1 = krylov.add_combination(basis, m, h, x1)
        a2 = krylov.add_combination_numpy(basis, m, h, x2)
        np.testing.assert_allclose(x1, x2, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(x2, w + h[:m] @ basis[:m], rtol=1e-12, atol=1e-12)
        assert a1 == pytest.approx(a2, rel=1e-12) and a2 == pytest.approx(x2 @ x2, rel=1e-12)
    d1, d2 = np.empty(n), np.empty(n)
    assert krylov.scaled_copy(w, 0.3, d1) == pytest.approx(krylov.scaled_copy_numpy(w, 0.3, d2),
                                                           rel=1e-12)
    np.testing.assert_allclose(d1, d2, rtol=1e-15)
    assert krylov.norm2(w) == pytest.approx(float(w @ w), rel=1e-12)


@pytest.mark.parametrize("backend", ["numba", "numpy"])
@pytest.mark.parametrize("restart", [3, 10])
def test_gmres_matches_scipy(backend, restart):
    A, d, b = _system(3000)
    x0 = np.zeros_like(b)
    x0[::5] = 0.1  # a nonzero first guess takes the b - A x0 path
    counts = {"ours": 0, "scipy": 0}

    def counter(key):
        def cb(_):
            counts[key] += 1
        return cb

    x, info = krylov.gmres(A.dot, lambda r: r * d, b, x0, rtol=1e-9, restart=restart,
                           maxiter=500, callback=counter("ours"), backend=backend)
    xs, infos = scipy_gmres(A, b, x0=x0, rtol=1e-9, atol=0.0, restart=restart, maxiter=500,
                            M=LinearOperator(A.shape, matvec=lambda r: r * d),
                            callback=counter("scipy"), callback_type="pr_norm")
    assert info == infos == 0
    # the true residual meets the tolerance, and the Krylov spaces are the same
    assert np.linalg.norm(b - A @ x) <= 1e-9 * np.linalg.norm(b)
    assert abs(counts["ours"] - counts["scipy"]) <= 1
    np.testing.assert_allclose(x, np.linalg.solve(A.toarray(), b), rtol=0, atol=1e-7)
    assert np.all(x0[::5] == 0.1)  # the first guess is not modified


def test_gmres_zero_rhs_and_failure():
    A, d, b = _system(200)
    x, info = krylov.gmres(A.dot, lambda r: r, np.zeros(200), np.ones(200))
    assert info == 0 and not x.any()
    # an iteration budget too small for the tolerance is reported, as scipy does
    x, info = krylov.gmres(A.dot, lambda r: r, b, np.zeros(200), rtol=1e-14, restart=2,
                           maxiter=2)
    assert info == 2


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_severe_cancellation_is_projected_twice(backend):
    # w lies in the basis' span but for 1e-9 of its norm: one classical pass leaves
    # round-off far larger than that remainder, the second pass removes it
    rng = np.random.default_rng(5)
    q, _ = np.linalg.qr(rng.standard_normal((4000, 5)))
    basis = np.ascontiguousarray(q.T)
    rest = rng.standard_normal(4000)
    rest -= basis.T @ (basis @ rest)
    rest *= 1e-9 / np.linalg.norm(rest)
    w = basis.T @ rng.standard_normal(5) + rest
    dots, sub, _, nrm2, _ = krylov.KERNELS[backend]
    h = np.zeros(6)
    h0, h1 = krylov._orthogonalise(basis, 5, w, h, dots, sub, nrm2)
    assert h1 < krylov.REORTHOGONALISE * h0
    assert np.abs(basis @ w).max() < 1e-14 * h1 * 1e3  # orthogonal to the basis
    assert h1 == pytest.approx(1e-9, rel=1e-3)


def test_reused_basis_gives_the_same_solution():
    A, d, b = _system(500)
    x0 = np.zeros_like(b)
    work = np.full((11, 500), np.nan)  # garbage in the buffer must not matter
    x1, _ = krylov.gmres(A.dot, lambda r: r * d, b, x0, rtol=1e-10, restart=10)
    for _ in range(2):
        x2, _ = krylov.gmres(A.dot, lambda r: r * d, b, x0, rtol=1e-10, restart=10, work=work)
        np.testing.assert_array_equal(x1, x2)
