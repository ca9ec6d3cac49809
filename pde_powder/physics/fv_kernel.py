"""Fused finite-volume kernel for the coupled continuity-momentum system.

Discretisation (cell-centred, collocated, conservative):

- the state is padded by one ghost layer; ghost cells are filled axis by axis
  over the full extent of the other axes, so edge and corner ghosts hold the
  boundary condition of the later axis applied to the ghost of the earlier one
  (exactly the periodic image where an axis is periodic);
- every face carries a mass flux ``eps_f u_n`` and a momentum flux
  ``rho_s eps_f u_n v_f + T_f . n``; ``T_f`` is built from the velocity gradient
  *at the face* (compact normal difference, averaged central differences along
  the face), so viscosities live on faces, momentum is conserved and the
  velocity has no odd-even decoupling; the face pressure is the mean of the
  two cell pressures;
- non-periodic boundaries are impermeable: their mass and advective fluxes are
  exactly zero, so the total mass changes only by round-off;
- the velocity rate follows from the momentum rate by the discrete product
  rule: ``dv/dt = (R_m / rho_s - v deps/dt) / eps + g``.

Codes used by the kernel (packed by the model layer):

- ``mat``: float array, see ``MAT_*`` indices; ``mat[MAT_KIND]`` is 0 for
  the Newtonian fluid and 1 for the frictional powder; ``mat[MAT_VISCOUS]`` is 1
  for the full rate and 0 to leave out the viscous stress (the explicit part
  of a semi-implicit step).
- ``bc_kind[side]`` for sides (x-, x+, y-, y+, z-, z+): ``BC_PERIODIC``,
  ``BC_WALL`` (velocity = speed s(t) direction, no slip relative to the
  wall), ``BC_FREE_SURFACE`` (normal velocity 0, zero normal derivative of the
  tangential components).
- ``bc_par[side]``: speed (m/s), direction (3), waveform code, period (s),
  phase (s).

The numpy twin :func:`evolution_rate_np` is written independently with array
slicing and serves as the reference in tests.
"""

from __future__ import annotations

import numba
import numpy as np

from .rheology import (
    frictional_viscosities,
    frictional_viscosities_np,
    j2_invariant,
    j2_invariant_np,
    pressure,
    pressure_newtonian,
    pressure_newtonian_np,
    pressure_np,
)
from .waveforms import waveform_value, waveform_value_np

BC_PERIODIC, BC_WALL, BC_FREE_SURFACE = 0, 1, 2

(MAT_KIND, MAT_RHO_S, MAT_MU_N, MAT_C, MAT_EPS0, MAT_FR, MAT_EPS_MIN, MAT_EPS_MAX,
 MAT_ETA, MAT_P, MAT_DELTA, MAT_SIN_PHI, MAT_GDOT_MIN, MAT_MU_CAP, MAT_VISCOUS) = range(15)
MAT_SIZE = 15
KIND_NEWTONIAN, KIND_POWDER = 0, 1


# ----------------------------------------------------------------------------
# ghost cells
# ----------------------------------------------------------------------------
@numba.njit(cache=True)
def _fill_side(view, axis, upper, kind, par, t):
    """Fill one ghost layer of ``view`` (axis moved to position 1)."""
    n = view.shape[1] - 2
    g = n + 1 if upper else 0
    a = n if upper else 1
    s = waveform_value(int(par[4]), t, par[5], par[6])
    for p in range(view.shape[2]):
        for q in range(view.shape[3]):
            view[0, g, p, q] = view[0, a, p, q]  # eps: zero normal gradient
            for c in range(3):
                if kind == BC_WALL:
                    w = par[0] * s * par[1 + c]
                    view[1 + c, g, p, q] = 2.0 * w - view[1 + c, a, p, q]
                elif c == axis:  # free surface, normal component
                    view[1 + c, g, p, q] = -view[1 + c, a, p, q]
                else:  # free surface, tangential components
                    view[1 + c, g, p, q] = view[1 + c, a, p, q]


@numba.njit(cache=True)
def fill_ghosts(pad, t, bc_kind, bc_par):
    """Fill all ghost cells (faces, edges, corners) of the padded state ``pad``.

    Args:
        pad: array (4, nx+2, ny+2, nz+2); the interior holds eps and v
        t (float): time in s (for moving walls)
        bc_kind, bc_par: boundary codes, see module docstring
    """
    for axis in range(3):
        if axis == 0:
            view = pad
        elif axis == 1:
            view = pad.transpose(0, 2, 1, 3)
        else:
            view = pad.transpose(0, 3, 2, 1)
        n = view.shape[1] - 2
        if bc_kind[2 * axis] == BC_PERIODIC:
            view[:, 0] = view[:, n]
            view[:, n + 1] = view[:, 1]
        else:
            _fill_side(view, axis, False, bc_kind[2 * axis], bc_par[2 * axis], t)
            _fill_side(view, axis, True, bc_kind[2 * axis + 1], bc_par[2 * axis + 1], t)


# ----------------------------------------------------------------------------
# face fluxes
# ----------------------------------------------------------------------------
@numba.njit(inline="always", cache=True)
def _face_viscosity(grad, divv, p_f, mat):
    """(mu, kap) in Pa s on a face from its velocity gradient, divergence and pressure."""
    if mat[MAT_KIND] == KIND_POWDER:
        # D = -sym(grad v); J2 is even in D so the sign does not matter
        j2 = j2_invariant(
            grad[0, 0], grad[1, 1], grad[2, 2],
            0.5 * (grad[0, 1] + grad[1, 0]),
            0.5 * (grad[1, 2] + grad[2, 1]),
            0.5 * (grad[0, 2] + grad[2, 0]),
        )
        return frictional_viscosities(p_f, j2, divv, mat[MAT_SIN_PHI], mat[MAT_GDOT_MIN],
                                      mat[MAT_MU_CAP])
    return mat[MAT_MU_N], 0.0


@numba.njit(inline="always", cache=True)
def _face_layout(a, shape):
    """Flat-index layout of the faces normal to axis ``a`` on a padded grid of interior
    ``shape``: strides st0, st1 of axes 0, 1 (axis 2 has stride 1), the stride along a,
    and the offsets o0, o1, o2 of the left cell of face 0."""
    st0 = (shape[1] + 2) * (shape[2] + 2)
    st1 = shape[2] + 2
    sa = st0 if a == 0 else (st1 if a == 1 else 1)
    return st0, st1, sa, (0 if a == 0 else 1), (0 if a == 1 else 1), (0 if a == 2 else 1)


@numba.njit(inline="always", cache=True)
def _face_gradient(flat, off, L, R, a, strides, inv_dx, grad):
    """grad[c, b] = d v_c / d x_b on the face between flat cells L and R (normal a);
    velocity components start at row ``off`` of ``flat``."""
    for b in range(3):
        if b == a:
            for c in range(3):
                grad[c, b] = (flat[off + c, R] - flat[off + c, L]) * inv_dx[b]
        else:
            sb = strides[b]
            for c in range(3):
                grad[c, b] = 0.25 * inv_dx[b] * (
                    flat[off + c, L + sb] - flat[off + c, L - sb]
                    + flat[off + c, R + sb] - flat[off + c, R - sb]
                )


@numba.njit(cache=True, parallel=True)
def _faces_along(a, flat, pcell, shape, inv_dx, mat, periodic, flux):
    """Fluxes through the faces normal to axis ``a`` into ``flux`` (4, nf0, nf1, nf2)."""
    st0, st1, sa, o0, o1, o2 = _face_layout(a, shape)
    strides = (st0, st1, 1)
    nf0, nf1, nf2 = flux.shape[1], flux.shape[2], flux.shape[3]
    n_a = shape[a]
    rho_s = mat[MAT_RHO_S]
    viscous = mat[MAT_VISCOUS] != 0.0
    is_periodic = periodic[a]
    for i in numba.prange(nf0):
        grad = np.empty((3, 3))
        for j in range(nf1):
            for k in range(nf2):
                L = (i + o0) * st0 + (j + o1) * st1 + (k + o2)
                R = L + sa
                f_idx = i if a == 0 else (j if a == 1 else k)
                boundary = (not is_periodic) and (f_idx == 0 or f_idx == n_a)
                _face_gradient(flat, 1, L, R, a, strides, inv_dx, grad)
                divv = grad[0, 0] + grad[1, 1] + grad[2, 2]
                p_f = 0.5 * (pcell[L] + pcell[R])
                mu, kap = _face_viscosity(grad, divv, p_f, mat)
                if not viscous:
                    mu = 0.0
                    kap = 0.0
                lam = kap - 2.0 / 3.0 * mu
                eps_f = 0.5 * (flat[0, L] + flat[0, R])
                u_n = 0.5 * (flat[1 + a, L] + flat[1 + a, R])
                m = 0.0 if boundary else eps_f * u_n
                flux[0, i, j, k] = m
                for c in range(3):
                    # T_ac = P delta_ac + 2 mu D_ac - lam divv delta_ac, D = -sym(grad v)
                    t_ac = -mu * (grad[a, c] + grad[c, a])
                    if c == a:
                        t_ac += p_f - lam * divv
                    v_f = 0.5 * (flat[1 + c, L] + flat[1 + c, R])
                    flux[1 + c, i, j, k] = rho_s * m * v_f + t_ac


@numba.njit(inline="always", cache=True)
def _cell_pressure(eps, mat):
    """Pressure (Pa) of the material ``mat`` at volume fraction ``eps``."""
    if mat[MAT_KIND] == KIND_POWDER:
        return pressure(eps, mat[MAT_FR], mat[MAT_EPS_MIN], mat[MAT_EPS_MAX], mat[MAT_ETA],
                        mat[MAT_P], mat[MAT_DELTA])
    return pressure_newtonian(eps, mat[MAT_RHO_S], mat[MAT_C], mat[MAT_EPS0])


@numba.njit(cache=True)
def cell_pressure(flat, mat, out):
    """Pressure (Pa) of every padded cell from its eps."""
    for idx in range(flat.shape[1]):
        out[idx] = _cell_pressure(flat[0, idx], mat)


@numba.njit(cache=True)
def face_fluxes(state, t, dx, mat, bc_kind, bc_par, fx, fy, fz):
    """Fill the face flux arrays for ``state`` (4, nx, ny, nz) at time ``t`` (s).

    ``fx`` has shape (4, nx+1, ny, nz), ``fy`` (4, nx, ny+1, nz), ``fz`` (4, nx, ny, nz+1).
    Component 0 is the volume-fraction flux (m/s), 1..3 the momentum flux (Pa).
    """
    n0, n1, n2 = state.shape[1], state.shape[2], state.shape[3]
    pad = np.empty((4, n0 + 2, n1 + 2, n2 + 2))
    pad[:, 1:-1, 1:-1, 1:-1] = state
    fill_ghosts(pad, t, bc_kind, bc_par)
    flat = pad.reshape((4, -1))
    pcell = np.empty(flat.shape[1])
    cell_pressure(flat, mat, pcell)
    inv_dx = 1.0 / dx
    periodic = np.empty(3, dtype=np.bool_)
    for a in range(3):
        periodic[a] = bc_kind[2 * a] == BC_PERIODIC
    shape = (n0, n1, n2)
    _faces_along(0, flat, pcell, shape, inv_dx, mat, periodic, fx)
    _faces_along(1, flat, pcell, shape, inv_dx, mat, periodic, fy)
    _faces_along(2, flat, pcell, shape, inv_dx, mat, periodic, fz)


@numba.njit(cache=True, parallel=True)
def evolution_rate(state, t, dx, gravity, mat, bc_kind, bc_par):
    """Return d[eps, v]/dt (shape of ``state``) for the fused finite-volume scheme.

    Args:
        state: array (4, nx, ny, nz): eps, v_x, v_y, v_z (m/s)
        t (float): time (s)
        dx: array (3,) of cell sizes (m)
        gravity: array (3,) (m/s^2)
        mat, bc_kind, bc_par: packed material and boundary codes
    """
    n0, n1, n2 = state.shape[1], state.shape[2], state.shape[3]
    fx = np.empty((4, n0 + 1, n1, n2))
    fy = np.empty((4, n0, n1 + 1, n2))
    fz = np.empty((4, n0, n1, n2 + 1))
    face_fluxes(state, t, dx, mat, bc_kind, bc_par, fx, fy, fz)
    out = np.empty_like(state)
    ix, iy, iz = 1.0 / dx[0], 1.0 / dx[1], 1.0 / dx[2]
    inv_rho_s = 1.0 / mat[MAT_RHO_S]
    for i in numba.prange(n0):
        for j in range(n1):
            for k in range(n2):
                r0 = -((fx[0, i + 1, j, k] - fx[0, i, j, k]) * ix
                       + (fy[0, i, j + 1, k] - fy[0, i, j, k]) * iy
                       + (fz[0, i, j, k + 1] - fz[0, i, j, k]) * iz)
                out[0, i, j, k] = r0
                eps = state[0, i, j, k]
                for c in range(1, 4):
                    rc = -((fx[c, i + 1, j, k] - fx[c, i, j, k]) * ix
                           + (fy[c, i, j + 1, k] - fy[c, i, j, k]) * iy
                           + (fz[c, i, j, k + 1] - fz[c, i, j, k]) * iz)
                    out[c, i, j, k] = (rc * inv_rho_s - state[c, i, j, k] * r0) / eps + gravity[c - 1]
    return out


# ----------------------------------------------------------------------------
# numpy twin
# ----------------------------------------------------------------------------
def fill_side_np(data_full, axis, upper, kind, par, t, vel_offset=1):
    """Numpy ghost-cell rule for one non-periodic side, over the full extent.

    Args:
        data_full: padded array (C, nx+2, ny+2, nz+2); velocity components at
            ``vel_offset .. vel_offset+2``; with ``vel_offset=1`` component 0 is
            eps and gets a zero normal gradient
        axis (int), upper (bool): the side
        kind (int): ``BC_WALL`` or ``BC_FREE_SURFACE``
        par: boundary parameters (speed m/s, direction, waveform code, period s, phase s)
        t (float): time in s
    """
    view = np.moveaxis(data_full, 1 + axis, 1)
    g, a = (-1, -2) if upper else (0, 1)
    if vel_offset == 1:
        view[0, g] = view[0, a]
    if kind == BC_WALL:
        s = float(waveform_value_np(int(par[4]), t, par[5], par[6]))
        for c in range(3):
            view[vel_offset + c, g] = 2 * par[0] * s * par[1 + c] - view[vel_offset + c, a]
    elif kind == BC_FREE_SURFACE:
        for c in range(3):
            sign = -1.0 if c == axis else 1.0
            view[vel_offset + c, g] = sign * view[vel_offset + c, a]
    else:
        raise ValueError(f"side kind {kind} is not a wall or free surface")


def fill_ghosts_np(pad, t, bc_kind, bc_par):
    """Numpy twin of :func:`fill_ghosts` (same ghost-cell rules)."""
    for axis in range(3):
        if bc_kind[2 * axis] == BC_PERIODIC:
            view = np.moveaxis(pad, 1 + axis, 1)
            view[:, 0] = view[:, -2]
            view[:, -1] = view[:, 1]
            continue
        for upper in (False, True):
            side = 2 * axis + int(upper)
            fill_side_np(pad, axis, upper, bc_kind[side], bc_par[side], t)


def _face_viscosities_np(grad, divv, p_f, mat):
    """(mu, kap) in Pa s on faces from the face velocity gradient ``grad[c, b]``."""
    if mat[MAT_KIND] == KIND_POWDER:
        sym = 0.5 * (grad + grad.transpose(1, 0, *range(2, grad.ndim)))
        j2 = j2_invariant_np(sym[0, 0], sym[1, 1], sym[2, 2], sym[0, 1], sym[1, 2], sym[0, 2])
        return frictional_viscosities_np(p_f, j2, divv, mat[MAT_SIN_PHI],
                                         mat[MAT_GDOT_MIN], mat[MAT_MU_CAP])
    return np.full_like(p_f, mat[MAT_MU_N]), np.zeros_like(p_f)


def face_viscosities_np(state, t, dx, mat, bc_kind, bc_par):
    """[(mu, kap)] in Pa s on the x-, y- and z-faces, as the kernel computes them."""
    return face_fluxes_np(state, t, dx, mat, bc_kind, bc_par, visc_only=True)


def face_fluxes_np(state, t, dx, mat, bc_kind, bc_par, visc_only=False, *, advection=True):
    """Numpy twin of :func:`face_fluxes`; returns the three flux arrays.

    ``advection=False`` leaves out the advective momentum flux ``rho_s m v_f`` (twin of
    the Stokes variants of :mod:`pde_powder.physics.fv_reduced`)."""
    pad = np.pad(state, ((0, 0), (1, 1), (1, 1), (1, 1)))
    fill_ghosts_np(pad, t, bc_kind, bc_par)
    eps_p, v_p = pad[0], pad[1:]
    if mat[MAT_KIND] == KIND_POWDER:
        p_p = pressure_np(eps_p, mat[MAT_FR], mat[MAT_EPS_MIN], mat[MAT_EPS_MAX],
                          mat[MAT_ETA], mat[MAT_P], mat[MAT_DELTA])
    else:
        p_p = pressure_newtonian_np(eps_p, mat[MAT_RHO_S], mat[MAT_C], mat[MAT_EPS0])
    fluxes = []
    for a in range(3):
        # slices selecting the left/right cells of every face normal to a, and
        # shifts along the tangential axes b
        def sl(shift_a, b=None, shift_b=0):
            idx = [slice(None)]
            for ax in range(3):
                n = state.shape[1 + ax]
                if ax == a:
                    lo = shift_a
                    idx.append(slice(lo, lo + n + 1))
                else:
                    lo = 1 + (shift_b if ax == b else 0)
                    idx.append(slice(lo, lo + n))
            return tuple(idx)

        vL, vR = v_p[sl(0)], v_p[sl(1)]
        grad = np.empty((3, 3) + vL.shape[1:])
        for b in range(3):
            if b == a:
                grad[:, b] = (vR - vL) / dx[b]
            else:
                grad[:, b] = (v_p[sl(0, b, 1)] - v_p[sl(0, b, -1)]
                              + v_p[sl(1, b, 1)] - v_p[sl(1, b, -1)]) / (4 * dx[b])
        divv = grad[0, 0] + grad[1, 1] + grad[2, 2]
        p_f = 0.5 * (p_p[sl(0)[1:]] + p_p[sl(1)[1:]])
        mu, kap = _face_viscosities_np(grad, divv, p_f, mat)
        if not visc_only and mat[MAT_VISCOUS] == 0.0:
            mu, kap = 0.0 * mu, 0.0 * kap
        if visc_only:
            fluxes.append((mu, kap))
            continue
        lam = kap - 2.0 / 3.0 * mu
        eps_f = 0.5 * (eps_p[sl(0)[1:]] + eps_p[sl(1)[1:]])
        m = eps_f * 0.5 * (vL[a] + vR[a])
        if bc_kind[2 * a] != BC_PERIODIC:
            m_view = np.moveaxis(m, a, 0)
            m_view[0] = 0.0
            m_view[-1] = 0.0
        flux = np.empty((4,) + m.shape)
        flux[0] = m
        for c in range(3):
            t_ac = -mu * (grad[a, c] + grad[c, a]) + (p_f - lam * divv if c == a else 0.0)
            adv = mat[MAT_RHO_S] * m * 0.5 * (vL[c] + vR[c]) if advection else 0.0
            flux[1 + c] = adv + t_ac
        fluxes.append(flux)
    return fluxes


def evolution_rate_np(state, t, dx, gravity, mat, bc_kind, bc_par, *, advection=True,
                      continuity=True):
    """Numpy twin of :func:`evolution_rate`.

    Twin of the reduced variants (:mod:`pde_powder.physics.fv_reduced`) too:
    ``advection=False`` drops the advective momentum flux and the ``-v deps/dt`` term
    (Stokes flow), ``continuity=False`` sets deps/dt = 0 (eps frozen; the mass flux
    still enters the advection term). No gravity is ``gravity = 0``; skipped axes and
    components are exact (their contributions vanish) and need no switch here.
    """
    fx, fy, fz = face_fluxes_np(state, t, dx, mat, bc_kind, bc_par, advection=advection)
    r = -(np.diff(fx, axis=1) / dx[0] + np.diff(fy, axis=2) / dx[1] + np.diff(fz, axis=3) / dx[2])
    out = np.empty_like(state)
    out[0] = r[0] if continuity else 0.0
    eps = state[0]
    for c in range(3):
        transport = state[1 + c] * r[0] if advection else 0.0
        out[1 + c] = (r[1 + c] / mat[MAT_RHO_S] - transport) / eps + gravity[c]
    return out
