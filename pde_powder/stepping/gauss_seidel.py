"""Block symmetric Gauss-Seidel on the compact momentum operator (the ``sgs``
preconditioner).

The operator is, for each velocity component c, the 7-point compact part of the implicit
momentum operator (:func:`.preconditioners.compact_matrices`): off-diagonal couplings
``-s_a w_a`` across every inner face, ``w_a = mu_f + [a == c] (kap_f + mu_f / 3)`` (Pa s),
``s_a = dt / (rho_s dx_a^2)``, and a given diagonal (the compact diagonal plus the diagonal
of the implicit pressure's grad-div block).

One application is one symmetric sweep from zero: a forward Gauss-Seidel sweep then a
backward one, in natural (x, y, z) order. To run on threads the y axis is cut into
``blocks`` slabs; the three components and the slabs are independent tasks. Inside a slab
the sweep uses the newest values; across a slab face it uses the values from before the
sweep (zero in the forward sweep, the forward result in the backward one), so the result
does not depend on the number of threads or their timing: a fixed linear operator, as
GMRES needs. On the paper box's 2 mm grid, natural-order SGS halved the GMRES iterations
of Jacobi's where red-black SGS (parallel without slabs) saved only a quarter.

:func:`block_sgs` is the numba kernel; :func:`block_sgs_numpy` its twin on the assembled
CSR matrices (pyamg's Gauss-Seidel on each slab's block), used in the tests.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, parallel=True)
def _weights_into(mu, kap, s_a, a, out):
    for i in numba.prange(mu.shape[0]):
        for j in range(mu.shape[1]):
            for k in range(mu.shape[2]):
                m = mu[i, j, k]
                base = s_a * m
                for c in range(3):
                    out[c, i, j, k] = base
                out[a, i, j, k] = s_a * (m + kap[i, j, k] + m / 3.0)


def face_weights(faces, s, out=None):
    """Per-component coupling weights across every face, ``s_a w_a`` (dimensionless, like
    eps), as three arrays (3, faces along a): component c, ``w_a = mu_f + [a == c] (kap_f +
    mu_f / 3)``.

    Args:
        faces: (vx, vy, vz) (mu, kap) face arrays (Pa s)
        s: (3,) dt / (rho_s dx_a^2) (m s / kg)
        out: three arrays to fill (else new ones)
    """
    if out is None:
        out = [np.empty((3,) + face.shape[1:]) for face in faces]
    for a, face in enumerate(faces):
        _weights_into(face[0], face[1], float(s[a]), a, out[a])
        if face.shape[0] > 2:
            _stick_fraction_into(face[2], a, out[a])
    return out


def _stick_fraction_into(r, a, out):
    """Scale the tangential components' weights of the boundary faces normal to a by their
    stick fraction r (1 except at friction walls: the wall factor there is ``2 r``)."""
    for end in (0, -1):
        rb = np.moveaxis(r, a, 0)[end]
        if np.all(rb == 1.0):
            continue
        for c in range(3):
            if c != a:
                np.moveaxis(out[c], a, 0)[end] *= rb


@numba.njit(cache=True, parallel=True)
def diagonal_from_weights(eps, wx, wy, wz, wall_factor, periodic, out):
    """The compact operator's diagonal (3, nx, ny, nz) from :func:`face_weights`:
    ``eps + sum of the weights of a cell's faces``, where a boundary face counts
    ``wall_factor[side, c]`` times (``1 - a`` of the ghost rule ghost = a interior,
    :func:`pde_powder.physics.wall_rules.diagonal_factors`: 2 at a no-slip wall, 0 for a
    mirrored ghost)
    and a periodic axis counts its face 0 at both ends (nothing on a one-cell axis).

    Args:
        eps: (nx, ny, nz)
        wall_factor: (6, 3) factors of the non-periodic sides (x-, x+, y-, y+, z-, z+)
        periodic: (3,) booleans
    """
    nx, ny, nz = eps.shape
    for i in numba.prange(nx):
        for j in range(ny):
            for k in range(nz):
                for c in range(3):
                    d = eps[i, j, k]
                    # x faces i (low) and i + 1 (high)
                    if i > 0:
                        d += wx[c, i, j, k]
                    elif periodic[0]:
                        d += wx[c, 0, j, k] if nx > 1 else 0.0
                    else:
                        d += wall_factor[0, c] * wx[c, 0, j, k]
                    if i < nx - 1:
                        d += wx[c, i + 1, j, k]
                    elif periodic[0]:
                        d += wx[c, 0, j, k] if nx > 1 else 0.0
                    else:
                        d += wall_factor[1, c] * wx[c, nx, j, k]
                    if j > 0:
                        d += wy[c, i, j, k]
                    elif periodic[1]:
                        d += wy[c, i, 0, k] if ny > 1 else 0.0
                    else:
                        d += wall_factor[2, c] * wy[c, i, 0, k]
                    if j < ny - 1:
                        d += wy[c, i, j + 1, k]
                    elif periodic[1]:
                        d += wy[c, i, 0, k] if ny > 1 else 0.0
                    else:
                        d += wall_factor[3, c] * wy[c, i, ny, k]
                    if k > 0:
                        d += wz[c, i, j, k]
                    elif periodic[2]:
                        d += wz[c, i, j, 0] if nz > 1 else 0.0
                    else:
                        d += wall_factor[4, c] * wz[c, i, j, 0]
                    if k < nz - 1:
                        d += wz[c, i, j, k + 1]
                    elif periodic[2]:
                        d += wz[c, i, j, 0] if nz > 1 else 0.0
                    else:
                        d += wall_factor[5, c] * wz[c, i, j, nz]
                    out[c, i, j, k] = d


def face_weights_numpy(faces, s):
    """Numpy twin of :func:`face_weights`."""
    out = []
    for a, face in enumerate(faces):
        mu, kap = face[0], face[1]
        w = np.stack([s[a] * (mu + kap + mu / 3.0 if a == c else mu) for c in range(3)])
        if face.shape[0] > 2:
            # boundary faces only: r is 1 on every other face
            edge = np.zeros(face.shape[1:], dtype=bool)
            np.moveaxis(edge, a, 0)[[0, -1]] = True
            for c in range(3):
                if c != a:
                    w[c] = np.where(edge, w[c] * face[2], w[c])
        out.append(w)
    return out


@numba.njit(cache=True)
def _forward(c, j0, j1, r, inv_diag, wx, wy, wz, periodic, x):
    """Forward sweep of component ``c`` over the slab ``j0 <= j < j1`` from zero: only the
    neighbours visited before a cell contribute (the others, and the other slabs, are
    still zero)."""
    _, nx, ny, nz = r.shape
    px = periodic[0] and nx > 1
    py = periodic[1] and ny > 1 and j0 == 0 and j1 == ny  # a wrap inside this slab
    pz = periodic[2] and nz > 1
    for i in range(nx):
        for j in range(j0, j1):
            for k in range(nz):
                acc = r[c, i, j, k]
                if i > 0:
                    acc += wx[c, i, j, k] * x[c, i - 1, j, k]
                if px and i == nx - 1:
                    acc += wx[c, 0, j, k] * x[c, 0, j, k]
                if j > j0:
                    acc += wy[c, i, j, k] * x[c, i, j - 1, k]
                if py and j == ny - 1:
                    acc += wy[c, i, 0, k] * x[c, i, 0, k]
                if k > 0:
                    acc += wz[c, i, j, k] * x[c, i, j, k - 1]
                if pz and k == nz - 1:
                    acc += wz[c, i, j, 0] * x[c, i, j, 0]
                x[c, i, j, k] = acc * inv_diag[c, i, j, k]


@numba.njit(cache=True)
def _backward(c, j0, j1, r, inv_diag, wx, wy, wz, periodic, x, snap):
    """Backward sweep of component ``c`` over the slab: newest values inside it, the
    forward result (``snap``, rows next to the slab) outside."""
    _, nx, ny, nz = r.shape
    px = periodic[0] and nx > 1
    py = periodic[1] and ny > 1
    pz = periodic[2] and nz > 1
    for i in range(nx - 1, -1, -1):
        for j in range(j1 - 1, j0 - 1, -1):
            for k in range(nz - 1, -1, -1):
                acc = r[c, i, j, k]
                if i > 0:
                    acc += wx[c, i, j, k] * x[c, i - 1, j, k]
                elif px:
                    acc += wx[c, 0, j, k] * x[c, nx - 1, j, k]
                if i < nx - 1:
                    acc += wx[c, i + 1, j, k] * x[c, i + 1, j, k]
                elif px:
                    acc += wx[c, 0, j, k] * x[c, 0, j, k]
                jm, fm = j - 1, j
                if j == 0:
                    jm, fm = (ny - 1, 0) if py else (-1, 0)
                if jm >= 0:
                    val = x[c, i, jm, k] if j0 <= jm < j1 else snap[c, i, jm, k]
                    acc += wy[c, i, fm, k] * val
                jp, fp = j + 1, j + 1
                if j == ny - 1:
                    jp, fp = (0, 0) if py else (-1, 0)
                if jp >= 0:
                    val = x[c, i, jp, k] if j0 <= jp < j1 else snap[c, i, jp, k]
                    acc += wy[c, i, fp, k] * val
                if k > 0:
                    acc += wz[c, i, j, k] * x[c, i, j, k - 1]
                elif pz:
                    acc += wz[c, i, j, 0] * x[c, i, j, nz - 1]
                if k < nz - 1:
                    acc += wz[c, i, j, k + 1] * x[c, i, j, k + 1]
                elif pz:
                    acc += wz[c, i, j, 0] * x[c, i, j, 0]
                x[c, i, j, k] = acc * inv_diag[c, i, j, k]


@numba.njit(cache=True, inline="always")
def _slab(blk, blocks, ny):
    size = (ny + blocks - 1) // blocks
    j0 = min(ny, blk * size)
    return j0, min(ny, j0 + size)


@numba.njit(cache=True, parallel=True)
def block_sgs(r, inv_diag, wx, wy, wz, periodic, blocks, x, snap):
    """One block symmetric Gauss-Seidel sweep from zero (module docstring) into ``x``.

    Args:
        r: right-hand side (3, nx, ny, nz)
        inv_diag: the inverse of the operator's diagonal (3, nx, ny, nz)
        wx, wy, wz: :func:`face_weights`
        periodic: (3,) booleans, axis wraps
        blocks: slabs along y
        x: output (3, nx, ny, nz); snap: work array of the same shape (only the rows
            next to slab faces are used)
    """
    ny = r.shape[2]
    for task in numba.prange(3 * blocks):
        c, blk = task // blocks, task % blocks
        j0, j1 = _slab(blk, blocks, ny)
        if j0 < j1:
            _forward(c, j0, j1, r, inv_diag, wx, wy, wz, periodic, x)
    # the rows each slab reads from its neighbours in the backward sweep
    for blk in range(blocks):
        j0, j1 = _slab(blk, blocks, ny)
        if j0 < j1:
            for j in (j0, j1 - 1):
                snap[:, :, j, :] = x[:, :, j, :]
    for task in numba.prange(3 * blocks):
        c, blk = task // blocks, task % blocks
        j0, j1 = _slab(blk, blocks, ny)
        if j0 < j1:
            _backward(c, j0, j1, r, inv_diag, wx, wy, wz, periodic, x, snap)


def block_sgs_numpy(r, mats, shape, blocks):
    """Twin of :func:`block_sgs` on assembled operators: ``mats`` are the per-component
    CSR matrices (compact part plus the extra diagonal), ``r`` is (3, nx, ny, nz)."""
    from pyamg import amg_core

    nx, ny, nz = shape
    flat_j = np.indices(shape)[1].ravel()
    size = (ny + blocks - 1) // blocks
    x = np.zeros((3, int(np.prod(shape))))
    for c in range(3):
        A, b = mats[c].tocsr(), np.ascontiguousarray(r[c].ravel())
        slabs = [np.flatnonzero((flat_j >= blk * size) & (flat_j < (blk + 1) * size))
                 for blk in range(blocks)]
        slabs = [rows for rows in slabs if rows.size]
        for rows in slabs:  # forward, the rest of the grid at zero
            Ab = A[rows][:, rows].tocsr()
            xb = np.zeros(rows.size)
            amg_core.gauss_seidel(Ab.indptr, Ab.indices, Ab.data, xb, b[rows], 0, rows.size, 1)
            x[c, rows] = xb
        snap = x[c].copy()
        for rows in slabs:  # backward, the rest of the grid at the forward result
            Ab = A[rows][:, rows].tocsr()
            outside = np.setdiff1d(np.arange(A.shape[0]), rows)
            bb = b[rows] - A[rows][:, outside] @ snap[outside]
            xb = x[c, rows].copy()
            amg_core.gauss_seidel(Ab.indptr, Ab.indices, Ab.data, xb, bb, rows.size - 1, -1, -1)
            x[c, rows] = xb
    return x.reshape((3,) + tuple(shape))
