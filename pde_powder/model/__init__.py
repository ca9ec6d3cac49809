"""The py-pde PDE class for the coupled continuity-momentum system."""

from .initial import initial_state
from .powder_pde import PowderFlowPDE, make_grid, pack_material

__all__ = ["initial_state", "PowderFlowPDE", "make_grid", "pack_material"]
