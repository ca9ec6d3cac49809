"""Flop and byte counts of the fused evolution rate, for :mod:`benchmarks.roofline`.

Counted: :class:`Counted`, an ndarray subclass whose ``__array_ufunc__`` adds the elements
of every float ufunc call (``reduce``: input minus output elements) to a counter by
category: ``addmul`` (add, subtract, multiply, negative, square), ``div``, ``sqrt``,
``cmp`` (maximum, minimum, comparisons) and ``pow`` (power, exp, log, sin, cos: tens of
flops each in libm, kept apart and out of ``flops``); ``np.where`` counts as ``select``,
not a flop; integer and boolean arithmetic is not counted. :func:`counting` lets the
twin's modules see a numpy whose creation functions (pad, empty, asarray, ...) return
``Counted`` arrays, so no intermediate escapes. ``flops = addmul + div + sqrt + cmp``.

By hand: :data:`KERNEL_OPS`, the operations of the compiled loops of
:mod:`pde_powder.physics.fv_reduced` per face (``_faces_along`` with
:mod:`~pde_powder.physics.face_stencil` and the laws of
:mod:`~pde_powder.physics.materials` and :mod:`~pde_powder.physics.rheology`), per padded
cell (``cell_pressure``) and per cell (the divergence pass), loop invariants
(``0.25 / dx``, ``sin^2 phi``, ``rho_s c^2``) and the ghost fills (boundary only) left out.
:data:`TWIN_EXTRAS_PER_FACE` is what the numpy twin computes on top of that.

Bytes: :func:`structural_bytes`, the traffic the kernel's arrays imply (from their
shapes in ``fv_reduced.evolution_rate`` / ``face_fluxes``).
"""

from __future__ import annotations

import collections
import contextlib

import numpy as np

from pde_powder.physics import fv_kernel, materials, rheology, wall_rules, waveforms

FLOP_KINDS = ("addmul", "div", "sqrt", "cmp")

# ------------------------------------------------------------------ counted numpy twin
_COUNTS: collections.Counter = collections.Counter()
_CATEGORY = {**dict.fromkeys(("add", "subtract", "multiply", "negative", "positive",
                              "square"), "addmul"),
             **dict.fromkeys(("divide", "true_divide", "reciprocal"), "div"),
             "sqrt": "sqrt",
             **dict.fromkeys(("maximum", "minimum", "fmax", "fmin", "greater", "less",
                              "greater_equal", "less_equal", "equal", "not_equal",
                              "absolute"), "cmp"),
             **dict.fromkeys(("power", "float_power", "exp", "log", "sin", "cos"), "pow")}


def _is_float(x) -> bool:
    return np.asarray(x).dtype.kind in "fc"


class Counted(np.ndarray):
    """ndarray that adds the elements of every float ufunc call to ``_COUNTS``."""

    def __array_ufunc__(self, ufunc, method, *inputs, **kwargs):
        raw = [x.view(np.ndarray) if isinstance(x, Counted) else x for x in inputs]
        if "out" in kwargs:
            kwargs["out"] = tuple(o.view(np.ndarray) if isinstance(o, Counted) else o
                                  for o in kwargs["out"])
        result = getattr(ufunc, method)(*raw, **kwargs)
        if any(_is_float(x) for x in raw):
            if method == "__call__":
                n = np.broadcast(*[np.asarray(x) for x in raw]).size
            elif method == "reduce":
                n = np.asarray(raw[0]).size - np.asarray(result).size
            else:
                n = np.asarray(raw[0]).size
            _COUNTS[_CATEGORY.get(ufunc.__name__, "other:" + ufunc.__name__)] += n
        if isinstance(result, tuple):
            return tuple(_wrap(r) for r in result)
        return _wrap(result)

    def __array_function__(self, func, types, args, kwargs):
        if func is np.where and len(args) == 3:
            _COUNTS["select"] += np.broadcast(*[np.asarray(a) for a in args]).size
        result = super().__array_function__(func, types, args, kwargs)
        if isinstance(result, (tuple, list)):
            return type(result)(_wrap(r) for r in result)
        return _wrap(result)  # np.where and other C functions return plain arrays


def _wrap(x):
    return x.view(Counted) if isinstance(x, np.ndarray) and not isinstance(x, Counted) else x


class _CountingNumpy:
    """numpy with the array-creating functions returning :class:`Counted` arrays."""

    def __getattr__(self, name):
        attr = getattr(np, name)
        if name in ("pad", "empty", "zeros", "ones", "full", "empty_like", "zeros_like",
                    "ones_like", "full_like", "stack", "clip"):
            return lambda *a, **k: _wrap(attr(*a, **k))
        if name == "asarray":
            return lambda a, *r, **k: _wrap(np.asanyarray(a, *r, **k))
        if name == "broadcast_arrays":
            return lambda *a, **k: [_wrap(x) for x in attr(*a, **k)]
        return attr


@contextlib.contextmanager
def counting():
    """Within: the twin's modules use :class:`_CountingNumpy`; yields the counter."""
    mods = (fv_kernel, materials, rheology, wall_rules, waveforms)
    saved = [m.np for m in mods]
    _COUNTS.clear()
    try:
        for m in mods:
            m.np = _CountingNumpy()
        yield _COUNTS
    finally:
        for m, s in zip(mods, saved):
            m.np = s


def count_ops(fn, *arrays, **kwargs) -> dict:
    """Counts (by category, plus ``flops``) of ``fn(*arrays, **kwargs)`` with the array
    arguments wrapped as :class:`Counted` (scalars and codes pass unchanged)."""
    with counting() as c:
        fn(*[_wrap(a) for a in arrays], **kwargs)
        out = dict(c)
    out["flops"] = sum(out.get(k, 0) for k in FLOP_KINDS)
    return out


# ------------------------------------------------------------------ kernel, by hand
#: per face of ``_faces_along`` / per padded cell / per cell: operation counts of the
#: compiled source (``addmul``, ``div``, ``sqrt``, ``cmp``, ``pow``), loop invariants out
KERNEL_OPS = {
    "face": {
        "normal_derivative x3: (vR - vL) * inv_d": {"addmul": 6},
        "tangential_derivative x6: 0.25 inv_d (4 values)": {"addmul": 24},
        "divv, p_f": {"addmul": 4},
        "eps_f, u_n, m = eps_f u_n": {"addmul": 5},
        "lam = kap - 2/3 mu": {"addmul": 2},
        "shear_flux x3, + p_f - lam divv": {"addmul": 12},
        "advection x3: rho_s m 0.5 (vL + vR) + t": {"addmul": 15},
    },
    "face_powder": {
        "sym off-diagonals x3": {"addmul": 6},
        "j2_invariant": {"addmul": 14, "div": 1},
        "q = sqrt(4 s2 J2 + divv^2 + g^2), floor": {"addmul": 4, "sqrt": 1, "cmp": 1},
        "mu = P s2 / q, kap = P / q": {"addmul": 1, "div": 2},
    },
    "face_cap_test": {"mu > mu_cap (mu_cap > 0)": {"cmp": 1}},
    "face_capped": {"kap (mu_cap / mu)": {"addmul": 1, "div": 1}},
    "padded_cell": {"newtonian pressure rho c^2 (eps/eps0 - 1)": {"addmul": 2, "div": 1}},
    "padded_cell_powder": {
        "powder pressure Fr x^eta / max(y, delta)^p": {"addmul": 3, "div": 1, "cmp": 2,
                                                        "pow": 2}},
    "cell": {"flux differences x4 rows": {"addmul": 36},
             "dv/dt = (r / rho_s - v r0) / eps x3": {"addmul": 9, "div": 3}},
    "cell_gravity": {"+ g x3 (a variant without gravity drops it)": {"addmul": 3}},
}
#: what the twin computes per face on top of the kernel (flops): all nine entries of
#: sym(grad v) (18, the kernel 6 for powder, 0 for Newtonian), ``+ 0.0`` on the two
#: off-diagonal stress rows (2), J2 from the mean of the diagonal (3), and the capped
#: branch on every face (2)
TWIN_EXTRAS_PER_FACE = {"newtonian": 20, "powder": 17, "powder_capped": 19}


def grid_counts(cells) -> dict:
    """Cells, faces (all three axes) and padded cells of a grid (nx, ny, nz)."""
    n0, n1, n2 = (int(c) for c in cells)
    return {"cells": n0 * n1 * n2,
            "faces": (n0 + 1) * n1 * n2 + n0 * (n1 + 1) * n2 + n0 * n1 * (n2 + 1),
            "padded": (n0 + 2) * (n1 + 2) * (n2 + 2)}


def _sum_ops(*groups) -> collections.Counter:
    c = collections.Counter()
    for g in groups:
        for ops in g.values():
            c.update(ops)
    return c


def kernel_ops(cells, powder: bool, cap: bool = False, capped_faces: int = 0,
               gravity: bool = True) -> dict:
    """Operation counts of one kernel call by hand (:data:`KERNEL_OPS`); ``cap``: a
    mu_cap is set, ``capped_faces`` faces take its branch; ``gravity``: the variant adds
    g (the twin always does)."""
    g = grid_counts(cells)
    k = KERNEL_OPS
    groups = [k["face"]] + ([k["face_powder"]] if powder else []) + \
        ([k["face_cap_test"]] if powder and cap else [])
    face = _sum_ops(*groups)
    pad = _sum_ops(k["padded_cell_powder"] if powder else k["padded_cell"])
    out = collections.Counter()
    for ops, n in ((face, g["faces"]), (pad, g["padded"]), (_sum_ops(k["cell"], *([k["cell_gravity"]] if gravity else [])), g["cells"]),
                   (_sum_ops(k["face_capped"]), capped_faces)):
        for key, v in ops.items():
            out[key] += v * n
    out = dict(out)
    out["flops"] = sum(out.get(kind, 0) for kind in FLOP_KINDS)
    return out


def structural_bytes(cells) -> dict:
    """Bytes one call moves through the kernel's arrays (float64), by array."""
    g = grid_counts(cells)
    n, p, f = g["cells"], g["padded"], g["faces"]
    parts = {"state read into the padded copy": 32 * n, "padded state written": 32 * p,
             "cell pressure: eps read, P written": 16 * p,
             "face passes: padded state and P read, 3 axes": 3 * 40 * p,
             "fluxes written (4 rows)": 32 * f, "fluxes read (4 rows)": 32 * f,
             "cell pass: state read, rate written": 64 * n}
    return {"parts": parts, "total": sum(parts.values()), "per_cell": sum(parts.values()) / n}
