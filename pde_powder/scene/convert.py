"""Conversion of a scene to and from plain nested dicts (the form TOML gives).

``scene_to_dict`` writes tuples as lists and leaves None fields out, in TOML table
order; ``scene_from_dict`` (validation, :mod:`.validate`) reads such a dict back.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from .classes import Scene
from .validate import scene_from_dict

__all__ = ["scene_from_dict", "scene_to_dict"]


def _plain(v: Any) -> Any:
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return v


def _fields(obj: Any) -> dict:
    return {f.name: _plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)
            if getattr(obj, f.name) is not None}


def _diagnostics(d) -> dict:
    out = {**_fields(d), "planes": [_fields(p) for p in d.planes],
           "probes": [_fields(p) for p in d.probes]}
    if not d.probes:  # left out when empty: the scene listings stay as they are
        del out["probes"]
    return out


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
        "diagnostics": _diagnostics(scene.diagnostics),
        "model": _fields(scene.model),
    }
