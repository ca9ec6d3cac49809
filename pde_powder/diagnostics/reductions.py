"""Reductions of a state or its face fluxes to scalar diagnostics (pure numpy)."""

from __future__ import annotations

import numpy as np

SIDE_NAMES = ("x_lo", "x_hi", "y_lo", "y_hi", "z_lo", "z_hi")


def max_speed(v: np.ndarray) -> float:
    """Largest |v| (m/s) of a velocity array (3, ...)."""
    return float(np.sqrt(np.max(np.sum(v**2, axis=0))))


def wall_forces(fluxes, dx, periodic, layer_forces=None) -> dict[str, np.ndarray]:
    """Force (N, 3 components) that the material exerts on each non-periodic side.

    The momentum flux through a boundary face is T . n (with T = -sigma); on an
    upper side the outward normal is +e_a, on a lower side -e_a. A side with a stick layer
    also carries the reaction of the force that holds the layer: minus its constraint force.

    Args:
        fluxes: (fx, fy, fz) face flux arrays of the scheme (components 1..3 in Pa)
        dx: cell sizes (m)
        periodic: three bools
        layer_forces: side name -> constraint force (N, 3) on that side's stick layer
            (``PowderFlowPDE.stick_layer_forces``); None: no layers
    """
    out = {}
    for a, f in enumerate(fluxes):
        if periodic[a]:
            continue
        area = float(np.prod([dx[b] for b in range(3) if b != a]))
        view = np.moveaxis(f[1:], 1 + a, 1)
        out[SIDE_NAMES[2 * a]] = -area * view[:, 0].reshape(3, -1).sum(axis=1)
        out[SIDE_NAMES[2 * a + 1]] = area * view[:, -1].reshape(3, -1).sum(axis=1)
    for side, force in (layer_forces or {}).items():
        out[side] = out[side] - np.asarray(force)
    return out


def eps_violation(eps: np.ndarray, eps_max: float) -> str | None:
    """Describe the first problem of an eps field (non-finite, <= 0, >= eps_max), or None."""
    if not np.all(np.isfinite(eps)):
        return "eps is not finite (NaN or inf)"
    lo, hi = float(eps.min()), float(eps.max())
    if lo <= 0:
        return f"eps = {lo:.6g} <= 0"
    if hi >= eps_max:
        return f"eps = {hi:.6g} >= eps_max = {eps_max:g}"
    return None
