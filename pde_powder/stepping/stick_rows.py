"""Stick layers in the semi-implicit stepper's linear systems: fixed unknowns
(Dirichlet rows) of every solve of :class:`~.nonlinear.ViscousStep`
(:mod:`pde_powder.physics.stick_layer` has the layer cells and their wall velocities)."""

from __future__ import annotations

import numpy as np

from ..physics import stick_layer as S


class StickRows:
    """The stick layers of a step's linear systems: Dirichlet rows.

    A layer cell's velocity is a fixed unknown: its row of the operator (Picard's and
    Newton's tangent) becomes ``eps x = eps w`` with ``w`` the wall velocity at mid-step
    (the time the ghost rules use), its right-hand side ``eps w``, the preconditioner
    returns ``r / eps`` there (exact for those rows; the sweeps of SGS and AMG still read
    the rows as assembled, a small loss of preconditioner quality confined to one layer),
    and the iterates carry ``w`` exactly. The columns stay: the neighbours see the layer
    as the fixed value it is. The step ends with the layer at ``w``; the PDE's post-step
    hook then sets the wall velocity just after the step's end. Without layers every
    method returns its argument unchanged.
    """

    def __init__(self, pde, grid):
        arrays = pde.stick_arrays(grid) if hasattr(pde, "stick_arrays") else None
        self.arrays = arrays
        if arrays is None:
            return
        cells = arrays[0]
        n_cells = int(np.prod(grid.shape))
        flat = np.ravel_multi_index(tuple(cells[:, :3].T), grid.shape)
        self.cell_flat = flat
        self.idx = np.concatenate([c * n_cells + flat for c in range(3)])  # (3M,)
        self.w = self.d = None

    def at(self, eps0, t1) -> "StickRows":
        """Set the rows' values for a step whose walls are taken at ``t1`` (s)."""
        if self.arrays is not None:
            self.w = S.layer_values_np(*self.arrays, t1).ravel()
            self.d = np.tile(eps0.ravel()[self.cell_flat], 3)
        return self

    def fix(self, v3) -> None:
        """Put the wall velocities into the layer cells of ``v3`` (3, nx, ny, nz)."""
        if self.arrays is not None:
            v3.reshape(-1)[self.idx] = self.w

    def fix_rhs(self, b) -> None:
        """The layer rows of the right-hand side ``b`` (3, nx, ny, nz): ``eps w``."""
        if self.arrays is not None:
            b.reshape(-1)[self.idx] = self.d * self.w

    def operator(self, matvec):
        """``matvec(y, tangent=False)`` with the layer rows replaced by ``eps y``."""
        if self.arrays is None:
            return matvec
        idx, d = self.idx, self.d

        def fixed(y, tangent=False):
            out = matvec(y, tangent)
            out[idx] = d * y[idx]
            return out

        return fixed

    def preconditioner(self, apply):
        """``apply(r)`` with the layer rows solved exactly (``r / eps``)."""
        if self.arrays is None:
            return apply
        idx, d = self.idx, self.d

        def fixed(r):
            z = apply(r)
            z[idx] = r[idx] / d
            return z

        return fixed
