"""Restarted GMRES with numba-parallel, fused Gram-Schmidt (the semi-implicit stepper's
linear solver).

The algorithm, its left preconditioning and its stopping rule are those of
:func:`scipy.sparse.linalg.gmres` (scipy 1.12+: the inner loop stops on the preconditioned
residual estimate ``ptol``, which is adapted at every restart so that the true residual
``|b - A x| <= rtol |b|`` is met). What differs is the orthogonalisation: scipy runs
modified Gram-Schmidt as one numpy call per basis vector, each allocating a temporary,
which on the paper's 1 mm grid (0.96 M unknowns) takes 42 % of the run. Here classical
Gram-Schmidt projects against the whole basis in two fused passes (all the dot products
in one sweep, the subtraction and the new norm in the next), with a second pass only under
severe cancellation (see :data:`REORTHOGONALISE`), and the sweeps run on numba's threads.
Each kernel has a numpy twin (``*_numpy``) used in the tests, and :func:`gmres` is tested
against scipy's solver; ``python -m benchmarks linear_solver`` times them side by side.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from scipy.linalg import get_lapack_funcs

_BLOCKS = 64  # partial sums per dot-product sweep (more than the threads, for balance)
#: a second Gram-Schmidt pass when the first leaves less than this share of the norm. The
#: classical DGKS ratio 1/sqrt(2) triggers the second pass at almost every iteration on
#: the 1 mm paper box (GMRES shrinks the new direction a lot when it converges fast) and
#: costs 20 % of the run for identical iteration counts; the accepted solution does not
#: depend on it (every cycle ends with the true residual), so only severe cancellation,
#: where the new direction would be noise, is projected again
REORTHOGONALISE = 1e-3


@numba.njit(cache=True, inline="always")
def _block(blk, n):
    """Index range [lo, hi) of block ``blk`` of ``_BLOCKS`` over ``n`` entries."""
    size = (n + _BLOCKS - 1) // _BLOCKS
    lo = min(n, blk * size)
    return lo, min(n, lo + size)


@numba.njit(cache=True, parallel=True, fastmath=True)
def basis_dots(basis, m, w, out):
    """``out[k] = basis[k] . w`` for ``k < m`` in one sweep over memory (blocks of ``w``
    small enough to stay in cache while each basis vector streams past)."""
    n = w.size
    partial = np.zeros((_BLOCKS, m))
    for blk in numba.prange(_BLOCKS):
        lo, hi = _block(blk, n)
        w_blk = w[lo:hi]
        for k in range(m):
            # a 1D slice per basis vector: indexing basis[k, i] in the loop keeps it from
            # being vectorised (5x slower on the 1 mm grid)
            b_blk = basis[k, lo:hi]
            s = 0.0
            for i in range(hi - lo):
                s += b_blk[i] * w_blk[i]
            partial[blk, k] = s
    for k in range(m):
        s = 0.0
        for blk in range(_BLOCKS):
            s += partial[blk, k]
        out[k] = s


def basis_dots_numpy(basis, m, w, out):
    """Numpy twin of :func:`basis_dots`."""
    out[:m] = basis[:m] @ w


def subtract_projection(basis, m, h, w):
    """``w -= sum_k h[k] basis[k]`` (k < m) in place; returns ``|w|^2`` after it
    (:func:`add_combination` with the coefficients negated)."""
    return add_combination(basis, m, -h[:m], w)


def subtract_projection_numpy(basis, m, h, w):
    """Numpy twin of :func:`subtract_projection`."""
    return add_combination_numpy(basis, m, -h[:m], w)


@numba.njit(cache=True, parallel=True, fastmath=True)
def scaled_copy(src, a, dst):
    """``dst = a * src``; returns ``|src|^2`` (the norm the next use needs)."""
    total = 0.0
    for i in numba.prange(src.size):
        s = src[i]
        dst[i] = a * s
        total += s * s
    return total


@numba.njit(cache=True, parallel=True, fastmath=True)
def norm2(w):
    """``|w|^2``."""
    total = 0.0
    for i in numba.prange(w.size):
        total += w[i] * w[i]
    return total


@numba.njit(cache=True, parallel=True, fastmath=True)
def add_combination(basis, m, y, x):
    """``x += sum_k y[k] basis[k]`` (k < m) in place; returns ``|x|^2`` after it (summed
    while each block of ``x`` is still in cache, so the norm costs no extra sweep)."""
    n = x.size
    partial = np.zeros(_BLOCKS)
    for blk in numba.prange(_BLOCKS):
        lo, hi = _block(blk, n)
        x_blk = x[lo:hi]
        for k in range(m):
            yk = y[k]
            b_blk = basis[k, lo:hi]  # 1D slices, as in basis_dots
            for i in range(hi - lo):
                x_blk[i] += yk * b_blk[i]
        s = 0.0
        for i in range(hi - lo):
            s += x_blk[i] * x_blk[i]
        partial[blk] = s
    return partial.sum()


def add_combination_numpy(basis, m, y, x):
    """Numpy twin of :func:`add_combination`."""
    x += y[:m] @ basis[:m]
    return float(x @ x)


def scaled_copy_numpy(src, a, dst):
    """Numpy twin of :func:`scaled_copy`."""
    dst[:] = a * src
    return float(src @ src)


def norm2_numpy(w):
    """Numpy twin of :func:`norm2`."""
    return float(w @ w)


#: backend -> (basis_dots, subtract_projection, scaled_copy, norm2, add_combination)
KERNELS = {
    "numba": (basis_dots, subtract_projection, scaled_copy, norm2, add_combination),
    "numpy": (basis_dots_numpy, subtract_projection_numpy, scaled_copy_numpy, norm2_numpy,
              add_combination_numpy),
}


def _orthogonalise(basis, m, w, h_col, dots, sub, nrm2):
    """Project ``w`` against ``basis[:m]`` (classical Gram-Schmidt, a second pass under
    severe cancellation); ``h_col[:m]`` gets the coefficients.
    Returns (norm before, norm after)."""
    h0 = math.sqrt(nrm2(w))
    coef = np.empty(m)
    dots(basis, m, w, coef)
    h_col[:m] = coef
    h1 = math.sqrt(sub(basis, m, coef, w))
    if h1 < REORTHOGONALISE * h0:
        dots(basis, m, w, coef)
        h_col[:m] += coef
        h1 = math.sqrt(sub(basis, m, coef, w))
    return h0, h1


def gmres(matvec, psolve, b, x0, *, rtol=1e-5, restart=20, maxiter=None, callback=None,
          backend="numba", work=None):
    """Solve ``A x = b`` by left-preconditioned restarted GMRES, as
    :func:`scipy.sparse.linalg.gmres` does (same stopping rule, ``atol = 0``).

    Args:
        matvec: ``y -> A y`` (1D float arrays)
        psolve: ``r -> M^-1 r`` (the preconditioner)
        b: right-hand side (1D); x0: first guess (not modified)
        rtol: stop when ``|b - A x| <= rtol |b|``
        restart: Krylov vectors per cycle; maxiter: most cycles (default 10 n)
        callback: called with the preconditioned residual estimate / |b| after every
            inner iteration (scipy's ``callback_type="pr_norm"``)
        backend: ``"numba"`` (threaded kernels) or ``"numpy"`` (the twins)
        work: optional (restart + 1, n) array for the Krylov basis, reused by a caller that
            solves many systems of one size (on the 1 mm grid the basis is 84 MB)

    Returns:
        (x, info): ``info`` 0 on convergence, else the number of cycles run
    """
    dots, sub, scopy, nrm2, add = KERNELS[backend]
    b = np.ascontiguousarray(b, dtype=float)
    x = np.array(x0, dtype=float)
    n = b.size
    bnrm2 = float(np.linalg.norm(b))
    if bnrm2 == 0.0:
        return b.copy(), 0
    atol = rtol * bnrm2
    eps = np.finfo(float).eps
    maxiter = 10 * n if maxiter is None else maxiter
    restart = min(restart, n)
    ptol_max_factor = 1.0
    ptol = float(np.linalg.norm(psolve(b))) * min(ptol_max_factor, atol / bnrm2)
    presid = 0.0
    lartg = get_lapack_funcs("lartg", dtype=x.dtype)
    basis = work if work is not None and work.shape == (restart + 1, n) else np.empty(
        (restart + 1, n))
    h = np.zeros((restart, restart + 1))
    givens = np.zeros((restart, 2))
    rnorm = np.inf
    r = b - matvec(x) if x.any() else b.copy()
    for _ in range(maxiter):
        z = np.ascontiguousarray(psolve(r), dtype=float)
        tmp = math.sqrt(nrm2(z))
        if tmp == 0.0:  # x solves the system exactly (a steady state's extrapolated guess)
            return x, 0
        scopy(z, 1.0 / tmp, basis[0])
        s_vec = np.zeros(restart + 1)
        s_vec[0] = tmp
        breakdown = False
        for col in range(restart):
            w = np.ascontiguousarray(psolve(matvec(basis[col])), dtype=float)
            h0, h1 = _orthogonalise(basis, col + 1, w, h[col], dots, sub, nrm2)
            h[col, col + 1] = h1
            if h1 <= eps * h0:
                h[col, col + 1] = 0.0
                breakdown = True
                basis[col + 1] = w
            else:
                scopy(w, 1.0 / h1, basis[col + 1])
            for k in range(col):  # past Givens rotations on the new column
                c, s = givens[k]
                n0, n1 = h[col, k], h[col, k + 1]
                h[col, k], h[col, k + 1] = c * n0 + s * n1, -s * n0 + c * n1
            c, s, mag = lartg(h[col, col], h[col, col + 1])
            givens[col] = c, s
            h[col, col], h[col, col + 1] = mag, 0.0
            tmp = -s * s_vec[col]
            s_vec[col], s_vec[col + 1] = c * s_vec[col], tmp
            presid = abs(tmp)
            if callback is not None:
                callback(presid / bnrm2)
            if presid <= ptol or breakdown:
                break
        if h[col, col] == 0:
            s_vec[col] = 0.0
        y = s_vec[:col + 1].copy()  # back substitution with the triangular h
        for k in range(col, 0, -1):
            if y[k] != 0:
                y[k] /= h[k, k]
                y[:k] -= y[k] * h[k, :k]
        if y[0] != 0:
            y[0] /= h[0, 0]
        add(basis, col + 1, y, x)
        r = b - matvec(x)
        rnorm = float(np.linalg.norm(r))
        if rnorm <= atol or breakdown:
            break
        if presid <= ptol:  # the inner loop met ptol but the true residual did not
            ptol_max_factor = max(eps, 0.25 * ptol_max_factor)
        else:
            ptol_max_factor = min(1.0, 1.5 * ptol_max_factor)
        ptol = presid * min(ptol_max_factor, atol / rnorm)
    return x, (0 if rnorm <= atol else maxiter)
