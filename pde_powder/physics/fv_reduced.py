"""The compiled fused rate: the full kernel, and the template of its scene-specialised
variants (see :mod:`.rate_variants`).

Discretisation (cell-centred, collocated, conservative):

- the state is padded by one ghost layer; ghost cells are filled axis by axis over the
  full extent of the other axes (:mod:`.wall_rules`), so edge and corner ghosts hold the
  boundary condition of the later axis applied to the ghost of the earlier one (exactly
  the periodic image where an axis is periodic);
- every face carries a mass flux ``eps_f u_n`` and a momentum flux
  ``rho_s eps_f u_n v_f + T_f . n``; ``T_f`` is built from the velocity gradient *at the
  face* (:mod:`.face_stencil`), so viscosities live on faces, momentum is conserved and the
  velocity has no odd-even decoupling; the face pressure is the mean of the two cell
  pressures; the laws come from :mod:`.materials`;
- non-periodic boundaries are impermeable: their mass and advective fluxes are exactly
  zero, so the total mass changes only by round-off;
- the velocity rate follows from the momentum rate by the discrete product rule:
  ``dv/dt = (R_m / rho_s - v deps/dt) / eps + g``.

The term switches are the module constants between the ``>>> terms`` / ``<<< terms``
markers below; numba freezes module globals as compile-time constants, so every
``if FLAG:`` is folded away by the compiler and a variant carries no branch for a dropped
term. :mod:`.rate_variants` writes one copy of this file per switch combination into the
numba cache folder, imports it and lets numba cache it on disk like any other module
(``cache=True`` does not work for closures built at run time; a real file per
combination does).

As written here (every term on, material and walls read at run time) the module is the
full kernel, :func:`pde_powder.physics.fv_kernel.evolution_rate`; its numpy twin is
:func:`pde_powder.physics.fv_kernel.evolution_rate_np`.
The switches are listed in :mod:`.rate_variants`.
"""

from __future__ import annotations

import numba
import numpy as np

from pde_powder.physics.face_stencil import (
    face_layout,
    normal_derivative,
    shear_flux,
    tangential_derivative,
)
from pde_powder.physics.materials import (
    MAT_KIND,
    MAT_RHO_S,
    MAT_VISCOUS,
    material_pressure,
    material_viscosities,
    valid_material,
)
from pde_powder.physics.wall_rules import (
    BC_FRICTION,
    BC_PERIODIC,
    PAR_TAN_PHI_W,
    fill_friction_side,
    fill_side,
    friction_arrays,
    friction_fraction,
    has_friction,
)
from pde_powder.physics.waveforms import waveform_value

# >>> terms (rewritten in every generated variant by rate_variants.render_variant)
MATERIAL = -1
GRAVITY = True
ADVECTION = True
CONTINUITY = True
AXES = (True, True, True)
PERIODIC_AT_RUN_TIME = True
PERIODIC = (False, False, False)
COMPONENTS = (True, True, True)
# <<< terms

# Scalar summaries: a per-entry test ``COMPONENTS[c]`` with a run-time c is a switch on
# a constant tuple, which the compiler does not always fold (measured: 5 % on the
# Newtonian 3D rate); ``ALL_... or`` removes it wherever nothing is dropped.
ALL_AXES = AXES[0] and AXES[1] and AXES[2]
ALL_COMPONENTS = COMPONENTS[0] and COMPONENTS[1] and COMPONENTS[2]


@numba.njit(inline="always", cache=True)
def _periodic(axis, bc_kind):
    """True if ``axis`` is periodic (a constant unless ``PERIODIC_AT_RUN_TIME``)."""
    if PERIODIC_AT_RUN_TIME:
        return bc_kind[2 * axis] == BC_PERIODIC
    return PERIODIC[axis]


@numba.njit(inline="always", cache=True)
def _material_kind(mat):
    """The material kind code (a constant unless ``MATERIAL`` is -1)."""
    if MATERIAL < 0:
        return int(mat[MAT_KIND])
    return MATERIAL


@numba.njit(inline="always", cache=True)
def _side_fractions(w, axis, upper):
    """The stick fractions (row 2 of the face array ``w`` of ``axis``) of one side, as a 2D
    array over the other two axes in the order of the ghost-fill view."""
    if axis == 0:
        return w[2, w.shape[1] - 1 if upper else 0]
    if axis == 1:
        return w[2, :, w.shape[2] - 1 if upper else 0]
    return w[2, :, :, w.shape[3] - 1 if upper else 0].T


@numba.njit(cache=True)
def fill_ghosts(pad, t, bc_kind, bc_par, wx=None, wy=None, wz=None):
    """Fill the ghost cells (faces, edges, corners) of the padded state ``pad``
    (4, nx+2, ny+2, nz+2; interior eps and v) at time ``t`` (s) for the axes that have a
    face loop (the ghost layer of a skipped axis is never read); ``bc_kind``, ``bc_par``:
    side codes and parameters of :mod:`.wall_rules` (an unknown code raises ValueError).

    ``wx, wy, wz``: face arrays whose row 2 holds the stick fraction of every friction
    face (:func:`friction_faces`); left out, friction sides get their stick trial (no
    slip)."""
    for axis in range(3):
        if not (ALL_AXES or AXES[axis]):
            continue
        if axis == 0:
            view = pad
        elif axis == 1:
            view = pad.transpose(0, 2, 1, 3)
        else:
            view = pad.transpose(0, 3, 2, 1)
        n = view.shape[1] - 2
        if _periodic(axis, bc_kind):
            view[:, 0] = view[:, n]
            view[:, n + 1] = view[:, 1]
        else:
            for upper in (False, True):
                side = 2 * axis + int(upper)
                if wx is None:
                    fill_side(view, axis, upper, bc_kind[side], bc_par[side], t)
                elif bc_kind[side] == BC_FRICTION:
                    w = wx if axis == 0 else (wy if axis == 1 else wz)
                    # the other two axes in the order of the view: (y, z), (x, z), (y, x)
                    p_ax = 0 if axis == 1 else 1
                    q_ax = 0 if axis == 2 else 2
                    fill_friction_side(view, axis, upper, bc_par[side], t,
                                       _side_fractions(w, axis, upper),
                                       _periodic(p_ax, bc_kind), _periodic(q_ax, bc_kind))
                else:
                    fill_side(view, axis, upper, bc_kind[side], bc_par[side], t)


@numba.njit(cache=True)
def friction_faces(flat, pcell, shape, inv_dx, mat, bc_kind, bc_par, t, w, a):
    """Viscosities (rows 0, 1: mu, kap in Pa s) and stick fraction (row 2) of the friction
    faces normal to axis ``a`` into the face array ``w`` (>= 3 rows; other faces are not
    touched), from the padded state ``flat`` holding the stick-trial ghosts (every friction
    side filled as no slip) and its cell pressures ``pcell`` (Pa). The rule is that of
    :mod:`.wall_rules` (:func:`~.wall_rules.friction_fraction`); the face gradient, the
    face pressure and the viscosities are those of :func:`_faces_along`, bit for bit."""
    st0, st1, sa, o0, o1, o2 = face_layout(a, shape)
    strides = (st0, st1, 1)
    nf0, nf1, nf2 = w.shape[1], w.shape[2], w.shape[3]
    kind = _material_kind(mat)
    grad = np.zeros((3, 3))
    for upper in (False, True):
        side = 2 * a + int(upper)
        if bc_kind[side] != BC_FRICTION:
            continue
        par = bc_par[side]
        s = waveform_value(int(par[4]), t, par[5], par[6])
        f_idx = shape[a] if upper else 0
        for p in range(nf1 if a == 0 else nf0):
            for q in range(nf1 if a == 2 else nf2):
                if a == 0:
                    i, j, k = f_idx, p, q
                elif a == 1:
                    i, j, k = p, f_idx, q
                else:
                    i, j, k = p, q, f_idx
                L = (i + o0) * st0 + (j + o1) * st1 + (k + o2)
                R = L + sa
                _, _, mu, kap = _face_state(flat, pcell, L, R, a, strides, inv_dx, grad,
                                            kind, mat)
                inner = L if upper else R
                # the tangential traction at stick fraction r is -(A + r B) (wall_rules)
                m = (-2.0 if upper else 2.0) * mu * inv_dx[a]
                c1 = 1 if a == 0 else 0
                c2 = 1 if a == 2 else 2
                b1 = m * (flat[1 + c1, inner] - par[0] * s * par[1 + c1])
                b2 = m * (flat[1 + c2, inner] - par[0] * s * par[1 + c2])
                w[0, i, j, k] = mu
                w[1, i, j, k] = kap
                w[2, i, j, k] = friction_fraction(par[PAR_TAN_PHI_W], pcell[inner],
                                                  mu * grad[a, c1], mu * grad[a, c2], b1, b2)


@numba.njit(inline="always", cache=True)
def _gradient(flat, L, R, a, strides, inv_dx, grad):
    """grad[c, b] = d v_c / d x_b (1/s) on the face between flat cells L and R (normal
    a), with the stencil of :mod:`.face_stencil`; entries of skipped axes and components
    are left untouched (the caller keeps them 0)."""
    for b in range(3):
        if not (ALL_AXES or AXES[b]):
            continue
        if b == a:
            for c in range(3):
                if ALL_COMPONENTS or COMPONENTS[c]:
                    grad[c, b] = normal_derivative(flat[1 + c, L], flat[1 + c, R], inv_dx[b])
        else:
            sb = strides[b]
            for c in range(3):
                if ALL_COMPONENTS or COMPONENTS[c]:
                    grad[c, b] = tangential_derivative(
                        flat[1 + c, L - sb], flat[1 + c, L + sb],
                        flat[1 + c, R - sb], flat[1 + c, R + sb], inv_dx[b])


@numba.njit(inline="always", cache=True)
def _face_state(flat, pcell, L, R, a, strides, inv_dx, grad, kind, mat):
    """The state of the face between flat cells L and R (normal a), the one rule of the
    face loop and the friction pre-pass: fills ``grad`` (:func:`_gradient`) and returns
    (div v (1/s), face pressure (Pa), mu, kap (Pa s))."""
    _gradient(flat, L, R, a, strides, inv_dx, grad)
    divv = grad[0, 0] + grad[1, 1] + grad[2, 2]
    p_f = 0.5 * (pcell[L] + pcell[R])
    mu, kap = material_viscosities(
        kind, grad[0, 0], grad[1, 1], grad[2, 2], 0.5 * (grad[0, 1] + grad[1, 0]),
        0.5 * (grad[1, 2] + grad[2, 1]), 0.5 * (grad[0, 2] + grad[2, 0]), divv, p_f, mat)
    return divv, p_f, mu, kap


@numba.njit(cache=True, parallel=True)
def _faces_along(a, flat, pcell, shape, inv_dx, mat, bc_kind, flux, w):
    """Fluxes through the faces normal to axis ``a`` into ``flux`` (4, nf0, nf1, nf2):
    row 0 volume-fraction flux (m/s), rows 1..3 momentum flux (Pa). A friction face takes
    its viscosities from the face array ``w`` (:func:`friction_faces`: those of its stick
    trial; ``w`` is not read elsewhere).

    The face gradient is held in a 3x3 array per face here: the flux needs all nine entries
    (the invariant, the divergence, three stress rows), and the loop runs over every term of
    the rate. :mod:`.viscous_ops` computes the same entries as scalars from 1D rows, which
    that loop's vectorisation needs (face_stencil.py says why the loops are two)."""
    st0, st1, sa, o0, o1, o2 = face_layout(a, shape)
    strides = (st0, st1, 1)
    nf0, nf1, nf2 = flux.shape[1], flux.shape[2], flux.shape[3]
    n_a = shape[a]
    rho_s = mat[MAT_RHO_S]
    viscous = mat[MAT_VISCOUS] != 0.0
    wall = not _periodic(a, bc_kind)
    fric_lo = wall and bc_kind[2 * a] == BC_FRICTION
    fric_hi = wall and bc_kind[2 * a + 1] == BC_FRICTION
    kind = _material_kind(mat)
    for i in numba.prange(nf0):
        # entries of skipped axes and components are never written: they must be 0
        grad = np.empty((3, 3)) if ALL_AXES and ALL_COMPONENTS else np.zeros((3, 3))
        for j in range(nf1):
            for k in range(nf2):
                L = (i + o0) * st0 + (j + o1) * st1 + (k + o2)
                R = L + sa
                f_idx = i if a == 0 else (j if a == 1 else k)
                boundary = wall and (f_idx == 0 or f_idx == n_a)
                divv, p_f, mu, kap = _face_state(flat, pcell, L, R, a, strides, inv_dx, grad,
                                                 kind, mat)
                if boundary and ((fric_lo and f_idx == 0) or (fric_hi and f_idx == n_a)):
                    mu = w[0, i, j, k]
                    kap = w[1, i, j, k]
                if not viscous:
                    mu = 0.0
                    kap = 0.0
                lam = kap - 2.0 / 3.0 * mu
                m = 0.0
                if ADVECTION or CONTINUITY:
                    eps_f = 0.5 * (flat[0, L] + flat[0, R])
                    u_n = 0.5 * (flat[1 + a, L] + flat[1 + a, R])
                    m = 0.0 if boundary else eps_f * u_n
                flux[0, i, j, k] = m
                for c in range(3):
                    if not (ALL_COMPONENTS or COMPONENTS[c]):
                        continue
                    # T_ac = P delta_ac + 2 mu D_ac - lam divv delta_ac, D = -sym(grad v)
                    t_ac = shear_flux(mu, grad[a, c], grad[c, a])
                    if c == a:
                        t_ac += p_f - lam * divv
                    if ADVECTION:
                        v_f = 0.5 * (flat[1 + c, L] + flat[1 + c, R])
                        flux[1 + c, i, j, k] = rho_s * m * v_f + t_ac
                    else:
                        flux[1 + c, i, j, k] = t_ac


@numba.njit(cache=True)
def cell_pressure(flat, mat, out):
    """Pressure (Pa) of every padded cell of ``flat`` (4, n) from its eps, into ``out``."""
    kind = _material_kind(mat)
    for idx in range(flat.shape[1]):
        out[idx] = material_pressure(kind, flat[0, idx], mat)


@numba.njit(cache=True)
def face_fluxes(state, t, dx, mat, bc_kind, bc_par, fx, fy, fz):
    """Face fluxes of ``state`` (4, nx, ny, nz) at ``t`` (s) into ``fx`` (4, nx+1, ny, nz),
    ``fy`` (4, nx, ny+1, nz), ``fz`` (4, nx, ny, nz+1) for the axes in ``AXES`` (the
    arrays of a skipped axis are not touched). Row 0: volume-fraction flux (m/s),
    rows 1..3: momentum flux (Pa); rows of dropped components are not written.
    An unregistered material or boundary code raises ValueError."""
    if not valid_material(_material_kind(mat)):
        raise ValueError("unknown material code mat[MAT_KIND] (see materials.MATERIAL_KINDS)")
    n0, n1, n2 = state.shape[1], state.shape[2], state.shape[3]
    pad = np.empty((4, n0 + 2, n1 + 2, n2 + 2))
    pad[:, 1:-1, 1:-1, 1:-1] = state
    fill_ghosts(pad, t, bc_kind, bc_par)
    flat = pad.reshape((4, -1))
    pcell = np.empty(flat.shape[1])
    cell_pressure(flat, mat, pcell)
    inv_dx = 1.0 / dx
    shape = (n0, n1, n2)
    wx, wy, wz = friction_arrays(shape, bc_kind)
    if has_friction(bc_kind):
        # the ghosts above are the stick trial; the friction faces' rule needs it whole
        # (edges and corners included) before their ghosts change
        for a, w in ((0, wx), (1, wy), (2, wz)):
            if ALL_AXES or AXES[a]:
                friction_faces(flat, pcell, shape, inv_dx, mat, bc_kind, bc_par, t, w, a)
        fill_ghosts(pad, t, bc_kind, bc_par, wx, wy, wz)
    if AXES[0]:
        _faces_along(0, flat, pcell, shape, inv_dx, mat, bc_kind, fx, wx)
    if AXES[1]:
        _faces_along(1, flat, pcell, shape, inv_dx, mat, bc_kind, fy, wy)
    if AXES[2]:
        _faces_along(2, flat, pcell, shape, inv_dx, mat, bc_kind, fz, wz)


@numba.njit(inline="always", cache=True)
def _flux_difference(fx, fy, fz, c, i, j, k, ix, iy, iz):
    """Sum over the active axes of (flux out - flux in) / dx of row c at cell (i, j, k),
    in the order x, then y, then z."""
    if ALL_AXES:
        # one expression: the sum started at 0.0 below made the whole glycerin-box rate
        # 5 % slower (0.0 + x is not folded, for signed zeros, and the loop compiles
        # differently)
        return ((fx[c, i + 1, j, k] - fx[c, i, j, k]) * ix
                + (fy[c, i, j + 1, k] - fy[c, i, j, k]) * iy
                + (fz[c, i, j, k + 1] - fz[c, i, j, k]) * iz)
    s = 0.0
    if AXES[0]:
        s += (fx[c, i + 1, j, k] - fx[c, i, j, k]) * ix
    if AXES[1]:
        s += (fy[c, i, j + 1, k] - fy[c, i, j, k]) * iy
    if AXES[2]:
        s += (fz[c, i, j, k + 1] - fz[c, i, j, k]) * iz
    return s


@numba.njit(cache=True, parallel=True)
def evolution_rate(state, t, dx, gravity, mat, bc_kind, bc_par):
    """d[eps, v]/dt (1/s, m/s^2), shape of ``state``, with this variant's terms.

    Args:
        state: array (4, nx, ny, nz): eps, v_x, v_y, v_z (m/s)
        t (float): time (s)
        dx: array (3,) of cell sizes (m)
        gravity: array (3,) (m/s^2)
        mat, bc_kind, bc_par: packed material (:mod:`.materials`) and boundary codes
            (:mod:`.wall_rules`)
    """
    n0, n1, n2 = state.shape[1], state.shape[2], state.shape[3]
    # a skipped axis gets an empty flux array: nothing is computed or read there
    fx = np.empty((4, n0 + 1, n1, n2) if AXES[0] else (4, 0, 0, 0))
    fy = np.empty((4, n0, n1 + 1, n2) if AXES[1] else (4, 0, 0, 0))
    fz = np.empty((4, n0, n1, n2 + 1) if AXES[2] else (4, 0, 0, 0))
    face_fluxes(state, t, dx, mat, bc_kind, bc_par, fx, fy, fz)
    out = np.empty_like(state)
    ix, iy, iz = 1.0 / dx[0], 1.0 / dx[1], 1.0 / dx[2]
    inv_rho_s = 1.0 / mat[MAT_RHO_S]
    for i in numba.prange(n0):
        for j in range(n1):
            for k in range(n2):
                r0 = 0.0
                if ADVECTION or CONTINUITY:
                    r0 = -_flux_difference(fx, fy, fz, 0, i, j, k, ix, iy, iz)
                out[0, i, j, k] = r0 if CONTINUITY else 0.0
                eps = state[0, i, j, k]
                for c in range(1, 4):
                    if not (ALL_COMPONENTS or COMPONENTS[c - 1]):
                        out[c, i, j, k] = 0.0
                        continue
                    rc = -_flux_difference(fx, fy, fz, c, i, j, k, ix, iy, iz)
                    if ADVECTION:
                        acc = (rc * inv_rho_s - state[c, i, j, k] * r0) / eps
                    else:
                        acc = (rc * inv_rho_s) / eps
                    if GRAVITY:
                        acc = acc + gravity[c - 1]
                    out[c, i, j, k] = acc
    return out
