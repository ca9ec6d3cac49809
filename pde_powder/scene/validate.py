"""Scene validation: the keys each table allows and ``scene_from_dict``, which turns a
plain nested dict (as read from TOML) into a checked :class:`~.classes.Scene`.

This is the one place where a scene's values are checked; every error names the dotted
key, the allowed range with its unit and the value given.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from typing import Any

from .checks import (
    _bool,
    _choice,
    _finite,
    _fmt,
    _in_range,
    _num,
    _positive,
    _required,
    _required_top,
    _str,
    _table,
    _typename,
    _vec3,
)
from .classes import (
    BACKENDS,
    DEFAULT_GRAVITY,
    DEFAULT_TRACKERS,
    DIRECTION_TOL,
    INITIAL_KINDS,
    NONLINEAR_SOLVERS,
    PLANE_AXES,
    PLANE_KEYS,
    PRECONDITIONER_NAMES,
    PRESSURE_TREATMENTS,
    STORED_FIELDS,
    WALL_KINDS,
    WALL_SIDE_AXIS,
    WALL_SIDES,
    WAVEFORMS,
    Box,
    Diagnostics,
    Grid,
    Initial,
    Material,
    Model,
    Plane,
    Run,
    Scene,
    Wall,
    Walls,
    plane_cell,
)
from .errors import SceneError
from .validate_material import MU_I_KEYS, NEWTONIAN_KEYS, POWDER_KEYS, _material
from .validate_output import probes, wall_limit

_logger = logging.getLogger("pde_powder.scene")

__all__ = [
    "TOP_KEYS",
    "BOX_KEYS",
    "GRID_KEYS",
    "POWDER_KEYS",
    "NEWTONIAN_KEYS",
    "WALL_KEYS",
    "INITIAL_KEYS",
    "RUN_KEYS",
    "DIAGNOSTICS_KEYS",
    "MODEL_KEYS",
    "SCHEMA_TABLES",
    "scene_from_dict",
]

TOP_KEYS = ("name", "description", "box", "grid", "material", "walls", "gravity",
            "initial", "run", "diagnostics", "model")
BOX_KEYS = ("size",)
GRID_KEYS = ("cells",)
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
    "material": tuple(dict.fromkeys(POWDER_KEYS + NEWTONIAN_KEYS + MU_I_KEYS)),
    "walls": WALL_SIDES,
    **{f"walls.{side}": WALL_KEYS for side in WALL_SIDES},
    "initial": INITIAL_KEYS,
    "run": RUN_KEYS,
    "diagnostics": DIAGNOSTICS_KEYS,
    "model": MODEL_KEYS,
}


def _wall(side: str, value: Any) -> Wall:
    prefix = f"walls.{side}"
    t = _table(prefix, value, WALL_KEYS)
    kind = _choice(f"{prefix}.kind", _required(t, prefix, "kind", f" ({', '.join(map(repr, WALL_KINDS))})"),
                   WALL_KINDS)
    stick = _stick_layer(prefix, kind, t)
    friction = _friction(prefix, kind, t)
    if kind != "moving":
        extra = [k for k in t if k not in ("kind", "stick_layer", "friction_deg")]
        if extra:
            raise SceneError(f"{prefix}.{extra[0]} is only allowed on kind 'moving' walls, "
                             f"but {prefix}.kind = {kind!r}; allowed keys in [{prefix}] for kind "
                             f"{kind!r}: kind"
                             + (", stick_layer, friction_deg" if kind == "no_slip" else ""))
        return Wall(kind=kind, stick_layer=stick, friction_deg=friction)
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
                period=period, phase=phase, stick_layer=stick, friction_deg=friction)


def _stick_layer(prefix: str, kind: str, t: dict) -> bool | None:
    """walls.SIDE.stick_layer: a boolean on moving and no_slip walls (True, or None for
    false/absent), not with a wall friction angle."""
    if "stick_layer" not in t:
        return None
    key = f"{prefix}.stick_layer"
    if kind not in ("moving", "no_slip"):
        raise SceneError(f"{key} is only allowed on kind 'moving' and 'no_slip' walls, but "
                         f"{prefix}.kind = {kind!r}")
    if _bool(key, t["stick_layer"]) and t.get("friction_deg") is not None:
        raise SceneError(f"{key} = true and {prefix}.friction_deg cannot be combined: a stick "
                         "layer holds the cells next to the wall at the wall velocity, so the "
                         "wall face cannot slip; drop one of the two")
    return True if t["stick_layer"] else None


def _friction(prefix: str, kind: str, t: dict) -> float | None:
    """walls.SIDE.friction_deg: the Coulomb wall friction angle (deg) or None (no slip)."""
    if "friction_deg" not in t:
        return None
    if kind not in ("no_slip", "moving"):
        raise SceneError(f"{prefix}.friction_deg is only allowed on kind 'no_slip' or 'moving' "
                         f"walls, but {prefix}.kind = {kind!r}")
    value = t["friction_deg"]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SceneError(f"{prefix}.friction_deg = {value!r} must be a number in the allowed "
                         "range (0, 90) deg (Coulomb wall friction angle phi_w)")
    return _in_range(f"{prefix}.friction_deg", value, 0.0, 90.0, unit="deg",
                     note=" (Coulomb wall friction angle phi_w)")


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
    if material.kind != "newtonian":  # powder and mu-i: the packing range applies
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
        # a short run of a scene (--set run.t_end=0.02 alone) stores its start and its end
        _logger.warning("run.save_every = %s s is longer than run.t_end = %s s: run.save_every "
                        "is set to run.t_end, so the run stores t = 0 and t = t_end",
                        _fmt(save_every), _fmt(t_end))
        save_every = t_end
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
        wall_limit=wall_limit("run.wall_limit", t.get("wall_limit")),
    )


def _picard_max(value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise SceneError(f"run.picard_max = {_fmt(value)} must be an integer >= 1")
    return value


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
        probes=probes(t.get("probes", ()), size),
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


