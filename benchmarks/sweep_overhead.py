"""What the sweep machinery costs and what two workers gain: 4 variants of the paper box.

``python -m benchmarks sweep_overhead [--tiny]``: the variants are ``paper-box`` on
``CELLS`` = [3,24,5] cells to ``T_END`` = 0.22 s (T/8) with ``material.gdot_min`` at
``FACTORS`` x the default, each run with its output file. Three ways, each ``REPEATS`` = 2
times on fresh folders after one warm-up that compiles the kernels (median reported):

* ``in_process``: the four runs one after the other in this process (``Simulation.run``);
* ``jobs_1``: ``Sweep.run(jobs=1)``, one worker process running the four in turn;
* ``jobs_2``: ``Sweep.run(jobs=2)``, two worker processes.

Reported: the wall time of each way (s), the sum of the runs' own wall times (the solver
loops, from the output files), the speed-up ``jobs_1 / jobs_2`` and ``in_process / jobs_2``,
and the overhead per variant ``(sweep wall - sum of run walls) / variants`` of ``jobs_1``
(worker start, imports, kernel loading from the cache, output and table writing,
measuring); for ``jobs_2`` the same with ``2 x wall`` (idle worker time included). The
machine may be shared: the load averages and the core count are recorded beside the
numbers. ``--tiny``: [2,8,3] cells to 0.01 s, one repeat (a smoke test).
"""

from __future__ import annotations

import os
import shutil
import statistics
import tempfile
import time
import warnings
from pathlib import Path

from benchmarks._common import finish
from benchmarks.stepper_comparison import machine_info
from pde_powder.scene.schema import DEFAULT_GDOT_MIN
from pde_powder.sweep import Sweep
from pde_powder.sweep.measures import output_info
from pde_powder.sweep.runner import warm_cache

SCENE = "paper-box"
CELLS, T_END, REPEATS = [3, 24, 5], 0.22, 2
CELLS_TINY, T_END_TINY, REPEATS_TINY = [2, 8, 3], 0.01, 1
FACTORS = (0.5, 1.0, 2.0, 4.0)


def make_sweep(tiny: bool) -> Sweep:
    """The benchmark's sweep: four values of gdot_min on the small paper box."""
    cells = CELLS_TINY if tiny else CELLS
    t_end = T_END_TINY if tiny else T_END
    return Sweep(SCENE, vary={"material.gdot_min": [DEFAULT_GDOT_MIN * f for f in FACTORS]},
                 set=[f"grid.cells=[{','.join(map(str, cells))}]", f"run.t_end={t_end!r}",
                      f"run.save_every={t_end / 4!r}", "diagnostics.progress=false"],
                 observables=["centre_eps"])


def _run_walls(paths) -> float:
    return float(sum(sum(s.get("wall_time_s", 0.0) for s in output_info(p)["segments"])
                     for p in paths))


def in_process(sweep: Sweep, folder: Path) -> dict:
    """The variants one after the other in this process."""
    from pde_powder.simulation import Simulation

    folder.mkdir(parents=True)
    t0 = time.perf_counter()
    paths = []
    for v in sweep.variants:
        paths.append(folder / f"{v.name}.h5")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            Simulation(v.scene, paths[-1], progress=False).run()
    return {"wall_s": time.perf_counter() - t0, "runs_wall_s": _run_walls(paths)}


def with_sweep(sweep: Sweep, folder: Path, jobs: int) -> dict:
    """The sweep on ``jobs`` local workers (the kernels already cached)."""
    t0 = time.perf_counter()
    result = sweep.run(folder, jobs=jobs, warm=False, plots=False, progress=False)
    wall = time.perf_counter() - t0
    if result.failed:
        raise RuntimeError(f"sweep_overhead: variants failed: {result.failed}")
    return {"wall_s": wall, "runs_wall_s": _run_walls(folder / r["output"] for r in result.rows)}


def run(tiny: bool = False, out_dir="benchmarks/results") -> dict:
    """Run the benchmark and write ``sweep_overhead.json`` / ``.png`` into ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t0, load0 = time.perf_counter(), list(os.getloadavg())
    sweep = make_sweep(tiny)
    n = len(sweep.variants)
    repeats = REPEATS_TINY if tiny else REPEATS
    results = {"benchmark": "sweep_overhead", "tiny": bool(tiny), "machine": machine_info(),
               "cores": os.cpu_count(),
               "settings": {"scene": SCENE, "cells": CELLS_TINY if tiny else CELLS,
                            "t_end_s": T_END_TINY if tiny else T_END, "variants": n,
                            "gdot_min_factors": list(FACTORS), "repeats": repeats,
                            "numba_num_threads": os.environ.get("NUMBA_NUM_THREADS")},
               "warm_up_s": warm_cache(sweep.variants[0].scene), "ways": {}}
    scratch = Path(tempfile.mkdtemp(prefix="sweep_overhead-"))
    try:
        samples: dict[str, list[dict]] = {"in_process": [], "jobs_1": [], "jobs_2": []}
        for k in range(repeats):
            samples["in_process"].append(in_process(sweep, scratch / f"in_process-{k}"))
            for jobs in (1, 2):
                samples[f"jobs_{jobs}"].append(with_sweep(sweep, scratch / f"jobs_{jobs}-{k}",
                                                          jobs))
            print(f"  repeat {k + 1}: " + ", ".join(
                f"{w} {s[-1]['wall_s']:.1f} s" for w, s in samples.items()), flush=True)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    for way, runs in samples.items():
        results["ways"][way] = {
            "wall_s": statistics.median(r["wall_s"] for r in runs),
            "runs_wall_s": statistics.median(r["runs_wall_s"] for r in runs),
            "samples": runs, "load_avg": list(os.getloadavg())}
    ways = results["ways"]
    results["speedup_jobs2_over_jobs1"] = ways["jobs_1"]["wall_s"] / ways["jobs_2"]["wall_s"]
    results["speedup_jobs2_over_in_process"] = (ways["in_process"]["wall_s"]
                                                / ways["jobs_2"]["wall_s"])
    results["overhead_per_variant_s"] = {
        "jobs_1": (ways["jobs_1"]["wall_s"] - ways["jobs_1"]["runs_wall_s"]) / n,
        "jobs_2 (2 x wall)": (2 * ways["jobs_2"]["wall_s"] - ways["jobs_2"]["runs_wall_s"]) / n,
        "in_process": (ways["in_process"]["wall_s"] - ways["in_process"]["runs_wall_s"]) / n}
    return finish("sweep_overhead", results, out_dir, plot, print_table, t0=t0, load0=load0)


def print_table(results: dict) -> None:
    """The wall times, the speed-ups and the overhead per variant."""
    print(f"{'way':<12} {'wall s':>8} {'runs s':>8}")
    for way, r in results["ways"].items():
        print(f"{way:<12} {r['wall_s']:8.2f} {r['runs_wall_s']:8.2f}")
    print(f"speed-up jobs 2 / jobs 1: {results['speedup_jobs2_over_jobs1']:.2f}, "
          f"/ in process: {results['speedup_jobs2_over_in_process']:.2f}; overhead per "
          "variant: " + ", ".join(f"{k} {v:.2f} s"
                                  for k, v in results["overhead_per_variant_s"].items()))


def plot(results: dict, path: Path) -> None:
    """Bars: wall time of each way, split into the runs' own time and the rest."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ways = list(results["ways"])
    runs = [results["ways"][w]["runs_wall_s"] / (2 if w == "jobs_2" else 1) for w in ways]
    walls = [results["ways"][w]["wall_s"] for w in ways]
    fig, ax = plt.subplots(figsize=(5, 3.2))
    ax.bar(ways, runs, label="runs' own time (per worker)")
    ax.bar(ways, [w - r for w, r in zip(walls, runs)], bottom=runs, label="the rest")
    ax.set_ylabel("wall time (s)")
    ax.set_title(f"{results['settings']['variants']} variants, {results['settings']['cells']} "
                 f"cells" + (" [tiny]" if results["tiny"] else ""))
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
