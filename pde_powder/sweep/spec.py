"""What a sweep is: a base scene, its variants (named by their overrides) and the sweep file.

A variant is a dict of dotted scene keys -> values (``{"material.gdot_min": 1e-3}``), applied
to the base scene as ``--set`` overrides are. ``vary`` lists give the variants as their
product (every combination) or, with ``zip``, paired element by element; ``variants`` gives
them explicitly. Nothing here imports numba, py-pde or h5py: a sweep is checked (every
variant's scene validated) before anything compiles.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..scene import (Scene, SceneError, apply_overrides, builtin_scene_names, dict_to_toml,
                     load_scene, override_strings, scene_from_dict, scene_to_dict)

SWEEP_KEYS = ("scene", "set", "vary", "zip", "variants", "observables", "window")
"""tuple: the keys of a sweep file"""

DEFAULT_OBSERVABLES = ("centre_eps", "max_speed", "mean_speed", "mass_drift")
"""tuple: the observables of a sweep that names none"""

_SAFE = re.compile(r"[^A-Za-z0-9._+-]+")
_MAX_NAME = 120


def split_values(text: str) -> list[str]:
    """``"1,[2,3],{a=1,b=2},'x,y'"`` -> ``["1", "[2,3]", "{a=1,b=2}", "'x,y'"]``: the
    comma-separated values of a ``--vary`` item, split at top-level commas only (a list,
    an inline table or a quoted string is one value)."""
    out, depth, quote, start = [], 0, None, 0
    for i, c in enumerate(text):
        if quote:
            if c == quote:
                quote = None
        elif c in "\"'":
            quote = c
        elif c in "[{":
            depth += 1
        elif c in "]}":
            depth -= 1
            if depth < 0:
                raise SceneError(f"--vary value {text!r}: unbalanced {c!r}")
        elif c == "," and depth == 0:
            out.append(text[start:i].strip())
            start = i + 1
    if depth or quote:
        raise SceneError(f"--vary value {text!r}: unclosed bracket or quote")
    out.append(text[start:].strip())
    if any(not v for v in out):
        raise SceneError(f"--vary value {text!r}: an empty value between commas")
    return out


def _dig(data: dict, key: str) -> Any:
    node = data
    for part in key.split("."):
        node = node[part.strip()]
    return node


def parse_value(key: str, raw: str) -> Any:
    """The value of ``raw`` for scene key ``key``, parsed exactly as ``--set KEY=RAW``
    parses it (a TOML value, else the bare string); an unknown key raises SceneError."""
    return _dig(apply_overrides({}, [f"{key}={raw}"]), key)


def parse_vary(items: list[str]) -> dict[str, list]:
    """``["material.gdot_min=1e-4,1e-3", "grid.cells=[3,12,4],[5,20,7]"]`` -> ``{key:
    [values]}`` (command-line ``--vary`` items)."""
    out: dict[str, list] = {}
    for item in items:
        key, eq, raw = item.partition("=")
        key = key.strip()
        if not eq or not key:
            raise SceneError(f"--vary {item!r} must look like dotted.key=V1,V2,...")
        if key in out:
            raise SceneError(f"--vary {key}: given twice; list all its values in one --vary")
        out[key] = [parse_value(key, v) for v in split_values(raw)]
    return out


def expand(vary: dict[str, list], zip_: bool = False) -> list[dict[str, Any]]:
    """The variants of ``vary``: every combination of its lists (the first key varies
    slowest), or with ``zip_`` the i-th value of every list together (equal lengths)."""
    if not vary:
        return [{}]
    keys = list(vary)
    for k, values in vary.items():
        if not isinstance(values, (list, tuple)) or not values:
            raise SceneError(f"vary {k}: needs a non-empty list of values, got {values!r}")
    if zip_:
        lengths = {k: len(v) for k, v in vary.items()}
        if len(set(lengths.values())) > 1:
            raise SceneError(f"zip: the varied lists must have equal lengths, got {lengths}")
        combos = zip(*(vary[k] for k in keys))
    else:
        combos = itertools.product(*(vary[k] for k in keys))
    return [dict(zip(keys, c)) for c in combos]


def _value_text(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else str(v)
    if isinstance(v, (list, tuple)):
        return "x".join(_value_text(x) for x in v)
    if isinstance(v, dict):
        return "_".join(f"{k}-{_value_text(x)}" for k, x in v.items())
    return str(v)


def _short_keys(keys: list[str]) -> dict[str, str]:
    """Each key's shortest dotted suffix that no other key ends with."""
    out = {}
    for k in keys:
        parts = k.split(".")
        for n in range(1, len(parts) + 1):
            s = ".".join(parts[-n:])
            if not any(o != k and (o == s or o.endswith("." + s)) for o in keys):
                break
        out[k] = s
    return out


def _digest(overrides: dict) -> str:
    text = json.dumps(overrides, sort_keys=True, default=str)
    return hashlib.sha1(text.encode()).hexdigest()[:8]


def variant_names(variants: list[dict[str, Any]]) -> list[str]:
    """File-system safe, unique names of ``variants`` from their overrides, e.g.
    ``gdot_min=0.001,cells=3x12x4`` (``base`` for no override); a name that would repeat
    or be too long gets a digest of its overrides."""
    keys = sorted({k for v in variants for k in v})
    short = _short_keys(keys)
    names = []
    for v in variants:
        parts = [f"{short[k]}={_SAFE.sub('_', _value_text(x))}" for k, x in v.items()]
        names.append(",".join(parts) or "base")
    counts: dict[str, int] = {}
    for n in names:
        counts[n] = counts.get(n, 0) + 1
    out = []
    for n, v in zip(names, variants):
        if counts[n] > 1 or len(n) > _MAX_NAME:
            n = f"{n[:_MAX_NAME - 9]}~{_digest(v)}"
        out.append(n)
    if len(set(out)) != len(out):
        raise SceneError("two variants have the same overrides")
    return out


@dataclass(frozen=True)
class Variant:
    """One run of a sweep: its ``name`` (file name of its output, without ``.h5``), its
    ``overrides`` (dotted key -> value) and its validated ``scene`` (None when the
    overrides fail validation; ``error`` then holds the message)."""

    name: str
    overrides: dict
    scene: Scene | None
    error: str | None = None


def base_scene(scene: Scene | str | Path, overrides: list[str] | None = None) -> Scene:
    """The base scene: a Scene, a built-in scene name or a scene TOML file, with ``--set``
    style ``overrides`` applied (raises SceneError)."""
    if isinstance(scene, Scene):
        if not overrides:
            return scene
        return scene_from_dict(apply_overrides(scene_to_dict(scene), overrides))
    return load_scene(scene, overrides)


def variant_scene(base: Scene, overrides: dict) -> Scene:
    """``base`` with the variant's ``overrides`` (dotted key -> value), validated
    (raises SceneError naming the key)."""
    try:
        return scene_from_dict(apply_overrides(scene_to_dict(base), override_strings(overrides)))
    except SceneError as exc:
        text = ", ".join(override_strings(overrides)) or "no overrides"
        raise SceneError(f"variant {text}: {exc}") from None


def make_variants(base: Scene, overrides: list[dict]) -> list[Variant]:
    """The named variants of ``base``, each validated (a failure is kept with its
    message, not raised: the sweep records it and runs the others)."""
    out = []
    for name, ov in zip(variant_names(overrides), overrides):
        try:
            out.append(Variant(name, dict(ov), variant_scene(base, ov)))
        except SceneError as exc:
            out.append(Variant(name, dict(ov), None, str(exc)))
    return out


# -- the sweep file ---------------------------------------------------------------------
def read_sweep_file(path: str | Path) -> dict:
    """The sweep file ``path`` (TOML) as the keyword arguments of
    :class:`~pde_powder.sweep.Sweep`: ``scene`` (a built-in name, a scene file relative
    to the sweep file, or the scene itself as a ``[scene]`` table), ``set`` (fixed
    overrides), ``vary`` (key -> list), ``zip``, ``variants`` (a list of tables of
    overrides), ``observables`` (names), ``window`` (s)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"{path}: invalid TOML: {exc}") from None
    return sweep_from_dict(data, where=str(path), folder=path.parent)


def sweep_from_dict(data: dict, where: str = "sweep", folder: Path | None = None) -> dict:
    """A sweep file's table as the keyword arguments of :class:`~pde_powder.sweep.Sweep`
    (see :func:`read_sweep_file`); unknown keys raise SceneError."""
    unknown = set(data) - set(SWEEP_KEYS)
    if unknown:
        raise SceneError(f"{where}: unknown sweep key(s) {sorted(unknown)}; allowed: "
                         f"{', '.join(SWEEP_KEYS)}")
    if "scene" not in data:
        raise SceneError(f"{where}: needs 'scene' (a built-in name, a scene file, or a "
                         "[scene] table)")
    scene = data["scene"]
    overrides = data.get("set", [])
    if not isinstance(overrides, list) or not all(isinstance(s, str) for s in overrides):
        raise SceneError(f"{where}: set must be a list of \"dotted.key=VALUE\" strings")
    if isinstance(scene, dict):
        scene = scene_from_dict(apply_overrides(scene, overrides))
    elif isinstance(scene, str):
        if scene not in builtin_scene_names() and folder is not None:
            scene = folder / scene
        scene = load_scene(scene, overrides)
    else:
        raise SceneError(f"{where}: scene must be a name, a file or a table, got {scene!r}")
    vary = data.get("vary", {})
    if not isinstance(vary, dict):
        raise SceneError(f"{where}: vary must be a table of key = [values]")
    variants = data.get("variants")
    if variants is not None and (vary or not isinstance(variants, list)
                                 or not all(isinstance(v, dict) for v in variants)):
        raise SceneError(f"{where}: variants must be a list of tables of overrides, "
                         "and not be given with vary")
    window = data.get("window")
    if window is not None and not (isinstance(window, (int, float)) and window > 0):
        raise SceneError(f"{where}: window must be a time > 0 s, got {window!r}")
    return {"scene": scene, "vary": vary, "zip": bool(data.get("zip", False)),
            "variants": variants, "observables": list(data.get("observables",
                                                               DEFAULT_OBSERVABLES)),
            "window": window}


def sweep_to_toml(scene: Scene, vary: dict, zip_: bool, variants: list | None,
                  observables, window: float | None) -> str:
    """The sweep file of a sweep (its base scene as a ``[scene]`` table); read back by
    :func:`read_sweep_file` to the same sweep."""
    data: dict = {"zip": bool(zip_), "observables": list(observables)}
    if window is not None:
        data["window"] = float(window)
    if variants is not None:
        data["variants"] = [dict(v) for v in variants]
    else:
        data["vary"] = {k: list(v) for k, v in vary.items()}
    data["scene"] = scene_to_dict(scene)
    return dict_to_toml(data)
