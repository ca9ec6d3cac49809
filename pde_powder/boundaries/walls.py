"""py-pde boundary conditions for the velocity field at walls and free surfaces.

Each class is a :class:`pde.grids.boundaries.local.BCBase` subclass for a
vector field (rank 1), registered by its ``names`` so a py-pde BC dictionary can
name it. Each offers three equivalent implementations of one rule:

- ``set_ghost_cells`` (numpy, used by py-pde's numpy backend and our numpy twin),
- ``make_virtual_point_evaluator`` (numba, used by py-pde's compiled operators),
- ``kernel_code`` (integer kind and parameter vector read by our fused kernel,
  which evaluates the waveform of time inside the compiled rate).

All three read the one ghost rule of :mod:`pde_powder.physics.wall_rules` (ghost cell g,
adjacent cell a, face value = mean of the two):
- moving wall (kind ``wall``): v_g = 2 w(t) - v_a with w(t) = speed * s(t) * direction,
  so the fluid at the wall moves with it (no slip relative to the wall);
- no-slip static wall: a moving wall with speed 0;
- free surface (flat, impermeable, shear free): normal component v_g = -v_a,
  tangential components v_g = v_a;
- a moving or static wall with ``friction_deg`` (Coulomb friction, kind ``friction``):
  ``kernel_code`` gives the friction code with tan(phi_w), and the fused kernel and the
  frozen-viscosity operators apply the state-dependent rule of :mod:`..physics.wall_rules`
  (it needs the face stress, which only they have). py-pde's own operators
  (``set_ghost_cells``, ``make_virtual_point_evaluator``) get the stick limit, the no-slip
  ghost, and warn once that they do (the simulator's rates never use them).
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import numba
import numpy as np
from numba.extending import register_jitable
from pde.grids.boundaries.local import BCBase

from ..physics.waveforms import WAVEFORM_CODES, waveform_value, waveform_value_np
from ..physics.wall_rules import (
    BC_FREE_SURFACE,
    BC_FRICTION,
    BC_PAR_SIZE,
    BC_WALL,
    PAR_TAN_PHI_W,
    fill_side_np,
    ghost_value,
)


class PowderWallBC(BCBase):
    """Common base: a vector-field boundary described by a kernel code."""

    homogeneous = True
    kind: int = BC_WALL

    def __init__(self, grid, axis: int, upper: bool, *, rank: int = 1, **kwargs):
        if rank != 1:
            raise ValueError(
                f"{self.names[0]!r} applies to the velocity (a vector field, rank 1), got rank {rank}"
            )
        super().__init__(grid, axis, upper, rank=rank)
        self._init_params(**kwargs)

    def _init_params(self) -> None:
        pass

    # --- parameters -------------------------------------------------------
    def kernel_code(self) -> tuple[int, np.ndarray]:
        """Return (kind, par) for the fused kernel: par = speed (m/s), direction (3),
        waveform code, period (s), phase (s), tan(phi_w) (-)."""
        return self.kind, np.array([0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0])

    def _ghost_kind(self, kind: int) -> int:
        """The kind py-pde's own operators apply: a friction side's stick limit."""
        if kind != BC_FRICTION:
            return kind
        warnings.warn(f"{self.names[0]} at {self.grid.axes[self.axis]}={self.axis_coord}: "
                      "py-pde's operators apply the no-slip stick limit of a friction wall; "
                      "the Coulomb rule is in the pde_powder kernels", stacklevel=3)
        return BC_WALL

    def _param_dict(self) -> dict[str, Any]:
        return {}

    # --- py-pde protocol ----------------------------------------------------
    def copy(self, upper: bool | None = None, rank: int | None = None):
        """Return a copy, optionally for the other side (py-pde protocol)."""
        return self.__class__(
            grid=self.grid,
            axis=self.axis,
            upper=self.upper if upper is None else upper,
            rank=self.rank if rank is None else rank,
            **self._param_dict(),
        )

    def to_subgrid(self, subgrid):
        """Same condition on a subgrid (used by py-pde's MPI decomposition)."""
        return self.__class__(grid=subgrid, axis=self.axis, upper=self.upper,
                              rank=self.rank, **self._param_dict())

    def __eq__(self, other):
        if not isinstance(other, self.__class__):
            return NotImplemented
        return super().__eq__(other) and self._param_dict() == other._param_dict()

    def _repr_value(self) -> list[str]:
        return [f"{k}={v!r}" for k, v in self._param_dict().items()]

    def _time(self, args) -> float:
        if args is None:
            return 0.0
        return float(args["t"]) if "t" in args else 0.0

    def set_ghost_cells(self, data_full: np.ndarray, *, args=None) -> None:
        """Set the ghost cells of this side over the full extent of the other axes.

        Args:
            data_full: padded vector data (3, nx+2, ny+2, nz+2), velocity in m/s
            args: mapping that may hold the time ``t`` (s)
        """
        kind, par = self.kernel_code()
        fill_side_np(data_full, self.axis, self.upper, self._ghost_kind(kind), par,
                     self._time(args), vel_offset=0)

    def make_virtual_point_evaluator(self):
        """Compiled ghost-cell value for py-pde's numba operators: f(arr, idx, args)."""
        kind, par = self.kernel_code()
        kind = self._ghost_kind(kind)
        axis = self.axis
        speed, d0, d1, d2 = float(par[0]), float(par[1]), float(par[2]), float(par[3])
        code, period, phase = int(par[4]), float(par[5]), float(par[6])

        @register_jitable
        def virtual_point(arr, idx, args):
            t = args["t"] if args is not None and "t" in args else 0.0
            out = np.empty(3)
            s = waveform_value(code, t, period, phase)
            d = (d0, d1, d2)
            for c in range(3):
                out[c] = ghost_value(kind, c == axis, arr[(c,) + idx], speed * s * d[c])
            return out

        return virtual_point


class MovingWallBC(PowderWallBC):
    """Wall moving tangentially with velocity speed * s(t) * direction.

    Args (besides py-pde's grid, axis, upper, rank):
        speed (float): amplitude in m/s (any sign)
        direction (3 floats): unit vector, tangential to the wall
        waveform (str): one of ``constant``, ``square``, ``sine``, ``cosine``
        period (float): s, > 0 (ignored for ``constant``)
        phase (float): time shift in s
        friction_deg (float or None): Coulomb wall friction angle phi_w in degrees,
            0 < phi_w < 90 (None: no slip)
    """

    names = ["moving_wall"]

    def _init_params(self, speed: float = 0.0, direction=(1.0, 0.0, 0.0),
                     waveform: str = "constant", period: float = 1.0, phase: float = 0.0,
                     friction_deg: float | None = None) -> None:
        if friction_deg is not None and not (math.isfinite(friction_deg)
                                             and 0.0 < friction_deg < 90.0):
            raise ValueError(f"friction_deg = {friction_deg!r} is outside the allowed range "
                             "(0, 90) deg")
        self.friction_deg = None if friction_deg is None else float(friction_deg)
        if waveform not in WAVEFORM_CODES:
            raise ValueError(f"waveform {waveform!r} unknown; allowed: {sorted(WAVEFORM_CODES)}")
        if not (math.isfinite(period) and period > 0):
            raise ValueError(f"period = {period!r} must be a finite number > 0 s")
        direction = tuple(float(d) for d in direction)
        if len(direction) != 3 or (speed != 0 and abs(direction[self.axis]) > 1e-9):
            raise ValueError(f"direction {direction} must be 3 numbers tangential to axis {self.axis}")
        self.speed = float(speed)
        self.direction = direction
        self.waveform = waveform
        self.period = float(period)
        self.phase = float(phase)

    def _param_dict(self) -> dict[str, Any]:
        return {"speed": self.speed, "direction": self.direction, "waveform": self.waveform,
                "period": self.period, "phase": self.phase, "friction_deg": self.friction_deg}

    def kernel_code(self) -> tuple[int, np.ndarray]:
        par = np.zeros(BC_PAR_SIZE)
        par[:7] = [self.speed, *self.direction, float(WAVEFORM_CODES[self.waveform]),
                   self.period, self.phase]
        if self.friction_deg is None:
            return BC_WALL, par
        par[PAR_TAN_PHI_W] = math.tan(math.radians(self.friction_deg))
        return BC_FRICTION, par

    def wall_velocity(self, t: float) -> np.ndarray:
        """Wall velocity (m/s) at time t (s)."""
        s = float(waveform_value_np(WAVEFORM_CODES[self.waveform], t, self.period, self.phase))
        return self.speed * s * np.array(self.direction)

    def get_mathematical_representation(self, field_name: str = "v") -> str:
        return (f"{field_name} = {self.speed:g} s(t) {self.direction} at "
                f"{self.grid.axes[self.axis]}={self.axis_coord} ({self.waveform}, T={self.period:g} s)")


class NoSlipWallBC(MovingWallBC):
    """Static wall: v = 0 on the face."""

    names = ["no_slip"]

    def _init_params(self, friction_deg: float | None = None) -> None:
        tangential = [0.0, 0.0, 0.0]
        tangential[(self.axis + 1) % 3] = 1.0
        super()._init_params(speed=0.0, direction=tangential, friction_deg=friction_deg)

    def _param_dict(self) -> dict[str, Any]:
        return {} if self.friction_deg is None else {"friction_deg": self.friction_deg}

    def get_mathematical_representation(self, field_name: str = "v") -> str:
        where = f"{self.grid.axes[self.axis]}={self.axis_coord}"
        if self.friction_deg is not None:
            return f"Coulomb friction {self.friction_deg:g} deg against v = 0 at {where}"
        return f"{field_name} = 0 at {where}"


class FreeSurfaceBC(PowderWallBC):
    """Flat, impermeable, shear-free surface: v_n = 0, d v_t / d n = 0."""

    names = ["free_surface"]
    kind = BC_FREE_SURFACE

    def get_mathematical_representation(self, field_name: str = "v") -> str:
        ax = self.grid.axes[self.axis]
        return f"{field_name}_{ax} = 0, d{field_name}_t/d{ax} = 0 at {ax}={self.axis_coord}"


WALL_BC_CLASSES: dict[str, type[PowderWallBC]] = {
    cls.names[0]: cls for cls in (MovingWallBC, NoSlipWallBC, FreeSurfaceBC)
}
"""dict: registered name -> class of every boundary operator of this package"""


def bc_data_for_wall(wall) -> dict[str, Any] | str:
    """py-pde BC data for a scene wall (a :class:`pde_powder.scene.Wall`)."""
    if wall.kind == "periodic":
        return "periodic"
    friction = getattr(wall, "friction_deg", None)
    extra = {} if friction is None else {"friction_deg": friction}
    if wall.kind == "no_slip":
        return {"type": "no_slip", **extra}
    if wall.kind == "free_surface":
        return {"type": "free_surface"}
    if wall.kind == "moving":
        return {"type": "moving_wall", "speed": wall.speed, "direction": list(wall.direction),
                "waveform": wall.waveform, "period": wall.period if wall.period is not None else 1.0,
                "phase": wall.phase, **extra}
    raise ValueError(f"unknown wall kind {wall.kind!r}")
