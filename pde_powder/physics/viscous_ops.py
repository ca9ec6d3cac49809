"""Viscous operator with frozen face viscosities, for semi-implicit stepping.

With the face viscosities (mu, kap) fixed, the viscous force density

    f(v) = -div(T_visc),  T_visc = -mu (grad v + grad v^T) - (kap - 2/3 mu) (div v) I

is linear in v (affine once the wall velocities enter through the ghost cells). It
uses exactly the face stencil of the fused kernel (:mod:`.face_stencil`), so with viscosities taken from the same v it
equals the viscous part of the fused rate; the tests use the fused kernel's numpy
twin (full rate minus the rate without viscous stress) as the independent reference.

Face arrays: ``vx`` has shape (3, nx+1, ny, nz) holding (mu, kap) in Pa s and the stick
fraction r (-) on the x-faces, ``vy`` (3, nx, ny+1, nz), ``vz`` (3, nx, ny, nz+1). r is 1
except on the faces of Coulomb friction walls (:mod:`.wall_rules`), where
:func:`face_viscosities` sets it with their viscosities (those of the stick trial) from
the state, as the fused kernel does; frozen with the viscosities, it makes the wall a
linear Robin condition (ghost ``(1 - 2 r) v + 2 r v_wall``) for the operators. The Newton
tangent keeps a friction face's viscosities and r frozen (its flow direction is 0 there):
the Coulomb law is not differentiated, so Newton converges linearly on friction faces.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .face_stencil import face_layout, normal_derivative, shear_flux, tangential_derivative
from .fv_reduced import cell_pressure, fill_ghosts, friction_faces
from .materials import KIND_POWDER, MAT_KIND, MAT_MU_CAP, MAT_SIN_PHI, material_viscosities
from .viscous_buffers import face_arrays, force_buffers, homogeneous_bc_par, tangent_arrays
from .wall_rules import BC_FRICTION, BC_PERIODIC, friction_arrays, has_friction


@numba.njit(inline="always", cache=True)
def _sym_index(p, q):
    """Slot of the symmetric pair (p, q) in the order xx, yy, zz, xy, yz, xz."""
    if p == q:
        return p
    if p + q == 1:
        return 3
    if p + q == 3:
        return 4
    return 5


@numba.njit(inline="always", cache=True)
def _grad_entry(row, L, R, b, a, sb, ib):
    """d v_c / d x_b on the face between flat cells L and R (normal ``a``) from the row
    ``row`` of component c, with the stencil of :mod:`.face_stencil` (``sb`` the stride of
    axis b, ``ib`` 1/dx_b)."""
    if b == a:
        return normal_derivative(row[L], row[R], ib)
    return tangential_derivative(row[L - sb], row[L + sb], row[R - sb], row[R + sb], ib)


@numba.njit(cache=True, parallel=True)
def _face_viscosities(a, flat, pcell, shape, inv_dx, mat, visc, tens):
    """Face viscosities (mu, kap) in Pa s of the padded state ``flat`` (cell pressures
    ``pcell``, Pa, of :func:`~pde_powder.physics.fv_kernel.cell_pressure`) on the faces
    normal to axis ``a`` into ``visc`` (2, nf0, nf1, nf2), and, unless ``tens`` is None (that
    branch is then compiled away), the unit flow direction ``N = M(g) / q`` (1, six slots
    xx, yy, zz, xy, yz, xz) of the frictional law into ``tens``, where
    ``M(g) = -sin^2(phi) (g + g^T) - (1 - 2/3 sin^2(phi)) (div v) I`` and the viscous stress
    is ``kap M(g)``. ``N`` is 0 where the law is not rate-dependent in that way (Newtonian,
    capped, P = 0 or q = 0): there the tangent is the frozen-viscosity operator.

    The nine gradient entries are scalars computed from 1D rows of ``flat`` (as in
    :func:`_viscous_flux`) with the stencil of :mod:`.face_stencil` and the laws of
    :mod:`.materials`, so the result is the fused kernel's to the last bit. This loop is not
    the fused kernel's (:mod:`.fv_reduced`): that one keeps a 3x3 gradient array per face,
    and with it (2D indexing of a runtime row) this loop took about twice as long."""
    st0, st1, sa, o0, o1, o2 = face_layout(a, shape)
    nf0, nf1, nf2 = visc.shape[1], visc.shape[2], visc.shape[3]
    kind = int(mat[MAT_KIND])
    # the flow direction N below is the powder law's; other kinds (newtonian, mu-i) get
    # N = 0: a Picard tangent (mu-i's N would need the mu'(I) terms)
    powder = kind == KIND_POWDER
    sin_phi = mat[MAT_SIN_PHI]
    s2 = sin_phi * sin_phi
    mu_cap = mat[MAT_MU_CAP]
    i0, i1, i2 = inv_dx[0], inv_dx[1], inv_dx[2]
    # 1D rows: with 2D indexing of a runtime row the loop took about twice as long
    u0, u1, u2 = flat[1], flat[2], flat[3]
    for i in numba.prange(nf0):
        for j in range(nf1):
            base = (i + o0) * st0 + (j + o1) * st1 + o2
            mu_row, kap_row = visc[0, i, j], visc[1, i, j]
            for k in range(nf2):
                L = base + k
                R = L + sa
                g00 = _grad_entry(u0, L, R, 0, a, st0, i0)
                g10 = _grad_entry(u1, L, R, 0, a, st0, i0)
                g20 = _grad_entry(u2, L, R, 0, a, st0, i0)
                g01 = _grad_entry(u0, L, R, 1, a, st1, i1)
                g11 = _grad_entry(u1, L, R, 1, a, st1, i1)
                g21 = _grad_entry(u2, L, R, 1, a, st1, i1)
                g02 = _grad_entry(u0, L, R, 2, a, 1, i2)
                g12 = _grad_entry(u1, L, R, 2, a, 1, i2)
                g22 = _grad_entry(u2, L, R, 2, a, 1, i2)
                divv = g00 + g11 + g22
                p_f = 0.5 * (pcell[L] + pcell[R])
                mu, kap = material_viscosities(kind, g00, g11, g22, 0.5 * (g01 + g10),
                                               0.5 * (g12 + g21), 0.5 * (g02 + g20), divv,
                                               p_f, mat)
                mu_row[k] = mu
                kap_row[k] = kap
                if tens is None:
                    continue
                live = powder and p_f > 0.0 and kap > 0.0 and math.isfinite(kap)
                if live and mu_cap > 0.0 and mu >= mu_cap:
                    live = False
                if live:
                    q = p_f / kap  # 1/s
                    diag = -(1.0 - 2.0 / 3.0 * s2) * divv
                    tens[0, i, j, k] = (-2.0 * s2 * g00 + diag) / q
                    tens[1, i, j, k] = (-2.0 * s2 * g11 + diag) / q
                    tens[2, i, j, k] = (-2.0 * s2 * g22 + diag) / q
                    tens[3, i, j, k] = -s2 * (g01 + g10) / q
                    tens[4, i, j, k] = -s2 * (g12 + g21) / q
                    tens[5, i, j, k] = -s2 * (g02 + g20) / q
                else:
                    for c in range(6):
                        tens[c, i, j, k] = 0.0


@numba.njit(cache=True, parallel=True)
def _viscous_flux(a, flat, shape, inv_dx, visc, flux, tens):
    """Viscous momentum flux (Pa) through the faces normal to axis ``a`` with the frozen
    face viscosities ``visc``, into ``flux`` (3, nf0, nf1, nf2): the viscous part of the
    fused kernel's face flux, written for speed. Of the nine face-gradient entries the flux
    needs only the three normal derivatives and four tangential ones (d v_a / d x_b and
    d v_b / d x_b for the two tangential axes b), each computed as scalars with the same
    stencil functions as the fused kernel (:mod:`.face_stencil`), so the inner loop over the
    contiguous axis has no temporary array. The fused kernel's loop (:mod:`.fv_reduced`)
    cannot serve here: its 3x3 gradient array and 2D indexing of a runtime axis kept this
    loop from being vectorised (2.5-3x longer, same arithmetic).

    With the flow directions ``tens`` of :func:`_face_viscosities` (not None) it is the
    linearised (Newton) flux ``kap [M(g) + N (N : g)]``, which needs all nine entries;
    ``tens=None`` compiles that branch away."""
    st0, st1, sa, o0, o1, o2 = face_layout(a, shape)
    if a == 0:
        b1, b2, s1, s2 = 1, 2, st1, 1
    elif a == 1:
        b1, b2, s1, s2 = 0, 2, st0, 1
    else:
        b1, b2, s1, s2 = 0, 1, st0, st1
    ia, i1, i2 = inv_dx[a], inv_dx[b1], inv_dx[b2]
    nf0, nf1, nf2 = visc.shape[1], visc.shape[2], visc.shape[3]
    ra, r1, r2 = 1 + a, 1 + b1, 1 + b2
    n_a1_slot, n_a2_slot, n_12_slot = _sym_index(a, b1), _sym_index(a, b2), _sym_index(b1, b2)
    # 1D rows for the contiguous inner loop: with the 2D/4D indexing of a runtime axis the
    # loop was not vectorised and took 2.5-3x longer (same arithmetic, same result)
    va, v1, v2 = flat[ra], flat[r1], flat[r2]
    for i in numba.prange(nf0):
        for j in range(nf1):
            base = (i + o0) * st0 + (j + o1) * st1 + o2
            mu_row, kap_row = visc[0, i, j], visc[1, i, j]
            out_a, out_1, out_2 = flux[a, i, j], flux[b1, i, j], flux[b2, i, j]
            if tens is not None:
                n_aa_row, n_11_row, n_22_row = tens[a, i, j], tens[b1, i, j], tens[b2, i, j]
                n_a1_row, n_a2_row = tens[n_a1_slot, i, j], tens[n_a2_slot, i, j]
                n_12_row = tens[n_12_slot, i, j]
            for k in range(nf2):
                L = base + k
                R = L + sa
                dn_a = normal_derivative(va[L], va[R], ia)
                dn_1 = normal_derivative(v1[L], v1[R], ia)
                dn_2 = normal_derivative(v2[L], v2[R], ia)
                # d v_a / d x_b1, d v_b1 / d x_b1, d v_a / d x_b2, d v_b2 / d x_b2
                ta_1 = tangential_derivative(va[L - s1], va[L + s1], va[R - s1], va[R + s1], i1)
                t1_1 = tangential_derivative(v1[L - s1], v1[L + s1], v1[R - s1], v1[R + s1], i1)
                ta_2 = tangential_derivative(va[L - s2], va[L + s2], va[R - s2], va[R + s2], i2)
                t2_2 = tangential_derivative(v2[L - s2], v2[L + s2], v2[R - s2], v2[R + s2], i2)
                # div v = grad[0, 0] + grad[1, 1] + grad[2, 2], in axis order
                if a == 0:
                    divv = dn_a + t1_1 + t2_2
                elif a == 1:
                    divv = t1_1 + dn_a + t2_2
                else:
                    divv = t1_1 + t2_2 + dn_a
                mu = mu_row[k]
                lam = kap_row[k] - 2.0 / 3.0 * mu
                f_a = shear_flux(mu, dn_a, dn_a) - lam * divv
                f_1 = shear_flux(mu, ta_1, dn_1)
                f_2 = shear_flux(mu, ta_2, dn_2)
                if tens is not None:
                    # d v_b1 / d x_b2 and d v_b2 / d x_b1, then N : g
                    t1_2 = tangential_derivative(v1[L - s2], v1[L + s2], v1[R - s2], v1[R + s2],
                                                 i2)
                    t2_1 = tangential_derivative(v2[L - s1], v2[L + s1], v2[R - s1], v2[R + s1],
                                                 i1)
                    n_a1 = n_a1_row[k]
                    n_a2 = n_a2_row[k]
                    n_aa = n_aa_row[k]
                    ng = (n_aa * dn_a + n_11_row[k] * t1_1 + n_22_row[k] * t2_2
                          + n_a1 * (ta_1 + dn_1) + n_a2 * (ta_2 + dn_2)
                          + n_12_row[k] * (t1_2 + t2_1))
                    kn = kap_row[k] * ng
                    f_a += kn * n_aa
                    f_1 += kn * n_a1
                    f_2 += kn * n_a2
                out_a[k] = f_a
                out_1[k] = f_1
                out_2[k] = f_2


@numba.njit(cache=True)
def _padded(eps, v, t, bc_kind, bc_par):
    n0, n1, n2 = v.shape[1], v.shape[2], v.shape[3]
    pad = np.empty((4, n0 + 2, n1 + 2, n2 + 2))
    pad[0, 1:-1, 1:-1, 1:-1] = eps
    pad[1:, 1:-1, 1:-1, 1:-1] = v
    fill_ghosts(pad, t, bc_kind, bc_par)
    return pad


@numba.njit(cache=True)
def _keep_friction_faces(a, bc_kind, w, visc, tens):
    """Copy (mu, kap, r) of the friction faces normal to ``a`` from ``w`` into ``visc`` and
    zero their flow directions (the tangent freezes them)."""
    for upper in (False, True):
        if bc_kind[2 * a + int(upper)] != BC_FRICTION:
            continue
        f = visc.shape[1 + a] - 1 if upper else 0
        for row in range(3):
            if a == 0:
                visc[row, f] = w[row, f]
            elif a == 1:
                visc[row, :, f] = w[row, :, f]
            else:
                visc[row, :, :, f] = w[row, :, :, f]
        if tens is not None:
            for row in range(6):
                if a == 0:
                    tens[row, f] = 0.0
                elif a == 1:
                    tens[row, :, f] = 0.0
                else:
                    tens[row, :, :, f] = 0.0


@numba.njit(cache=True)
def face_viscosities(state, t, dx, mat, bc_kind, bc_par, vx, vy, vz, tx=None, ty=None,
                     tz=None):
    """Fill (mu, kap) (Pa s) and the stick fraction r (-, module docstring) on all faces
    from ``state`` (4, nx, ny, nz) at time t (s), and the flow directions into
    ``tx, ty, tz`` if given (:func:`face_tangents`)."""
    pad = _padded(state[0], state[1:], t, bc_kind, bc_par)
    flat = pad.reshape((4, -1))
    shape = (state.shape[1], state.shape[2], state.shape[3])
    inv_dx = 1.0 / dx
    # once per cell, not twice per face on each axis: the powder law's two powers per
    # evaluation were most of this function's time
    pcell = np.empty(flat.shape[1])
    cell_pressure(flat, mat, pcell)
    vx[2] = 1.0
    vy[2] = 1.0
    vz[2] = 1.0
    friction = has_friction(bc_kind)
    wx, wy, wz = friction_arrays(shape, bc_kind)
    if friction:
        # the fused kernel's two passes: the rule on the stick trial, then its ghosts
        friction_faces(flat, pcell, shape, inv_dx, mat, bc_kind, bc_par, t, wx, 0)
        friction_faces(flat, pcell, shape, inv_dx, mat, bc_kind, bc_par, t, wy, 1)
        friction_faces(flat, pcell, shape, inv_dx, mat, bc_kind, bc_par, t, wz, 2)
        fill_ghosts(pad, t, bc_kind, bc_par, wx, wy, wz)
    _face_viscosities(0, flat, pcell, shape, inv_dx, mat, vx, tx)
    _face_viscosities(1, flat, pcell, shape, inv_dx, mat, vy, ty)
    _face_viscosities(2, flat, pcell, shape, inv_dx, mat, vz, tz)
    if friction:
        _keep_friction_faces(0, bc_kind, wx, vx, tx)
        _keep_friction_faces(1, bc_kind, wy, vy, ty)
        _keep_friction_faces(2, bc_kind, wz, vz, tz)


@numba.njit(cache=True, parallel=True)
def _force_into(v, t, dx, bc_kind, bc_par, vx, vy, vz, pad, fx, fy, fz, eps, scale, implicit,
                out, tx=None, ty=None, tz=None):
    """Shared body of :func:`viscous_force_into` (``implicit`` False: out = f),
    :func:`implicit_operator_into` (True: out = eps v - scale f, in the same last pass) and
    :func:`tangent_operator_into` (flow directions ``tx, ty, tz`` given: the Newton flux)."""
    n0, n1, n2 = v.shape[1], v.shape[2], v.shape[3]
    for c in range(3):
        for i in numba.prange(n0):
            for j in range(n1):
                pad[1 + c, i + 1, j + 1, 1:n2 + 1] = v[c, i, j]
    fill_ghosts(pad, t, bc_kind, bc_par, vx, vy, vz)
    flat = pad.reshape((4, -1))
    inv_dx = 1.0 / dx
    shape = (n0, n1, n2)
    _viscous_flux(0, flat, shape, inv_dx, vx, fx, tx)
    _viscous_flux(1, flat, shape, inv_dx, vy, fy, ty)
    _viscous_flux(2, flat, shape, inv_dx, vz, fz, tz)
    i0, i1, i2 = inv_dx[0], inv_dx[1], inv_dx[2]
    for i in numba.prange(n0):
        for c in range(3):
            for j in range(n1):
                # 1D rows, as in _viscous_flux, so that the loop over k is vectorised
                x_lo, x_hi, y_lo, y_hi = fx[c, i, j], fx[c, i + 1, j], fy[c, i, j], fy[c, i, j + 1]
                z_row, v_row, o_row = fz[c, i, j], v[c, i, j], out[c, i, j]
                if implicit:
                    e_row = eps[i, j]
                    for k in range(n2):
                        f = -((x_hi[k] - x_lo[k]) * i0 + (y_hi[k] - y_lo[k]) * i1
                              + (z_row[k + 1] - z_row[k]) * i2)
                        o_row[k] = e_row[k] * v_row[k] - scale * f
                else:
                    for k in range(n2):
                        o_row[k] = -((x_hi[k] - x_lo[k]) * i0 + (y_hi[k] - y_lo[k]) * i1
                                     + (z_row[k + 1] - z_row[k]) * i2)
    return out


@numba.njit(cache=True)
def viscous_force_into(v, t, dx, bc_kind, bc_par, vx, vy, vz, pad, fx, fy, fz, out):
    """:func:`viscous_force` into preallocated work arrays (the semi-implicit stepper calls
    it once per Krylov iteration; fresh arrays would be paged in on every call).

    Work arrays: ``pad`` (4, nx+2, ny+2, nz+2), ``fx`` (3, nx+1, ny, nz), ``fy``
    (3, nx, ny+1, nz), ``fz`` (3, nx, ny, nz+1); the result goes to ``out`` (3, nx, ny, nz),
    which is returned. Row 0 of ``pad`` (eps) is not read by the viscous flux."""
    return _force_into(v, t, dx, bc_kind, bc_par, vx, vy, vz, pad, fx, fy, fz,
                       np.empty((1, 1, 1)), 0.0, False, out)


@numba.njit(cache=True)
def implicit_operator_into(v, eps, scale, t, dx, bc_kind, bc_par, vx, vy, vz, pad, fx, fy, fz,
                           out):
    """The semi-implicit momentum operator ``eps v - scale f(v)`` (``scale = dt / rho_s``,
    m^3 s / kg; eps (nx, ny, nz)) into ``out`` in one pass after the fluxes, with the work
    arrays of :func:`viscous_force_into`; its numpy twin is that expression with
    :func:`viscous_force`."""
    return _force_into(v, t, dx, bc_kind, bc_par, vx, vy, vz, pad, fx, fy, fz, eps, scale, True,
                       out)


@numba.njit(cache=True)
def tangent_operator_into(v, eps, scale, t, dx, bc_kind, bc_par, vx, vy, vz, tx, ty, tz, pad,
                          fx, fy, fz, out):
    """The Newton (Jacobian) operator of the semi-implicit momentum equation,
    ``eps v - scale f'(v)``, where ``f'`` is the derivative of the frictional viscous force
    at the velocity whose face viscosities ``vx, vy, vz`` and flow directions ``tx, ty, tz``
    :func:`face_tangents` computed (``bc_par`` homogeneous: ``v`` is a correction).
    Work arrays as :func:`implicit_operator_into`. Its reference in the tests is the
    central difference of the fused kernel's numpy twin."""
    return _force_into(v, t, dx, bc_kind, bc_par, vx, vy, vz, pad, fx, fy, fz, eps, scale, True,
                       out, tx, ty, tz)


@numba.njit(cache=True)
def face_tangents(state, t, dx, mat, bc_kind, bc_par, vx, vy, vz, tx, ty, tz):
    """Fill (mu, kap) (Pa s) and the flow directions N (-) of :func:`_face_viscosities` on all
    faces from ``state`` (4, nx, ny, nz) at time t (s); ``tx`` has shape (6, nx+1, ny, nz),
    ``ty`` (6, nx, ny+1, nz), ``tz`` (6, nx, ny, nz+1) (:func:`tangent_arrays`)."""
    face_viscosities(state, t, dx, mat, bc_kind, bc_par, vx, vy, vz, tx, ty, tz)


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


__all__ = ["BC_PERIODIC", "face_arrays", "force_buffers", "viscous_force_into",
           "implicit_operator_into", "face_viscosities", "homogeneous_bc_par",
           "viscous_force", "face_tangents", "tangent_arrays", "tangent_operator_into"]
