"""Explicit step limits of :class:`~.powder_pde.PowderFlowPDE` and the material's pressure
stiffness dP/deps, the two places where a step size depends on the material kind."""

from __future__ import annotations

import math

import numpy as np

from ..physics.rheology import dpressure_deps_np


def pressure_stiffness(material, eps: np.ndarray) -> np.ndarray:
    """dP/deps (Pa) of the material at the volume fractions ``eps`` (powder and mu-i share
    the pressure law)."""
    m = material
    if m.kind in ("powder", "mu-i"):
        return dpressure_deps_np(eps, m.Fr, m.eps_min, m.eps_max, m.eta, m.p, m.delta)
    return np.full_like(eps, m.rho_s * m.sound_speed**2 / m.eps0)


def explicit_step_limits(pde, state, t: float = 0.0) -> dict[str, float]:
    """Explicit step limits (s) of the PDE ``pde`` at ``state``: advective, acoustic and viscous.

    - advective: 1 / max sum_a |v_a| / dx_a
    - acoustic: 1 / max (c sqrt(sum_a 1/dx_a^2) + sum_a |v_a|/dx_a), c = sqrt(P'(eps)/rho_s)
    - viscous: min rho / (2 (kap + 4/3 mu) sum_a 1/dx_a^2) over faces (forward-Euler
      bound of the diffusion operator); only axes with more than one cell count. Powder and
      mu-i take the face viscosities of the state (for mu-i they are bounded by
      ``mu <= mu_2 P / |gdot|`` and ``kap <= P / sqrt(mu^2 |gdot|^2 + gdot_min^2)``, so the
      powder's bound with sin(phi) -> mu(I) holds face by face); Newtonian: its constant mu.
    """
    grid = state.grid
    dx = np.array(grid.discretization)
    active = np.array([n > 1 for n in grid.shape])
    inv_dx = np.where(active, 1.0 / dx, 0.0)
    inv2 = float(np.sum(inv_dx**2))
    eps = state.data[0]
    v = state.data[1:]
    adv_rate = np.max(sum(np.abs(v[a]) * inv_dx[a] for a in range(3)))
    m = pde.material
    dp = pressure_stiffness(m, eps)
    c = np.sqrt(np.maximum(dp, 0.0) / m.rho_s)
    ac_rate = np.max(c * math.sqrt(inv2) + sum(np.abs(v[a]) * inv_dx[a] for a in range(3)))
    # viscous: largest (kap + 4/3 mu)/rho over faces
    if m.kind in ("powder", "mu-i"):
        rho_min = m.rho_s * float(eps.min())
        nu_max = max(float(np.max(kap + 4.0 / 3.0 * mu))
                     for mu, kap in pde.face_viscosities(state, t)) / rho_min
    else:
        nu_max = 4.0 / 3.0 * m.mu / (m.rho_s * float(eps.min()))
    limits = {
        "advective": 1.0 / adv_rate if adv_rate > 0 else math.inf,
        "acoustic": 1.0 / ac_rate if ac_rate > 0 else math.inf,
        "viscous": 1.0 / (2.0 * nu_max * inv2) if nu_max > 0 and inv2 > 0 else math.inf,
    }
    return limits


__all__ = ["explicit_step_limits", "pressure_stiffness"]
