"""Stick layers: the first cell layer next to a wall carries the wall velocity.

A side with a stick layer (scene key ``walls.SIDE.stick_layer``) holds the velocity of
the cells next to it at the wall velocity ``speed s(t) direction`` (the paper's assumption
that the particles next to the moving walls move with them). Those velocities are
imposed, not solved; continuity still moves their eps, and the wall's own ghost rule
stays in place, so the face between the wall and the layer is impermeable as at any wall.
Holding the layer costs momentum: the constraint force on the layer of a side is

    F_c = sum over its cells of rho_s eps V (a_imposed - a_free)     (N)

with ``a_imposed = speed ds/dt direction`` and ``a_free`` the acceleration the
unconstrained momentum balance of the cell gives (the rate without the layer). It is
the force the wall applies to the layer; the force the material exerts on that wall is
the face force minus ``F_c``.

Arrays (packed once per grid by the model layer, :func:`layer_cells` and
:func:`pack_layers`):

- ``cells`` (M, 4) int64: i, j, k of every layer cell and the side (0..5 for x-, x+,
  y-, y+, z-, z+) that owns it, each cell once. Where a moving wall's layer meets a side
  across whose normal the wall moves, the cells on that edge are not in its layer
  (:func:`layer_cells` says why); an edge cell that two layers may take is owned by the
  later side in that order;
- ``spar`` (6, 7) float: the wall speed (m/s), direction (3), waveform code, period (s)
  and phase (s) of each side, the layout of ``bc_par`` (:mod:`.wall_rules`), copied
  from it so that the ghost rules and the layers read one wall velocity.

Each compiled kernel (cached) has a numpy twin written with fancy indexing.
"""

from __future__ import annotations

import numba
import numpy as np

from .waveforms import (waveform_after, waveform_after_np, waveform_rate, waveform_rate_np,
                        waveform_value_np)

SPAR_SIZE = 7
"""int: length of ``spar[side]`` (speed, direction (3), waveform code, period, phase)"""


def layer_cells(shape, on, spar=None, walled=(True,) * 6,
                names=("x-", "x+", "y-", "y+", "z-", "z+")) -> np.ndarray:
    """(M, 4) int64 ``cells`` of the sides flagged in ``on`` (6 bools) on a grid of
    ``shape`` cells.

    A cell of a side's layer that also touches another impermeable side (``walled``: wall
    or free surface, not periodic) across whose normal that side's wall moves
    (``spar[side, 1 + b] != 0`` for the other side's axis b, with a nonzero speed) is left
    out of that layer: imposing the wall velocity there would carry mass into the other
    side, which no cell can take, and the cell would fill without bound (the corners of
    a moving wall against a static end wall). Such a cell belongs to the other side's
    layer if it has one, else it is solved. Of two layers that both may take a cell (an
    edge of the box), the later side in the order x-, x+, y-, y+, z-, z+ owns it.

    ValueError when the layers of the two sides of an axis would take every cell of it
    (nothing left to solve) or an axis with a layer has one cell.
    """
    shape = tuple(int(n) for n in shape)
    spar = np.zeros((6, SPAR_SIZE)) if spar is None else np.asarray(spar, dtype=float)
    owner = np.full(shape, -1, dtype=np.int64)
    for side in range(6):
        if not on[side]:
            continue
        axis, upper = divmod(side, 2)
        n = shape[axis]
        both = on[2 * axis] and on[2 * axis + 1]
        if n < (3 if both else 2):
            raise ValueError(
                f"{names[side]}: a stick layer needs at least {3 if both else 2} cells along "
                f"{'xyz'[axis]} (stick layers on {'both sides' if both else 'one side'}), "
                f"the grid has {n}")
        take = np.zeros(shape, dtype=bool)
        idx = [slice(None)] * 3
        idx[axis] = n - 1 if upper else 0
        take[tuple(idx)] = True
        for b in range(3):
            if b == axis or spar[side, 0] == 0.0 or spar[side, 1 + b] == 0.0:
                continue
            for up_b in (False, True):
                if walled[2 * b + int(up_b)]:
                    edge = [slice(None)] * 3
                    edge[b] = shape[b] - 1 if up_b else 0
                    take[tuple(edge)] = False
        owner[take] = side
    ijk = np.argwhere(owner >= 0)
    return np.column_stack([ijk, owner[owner >= 0]]).astype(np.int64).reshape(-1, 4)


def pack_layers(on, bc_par) -> np.ndarray:
    """(6, 7) ``spar``: the first seven entries of ``bc_par[side]`` for the sides flagged
    in ``on``, zeros (a wall at rest) elsewhere."""
    spar = np.zeros((6, SPAR_SIZE))
    for side in range(6):
        if on[side]:
            spar[side] = np.asarray(bc_par[side], dtype=float)[:SPAR_SIZE]
    spar[:, 5] = np.where(spar[:, 5] > 0, spar[:, 5], 1.0)  # a constant waveform: no period
    return spar


@numba.njit(cache=True)
def _impose(out, cells, spar, t, rate):
    # rows 1..3 of every layer cell: speed s direction (rate False: s just after t, m/s) or
    # speed ds/dt direction (rate True, m/s^2)
    for m in range(cells.shape[0]):
        i, j, k, side = cells[m, 0], cells[m, 1], cells[m, 2], cells[m, 3]
        p = spar[side]
        if rate:
            s = waveform_rate(int(p[4]), t, p[5], p[6])
        else:
            s = waveform_after(int(p[4]), t, p[5], p[6])
        for c in range(3):
            out[1 + c, i, j, k] = p[0] * s * p[1 + c]
    return out


def _impose_np(out, cells, spar, t, rate):
    i, j, k, side = cells.T
    for sd in np.unique(side):
        sel = side == sd
        p = spar[sd]
        wave = waveform_rate_np if rate else waveform_after_np
        s = float(wave(int(p[4]), t, p[5], p[6]))
        for c in range(3):
            out[1 + c, i[sel], j[sel], k[sel]] = p[0] * s * p[1 + c]
    return out


@numba.njit(cache=True)
def impose_velocity(data, cells, spar, t):
    """Set the velocity (rows 1..3 of ``data``, (4, nx, ny, nz)) of every layer cell to
    its wall's velocity just after ``t`` (s), in place; returns ``data``."""
    return _impose(data, cells, spar, t, False)


def impose_velocity_np(data, cells, spar, t):
    """Numpy twin of :func:`impose_velocity`."""
    return _impose_np(data, cells, spar, t, False)


@numba.njit(cache=True)
def impose_rate(rate, cells, spar, t):
    """Set the velocity rate (rows 1..3 of ``rate``) of every layer cell to its wall's
    acceleration speed ds/dt direction (m/s^2) at ``t`` (s), in place; returns ``rate``.
    The rate of eps (row 0) is kept: continuity still moves the layer's eps."""
    return _impose(rate, cells, spar, t, True)


def impose_rate_np(rate, cells, spar, t):
    """Numpy twin of :func:`impose_rate`."""
    return _impose_np(rate, cells, spar, t, True)


@numba.njit(cache=True)
def constraint_forces(eps, rate_free, cells, spar, t, rho_s, volume):
    """(6, 3) constraint force (N) on the layer of each side: sum over its cells of
    ``rho_s eps V (a_imposed - a_free)``, ``a_free`` = rows 1..3 of ``rate_free`` (the
    unconstrained rate, m/s^2), ``eps`` (nx, ny, nz), ``volume`` the cell volume (m^3)."""
    out = np.zeros((6, 3))
    for m in range(cells.shape[0]):
        i, j, k, side = cells[m, 0], cells[m, 1], cells[m, 2], cells[m, 3]
        p = spar[side]
        ds = waveform_rate(int(p[4]), t, p[5], p[6])
        mass = rho_s * eps[i, j, k] * volume
        for c in range(3):
            out[side, c] += mass * (p[0] * ds * p[1 + c] - rate_free[1 + c, i, j, k])
    return out


def constraint_forces_np(eps, rate_free, cells, spar, t, rho_s, volume):
    """Numpy twin of :func:`constraint_forces`."""
    out = np.zeros((6, 3))
    i, j, k, side = cells.T
    for sd in np.unique(side):
        sel = side == sd
        p = spar[sd]
        ds = float(waveform_rate_np(int(p[4]), t, p[5], p[6]))
        mass = rho_s * eps[i[sel], j[sel], k[sel]] * volume
        for c in range(3):
            a_imp = p[0] * ds * p[1 + c]
            out[sd, c] = np.sum(mass * (a_imp - rate_free[1 + c, i[sel], j[sel], k[sel]]))
    return out


def layer_values_np(cells, spar, t, *, after: bool = False) -> np.ndarray:
    """(3, M) wall velocity (m/s) of every layer cell at ``t`` (s): the waveform's value
    at ``t`` (the ghost rules' value) or, with ``after``, just after it."""
    side = cells[:, 3]
    out = np.zeros((3, cells.shape[0]))
    for sd in np.unique(side):
        sel = side == sd
        p = spar[sd]
        rule = waveform_after_np if after else waveform_value_np
        s = float(rule(int(p[4]), t, p[5], p[6]))
        for c in range(3):
            out[c, sel] = p[0] * s * p[1 + c]
    return out


__all__ = ["SPAR_SIZE", "constraint_forces", "constraint_forces_np", "impose_rate",
           "impose_rate_np", "impose_velocity", "impose_velocity_np", "layer_cells",
           "layer_values_np", "pack_layers"]
