"""Boundary operators as py-pde boundary conditions, registered by name.

Names usable in py-pde BC dictionaries (``{"type": NAME, ...}``) and listed in
:data:`WALL_BC_CLASSES`: ``moving_wall``, ``no_slip``, ``free_surface``.
"""

from .walls import (
    WALL_BC_CLASSES,
    FreeSurfaceBC,
    MovingWallBC,
    NoSlipWallBC,
    PowderWallBC,
    bc_data_for_wall,
)

__all__ = [
    "WALL_BC_CLASSES",
    "FreeSurfaceBC",
    "MovingWallBC",
    "NoSlipWallBC",
    "PowderWallBC",
    "bc_data_for_wall",
]
