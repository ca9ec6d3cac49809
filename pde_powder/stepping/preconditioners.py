"""Preconditioners for the implicit momentum system of the semi-implicit stepper.

The system is ``eps x - s f(x) = b`` (``s = dt / rho_s``) with the frozen-viscosity force
``f`` of :mod:`pde_powder.physics.viscous_ops`; with the implicit pressure the grad-div
term of :mod:`pde_powder.physics.pressure_ops` joins it, and its component-on-component
blocks are added to the compact operators below (``extra``). Four preconditioners,
registered by name in :data:`PRECONDITIONERS`:

- ``jacobi``: the diagonal of the compact part of the operator;
- ``sgs``: one block symmetric Gauss-Seidel sweep on it (:mod:`.gauss_seidel`);
- ``gmg``: one geometric multigrid V-cycle on it with z-line smoothing (:mod:`.multigrid`);
- ``amg``: algebraic multigrid (pyamg, classical Ruge-Stueben) on it.

The *compact part*, for each velocity component c, is the 7-point operator

    eps x_c + s sum_a [w_a^+ (x_c - x_c^{+a}) + w_a^- (x_c - x_c^{-a})] / dx_a^2,
    w_a = mu_f + [a == c] (kap_f + mu_f / 3)

with the face viscosities (Pa s) of the current Picard iterate, i.e. the full operator
without the cross-derivative couplings: three decoupled Poisson-like problems whose
coefficients jump by about 1e4 between the sheared wall layers and the creeping bulk.
SGS's iterations grow with the grid; the multigrids' stay nearly flat. On the paper box
(``python -m benchmarks preconditioners``) ``sgs`` and ``gmg`` cost about the same per
Picard iteration on the 2 mm grid, where SGS needs 11-35 GMRES iterations, and ``gmg`` is
1.6-2.4x cheaper on the 1 mm grid, where SGS needs 92-152; ``amg`` needs the fewest
iterations but its setup and cycle cost several times more, and pyamg's smoothed
aggregation with the rigid-body modes on the full vector operator (3-5 iterations)
costs about 25 s per setup on the 2 mm grid.

Boundary rows follow the ghost-cell rule of :mod:`pde_powder.physics.wall_rules` with the
walls at rest: a ghost ``a * interior`` adds ``(1 - a) w / dx^2`` to the diagonal
(:func:`~pde_powder.physics.wall_rules.diagonal_factors`: 2 for a ghost equal to minus the
interior value, at no-slip walls and for the normal component at a free surface; 0 for a
mirrored ghost, the tangential components at a free surface; ``2 r`` for the tangential
components at a friction face of stick fraction r, the frozen Robin row), and periodic
axes wrap.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import LinearOperator

from ..physics.wall_rules import BC_PERIODIC, diagonal_factors
from .gauss_seidel import block_sgs, diagonal_from_weights, face_weights


def _face_weight(faces, a: int, c: int) -> np.ndarray:
    """``w_a`` of component c on the faces normal to a; a tangential component's boundary
    face counts its stick fraction r (row 2 of the face arrays: 1 except at friction
    walls, where the ghost ``(1 - 2 r) v`` makes the wall factor ``2 r``)."""
    mu, kap = faces[a][0], faces[a][1]
    w = mu + (kap + mu / 3.0 if a == c else 0.0)
    if a != c and len(faces[a]) > 2:
        w = w.copy()
        for end in (0, -1):
            np.moveaxis(w, a, 0)[end] *= np.moveaxis(faces[a][2], a, 0)[end]
    return w


def compact_matrices(eps: np.ndarray, dx, faces, scale: float, bc_kind) -> list[sp.csr_matrix]:
    """The compact operators (one CSR matrix per velocity component, see module docstring).

    Args:
        eps: (nx, ny, nz) volume fraction
        dx: cell sizes (m)
        faces: (vx, vy, vz) face arrays of (mu, kap) in Pa s, as in
            :func:`pde_powder.physics.viscous_ops.face_arrays`
        scale: dt / rho_s (m^3 s / kg)
        bc_kind: side codes (x-, x+, y-, y+, z-, z+)
    """
    shape = eps.shape
    n = eps.size
    index = np.arange(n).reshape(shape)
    factors = wall_factors(bc_kind)
    mats = []
    for c in range(3):
        diag = eps.astype(float).ravel().copy()
        rows, cols, vals = [], [], []
        for a in range(3):
            w = _face_weight(faces, a, c) * (scale / dx[a] ** 2)
            m = shape[a]
            inner = np.take(w, range(1, m), axis=a)  # faces between cells k-1 and k
            lo_cells = np.take(index, range(0, m - 1), axis=a).ravel()
            hi_cells = np.take(index, range(1, m), axis=a).ravel()
            wi = inner.ravel()
            np.add.at(diag, lo_cells, wi)
            np.add.at(diag, hi_cells, wi)
            rows += [lo_cells, hi_cells]
            cols += [hi_cells, lo_cells]
            vals += [-wi, -wi]
            first = np.take(index, [0], axis=a).ravel()
            last = np.take(index, [m - 1], axis=a).ravel()
            w_lo = np.take(w, [0], axis=a).ravel()
            w_hi = np.take(w, [m], axis=a).ravel()
            if bc_kind[2 * a] == BC_PERIODIC:
                # faces 0 and m are the same periodic face; count it once
                if m > 1:
                    np.add.at(diag, first, w_lo)
                    np.add.at(diag, last, w_lo)
                    rows += [first, last]
                    cols += [last, first]
                    vals += [-w_lo, -w_lo]
                continue
            for side, cells, wb in ((2 * a, first, w_lo), (2 * a + 1, last, w_hi)):
                if factors[side, c] != 0.0:
                    np.add.at(diag, cells, factors[side, c] * wb)
        rows.append(np.arange(n))
        cols.append(np.arange(n))
        vals.append(diag)
        mat = sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                            shape=(n, n)).tocsr()
        mats.append(mat)
    return mats


class Preconditioner:
    """Base: ``update`` with the current face viscosities, then ``operator`` for GMRES."""

    name = "base"
    rebuild_every_iterate = True  # cheap setups follow every Picard iterate

    def __init__(self, shape, dx, bc_kind):
        self.shape = tuple(shape)
        self.dx = np.asarray(dx, dtype=float)
        self.bc_kind = np.asarray(bc_kind)
        self.n_cells = int(np.prod(shape))
        self.setups = 0
        self._extra = (None, None)  # (grad-div blocks, their diagonal)

    def extra_diagonal(self, extra) -> np.ndarray:
        """The diagonal (3, nx, ny, nz) of the grad-div blocks ``extra``; they stay the same
        for all the Picard iterates of a step, so the last one is kept."""
        if self._extra[0] is not extra:
            self._extra = (extra, np.stack([m.diagonal().reshape(self.shape) for m in extra]))
        return self._extra[1]

    def update(self, eps, faces, scale, extra=None) -> None:  # pragma: no cover - interface
        """Rebuild for the face viscosities ``faces`` (Pa s) and ``scale = dt/rho_s``;
        ``extra``: optional per-component sparse matrices added to the compact operators
        (the implicit pressure's component-on-component blocks)."""
        raise NotImplementedError

    def apply(self, r: np.ndarray) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    def operator(self) -> LinearOperator:
        """scipy LinearOperator applying the preconditioner (an approximate inverse)."""
        n = 3 * self.n_cells
        return LinearOperator((n, n), matvec=self.apply, dtype=float)


def compact_diagonal(eps: np.ndarray, dx, faces, scale: float, bc_kind) -> np.ndarray:
    """Diagonal (3, nx, ny, nz) of :func:`compact_matrices`, without assembling them."""
    diag = np.empty((3,) + eps.shape)
    factors = wall_factors(bc_kind)
    for c in range(3):
        acc = np.zeros(eps.shape)
        for a in range(3):
            w = _face_weight(faces, a, c) * (scale / dx[a] ** 2)
            m = eps.shape[a]
            lo = np.take(w, range(0, m), axis=a).copy()
            hi = np.take(w, range(1, m + 1), axis=a).copy()
            if bc_kind[2 * a] == BC_PERIODIC:
                if m == 1:
                    continue  # the cell's only face couples it to itself
                # faces 0 and m are one periodic face (equal in the kernel): use face 0
                np.moveaxis(hi, a, 0)[m - 1] = np.moveaxis(lo, a, 0)[0]
            else:
                for side, arr, end in ((2 * a, lo, 0), (2 * a + 1, hi, m - 1)):
                    np.moveaxis(arr, a, 0)[end] *= factors[side, c]
            acc += lo + hi
        diag[c] = eps + acc
    return diag


def wall_factors(bc_kind) -> np.ndarray:
    """(6, 3): how often a boundary face's weight enters the diagonal of component c on each
    side, ``1 - a`` of the ghost rule (module docstring); periodic sides are handled apart
    (their rows hold 0 here)."""
    return np.nan_to_num(diagonal_factors(bc_kind), nan=0.0)


class JacobiPreconditioner(Preconditioner):
    """Inverse of the compact operator's diagonal (cheap; iterations grow with the grid)."""

    name = "jacobi"

    def update(self, eps, faces, scale, extra=None) -> None:
        diag = compact_diagonal(eps, self.dx, faces, scale, self.bc_kind)
        if extra is not None:
            diag += self.extra_diagonal(extra)
        self.inv_diag = 1.0 / diag.ravel()
        self.setups += 1

    def apply(self, r):
        return r * self.inv_diag


class AMGPreconditioner(Preconditioner):
    """One V-cycle of classical AMG per velocity component on the compact operator.

    pyamg builds the hierarchy (Ruge-Stueben coarsening, classical interpolation); the cycle
    itself is run here without pyamg's solver loop, which computes residual norms on every
    call: one symmetric Gauss-Seidel sweep before and after each coarse-grid correction
    (pyamg's default smoother) and a dense inverse on the coarsest level.
    """

    name = "amg"
    rebuild_every_iterate = False  # the hierarchy is reused (see the stepper)

    def update(self, eps, faces, scale, extra=None) -> None:
        import pyamg

        mats = compact_matrices(eps, self.dx, faces, scale, self.bc_kind)
        if extra is not None:
            mats = [(m + e).tocsr() for m, e in zip(mats, extra)]
        self.hierarchies = []
        for m in mats:
            ml = pyamg.ruge_stuben_solver(m, max_coarse=200)
            levels = [(lv.A.tocsr(), lv.P.tocsr(), lv.R.tocsr()) for lv in ml.levels[:-1]]
            coarse = np.linalg.pinv(ml.levels[-1].A.toarray())
            self.hierarchies.append((levels, coarse))
        self.setups += 1

    @staticmethod
    def _gauss_seidel(A, x, b) -> None:
        from pyamg import amg_core

        n = A.shape[0]
        amg_core.gauss_seidel(A.indptr, A.indices, A.data, x, b, 0, n, 1)
        amg_core.gauss_seidel(A.indptr, A.indices, A.data, x, b, n - 1, -1, -1)

    @classmethod
    def v_cycle(cls, levels, coarse, b: np.ndarray) -> np.ndarray:
        """One V-cycle for A x = b from x = 0 (A = the finest matrix of ``levels``)."""
        xs, bs = [], [b]
        for A, _, R in levels:
            x = np.zeros_like(bs[-1])
            cls._gauss_seidel(A, x, bs[-1])
            xs.append(x)
            bs.append(R @ (bs[-1] - A @ x))
        x_c = coarse @ bs[-1]
        for lvl in range(len(levels) - 1, -1, -1):
            A, P, _ = levels[lvl]
            x = xs[lvl]
            x += P @ x_c
            cls._gauss_seidel(A, x, bs[lvl])
            x_c = x
        return x_c

    def apply(self, r):
        n = self.n_cells
        return np.concatenate([self.v_cycle(*self.hierarchies[c], np.ascontiguousarray(r[c * n:(c + 1) * n]))
                               for c in range(3)])


class SGSPreconditioner(Preconditioner):
    """One block symmetric Gauss-Seidel sweep per component on the compact operator plus
    the grad-div diagonal (:mod:`.gauss_seidel`: natural order inside ``blocks`` slabs
    along y, threaded over components and slabs). Its setup is the diagonal only (as
    Jacobi's) and the face weights, set up again for every Picard iterate."""

    name = "sgs"
    blocks = 2  # 6 equal tasks: even on 2 or 3 threads; more slabs weaken the sweep

    def __init__(self, shape, dx, bc_kind):
        super().__init__(shape, dx, bc_kind)
        self._x, self._snap, self._diag = (np.empty((3,) + self.shape) for _ in range(3))
        self.weights = None  # face_weights, filled in place by every update
        self.periodic = np.array([self.bc_kind[2 * a] == BC_PERIODIC for a in range(3)])
        self.wall_factor = wall_factors(self.bc_kind)

    def update(self, eps, faces, scale, extra=None) -> None:
        self.weights = face_weights(faces, scale / self.dx ** 2, out=self.weights)
        diagonal_from_weights(eps, *self.weights, self.wall_factor, self.periodic, self._diag)
        if extra is not None:
            self._diag += self.extra_diagonal(extra)
        self.inv_diag = 1.0 / self._diag
        self.setups += 1

    def apply(self, r):
        block_sgs(r.reshape((3,) + self.shape), self.inv_diag, *self.weights, self.periodic,
                  min(self.blocks, self.shape[1]), self._x, self._snap)
        return self._x.ravel().copy()


class GMGPreconditioner(Preconditioner):
    """One geometric multigrid V-cycle per component on the compact operator plus the
    grad-div diagonal, with z-line Gauss-Seidel smoothing (:mod:`.multigrid`, whose
    docstring has the design). Its setup (a few reductions of the face arrays per level)
    is redone for every Picard iterate, as SGS's."""

    name = "gmg"
    axes = "z"  # smoothing lines: "z" (across the floor layer), "y", or "zy"
    post = True  # post-smoothing (False: V(1,0), cheaper, not symmetric)
    coarsest = 512  # cells of the coarsest level (sparse LU)

    def update(self, eps, faces, scale, extra=None) -> None:
        from .multigrid import build_hierarchy

        extra_d = None if extra is None else self.extra_diagonal(extra)
        periodic = np.array([self.bc_kind[2 * a] == BC_PERIODIC for a in range(3)])
        self.hierarchy = build_hierarchy(eps, faces, scale / self.dx ** 2,
                                         wall_factors(self.bc_kind), periodic, extra_d,
                                         axes=self.axes, post=self.post,
                                         coarsest=self.coarsest)
        self.setups += 1

    def apply(self, r):
        return self.hierarchy.apply(r.reshape((3,) + self.shape)).ravel()


PRECONDITIONERS: dict[str, type[Preconditioner]] = {
    cls.name: cls for cls in (JacobiPreconditioner, SGSPreconditioner, AMGPreconditioner,
                              GMGPreconditioner)
}
"""dict: ``run.preconditioner`` name -> class"""


def make_preconditioner(name: str, shape, dx, bc_kind) -> Preconditioner:
    """Instantiate the preconditioner ``name``; clear error listing the registered ones."""
    try:
        cls = PRECONDITIONERS[name]
    except KeyError:
        raise ValueError(f"run.preconditioner = {name!r} is not registered; choose from "
                         f"{sorted(PRECONDITIONERS)}") from None
    return cls(shape, dx, bc_kind)
