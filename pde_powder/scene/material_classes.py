"""The scene's material dataclasses: one frozen dataclass per material kind, with its
defaults and their units (SI). A new material kind adds its class here, its name to
:data:`MATERIAL_KINDS` and to the :data:`Material` union, and its validation to
:mod:`.validate_material`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, Union

__all__ = ["MATERIAL_KINDS", "DEFAULT_GDOT_MIN", "PowderMaterial", "NewtonianMaterial", "Material"]

MATERIAL_KINDS = ("powder", "newtonian")
#: default minimal shear rate (1/s): wall speed 0.13e-3 m/s over the box height 0.0508 m
DEFAULT_GDOT_MIN = 0.13e-3 / 0.0508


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
