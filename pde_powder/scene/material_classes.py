"""The scene's material dataclasses: one frozen dataclass per material kind, with its
defaults and their units (SI). A new material kind adds its class here, its name to
:data:`MATERIAL_KINDS` and to the :data:`Material` union, and its validation to
:mod:`.validate_material`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, Union

__all__ = ["MATERIAL_KINDS", "DEFAULT_GDOT_MIN", "PowderMaterial", "NewtonianMaterial",
           "MuIMaterial", "MU_I_REGULARISATIONS", "Material"]

MATERIAL_KINDS = ("powder", "newtonian", "mu-i")
#: allowed ``material.regularisation`` of kind "mu-i" (the first is the default)
MU_I_REGULARISATIONS = ("barker-gray", "none")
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


@dataclass(frozen=True)
class MuIMaterial:
    """Dense powder with the compressible mu(I) rheology (``pde_powder.physics.mu_i``).

    The pressure law and its keys are the powder's (rho_s kg/m^3, eps_min, eps_max, Fr Pa,
    eta, p, delta; gdot_min 1/s and mu_cap Pa s as for the powder); the friction
    coefficient is mu(I) = mu_s + (mu_2 - mu_s) / (1 + i_0 / I) with the inertial number
    I = |gdot| grain_diameter / sqrt(P / rho_s). Defaults: glass beads (GDR MiDi 2004;
    Jop, Forterre & Pouliquen 2006): mu_s = 0.38, mu_2 = 0.64, i_0 = 0.279, grain_diameter
    = 0.5 mm (m). regularisation: "barker-gray" (Barker & Gray 2017's well-posed low-I
    branch, the default) or "none" (plain mu(I)).
    """

    kind: ClassVar[str] = "mu-i"
    rho_s: float = 1400.0
    eps_min: float = 0.50
    eps_max: float = 0.64
    Fr: float = 1000.0
    eta: float = 3.0
    p: float = 3.0
    delta: float = 0.01
    gdot_min: float = DEFAULT_GDOT_MIN
    mu_cap: float | None = None
    mu_s: float = 0.38
    mu_2: float = 0.64
    i_0: float = 0.279
    grain_diameter: float = 5e-4
    regularisation: str = MU_I_REGULARISATIONS[0]


Material = Union[PowderMaterial, NewtonianMaterial, MuIMaterial]
