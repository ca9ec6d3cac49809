"""The scene's frozen dataclasses, its named constants and the plane geometry.

Everything is SI: lengths in m, times in s, speeds in m/s, densities in kg/m^3,
pressures in Pa, viscosities in Pa s. The dataclasses do not check their values when
built by hand; :func:`pde_powder.scene.validate.scene_from_dict` is the one place where a
scene is validated (use :meth:`Scene.replace` for a validated copy).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from .errors import SceneError
from .material_classes import (
    DEFAULT_GDOT_MIN,
    MATERIAL_KINDS,
    Material,
    NewtonianMaterial,
    PowderMaterial,
)

__all__ = [
    "WALL_SIDES",
    "WALL_SIDE_AXIS",
    "WALL_KINDS",
    "WAVEFORMS",
    "MATERIAL_KINDS",
    "INITIAL_KINDS",
    "BACKENDS",
    "PRESSURE_TREATMENTS",
    "PRECONDITIONER_NAMES",
    "NONLINEAR_SOLVERS",
    "DEFAULT_TRACKERS",
    "STORED_FIELDS",
    "PLANE_AXES",
    "PLANE_KEYS",
    "DEFAULT_GRAVITY",
    "DEFAULT_GDOT_MIN",
    "DIRECTION_TOL",
    "side_axis",
    "Box",
    "Grid",
    "PowderMaterial",
    "NewtonianMaterial",
    "Material",
    "Wall",
    "Walls",
    "Initial",
    "Run",
    "Model",
    "Plane",
    "Probe",
    "Diagnostics",
    "Scene",
    "plane_cell",
    "plane_cells",
]

WALL_SIDES = ("x_lo", "x_hi", "y_lo", "y_hi", "z_lo", "z_hi")
#: side -> (axis index, upper side?): x_lo = (0, False) ... z_hi = (2, True)
WALL_SIDE_AXIS = {side: (i // 2, bool(i % 2)) for i, side in enumerate(WALL_SIDES)}
WALL_KINDS = ("no_slip", "moving", "free_surface", "periodic")
WAVEFORMS = ("square", "sine", "cosine", "constant")
INITIAL_KINDS = ("uniform", "hydrostatic")
BACKENDS = ("numba", "numpy")
#: run.pressure of the semi-implicit stepper
PRESSURE_TREATMENTS = ("implicit", "explicit")
#: run.preconditioner of the semi-implicit stepper (the registry of
#: pde_powder.stepping.preconditioners; a test keeps the two equal)
PRECONDITIONER_NAMES = ("amg", "gmg", "jacobi", "sgs")
#: run.nonlinear: how the semi-implicit stepper solves its nonlinear viscous system
NONLINEAR_SOLVERS = ("auto", "newton", "picard")
DEFAULT_TRACKERS = ("mass_drift", "max_speed", "instability_guard")
STORED_FIELDS = ("eps", "v")
#: axes a stored plane can be normal to
PLANE_AXES = ("x", "y", "z")
#: keys of one ``diagnostics.planes`` entry
PLANE_KEYS = ("axis", "index", "at")
DEFAULT_GRAVITY = (0.0, 0.0, -9.81)
#: tolerance on |direction| = 1 and on its normal component
DIRECTION_TOL = 1e-9


def side_axis(side: str) -> tuple[int, bool]:
    """Return ``(axis, upper)`` of a wall side, e.g. ``side_axis("y_hi") == (1, True)``."""
    try:
        return WALL_SIDE_AXIS[side]
    except KeyError:
        raise SceneError(f"unknown wall side {side!r}; sides: {', '.join(WALL_SIDES)}") from None


# --------------------------------------------------------------------------- dataclasses


@dataclass(frozen=True)
class Box:
    """The box ``[0, W] x [0, L] x [0, H]``; ``size = (W, L, H)`` in m."""

    size: tuple[float, float, float]


@dataclass(frozen=True)
class Grid:
    """Cell counts ``(nx, ny, nz)`` of the Cartesian grid (integers >= 1)."""

    cells: tuple[int, int, int]


@dataclass(frozen=True)
class Wall:
    """One wall of the box.

    kind: "no_slip" | "moving" | "free_surface" | "periodic". For moving
    walls only: speed (m/s, any sign), direction (unit vector tangential to
    the wall), waveform ("square" | "sine" | "cosine" | "constant"), period
    (s; None for a constant waveform) and phase (s). Non-moving walls keep
    these fields None. stick_layer: True on a moving or no_slip wall whose first
    cell layer carries the wall velocity (physics/stick_layer.py); None = no layer.
    friction_deg: Coulomb wall friction angle phi_w (deg, 0 < phi_w < 90) of a
    "no_slip" or "moving" wall; None: no slip.
    """

    kind: str = "no_slip"
    speed: float | None = None
    direction: tuple[float, float, float] | None = None
    waveform: str | None = None
    period: float | None = None
    phase: float | None = None
    stick_layer: bool | None = None
    friction_deg: float | None = None

    @property
    def moving(self) -> bool:
        """True for a wall of kind "moving"."""
        return self.kind == "moving"

    def signal(self, t: float) -> float:
        """Waveform value s(t) (-) at time t (s); 0 for a non-moving wall.

        The rule of the compiled kernels, :func:`pde_powder.physics.waveforms.waveform_value`
        (its numpy twin evaluates it here): square +1 / -1 in the first / second half
        period with the mean 0 within 1e-9 periods of a switch, sine and cosine of
        2 pi (t - phase) / period, constant 1; at t = 0 the value just after.
        """
        if not self.moving:
            return 0.0
        # imported when called, so that importing the scene package imports no numba
        from pde_powder.physics.waveforms import WAVEFORM_CODES, waveform_value_np

        waveform = self.waveform or "square"
        if waveform not in WAVEFORM_CODES:
            raise SceneError(f"unknown waveform {waveform!r}; waveforms: {', '.join(WAVEFORMS)}")
        # a constant waveform has no period (None); the rule reads it only at t = 0
        period = 1.0 if self.period is None else self.period
        return float(waveform_value_np(WAVEFORM_CODES[waveform], t, period, self.phase or 0.0))

    def velocity(self, t: float) -> tuple[float, float, float]:
        """Wall velocity (m/s) at time t (s): speed * s(t) * direction; zeros if not moving."""
        if not self.moving:
            return (0.0, 0.0, 0.0)
        a = self.speed * self.signal(t)
        d = self.direction or (1.0, 0.0, 0.0)
        return (a * d[0], a * d[1], a * d[2])


@dataclass(frozen=True)
class Walls:
    """The six walls; also indexable by side name: ``walls["y_lo"]``."""

    x_lo: Wall = field(default_factory=Wall)
    x_hi: Wall = field(default_factory=Wall)
    y_lo: Wall = field(default_factory=Wall)
    y_hi: Wall = field(default_factory=Wall)
    z_lo: Wall = field(default_factory=Wall)
    z_hi: Wall = field(default_factory=Wall)

    def __getitem__(self, side: str) -> Wall:
        if side not in WALL_SIDES:
            raise KeyError(side)
        return getattr(self, side)

    def items(self) -> tuple[tuple[str, Wall], ...]:
        """``((side, wall), ...)`` in the order of WALL_SIDES."""
        return tuple((side, getattr(self, side)) for side in WALL_SIDES)


@dataclass(frozen=True)
class Initial:
    """Initial state: kind "uniform" | "hydrostatic"; eps: volume fraction (-) of
    the uniform state (filled in by validation); velocity: uniform velocity (m/s)."""

    kind: str = "hydrostatic"
    eps: float | None = None
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Run:
    """Time integration: t_end, save_every (at most t_end: validation shortens a longer
    one to t_end, with a logged note), dt (s; dt None = from stability limits), stepper
    name, cfl safety factor in (0, 1], adaptive flag, tolerance of adaptive steppers, and
    the py-pde backend of the stepping loop:
    "numpy" (default: py-pde's Python loop around our compiled, disk-cached rate,
    so a second run compiles nothing) or "numba" (py-pde jit-compiles the whole
    stepper, about a minute on every run, for tiny grids with many steps).
    The semi-implicit stepper also reads picard_tol (relative change of v that ends the
    Picard iterations), picard_max (iterations before the step is halved),
    linear_rtol (relative residual of each GMRES solve), pressure ("implicit":
    linearised pressure in the implicit solve, the step is bound by advection only;
    "explicit": bound by the acoustic limit), pressure_theta (implicit weight theta in
    [0.5, 1] of the new pressure: 1 = backward Euler, damps acoustic waves; 0.5 = Crank-
    Nicolson, keeps them), preconditioner ("sgs" | "jacobi" | "amg" | "gmg"), nonlinear ("picard":
    frozen viscosities, Anderson-accelerated; "newton": Newton steps with the exact tangent
    of the frictional law after one Picard iteration, faster in developed flow, slower right
    after an impulsive start; "auto": Newton, backing off to Picard for 1, 2, 4, ... steps
    after each step whose Newton solve ran past its GMRES budget; all stop at picard_tol) and,
    with adaptive = true, tolerance (local error of a step relative to the wall speed),
    cfl (target Courant number of the actual velocity), dt_max and dt_min (s)."""

    t_end: float
    save_every: float
    dt: float | None = None
    stepper: str = "runge-kutta"
    cfl: float = 0.5
    adaptive: bool = False
    tolerance: float = 1e-5
    picard_tol: float = 1e-3
    picard_max: int = 30
    linear_rtol: float = 1e-8
    pressure: str = "explicit"
    pressure_theta: float = 0.5
    preconditioner: str = "sgs"
    nonlinear: str = "picard"
    dt_max: float | None = None
    dt_min: float = 1e-9
    backend: str = "numpy"
    #: s of wall time after which the run stops cleanly, resumable (None: no limit)
    wall_limit: float | None = None


@dataclass(frozen=True)
class Model:
    """Which terms the compiled rate contains (decided when the scene is compiled).

    inertia: keep the advective (inertial) momentum transport; false = Stokes flow,
    rho eps dv/dt = -div T + rho eps g. incompressible: freeze eps at its initial
    field (no continuity update; the velocity divergence is not constrained).
    specialise: compile a rate with only the terms, axes and velocity components the
    scene needs (false: the full fused kernel, e.g. for comparisons).
    """

    inertia: bool = True
    incompressible: bool = False
    specialise: bool = True


@dataclass(frozen=True)
class Plane:
    """One stored plane: the cells with ``index`` (0-based cell index) along ``axis``
    ("x" | "y" | "z"), or the cells containing the coordinate ``at`` (m) along it.
    Exactly one of ``index`` and ``at`` is set, as the scene gave it (so a scene
    with ``at`` keeps its meaning when ``grid.cells`` changes); see
    :func:`plane_cells` for the cell index and the coordinate it resolves to."""

    axis: str
    index: int | None = None
    at: float | None = None


@dataclass(frozen=True)
class Probe:
    """A point ``at`` = (x, y, z) (m, inside the box) where the tracker ``probes``
    records eps and v under ``name`` (see :mod:`pde_powder.diagnostics.probes`)."""

    name: str
    at: tuple[float, float, float]


@dataclass(frozen=True)
class Diagnostics:
    """Tracker names, tracker interval ``every`` (s; None = save_every/10),
    whether to show a progress bar, the fields written to the output file
    (``fields``: a subset of "eps", "v"; empty = no output file is written) and
    ``planes``: empty = the full 3D state is stored; otherwise only these 2D
    slices (all normal to one axis) of the fields are stored; ``probes``: points where
    the tracker ``probes`` records eps and v."""

    trackers: tuple[str, ...] = DEFAULT_TRACKERS
    every: float | None = None
    progress: bool = True
    fields: tuple[str, ...] = STORED_FIELDS
    planes: tuple[Plane, ...] = ()
    probes: tuple[Probe, ...] = ()


@dataclass(frozen=True)
class Scene:
    """A complete, validated simulation set-up (build it with ``scene_from_dict``,
    ``load_scene`` or ``builtin_scene``). gravity in m/s^2."""

    name: str
    box: Box
    grid: Grid
    material: Material
    walls: Walls
    run: Run
    description: str = ""
    gravity: tuple[float, float, float] = DEFAULT_GRAVITY
    initial: Initial = field(default_factory=Initial)
    diagnostics: Diagnostics = field(default_factory=Diagnostics)
    model: Model = field(default_factory=Model)

    @property
    def periodic(self) -> tuple[bool, bool, bool]:
        """Per axis: True iff both walls of that axis are "periodic"."""
        w = self.walls
        return tuple(
            w[lo].kind == "periodic" and w[hi].kind == "periodic"
            for lo, hi in zip(WALL_SIDES[0::2], WALL_SIDES[1::2])
        )

    @property
    def reference_speed(self) -> float:
        """Largest |speed| (m/s) over the moving walls; 0.0 if none moves."""
        return max((abs(w.speed) for _, w in self.walls.items() if w.moving), default=0.0)

    @property
    def spacing(self) -> tuple[float, float, float]:
        """Cell size (m) along x, y, z: size / cells."""
        return tuple(s / n for s, n in zip(self.box.size, self.grid.cells))

    def replace(self, **changes: Any) -> Scene:
        """A validated copy with the given top-level fields replaced."""
        # validation and conversion build on these classes: imported here, not at the top
        from .convert import scene_from_dict, scene_to_dict

        return scene_from_dict(scene_to_dict(dataclasses.replace(self, **changes)))


def plane_cell(plane: Plane, size: tuple[float, float, float],
               cells: tuple[int, int, int]) -> tuple[int, int, float]:
    """``(axis, index, coordinate)`` of a stored plane: axis 0, 1, 2 for x, y, z; the
    0-based cell index along it; the cell-centre coordinate (m) of that index.

    ``at`` selects the cell that contains it; on a face between two cells the upper
    one, and ``at`` = the box size the last cell. No range checks (validation does
    them)."""
    axis = PLANE_AXES.index(plane.axis)
    n, dx = cells[axis], size[axis] / cells[axis]
    if plane.index is not None:
        index = int(plane.index)
    else:
        # the 1e-9 cell tolerance puts a coordinate on a face in the upper cell despite
        # round-off (e.g. at = L/2 on an even grid)
        index = min(n - 1, max(0, math.floor(plane.at / dx + 1e-9)))
    return axis, index, (index + 0.5) * dx


def plane_cells(scene: "Scene") -> tuple[tuple[int, int, float], ...]:
    """``(axis, index, coordinate)`` of each of ``scene.diagnostics.planes`` (see
    :func:`plane_cell`), in the order given."""
    return tuple(plane_cell(p, scene.box.size, scene.grid.cells)
                 for p in scene.diagnostics.planes)
