"""Built-in scenes: the oscillating shear box of the README and its verification cases
(docs/user-guide.md section 2 lists their keys; docs/results.md gives the box's results).

Each scene is kept as the raw dict a TOML file would give, so overrides act
on it before validation; ``builtin_scene`` validates it.
"""

from __future__ import annotations

import copy

from .classes import Scene
from .errors import SceneError
from .validate import scene_from_dict

V0 = 0.13  #: wall speed amplitude (m/s)
T = 1.76  #: wall period (s)
W, L, H = 0.0279, 0.2236, 0.0508  #: box width (x), length (y), height (z) (m)

_DEVICE_TRACKERS = ["mass_drift", "max_speed", "stable_dt", "instability_guard"]
_GLYCERIN = {"kind": "newtonian"}  # NewtonianMaterial defaults are glycerin


def _moving(speed: float, waveform: str = "square") -> dict:
    return {"kind": "moving", "speed": speed, "direction": [1.0, 0.0, 0.0],
            "waveform": waveform, "period": T}


def _device_walls() -> dict:
    return {
        "x_lo": {"kind": "no_slip"}, "x_hi": {"kind": "no_slip"},
        "y_lo": _moving(+V0), "y_hi": _moving(-V0),
        "z_lo": {"kind": "no_slip"}, "z_hi": {"kind": "free_surface"},
    }


def _periodic_xz(y_lo: dict, y_hi: dict) -> dict:
    p = {"kind": "periodic"}
    return {"x_lo": p, "x_hi": dict(p), "y_lo": y_lo, "y_hi": y_hi, "z_lo": dict(p), "z_hi": dict(p)}


def _glycerin(name: str, description: str, size, cells, walls: dict, periods: int,
              **extra) -> dict:
    """A glycerin scene at rest (uniform eps = 1, no gravity) run for ``periods`` periods."""
    return {"name": name, "description": description, "gravity": [0.0, 0.0, 0.0],
            "box": {"size": list(size)}, "grid": {"cells": list(cells)},
            "material": dict(_GLYCERIN), "walls": walls,
            "initial": {"kind": "uniform", "eps": 1.0},
            "run": {"t_end": periods * T, "save_every": T / 16}, **extra}


_SCENES: dict[str, dict] = {
    "paper-box": {
        "name": "paper-box",
        "description": (
            "Dense powder in the oscillating shear box (README.md, docs/results.md): W x L x H = "
            "2.79 x 22.36 x 5.08 cm on 14 x 112 x 26 cells (2 mm; the paper's 1 mm grid is "
            "28 x 224 x 51). The walls y = 0 and "
            "y = L slide along x in antiphase (+v0 / -v0) with a square wave, v0 = 13 cm/s, "
            "T = 1.76 s; x = 0, x = W and the floor z = 0 are no-slip, the top z = H is a flat, "
            "shear-free free surface. Starts at rest from the hydrostatic eps profile and runs "
            "two periods with the paper's uncapped viscosity, stepped by the semi-implicit "
            "stepper (implicit viscous stress and implicit, linearised pressure, adaptive step: "
            "the explicit viscous step limit is about 2e-9 s and the acoustic one about "
            "2e-4 s on this grid; its steps reach 0.1 s)."
        ),
        "gravity": [0.0, 0.0, -9.81],
        "box": {"size": [W, L, H]},
        "grid": {"cells": [14, 112, 26]},
        "material": {"kind": "powder"},
        "walls": _device_walls(),
        "initial": {"kind": "hydrostatic"},
        "run": {"t_end": 2 * T, "save_every": T / 16, "stepper": "semi-implicit",
                "adaptive": True, "tolerance": 1e-3, "cfl": 0.5,
                "pressure": "implicit"},
        # diagnostics at every stored state: adaptive steps land on every tracker time, so
        # a finer interval would cap the steps
        "diagnostics": {"trackers": list(_DEVICE_TRACKERS), "every": T / 16},
    },
    "glycerin-box": _glycerin(
        "glycerin-box", (
            "Glycerin (Newtonian, mu = 1.41 Pa s, rho = 1261 kg/m^3, weakly compressible with "
            "c = 2.6 m/s) in the same device and walls as 'paper-box' (the paper's STAR-CCM+ "
            "comparison case), 7 x 56 x 13 cells. Gravity is off: with a flat rigid lid gravity "
            "only adds a hydrostatic pressure in the incompressible limit, while in this weakly "
            "compressible model it would compress the fluid by g H / c^2 ~ 7 %. Starts at rest "
            "with uniform eps = 1 and runs two periods."
        ),
        (W, L, H), (7, 56, 13), _device_walls(), 2,
        diagnostics={"trackers": list(_DEVICE_TRACKERS)}),
    "plates": _glycerin(
        "plates", (
            "Glycerin sheared between the two moving walls only (a 1D check of the wall "
            "forcing): x and z periodic, y = 0 moves at +v0 and y = L at -v0 along x with a "
            "square wave (v0 = 13 cm/s, T = 1.76 s); 224 cells across L = 22.36 cm (1 mm). "
            "No gravity, uniform eps = 1, two periods."
        ),
        (W, L, H), (1, 224, 1), _periodic_xz(_moving(+V0), _moving(-V0)), 2,
        diagnostics={"trackers": ["mass_drift", "max_speed", "instability_guard"]}),
    "stokes": _glycerin(
        "stokes", (
            "Stokes' second problem: glycerin driven by the wall y = 0 oscillating along x as "
            "v0 cos(2 pi t / T) (v0 = 13 cm/s, T = 1.76 s). The Stokes depth "
            "d = sqrt(2 nu / omega) is about 0.025 m, so the 0.30 m deep domain (more than "
            "10 d; no-slip wall at y = L) acts as a half-space; 120 cells (2.5 mm). x and z "
            "periodic, no gravity, uniform eps = 1, five periods so the start-up transient has "
            "decayed. Exact periodic state: v_x = v0 exp(-y/d) cos(omega t - y/d)."
        ),
        (0.01, 0.30, 0.01), (1, 120, 1), _periodic_xz(_moving(V0, "cosine"), {"kind": "no_slip"}),
        5),
}


def builtin_scene_names() -> list[str]:
    """Names of the built-in scenes."""
    return list(_SCENES)


def builtin_scene_data(name: str) -> dict:
    """A fresh copy of the raw (unvalidated) dict of a built-in scene."""
    try:
        return copy.deepcopy(_SCENES[name])
    except KeyError:
        raise SceneError(f"unknown built-in scene {name!r}; built-ins: "
                         f"{', '.join(_SCENES)}") from None


def builtin_scene(name: str) -> Scene:
    """The validated built-in scene ``name`` (see ``builtin_scene_names()``)."""
    return scene_from_dict(builtin_scene_data(name))
