"""Viscous operator with frozen face viscosities, for semi-implicit stepping.

With the face viscosities (mu, kap) fixed, the viscous force density

    f(v) = -div(T_visc),  T_visc = -mu (grad v + grad v^T) - (kap - 2/3 mu) (div v) I

is linear in v (affine once the wall velocities enter through the ghost cells). It
uses exactly the face-gradient stencil of the fused kernel
(:mod:`pde_powder.physics.fv_kernel`), so with viscosities taken from the same v it
equals the viscous part of the fused rate; the tests use the fused kernel's numpy
twin (full rate minus the rate without viscous stress) as the independent reference.

Face arrays: ``vx`` has shape (2, nx+1, ny, nz) holding (mu, kap) in Pa s on the
x-faces, ``vy`` (2, nx, ny+1, nz), ``vz`` (2, nx, ny, nz+1).
"""

from __future__ import annotations

import numba
import numpy as np

from .fv_kernel import (
    BC_PERIODIC,
    _cell_pressure,
    _face_gradient,
    _face_layout,
    _face_viscosity,
    fill_ghosts,
)


@numba.njit(cache=True, parallel=True)
def _faces(a, flat, shape, inv_dx, mat, mode, visc, flux):
    """mode 0: face viscosities of the padded state ``flat`` into ``visc``;
    mode 1: viscous momentum flux (Pa) with the given ``visc`` into ``flux``."""
    st0, st1, sa, o0, o1, o2 = _face_layout(a, shape)
    strides = (st0, st1, 1)
    nf0, nf1, nf2 = visc.shape[1], visc.shape[2], visc.shape[3]
    for i in numba.prange(nf0):
        grad = np.empty((3, 3))
        for j in range(nf1):
            for k in range(nf2):
                L = (i + o0) * st0 + (j + o1) * st1 + (k + o2)
                R = L + sa
                _face_gradient(flat, 1, L, R, a, strides, inv_dx, grad)
                divv = grad[0, 0] + grad[1, 1] + grad[2, 2]
                if mode == 0:
                    p_l = _cell_pressure(flat[0, L], mat)
                    p_r = _cell_pressure(flat[0, R], mat)
                    mu, kap = _face_viscosity(grad, divv, 0.5 * (p_l + p_r), mat)
                    visc[0, i, j, k] = mu
                    visc[1, i, j, k] = kap
                else:
                    mu = visc[0, i, j, k]
                    lam = visc[1, i, j, k] - 2.0 / 3.0 * mu
                    for c in range(3):
                        t_ac = -mu * (grad[a, c] + grad[c, a])
                        if c == a:
                            t_ac -= lam * divv
                        flux[c, i, j, k] = t_ac


@numba.njit(cache=True)
def _padded(eps, v, t, bc_kind, bc_par):
    n0, n1, n2 = v.shape[1], v.shape[2], v.shape[3]
    pad = np.empty((4, n0 + 2, n1 + 2, n2 + 2))
    pad[0, 1:-1, 1:-1, 1:-1] = eps
    pad[1:, 1:-1, 1:-1, 1:-1] = v
    fill_ghosts(pad, t, bc_kind, bc_par)
    return pad


@numba.njit(cache=True)
def face_viscosities(state, t, dx, mat, bc_kind, bc_par, vx, vy, vz):
    """Fill (mu, kap) (Pa s) on all faces from ``state`` (4, nx, ny, nz) at time t (s)."""
    pad = _padded(state[0], state[1:], t, bc_kind, bc_par)
    flat = pad.reshape((4, -1))
    shape = (state.shape[1], state.shape[2], state.shape[3])
    inv_dx = 1.0 / dx
    dummy = np.empty((3, 1, 1, 1))
    _faces(0, flat, shape, inv_dx, mat, 0, vx, dummy)
    _faces(1, flat, shape, inv_dx, mat, 0, vy, dummy)
    _faces(2, flat, shape, inv_dx, mat, 0, vz, dummy)


@numba.njit(cache=True, parallel=True)
def viscous_force_into(v, t, dx, bc_kind, bc_par, vx, vy, vz, pad, fx, fy, fz, out):
    """:func:`viscous_force` into preallocated work arrays (the semi-implicit stepper calls
    it once per Krylov iteration; fresh arrays would be paged in on every call).

    Work arrays: ``pad`` (4, nx+2, ny+2, nz+2), ``fx`` (3, nx+1, ny, nz), ``fy``
    (3, nx, ny+1, nz), ``fz`` (3, nx, ny, nz+1); the result goes to ``out`` (3, nx, ny, nz),
    which is returned. Row 0 of ``pad`` (eps) is not read by the viscous flux."""
    n0, n1, n2 = v.shape[1], v.shape[2], v.shape[3]
    for c in range(3):
        for i in numba.prange(n0):
            for j in range(n1):
                for k in range(n2):
                    pad[1 + c, i + 1, j + 1, k + 1] = v[c, i, j, k]
    fill_ghosts(pad, t, bc_kind, bc_par)
    flat = pad.reshape((4, -1))
    inv_dx = 1.0 / dx
    mat = np.zeros(16)
    _faces(0, flat, (n0, n1, n2), inv_dx, mat, 1, vx, fx)
    _faces(1, flat, (n0, n1, n2), inv_dx, mat, 1, vy, fy)
    _faces(2, flat, (n0, n1, n2), inv_dx, mat, 1, vz, fz)
    for i in numba.prange(n0):
        for j in range(n1):
            for k in range(n2):
                for c in range(3):
                    out[c, i, j, k] = -((fx[c, i + 1, j, k] - fx[c, i, j, k]) * inv_dx[0]
                                        + (fy[c, i, j + 1, k] - fy[c, i, j, k]) * inv_dx[1]
                                        + (fz[c, i, j, k + 1] - fz[c, i, j, k]) * inv_dx[2])
    return out


@numba.njit(cache=True)
def viscous_force(v, t, dx, bc_kind, bc_par, vx, vy, vz):
    """Viscous force density -div(T_visc) (Pa/m) of velocity ``v`` (3, nx, ny, nz) with
    frozen face viscosities; walls move as ``bc_par`` says at time t (s)."""
    n0, n1, n2 = v.shape[1], v.shape[2], v.shape[3]
    pad = np.zeros((4, n0 + 2, n1 + 2, n2 + 2))
    fx = np.empty((3, n0 + 1, n1, n2))
    fy = np.empty((3, n0, n1 + 1, n2))
    fz = np.empty((3, n0, n1, n2 + 1))
    return viscous_force_into(v, t, dx, bc_kind, bc_par, vx, vy, vz, pad, fx, fy, fz,
                              np.empty_like(v))


def force_buffers(shape):
    """Work arrays (pad, fx, fy, fz, out) of :func:`viscous_force_into` for ``shape``."""
    n0, n1, n2 = shape
    return (np.zeros((4, n0 + 2, n1 + 2, n2 + 2)), np.empty((3, n0 + 1, n1, n2)),
            np.empty((3, n0, n1 + 1, n2)), np.empty((3, n0, n1, n2 + 1)), np.empty((3, n0, n1, n2)))


def face_arrays(shape) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Empty (mu, kap) face arrays for a grid of ``shape`` (nx, ny, nz)."""
    n0, n1, n2 = shape
    return (np.empty((2, n0 + 1, n1, n2)), np.empty((2, n0, n1 + 1, n2)),
            np.empty((2, n0, n1, n2 + 1)))


def homogeneous_bc_par(bc_par: np.ndarray) -> np.ndarray:
    """The same boundaries with every wall at rest (the linear part of f)."""
    par = bc_par.copy()
    par[:, 0] = 0.0
    return par


__all__ = ["BC_PERIODIC", "face_arrays", "force_buffers", "viscous_force_into", "face_viscosities", "homogeneous_bc_par",
           "viscous_force"]
