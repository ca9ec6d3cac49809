"""The fused finite-volume rate of the coupled continuity-momentum system, and its
numpy twin.

The compiled kernels (:func:`evolution_rate`, :func:`face_fluxes`, :func:`fill_ghosts`,
:func:`cell_pressure`) are those of :mod:`.fv_reduced` as written there: every term on,
material and walls read from the packed codes at run time; that module documents the
discretisation. Scene-specialised variants of the same source come from
:mod:`.rate_variants`.

Codes the kernels read (packed by the model layer):

- ``mat``: float vector, the ``MAT_*`` indices of :mod:`.materials`; ``mat[MAT_KIND]``
  is a kind code of :data:`.materials.MATERIAL_KINDS` (``KIND_NEWTONIAN``,
  ``KIND_POWDER``, ``KIND_MU_I``); ``mat[MAT_VISCOUS]`` is 1 for the full rate and 0 to leave out the
  viscous stress (the explicit part of a semi-implicit step);
- ``bc_kind[side]`` for the sides (x-, x+, y-, y+, z-, z+): ``BC_PERIODIC`` or a kind
  code of :data:`.wall_rules.WALL_KINDS` (``BC_WALL``: velocity = speed s(t) direction,
  no slip relative to the wall; ``BC_FREE_SURFACE``: normal velocity 0, zero normal
  derivative of the tangential components;
  ``BC_FRICTION``: Coulomb friction against the wall velocity, the state-dependent rule
  of :mod:`.wall_rules`);
- ``bc_par[side]``: speed (m/s), direction (3), waveform code, period (s), phase (s),
  tan(phi_w) (-).

The numpy twin :func:`evolution_rate_np` is written independently with array slicing
(only the pointwise laws and the ghost coefficients are shared, through their own numpy
twins) and serves as the reference in tests.
"""

from __future__ import annotations

import numpy as np

from .fv_reduced import (
    cell_pressure,
    evolution_rate,
    face_fluxes,
    fill_ghosts,
    friction_arrays,
    friction_faces,
)
from .materials import (
    KIND_MU_I,
    KIND_NEWTONIAN,
    KIND_POWDER,
    MAT_C,
    MAT_DELTA,
    MAT_EPS0,
    MAT_EPS_MAX,
    MAT_EPS_MIN,
    MAT_ETA,
    MAT_FR,
    MAT_GDOT_MIN,
    MAT_KIND,
    MAT_MU_CAP,
    MAT_MU_N,
    MAT_P,
    MAT_RHO_S,
    MAT_SIN_PHI,
    MAT_SIZE,
    MAT_VISCOUS,
    material_pressure_np,
    material_viscosities_np,
)
from .waveforms import waveform_value_np
from .wall_rules import (
    BC_FREE_SURFACE,
    BC_FRICTION,
    BC_PERIODIC,
    BC_WALL,
    PAR_TAN_PHI_W,
    check_boundary_codes,
    fill_friction_side_np,
    fill_side_np,
    friction_fraction_np,
)


# ----------------------------------------------------------------------------
# numpy twin
# ----------------------------------------------------------------------------
def fill_ghosts_np(pad, t, bc_kind, bc_par, fractions=None):
    """Numpy twin of :func:`fill_ghosts` (the ghost rules of :mod:`.wall_rules`);
    ``fractions``: side -> stick fractions (2D, the other axes in axis order) of the
    friction sides, left out: their stick trial (no slip)."""
    check_boundary_codes(bc_kind)
    for axis in range(3):
        if bc_kind[2 * axis] == BC_PERIODIC:
            view = np.moveaxis(pad, 1 + axis, 1)
            view[:, 0] = view[:, -2]
            view[:, -1] = view[:, 1]
            continue
        for upper in (False, True):
            side = 2 * axis + int(upper)
            if fractions is not None and side in fractions:
                others = [b for b in range(3) if b != axis]
                fill_friction_side_np(pad, axis, upper, bc_par[side], t, fractions[side],
                                      *(bc_kind[2 * b] == BC_PERIODIC for b in others))
            else:
                fill_side_np(pad, axis, upper, bc_kind[side], bc_par[side], t)


def _face_viscosities_np(grad, divv, p_f, mat):
    """(mu, kap) in Pa s on faces from the face velocity gradient ``grad[c, b]``."""
    sym = 0.5 * (grad + grad.transpose(1, 0, *range(2, grad.ndim)))
    return material_viscosities_np(sym[0, 0], sym[1, 1], sym[2, 2], sym[0, 1], sym[1, 2],
                                   sym[0, 2], divv, p_f, mat)


def face_viscosities_np(state, t, dx, mat, bc_kind, bc_par):
    """[(mu, kap)] in Pa s on the x-, y- and z-faces, as the kernel computes them."""
    return face_fluxes_np(state, t, dx, mat, bc_kind, bc_par, visc_only=True)


def _slicer(state, a):
    """sl(shift_a, b, shift_b): slices of a padded array selecting the left (shift_a 0) or
    right (1) cells of every face normal to a, shifted by shift_b along a tangential b."""
    def sl(shift_a, b=None, shift_b=0):
        idx = [slice(None)]
        for ax in range(3):
            n = state.shape[1 + ax]
            if ax == a:
                idx.append(slice(shift_a, shift_a + n + 1))
            else:
                lo = 1 + (shift_b if ax == b else 0)
                idx.append(slice(lo, lo + n))
        return tuple(idx)
    return sl


def _faces_np(state, pad, p_p, dx, mat, a):
    """Face gradient grad[c, b], divergence, face pressure and (mu, kap) on the faces normal
    to a of the padded state ``pad`` (cell pressures ``p_p``)."""
    sl = _slicer(state, a)
    v_p = pad[1:]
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
    return grad, divv, p_f, mu, kap


def friction_faces_np(state, t, dx, mat, bc_kind, bc_par):
    """Numpy twin of :func:`pde_powder.physics.fv_reduced.friction_faces` for all friction
    sides: side -> (mu, kap, r) (Pa s, Pa s, -) on its faces (2D, the other axes in axis
    order), from the stick trial (every friction side as no slip)."""
    out = {}
    sides = [s for s in range(6) if bc_kind[s] == BC_FRICTION]
    if not sides:
        return out
    pad = np.pad(state, ((0, 0), (1, 1), (1, 1), (1, 1)))
    fill_ghosts_np(pad, t, bc_kind, bc_par)
    p_p = material_pressure_np(pad[0], mat)
    for side in sides:
        a, upper = side // 2, bool(side % 2)
        grad, _, _, mu, kap = _faces_np(state, pad, p_p, dx, mat, a)
        end = -1 if upper else 0
        mu, kap = np.moveaxis(mu, a, 0)[end], np.moveaxis(kap, a, 0)[end]
        inner = np.moveaxis(state, 1 + a, 1)[:, -1 if upper else 0]
        par = bc_par[side]
        s = float(waveform_value_np(int(par[4]), t, par[5], par[6]))
        m = (-2.0 if upper else 2.0) * mu / dx[a]
        c1, c2 = (c for c in range(3) if c != a)
        g_n = [np.moveaxis(grad[a, c], a, 0)[end] for c in (c1, c2)]
        b = [m * (inner[1 + c] - par[0] * s * par[1 + c]) for c in (c1, c2)]
        sigma_n = material_pressure_np(inner[0], mat)
        r = friction_fraction_np(par[PAR_TAN_PHI_W], sigma_n, mu * g_n[0], mu * g_n[1], *b)
        out[side] = (mu, kap, r)
    return out


def face_fluxes_np(state, t, dx, mat, bc_kind, bc_par, visc_only=False, *, advection=True):
    """Numpy twin of :func:`face_fluxes`; returns the three flux arrays.

    ``advection=False`` leaves out the advective momentum flux ``rho_s m v_f`` (twin of
    the Stokes variants of :mod:`pde_powder.physics.fv_reduced`)."""
    friction = friction_faces_np(state, t, dx, mat, bc_kind, bc_par)
    pad = np.pad(state, ((0, 0), (1, 1), (1, 1), (1, 1)))
    fill_ghosts_np(pad, t, bc_kind, bc_par, {s: f[2] for s, f in friction.items()})
    eps_p, v_p = pad[0], pad[1:]
    p_p = material_pressure_np(eps_p, mat)
    fluxes = []
    for a in range(3):
        sl = _slicer(state, a)
        vL, vR = v_p[sl(0)], v_p[sl(1)]
        grad, divv, p_f, mu, kap = _faces_np(state, pad, p_p, dx, mat, a)
        for side, (mu_w, kap_w, _) in friction.items():
            if side // 2 == a:
                end = -1 if side % 2 else 0
                np.moveaxis(mu, a, 0)[end] = mu_w
                np.moveaxis(kap, a, 0)[end] = kap_w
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


__all__ = ["BC_FREE_SURFACE", "BC_FRICTION", "BC_PERIODIC", "BC_WALL", "KIND_MU_I",
           "KIND_NEWTONIAN", "KIND_POWDER",
           "MAT_C", "MAT_DELTA", "MAT_EPS0", "MAT_EPS_MAX", "MAT_EPS_MIN", "MAT_ETA", "MAT_FR",
           "MAT_GDOT_MIN", "MAT_KIND", "MAT_MU_CAP", "MAT_MU_N", "MAT_P", "MAT_RHO_S",
           "MAT_SIN_PHI", "MAT_SIZE", "MAT_VISCOUS", "cell_pressure", "evolution_rate",
           "evolution_rate_np", "face_fluxes", "face_fluxes_np", "face_viscosities_np",
           "fill_ghosts", "fill_ghosts_np", "friction_arrays", "friction_faces",
           "friction_faces_np"]
