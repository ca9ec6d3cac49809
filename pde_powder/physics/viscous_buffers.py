"""Work and face arrays of the frozen-viscosity operators (:mod:`.viscous_ops`): plain
numpy allocations, sized once per grid and reused by every Krylov iteration."""

from __future__ import annotations

import numpy as np


def force_buffers(shape):
    """Work arrays (pad, fx, fy, fz, out) of :func:`viscous_force_into` for ``shape``."""
    n0, n1, n2 = shape
    return (np.zeros((4, n0 + 2, n1 + 2, n2 + 2)), np.empty((3, n0 + 1, n1, n2)),
            np.empty((3, n0, n1 + 1, n2)), np.empty((3, n0, n1, n2 + 1)), np.empty((3, n0, n1, n2)))


def face_arrays(shape) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mu, kap, r) face arrays for a grid of ``shape`` (nx, ny, nz): viscosities
    uninitialised, stick fraction r = 1 (:func:`face_viscosities` fills all three)."""
    n0, n1, n2 = shape
    out = (np.empty((3, n0 + 1, n1, n2)), np.empty((3, n0, n1 + 1, n2)),
           np.empty((3, n0, n1, n2 + 1)))
    for w in out:
        w[2] = 1.0
    return out


def tangent_arrays(shape) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Empty flow-direction face arrays (six symmetric slots) for ``shape`` (nx, ny, nz)."""
    n0, n1, n2 = shape
    return (np.empty((6, n0 + 1, n1, n2)), np.empty((6, n0, n1 + 1, n2)),
            np.empty((6, n0, n1, n2 + 1)))


def homogeneous_bc_par(bc_par: np.ndarray) -> np.ndarray:
    """The same boundaries with every wall at rest (the linear part of f)."""
    par = bc_par.copy()
    par[:, 0] = 0.0
    return par


__all__ = ["face_arrays", "force_buffers", "homogeneous_bc_par", "tangent_arrays"]
