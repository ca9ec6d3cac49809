"""Reading and writing scenes as TOML, and command-line style overrides.

The writer lays the scene out as the user guide shows it: top-level scalars and arrays
first, then one ``[table]`` per nested dict, arrays and lists of tables on one line;
every string, number and boolean is written by tomli-w. tomli-w's own layout is not
used (see ``_toml_value``). Floats round-trip exactly: tomli-w writes ``repr``, and
every one of 39997 random doubles (uniform in [-1e3, 1e3] and random bit patterns)
read back equal.
"""

from __future__ import annotations

import copy
import pathlib
import tomllib
from typing import Any

import tomli_w

from .builtins import builtin_scene_data, builtin_scene_names
from .checks import _allowed
from .classes import Scene
from .convert import scene_to_dict
from .errors import SceneError
from .validate import SCHEMA_TABLES, scene_from_dict

_BARE_KEY_CHARS = frozenset("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789_-")


def _toml_key(key: str) -> str:
    return key if key and all(c in _BARE_KEY_CHARS for c in key) else _toml_scalar(key)


def _toml_scalar(v: Any) -> str:
    """A string, number or boolean as TOML, by tomli-w (escapes; floats as ``repr``,
    which reads back to the same float, ``nan``, ``inf``)."""
    return tomli_w.dumps({"v": v})[len("v = "):-1]


def _toml_value(v: Any) -> str:
    # tomli-w writes the values; the layout is ours: tomli-w puts every array on one
    # line per item (gravity = [ over five lines) and a list of tables as [[...]]
    # sections, which would turn the scene listings of the user guide into pages
    if isinstance(v, (bool, int, float, str)):
        return _toml_scalar(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {type(v).__name__} value {v!r} as TOML")


def override_strings(overrides: dict[str, Any] | None) -> list[str]:
    """``{"grid.cells": [3, 8, 4]}`` -> ``["grid.cells=[3, 8, 4]"]``: Python values as the
    ``KEY=VALUE`` strings that :func:`load_scene` and ``--set`` take."""
    return [f"{key}={_toml_value(value)}" for key, value in (overrides or {}).items()]


def _emit(lines: list[str], path: list[str], table: dict) -> None:
    scalars = [(k, v) for k, v in table.items() if not isinstance(v, dict)]
    tables = [(k, v) for k, v in table.items() if isinstance(v, dict)]
    if path and (scalars or not tables):
        if lines:
            lines.append("")
        lines.append("[" + ".".join(_toml_key(p) for p in path) + "]")
    for k, v in scalars:
        lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
    for k, v in tables:
        _emit(lines, path + [k], v)


def dict_to_toml(data: dict) -> str:
    """TOML text of a nested dict of str/int/float/bool/lists/dicts."""
    lines: list[str] = []
    _emit(lines, [], data)
    return "\n".join(lines) + "\n"


def scene_to_toml(scene: Scene) -> str:
    """TOML text of a scene; ``scene_from_toml`` reads it back to an equal Scene."""
    return dict_to_toml(scene_to_dict(scene))


def _parse_toml(text: str, where: str = "scene") -> dict:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"{where}: invalid TOML: {exc}") from None


def scene_from_toml(text: str) -> Scene:
    """Parse and validate a scene from TOML text (raises SceneError)."""
    return scene_from_dict(_parse_toml(text))


def _parse_override_value(raw: str) -> Any:
    """A TOML value (``[1, 2]``, ``0.5``, ``true``, ``"rk"``), else the bare string."""
    if "\n" in raw or "\r" in raw:
        return raw
    try:
        return tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        return raw


def apply_overrides(data: dict, overrides: list[str]) -> dict:
    """Return a copy of the scene dict ``data`` with ``"dotted.key=VALUE"`` overrides applied.

    VALUE is parsed as a TOML value (``[14,112,26]``, ``0.5``, ``true``,
    ``"rk"``, ``{kind="no_slip"}``), falling back to the bare string. Every
    key on the path must exist in the schema (SceneError otherwise); missing
    intermediate tables are created. The result is not validated here. To
    change a material or wall kind, replace the whole table, e.g.
    ``walls.y_hi={kind="no_slip"}``.
    """
    out = copy.deepcopy(data)
    for item in overrides or []:
        if not isinstance(item, str) or "=" not in item:
            raise SceneError(f"override {item!r} must look like dotted.key=VALUE")
        key, _, raw = item.partition("=")
        parts = [p.strip() for p in key.strip().split(".")]
        if not all(parts):
            raise SceneError(f"override {item!r}: bad dotted key {key.strip()!r}")
        value = _parse_override_value(raw.strip())
        node, path = out, ""
        for i, part in enumerate(parts):
            allowed = SCHEMA_TABLES.get(path, ())
            full = f"{path}.{part}" if path else part
            if part not in allowed:
                where = f"in [{path}]" if path else "at top level"
                raise SceneError(f"unknown scene key {'.'.join(parts)!r} in override {item!r}: "
                                 f"no key {part!r} {where}; allowed: {_allowed(allowed)}")
            if i == len(parts) - 1:
                node[part] = value
                break
            if full not in SCHEMA_TABLES:
                raise SceneError(f"override {item!r}: scene key {full!r} is not a table")
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise SceneError(f"override {item!r}: scene key {full!r} is not a table "
                                 f"(it is {child!r})")
            node, path = child, full
    return out


def load_scene(source: str | pathlib.Path, overrides: list[str] | None = None) -> Scene:
    """Load a built-in scene by name, or a ``.toml`` file by path, apply the
    overrides to its raw dict and validate (raises SceneError).

    A ``str`` equal to a built-in name selects the built-in; a ``Path`` is
    always a file.
    """
    if isinstance(source, str) and source in builtin_scene_names():
        data, where = builtin_scene_data(source), f"built-in scene {source!r}"
    else:
        path = pathlib.Path(source)
        if not path.is_file():
            if isinstance(source, str) and path.suffix != ".toml" and len(path.parts) == 1:
                raise SceneError(f"unknown scene {source!r}: not a built-in scene "
                                 f"({', '.join(builtin_scene_names())}) and no such file")
            raise SceneError(f"scene file not found: {str(path)!r}")
        where = str(path)
        data = _parse_toml(path.read_text(encoding="utf-8"), where)
    data = apply_overrides(data, overrides or [])
    try:
        return scene_from_dict(data)
    except SceneError as exc:
        raise SceneError(f"{where}: {exc}") from None
