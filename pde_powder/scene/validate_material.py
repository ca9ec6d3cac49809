"""Validation of the ``[material]`` table: the keys each material kind allows and
``_material``, which turns the table into a checked material dataclass.

A new material kind adds its key tuple here, a branch in :func:`_material` and its entry in
``classes.MATERIAL_KINDS``; every error names the dotted key and the allowed range.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from .checks import _allowed, _choice, _fmt, _in_range, _num, _positive, _required, _table, _unknown
from .classes import MATERIAL_KINDS, Material, NewtonianMaterial, PowderMaterial
from .errors import SceneError

__all__ = ["POWDER_KEYS", "NEWTONIAN_KEYS"]

POWDER_KEYS = ("kind",) + tuple(f.name for f in dataclasses.fields(PowderMaterial))
NEWTONIAN_KEYS = ("kind",) + tuple(f.name for f in dataclasses.fields(NewtonianMaterial))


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
