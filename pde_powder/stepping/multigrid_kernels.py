"""Kernels of the geometric multigrid (:mod:`.multigrid`) on the 7-point compact operator
of each velocity component, with their numpy twins (``*_numpy``, used in the tests).

A level's operator, for each component c (the leading axis of every array):

    (A x)_p = d_p x_p - sum_{faces f of p} w_f x_{q(f)}

with ``d`` the diagonal (3, nx, ny, nz) and the face weights ``wx`` (3, nx+1, ny, nz),
``wy`` (3, nx, ny+1, nz), ``wz`` (3, nx, ny, nz+1) of
:func:`.gauss_seidel.face_weights`; boundary faces couple nothing (their wall term is in
``d``) except on periodic axes, where face 0 couples the first and the last cell.
"""

from __future__ import annotations

import numba
import numpy as np
import scipy.sparse as sp


@numba.njit(cache=True, inline="always")
def _sub_row(out, w, x):
    """``out += w x`` along a row (the off-diagonal couplings enter with a minus sign)."""
    for k in range(out.size):
        out[k] += w[k] * x[k]


@numba.njit(cache=True, parallel=True)
def residual(x, r, d, wx, wy, wz, periodic, out):
    """``out = r - A x`` (module docstring), row by row along z (1D rows vectorise)."""
    _, nx, ny, nz = x.shape
    px, py, pz = periodic[0] and nx > 1, periodic[1] and ny > 1, periodic[2] and nz > 1
    for task in numba.prange(3 * nx * ny):
        c, rest = task // (nx * ny), task % (nx * ny)
        i, j = rest // ny, rest % ny
        o, x_row, d_row, r_row, w_row = out[c, i, j], x[c, i, j], d[c, i, j], r[c, i, j], wz[c, i, j]
        for k in range(nz):
            o[k] = r_row[k] - d_row[k] * x_row[k]
        for k in range(1, nz):
            o[k] += w_row[k] * x_row[k - 1]
            o[k - 1] += w_row[k] * x_row[k]
        if pz:
            o[0] += w_row[0] * x_row[nz - 1]
            o[nz - 1] += w_row[0] * x_row[0]
        if i > 0:
            _sub_row(o, wx[c, i, j], x[c, i - 1, j])
        elif px:
            _sub_row(o, wx[c, 0, j], x[c, nx - 1, j])
        if i < nx - 1:
            _sub_row(o, wx[c, i + 1, j], x[c, i + 1, j])
        elif px:
            _sub_row(o, wx[c, 0, j], x[c, 0, j])
        if j > 0:
            _sub_row(o, wy[c, i, j], x[c, i, j - 1])
        elif py:
            _sub_row(o, wy[c, i, 0], x[c, i, ny - 1])
        if j < ny - 1:
            _sub_row(o, wy[c, i, j + 1], x[c, i, j + 1])
        elif py:
            _sub_row(o, wy[c, i, 0], x[c, i, 0])


@numba.njit(cache=True, parallel=True)
def line_factors(d, wz, cp, ib):
    """The Thomas factors of every z-line's tridiagonal matrix (diagonal ``d``, couplings
    ``-wz`` inside the line; a periodic wrap is not part of it): ``cp`` the eliminated
    super-diagonal, ``ib`` the inverse pivots, both (3, nx, ny, nz). No pivoting is
    needed: the rows are diagonally dominant (``d`` is at least the sum of the weights)."""
    _, nx, ny, nz = d.shape
    for task in numba.prange(3 * nx * ny):
        c, ij = task // (nx * ny), task % (nx * ny)
        i, j = ij // ny, ij % ny
        beta = d[c, i, j, 0]
        ib[c, i, j, 0] = 1.0 / beta
        for k in range(1, nz):
            upper = -wz[c, i, j, k]
            cp[c, i, j, k - 1] = upper * ib[c, i, j, k - 1]
            beta = d[c, i, j, k] - upper * cp[c, i, j, k - 1]
            ib[c, i, j, k] = 1.0 / beta
        cp[c, i, j, nz - 1] = 0.0


@numba.njit(cache=True, parallel=True)
def line_relax(colour, x, snap, r, wx, wy, wz, periodic, cp, ib, work):
    """Solve every z-line (c, i, j) with ``(i + j) % 2 == colour`` exactly for its own
    unknowns, the other lines at their values in ``snap`` (a copy of ``x`` taken before
    this pass, so that the result does not depend on the threads even where a periodic
    axis of odd length makes two lines of one colour neighbours); into ``x``.

    The line's tridiagonal system (the z couplings; on a periodic z axis the wrap
    coupling is taken from ``snap`` too) is solved with the factors ``cp, ib`` of
    :func:`line_factors`. ``work``: scratch (3 * nx * ny, nz)."""
    _, nx, ny, nz = x.shape
    half = (ny + 1) // 2
    px, py, pz = periodic[0] and nx > 1, periodic[1] and ny > 1, periodic[2] and nz > 1
    for task in numba.prange(3 * nx * half):
        c, rest = task // (nx * half), task % (nx * half)
        i = rest // half
        j = 2 * (rest % half) + (colour + i) % 2
        if j >= ny:
            continue
        rhs = work[task]
        r_row = r[c, i, j]
        for k in range(nz):
            rhs[k] = r_row[k]
        if i > 0:
            _sub_row(rhs, wx[c, i, j], snap[c, i - 1, j])
        elif px:
            _sub_row(rhs, wx[c, 0, j], snap[c, nx - 1, j])
        if i < nx - 1:
            _sub_row(rhs, wx[c, i + 1, j], snap[c, i + 1, j])
        elif px:
            _sub_row(rhs, wx[c, 0, j], snap[c, 0, j])
        if j > 0:
            _sub_row(rhs, wy[c, i, j], snap[c, i, j - 1])
        elif py:
            _sub_row(rhs, wy[c, i, 0], snap[c, i, ny - 1])
        if j < ny - 1:
            _sub_row(rhs, wy[c, i, j + 1], snap[c, i, j + 1])
        elif py:
            _sub_row(rhs, wy[c, i, 0], snap[c, i, 0])
        if pz:
            rhs[0] += wz[c, i, j, 0] * snap[c, i, j, nz - 1]
            rhs[nz - 1] += wz[c, i, j, 0] * snap[c, i, j, 0]
        w_row, ib_row, cp_row, x_row = wz[c, i, j], ib[c, i, j], cp[c, i, j], x[c, i, j]
        prev = rhs[0] * ib_row[0]
        rhs[0] = prev
        for k in range(1, nz):
            prev = (rhs[k] + w_row[k] * prev) * ib_row[k]
            rhs[k] = prev
        nxt = rhs[nz - 1]
        x_row[nz - 1] = nxt
        for k in range(nz - 2, -1, -1):
            nxt = rhs[k] - cp_row[k] * nxt
            x_row[k] = nxt


def assemble(d, wx, wy, wz, periodic) -> list[sp.csr_matrix]:
    """The level's operator as one CSR matrix per component (C order of (nx, ny, nz))."""
    shape = d.shape[1:]
    n = int(np.prod(shape))
    index = np.arange(n).reshape(shape)
    mats = []
    for c in range(3):
        rows, cols, vals = [np.arange(n)], [np.arange(n)], [d[c].ravel()]
        for a, w in enumerate((wx, wy, wz)):
            m = shape[a]
            inner = np.take(w[c], range(1, m), axis=a).ravel()
            lo = np.take(index, range(0, m - 1), axis=a).ravel()
            hi = np.take(index, range(1, m), axis=a).ravel()
            rows += [lo, hi]
            cols += [hi, lo]
            vals += [-inner, -inner]
            if periodic[a] and m > 1:
                wrap = np.take(w[c], [0], axis=a).ravel()
                first = np.take(index, [0], axis=a).ravel()
                last = np.take(index, [m - 1], axis=a).ravel()
                rows += [first, last]
                cols += [last, first]
                vals += [-wrap, -wrap]
        mats.append(sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows),
                                   np.concatenate(cols))), shape=(n, n)).tocsr())
    return mats


def residual_numpy(x, r, d, wx, wy, wz, periodic):
    """Numpy twin of :func:`residual` (on the assembled matrices)."""
    mats = assemble(d, wx, wy, wz, periodic)
    return np.stack([r[c] - (mats[c] @ x[c].ravel()).reshape(x.shape[1:]) for c in range(3)])


def line_relax_numpy(colour, x, r, d, wx, wy, wz, periodic):
    """Numpy twin of :func:`line_relax` (block Jacobi on the lines of one colour with the
    assembled matrices and a sparse direct solve); returns the new x."""
    shape = x.shape[1:]
    nz = shape[2]
    mats = assemble(d, wx, wy, wz, periodic)
    ii, jj, kk = (a.ravel() for a in np.indices(shape))
    rows = np.flatnonzero((ii + jj) % 2 == colour)
    line = ii * shape[1] + jj
    out = x.copy()
    for c in range(3):
        A = mats[c].tocoo()
        # couplings inside one line, without a periodic z wrap (taken explicitly; on a
        # periodic axis of two cells the assembled matrix merges the two, so not here)
        if periodic[2] and nz == 2:
            raise ValueError("line_relax_numpy: a periodic z axis of 2 cells is not separable")
        inside = (line[A.row] == line[A.col]) & (np.abs(kk[A.row] - kk[A.col]) <= 1)
        L = sp.csr_matrix((A.data[inside], (A.row[inside], A.col[inside])), shape=A.shape)
        rest = (mats[c] - L).tocsr()
        rhs = r[c].ravel() - rest @ x[c].ravel()
        sol = sp.linalg.spsolve(L[rows][:, rows].tocsc(), rhs[rows])
        flat = out[c].reshape(-1)
        flat[rows] = sol
    return out


@numba.njit(cache=True, parallel=True)
def restrict_sum(fine, f0, f1, f2, out):
    """``out = P^T fine``: each coarse cell the sum of its children, ``f_a`` 2 on a
    coarsened axis, else 1 (an odd axis's last coarse cell has one child)."""
    out[...] = 0.0
    _, nx, ny, nz = fine.shape
    for task in numba.prange(3 * out.shape[1]):
        c, I = task // out.shape[1], task % out.shape[1]
        for i in range(I * f0, min(nx, I * f0 + f0)):
            for j in range(ny):
                J = j // f1
                for k in range(nz):
                    out[c, I, J, k // f2] += fine[c, i, j, k]


@numba.njit(cache=True, parallel=True)
def prolong_add_kernel(x, coarse, f0, f1, f2):
    """``x += P coarse``: each cell gets its coarse cell's value (factors as
    :func:`restrict_sum`)."""
    _, nx, ny, nz = x.shape
    for task in numba.prange(3 * nx):
        c, i = task // nx, task % nx
        I = i // f0
        for j in range(ny):
            J = j // f1
            for k in range(nz):
                x[c, i, j, k] += coarse[c, I, J, k // f2]
