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
  ``KIND_POWDER``); ``mat[MAT_VISCOUS]`` is 1 for the full rate and 0 to leave out the
  viscous stress (the explicit part of a semi-implicit step);
- ``bc_kind[side]`` for the sides (x-, x+, y-, y+, z-, z+): ``BC_PERIODIC`` or a kind
  code of :data:`.wall_rules.WALL_KINDS` (``BC_WALL``: velocity = speed s(t) direction,
  no slip relative to the wall; ``BC_FREE_SURFACE``: normal velocity 0, zero normal
  derivative of the tangential components);
- ``bc_par[side]``: speed (m/s), direction (3), waveform code, period (s), phase (s).

The numpy twin :func:`evolution_rate_np` is written independently with array slicing
(only the pointwise laws and the ghost coefficients are shared, through their own numpy
twins) and serves as the reference in tests.
"""

from __future__ import annotations

import numpy as np

from .fv_reduced import cell_pressure, evolution_rate, face_fluxes, fill_ghosts
from .materials import (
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
from .wall_rules import BC_FREE_SURFACE, BC_PERIODIC, BC_WALL, check_boundary_codes, fill_side_np


# ----------------------------------------------------------------------------
# numpy twin
# ----------------------------------------------------------------------------
def fill_ghosts_np(pad, t, bc_kind, bc_par):
    """Numpy twin of :func:`fill_ghosts` (the ghost rules of :mod:`.wall_rules`)."""
    check_boundary_codes(bc_kind)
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
    sym = 0.5 * (grad + grad.transpose(1, 0, *range(2, grad.ndim)))
    return material_viscosities_np(sym[0, 0], sym[1, 1], sym[2, 2], sym[0, 1], sym[1, 2],
                                   sym[0, 2], divv, p_f, mat)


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
    p_p = material_pressure_np(eps_p, mat)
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


__all__ = ["BC_FREE_SURFACE", "BC_PERIODIC", "BC_WALL", "KIND_NEWTONIAN", "KIND_POWDER",
           "MAT_C", "MAT_DELTA", "MAT_EPS0", "MAT_EPS_MAX", "MAT_EPS_MIN", "MAT_ETA", "MAT_FR",
           "MAT_GDOT_MIN", "MAT_KIND", "MAT_MU_CAP", "MAT_MU_N", "MAT_P", "MAT_RHO_S",
           "MAT_SIN_PHI", "MAT_SIZE", "MAT_VISCOUS", "cell_pressure", "evolution_rate",
           "evolution_rate_np", "face_fluxes", "face_fluxes_np", "face_viscosities_np",
           "fill_ghosts", "fill_ghosts_np"]
