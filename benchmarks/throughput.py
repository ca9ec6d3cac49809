"""Throughput of the evolution rate: cell updates per second (cells / s, reported in
Mcell/s) of the fused finite-volume kernel against the same rate composed from py-pde's
stock operators and against the memory-bandwidth bound of one pass over the state.

For the glycerin (Newtonian) and the powder material, on several grids of the device box
(the walls of ``glycerin-box`` / ``paper-box``: no-slip x and z-, moving y walls, free
surface z+), and for 1 and 2 numba threads:

* ``fused``: ``fv_kernel.evolution_rate(state, t, *PowderFlowPDE.kernel_args(grid))``,
  exactly the call of ``PowderFlowPDE.make_evolution_rate``.
* ``stock``: the same equations from py-pde's compiled operators
  (``grid.make_operator(..., backend="numba")``: ``gradient``, ``divergence``,
  ``vector_gradient``, ``vector_laplace``, ``tensor_divergence``) on the same grid and
  velocity boundary conditions (our py-pde BC classes), with the pointwise algebra in
  numpy. Newtonian: ``deps/dt = -div(eps v)``,
  ``dv/dt = -(v.grad)v + (-grad P + mu lap v + mu/3 grad div v) / (rho_s eps) + g``.
  Powder: ``dv/dt = -(v.grad)v - div T / (rho_s eps) + g`` with the cell-centred
  frictional stress ``T`` (spec section 2); eps, P, div v and T get a zero normal
  derivative at the walls (the made-up stress BC py-pde needs).
* ``bound``: ``64 bytes/cell`` (read 4 float64 fields, write 4) divided by the memory
  bandwidth measured in the same run, with the same thread count, by STREAM-like copy
  and triad loops (numba, ``prange``) on arrays of ``STREAM_BYTES`` each (far larger than
  the last-level cache). The larger of the copy and triad bandwidths is used, so the
  bound is the strictest one this machine shows; bytes count as in STREAM (no
  write-allocate traffic).

Timings: each implementation is called once untimed first (``compile_s`` = that first
call's time minus the median, i.e. numba compilation or cache loading), then fused and
stock are timed alternately, ``REPEATS`` batches each, every batch long enough to last
about ``BATCH_S`` s; the per-call time is the median over batches. Ratios are taken
from these side-by-side medians.

Where the fused kernel's time goes (``breakdown``, same protocol): the kernel
allocates a padded state, a cell-pressure array and three face-flux arrays on every call
(about 17 float64 per cell besides input and output); ``alloc_touch`` times a numba
function that allocates and writes arrays of the same sizes, ``face_fluxes_prealloc``
the face pass with preallocated face arrays, and the rest is the cell divergence pass.

Agreement (``agreement``): on a smooth field (sines, eps within 2 % of its mean) both
rates are compared on interior cells (two layers away from every non-periodic wall,
where the test field, which ignores the BCs, makes the ghost values differ at O(1)).
The relative max difference on a grid and on the grid refined twice must fall with
the observed order ``log2(diff_coarse / diff_fine)`` near 2: the two discretisations
differ by truncation error only.

Writes ``throughput.json`` and ``throughput.png`` into ``out_dir`` and prints a table.
"""

from __future__ import annotations

import math
import os
import statistics
import time
from pathlib import Path

import numba
import numpy as np
import pde
from pde.backends.numba.utils import numba_dict

from benchmarks._common import finish
from benchmarks.stepper_comparison import machine_info
from pde_powder.model.powder_pde import PYPDE_SIDE, SIDES, PowderFlowPDE, make_grid
from pde_powder.physics import fv_kernel as K
from pde_powder.physics.rheology import (
    frictional_viscosities_np,
    j2_invariant_np,
    pressure_newtonian_np,
    pressure_np,
)
from pde_powder.scene import load_scene

#: material -> built-in scene whose walls and material are used
CASES = {"glycerin": "glycerin-box", "powder": "paper-box"}
#: grids (cells): 5 k, 41 k and 326 k cells; tiny mode uses small ones
GRIDS = ([7, 56, 13], [14, 112, 26], [28, 224, 52])
#: tiny mode: a box with cubic 5 mm cells, because py-pde's scipy backend (used there to
#: skip the ~10 s numba compilation of every stock operator per grid) needs a uniform
#: discretisation
BOX_TINY = [0.03, 0.09, 0.04]
GRIDS_TINY = ([6, 18, 8], [12, 36, 16])
#: the coarse agreement grid (the fine one doubles every axis)
AGREEMENT_GRID = [12, 48, 16]
AGREEMENT_GRID_TINY = [12, 36, 16]
THREADS = (1, 2)
REPEATS, REPEATS_TINY = 7, 2
BATCH_S, BATCH_S_TINY = 0.2, 0.01
STREAM_BYTES, STREAM_BYTES_TINY = 256 * 2**20, 16 * 2**20
BYTES_PER_CELL = 64  # 4 fields read + 4 fields written, float64


# --------------------------------------------------------------------------- test states


#: powder material of the timings: the paper box's (viscosity capped at 100 Pa s)
POWDER_TIMED = 'material={kind="powder",mu_cap=100.0}'
#: powder material of the agreement check: no cap and a minimal shear rate of the order
#: of the test field's strain rates, so that the stress is a smooth function of the
#: field (the cap and a near-zero q put kinks into T, where the face-based and the
#: cell-centred stress differ by O(dx) and their divergences by O(1))
POWDER_SMOOTH = 'material={kind="powder",gdot_min=10.0}'


def make_case(material: str, cells, powder: str = POWDER_TIMED,
              box=None) -> tuple[PowderFlowPDE, object]:
    """(model, grid) of ``material`` on ``cells`` with the device walls (box size ``box``
    in m, default the device's)."""
    overrides = [f"grid.cells=[{','.join(str(int(n)) for n in cells)}]"]
    if box is not None:
        overrides.append(f"box.size=[{','.join(repr(float(b)) for b in box)}]")
    if material == "powder":
        overrides.append(powder)
    scene = load_scene(CASES[material], overrides)
    return PowderFlowPDE.from_scene(scene), make_grid(scene)


def smooth_state(material: str, grid) -> np.ndarray:
    """A smooth state (4, nx, ny, nz): eps near its mean (powder 0.57, glycerin 1.0,
    +-1 %), velocity components ~0.1 m/s of one sine period across the box."""
    x, y, z = (grid.cell_coords[..., a] / grid.axes_bounds[a][1] for a in range(3))
    tau = 2 * np.pi
    eps0 = 0.57 if material == "powder" else 1.0
    state = np.empty((4,) + grid.shape)
    state[0] = eps0 * (1 + 0.01 * np.sin(tau * x) * np.cos(tau * y) * np.sin(np.pi * z + 0.3))
    state[1] = 0.10 * np.sin(tau * y + 0.2) * np.cos(np.pi * z) * (1 + 0.3 * np.sin(tau * x))
    state[2] = 0.05 * np.sin(tau * x + 0.5) * np.sin(tau * z + 0.1)
    state[3] = 0.03 * np.cos(tau * y) * np.sin(tau * x + 0.7)
    return state


# --------------------------------------------------------------------------- the two rates


def make_fused_rate(model: PowderFlowPDE, grid):
    """rate(state_data, t) as PowderFlowPDE.make_evolution_rate calls the kernel."""
    args = model.kernel_args(grid)

    def rate(data, t):
        return K.evolution_rate(data, t, *args)

    return rate


_OPERATORS: dict = {}


def make_stock_rate(model: PowderFlowPDE, grid, backend: str = "numba"):
    """rate(state_data, t) composed from py-pde's stock operators of ``backend``
    ("numba": compiled, about 10 s of compilation per operator and grid; "scipy": sparse
    matrices, for the tiny smoke test); see the module docstring. The pointwise algebra
    is numpy."""
    vbc = {PYPDE_SIDE[s]: model.walls[s] for s in SIDES}
    sbc = {"derivative": 0}  # zero normal gradient: the fused kernel's eps ghost rule

    def op(name, bc):
        # both materials have the same walls: compile each operator once per grid
        key = (backend, name, grid.shape, repr(bc))
        if key not in _OPERATORS:
            _OPERATORS[key] = grid.make_operator(name, bc=bc, backend=backend)
        return _OPERATORS[key]

    grad_s = op("gradient", sbc)
    div_v = op("divergence", vbc)       # on v and on eps v (same ghost rule: v_n = 0)
    vgrad = op("vector_gradient", vbc)  # out[c, b] = d v_c / d x_b
    m, g = model.material, model.gravity[:, None, None, None]
    powder = m.kind == "powder"
    if powder:
        tdiv = op("tensor_divergence", {"derivative": 0})
        sin_phi = math.sin(math.radians(m.phi_deg))
        cap = m.mu_cap
    else:
        vlap = op("vector_laplace", vbc)

    def rate(data, t):
        args = numba_dict(t=float(t)) if backend == "numba" else {"t": float(t)}
        eps, v = data[0], data[1:]
        out = np.empty_like(data)
        out[0] = -div_v(eps * v, args=args)
        G = vgrad(v, args=args)
        adv = np.einsum("bijk,cbijk->cijk", v, G)
        divv = G[0, 0] + G[1, 1] + G[2, 2]
        if powder:
            P = pressure_np(eps, m.Fr, m.eps_min, m.eps_max, m.eta, m.p, m.delta)
            S = 0.5 * (G + G.transpose(1, 0, 2, 3, 4))  # D = -S; J2 is even in D
            j2 = j2_invariant_np(S[0, 0], S[1, 1], S[2, 2], S[0, 1], S[1, 2], S[0, 2])
            mu, kap = frictional_viscosities_np(P, j2, divv, sin_phi, m.gdot_min, cap)
            lam = kap - 2.0 / 3.0 * mu
            T = -2.0 * mu * S
            iso = P - lam * divv
            for a in range(3):
                T[a, a] += iso
            out[1:] = -adv - tdiv(T, args=args) / (m.rho_s * eps) + g
        else:
            P = pressure_newtonian_np(eps, m.rho_s, m.sound_speed, m.eps0)
            visc = m.mu * vlap(v, args=args) + (m.mu / 3.0) * grad_s(divv, args=args)
            out[1:] = -adv + (visc - grad_s(P, args=args)) / (m.rho_s * eps) + g
        return out

    return rate


# --------------------------------------------------------------------------- agreement


def interior_slices(grid, layers: int = 2):
    """Index tuple of the cells at least ``layers`` away from non-periodic walls."""
    return tuple(slice(None) if p else slice(layers, n - layers)
                 for n, p in zip(grid.shape, grid.periodic))


def rel_diff(material: str, cells, backend: str, box=None, t: float = 0.1) -> dict:
    """Max |fused - stock| / max |fused| over interior cells, for deps/dt and dv/dt."""
    model, grid = make_case(material, cells, POWDER_SMOOTH, box)
    data = smooth_state(material, grid)
    a = make_fused_rate(model, grid)(data, t)
    b = make_stock_rate(model, grid, backend)(data, t)
    # gravity is common to both rates and would mask differences in dv/dt
    g = model.gravity[:, None, None, None]
    a[1:] -= g
    b[1:] -= g
    sl = (slice(None),) + interior_slices(grid)
    a, b = a[sl], b[sl]
    out = {}
    for name, comps in (("deps_dt", slice(0, 1)), ("dv_dt", slice(1, 4))):
        scale = float(np.max(np.abs(a[comps])))
        out[name] = float(np.max(np.abs(a[comps] - b[comps]))) / scale
    return out


def agreement(material: str, tiny: bool, backend: str) -> dict:
    """Relative interior difference on a grid and its double, with the observed order."""
    coarse = AGREEMENT_GRID_TINY if tiny else AGREEMENT_GRID
    fine = [2 * n for n in coarse]
    box = BOX_TINY if tiny else None
    d0, d1 = rel_diff(material, coarse, backend, box), rel_diff(material, fine, backend, box)
    order = {k: math.log2(d0[k] / d1[k]) if d1[k] > 0 else math.inf for k in d0}
    return {"grid_coarse": coarse, "grid_fine": fine, "stock_backend": backend,
            "material": POWDER_SMOOTH if material == "powder" else "glycerin",
            "rel_diff_coarse": d0,
            "rel_diff_fine": d1, "observed_order": order,
            # second-order schemes: a difference that shrinks at least like dx^1.5
            "truncation_level": all(o > 1.5 for o in order.values())}


# --------------------------------------------------------------------------- timing


def timed_calls(fn, n: int) -> float:
    """Seconds per call of ``fn()`` over ``n`` calls."""
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n


def side_by_side(fns: dict, repeats: int, batch_s: float) -> dict:
    """{name: {"s": median s/call, "first_s", "compile_s", "samples"}}; calls each
    function once untimed (first_s), then alternates batches of the functions."""
    first, batch = {}, {}
    for name, fn in fns.items():
        t0 = time.perf_counter()
        fn()
        first[name] = time.perf_counter() - t0
        one = timed_calls(fn, 1)
        batch[name] = max(1, int(batch_s / max(one, 1e-7)))
    samples = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            samples[name].append(timed_calls(fn, batch[name]))
    out = {}
    for name in fns:
        med = statistics.median(samples[name])
        out[name] = {"s": med, "first_s": first[name], "compile_s": max(first[name] - med, 0.0),
                     "calls_per_batch": batch[name], "samples": samples[name]}
    return out


@numba.njit(parallel=True, cache=True)
def _stream_copy(a, b):
    for i in numba.prange(a.size):
        a[i] = b[i]


@numba.njit(parallel=True, cache=True)
def _stream_triad(a, b, c, s):
    for i in numba.prange(a.size):
        a[i] = b[i] + s * c[i]


def bandwidth(n_bytes: int, repeats: int) -> dict:
    """STREAM-like copy and triad bandwidth (bytes/s) on arrays of ``n_bytes`` each."""
    n = n_bytes // 8
    a, b, c = np.zeros(n), np.ones(n), np.full(n, 2.0)  # written: pages are mapped
    res = side_by_side({"copy": lambda: _stream_copy(a, b),
                        "triad": lambda: _stream_triad(a, b, c, 3.0)}, repeats, 0.0)
    copy_bw = 16 * n / res["copy"]["s"]
    triad_bw = 24 * n / res["triad"]["s"]
    return {"array_bytes": n_bytes, "copy_Bps": copy_bw, "triad_Bps": triad_bw,
            "bound_Bps": max(copy_bw, triad_bw)}


@numba.njit(cache=True)
def _alloc_touch(n0, n1, n2):
    """Allocate (and write) the temporaries evolution_rate allocates per call."""
    pad = np.zeros((4, n0 + 2, n1 + 2, n2 + 2))
    pc = np.zeros((n0 + 2) * (n1 + 2) * (n2 + 2))
    fx = np.zeros((4, n0 + 1, n1, n2))
    fy = np.zeros((4, n0, n1 + 1, n2))
    fz = np.zeros((4, n0, n1, n2 + 1))
    out = np.zeros((4, n0, n1, n2))
    return pad[0, 0, 0, 0] + pc[0] + fx[0, 0, 0, 0] + fy[0, 0, 0, 0] + fz[0, 0, 0, 0] + out[0, 0, 0, 0]


def bench_grid(material: str, cells, repeats: int, batch_s: float, bound_Bps: float,
               backend: str = "numba", box=None) -> dict:
    """Fused vs stock vs bound (and the fused breakdown) on one grid, current threads."""
    model, grid = make_case(material, cells, box=box)
    data = smooth_state(material, grid)
    fused, stock = make_fused_rate(model, grid), make_stock_rate(model, grid, backend)
    dx, gravity, mat, kind, par = model.kernel_args(grid)
    n0, n1, n2 = grid.shape
    fx = np.empty((4, n0 + 1, n1, n2))
    fy = np.empty((4, n0, n1 + 1, n2))
    fz = np.empty((4, n0, n1, n2 + 1))
    t = 0.1
    res = side_by_side({
        "fused": lambda: fused(data, t),
        "stock": lambda: stock(data, t),
        "face_fluxes_prealloc": lambda: K.face_fluxes(data, t, dx, mat, kind, par, fx, fy, fz),
        "alloc_touch": lambda: _alloc_touch(n0, n1, n2),
    }, repeats, batch_s)
    n = grid.num_cells
    bound_s = BYTES_PER_CELL * n / bound_Bps
    out = {"cells": list(cells), "n_cells": n}
    for name, r in res.items():
        out[name] = {**r, "Mcells_per_s": n / r["s"] / 1e6}
    out["bound"] = {"s": bound_s, "Mcells_per_s": n / bound_s / 1e6}
    out["fused_fraction_of_bound"] = bound_s / res["fused"]["s"]
    out["fused_over_stock_speed"] = res["stock"]["s"] / res["fused"]["s"]
    out["fused_share"] = {
        "face_fluxes_prealloc": res["face_fluxes_prealloc"]["s"] / res["fused"]["s"],
        "alloc_touch": res["alloc_touch"]["s"] / res["fused"]["s"],
    }
    return out


# --------------------------------------------------------------------------- output


def print_table(results: dict) -> None:
    head = (f"{'material':<9} {'thr':>3} {'cells':>8} {'fused':>8} {'stock':>8} {'bound':>8} "
            f"{'f/bound':>8} {'f/stock':>8} {'alloc%':>7}  (Mcell/s)")
    print(head)
    print("-" * len(head))
    for th, per in results["threads"].items():
        for mat, rows in per["materials"].items():
            for r in rows:
                print(f"{mat:<9} {th:>3} {r['n_cells']:>8} {r['fused']['Mcells_per_s']:8.2f} "
                      f"{r['stock']['Mcells_per_s']:8.2f} {r['bound']['Mcells_per_s']:8.1f} "
                      f"{r['fused_fraction_of_bound']:8.3f} {r['fused_over_stock_speed']:8.2f} "
                      f"{100 * r['fused_share']['alloc_touch']:6.1f}%")
        bw = per["bandwidth"]
        print(f"  {th} thread(s): copy {bw['copy_Bps'] / 1e9:.2f} GB/s, "
              f"triad {bw['triad_Bps'] / 1e9:.2f} GB/s")
    for mat, a in results["agreement"].items():
        print(f"  agreement {mat}: rel diff {a['rel_diff_coarse']} -> {a['rel_diff_fine']}, "
              f"order {a['observed_order']}, truncation level: {a['truncation_level']}")
    print(f"  goal (fused within 2x of the bound, ahead of stock) met: {results['goal']['met']}")


def plot(results: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mats = list(CASES)
    fig, axes = plt.subplots(1, len(mats), figsize=(5.5 * len(mats), 4.2), squeeze=False)
    styles = {"fused": "o-", "stock": "s--", "bound": "k:"}
    for ax, mat in zip(axes[0], mats):
        for th, per in results["threads"].items():
            rows = per["materials"][mat]
            n = [r["n_cells"] for r in rows]
            for key, st in styles.items():
                ax.loglog(n, [r[key]["Mcells_per_s"] for r in rows], st,
                          alpha=1.0 if th == "1" else 0.55, label=f"{key}, {th} thr")
        ax.set_xlabel("cells")
        ax.set_ylabel("Mcell updates / s")
        ax.set_title(f"{mat}: evolution-rate throughput")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
    fig.suptitle("fused kernel vs py-pde stock operators vs memory-bandwidth bound"
                 + (" [tiny]" if results["tiny"] else ""))
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def run(tiny: bool = False, out_dir="benchmarks/results") -> dict:
    """Run the benchmark; returns the results dict that is also written as JSON."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    load0 = list(os.getloadavg())
    grids = GRIDS_TINY if tiny else GRIDS
    repeats = REPEATS_TINY if tiny else REPEATS
    batch_s = BATCH_S_TINY if tiny else BATCH_S
    threads = [n for n in THREADS if n <= numba.config.NUMBA_NUM_THREADS]
    backend = "scipy" if tiny else "numba"
    box = BOX_TINY if tiny else None
    results = {"benchmark": "throughput", "tiny": bool(tiny), "machine": machine_info(),
               "settings": {"grids": [list(g) for g in grids], "repeats": repeats,
                            "batch_s": batch_s, "bytes_per_cell_bound": BYTES_PER_CELL,
                            "threads": threads, "stock_backend": backend,
                            "box_size": box,
                            "pypde_numba_config": dict(pde.config["backend.numba"]),
                            "threads_skipped": [n for n in THREADS if n not in threads],
                            "numba_num_threads": numba.config.NUMBA_NUM_THREADS,
                            "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY"), "openblas_threads": os.environ.get("OPENBLAS_NUM_THREADS")},
               "agreement": {mat: agreement(mat, tiny, backend) for mat in CASES},
               "threads": {}}
    before = numba.get_num_threads()
    try:
        for th in threads:
            numba.set_num_threads(th)
            bw = bandwidth(STREAM_BYTES_TINY if tiny else STREAM_BYTES, repeats)
            per = {"bandwidth": bw, "materials": {}}
            for mat in CASES:
                per["materials"][mat] = [bench_grid(mat, g, repeats, batch_s, bw["bound_Bps"],
                                                    backend, box) for g in grids]
            results["threads"][str(th)] = per
    finally:
        numba.set_num_threads(before)
    results["threading_layer"] = numba.threading_layer()
    rows = [r for per in results["threads"].values() for rs in per["materials"].values()
            for r in rs]
    # the goal is about grids of real size: judge it on the largest grid
    big = [r for r in rows if r["n_cells"] == max(x["n_cells"] for x in rows)]
    results["goal"] = {
        "statement": "fused kernel within 2x of the bandwidth bound, well ahead of stock",
        "judged_on_cells": big[0]["n_cells"],
        "min_fraction_of_bound": min(r["fused_fraction_of_bound"] for r in big),
        "max_fraction_of_bound": max(r["fused_fraction_of_bound"] for r in big),
        "min_fused_over_stock": min(r["fused_over_stock_speed"] for r in big),
        "met": all(r["fused_fraction_of_bound"] >= 0.5 and r["fused_over_stock_speed"] > 1.0
                   for r in big),
    }
    return finish("throughput", results, out_dir, plot, print_table, t0=t0, load0=load0)
