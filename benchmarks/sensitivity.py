"""Sensitivity of the paper box's observables to ``gdot_min``, the viscosity cap and the grid.

The scene is ``paper-box`` (its defaults: uncapped powder, hydrostatic start, adaptive
``semi-implicit`` stepper) on 5 x 40 x 9 cells (``GRID_DEFAULT``; the scene's own default,
the 2 mm grid, is too slow for seven runs on two cores). One parameter is varied at a time around
that default (``VARIATIONS``):

* ``material.gdot_min``: default / 10, default (``DEFAULT_GDOT_MIN`` = 1e-3 v0 / H =
  2.56e-3 1/s, the spec's suggestion), default * 10;
* ``material.mu_cap``: none (the default, written by leaving the key out), 100 and 1000 Pa s;
* ``grid.cells``: [3,24,5], [5,40,9], [7,56,13] (cell sizes about 9.3, 5.6 and 4.0 mm).

The seven distinct runs are one sweep (:class:`pde_powder.sweep.Sweep` with explicit
variants; ``--jobs N`` runs N at a time, default 1) whose output files go to ``RUNS_DIR``
(``out/sensitivity``, with its ``sweep.json``; tiny: ``OUT``/sensitivity_runs); ``--keep``
reuses its finished runs instead of starting afresh. Every run lasts ``T_END`` = one wall
period T = 1.76 s (the scene's default is two: one keeps the seven runs inside the time
budget of a shared 2-core machine). The states are stored every ``SAVE_EVERY`` = T/32 (the
one due on a wall switch just before it); the observables
(:func:`pde_powder.sweep.measures.file_observables` of each output file) are taken over the
last half period (``WINDOW`` = T/2, i.e. T/2 <= t <= T, one wall stroke):

* ``dead_zone_height_cm``: the mean over x of the dead-zone height h(x) of
  :func:`pde_powder.viz.deadzone.dead_zone` (a cell is dead where max |v| over the window is
  below ``fraction * v0``; h is the apex of the dead region connected to the floor in the
  YZ plane at x), for the paper's criterion ``fraction = 0.05`` and the stricter ``0.005`` and
  ``0.0005`` (suffixes ``_0.5pct``, ``_0.05pct``); ``dead_fraction``: the share of dead cells.
  h(x) is the full height H wherever a still region joins the floor to the free surface (the
  middle of a box at rest); the dead fraction is the more telling number there;
* ``wall_force_N``: the x force that the powder passes to the moving walls,
  ``(|F_x(y_lo)| + |F_x(y_hi)|) / 2`` from the scheme's face fluxes
  (:func:`pde_powder.sweep.measures.wall_force_samples`), averaged over the stored states of
  the window that are not at a wall switch (there the wall speed is 0 by construction);
  ``friction_limit_N``: the same average of ``sum P(eps) sin(phi) dA`` over the wall faces
  (P of the wall cells; eps has a zero normal gradient at the walls), the most a wall as rough
  as the material can pass on; ``force_ratio``: their ratio, averaged per state;
  ``force_ratio_max``: its largest value over every non-switch stored state of the run;
* ``centre_eps``: eps in the cell nearest (W/2, L/2, H/2), averaged over the window
  (``centre_eps_t0`` at t = 0; ``centre_eps_change`` = the difference);
* auxiliary: ``mean_speed_over_v0`` (volume mean of |v| over the window's states) and
  ``max_speed_over_v0`` (largest |v| in the window), both divided by v0; ``mass_drift``: the
  run's ``mass_drift`` tracker at the end.

For every observable, ``relative_change`` is ``(value - value_default) / |value_default|``.
The grid study adds, per observable, the change from the coarse to the default grid and from
the default to the fine one (``(finer - coarser) / |finer|``) and a verdict
``converged = |fine - default| <= CONVERGED_RTOL * |fine|`` (with an absolute floor of 1e-12
for values that are zero). The dead-zone heights are quantised by the cell height H / nz.

``--tiny``: [2,8,3] cells (grid study [2,8,3] and [3,12,4]), t_end = T/16, window T/32 (a
smoke test; its numbers mean nothing).

Writes ``sensitivity.json`` and ``sensitivity.png`` into ``out_dir`` and prints a table.
``python -m benchmarks.sensitivity FILE [--window S]`` prints the same observables of a stored
run (:func:`file_observables`), as JSON.
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import time
import warnings
from pathlib import Path

import numpy as np

from benchmarks._common import finish
from benchmarks.stepper_comparison import machine_info
from pde_powder.scene import load_scene
from pde_powder.scene.builtins import T
from pde_powder.scene.schema import DEFAULT_GDOT_MIN
from pde_powder.simulation import Simulation
from pde_powder.sweep import Sweep
from pde_powder.sweep.measures import (DEAD_FRACTIONS, file_observables, observables,  # noqa: F401
                                       output_info, wall_force_samples)
from pde_powder.sweep.spec import parse_value

SCENE = "paper-box"
GRID_DEFAULT = [5, 40, 9]
GRIDS = ([3, 24, 5], [5, 40, 9], [7, 56, 13])
GRID_DEFAULT_TINY = [2, 8, 3]
GRIDS_TINY = ([2, 8, 3], [3, 12, 4])
GDOT_FACTORS = (0.1, 1.0, 10.0)
MU_CAPS = (None, 100.0, 1000.0)
T_END = T
WINDOW = T / 2
SAVE_EVERY = T / 32
T_END_TINY = T / 16
WINDOW_TINY = T / 32
SAVE_EVERY_TINY = T / 128
RUNS_DIR = Path("out/sensitivity")  #: the runs' output files and sweep table (full mode)
CONVERGED_RTOL = 0.05
OBSERVABLES = ("dead_zone_height_cm", "dead_zone_height_cm_0.5pct", "dead_zone_height_cm_0.05pct",
               "dead_fraction", "dead_fraction_0.5pct", "dead_fraction_0.05pct",
               "wall_force_N", "friction_limit_N", "force_ratio", "centre_eps",
               "centre_eps_change", "mean_speed_over_v0", "max_speed_over_v0")
#: the observables of the issue (the others are auxiliary)
HEADLINE = ("dead_zone_height_cm", "wall_force_N", "force_ratio", "centre_eps")


def _fmt(cells) -> str:
    return "[" + ",".join(str(int(c)) for c in cells) + "]"


def variations(tiny: bool) -> dict[str, list[dict]]:
    """parameter -> list of runs {label, value, overrides}; the default run is in each list."""
    grids = GRIDS_TINY if tiny else GRIDS
    default_grid = GRID_DEFAULT_TINY if tiny else GRID_DEFAULT
    gd = [{"label": f"gdot_min x{f:g}", "value": DEFAULT_GDOT_MIN * f,
           "overrides": [] if f == 1.0 else [f"material.gdot_min={DEFAULT_GDOT_MIN * f!r}"]}
          for f in GDOT_FACTORS]
    cap = [{"label": "uncapped" if c is None else f"mu_cap {c:g}", "value": c,
            "overrides": [] if c is None else [f"material.mu_cap={c!r}"]} for c in MU_CAPS]
    grid = [{"label": _fmt(g), "value": list(g),
             "overrides": [] if list(g) == default_grid else [f"grid.cells={_fmt(g)}"]}
            for g in grids]
    return {"gdot_min": gd, "mu_cap": cap, "grid": grid}


def make_scene(overrides, tiny: bool):
    t_end = T_END_TINY if tiny else T_END
    save = SAVE_EVERY_TINY if tiny else SAVE_EVERY
    base = [f"grid.cells={_fmt(GRID_DEFAULT_TINY if tiny else GRID_DEFAULT)}",
            f"run.t_end={t_end!r}", f"run.save_every={save!r}", "diagnostics.progress=false",
            'diagnostics.trackers=["mass_drift","instability_guard"]']
    return load_scene(SCENE, [*base, *overrides])


def _rel(value, ref) -> float:
    if value is None or ref is None or not (math.isfinite(value) and math.isfinite(ref)):
        return math.nan
    if ref == 0:
        return 0.0 if value == 0 else math.inf
    return (value - ref) / abs(ref)


def _refined(finer, coarser) -> float:
    """Change on refinement, relative to the finer grid's value: (finer - coarser) / |finer|."""
    if not (math.isfinite(finer) and math.isfinite(coarser)):
        return math.nan
    if finer == coarser:
        return 0.0
    if finer == 0:
        return math.inf
    return (finer - coarser) / abs(finer)


def grid_convergence(rows: list[dict], default_grid) -> dict:
    """Per observable: changes coarse -> default and default -> fine, and the verdict."""
    ok = [r for r in rows if r["ok"]]
    ok.sort(key=lambda r: int(np.prod(r["grid"])))
    out = {"grids": [r["grid"] for r in ok]}
    idx = [i for i, r in enumerate(ok) if r["grid"] == list(default_grid)]
    if not idx:
        return out
    i = idx[0]
    for name in OBSERVABLES:
        vals = [r["observables"][name] for r in ok]
        res = {"values": vals}
        if i > 0:
            res["change_coarse_to_default"] = _refined(vals[i], vals[i - 1])
        if i + 1 < len(vals):
            fine, mid = vals[i + 1], vals[i]
            res["change_default_to_fine"] = _refined(fine, mid)
            res["converged"] = bool(abs(fine - mid) <= CONVERGED_RTOL * abs(fine) + 1e-12)
        out[name] = res
    return out


def _as_dict(overrides: list[str]) -> dict:
    """``["material.mu_cap=100.0"]`` -> ``{"material.mu_cap": 100.0}`` (parsed as --set)."""
    return {k: parse_value(k, v) for k, _, v in (o.partition("=") for o in overrides)}


def run_sweep(specs: list[list[str]], tiny: bool, runs_dir: Path, jobs: int = 1) -> dict:
    """Run the distinct override lists ``specs`` as one sweep of the default scene into
    ``runs_dir``; returns override tuple -> record (observables of the output file over
    the window, time and solver counts, or the failure)."""
    window = WINDOW_TINY if tiny else WINDOW
    sweep = Sweep(make_scene([], tiny), variants=[_as_dict(o) for o in specs],
                  observables=["tracker:mass_drift:last"], window=window)
    result = sweep.run(runs_dir, jobs=jobs, warm=False, plots=False, progress=False)
    records = {}
    for overrides, row in zip(specs, result.rows):
        scene = next(v.scene for v in sweep.variants if v.name == row["name"])
        rec = {"overrides": list(overrides), "grid": list(scene.grid.cells),
               "gdot_min": scene.material.gdot_min, "mu_cap": scene.material.mu_cap,
               "ok": False, "reason": row.get("error") or "", "limits": row.get("limits_s", {}),
               "wall_s": row.get("wall_time_s", row.get("worker_wall_s")),
               "output": str(runs_dir / row["output"])}
        if row["status"] == "done":
            path = runs_dir / row["output"]
            counts = output_info(path).get("counts", {})
            rec.update(steps=row.get("steps"), picard_total=counts.get("picard_total"),
                       mass_drift=row["observables"]["tracker:mass_drift:last"])
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                with np.errstate(all="ignore"):
                    rec["observables"] = file_observables(path, window)
            rec["stored_times"] = len(rec["observables"].pop("stored_times_used"))
            rec["ok"] = all(math.isfinite(rec["observables"][k]) for k in OBSERVABLES)
        print(f"  {','.join(overrides) or 'default':<36} "
              f"{'ok' if rec['ok'] else rec['reason']} ({rec['wall_s'] or math.nan:.1f} s)",
              flush=True)
        records[tuple(overrides)] = rec
    return records


def run(tiny: bool = False, out_dir="benchmarks/results", jobs: int = 1,
        keep: bool = False) -> dict:
    """Run the study (a sweep of the distinct variants of ``variations``) and write
    ``sensitivity.json`` and ``.png`` into ``out_dir``. The runs' files go to
    ``RUNS_DIR`` (tiny: ``out_dir``/sensitivity_runs), started afresh unless ``keep``
    (then finished runs are reused and unfinished ones continued)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    runs_dir = out_dir / "sensitivity_runs" if tiny else RUNS_DIR
    if runs_dir.exists() and not keep:
        shutil.rmtree(runs_dir)
    t0 = time.perf_counter()
    load0 = list(os.getloadavg())
    default_grid = GRID_DEFAULT_TINY if tiny else GRID_DEFAULT
    results = {
        "benchmark": "sensitivity", "tiny": bool(tiny), "machine": machine_info(),
        "settings": {
            "scene": SCENE, "stepper": "semi-implicit (adaptive, the scene's default)",
            "default_grid": default_grid,
            "t_end": T_END_TINY if tiny else T_END, "window": WINDOW_TINY if tiny else WINDOW,
            "save_every": SAVE_EVERY_TINY if tiny else SAVE_EVERY, "period": T,
            "t_end_note": ("one wall period instead of the scene's two, to keep the seven "
                           "runs inside ~15 min on a shared 2-core machine; observables "
                           "over the last half period (T/2 <= t <= T)") if not tiny
            else "tiny smoke test: t_end = T/16, window T/32",
            "dead_fractions": list(DEAD_FRACTIONS), "converged_rtol": CONVERGED_RTOL,
            "default_gdot_min": DEFAULT_GDOT_MIN, "jobs": int(jobs), "runs_dir": str(runs_dir),
            "numba_num_threads": os.environ.get("NUMBA_NUM_THREADS"),
            "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY"), "openblas_threads": os.environ.get("OPENBLAS_NUM_THREADS")},
        "parameters": {}}
    # warm-up: compile or load the kernels outside the timed runs
    tw = time.perf_counter()
    warm = load_scene(SCENE, [f"grid.cells={_fmt(GRID_DEFAULT_TINY)}", "run.t_end=0.01",
                              "run.save_every=0.01", "diagnostics.progress=false"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        Simulation(warm, progress=False).run()
    results["compile_s"] = time.perf_counter() - tw
    specs: list[list[str]] = []
    for runs in variations(tiny).values():
        specs += [s["overrides"] for s in runs if s["overrides"] not in specs]
    cache = run_sweep(specs, tiny, runs_dir, jobs)
    for param, runs in variations(tiny).items():
        results["parameters"][param] = {"runs": [
            {"label": spec["label"], "value": spec["value"], "default": not spec["overrides"],
             **cache[tuple(spec["overrides"])]} for spec in runs]}
    default = cache[()]
    for param, res in results["parameters"].items():
        for r in res["runs"]:
            if r["ok"] and default["ok"]:
                r["relative_change"] = {k: _rel(r["observables"][k], default["observables"][k])
                                        for k in OBSERVABLES}
    results["grid_convergence"] = grid_convergence(results["parameters"]["grid"]["runs"],
                                                   default_grid)
    results["n_runs"] = len(cache)
    return finish("sensitivity", results, out_dir, plot, print_table, t0=t0, load0=load0)


def main(argv=None, tiny: bool = False, out_dir="benchmarks/results") -> int:
    """``python -m benchmarks sensitivity [--tiny] [--jobs N] [--keep]``."""
    p = argparse.ArgumentParser(prog="python -m benchmarks sensitivity",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--jobs", type=int, default=1, help="runs at a time (default 1: the "
                   "wall times are those of one run alone)")
    p.add_argument("--keep", action="store_true", help="reuse the finished runs of "
                   "the runs folder and continue unfinished ones")
    args = p.parse_args(argv)
    run(tiny=tiny, out_dir=out_dir, jobs=args.jobs, keep=args.keep)
    return 0


def _pct(x) -> str:
    return "    -   " if x is None or not math.isfinite(x) else f"{100 * x:+8.2f}"


def print_table(results: dict) -> None:
    head = (f"{'parameter':<9} {'run':<16} {'wall_s':>7} {'dz 5% cm':>8} {'dead .5%':>8} "
            f"{'F_wall N':>9} {'F_lim N':>9} {'F/Flim':>7} {'eps_c':>7} {'<|v|>/v0':>9} "
            f"| {'d dz%':>8} {'d F%':>8} {'d eps%':>8} {'d <v>%':>8}")
    print(head)
    print("-" * len(head))
    for param, res in results["parameters"].items():
        for r in res["runs"]:
            if not r["ok"]:
                print(f"{param:<9} {r['label']:<16} failed: {r['reason']}")
                continue
            o, rc = r["observables"], r.get("relative_change", {})
            print(f"{param:<9} {r['label'] + (' *' if r['default'] else ''):<16} "
                  f"{r['wall_s']:7.1f} {o['dead_zone_height_cm']:8.3f} "
                  f"{o['dead_fraction_0.5pct']:8.4f} {o['wall_force_N']:9.4f} "
                  f"{o['friction_limit_N']:9.4f} {o['force_ratio']:7.4f} {o['centre_eps']:7.4f} "
                  f"{o['mean_speed_over_v0']:9.2e} | {_pct(rc.get('dead_zone_height_cm'))} "
                  f"{_pct(rc.get('wall_force_N'))} {_pct(rc.get('centre_eps'))} "
                  f"{_pct(rc.get('mean_speed_over_v0'))}")
    gc = results["grid_convergence"]
    print("* default run; d X%: relative change against it. Grid convergence "
          f"(|fine - default| <= {CONVERGED_RTOL:.0%} of fine):")
    for name in OBSERVABLES:
        if name in gc and "converged" in gc[name]:
            g = gc[name]
            print(f"  {name:<28} coarse->default {_pct(g.get('change_coarse_to_default'))} %  "
                  f"default->fine {_pct(g['change_default_to_fine'])} %  "
                  f"converged: {g['converged']}")


def plot(results: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    thr = ("|v| < 5 % v0", "|v| < 0.5 % v0", "|v| < 0.05 % v0")
    rows_spec = (("dead-zone height (cm)", ("dead_zone_height_cm", "dead_zone_height_cm_0.5pct",
                                            "dead_zone_height_cm_0.05pct"), thr),
                 ("dead fraction of cells", ("dead_fraction", "dead_fraction_0.5pct",
                                             "dead_fraction_0.05pct"), thr),
                 ("wall force (N)", ("wall_force_N", "friction_limit_N"),
                  ("wall force", "sum P sin(phi) dA")),
                 ("wall force / limit", ("force_ratio",), ("ratio",)),
                 ("centre eps", ("centre_eps",), ("centre eps",)),
                 ("mean |v| / v0", ("mean_speed_over_v0",), ("mean |v| / v0",)))
    params = list(results["parameters"])
    fig, axes = plt.subplots(len(rows_spec), len(params), figsize=(4.2 * len(params), 14),
                             squeeze=False)
    for j, param in enumerate(params):
        runs = [r for r in results["parameters"][param]["runs"] if r["ok"]]
        if param == "gdot_min":
            xs, xl, labels = [r["value"] for r in runs], "gdot_min (1/s)", None
        elif param == "mu_cap":
            xs = list(range(len(runs)))
            xl, labels = "viscosity cap", [r["label"] for r in runs]
        else:
            xs = [int(np.prod(r["grid"])) for r in runs]
            xl, labels = "cells", None
        for i, (ylabel, keys, names) in enumerate(rows_spec):
            ax = axes[i][j]
            for k, name, mk in zip(keys, names, ("o-", "s--", "^:")):
                ys = [r["observables"][k] for r in runs]
                ax.plot(xs, ys, mk, label=name)
                for x, y, r in zip(xs, ys, runs):
                    if r["default"]:
                        ax.plot([x], [y], "k*", ms=10)
            if param in ("gdot_min", "grid"):
                ax.set_xscale("log")
            if labels:
                ax.set_xticks(xs)
                ax.set_xticklabels(labels)
            if param == "grid":
                ax.set_xticks(xs)
                ax.set_xticklabels([_fmt(r["grid"]) for r in runs], fontsize=7)
                ax.minorticks_off()
            if ylabel.startswith("mean"):
                ax.set_yscale("log")
            ax.grid(True, alpha=0.3)
            if j == 0:
                ax.set_ylabel(ylabel)
            if len(keys) > 1:
                ax.legend(fontsize=7)
            if i == len(rows_spec) - 1:
                ax.set_xlabel(xl)
        axes[0][j].set_title(f"varying {param}")
    s = results["settings"]
    fig.suptitle(f"paper box: observables over t in [{s['t_end'] - s['window']:.3g}, "
                 f"{s['t_end']:.3g}] s (* = default run)" + (" [tiny]" if results["tiny"] else ""))
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


if __name__ == "__main__":
    # python -m benchmarks.sensitivity FILE [--window S]: the observables of a stored run
    import json

    parser = argparse.ArgumentParser(prog="python -m benchmarks.sensitivity",
                                     description=file_observables.__doc__.split("\n\n")[0])
    parser.add_argument("file", help="output file (HDF5) of a run with both fields stored")
    parser.add_argument("--window", type=float, default=None,
                        help="averaging window at the end of the run, s (default: one period)")
    args = parser.parse_args()
    print(json.dumps(file_observables(args.file, args.window), indent=1))
