"""Boundary kinds and the ghost-cell rule: the one place a wall condition is defined.

Every non-periodic side has a kind code. A kind is one entry of :data:`WALL_KINDS`: its
ghost rule, written as coefficients ``(a, b)`` with

    ghost = a * interior + b * wall velocity

for the normal velocity component and for the two tangential ones (the face value is the
mean of ghost and interior cell). The volume fraction always gets a zero normal gradient
(ghost eps = interior eps). From the same coefficients come:

- the compiled ghost fill (:func:`ghost_value`, used by the fused kernel, its reduced
  variants, the frozen-viscosity operators and py-pde's compiled boundary operators);
- its numpy twin (:func:`ghost_value_np`, used by the numpy kernel twin and py-pde's numpy
  backend);
- the linearised form that the preconditioners put on their boundary rows: with the wall
  at rest, a boundary face of weight ``w`` adds ``(1 - a) w`` to the diagonal
  (:func:`diagonal_factors`: 2 at a no-slip wall, 0 for a mirrored ghost).

The codes (``BC_*``) are what the kernels receive in ``bc_kind[side]`` for the sides x-,
x+, y-, y+, z-, z+; ``bc_par[side]`` holds the wall speed (m/s), its direction (3), the
waveform code, period (s) and phase (s) (:mod:`.waveforms`). :func:`check_boundary_codes`
rejects any other code before a kernel sees it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from .waveforms import waveform_value, waveform_value_np

BC_PERIODIC, BC_WALL, BC_FREE_SURFACE = 0, 1, 2
BC_PAR_SIZE = 7
"""int: length of ``bc_par[side]``: speed, direction (3), waveform code, period, phase"""


@dataclass(frozen=True)
class WallKind:
    """One boundary condition of the velocity on a non-periodic side.

    Attributes:
        name (str): name in :data:`WALL_KINDS`
        code (int): value of ``bc_kind[side]`` in the kernels
        normal (a, b): ghost = a * interior + b * wall velocity, normal component
        tangential (a, b): the same for the two tangential components
        meaning (str): the condition on the face, in words
    """

    name: str
    code: int
    normal: tuple[float, float]
    tangential: tuple[float, float]
    meaning: str


WALL_KINDS: dict[str, WallKind] = {
    kind.name: kind for kind in (
        WallKind("wall", BC_WALL, (-1.0, 2.0), (-1.0, 2.0),
                 "no slip: the face velocity is the wall velocity speed s(t) direction"),
        WallKind("free_surface", BC_FREE_SURFACE, (-1.0, 0.0), (1.0, 0.0),
                 "flat, impermeable, shear free: v_n = 0, d v_t / d n = 0"),
    )
}
"""dict: name -> :class:`WallKind` of every non-periodic boundary kind the kernels know"""

_N_CODES = 1 + max(kind.code for kind in WALL_KINDS.values())
GHOST_RULE = np.full((_N_CODES, 2, 2), np.nan)
"""array (code, normal?, (a, b)): the ghost coefficients of every kind (row 0, periodic,
is NaN: a periodic side copies the image, it has no ghost rule); numba freezes it into the
compiled kernels as a constant"""
for _kind in WALL_KINDS.values():
    GHOST_RULE[_kind.code, 0] = _kind.tangential
    GHOST_RULE[_kind.code, 1] = _kind.normal
del _kind


def allowed_codes() -> dict[int, str]:
    """code -> name of every side kind, periodic included."""
    return {BC_PERIODIC: "periodic", **{k.code: k.name for k in WALL_KINDS.values()}}


def check_boundary_codes(bc_kind, bc_par=None, names=("x-", "x+", "y-", "y+", "z-", "z+")
                         ) -> None:
    """Raise ValueError unless every side code is periodic or a registered kind, both sides
    of an axis are periodic or neither, and ``bc_par`` (if given) is (6, 7); ``names``: how
    the messages call the six sides."""
    codes = allowed_codes()
    bc_kind = np.asarray(bc_kind)
    if bc_kind.shape != (6,):
        raise ValueError(f"bc_kind must have 6 entries (x-, x+, y-, y+, z-, z+), got shape "
                         f"{bc_kind.shape}")
    for side, code in enumerate(bc_kind.tolist()):
        if int(code) != code or int(code) not in codes:
            raise ValueError(f"{names[side]} (bc_kind[{side}]): boundary code {code} is not "
                             f"registered; allowed: {codes}")
    for a in range(3):
        lo, hi = int(bc_kind[2 * a]), int(bc_kind[2 * a + 1])
        if (lo == BC_PERIODIC) != (hi == BC_PERIODIC):
            raise ValueError(f"{names[2 * a]}, {names[2 * a + 1]}: both sides periodic or "
                             f"neither, got codes {lo}, {hi}")
    if bc_par is not None and np.shape(bc_par) != (6, BC_PAR_SIZE):
        raise ValueError(f"bc_par must have shape (6, {BC_PAR_SIZE}), got {np.shape(bc_par)}")


def diagonal_factors(bc_kind) -> np.ndarray:
    """(6, 3): ``1 - a`` of the ghost rule of each side and velocity component, the factor
    of a boundary face's weight on the diagonal of the linear (walls at rest) viscous
    operator; periodic sides (handled apart by the callers) get NaN."""
    out = np.full((6, 3), np.nan)
    for side in range(6):
        code = int(bc_kind[side])
        if code != BC_PERIODIC:
            for c in range(3):
                out[side, c] = 1.0 - GHOST_RULE[code, int(c == side // 2), 0]
    return out


@numba.njit(inline="always", cache=True)
def ghost_value(kind, normal, interior, wall):
    """Ghost value (m/s) of one velocity component: ``a interior + b wall`` with the
    coefficients of :data:`GHOST_RULE` for the side kind ``kind`` (normal component if
    ``normal``). The caller has checked ``kind`` (:func:`valid_side_code`)."""
    a = GHOST_RULE[kind, 1 if normal else 0, 0]
    b = GHOST_RULE[kind, 1 if normal else 0, 1]
    if b == 0.0:
        return a * interior
    return a * interior + b * wall


def ghost_value_np(kind, normal, interior, wall):
    """Numpy twin of :func:`ghost_value` (arrays; raises on an unknown kind)."""
    if int(kind) == BC_PERIODIC or int(kind) not in allowed_codes():
        raise ValueError(f"side kind {kind} has no ghost rule; allowed: "
                         f"{ {k.code: k.name for k in WALL_KINDS.values()} }")
    a, b = GHOST_RULE[int(kind), int(bool(normal))]
    if b == 0.0:
        return a * interior
    return a * interior + b * wall


@numba.njit(inline="always", cache=True)
def valid_side_code(kind):
    """True if ``kind`` is a registered non-periodic code (compiled check)."""
    return 0 < kind < GHOST_RULE.shape[0] and not np.isnan(GHOST_RULE[kind, 0, 0])


@numba.njit(cache=True)
def fill_side(view, axis, upper, kind, par, t):
    """Fill one non-periodic ghost layer of ``view`` (padded state with the axis moved to
    position 1; rows eps, v_x, v_y, v_z) at time ``t`` (s), over the full extent of the
    other axes. Raises ValueError on an unknown side code."""
    if not valid_side_code(kind):
        raise ValueError("unknown boundary code in bc_kind (see wall_rules.WALL_KINDS)")
    n = view.shape[1] - 2
    g = n + 1 if upper else 0
    a = n if upper else 1
    s = waveform_value(int(par[4]), t, par[5], par[6])
    for p in range(view.shape[2]):
        for q in range(view.shape[3]):
            view[0, g, p, q] = view[0, a, p, q]  # eps: zero normal gradient
            for c in range(3):
                w = par[0] * s * par[1 + c]
                view[1 + c, g, p, q] = ghost_value(kind, c == axis, view[1 + c, a, p, q], w)


def fill_side_np(data_full, axis, upper, kind, par, t, vel_offset=1):
    """Numpy twin of :func:`fill_side` for one non-periodic side, over the full extent.

    Args:
        data_full: padded array (C, nx+2, ny+2, nz+2); velocity components at
            ``vel_offset .. vel_offset+2``; with ``vel_offset=1`` component 0 is
            eps and gets a zero normal gradient
        axis (int), upper (bool): the side
        kind (int): a code of :data:`WALL_KINDS` (anything else raises ValueError)
        par: boundary parameters (speed m/s, direction, waveform code, period s, phase s)
        t (float): time in s
    """
    view = np.moveaxis(data_full, 1 + axis, 1)
    g, a = (-1, -2) if upper else (0, 1)
    s = float(waveform_value_np(int(par[4]), t, par[5], par[6]))
    for c in range(3):
        w = par[0] * s * par[1 + c]
        view[vel_offset + c, g] = ghost_value_np(kind, c == axis, view[vel_offset + c, a], w)
    if vel_offset == 1:
        view[0, g] = view[0, a]

__all__ = ["BC_FREE_SURFACE", "BC_PAR_SIZE", "BC_PERIODIC", "BC_WALL", "GHOST_RULE",
           "WALL_KINDS", "WallKind", "allowed_codes", "check_boundary_codes",
           "diagonal_factors", "fill_side", "fill_side_np", "ghost_value", "ghost_value_np",
           "valid_side_code"]
