"""Probes: eps and v at points of the box, recorded as the tracker ``probes``.

The fields are cell-centred; a probe takes the trilinear interpolation of the eight
cell centres around its point. Between a wall and the first cell centre (half a cell)
the point is clamped to the nearest cell centre along that axis, i.e. the value is the
wall cell's, interpolated along the other axes only (no wall rule is applied: a probe
reads the stored field, not the boundary condition). On a periodic axis the
interpolation wraps around the boundary. An axis of one cell has that cell's value.
"""

from __future__ import annotations

import math

import numpy as np

from .trackers import DiagnosticTracker

#: the values of each probe, in the order of the state's rows
PROBE_VALUES = ("eps", "v_x", "v_y", "v_z")


def _axis_weights(x: float, n: int, length: float, periodic: bool):
    """(the two cell indices, their weights) of coordinate ``x`` (m) on an axis of ``n``
    cells over ``[0, length]``."""
    d = length / n
    s = x / d - 0.5  # in units of cells, 0 at the first cell centre
    if n == 1:
        return (0, 0), (1.0, 0.0)
    if periodic:
        i0 = math.floor(s)
        w = s - i0
        return (i0 % n, (i0 + 1) % n), (1.0 - w, w)
    s = min(max(s, 0.0), n - 1.0)
    i0 = min(int(math.floor(s)), n - 2)
    w = s - i0
    return (i0, i0 + 1), (1.0 - w, w)


def probe_weights(point, shape, size, periodic=(False, False, False)):
    """The cells (three index pairs) and weights (three pairs) of a probe at ``point``
    (m) on a grid of ``shape`` cells over the box ``size`` (m)."""
    pairs = [_axis_weights(float(point[a]), int(shape[a]), float(size[a]), bool(periodic[a]))
             for a in range(3)]
    return [p[0] for p in pairs], [p[1] for p in pairs]


def interpolate(data: np.ndarray, point, size, periodic=(False, False, False)) -> np.ndarray:
    """Trilinear interpolation of ``data`` (rows, nx, ny, nz), cell-centred on the box
    ``size`` (m), at ``point`` (m): one value per row (see the module docstring)."""
    (ix, iy, iz), (wx, wy, wz) = probe_weights(point, data.shape[1:], size, periodic)
    out = np.zeros(data.shape[0])
    for a in range(2):
        for b in range(2):
            for c in range(2):
                w = wx[a] * wy[b] * wz[c]
                if w:
                    out += w * data[:, ix[a], iy[b], iz[c]]
    return out


class ProbeTracker(DiagnosticTracker):
    """eps and v (m/s) at the scene's probes: dict probe name -> {"eps", "v_x", "v_y",
    "v_z"}. ``probes``: (name, (x, y, z) in m) pairs."""

    name = "probes"
    quantity = "probe values"
    unit = "eps -, v m/s"

    def __init__(self, model, interval: float = 0.01, *, probes=(), size=(1.0, 1.0, 1.0),
                 periodic=(False, False, False), verbose: bool = False):
        super().__init__(model, interval, verbose=verbose)
        self.probes = [(str(n), tuple(float(c) for c in at)) for n, at in probes]
        self.size = tuple(float(s) for s in size)
        self.periodic = tuple(bool(p) for p in periodic)

    def measure(self, field, t):
        data = field.data
        return {name: dict(zip(PROBE_VALUES,
                               interpolate(data, at, self.size, self.periodic).tolist()))
                for name, at in self.probes}


def probe_tracker(sim, interrupts) -> ProbeTracker:
    """The ``probes`` tracker of a :class:`~pde_powder.simulation.Simulation`'s scene."""
    scene = sim.scene
    return ProbeTracker(sim.pde, interrupts, probes=[(p.name, p.at) for p in
                                                     scene.diagnostics.probes],
                        size=scene.box.size, periodic=scene.periodic)
