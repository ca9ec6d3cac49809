"""Validation of the scene keys of live output and run control: ``diagnostics.probes``
and ``run.wall_limit`` (called by :func:`pde_powder.scene.validate.scene_from_dict`)."""

from __future__ import annotations

import math
import re
from typing import Any

from .checks import _fmt, _table
from .classes import Probe
from .errors import SceneError

PROBE_KEYS = ("name", "at")
#: unit suffix of a wall-time string -> seconds
_DURATION_UNITS = {"s": 1.0, "m": 60.0, "min": 60.0, "h": 3600.0}
_DURATION = re.compile(r"^\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*(s|m|min|h)?\s*$")


def parse_duration(key: str, value: Any) -> float:
    """Seconds of a wall-clock duration: a number (s) or a string ``"2h"``, ``"90m"``,
    ``"3600s"``, ``"1.5h"``; must be > 0 and finite. SceneError names ``key``."""
    form = ('a duration > 0: a number of seconds or a string such as "2h", "90m", '
            '"3600s"')
    if isinstance(value, bool):
        raise SceneError(f"{key} = {_fmt(value)} must be {form}")
    if isinstance(value, (int, float)):
        seconds = float(value)
    elif isinstance(value, str) and (m := _DURATION.match(value)):
        seconds = float(m.group(1)) * _DURATION_UNITS[m.group(2) or "s"]
    else:
        raise SceneError(f"{key} = {_fmt(value)} must be {form}")
    if not (math.isfinite(seconds) and seconds > 0):
        raise SceneError(f"{key} = {_fmt(value)} must be {form}")
    return seconds


def wall_limit(key: str, value: Any) -> float | None:
    """``run.wall_limit`` in s (None: no limit), see :func:`parse_duration`."""
    return None if value is None else parse_duration(key, value)


def probes(value: Any, size: tuple[float, float, float]) -> tuple[Probe, ...]:
    """``diagnostics.probes``: a list of tables ``{name = "wall_top", at = [x, y, z]}``
    (m, inside the box), each name once."""
    key = "diagnostics.probes"
    form = 'a list of tables such as [{name = "wall_top", at = [0.005, 0.05, 0.04]}]'
    if not isinstance(value, (list, tuple)):
        raise SceneError(f"{key} = {_fmt(value)} must be {form}")
    out, seen = [], {}
    box = " x ".join(f"[0, {s!r}]" for s in size)
    for i, entry in enumerate(value):
        prefix = f"{key}[{i}]"
        if not isinstance(entry, dict):
            raise SceneError(f"{prefix} = {_fmt(entry)} must be a table, e.g. "
                             '{name = "wall_top", at = [0.005, 0.05, 0.04]}')
        t = _table(prefix, entry, PROBE_KEYS)
        name = t.get("name")
        if not isinstance(name, str) or not name.strip() or any(c in name for c in "/.,"):
            raise SceneError(f"{prefix}.name = {_fmt(name)} must be a non-empty string "
                             "without '/', '.' or ','")
        if name in seen:
            raise SceneError(f"{prefix}.name = {name!r} is also {key}[{seen[name]}].name; "
                             "each probe needs its own name")
        at = t.get("at")
        if (not isinstance(at, (list, tuple)) or len(at) != 3
                or not all(isinstance(c, (int, float)) and not isinstance(c, bool)
                           for c in at)):
            raise SceneError(f"{prefix}.at = {_fmt(at)} must be three numbers (m) in the "
                             f"allowed range {box} m (box.size)")
        point = tuple(float(c) for c in at)
        for axis, (c, s) in enumerate(zip(point, size)):
            if not (math.isfinite(c) and 0.0 <= c <= s):
                raise SceneError(
                    f"{prefix}.at = {_fmt(list(at))} m is outside the box: {'xyz'[axis]} = "
                    f"{_fmt(c)} m must be in [0, {s!r}] m; allowed range {box} m (box.size)")
        seen[name] = i
        out.append(Probe(name=name, at=point))
    return tuple(out)
