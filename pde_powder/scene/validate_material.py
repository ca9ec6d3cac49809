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
from .material_classes import MU_I_REGULARISATIONS, MuIMaterial

__all__ = ["POWDER_KEYS", "NEWTONIAN_KEYS", "MU_I_KEYS"]

POWDER_KEYS = ("kind",) + tuple(f.name for f in dataclasses.fields(PowderMaterial))
NEWTONIAN_KEYS = ("kind",) + tuple(f.name for f in dataclasses.fields(NewtonianMaterial))
MU_I_KEYS = ("kind",) + tuple(f.name for f in dataclasses.fields(MuIMaterial))
_KEYS = {"powder": POWDER_KEYS, "newtonian": NEWTONIAN_KEYS, "mu-i": MU_I_KEYS}


def _material(value: Any) -> Material:
    m = _table("material", value)
    kind = _choice("material.kind", _required(m, "material", "kind",
                                              " (\"powder\", \"newtonian\" or \"mu-i\")"),
                   MATERIAL_KINDS)
    allowed = _KEYS[kind]
    for k in value:
        if k not in allowed:
            other = next((o for o, keys in _KEYS.items() if o != kind and k in keys), None)
            if other is not None:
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
    shared = _pressure_keys(m, PowderMaterial() if kind == "powder" else MuIMaterial())
    if kind == "powder":
        d = PowderMaterial()
        return PowderMaterial(
            phi_deg=_in_range("material.phi_deg", m.get("phi_deg", d.phi_deg), 0.0, 90.0,
                              unit="deg"), **shared)
    return MuIMaterial(**shared, **_mu_i_keys(m))


def _pressure_keys(m: dict, d) -> dict:
    """The checked keys of the powder's pressure law, floor and cap (powder and mu-i)."""
    eps_max = _in_range("material.eps_max", m.get("eps_max", d.eps_max), 0.0, 1.0)
    hi = f"eps_max={_fmt(eps_max)}"
    mu_cap = m.get("mu_cap")
    p = _num("material.p", m.get("p", d.p))
    if not (math.isfinite(p) and p >= 0):
        raise SceneError(f"material.p = {_fmt(p)} must be a finite number >= 0")
    return dict(
        rho_s=_positive("material.rho_s", m.get("rho_s", d.rho_s), "kg/m^3"),
        eps_min=_in_range("material.eps_min", m.get("eps_min", d.eps_min), 0.0, eps_max, hi_label=hi),
        eps_max=eps_max,
        Fr=_positive("material.Fr", m.get("Fr", d.Fr), "Pa"),
        eta=_positive("material.eta", m.get("eta", d.eta)),
        p=p,
        delta=_in_range("material.delta", m.get("delta", d.delta), 0.0, eps_max, hi_label=hi),
        gdot_min=_positive("material.gdot_min", m.get("gdot_min", d.gdot_min), "1/s"),
        mu_cap=None if mu_cap is None else _positive("material.mu_cap", mu_cap, "Pa s"),
    )


def _mu_i_keys(m: dict) -> dict:
    """The checked mu(I) keys: 0 < mu_s < mu_2, i_0 > 0, grain_diameter > 0 and the
    regularisation's name. Whether plain mu(I) has a well-posed range for Barker & Gray's
    switch (it has unless mu_2 - mu_s is small) needs numpy: the PDE's material packing
    checks it (``physics.mu_i.well_posed_range``), before any compile."""
    d = MuIMaterial()
    mu_s = _positive("material.mu_s", m.get("mu_s", d.mu_s))
    mu_2 = _num("material.mu_2", m.get("mu_2", d.mu_2))
    if not (math.isfinite(mu_2) and mu_2 > mu_s):
        raise SceneError(f"material.mu_2 = {_fmt(mu_2)} must be a finite number > material.mu_s"
                         f" = {_fmt(mu_s)} (the range 0 < mu_s < mu_2)")
    out = dict(mu_s=mu_s, mu_2=mu_2, i_0=_positive("material.i_0", m.get("i_0", d.i_0)),
               grain_diameter=_positive("material.grain_diameter",
                                        m.get("grain_diameter", d.grain_diameter), "m"),
               regularisation=_choice("material.regularisation",
                                      m.get("regularisation", d.regularisation),
                                      MU_I_REGULARISATIONS))
    return out
