"""Geometric multigrid on the structured grid for the compact momentum operator (the
``gmg`` preconditioner).

The operator is, as for ``sgs`` (:mod:`.gauss_seidel`), the 7-point compact part of the
implicit momentum operator of each velocity component plus the diagonal of the implicit
pressure's grad-div block: a scalar variable-coefficient reaction-diffusion operator
whose face weights ``s_a w_a`` jump by about 1e4 between the sheared wall layers and the
creeping bulk of the paper box.

Design:

- **Coarsening**: cell-centred, by pairs of cells along every axis longer than two
  cells (an odd axis keeps a single cell at its end), until at most
  :data:`COARSEST_CELLS` cells remain; the coarsest level is solved exactly (sparse LU).
- **Transfer**: piecewise constant. The prolongation P copies a coarse cell's value into
  its children; the restriction is P^T (the sum over the children).
- **Coarse operators**: the Galerkin product P^T A P, computed in face-array form (cheap,
  and it keeps the jumps where they are): a coarse face's weight is the sum of the fine
  weights on it (times :data:`COARSE_SCALE` along a coarsened axis), a coarse cell's
  reaction term (eps plus the grad-div diagonal) the sum of its children's, and walls keep
  their ghost-rule factors. Summing weights across a face (not averaging them harmonically
  along it) keeps a thin low-viscosity layer from being smeared into the stiff bulk. With
  piecewise-constant transfer the Galerkin product of a diffusion operator is twice the
  rediscretised one (a coarse face sums its fine faces, but the coarse cell centres are
  twice as far apart); ``COARSE_SCALE = 0.5`` would restore that, but the coarse
  correction then over-corrects some modes by about 2 (its W-cycle diverges): unlike the
  Galerkin correction of a symmetric positive operator, it is not an A-orthogonal
  projection. On the paper box's systems the plain product (1) needs as few or fewer
  GMRES iterations at 2 mm and 10 % more at 1 mm, so it is the default.
- **Smoother**: line Gauss-Seidel along z, the axis across the floor layer, with the
  lines in red-black (zebra) order over (x, y) so that each colour's lines are solved in
  parallel, each exactly (Thomas algorithm; :func:`.multigrid_kernels.line_relax`).
  Before the coarse correction red then black, after it black then red, so that the
  cycle is symmetric for a symmetric operator. Lines along y (across the moving walls)
  are the same kernel on axis-swapped views (``axes="zy"`` smooths along both).
- **Cycle**: a V-cycle from zero, one pre- and (unless ``post=False``) one
  post-smoothing pass per level: a fixed linear operator, as GMRES needs.

The setup (numpy reductions of the face arrays and the line factors, per level) takes
a few ms to tens of ms on the 2 mm grid, against about 1 ms for SGS's; it is redone for
every Picard iterate. A cycle costs about one matvec of the full operator, so ``gmg``
pays where SGS needs many iterations: on the paper box it ties with SGS at 2 mm and is
1.6-2.4x faster per Picard iteration at 1 mm (``python -m benchmarks preconditioners``).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse.linalg as spla

from .gauss_seidel import diagonal_from_weights, face_weights
from .multigrid_kernels import (assemble, line_factors, line_relax, prolong_add_kernel,
                                residual, restrict_sum)

#: the coarsest level has at most this many cells (solved by sparse LU)
COARSEST_CELLS = 512
#: the factor on a coarse face's summed fine weights along a coarsened axis (module
#: docstring; 1 is the plain Galerkin product)
COARSE_SCALE = 1.0


def _pair_sum(arr: np.ndarray, axis: int) -> np.ndarray:
    """Sum neighbouring pairs along ``axis`` (an odd length keeps its last entry)."""
    n = arr.shape[axis]
    if n % 2:
        pad = [(0, 0)] * arr.ndim
        pad[axis] = (0, 1)
        arr = np.pad(arr, pad)
    shape = arr.shape[:axis] + (arr.shape[axis] // 2, 2) + arr.shape[axis + 1:]
    return arr.reshape(shape).sum(axis=axis + 1)


def coarsen_axes(shape) -> tuple[bool, bool, bool]:
    """Which axes of a level of ``shape`` (nx, ny, nz) are coarsened: those of more than
    two cells."""
    return tuple(n > 2 for n in shape)


def coarse_level(react, weights, coarsened):
    """The next level's (reaction (3, ...), (wx, wy, wz)) from this level's; rules in
    the module docstring (the reaction is summed over the children, a coarse face's
    weight is the sum of its fine faces', times COARSE_SCALE where its own axis is
    coarsened)."""
    r = react
    for a in range(3):
        if coarsened[a]:
            r = _pair_sum(r, 1 + a)
    out = []
    for a, w in enumerate(weights):
        if coarsened[a]:
            n = w.shape[1 + a] - 1
            nc = (n + 1) // 2
            faces = [min(2 * i, n) for i in range(nc + 1)]
            w = COARSE_SCALE * np.take(w, faces, axis=1 + a)
        for b in range(3):
            if b != a and coarsened[b]:
                w = _pair_sum(w, 1 + b)
        out.append(np.ascontiguousarray(w))
    return np.ascontiguousarray(r), out


def restrict(fine: np.ndarray, coarsened) -> np.ndarray:
    """P^T: the sum over each coarse cell's children (numpy twin of
    :func:`.multigrid_kernels.restrict_sum`)."""
    for a in range(3):
        if coarsened[a]:
            fine = _pair_sum(fine, 1 + a)
    return fine


def prolong_add(x: np.ndarray, coarse: np.ndarray, coarsened) -> None:
    """``x += P coarse`` (each child gets its coarse cell's value; numpy twin of
    :func:`.multigrid_kernels.prolong_add_kernel`)."""
    c = coarse
    for a in range(3):
        if coarsened[a]:
            c = np.repeat(c, 2, axis=1 + a)
    x += c[:, :x.shape[1], :x.shape[2], :x.shape[3]]


class Level:
    """One level: the operator's diagonal and weights, and the smoother's work arrays."""

    def __init__(self, react, weights, wall_factor, periodic):
        self.react, self.weights = react, weights
        self.periodic = periodic
        self.shape = react.shape[1:]
        d = np.empty_like(react)
        diagonal_from_weights(np.zeros(self.shape), *weights, wall_factor, periodic, d)
        self.d = d + react
        self.snap = np.empty_like(react)
        self.res, self.x, self.rhs = (np.empty_like(react) for _ in range(3))
        self._work = {}

    def views(self, axis: str):
        """(wx, wy, wz, periodic, cp, ib, work) for lines along ``axis`` (``"z"``, or
        ``"y"`` on axis-swapped views); the line factors are computed on first use."""
        if axis not in self._work:
            nx, ny, nz = self.shape
            wx, wy, wz = self.weights
            if axis == "z":
                d, view = self.d, (wx, wy, wz, self.periodic)
                lines, length = nx * ny, nz
            else:
                d = self.d.swapaxes(2, 3)
                view = (wx.swapaxes(2, 3), wz.swapaxes(2, 3), wy.swapaxes(2, 3),
                        self.periodic[[0, 2, 1]])
                lines, length = nx * nz, ny
            cp, ib = np.empty(d.shape), np.empty(d.shape)
            line_factors(d, view[2], cp, ib)
            self._work[axis] = view + (cp, ib, np.empty((3 * lines, length)))
        return self._work[axis]

    def relax(self, x, r, axis: str, colours) -> None:
        """Line Gauss-Seidel passes of ``colours`` along ``axis`` on x (in place)."""
        wx, wy, wz, periodic, cp, ib, work = self.views(axis)
        xs, snaps, rs = (x, self.snap, r) if axis == "z" else (
            x.swapaxes(2, 3), self.snap.swapaxes(2, 3), r.swapaxes(2, 3))
        for colour in colours:
            np.copyto(self.snap, x)
            line_relax(colour, xs, snaps, rs, wx, wy, wz, periodic, cp, ib, work)


class Hierarchy:
    """The levels of one operator and the cycle (module docstring)."""

    def __init__(self, react, weights, wall_factor, periodic, axes="z", post=True,
                 coarsest=COARSEST_CELLS):
        self.axes, self.post = axes, post
        self.levels, self.coarsened = [], []
        periodic = np.asarray(periodic, dtype=np.bool_)
        while True:
            level = Level(react, weights, wall_factor, periodic)
            self.levels.append(level)
            coarsened = coarsen_axes(level.shape)
            if int(np.prod(level.shape)) <= coarsest or not any(coarsened):
                break
            self.coarsened.append(coarsened)
            react, weights = coarse_level(react, weights, coarsened)
        self.factors = [tuple(2 if c else 1 for c in co) for co in self.coarsened]
        last = self.levels[-1]
        self.coarse_lu = [spla.splu(m.tocsc()) for m in
                          assemble(last.d, *last.weights, last.periodic)]

    def _solve_coarsest(self, r):
        shape = r.shape[1:]
        return np.stack([lu.solve(r[c].ravel()).reshape(shape)
                         for c, lu in enumerate(self.coarse_lu)])

    def _cycle(self, lvl: int, r: np.ndarray) -> np.ndarray:
        if lvl == len(self.levels) - 1:
            return self._solve_coarsest(r)
        level, coarse = self.levels[lvl], self.levels[lvl + 1]
        f = self.factors[lvl]
        x = level.x
        x[...] = 0.0
        for axis in self.axes:
            level.relax(x, r, axis, (0, 1))
        residual(x, r, level.d, *level.weights, level.periodic, level.res)
        restrict_sum(level.res, *f, coarse.rhs)
        prolong_add_kernel(x, self._cycle(lvl + 1, coarse.rhs), *f)
        if self.post:
            for axis in self.axes[::-1]:
                level.relax(x, r, axis, (1, 0))
        return x

    def apply(self, r: np.ndarray) -> np.ndarray:
        """One cycle from zero for ``A x = r``, r (3, nx, ny, nz) (a new array)."""
        return self._cycle(0, np.ascontiguousarray(r)).copy()


def build_hierarchy(eps, faces, s, wall_factor, periodic, extra_diagonal=None, **kw):
    """The :class:`Hierarchy` of the compact operator of ``faces`` (Pa s) with
    ``s = dt / (rho_s dx^2)`` (3,), eps (nx, ny, nz) and the optional grad-div
    diagonal (3, nx, ny, nz); ``kw``: ``axes``, ``post``, ``coarsest`` (of
    :class:`Hierarchy`)."""
    weights = [np.ascontiguousarray(w) for w in face_weights(faces, s)]
    react = np.broadcast_to(eps, (3,) + eps.shape).astype(float)
    if extra_diagonal is not None:
        react = react + extra_diagonal
    return Hierarchy(np.ascontiguousarray(react), weights, wall_factor, periodic, **kw)
