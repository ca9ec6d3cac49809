"""Scaling: wall time per step and memory per cell against the number of cells.

The glycerin box (``glycerin-box``, device walls) on grids whose every axis is scaled
by ``2^(k/2)``, k = 0..4, from 3 168 to 202 752 cells (a factor 64). Each grid runs in a
fresh Python process (so that peak RSS belongs to that grid alone) with
``NUMBA_NUM_THREADS=1`` (the scaling of the algorithm, not of the threads):

* ``step_s``: wall time per RK4 step (s) of ``Simulation(scene).run()`` with a fixed
  step ``DT`` (stable on every grid here: the acoustic limit on the finest grid is about
  2.6e-4 s, the viscous one 1.5e-4 s) and ``N_STEPS`` steps; only the instability guard
  runs, once per run. Median over ``REPEATS`` runs after one untimed warm-up run on the
  same grid (``compile_s`` = warm-up minus median: numba compilation or cache loading).
* ``rate_s``: the bare fused rate ``fv_kernel.evolution_rate`` on the initial state,
  median of batches (RK4 calls it 4 times per step, so ``step_s / (4 rate_s)`` shows the
  stepper's own cost).
* memory: ``rss_delta_per_cell`` = (peak RSS after the runs - peak RSS after a warm-up
  on a 3-cell-wide grid, which loads every kernel) / cells, in bytes; the slope of peak
  RSS against cells over all grids (``rss_slope_bytes_per_cell``), which cancels the
  interpreter's constant part; and ``traced_peak_per_cell``, the tracemalloc peak of
  one run / cells (numpy allocations only: arrays that numba allocates inside the kernel
  are invisible to tracemalloc).

Scaling exponents are least-squares slopes of log(time) against log(cells); 1 is O(N).
Writes ``scaling.json`` and ``scaling.png`` (log-log, with an ideal O(N) line) into
``out_dir`` and prints a table.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks._common import finish
from benchmarks.stepper_comparison import machine_info

SCENE = "glycerin-box"
BASE = (6, 48, 11)
FACTORS = (1.0, 2**0.5, 2.0, 2**1.5, 4.0)
BASE_TINY = (3, 12, 4)
FACTORS_TINY = (1.0, 1.5, 2.0)
DT = 5e-5  #: fixed step (s)
N_STEPS, N_STEPS_TINY = 20, 3
REPEATS, REPEATS_TINY = 3, 1
RATE_BATCH_S = 0.2


def grids(tiny: bool) -> list[list[int]]:
    """Cell counts of the benchmark grids (every axis scaled by the factors)."""
    base, factors = (BASE_TINY, FACTORS_TINY) if tiny else (BASE, FACTORS)
    return [[max(1, round(n * f)) for n in base] for f in factors]


def _scene(cells, n_steps: int):
    from pde_powder.scene import load_scene

    t_end = n_steps * DT
    return load_scene(SCENE, [
        f"grid.cells=[{','.join(str(int(n)) for n in cells)}]", f"run.dt={DT!r}",
        f"run.t_end={t_end!r}", f"run.save_every={t_end!r}", "run.stepper=\"runge-kutta\"",
        "diagnostics.trackers=[\"instability_guard\"]", f"diagnostics.every={t_end!r}",
        "diagnostics.progress=false"])


def _peak_rss_bytes() -> int:
    import resource

    # ru_maxrss is in KiB on Linux
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def measure(cells, n_steps: int, repeats: int) -> dict:
    """Measure one grid in this process (call it in a fresh process: peak RSS is
    process-wide and never goes down)."""
    import tracemalloc

    from pde_powder.physics import fv_kernel as K
    from pde_powder.simulation import Simulation

    # load every kernel on a small grid first, so RSS growth below is the grid's own
    Simulation(_scene([3, 4, 3], 2), progress=False).run()
    rss0 = _peak_rss_bytes()

    t0 = time.perf_counter()
    Simulation(_scene(cells, n_steps), progress=False).run()  # warm-up, untimed
    first = time.perf_counter() - t0
    walls = []
    for _ in range(repeats):
        sim = Simulation(_scene(cells, n_steps), progress=False)
        res = sim.run()
        walls.append(res.wall_time)
    steps = round(sim.scene.run.t_end / sim.dt)
    rss1 = _peak_rss_bytes()

    # bare rate on the initial state
    data = sim.state0.data
    args = sim.pde.kernel_args(sim.grid)
    K.evolution_rate(data, 0.0, *args)
    t0 = time.perf_counter()
    K.evolution_rate(data, 0.0, *args)
    one = time.perf_counter() - t0
    batch = max(1, int(RATE_BATCH_S / max(one, 1e-7)))
    rate_samples = []
    for _ in range(max(3, repeats)):
        t0 = time.perf_counter()
        for _ in range(batch):
            K.evolution_rate(data, 0.0, *args)
        rate_samples.append((time.perf_counter() - t0) / batch)

    # numpy allocations of one run (not timed: tracing slows allocation down)
    tracemalloc.start()
    Simulation(_scene(cells, n_steps), progress=False).run()
    _, traced_peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()

    n = int(np.prod(cells))
    wall = statistics.median(walls)
    return {"cells": list(cells), "n_cells": n, "n_steps": steps, "dt": sim.dt,
            "threads": sim.threads, "run_wall_s": walls, "first_run_s": first,
            "compile_s": max(first - wall, 0.0), "step_s": wall / steps,
            "rate_s": statistics.median(rate_samples), "rate_samples": rate_samples,
            "peak_rss_bytes": rss1, "rss_after_warmup_bytes": rss0,
            "rss_delta_per_cell": (rss1 - rss0) / n, "traced_peak_bytes": traced_peak,
            "traced_peak_per_cell": traced_peak / n}


def measure_in_subprocess(cells, n_steps: int, repeats: int, timeout: float = 900) -> dict:
    """Run :func:`measure` in a fresh interpreter with one numba thread."""
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    code = ("import json, sys; from benchmarks.scaling import measure; "
            f"print('RESULT ' + json.dumps(measure({list(cells)!r}, {n_steps}, {repeats})))")
    root = Path(__file__).resolve().parent.parent
    proc = subprocess.run([sys.executable, "-c", code], cwd=root, env=env, capture_output=True,
                          text=True, timeout=timeout)
    for line in proc.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[len("RESULT "):])
    raise RuntimeError(f"scaling run on {cells} failed (rc {proc.returncode}):\n"
                       f"{proc.stderr[-2000:]}")


def loglog_slope(x, y) -> float:
    """Least-squares slope of log(y) against log(x)."""
    return float(np.polyfit(np.log(x), np.log(y), 1)[0])


def print_table(results: dict) -> None:
    head = (f"{'cells':>8} {'grid':>14} {'step_ms':>9} {'rate_ms':>9} {'step/4rate':>10} "
            f"{'rss B/cell':>10} {'traced B/cell':>13}")
    print(head)
    print("-" * len(head))
    for r in results["grids"]:
        print(f"{r['n_cells']:>8} {str(r['cells']):>14} {1e3 * r['step_s']:9.3f} "
              f"{1e3 * r['rate_s']:9.3f} {r['step_s'] / (4 * r['rate_s']):10.2f} "
              f"{r['rss_delta_per_cell']:10.0f} {r['traced_peak_per_cell']:13.0f}")
    f = results["fit"]
    print(f"  exponent: step {f['step_exponent']:.3f}, rate {f['rate_exponent']:.3f} (1 = O(N)); "
          f"peak RSS slope {f['rss_slope_bytes_per_cell']:.0f} B/cell")


def plot(results: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = results["grids"]
    n = np.array([r["n_cells"] for r in rows], dtype=float)
    step = np.array([r["step_s"] for r in rows])
    rate = np.array([r["rate_s"] for r in rows])
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    ax.loglog(n, step, "o-", label=f"RK4 step (exponent {results['fit']['step_exponent']:.2f})")
    ax.loglog(n, rate, "s-", label=f"fused rate (exponent {results['fit']['rate_exponent']:.2f})")
    for y in (step, rate):  # ideal O(N) through the largest grid
        ax.loglog(n, y[-1] * n / n[-1], "k:", lw=1)
    ax.plot([], [], "k:", label="ideal O(N)")
    ax.set_xlabel("cells")
    ax.set_ylabel("wall time (s)")
    ax.set_title(f"{SCENE}, 1 thread")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax2.semilogx(n, [r["rss_delta_per_cell"] for r in rows], "o-", label="peak RSS growth / cell")
    ax2.semilogx(n, [r["traced_peak_per_cell"] for r in rows], "s-",
                 label="tracemalloc peak / cell (numpy only)")
    ax2.axhline(results["fit"]["rss_slope_bytes_per_cell"], color="k", ls=":",
                label="slope of peak RSS vs cells")
    ax2.set_xlabel("cells")
    ax2.set_ylabel("bytes per cell")
    ax2.set_title("memory per cell")
    ax2.grid(True, which="both", alpha=0.3)
    ax2.legend(fontsize=8)
    fig.suptitle("scaling with the number of cells" + (" [tiny]" if results["tiny"] else ""))
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def run(tiny: bool = False, out_dir="benchmarks/results") -> dict:
    """Run the benchmark; returns the results dict that is also written as JSON."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    load0 = list(os.getloadavg())
    n_steps = N_STEPS_TINY if tiny else N_STEPS
    repeats = REPEATS_TINY if tiny else REPEATS
    rows = [measure_in_subprocess(g, n_steps, repeats) for g in grids(tiny)]
    n = [r["n_cells"] for r in rows]
    results = {"benchmark": "scaling", "tiny": bool(tiny), "machine": machine_info(),
               "settings": {"scene": SCENE, "dt": DT, "n_steps": n_steps, "repeats": repeats,
                            "stepper": "runge-kutta", "numba_threads": 1,
                            "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY"), "openblas_threads": os.environ.get("OPENBLAS_NUM_THREADS")},
               "grids": rows,
               "fit": {"step_exponent": loglog_slope(n, [r["step_s"] for r in rows]),
                       "rate_exponent": loglog_slope(n, [r["rate_s"] for r in rows]),
                       "rss_slope_bytes_per_cell": float(
                           np.polyfit(n, [r["peak_rss_bytes"] for r in rows], 1)[0]),
                       "cells_range": max(n) / min(n)}}
    return finish("scaling", results, out_dir, plot, print_table, t0=t0, load0=load0)
