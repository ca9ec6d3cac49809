"""The fused evolution rate on a roofline: flops and bytes per cell, the machine's two
ceilings measured in the same run, and the fraction of each that the kernel reaches.

``python -m benchmarks roofline [--tiny]``

Flops per cell, two independent counts (:mod:`benchmarks._roofline_counts` says how):
``twin``, counted by running :func:`pde_powder.physics.fv_kernel.evolution_rate_np` on
arrays that count their float ufunc calls element by element, and ``kernel``, counted by
hand in the compiled source (:data:`~benchmarks._roofline_counts.KERNEL_OPS`). The twin
does the same arithmetic plus a few known extras per face; ``cross_check`` compares
``kernel + extras * faces`` with the twin's count on the same grid (the residue: the
ghost fills, left out of the hand count). ``flops = addmul + div + sqrt + cmp``, each 1;
``pow`` (tens of flops in libm) is reported apart. ``kernel_per_interior_cell``: the
large-grid limit (3 faces and 1 padded cell per cell).

Bytes per cell: ``compulsory`` 64 (state read, rate written once, float64) and
``structural``, the traffic the kernel's arrays imply
(:func:`~benchmarks._roofline_counts.structural_bytes`: state copied into the padded
array, cell pressures written and read, every face pass reading the padded state and
pressures once, flux arrays (4 rows) written and read, state read and rate written by the
cell pass; no write-allocate, as in STREAM).

Ceilings, each the median of ``REPEATS``: memory bandwidth from
:func:`benchmarks.throughput.bandwidth` (STREAM copy and triad, the larger), and the
double-precision flop rate of :func:`_peak_plain` / :func:`_peak_fma`: 512 independent
lanes in L1, eight dependent ``a = a x + y`` per load, numba ``fastmath`` off
(``vmulpd`` + ``vaddpd``) and on (contracted to ``vfmadd``); 1 and 2 threads.
``fraction_of_scalar_roof``: against a quarter of the fastmath-off rate, the roof of a
loop that uses one of the four AVX2 lanes and no FMA (derived, not measured).

Achieved: the scene-specialised rate (``PowderFlowPDE.compiled_rate``, what a run calls)
of glycerin-box and paper-box (powder with and without ``mu_cap``) on ``GRIDS``, timed
as :func:`benchmarks.throughput.side_by_side` does (``compile_s`` apart), in batches
alternating with the four ceiling loops (``alongside``: the ceilings of the same minutes,
which the fractions use; ``ceilings`` holds those measured once per thread count at the
start). Per point: arithmetic intensity for both byte counts, GFLOP/s, GB/s, their
fractions of the ceilings and the roofline bound ``min(peak, AI * bandwidth)``. ``vectorisation`` counts
packed (``ymm``) against scalar (``sd``) arithmetic in the assembly of the face loop
(``_faces_along`` of the variant, recompiled uncached for the purpose: ``compile_s``).

The machine is shared with other jobs (``load_avg_start``/``_end``): absolute numbers are
noisy, ratios within one run are what counts. Writes ``roofline.json`` and ``roofline.png``.
"""

from __future__ import annotations

import os
import re
import statistics
import time
from pathlib import Path

import numba
import numpy as np

from benchmarks._common import finish
from benchmarks.stepper_comparison import machine_info
from benchmarks.throughput import (BOX_TINY, STREAM_BYTES, STREAM_BYTES_TINY, _stream_copy,
                                   _stream_triad, bandwidth, make_case, side_by_side,
                                   smooth_state)
from benchmarks._roofline_counts import (FLOP_KINDS, KERNEL_OPS, TWIN_EXTRAS_PER_FACE,
                                         _sum_ops, count_ops, grid_counts, kernel_ops,
                                         structural_bytes)
from pde_powder.physics import fv_kernel, rate_variants

GRIDS, GRIDS_TINY = ([14, 112, 26], [28, 224, 52]), ([6, 18, 8],)
#: grid of the per-cell flop count (boundary faces and ghosts under 2 % of the total)
COUNT_GRID, COUNT_GRID_TINY = [48, 192, 48], [6, 18, 8]
THREADS = (1, 2)
REPEATS, REPEATS_TINY = 7, 2
BATCH_S, BATCH_S_TINY = 0.2, 0.01
PEAK_REPS, PEAK_REPS_TINY = 20000, 200
PEAK_LANES = 512
#: case -> (material, powder override of the scene)
CASES = {"glycerin": ("glycerin", None),
         "powder, mu_cap 100": ("powder", 'material={kind="powder",mu_cap=100.0}'),
         "powder, no cap": ("powder", 'material={kind="powder"}')}


def flop_counts(case: str, cells, box=None) -> dict:
    """Twin and hand counts of ``case`` on ``cells``, per cell, with the cross-check."""
    material, override = CASES[case]
    model, grid = make_case(material, cells, override, box)
    data, args = smooth_state(material, grid), model.kernel_args(grid)
    twin = count_ops(fv_kernel.evolution_rate_np, data, 0.1, *args)
    powder = material == "powder"
    cap = powder and model.mat[fv_kernel.MAT_MU_CAP] > 0
    capped = 0
    if cap:
        dx, _, mat, bc_kind, bc_par = args
        capped = int(sum(np.count_nonzero(mu > mat[fv_kernel.MAT_MU_CAP]) for mu, _ in
                         fv_kernel.face_viscosities_np(data, 0.1, dx, mat, bc_kind, bc_par)))
    gravity = bool(np.any(model.gravity != 0.0))
    hand = kernel_ops(cells, powder, cap, capped, gravity)
    g = grid_counts(cells)
    key = "newtonian" if not powder else ("powder_capped" if cap else "powder")
    expected = (hand["flops"] - 2 * capped + TWIN_EXTRAS_PER_FACE[key] * g["faces"]
                + (0 if gravity else 3 * g["cells"]))
    # per interior cell in the limit of a large grid: 3 faces and 1 padded cell per cell
    limit = {k: 3 * v for k, v in _sum_ops(*[KERNEL_OPS[n] for n in
                                             ("face",) + (("face_powder",) if powder else ())
                                             + (("face_cap_test",) if cap else ())]).items()}
    for name in ("padded_cell_powder" if powder else "padded_cell", "cell") + \
            (("cell_gravity",) if gravity else ()):
        for k, v in _sum_ops(KERNEL_OPS[name]).items():
            limit[k] = limit.get(k, 0) + v
    limit["flops"] = sum(limit.get(k, 0) for k in FLOP_KINDS)
    return {"cells": list(cells), **g, "capped_faces": capped, "twin": twin, "kernel": hand,
            "kernel_per_interior_cell": limit,
            "twin_flops_per_cell": twin["flops"] / g["cells"],
            "kernel_flops_per_cell": hand["flops"] / g["cells"],
            "kernel_pow_per_cell": hand.get("pow", 0) / g["cells"],
            "cross_check": {"expected_twin_flops": expected,
                            "rel_diff": twin["flops"] / expected - 1.0,
                            "pow_equal": twin.get("pow", 0) == hand.get("pow", 0)}}


# ------------------------------------------------------------------ ceilings
@numba.njit(fastmath=False, parallel=True, cache=True)
def _peak_plain(reps, x, y, acc):
    """Independent lanes (rows of ``acc``: one per thread), 8 ``a x + y`` per load."""
    for t in numba.prange(acc.shape[0]):
        row = acc[t]
        for _ in range(reps):
            for k in range(row.size):
                a = row[k]
                a = a * x + y
                a = a * x + y
                a = a * x + y
                a = a * x + y
                a = a * x + y
                a = a * x + y
                a = a * x + y
                a = a * x + y
                row[k] = a


@numba.njit(fastmath=True, parallel=True, cache=True)
def _peak_fma(reps, x, y, acc):
    """:func:`_peak_plain` with fastmath: mul and add contract to FMA."""
    for t in numba.prange(acc.shape[0]):
        row = acc[t]
        for _ in range(reps):
            for k in range(row.size):
                a = row[k]
                a = a * x + y
                a = a * x + y
                a = a * x + y
                a = a * x + y
                a = a * x + y
                a = a * x + y
                a = a * x + y
                a = a * x + y
                row[k] = a


_peak_kernel = {False: _peak_plain, True: _peak_fma}


def peak_flops(threads: int, reps: int, repeats: int) -> dict:
    """Flop rate (flop/s) of :func:`_peak_kernel`, fastmath off and on, ``threads`` rows."""
    out = {}
    for fm, fn in _peak_kernel.items():
        acc = np.ones((threads, PEAK_LANES))
        t0 = time.perf_counter()
        fn(1, 0.999, 1e-3, acc)
        first = time.perf_counter() - t0
        samples = []
        for _ in range(repeats):
            acc[:] = 1.0
            t0 = time.perf_counter()
            fn(reps, 0.999, 1e-3, acc)
            samples.append(time.perf_counter() - t0)
        med = statistics.median(samples)
        out["fastmath_on" if fm else "fastmath_off"] = {
            "flops_per_s": 16 * PEAK_LANES * reps * threads / med, "s": med,
            "first_call_s": first, "samples": samples}
    out["peak_flops_per_s"] = max(v["flops_per_s"] for v in out.values())
    return out


def asm_census(module, cells, mat, bc_kind, dx) -> dict:
    """Packed-ymm against scalar arithmetic instructions in the assembly of the face loop
    ``module._faces_along`` of a variant, from an uncached copy compiled here for the
    arguments ``face_fluxes`` passes on a grid ``cells`` (numba gives no assembly for code
    loaded from its cache, and a cached rate leaves the loop's own dispatcher empty)."""
    t0 = time.perf_counter()
    n0, n1, n2 = (int(c) for c in cells)
    fn = module._faces_along
    try:
        options = {k: v for k, v in fn.targetoptions.items() if k not in ("cache", "nopython")}
        fresh = numba.njit(**options)(fn.py_func)
        flat = np.zeros((4, (n0 + 2) * (n1 + 2) * (n2 + 2)))
        fresh(0, flat, np.zeros(flat.shape[1]), (n0, n1, n2), 1.0 / dx, mat, bc_kind,
              np.empty((4, n0 + 1, n1, n2)), np.empty((3, 0, 0, 0)))
        asm = "\n".join(fresh.inspect_asm(sig) for sig in fresh.signatures)
    except Exception as exc:  # noqa: BLE001 (the census is a diagnostic)
        return {"available": False, "reason": repr(exc)}
    pats = {"packed_ymm_arith": r"\tv(add|sub|mul|div|sqrt|fmadd\w*|max|min)pd\s[^\n]*%ymm",
            "scalar_arith": r"\tv(add|sub|mul|div|sqrt|fmadd\w*|max|min)sd\s",
            "vfmadd": r"\tvfmadd", "vdivsd": r"\tvdivsd", "vdivpd": r"\tvdivpd",
            "vsqrtsd": r"\tvsqrtsd", "vsqrtpd": r"\tvsqrtpd", "calls": r"\tcall"}
    return {"available": True, "lines": asm.count("\n"),
            "compile_s": time.perf_counter() - t0,
            **{k: len(re.findall(p, asm)) for k, p in pats.items()}}


# ------------------------------------------------------------------ achieved
def ceiling_calls(threads: int, stream_bytes: int, reps: int) -> tuple[dict, dict]:
    """({name: call}, {name: work per call}) of the ceiling loops (flops for the peak
    kernels, bytes for STREAM copy and triad), to time alongside a rate."""
    n = stream_bytes // 8
    a, b, c = np.zeros(n), np.ones(n), np.full(n, 2.0)
    acc = {fm: np.ones((threads, PEAK_LANES)) for fm in (False, True)}
    calls = {"peak_fma": lambda: _peak_fma(reps, 0.999, 1e-3, acc[True]),
             "peak_plain": lambda: _peak_plain(reps, 0.999, 1e-3, acc[False]),
             "copy": lambda: _stream_copy(a, b), "triad": lambda: _stream_triad(a, b, c, 3.0)}
    work = {"peak_fma": 16 * PEAK_LANES * reps * threads,
            "peak_plain": 16 * PEAK_LANES * reps * threads, "copy": 16 * n, "triad": 24 * n}
    return calls, work


def time_case(case: str, cells, repeats: int, batch_s: float, ceilings, box=None) -> dict:
    """s/call of the scene-specialised rate of ``case`` on ``cells`` (current threads),
    in alternating batches with the ceiling loops ``ceilings`` (:func:`ceiling_calls`),
    so that both see the same machine load; returns the ceilings of these batches too."""
    material, override = CASES[case]
    model, grid = make_case(material, cells, override, box)
    data, args = smooth_state(material, grid), model.kernel_args(grid)
    rate = model.compiled_rate(grid)
    calls, work = ceilings
    res = side_by_side({"rate": lambda: rate(data, 0.1, *args), **calls}, repeats, batch_s)
    terms = model.rate_terms(grid)[0]
    rates = {k: work[k] / res[k]["s"] for k in calls}
    r = res["rate"]
    return {"variant": terms.key, "s": r["s"], "compile_s": r["compile_s"],
            "first_s": r["first_s"], "samples": r["samples"],
            "alongside": {"peak_flops_per_s": max(rates["peak_fma"], rates["peak_plain"]),
                          "plain_flops_per_s": rates["peak_plain"],
                          "bound_Bps": max(rates["copy"], rates["triad"]), **rates},
            "module": rate_variants.variant_module(terms),
            "codes": (model.mat, args[3], args[0])}


def place(point: dict, flops: float, bytes_: dict, peak: float, bw: float,
          scalar_roof: float = 0.0) -> dict:
    """Roofline numbers of one timed call: ``flops`` per call, bytes by count."""
    s = point["s"]
    out = {"gflops_per_s": flops / s / 1e9, "fraction_of_peak": flops / s / peak,
           # one of the four AVX2 lanes, mul and add apart: the roof of a scalar loop
           "fraction_of_scalar_roof": flops / s / (scalar_roof or np.nan)}
    for name, nbytes in bytes_.items():
        ai = flops / nbytes
        bound = min(peak, ai * bw)
        out[name] = {"bytes": nbytes, "ai_flop_per_byte": ai, "gb_per_s": nbytes / s / 1e9,
                     "fraction_of_bandwidth": nbytes / s / bw,
                     "roofline_bound_gflops": bound / 1e9,
                     "fraction_of_roofline": flops / s / bound,
                     "binding_ceiling": "bandwidth" if ai * bw < peak else "peak flops",
                     "ridge_ai": peak / bw}
    return out


# ------------------------------------------------------------------ output
def print_table(r: dict) -> None:
    head = (f"{'case':<20}{'thr':>4}{'cells':>8}{'ms':>8}{'flop/c':>8}{'B/c c|s':>10}"
            f"{'AI c|s':>11}{'GF/s':>7}{'GB/s s':>8}{'%peak':>7}{'%bw s':>7}  bound")
    print(head)
    print("-" * len(head))
    for p in r["points"]:
        c, s = p["compulsory"], p["structural"]
        print(f"{p['case']:<20}{p['threads']:>4}{p['n_cells']:>8}{1e3 * p['s']:8.2f}"
              f"{p['flops_per_cell']:8.0f}{64:>6}|{p['structural_bytes_per_cell']:<4.0f}"
              f"{c['ai_flop_per_byte']:5.1f}|{s['ai_flop_per_byte']:<5.2f}"
              f"{p['gflops_per_s']:7.2f}{s['gb_per_s']:8.2f}{100 * p['fraction_of_peak']:6.1f}%"
              f"{100 * s['fraction_of_bandwidth']:6.1f}%  {s['binding_ceiling']}")
    for th, c in r["ceilings"].items():
        print(f"  {th} thr: peak {c['peak']['peak_flops_per_s'] / 1e9:.1f} GFLOP/s "
              f"(fastmath off {c['peak']['fastmath_off']['flops_per_s'] / 1e9:.1f}), "
              f"bandwidth {c['bandwidth']['bound_Bps'] / 1e9:.2f} GB/s")
    for case, f in r["flops"].items():
        print(f"  {case}: kernel {f['kernel_flops_per_cell']:.0f} flop/cell (+"
              f"{f['kernel_pow_per_cell']:.2f} pow), twin {f['twin_flops_per_cell']:.0f}, "
              f"cross-check {100 * f['cross_check']['rel_diff']:+.2f} %")


def plot(r: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 5))
    ai = np.logspace(-2, 2, 200)
    for th, c in r["ceilings"].items():
        peak, bw = c["peak"]["peak_flops_per_s"], c["bandwidth"]["bound_Bps"]
        ax.loglog(ai, np.minimum(peak, ai * bw) / 1e9, "k-" if th == "1" else "k--",
                  label=f"roofline, {th} thr ({peak / 1e9:.0f} GFLOP/s, {bw / 1e9:.1f} GB/s)")
        off = c["peak"]["fastmath_off"]["flops_per_s"]
        ax.axhline(off / 4e9, color="0.5", ls=":" if th == "1" else "-.", lw=0.9,
                   label=f"scalar roof (no FMA, 1 of 4 lanes), {th} thr")
    colors = {case: f"C{i}" for i, case in enumerate(CASES)}
    markers = {(0, "compulsory"): "o", (0, "structural"): "s", (1, "compulsory"): "^",
               (1, "structural"): "D"}
    grids = sorted({p["n_cells"] for p in r["points"]})
    for p in r["points"]:
        g = grids.index(p["n_cells"]) % 2
        for name in ("compulsory", "structural"):
            ax.loglog(p[name]["ai_flop_per_byte"], p["gflops_per_s"], markers[(g, name)],
                      color=colors[p["case"]], alpha=1.0 if p["threads"] == 1 else 0.5,
                      mfc="none" if name == "structural" else colors[p["case"]])
    for case, col in colors.items():
        ax.plot([], [], "o", color=col, label=case)
    ax.plot([], [], "ko", label="AI from 64 B/cell (filled)")
    ax.plot([], [], "ks", mfc="none", label="AI from the kernel's arrays (open)")
    ax.set_xlabel("arithmetic intensity (flop / byte)")
    ax.set_ylabel("GFLOP/s")
    ax.set_title("fused evolution rate on the roofline (pale: 2 threads; o/s: "
                 f"{grids[0]} cells, ^/D: {grids[-1]})" + (" [tiny]" if r["tiny"] else ""),
                 fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def run(tiny: bool = False, out_dir="benchmarks/results") -> dict:
    """Run the benchmark; returns the results dict that is also written as JSON."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t0, load0 = time.perf_counter(), list(os.getloadavg())
    grids = GRIDS_TINY if tiny else GRIDS
    repeats, batch_s = (REPEATS_TINY, BATCH_S_TINY) if tiny else (REPEATS, BATCH_S)
    box = BOX_TINY if tiny else None
    threads = [n for n in THREADS if n <= numba.config.NUMBA_NUM_THREADS]
    count_grid = COUNT_GRID_TINY if tiny else COUNT_GRID
    results = {"benchmark": "roofline", "tiny": bool(tiny), "machine": machine_info(),
               "settings": {"grids": [list(g) for g in grids], "count_grid": count_grid,
                            "repeats": repeats, "batch_s": batch_s, "threads": threads,
                            "peak_lanes": PEAK_LANES, "box_size": box,
                            "numba_num_threads": numba.config.NUMBA_NUM_THREADS},
               "flop_kinds": list(FLOP_KINDS), "kernel_ops": KERNEL_OPS,
               "twin_extras_per_face": TWIN_EXTRAS_PER_FACE,
               "flops": {c: flop_counts(c, count_grid, box) for c in CASES},
               "bytes": {"compulsory_per_cell": 64,
                         **{str(g): structural_bytes(g) for g in grids}},
               "ceilings": {}, "points": [], "vectorisation": {}}
    grid_flops = {(c, tuple(g)): flop_counts(c, g, box) for c in CASES for g in grids}
    before = numba.get_num_threads()
    try:
        for th in threads:
            numba.set_num_threads(th)
            bw = bandwidth(STREAM_BYTES_TINY if tiny else STREAM_BYTES, repeats)
            pk = peak_flops(th, PEAK_REPS_TINY if tiny else PEAK_REPS, repeats)
            results["ceilings"][str(th)] = {"bandwidth": bw, "peak": pk}
            ceilings = ceiling_calls(th, STREAM_BYTES_TINY if tiny else STREAM_BYTES,
                                     PEAK_REPS_TINY if tiny else PEAK_REPS)
            for case in CASES:
                for g in grids:
                    tm = time_case(case, g, repeats, batch_s, ceilings, box)
                    al = tm["alongside"]
                    module = tm.pop("module")
                    codes = tm.pop("codes")
                    if tm["variant"] not in results["vectorisation"]:
                        # the face loop: nearly all of the rate's time (throughput.json)
                        results["vectorisation"][tm["variant"]] = {
                            "_faces_along": asm_census(module, g, *codes)}
                    fc = grid_flops[(case, tuple(g))]
                    n = fc["cells"]
                    nbytes = {"compulsory": 64 * n, "structural": structural_bytes(g)["total"]}
                    results["points"].append({
                        "case": case, "cells": list(g), "n_cells": n, "threads": th, **tm,
                        "flops_per_cell": fc["kernel_flops_per_cell"],
                        "twin_flops_per_cell": fc["twin_flops_per_cell"],
                        "structural_bytes_per_cell": nbytes["structural"] / n,
                        "mcells_per_s": n / tm["s"] / 1e6,
                        **place(tm, fc["kernel"]["flops"], nbytes, al["peak_flops_per_s"],
                                al["bound_Bps"], al["plain_flops_per_s"] / 4)})
    finally:
        numba.set_num_threads(before)
    results["threading_layer"] = numba.threading_layer()
    return finish("roofline", results, out_dir, plot, print_table, t0=t0, load0=load0)
