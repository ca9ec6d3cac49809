"""Value checks of scene validation: each returns the checked value or raises a
:class:`SceneError` that names the dotted key, the allowed range with its unit and the
value given."""

from __future__ import annotations

import math
from typing import Any

from .errors import SceneError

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


def _required_top(t: dict, key: str) -> Any:
    if key not in t:
        raise SceneError(f"missing required scene key {key!r}")
    return t[key]
