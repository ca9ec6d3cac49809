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

A kind may instead be *state dependent* (``WallKind.state_dependent``): its tangential
ghost is ``(1 - 2 r) interior + 2 r wall`` with a stick fraction ``r`` in [0, 1] of every
boundary face, computed from the stress next to the wall (``r = 1``: no slip, ``r = 0``:
shear free). The only such kind is Coulomb friction (``friction``, code ``BC_FRICTION``):

- ``sigma_n``: the pressure P(eps) of the cell next to the face, which is the face pressure
  of the scheme (the ghost eps equals the interior eps); the viscous normal stress is left
  out because it depends on the ghost velocities being computed (the rule would become
  implicit in itself), vanishes at rest, where the Coulomb law holds the weight, and for
  the powder scales with P through 1/q, i.e. with the regularisation; negative values
  (Newtonian tension) count as 0;
- ``m = 2 mu_f / dx_n`` with ``mu_f`` the shear viscosity of the face evaluated with the
  no-slip ghost (the stick trial); ``tau*``, the traction that sticking needs, is the
  stick trial's tangential face traction, ``m (v_int - v_wall)`` plus ``mu_f`` times the
  tangential derivative of the normal velocity (exactly 0 at an impermeable wall except
  on the edges it shares with a moving wall, where the corner ghosts hold that wall's
  velocity);
- stick (``r = 1``) if ``|tau*| <= tan(phi_w) sigma_n``; else the Robin (slip) rule
  ``v_f = (m v_int + H_w v_wall) / (m + H_w)``, ``r = H_w / (m + H_w)``, with
  ``H_w = tan(phi_w) sigma_n / |v_s|`` at the slip ``v_s`` that this rule itself gives:
  ``r = tan(phi_w) sigma_n / (m |v_int - v_wall|)`` where the normal-velocity part is 0
  (:func:`friction_fraction` solves the general case), and the face passes exactly
  ``tan(phi_w) sigma_n`` opposite to the slip. Deciding stick directly keeps
  ``|v_s| > 0`` in the slip branch, so no slip-velocity floor ``v_eps`` is needed.

The kernels that use a friction face evaluate its viscosities once, with the stick trial,
and keep them for that face's flux (with the face viscosity recomputed from the slipping
gradient the frictional law would again pass ``P sin(phi)``, rate independent). The
frozen-viscosity operators of :mod:`.viscous_ops` store ``r`` with the face viscosities
(row 2 of their face arrays) and freeze it like them (one Picard iterate). Since
``|tau*| = 2 mu_f |D_nt| <= P sin(phi)`` for the frictional law, a wall with ``tan(phi_w) >= sin(phi)``
always sticks and gives the no-slip result to the last bit.

The codes (``BC_*``) are what the kernels receive in ``bc_kind[side]`` for the sides x-,
x+, y-, y+, z-, z+; ``bc_par[side]`` holds the wall speed (m/s), its direction (3), the
waveform code, period (s), phase (s) (:mod:`.waveforms`) and ``tan(phi_w)`` (-, read only
by the friction kind). :func:`check_boundary_codes` rejects any other code before a
kernel sees it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from .waveforms import waveform_value, waveform_value_np

BC_PERIODIC, BC_WALL, BC_FREE_SURFACE, BC_FRICTION = 0, 1, 2, 3
BC_PAR_SIZE = 8
"""int: length of ``bc_par[side]``: speed, direction (3), waveform code, period, phase,
tan(phi_w)"""
PAR_TAN_PHI_W = 7
"""int: index of tan(phi_w) (-) in ``bc_par[side]`` (friction kind)"""


@dataclass(frozen=True)
class WallKind:
    """One boundary condition of the velocity on a non-periodic side.

    Attributes:
        name (str): name in :data:`WALL_KINDS`
        code (int): value of ``bc_kind[side]`` in the kernels
        normal (a, b): ghost = a * interior + b * wall velocity, normal component
        tangential (a, b): the same for the two tangential components
        meaning (str): the condition on the face, in words
        state_dependent (bool): the tangential rule has a per-face stick fraction r
            (module docstring); ``tangential`` is then its stick limit r = 1
    """

    name: str
    code: int
    normal: tuple[float, float]
    tangential: tuple[float, float]
    meaning: str
    state_dependent: bool = False


WALL_KINDS: dict[str, WallKind] = {
    kind.name: kind for kind in (
        WallKind("wall", BC_WALL, (-1.0, 2.0), (-1.0, 2.0),
                 "no slip: the face velocity is the wall velocity speed s(t) direction"),
        WallKind("free_surface", BC_FREE_SURFACE, (-1.0, 0.0), (1.0, 0.0),
                 "flat, impermeable, shear free: v_n = 0, d v_t / d n = 0"),
        WallKind("friction", BC_FRICTION, (-1.0, 2.0), (-1.0, 2.0),
                 "Coulomb friction tan(phi_w) against the wall velocity: stick while the "
                 "traction needed is at most tan(phi_w) sigma_n, else slip passing it",
                 state_dependent=True),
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
    of an axis are periodic or neither, and ``bc_par`` (if given) is (6, BC_PAR_SIZE) with a
    finite tan(phi_w) > 0 on every friction side; ``names``: how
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
    for side, code in enumerate(bc_kind.tolist()):
        if bc_par is not None and code == BC_FRICTION:
            tan_w = float(bc_par[side][PAR_TAN_PHI_W])
            if not (math.isfinite(tan_w) and tan_w > 0.0):
                raise ValueError(f"{names[side]}: tan(phi_w) = {tan_w!r} (bc_par[{side}, "
                                 f"{PAR_TAN_PHI_W}]) of a friction side must be finite and > 0")


def diagonal_factors(bc_kind) -> np.ndarray:
    """(6, 3): ``1 - a`` of the ghost rule of each side and velocity component, the factor
    of a boundary face's weight on the diagonal of the linear (walls at rest) viscous
    operator; periodic sides (handled apart by the callers) get NaN. For a state-dependent
    kind this is its stick limit (2); the tangential factor of such a face is ``2 r``: the
    callers scale the face weight by its stick fraction r (row 2 of the face arrays of
    :mod:`.viscous_ops`, 1 on every other face)."""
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
def friction_fraction(tan_w, sigma_n, a1, a2, b1, b2):
    """Stick fraction r (-) of a Coulomb wall face whose tangential traction at stick
    fraction r is ``-(A + r B)`` (Pa, two tangential components): ``A = mu_f d v_n / d x_t``
    (the part from the normal velocity, 0 at an impermeable wall away from its edges) and
    ``B = +-m (v_int - v_wall)`` (``m = 2 mu_f / dx_n``). Returns 1 (stick) if
    ``|A + B| <= tan_w max(sigma_n, 0)`` (sigma_n in Pa), else the r in [0, 1) at which
    ``|A + r B|`` is that limit (``tan_w sigma_n / (m |v_int - v_wall|)`` where A = 0), or,
    if ``|A|`` alone exceeds it, the r of the least traction (module docstring)."""
    tau_max = tan_w * max(sigma_n, 0.0)
    s1, s2 = a1 + b1, a2 + b2
    if s1 * s1 + s2 * s2 <= tau_max * tau_max:
        return 1.0
    bb = b1 * b1 + b2 * b2
    if bb == 0.0:
        return 1.0  # no velocity difference: r does not enter the face
    ab = a1 * b1 + a2 * b2
    aa = a1 * a1 + a2 * a2
    if aa >= tau_max * tau_max:
        return min(max(-ab / bb, 0.0), 1.0)
    if aa == 0.0:
        return tau_max / math.sqrt(bb)
    return (-ab + math.sqrt(ab * ab - bb * (aa - tau_max * tau_max))) / bb


def friction_fraction_np(tan_w, sigma_n, a1, a2, b1, b2):
    """Numpy twin of :func:`friction_fraction` (arrays)."""
    tau2 = (tan_w * np.maximum(sigma_n, 0.0)) ** 2
    a1, a2, b1, b2 = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (a1, a2, b1, b2)))
    bb = b1 * b1 + b2 * b2
    ab = a1 * b1 + a2 * b2
    aa = a1 * a1 + a2 * a2
    with np.errstate(divide="ignore", invalid="ignore"):
        root = np.where(aa == 0.0, np.sqrt(tau2 / bb),
                        (-ab + np.sqrt(np.maximum(ab * ab - bb * (aa - tau2), 0.0))) / bb)
        least = np.clip(-ab / bb, 0.0, 1.0)
    r = np.where(aa >= tau2, least, root)
    stick = ((a1 + b1) ** 2 + (a2 + b2) ** 2 <= tau2) | (bb == 0.0)
    return np.where(stick, 1.0, r)


@numba.njit(inline="always", cache=True)
def friction_ghost(r, interior, wall):
    """Tangential ghost value (m/s) of a Coulomb face with stick fraction ``r``:
    ``(1 - 2 r) interior + 2 r wall``, the no-slip rule itself at r = 1."""
    if r == 1.0:
        return ghost_value(BC_WALL, False, interior, wall)
    return (1.0 - 2.0 * r) * interior + 2.0 * r * wall


def friction_ghost_np(r, interior, wall):
    """Numpy twin of :func:`friction_ghost` (arrays)."""
    return np.where(r == 1.0, ghost_value_np(BC_WALL, False, interior, wall),
                    (1.0 - 2.0 * r) * interior + 2.0 * r * wall)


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


@numba.njit(cache=True)
def fill_friction_side(view, axis, upper, par, t, r, wrap_p, wrap_q):
    """:func:`fill_side` for a friction side with the stick fractions ``r`` (n_p, n_q) of
    its faces (the other two axes in the order of ``view``); the ghost rows of those axes
    (edges, corners) take r of the periodic image (``wrap_p``, ``wrap_q``) or of the
    nearest face."""
    n = view.shape[1] - 2
    g = n + 1 if upper else 0
    a = n if upper else 1
    s = waveform_value(int(par[4]), t, par[5], par[6])
    n_p, n_q = view.shape[2] - 2, view.shape[3] - 2
    for p in range(view.shape[2]):
        rp = _border_index(p, n_p, wrap_p)
        for q in range(view.shape[3]):
            rq = _border_index(q, n_q, wrap_q)
            view[0, g, p, q] = view[0, a, p, q]  # eps: zero normal gradient
            for c in range(3):
                w = par[0] * s * par[1 + c]
                if c == axis:
                    view[1 + c, g, p, q] = ghost_value(BC_WALL, True, view[1 + c, a, p, q], w)
                else:
                    view[1 + c, g, p, q] = friction_ghost(r[rp, rq], view[1 + c, a, p, q], w)


@numba.njit(inline="always", cache=True)
def _border_index(p, n, wrap):
    """Index into a face array of n entries of padded position p (0 .. n+1)."""
    if p == 0:
        return n - 1 if wrap else 0
    if p == n + 1:
        return 0 if wrap else n - 1
    return p - 1


def border_pad_np(r, wrap_p, wrap_q):
    """Numpy twin of the indexing of :func:`fill_friction_side`: ``r`` (n_p, n_q) padded by
    one row on each side, by its periodic image (``wrap``) or its edge."""
    r = np.pad(r, ((1, 1), (0, 0)), mode="wrap" if wrap_p else "edge")
    return np.pad(r, ((0, 0), (1, 1)), mode="wrap" if wrap_q else "edge")


def fill_friction_side_np(data_full, axis, upper, par, t, r, wrap_p, wrap_q):
    """Numpy twin of :func:`fill_friction_side` (padded state (4, nx+2, ny+2, nz+2))."""
    view = np.moveaxis(data_full, 1 + axis, 1)
    g, a = (-1, -2) if upper else (0, 1)
    s = float(waveform_value_np(int(par[4]), t, par[5], par[6]))
    rp = border_pad_np(np.asarray(r, dtype=float), wrap_p, wrap_q)
    for c in range(3):
        w = par[0] * s * par[1 + c]
        if c == axis:
            view[1 + c, g] = ghost_value_np(BC_WALL, True, view[1 + c, a], w)
        else:
            view[1 + c, g] = friction_ghost_np(rp, view[1 + c, a], w)
    view[0, g] = view[0, a]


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

@numba.njit(inline="always", cache=True)
def has_friction(bc_kind):
    """True if a side has the Coulomb friction code."""
    for side in range(6):
        if bc_kind[side] == BC_FRICTION:
            return True
    return False


@numba.njit(cache=True)
def friction_arrays(shape, bc_kind):
    """Face arrays (3, faces) of (mu, kap, r) for the axes with a friction side, stick
    fraction 1 (no slip) until :func:`friction_faces` writes it; (3, 0, 0, 0) elsewhere."""
    n0, n1, n2 = shape
    out = []
    for a in range(3):
        if bc_kind[2 * a] == BC_FRICTION or bc_kind[2 * a + 1] == BC_FRICTION:
            dims = (n0 + int(a == 0), n1 + int(a == 1), n2 + int(a == 2))
        else:
            dims = (0, 0, 0)
        w = np.empty((3,) + dims)
        w[2] = 1.0
        out.append(w)
    return out[0], out[1], out[2]


__all__ = ["friction_arrays", "has_friction", "BC_FREE_SURFACE", "BC_FRICTION", "BC_PAR_SIZE", "BC_PERIODIC", "BC_WALL",
           "GHOST_RULE", "PAR_TAN_PHI_W", "WALL_KINDS", "WallKind", "allowed_codes",
           "border_pad_np", "check_boundary_codes", "diagonal_factors",
           "fill_friction_side", "fill_friction_side_np", "fill_side", "fill_side_np",
           "friction_fraction", "friction_fraction_np", "friction_ghost", "friction_ghost_np",
           "ghost_value", "ghost_value_np", "valid_side_code"]
