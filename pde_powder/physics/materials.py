"""Material kinds: the one place a constitutive law is plugged into the kernels.

The kernels receive a material as a float vector ``mat`` (indices ``MAT_*`` below);
``mat[MAT_KIND]`` is the kind code. A kind is one entry of :data:`MATERIAL_KINDS`:

- ``pack(material, mat)``: writes the scene material's parameters into ``mat``;
- ``pressure(eps, mat)`` and ``viscosities(d11, d22, d33, d12, d23, d13, divv, p, mat)``:
  scalar numba kernels (inlined into the face loops), P in Pa and (mu, kap) in Pa s
  from the volume fraction, the symmetric velocity gradient ``sym(grad v)`` (1/s; the
  laws are even in it, so the sign convention of D does not matter), the divergence (1/s)
  and the face pressure (Pa);
- ``pressure_np`` and ``viscosities_np``: their numpy twins, written on the independent
  numpy kernels of :mod:`.rheology` and :mod:`.mu_i`.

Kinds: ``newtonian`` (0), ``powder`` (1, the paper's rate-independent frictional law),
``mu-i`` (2, the powder's P(eps) with the rate-dependent friction mu(I) of :mod:`.mu_i`).

The compiled kernels reach a kind through one dispatch function per quantity
(:func:`material_pressure`, :func:`material_viscosities`); the numpy twin through
:func:`material_pressure_np`, :func:`material_viscosities_np`. The scene-specialised rates
pass the kind as a compile-time constant, so the dispatch folds to one law there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numba
import numpy as np

from .rheology import (
    frictional_viscosities,
    frictional_viscosities_np,
    j2_invariant,
    j2_invariant_np,
    pressure,
    pressure_newtonian,
    pressure_newtonian_np,
    pressure_np,
)
from .mu_i import mu_i_viscosities, mu_i_viscosities_np, regularisation_constants

(MAT_KIND, MAT_RHO_S, MAT_MU_N, MAT_C, MAT_EPS0, MAT_FR, MAT_EPS_MIN, MAT_EPS_MAX,
 MAT_ETA, MAT_P, MAT_DELTA, MAT_SIN_PHI, MAT_GDOT_MIN, MAT_MU_CAP, MAT_VISCOUS,
 MAT_MU_S, MAT_MU_2, MAT_I_0, MAT_GRAIN_D, MAT_I_SWITCH, MAT_A_REG, MAT_ALPHA) = range(22)
MAT_SIZE = 22
"""int: length of the packed material vector. ``MAT_VISCOUS`` is 1 for the full rate and 0
to leave out the viscous stress (the explicit part of a semi-implicit step). The mu(I)
slots: ``MAT_MU_S``, ``MAT_MU_2``, ``MAT_I_0`` (-), ``MAT_GRAIN_D`` (m) and the low-I branch
``MAT_I_SWITCH``, ``MAT_A_REG``, ``MAT_ALPHA`` (-; all 0 without regularisation)."""
KIND_NEWTONIAN, KIND_POWDER, KIND_MU_I = 0, 1, 2


# ---------------------------------------------------------------------------
# Newtonian fluid (weakly compressible)
# ---------------------------------------------------------------------------
def _pack_newtonian(material, mat) -> None:
    mat[MAT_MU_N] = material.mu
    mat[MAT_C] = material.sound_speed
    mat[MAT_EPS0] = material.eps0


@numba.njit(inline="always", cache=True)
def newtonian_pressure(eps, mat):
    """``rho_s c^2 (eps / eps0 - 1)`` (Pa)."""
    return pressure_newtonian(eps, mat[MAT_RHO_S], mat[MAT_C], mat[MAT_EPS0])


@numba.njit(inline="always", cache=True)
def newtonian_viscosities(d11, d22, d33, d12, d23, d13, divv, p, mat):
    """(mu_N, 0) in Pa s: the strain rate does not enter."""
    return mat[MAT_MU_N], 0.0


def newtonian_pressure_np(eps, mat):
    """Numpy twin of :func:`newtonian_pressure` (Pa)."""
    return pressure_newtonian_np(eps, mat[MAT_RHO_S], mat[MAT_C], mat[MAT_EPS0])


def newtonian_viscosities_np(d11, d22, d33, d12, d23, d13, divv, p, mat):
    """Numpy twin of :func:`newtonian_viscosities` (arrays of the shape of ``p``)."""
    p = np.asarray(p, dtype=float)
    return np.full_like(p, mat[MAT_MU_N]), np.zeros_like(p)


# ---------------------------------------------------------------------------
# frictional powder
# ---------------------------------------------------------------------------
def _pack_pressure(material, mat) -> None:
    """The pressure law's slots and the floor and cap of the viscosities (powder, mu-i)."""
    mat[MAT_FR] = material.Fr
    mat[MAT_EPS_MIN] = material.eps_min
    mat[MAT_EPS_MAX] = material.eps_max
    mat[MAT_ETA] = material.eta
    mat[MAT_P] = material.p
    mat[MAT_DELTA] = material.delta
    mat[MAT_GDOT_MIN] = material.gdot_min
    mat[MAT_MU_CAP] = material.mu_cap or 0.0


def _pack_powder(material, mat) -> None:
    _pack_pressure(material, mat)
    mat[MAT_SIN_PHI] = math.sin(math.radians(material.phi_deg))


@numba.njit(inline="always", cache=True)
def powder_pressure(eps, mat):
    """Frictional pressure (Pa), :func:`.rheology.pressure`."""
    return pressure(eps, mat[MAT_FR], mat[MAT_EPS_MIN], mat[MAT_EPS_MAX], mat[MAT_ETA],
                    mat[MAT_P], mat[MAT_DELTA])


@numba.njit(inline="always", cache=True)
def powder_viscosities(d11, d22, d33, d12, d23, d13, divv, p, mat):
    """(mu, kap) in Pa s of the frictional law, :func:`.rheology.frictional_viscosities`."""
    j2 = j2_invariant(d11, d22, d33, d12, d23, d13)
    return frictional_viscosities(p, j2, divv, mat[MAT_SIN_PHI], mat[MAT_GDOT_MIN],
                                  mat[MAT_MU_CAP])


def powder_pressure_np(eps, mat):
    """Numpy twin of :func:`powder_pressure` (Pa)."""
    return pressure_np(eps, mat[MAT_FR], mat[MAT_EPS_MIN], mat[MAT_EPS_MAX], mat[MAT_ETA],
                       mat[MAT_P], mat[MAT_DELTA])


def powder_viscosities_np(d11, d22, d33, d12, d23, d13, divv, p, mat):
    """Numpy twin of :func:`powder_viscosities`."""
    j2 = j2_invariant_np(d11, d22, d33, d12, d23, d13)
    return frictional_viscosities_np(p, j2, divv, mat[MAT_SIN_PHI], mat[MAT_GDOT_MIN],
                                     mat[MAT_MU_CAP])


# ---------------------------------------------------------------------------
# compressible mu(I): the powder's pressure (the same kernel), rate-dependent friction
# ---------------------------------------------------------------------------
def _pack_mu_i(material, mat) -> None:
    _pack_pressure(material, mat)
    mat[MAT_MU_S] = material.mu_s
    mat[MAT_MU_2] = material.mu_2
    mat[MAT_I_0] = material.i_0
    mat[MAT_GRAIN_D] = material.grain_diameter
    mat[MAT_I_SWITCH], mat[MAT_A_REG], mat[MAT_ALPHA] = regularisation_constants(
        material.mu_s, material.mu_2, material.i_0, material.regularisation)


@numba.njit(inline="always", cache=True)
def mu_i_material_viscosities(d11, d22, d33, d12, d23, d13, divv, p, mat):
    """(mu, kap) in Pa s of the compressible mu(I) law, :func:`.mu_i.mu_i_viscosities`."""
    j2 = j2_invariant(d11, d22, d33, d12, d23, d13)
    return mu_i_viscosities(p, j2, divv, mat[MAT_RHO_S], mat[MAT_GRAIN_D], mat[MAT_MU_S],
                            mat[MAT_MU_2], mat[MAT_I_0], mat[MAT_I_SWITCH], mat[MAT_A_REG],
                            mat[MAT_ALPHA], mat[MAT_GDOT_MIN], mat[MAT_MU_CAP])


def mu_i_material_viscosities_np(d11, d22, d33, d12, d23, d13, divv, p, mat):
    """Numpy twin of :func:`mu_i_material_viscosities`."""
    j2 = j2_invariant_np(d11, d22, d33, d12, d23, d13)
    return mu_i_viscosities_np(p, j2, divv, mat[MAT_RHO_S], mat[MAT_GRAIN_D], mat[MAT_MU_S],
                               mat[MAT_MU_2], mat[MAT_I_0], mat[MAT_I_SWITCH], mat[MAT_A_REG],
                               mat[MAT_ALPHA], mat[MAT_GDOT_MIN], mat[MAT_MU_CAP])


# ---------------------------------------------------------------------------
# registry and dispatch
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class MaterialKind:
    """One constitutive law (see the module docstring for the signatures)."""

    name: str
    code: int
    pack: Callable
    pressure: Callable
    viscosities: Callable
    pressure_np: Callable
    viscosities_np: Callable


MATERIAL_KINDS: dict[str, MaterialKind] = {
    kind.name: kind for kind in (
        MaterialKind("newtonian", KIND_NEWTONIAN, _pack_newtonian, newtonian_pressure,
                     newtonian_viscosities, newtonian_pressure_np, newtonian_viscosities_np),
        MaterialKind("powder", KIND_POWDER, _pack_powder, powder_pressure, powder_viscosities,
                     powder_pressure_np, powder_viscosities_np),
        MaterialKind("mu-i", KIND_MU_I, _pack_mu_i, powder_pressure, mu_i_material_viscosities,
                     powder_pressure_np, mu_i_material_viscosities_np),
    )
}
"""dict: scene ``material.kind`` -> :class:`MaterialKind`"""

_BY_CODE = {kind.code: kind for kind in MATERIAL_KINDS.values()}
N_MATERIAL_CODES = 1 + max(_BY_CODE)


def material_kind(code) -> MaterialKind:
    """The registered kind of code ``code`` (ValueError naming the known codes)."""
    try:
        return _BY_CODE[int(code)]
    except (KeyError, ValueError, TypeError):
        raise ValueError(f"material code mat[MAT_KIND] = {code!r} is not registered; known: "
                         f"{ {k.code: k.name for k in MATERIAL_KINDS.values()} }") from None


def pack_material(material) -> np.ndarray:
    """The float vector (MAT_SIZE,) the kernels read, from a scene material (attributes
    ``kind``, ``rho_s`` in kg/m^3 and those of its kind); the viscous stress is on."""
    try:
        kind = MATERIAL_KINDS[material.kind]
    except KeyError:
        raise ValueError(f"material.kind = {material.kind!r} is not registered; allowed: "
                         f"{sorted(MATERIAL_KINDS)}") from None
    mat = np.zeros(MAT_SIZE)
    mat[MAT_KIND] = kind.code
    mat[MAT_RHO_S] = material.rho_s
    mat[MAT_VISCOUS] = 1.0
    kind.pack(material, mat)
    return mat


@numba.njit(inline="always", cache=True)
def valid_material(kind):
    """True if ``kind`` is a registered material code (compiled check)."""
    return 0 <= kind < N_MATERIAL_CODES


@numba.njit(inline="always", cache=True)
def material_pressure(kind, eps, mat):
    """Pressure (Pa) of the material kind ``kind`` at volume fraction ``eps``."""
    if kind == KIND_POWDER or kind == KIND_MU_I:
        return powder_pressure(eps, mat)
    return newtonian_pressure(eps, mat)


@numba.njit(inline="always", cache=True)
def material_viscosities(kind, d11, d22, d33, d12, d23, d13, divv, p, mat):
    """(mu, kap) in Pa s of the material kind ``kind`` on a face (arguments as the kinds'
    ``viscosities``)."""
    if kind == KIND_POWDER:
        return powder_viscosities(d11, d22, d33, d12, d23, d13, divv, p, mat)
    if kind == KIND_MU_I:
        return mu_i_material_viscosities(d11, d22, d33, d12, d23, d13, divv, p, mat)
    return newtonian_viscosities(d11, d22, d33, d12, d23, d13, divv, p, mat)


def material_pressure_np(eps, mat):
    """Numpy twin of :func:`material_pressure` for the kind ``mat[MAT_KIND]``."""
    return material_kind(mat[MAT_KIND]).pressure_np(eps, mat)


def material_viscosities_np(d11, d22, d33, d12, d23, d13, divv, p, mat):
    """Numpy twin of :func:`material_viscosities` for the kind ``mat[MAT_KIND]``."""
    return material_kind(mat[MAT_KIND]).viscosities_np(d11, d22, d33, d12, d23, d13, divv, p,
                                                       mat)
