"""Scene schema: frozen dataclasses, validation and conversion to/from plain dicts.

Everything is SI: lengths in m, times in s, speeds in m/s, densities in kg/m^3,
pressures in Pa, viscosities in Pa s. ``scene_from_dict`` is the single place
where a scene is validated; the dataclasses themselves do not re-check values
when built by hand (use :meth:`Scene.replace` for a validated copy).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar, Union

from .errors import SceneError

WALL_SIDES = ("x_lo", "x_hi", "y_lo", "y_hi", "z_lo", "z_hi")
#: side -> (axis index, upper side?): x_lo = (0, False) ... z_hi = (2, True)
WALL_SIDE_AXIS = {side: (i // 2, bool(i % 2)) for i, side in enumerate(WALL_SIDES)}
WALL_KINDS = ("no_slip", "moving", "free_surface", "periodic")
WAVEFORMS = ("square", "sine", "cosine", "constant")
MATERIAL_KINDS = ("powder", "newtonian")
INITIAL_KINDS = ("uniform", "hydrostatic")
BACKENDS = ("numba", "numpy")
#: run.pressure of the semi-implicit stepper
PRESSURE_TREATMENTS = ("implicit", "explicit")
#: run.preconditioner of the semi-implicit stepper (the registry of
#: pde_powder.stepping.preconditioners; a test keeps the two equal)
PRECONDITIONER_NAMES = ("amg", "jacobi", "sgs")
#: run.nonlinear: how the semi-implicit stepper solves its nonlinear viscous system
NONLINEAR_SOLVERS = ("auto", "newton", "picard")
DEFAULT_TRACKERS = ("mass_drift", "max_speed", "instability_guard")
STORED_FIELDS = ("eps", "v")
#: axes a stored plane can be normal to
PLANE_AXES = ("x", "y", "z")
#: keys of one ``diagnostics.planes`` entry
PLANE_KEYS = ("axis", "index", "at")
DEFAULT_GRAVITY = (0.0, 0.0, -9.81)
#: default minimal shear rate (1/s): wall speed 0.13e-3 m/s over the box height 0.0508 m
DEFAULT_GDOT_MIN = 0.13e-3 / 0.0508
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
class PowderMaterial:
    """Dense powder with the frictional plastic-potential rheology.

    rho_s: grain density (kg/m^3); phi_deg: internal friction angle (deg);
    eps_min, eps_max: solid volume fractions where the frictional pressure
    starts and diverges (-); Fr: pressure scale (Pa); eta, p: pressure-law
    exponents (-); delta: regularisation of the divergence at eps_max (-);
    gdot_min: minimal shear rate in the viscosity (1/s); mu_cap: optional
    upper cap on the viscosity (Pa s), None = no cap.
    """

    kind: ClassVar[str] = "powder"
    rho_s: float = 1400.0
    phi_deg: float = 30.0
    eps_min: float = 0.50
    eps_max: float = 0.64
    Fr: float = 1000.0
    eta: float = 3.0
    p: float = 3.0
    delta: float = 0.01
    gdot_min: float = DEFAULT_GDOT_MIN
    mu_cap: float | None = None


@dataclass(frozen=True)
class NewtonianMaterial:
    """Weakly compressible Newtonian fluid (default: glycerin).

    rho = rho_s * eps and P = rho_s c^2 (eps/eps0 - 1), with rho_s (kg/m^3),
    viscosity mu (Pa s), reference "volume fraction" eps0 (-) and sound
    speed c = sound_speed (m/s).
    """

    kind: ClassVar[str] = "newtonian"
    rho_s: float = 1261.0
    mu: float = 1.41
    eps0: float = 1.0
    sound_speed: float = 2.6

    @property
    def eps_max(self) -> float:
        """No packing limit for a fluid: ``inf``."""
        return math.inf


Material = Union[PowderMaterial, NewtonianMaterial]


@dataclass(frozen=True)
class Wall:
    """One wall of the box.

    kind: "no_slip" | "moving" | "free_surface" | "periodic". For moving
    walls only: speed (m/s, any sign), direction (unit vector tangential to
    the wall), waveform ("square" | "sine" | "cosine" | "constant"), period
    (s; None for a constant waveform) and phase (s). Non-moving walls keep
    these fields None.
    """

    kind: str = "no_slip"
    speed: float | None = None
    direction: tuple[float, float, float] | None = None
    waveform: str | None = None
    period: float | None = None
    phase: float | None = None

    @property
    def moving(self) -> bool:
        """True for a wall of kind "moving"."""
        return self.kind == "moving"

    def signal(self, t: float) -> float:
        """Waveform value s(t) (-) at time t (s); 0 for a non-moving wall.

        square: +1 if (t - phase) mod period < period/2 else -1, the mean 0 within 1e-9
        periods of a switch and the value just after at t = 0 (the rule of the compiled
        kernels, ``pde_powder.physics.waveforms``); sine/cosine: sin/cos(2 pi (t -
        phase)/period); constant: 1.
        """
        if not self.moving:
            return 0.0
        waveform = self.waveform or "square"
        if waveform == "constant":
            return 1.0
        tau = t - (self.phase or 0.0)
        period = self.period
        if waveform == "square":
            if abs(t) < 1e-9 * period:
                tau = 4e-9 * period - (self.phase or 0.0)
            frac = (tau % period) / period
            if abs(t) >= 1e-9 * period and min(frac, abs(frac - 0.5), 1.0 - frac) < 1e-9:
                return 0.0
            return 1.0 if frac < 0.5 else -1.0
        if waveform == "sine":
            return math.sin(2.0 * math.pi * tau / period)
        if waveform == "cosine":
            return math.cos(2.0 * math.pi * tau / period)
        raise SceneError(f"unknown waveform {waveform!r}; waveforms: {', '.join(WAVEFORMS)}")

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
    """Time integration: t_end, save_every, dt (s; dt None = from stability
    limits), stepper name, cfl safety factor in (0, 1], adaptive flag,
    tolerance of adaptive steppers, and the py-pde backend of the stepping loop:
    "numpy" (default: py-pde's Python loop around our compiled, disk-cached rate,
    so a second run compiles nothing) or "numba" (py-pde jit-compiles the whole
    stepper, about a minute on every run, for tiny grids with many steps).
    The semi-implicit stepper also reads picard_tol (relative change of v that ends the
    Picard iterations), picard_max (iterations before the step is halved),
    linear_rtol (relative residual of each GMRES solve), pressure ("implicit":
    linearised pressure in the implicit solve, the step is bound by advection only;
    "explicit": bound by the acoustic limit), pressure_theta (implicit weight theta in
    [0.5, 1] of the new pressure: 1 = backward Euler, damps acoustic waves; 0.5 = Crank-
    Nicolson, keeps them), preconditioner ("sgs" | "jacobi" | "amg"), nonlinear ("picard":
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
class Diagnostics:
    """Tracker names, tracker interval ``every`` (s; None = save_every/10),
    whether to show a progress bar, the fields written to the output file
    (``fields``: a subset of "eps", "v"; empty = no output file is written) and
    ``planes``: empty = the full 3D state is stored; otherwise only these 2D
    slices (all normal to one axis) of the fields are stored."""

    trackers: tuple[str, ...] = DEFAULT_TRACKERS
    every: float | None = None
    progress: bool = True
    fields: tuple[str, ...] = STORED_FIELDS
    planes: tuple[Plane, ...] = ()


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
        return scene_from_dict(scene_to_dict(dataclasses.replace(self, **changes)))


# --------------------------------------------------------------------------- key sets

TOP_KEYS = ("name", "description", "box", "grid", "material", "walls", "gravity",
            "initial", "run", "diagnostics", "model")
BOX_KEYS = ("size",)
GRID_KEYS = ("cells",)
POWDER_KEYS = ("kind",) + tuple(f.name for f in dataclasses.fields(PowderMaterial))
NEWTONIAN_KEYS = ("kind",) + tuple(f.name for f in dataclasses.fields(NewtonianMaterial))
WALL_KEYS = tuple(f.name for f in dataclasses.fields(Wall))
INITIAL_KEYS = tuple(f.name for f in dataclasses.fields(Initial))
RUN_KEYS = tuple(f.name for f in dataclasses.fields(Run))
DIAGNOSTICS_KEYS = tuple(f.name for f in dataclasses.fields(Diagnostics))
MODEL_KEYS = tuple(f.name for f in dataclasses.fields(Model))

#: dotted table path ("" = top level) -> keys the schema allows in it
SCHEMA_TABLES: dict[str, tuple[str, ...]] = {
    "": TOP_KEYS,
    "box": BOX_KEYS,
    "grid": GRID_KEYS,
    "material": tuple(dict.fromkeys(POWDER_KEYS + NEWTONIAN_KEYS)),
    "walls": WALL_SIDES,
    **{f"walls.{side}": WALL_KEYS for side in WALL_SIDES},
    "initial": INITIAL_KEYS,
    "run": RUN_KEYS,
    "diagnostics": DIAGNOSTICS_KEYS,
    "model": MODEL_KEYS,
}


# --------------------------------------------------------------------------- helpers


def _fmt(v: Any) -> str:
    """Format a value for messages, TOML-like."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return repr(v)


def _typename(v: Any) -> str:
    names = {bool: "boolean", int: "integer", float: "float", str: "string",
             list: "array", tuple: "array", dict: "table"}
    return names.get(type(v), type(v).__name__)


def _u(unit: str) -> str:
    return f" {unit}" if unit else ""


def _allowed(keys) -> str:
    return ", ".join(sorted(keys, key=str.lower))


def _unknown(prefix: str, key: str, allowed, extra: str = "") -> SceneError:
    full = f"{prefix}.{key}" if prefix else str(key)
    where = f"in [{prefix}]" if prefix else "at top level"
    return SceneError(f"unknown scene key {full!r}; allowed keys {where}{extra}: {_allowed(allowed)}")


def _table(prefix: str, value: Any, allowed=None) -> dict:
    """Check a table; drop None values (= absent); reject unknown keys."""
    if not isinstance(value, dict):
        raise SceneError(f"[{prefix}] must be a table, got {_fmt(value)} ({_typename(value)})")
    if allowed is not None:
        for k in value:
            if k not in allowed:
                raise _unknown(prefix, k, allowed)
    return {k: v for k, v in value.items() if v is not None}


def _required(table: dict, prefix: str, key: str, why: str = "") -> Any:
    if key not in table:
        raise SceneError(f"missing required scene key '{prefix}.{key}'{why}")
    return table[key]


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _num(key: str, v: Any, unit: str = "") -> float:
    if not _is_num(v):
        what = f"a number ({unit})" if unit else "a number"
        raise SceneError(f"{key} must be {what}, got {_fmt(v)} ({_typename(v)})")
    return float(v)


def _finite(key: str, v: Any, unit: str = "") -> float:
    x = _num(key, v, unit)
    if not math.isfinite(x):
        raise SceneError(f"{key} = {_fmt(x)} must be a finite number{_u(unit)}")
    return x


def _positive(key: str, v: Any, unit: str = "") -> float:
    x = _num(key, v, unit)
    if not math.isfinite(x):
        raise SceneError(f"{key} = {_fmt(x)} must be a finite number > 0{_u(unit)}")
    if x <= 0:
        raise SceneError(f"{key} = {_fmt(x)} must be > 0{_u(unit)}")
    return x


def _in_range(key: str, v: Any, lo: float, hi: float, *, hi_closed: bool = False,
              lo_closed: bool = False, hi_label: str | None = None, unit: str = "",
              note: str = "") -> float:
    x = _num(key, v, unit)
    ok = math.isfinite(x) and (x >= lo if lo_closed else x > lo) and (x <= hi if hi_closed else x < hi)
    if not ok:
        rng = f"{'[' if lo_closed else '('}{lo:g}, {hi_label or f'{hi:g}'}{']' if hi_closed else ')'}"
        raise SceneError(f"{key} = {_fmt(x)}{note} is outside the allowed range {rng}{_u(unit)}")
    return x


def _vec3(key: str, v: Any, what: str, unit: str = "", check=math.isfinite) -> tuple[float, float, float]:
    if (not isinstance(v, (list, tuple)) or len(v) != 3
            or not all(_is_num(x) and check(float(x)) for x in v)):
        raise SceneError(f"{key} = {_fmt(v)} must be three {what}{_u(unit)}")
    return tuple(float(x) for x in v)


def _str(key: str, v: Any, nonempty: bool = False) -> str:
    if not isinstance(v, str):
        raise SceneError(f"{key} must be a string, got {_fmt(v)} ({_typename(v)})")
    if nonempty and not v.strip():
        raise SceneError(f"{key} must be a non-empty string, got {v!r}")
    return v


def _choice(key: str, v: Any, choices) -> str:
    s = _str(key, v)
    if s not in choices:
        raise SceneError(f"{key} = {s!r} must be one of {', '.join(map(repr, choices))}")
    return s


def _bool(key: str, v: Any) -> bool:
    if not isinstance(v, bool):
        raise SceneError(f"{key} must be a boolean (true/false), got {_fmt(v)} ({_typename(v)})")
    return v


# --------------------------------------------------------------------------- parsing


def _material(value: Any) -> Material:
    m = _table("material", value)
    kind = _choice("material.kind", _required(m, "material", "kind", " (\"powder\" or \"newtonian\")"),
                   MATERIAL_KINDS)
    allowed, other, other_keys = ((POWDER_KEYS, "newtonian", NEWTONIAN_KEYS) if kind == "powder"
                                  else (NEWTONIAN_KEYS, "powder", POWDER_KEYS))
    for k in value:
        if k not in allowed:
            if k in other_keys:
                raise SceneError(
                    f"material.{k} is a key of kind {other!r} materials, not of kind {kind!r}; "
                    f"allowed keys in [material] for kind {kind!r}: {_allowed(allowed)}")
            raise _unknown("material", k, allowed, f" for kind {kind!r}")
    if kind == "newtonian":
        d = NewtonianMaterial()
        return NewtonianMaterial(
            rho_s=_positive("material.rho_s", m.get("rho_s", d.rho_s), "kg/m^3"),
            mu=_positive("material.mu", m.get("mu", d.mu), "Pa s"),
            eps0=_positive("material.eps0", m.get("eps0", d.eps0)),
            sound_speed=_positive("material.sound_speed", m.get("sound_speed", d.sound_speed), "m/s"),
        )
    d = PowderMaterial()
    eps_max = _in_range("material.eps_max", m.get("eps_max", d.eps_max), 0.0, 1.0)
    hi = f"eps_max={_fmt(eps_max)}"
    mu_cap = m.get("mu_cap")
    p = _num("material.p", m.get("p", d.p))
    if not (math.isfinite(p) and p >= 0):
        raise SceneError(f"material.p = {_fmt(p)} must be a finite number >= 0")
    return PowderMaterial(
        rho_s=_positive("material.rho_s", m.get("rho_s", d.rho_s), "kg/m^3"),
        phi_deg=_in_range("material.phi_deg", m.get("phi_deg", d.phi_deg), 0.0, 90.0, unit="deg"),
        eps_min=_in_range("material.eps_min", m.get("eps_min", d.eps_min), 0.0, eps_max, hi_label=hi),
        eps_max=eps_max,
        Fr=_positive("material.Fr", m.get("Fr", d.Fr), "Pa"),
        eta=_positive("material.eta", m.get("eta", d.eta)),
        p=p,
        delta=_in_range("material.delta", m.get("delta", d.delta), 0.0, eps_max, hi_label=hi),
        gdot_min=_positive("material.gdot_min", m.get("gdot_min", d.gdot_min), "1/s"),
        mu_cap=None if mu_cap is None else _positive("material.mu_cap", mu_cap, "Pa s"),
    )


def _wall(side: str, value: Any) -> Wall:
    prefix = f"walls.{side}"
    t = _table(prefix, value, WALL_KEYS)
    kind = _choice(f"{prefix}.kind", _required(t, prefix, "kind", f" ({', '.join(map(repr, WALL_KINDS))})"),
                   WALL_KINDS)
    if kind != "moving":
        extra = [k for k in t if k != "kind"]
        if extra:
            raise SceneError(f"{prefix}.{extra[0]} is only allowed on kind 'moving' walls, "
                             f"but {prefix}.kind = {kind!r}; allowed keys in [{prefix}] for kind "
                             f"{kind!r}: kind")
        return Wall(kind=kind)
    speed = _finite(f"{prefix}.speed", _required(t, prefix, "speed", " (m/s) for a moving wall"), "m/s")
    direction = _vec3(f"{prefix}.direction", t.get("direction", (1.0, 0.0, 0.0)), "finite numbers")
    norm = math.sqrt(sum(c * c for c in direction))
    if abs(norm - 1.0) > DIRECTION_TOL:
        raise SceneError(f"{prefix}.direction = {_fmt(direction)} must be a unit vector "
                         f"(|direction| = {norm!r}, allowed 1 +- {DIRECTION_TOL:g})")
    axis, _ = WALL_SIDE_AXIS[side]
    if abs(direction[axis]) > DIRECTION_TOL:
        raise SceneError(f"{prefix}.direction = {_fmt(direction)} must be tangential to the wall: "
                         f"its {'xyz'[axis]} component (along the wall normal) must be 0")
    waveform = _choice(f"{prefix}.waveform", t.get("waveform", "square"), WAVEFORMS)
    period = None
    if waveform != "constant" or "period" in t:
        why = f" (s) for waveform {waveform!r}"
        period = _positive(f"{prefix}.period", _required(t, prefix, "period", why), "s")
    phase = _finite(f"{prefix}.phase", t.get("phase", 0.0), "s")
    return Wall(kind=kind, speed=speed, direction=direction, waveform=waveform,
                period=period, phase=phase)


def _walls(value: Any) -> Walls:
    t = _table("walls", value, WALL_SIDES)
    missing = [s for s in WALL_SIDES if s not in t]
    if missing:
        raise SceneError(f"missing wall table(s) {', '.join(f'[walls.{s}]' for s in missing)}; "
                         f"all six sides {', '.join(WALL_SIDES)} are required")
    walls = Walls(**{side: _wall(side, t[side]) for side in WALL_SIDES})
    for lo, hi in zip(WALL_SIDES[0::2], WALL_SIDES[1::2]):
        if (walls[lo].kind == "periodic") != (walls[hi].kind == "periodic"):
            raise SceneError(f"walls.{lo}.kind = {walls[lo].kind!r} but walls.{hi}.kind = "
                             f"{walls[hi].kind!r}: 'periodic' must be set on both sides of an axis "
                             f"or on neither")
    return walls


def _initial(value: Any, material: Material) -> Initial:
    t = _table("initial", value, INITIAL_KEYS)
    kind = _choice("initial.kind", t.get("kind", "hydrostatic"), INITIAL_KINDS)
    if isinstance(material, PowderMaterial):
        given = "eps" in t
        eps = _in_range("initial.eps", t.get("eps", material.eps_min + 0.05), 0.0, material.eps_max,
                        hi_label=f"eps_max={_fmt(material.eps_max)}",
                        note="" if given else " (default eps_min + 0.05)")
    else:
        eps = _positive("initial.eps", t.get("eps", material.eps0))
    velocity = _vec3("initial.velocity", t.get("velocity", (0.0, 0.0, 0.0)), "finite numbers", "m/s")
    return Initial(kind=kind, eps=eps, velocity=velocity)


def _run(value: Any) -> Run:
    t = _table("run", value, RUN_KEYS)
    t_end = _positive("run.t_end", _required(t, "run", "t_end", " (s)"), "s")
    dt = None
    if "dt" in t:
        dt = _positive("run.dt", t["dt"], "s")
        if dt > t_end:
            raise SceneError(f"run.dt = {_fmt(dt)} must be <= run.t_end = {_fmt(t_end)} s")
    save_every = _positive("run.save_every", _required(t, "run", "save_every", " (s)"), "s")
    if save_every > t_end:
        raise SceneError(f"run.save_every = {_fmt(save_every)} must be <= run.t_end = {_fmt(t_end)} s")
    d = Run(t_end=t_end, save_every=save_every)
    return Run(
        t_end=t_end, save_every=save_every, dt=dt,
        stepper=_str("run.stepper", t.get("stepper", d.stepper), nonempty=True),
        cfl=_in_range("run.cfl", t.get("cfl", d.cfl), 0.0, 1.0, hi_closed=True),
        adaptive=_bool("run.adaptive", t.get("adaptive", d.adaptive)),
        tolerance=_positive("run.tolerance", t.get("tolerance", d.tolerance)),
        backend=_choice("run.backend", t.get("backend", d.backend), BACKENDS),
        picard_tol=_in_range("run.picard_tol", t.get("picard_tol", d.picard_tol), 0.0, 1.0),
        picard_max=_picard_max(t.get("picard_max", d.picard_max)),
        linear_rtol=_in_range("run.linear_rtol", t.get("linear_rtol", d.linear_rtol), 0.0, 1.0),
        pressure=_choice("run.pressure", t.get("pressure", d.pressure), PRESSURE_TREATMENTS),
        pressure_theta=_in_range("run.pressure_theta", t.get("pressure_theta", d.pressure_theta),
                                 0.5, 1.0, lo_closed=True, hi_closed=True),
        preconditioner=_choice("run.preconditioner", t.get("preconditioner", d.preconditioner),
                               PRECONDITIONER_NAMES),
        nonlinear=_choice("run.nonlinear", t.get("nonlinear", d.nonlinear), NONLINEAR_SOLVERS),
        dt_max=None if t.get("dt_max") is None else _positive("run.dt_max", t["dt_max"], "s"),
        dt_min=_positive("run.dt_min", t.get("dt_min", d.dt_min), "s"),
    )


def _picard_max(value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise SceneError(f"run.picard_max = {_fmt(value)} must be an integer >= 1")
    return value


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


def _planes(value: Any, size: tuple[float, float, float], cells: tuple[int, int, int],
            fields: tuple[str, ...]) -> tuple[Plane, ...]:
    key = "diagnostics.planes"
    form = ('a list of tables such as [{axis = "z", index = 3}] or '
            '[{axis = "y", at = 0.1118}]')
    if not isinstance(value, (list, tuple)):
        raise SceneError(f"{key} = {_fmt(value)} must be {form}")
    if value and not fields:
        raise SceneError(f"{key} stores slices of diagnostics.fields, but diagnostics.fields "
                         f"= [] (no output); name at least one of "
                         f"{', '.join(map(repr, STORED_FIELDS))} or set {key} = []")
    planes, seen = [], {}
    for i, entry in enumerate(value):
        prefix = f"{key}[{i}]"
        if not isinstance(entry, dict):
            raise SceneError(f"{prefix} = {_fmt(entry)} must be a table, e.g. "
                             f'{{axis = "z", index = 3}}')
        t = _table(prefix, entry, PLANE_KEYS)
        axis_name = _choice(f"{prefix}.axis",
                            _required(t, prefix, "axis", f" ({', '.join(map(repr, PLANE_AXES))})"),
                            PLANE_AXES)
        axis = PLANE_AXES.index(axis_name)
        n, length = cells[axis], size[axis]
        if ("index" in t) == ("at" in t):
            raise SceneError(f"{prefix} needs exactly one of 'index' (cell index, 0 to "
                             f"{n - 1} along {axis_name}) and 'at' (m, 0 to {length!r} along "
                             f"{axis_name}); got {'both' if 'index' in t else 'neither'}")
        if "index" in t:
            index = t["index"]
            if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < n:
                raise SceneError(
                    f"{prefix}.index = {_fmt(index)} must be an integer in the allowed range "
                    f"[0, {n - 1}] (grid.cells along {axis_name} = {n})")
            plane = Plane(axis=axis_name, index=index)
        else:
            at = _num(f"{prefix}.at", t["at"], "m")
            if not (math.isfinite(at) and 0.0 <= at <= length):
                raise SceneError(f"{prefix}.at = {_fmt(at)} m is outside the box: allowed range "
                                 f"[0, {length!r}] m (box.size along {axis_name})")
            plane = Plane(axis=axis_name, at=at)
        if planes and axis_name != planes[0].axis:
            raise SceneError(
                f"{prefix}.axis = {axis_name!r} but {key}[0].axis = {planes[0].axis!r}: all "
                "planes of a run must be normal to one axis (the output file holds one 2D "
                "grid); run the scene once per axis")
        _, cell, coord = plane_cell(plane, size, cells)
        if cell in seen:
            raise SceneError(f"{prefix} selects the same plane as {key}[{seen[cell]}] "
                             f"({axis_name} cell index {cell}, {axis_name} = {coord:.6g} m); "
                             "each plane may be stored once")
        seen[cell] = i
        planes.append(plane)
    return tuple(planes)


def _diagnostics(value: Any, size: tuple[float, float, float],
                 cells: tuple[int, int, int]) -> Diagnostics:
    t = _table("diagnostics", value, DIAGNOSTICS_KEYS)
    trackers = t.get("trackers", DEFAULT_TRACKERS)
    if not isinstance(trackers, (list, tuple)) or not all(isinstance(x, str) and x.strip() for x in trackers):
        raise SceneError(f"diagnostics.trackers = {_fmt(trackers)} must be a list of non-empty strings")
    every = t.get("every")
    fields = t.get("fields", STORED_FIELDS)
    if not isinstance(fields, (list, tuple)) or not all(isinstance(x, str) for x in fields):
        raise SceneError(f"diagnostics.fields = {_fmt(fields)} must be a list of field names "
                         f"from {', '.join(map(repr, STORED_FIELDS))} (empty: no output file)")
    for name in fields:
        if name not in STORED_FIELDS:
            raise SceneError(f"diagnostics.fields: {name!r} is not a stored field; "
                             f"allowed: {', '.join(map(repr, STORED_FIELDS))}")
    if len(set(fields)) != len(fields):
        raise SceneError(f"diagnostics.fields = {_fmt(fields)} names a field twice")
    # stored in the canonical order, so the file layout does not depend on the list
    fields = tuple(f for f in STORED_FIELDS if f in fields)
    return Diagnostics(
        trackers=tuple(trackers),
        every=None if every is None else _positive("diagnostics.every", every, "s"),
        progress=_bool("diagnostics.progress", t.get("progress", True)),
        fields=fields,
        planes=_planes(t.get("planes", ()), size, cells, fields),
    )


def _model(value: Any) -> Model:
    t = _table("model", value, MODEL_KEYS)
    d = Model()
    return Model(
        inertia=_bool("model.inertia", t.get("inertia", d.inertia)),
        incompressible=_bool("model.incompressible", t.get("incompressible", d.incompressible)),
        specialise=_bool("model.specialise", t.get("specialise", d.specialise)),
    )


def scene_from_dict(data: dict) -> Scene:
    """Validate a plain nested dict (as read from TOML) and build a :class:`Scene`.

    Fills in defaults, converts ints to floats where floats are expected and
    lists to tuples. Raises :class:`SceneError` naming the offending dotted key.
    Keys whose value is None are treated as absent.
    """
    t = _table("", data, TOP_KEYS) if isinstance(data, dict) else None
    if t is None:
        raise SceneError(f"a scene must be a table (dict), got {_typename(data)}")
    name = _str("name", _required_top(t, "name"), nonempty=True)
    box = Box(size=_vec3("box.size", _required(_table("box", _required_top(t, "box"), BOX_KEYS),
                                                "box", "size", " (m)"),
                         "finite numbers > 0", "m", check=lambda x: math.isfinite(x) and x > 0))
    cells = _required(_table("grid", _required_top(t, "grid"), GRID_KEYS), "grid", "cells")
    if (not isinstance(cells, (list, tuple)) or len(cells) != 3
            or not all(isinstance(n, int) and not isinstance(n, bool) and n >= 1 for n in cells)):
        raise SceneError(f"grid.cells = {_fmt(cells)} must be three integers >= 1")
    material = _material(_required_top(t, "material"))
    return Scene(
        name=name,
        description=_str("description", t.get("description", "")),
        box=box,
        grid=Grid(cells=tuple(cells)),
        material=material,
        walls=_walls(_required_top(t, "walls")),
        gravity=_vec3("gravity", t.get("gravity", DEFAULT_GRAVITY), "finite numbers", "m/s^2"),
        initial=_initial(t.get("initial", {}), material),
        run=_run(_required_top(t, "run")),
        diagnostics=_diagnostics(t.get("diagnostics", {}), box.size, tuple(cells)),
        model=_model(t.get("model", {})),
    )


def _required_top(t: dict, key: str) -> Any:
    if key not in t:
        raise SceneError(f"missing required scene key {key!r}")
    return t[key]


def _plain(v: Any) -> Any:
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return v


def _fields(obj: Any) -> dict:
    return {f.name: _plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)
            if getattr(obj, f.name) is not None}


def scene_to_dict(scene: Scene) -> dict:
    """Plain nested dict of a scene (tuples -> lists, None fields omitted),
    in TOML table order; ``scene_from_dict`` inverts it."""
    return {
        "name": scene.name,
        "description": scene.description,
        "gravity": _plain(scene.gravity),
        "box": _fields(scene.box),
        "grid": _fields(scene.grid),
        "material": {"kind": scene.material.kind, **_fields(scene.material)},
        "walls": {side: _fields(wall) for side, wall in scene.walls.items()},
        "initial": _fields(scene.initial),
        "run": _fields(scene.run),
        "diagnostics": {**_fields(scene.diagnostics),
                        "planes": [_fields(p) for p in scene.diagnostics.planes]},
        "model": _fields(scene.model),
    }
