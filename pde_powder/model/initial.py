"""Initial states of a scene: uniform at rest, or the hydrostatic profile (spec 5.1)."""

from __future__ import annotations

import math

import numpy as np
from pde import CartesianGrid, FieldCollection, ScalarField, VectorField

from ..physics.reference import hydrostatic_eps_quadrature, hydrostatic_powder_closed_form
from ..physics.rheology import pressure_np

SIDES = ("x_lo", "x_hi", "y_lo", "y_hi", "z_lo", "z_hi")


def hydrostatic_axis(scene) -> tuple[int, bool, float]:
    """(axis, surface_is_upper, g_into_material) of the single free surface.

    Raises ValueError if the scene has not exactly one free surface or gravity
    does not push the material away from it.
    """
    free = [s for s in SIDES if getattr(scene.walls, s).kind == "free_surface"]
    if len(free) != 1:
        raise ValueError(
            "initial.kind = 'hydrostatic' needs exactly one wall of kind 'free_surface', "
            f"found {free or 'none'}; use initial.kind = 'uniform'"
        )
    side = free[0]
    axis, upper = SIDES.index(side) // 2, side.endswith("hi")
    g_in = -scene.gravity[axis] if upper else scene.gravity[axis]
    if not g_in > 0:
        raise ValueError(
            f"initial.kind = 'hydrostatic': gravity {tuple(scene.gravity)} does not point "
            f"away from the free surface walls.{side}"
        )
    return axis, upper, float(g_in)


def hydrostatic_eps(scene, depth: np.ndarray, g: float) -> np.ndarray:
    """Volume fraction at ``depth`` (m) below the free surface, gravity ``g`` (m/s^2)."""
    m = scene.material
    if m.kind == "newtonian":
        # dP/ddepth = rho_s eps g with P = rho_s c^2 (eps/eps0 - 1)
        return m.eps0 * np.exp(m.eps0 * g * depth / m.sound_speed**2)
    closed = m.eta == 3 and m.p == 3
    if closed:
        eps, _ = hydrostatic_powder_closed_form(depth, m.Fr, m.eps_min, m.eps_max, m.rho_s, g)
        if np.max(eps) < m.eps_max - m.delta:  # closed form ignores the delta floor
            return np.asarray(eps, dtype=float)
    return np.asarray(hydrostatic_eps_quadrature(
        depth, lambda e: float(pressure_np(e, m.Fr, m.eps_min, m.eps_max, m.eta, m.p, m.delta)),
        m.eps_min, m.eps_max, m.rho_s, g), dtype=float)


def initial_state(scene, grid: CartesianGrid) -> FieldCollection:
    """FieldCollection [eps, v] of the scene's initial state on ``grid``."""
    init = scene.initial
    v = VectorField(grid, np.array(init.velocity, dtype=float)[:, None, None, None]
                    * np.ones((3,) + grid.shape), label="v")
    if init.kind == "uniform":
        eps = ScalarField(grid, float(init.eps), label="eps")
    elif init.kind == "hydrostatic":
        axis, upper, g = hydrostatic_axis(scene)
        coord = grid.axes_coords[axis]
        lo, hi = grid.axes_bounds[axis]
        depth1d = (hi - coord) if upper else (coord - lo)
        eps1d = hydrostatic_eps(scene, depth1d, g)
        shape = [1, 1, 1]
        shape[axis] = -1
        eps = ScalarField(grid, np.broadcast_to(eps1d.reshape(shape), grid.shape).copy(), label="eps")
    else:  # validated by the scene layer
        raise ValueError(f"initial.kind = {init.kind!r}; allowed: 'uniform', 'hydrostatic'")
    return FieldCollection([eps, v], labels=["eps", "v"])
