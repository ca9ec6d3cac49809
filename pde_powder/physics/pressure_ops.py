"""The kernel's discrete divergence and pressure gradient as sparse matrices, for the
consistent implicit pressure of the semi-implicit stepper.

The fused kernel (:mod:`pde_powder.physics.fv_kernel`) updates eps with the divergence
of the face mass fluxes and forces the momentum with the gradient of the face pressures:

- ``D(v)``, cells -> cells: ``sum_a [m_a(i+1/2) - m_a(i-1/2)] / dx_a`` with the mass flux
  ``m_a = eps_f * (v_a,L + v_a,R) / 2`` on interior and periodic faces and ``m_a = 0`` on
  the non-periodic boundary faces (impermeable walls and free surfaces), so that the
  continuity step is ``eps^{n+1} = eps^n - dt D(v)``;
- ``G_a(q)``, cells -> cells: ``[q_f(i+1/2) - q_f(i-1/2)] / dx_a`` with the face mean
  ``q_f = (q_L + q_R) / 2`` and a ghost value equal to the interior one on non-periodic
  sides (the kernel's zero-normal-gradient ghost eps gives exactly that face pressure).

With these, the pressure of the new step linearised about eps^n,
``P^{n+1} ~ P^n + P'(eps^n) (eps^{n+1} - eps^n) = P^n - dt P' D(v)``, enters the momentum
equation as the term ``(dt^2 / rho_s) G(P' D(v))``: a grad-div operator built from the
*same* divergence that moves eps. (A face bulk viscosity ``dt eps P'`` is not the same
thing: it penalises the face divergence of the viscous stencil, which the continuity
update never sees, and it locks nearly incompressible flow.)

Ordering: cells in C order over (nx, ny, nz); velocity vectors stacked by component,
``v.reshape(3 * n_cells)`` of an array (3, nx, ny, nz). The matrices are plain scipy
sparse products, checked in the tests against the fused kernel itself.
"""

from __future__ import annotations

import numba
import numpy as np
import scipy.sparse as sp

from .fv_kernel import BC_PERIODIC


def _kron_axis(op1d: sp.spmatrix, shape, a: int) -> sp.csr_matrix:
    """The 1D operator ``op1d`` acting along axis ``a`` of a C-ordered ``shape`` array."""
    before = int(np.prod(shape[:a], dtype=int))
    after = int(np.prod(shape[a + 1:], dtype=int))
    return sp.kron(sp.kron(sp.identity(before), op1d), sp.identity(after)).tocsr()


def _one_d(n: int, periodic: bool):
    """1D (face mean for the mass flux, face mean with ghost = interior, face difference).

    Non-periodic: n + 1 faces, face f between cells f-1 and f; the mass-flux mean has
    zero boundary rows. Periodic: n faces, face f between cells f and f+1 (mod n).
    """
    if periodic:
        f = np.arange(n)
        avg = sp.coo_matrix((np.full(2 * n, 0.5), (np.r_[f, f], np.r_[f, (f + 1) % n])),
                            shape=(n, n)).tocsr()
        diff = sp.coo_matrix((np.r_[np.ones(n), -np.ones(n)], (np.r_[f, f], np.r_[f, (f - 1) % n])),
                             shape=(n, n)).tocsr()
        return avg, avg, diff
    inner = np.arange(1, n)
    avg_m = sp.coo_matrix((np.full(2 * (n - 1), 0.5), (np.r_[inner, inner], np.r_[inner - 1, inner])),
                          shape=(n + 1, n)).tocsr()
    avg_g = (avg_m + sp.coo_matrix(([1.0, 1.0], ([0, n], [0, n - 1])), shape=(n + 1, n))).tocsr()
    c = np.arange(n)
    diff = sp.coo_matrix((np.r_[np.ones(n), -np.ones(n)], (np.r_[c, c], np.r_[c + 1, c])),
                         shape=(n, n + 1)).tocsr()
    return avg_m, avg_g, diff


class PressureOperators:
    """Sparse D (divergence of the mass flux) and G (pressure gradient) of one grid.

    Args:
        shape: cells (nx, ny, nz)
        dx: cell sizes (m)
        bc_kind: side codes (x-, x+, y-, y+, z-, z+) of :mod:`~pde_powder.physics.fv_kernel`
    """

    def __init__(self, shape, dx, bc_kind):
        self.shape = tuple(int(n) for n in shape)
        self.n_cells = int(np.prod(self.shape))
        dx = np.asarray(dx, dtype=float)
        self.dx = dx
        self.periodic = np.array([bc_kind[2 * a] == BC_PERIODIC for a in range(3)])
        self._avg_m, self._avg_g, self._diff = [], [], []
        for a in range(3):
            avg_m, avg_g, diff = _one_d(self.shape[a], bc_kind[2 * a] == BC_PERIODIC)
            self._avg_m.append(_kron_axis(avg_m, self.shape, a))
            self._avg_g.append(_kron_axis(avg_g, self.shape, a))
            self._diff.append(_kron_axis(diff, self.shape, a) / dx[a])
        # G_a = diff_a avg_g_a does not depend on the state
        self.G = [(self._diff[a] @ self._avg_g[a]).tocsr() for a in range(3)]

    def divergence(self, eps: np.ndarray) -> list[sp.csr_matrix]:
        """The blocks D_a (1/m) with ``D(v) = sum_a D_a v_a`` for the face fractions of
        ``eps`` (nx, ny, nz)."""
        e = np.asarray(eps, dtype=float).ravel()
        return [(self._diff[a] @ sp.diags(self._avg_g[a] @ e) @ self._avg_m[a]).tocsr()
                for a in range(3)]

    def grad_div(self, eps: np.ndarray, stiffness: np.ndarray, coef: float) -> "GradDiv":
        """The operator ``coef * G(P' D(.))`` of a velocity, with ``P' = stiffness`` (Pa)
        per cell and ``coef = dt^2 / rho_s``; see :class:`GradDiv`."""
        return GradDiv(self, eps, np.asarray(stiffness, float) * coef)


@numba.njit(inline="always", cache=True)
def _neighbours(i, n, periodic):
    """(lower, upper) neighbour of cell i on an axis of n cells; -1 beyond a wall."""
    lo = i - 1
    hi = i + 1
    if lo < 0:
        lo = n - 1 if periodic else -1
    if hi >= n:
        hi = 0 if periodic else -1
    return lo, hi


@numba.njit(cache=True, parallel=True)
def grad_div_apply(v, eps, k, dx, periodic, q, out, subtract=False):
    """``out = G(k D(v))`` (fused; ``q`` is work space of eps's shape); with ``subtract``
    ``out -= G(k D(v))`` instead (the stepper's matvec, without a temporary).

    Args:
        v: velocity (3, nx, ny, nz) (m/s)
        eps: volume fraction (nx, ny, nz) at which D's face fractions are taken
        k: per-cell weight (nx, ny, nz), e.g. ``theta^2 dt^2 P' / rho_s`` (m^2)
        dx: cell sizes (m)
        periodic: (3,) booleans, axis periodic or not
    """
    n0, n1, n2 = eps.shape
    dx0, dx1, dx2 = dx[0], dx[1], dx[2]
    # row by row along z, the x and y neighbours as whole rows, so that the inner loop
    # over the contiguous axis is simple enough to vectorise (about 1.5x faster on the
    # 1 mm grid than per-cell neighbour lookups); same arithmetic per cell
    for i_ in numba.prange(n0):
        i = np.int64(i_)
        ilo, ihi = _neighbours(i, n0, periodic[0])
        for j in range(n1):
            jlo, jhi = _neighbours(j, n1, periodic[1])
            e, vx, vy, vz, kr, qr = eps[i, j], v[0, i, j], v[1, i, j], v[2, i, j], k[i, j], q[i, j]
            # the neighbour rows (the cell's own row where there is none; then unread)
            e_xh, v_xh = eps[max(ihi, 0), j], v[0, max(ihi, 0), j]
            e_xl, v_xl = eps[max(ilo, 0), j], v[0, max(ilo, 0), j]
            e_yh, v_yh = eps[i, max(jhi, 0)], v[1, i, max(jhi, 0)]
            e_yl, v_yl = eps[i, max(jlo, 0)], v[1, i, max(jlo, 0)]
            for m in range(n2):
                flux_hi = 0.25 * (e[m] + e_xh[m]) * (vx[m] + v_xh[m]) if ihi >= 0 else 0.0
                flux_lo = 0.25 * (e[m] + e_xl[m]) * (vx[m] + v_xl[m]) if ilo >= 0 else 0.0
                div = 0.0
                div += (flux_hi - flux_lo) / dx0
                flux_hi = 0.25 * (e[m] + e_yh[m]) * (vy[m] + v_yh[m]) if jhi >= 0 else 0.0
                flux_lo = 0.25 * (e[m] + e_yl[m]) * (vy[m] + v_yl[m]) if jlo >= 0 else 0.0
                div += (flux_hi - flux_lo) / dx1
                mlo, mhi = _neighbours(m, n2, periodic[2])
                flux_hi = 0.25 * (e[m] + e[mhi]) * (vz[m] + vz[mhi]) if mhi >= 0 else 0.0
                flux_lo = 0.25 * (e[m] + e[mlo]) * (vz[m] + vz[mlo]) if mlo >= 0 else 0.0
                div += (flux_hi - flux_lo) / dx2
                qr[m] = kr[m] * div
    for i_ in numba.prange(n0):
        i = np.int64(i_)
        ilo, ihi = _neighbours(i, n0, periodic[0])
        for j in range(n1):
            jlo, jhi = _neighbours(j, n1, periodic[1])
            qr = q[i, j]
            q_xh = q[ihi, j] if ihi >= 0 else qr
            q_xl = q[ilo, j] if ilo >= 0 else qr
            q_yh = q[i, jhi] if jhi >= 0 else qr
            q_yl = q[i, jlo] if jlo >= 0 else qr
            ox, oy, oz = out[0, i, j], out[1, i, j], out[2, i, j]
            for m in range(n2):
                gx = 0.5 * (q_xh[m] - q_xl[m]) / dx0
                gy = 0.5 * (q_yh[m] - q_yl[m]) / dx1
                mlo, mhi = _neighbours(m, n2, periodic[2])
                q_hi = qr[mhi] if mhi >= 0 else qr[m]
                q_lo = qr[mlo] if mlo >= 0 else qr[m]
                gz = 0.5 * (q_hi - q_lo) / dx2
                if subtract:
                    ox[m] -= gx
                    oy[m] -= gy
                    oz[m] -= gz
                else:
                    ox[m] = gx
                    oy[m] = gy
                    oz[m] = gz
    return out


class GradDiv:
    """``y -> G(k D(y))`` with the per-cell weight ``k = coef * P'`` folded in.

    ``apply`` (stacked velocity, 3 n) runs the fused numba kernel :func:`grad_div_apply`;
    ``apply_sparse`` is its scipy twin from the assembled D and G. ``diagonal_blocks`` are
    the component-a-on-component-a blocks ``G_a k D_a`` (one sparse matrix per component),
    which a preconditioner adds to its compact operator.
    """

    def __init__(self, ops: PressureOperators, eps, k):
        self.ops = ops
        self.shape = ops.shape
        self.eps = np.ascontiguousarray(eps, dtype=float)
        self.k = np.ascontiguousarray(k, dtype=float).reshape(self.shape)
        self.n = self.k.size
        self._D = None
        self._q = np.empty(self.shape)
        self._out = np.empty((3,) + self.shape)

    @property
    def D(self):
        if self._D is None:
            self._D = self.ops.divergence(self.eps)
        return self._D

    def apply(self, y: np.ndarray) -> np.ndarray:
        v = np.ascontiguousarray(y).reshape((3,) + self.shape)
        grad_div_apply(v, self.eps, self.k, self.ops.dx, self.ops.periodic, self._q, self._out)
        return self._out.ravel().copy()

    def subtract_from(self, y: np.ndarray, out: np.ndarray) -> np.ndarray:
        """``out -= G(k D(y))`` in place (``out`` (3, nx, ny, nz) contiguous); returns out."""
        v = np.ascontiguousarray(y).reshape((3,) + self.shape)
        grad_div_apply(v, self.eps, self.k, self.ops.dx, self.ops.periodic, self._q, out, True)
        return out

    def scalar_sparse(self, y: np.ndarray) -> np.ndarray:
        """``k D(y)`` per cell from the sparse blocks."""
        n = self.n
        return self.k.ravel() * sum(self.D[a] @ y[a * n:(a + 1) * n] for a in range(3))

    def apply_sparse(self, y: np.ndarray) -> np.ndarray:
        q = self.scalar_sparse(y)
        return np.concatenate([self.ops.G[a] @ q for a in range(3)])

    def diagonal_blocks(self) -> list[sp.csr_matrix]:
        kd = sp.diags(self.k.ravel())
        return [(self.ops.G[a] @ kd @ self.D[a]).tocsr() for a in range(3)]


__all__ = ["GradDiv", "PressureOperators", "grad_div_apply"]
