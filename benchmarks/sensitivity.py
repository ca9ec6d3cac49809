"""Sensitivity of the paper box's observables to ``gdot_min``, the viscosity cap and the grid.

The scene is ``paper-box`` (its defaults: uncapped powder, hydrostatic start, adaptive
``semi-implicit`` stepper) on 5 x 40 x 9 cells (``GRID_DEFAULT``; the scene's own default,
the 2 mm grid, is too slow for seven runs on two cores). One parameter is varied at a time around
that default (``VARIATIONS``):

* ``material.gdot_min``: default / 10, default (``DEFAULT_GDOT_MIN`` = 1e-3 v0 / H =
  2.56e-3 1/s, the spec's suggestion), default * 10;
* ``material.mu_cap``: none (the default, written by leaving the key out), 100 and 1000 Pa s;
* ``grid.cells``: [3,24,5], [5,40,9], [7,56,13] (cell sizes about 9.3, 5.6 and 4.0 mm).

Every run lasts ``T_END`` = one wall period T = 1.76 s (the scene's default is two: one keeps
the seven runs inside the time budget of a shared 2-core machine). The states are stored
every ``SAVE_EVERY`` = T/32 in memory; the observables are taken over the last half period
(``WINDOW`` = T/2, i.e. T/2 <= t <= T, one wall stroke):

* ``dead_zone_height_cm``: the mean over x of the dead-zone height h(x) of
  :func:`pde_powder.viz.deadzone.dead_zone` (a cell is dead where max |v| over the window is
  below ``fraction * v0``; h is the apex of the dead region connected to the floor in the
  YZ plane at x), for the paper's criterion ``fraction = 0.05`` and the stricter ``0.005`` and
  ``0.0005`` (suffixes ``_0.5pct``, ``_0.05pct``); ``dead_fraction``: the share of dead cells.
  h(x) is the full height H wherever a still region joins the floor to the free surface (the
  middle of a box at rest); the dead fraction is the more telling number there;
* ``wall_force_N``: the x force that the powder passes to the moving walls,
  ``(|F_x(y_lo)| + |F_x(y_hi)|) / 2`` from the scheme's face fluxes
  (:func:`pde_powder.diagnostics.reductions.wall_forces`), averaged over the stored states of
  the window that are not at a wall switch (there the wall speed is 0 by construction);
  ``friction_limit_N``: the same average of ``sum P(eps) sin(phi) dA`` over the wall faces
  (P of the wall cells; eps has a zero normal gradient at the walls), the most a wall as rough
  as the material can pass on; ``force_ratio``: their ratio, averaged per state;
  ``force_ratio_max``: its largest value over every non-switch stored state of the run;
* ``centre_eps``: eps in the cell nearest (W/2, L/2, H/2), averaged over the window
  (``centre_eps_t0`` at t = 0; ``centre_eps_change`` = the difference);
* auxiliary: ``mean_speed_over_v0`` (volume mean of |v| over the window's states) and
  ``max_speed_over_v0`` (largest |v| in the window), both divided by v0.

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

import math
import os
import time
import warnings
from pathlib import Path

import numpy as np
from pde import MemoryStorage
from pde.solvers.base import ConvergenceError

from benchmarks._common import finish
from benchmarks.stepper_comparison import machine_info
from pde_powder.diagnostics import SimulationUnstable
from pde_powder.diagnostics.reductions import wall_forces
from pde_powder.physics.rheology import pressure_np
from pde_powder.physics.waveforms import SWITCH_TOL
from pde_powder.scene import load_scene
from pde_powder.scene.builtins import T
from pde_powder.scene.schema import DEFAULT_GDOT_MIN
from pde_powder.simulation import Simulation
from pde_powder.viz.deadzone import dead_zone
from pde_powder.viz.rundata import RunData, load_run, wall_period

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
DEAD_FRACTIONS = (0.05, 0.005, 0.0005)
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


def _at_switch(t: float, period: float) -> bool:
    frac = (t / period) % 0.5
    return min(frac, 0.5 - frac) < 1e3 * SWITCH_TOL


def wall_force_samples(sim: Simulation, times: np.ndarray, data: np.ndarray):
    """The moving walls' x force and its frictional limit at every stored state of ``data``
    (nt, 4, ...) that is neither at t = 0 nor at a wall switch: ``(indices, force_N,
    limit_N)``, with force ``(|F_x(y_lo)| + |F_x(y_hi)|) / 2`` from the scheme's face fluxes
    and limit ``sum P(eps) sin(phi) dA`` over the two walls' faces, halved (NaN for a
    Newtonian material, which has no frictional limit)."""
    scene, grid, m = sim.scene, sim.grid, sim.scene.material
    period = wall_period(scene)
    dx = grid.discretization
    area_y = float(dx[0] * dx[2])
    powder = m.kind == "powder"
    sin_phi = math.sin(math.radians(m.phi_deg)) if powder else math.nan
    idx, force, limit = [], [], []
    for i, t in enumerate(times):
        if _at_switch(float(t), period) or t <= 0:
            continue
        state = sim.state0.copy()
        state.data[...] = data[i]
        f = wall_forces(sim.pde.face_fluxes(state, float(t)), dx, grid.periodic)
        lim = math.nan
        if powder:
            P = pressure_np(data[i, 0], m.Fr, m.eps_min, m.eps_max, m.eta, m.p, m.delta)
            lim = 0.5 * area_y * sin_phi * (P[:, 0, :].sum() + P[:, -1, :].sum())
        idx.append(i)
        force.append(0.5 * (abs(f["y_lo"][0]) + abs(f["y_hi"][0])))
        limit.append(lim)
    return np.asarray(idx, dtype=int), np.asarray(force, float), np.asarray(limit, float)


def observables(sim: Simulation, times: np.ndarray, data: np.ndarray, window: float) -> dict:
    """The observables (see the module docstring) of the stored states ``data`` (nt, 4, ...)."""
    scene, grid = sim.scene, sim.grid
    period = wall_period(scene)
    x, y, z = (np.asarray(c, dtype=float) for c in grid.axes_coords)
    size = tuple(float(hi - lo) for lo, hi in grid.axes_bounds)
    v0 = float(scene.reference_speed)
    run = RunData(times=times, eps=data[:, 0], v=data[:, 1:4], x=x, y=y, z=z, size=size, v0=v0,
                  period=period, scene=scene)
    out: dict = {}
    for frac in DEAD_FRACTIONS:
        dz = dead_zone(run, threshold_fraction=frac, window=window)
        sfx = "" if frac == DEAD_FRACTIONS[0] else f"_{100 * frac:g}pct"
        out["dead_zone_height_cm" + sfx] = 100.0 * float(np.mean(dz.height))
        out["dead_zone_h_of_x_cm" + sfx] = (100.0 * dz.height).tolist()
        out["dead_fraction" + sfx] = float(np.mean(dz.mask))
        out["window"] = list(dz.window)
    tol = 1e-9 * max(abs(float(times[-1])), window)
    in_win = times >= times[-1] - window - tol
    idx, fx, lim = wall_force_samples(sim, times, data)
    win = in_win[idx]
    out["wall_force_N"] = float(np.mean(fx[win]))
    out["friction_limit_N"] = float(np.mean(lim[win]))
    out["force_ratio"] = float(np.mean(fx[win] / lim[win]))
    out["force_ratio_max"] = float(np.max(fx / lim))
    out["n_force_samples"] = int(np.count_nonzero(win))
    ic = tuple(int(np.argmin(np.abs(c - s / 2))) for c, s in zip((x, y, z), size))
    out["centre_cell"] = list(ic)
    out["centre_eps"] = float(np.mean(data[in_win, 0][:, ic[0], ic[1], ic[2]]))
    out["centre_eps_t0"] = float(data[0, 0][ic])
    out["centre_eps_change"] = out["centre_eps"] - out["centre_eps_t0"]
    speed = np.sqrt(np.sum(data[in_win, 1:4] ** 2, axis=1))
    out["mean_speed_over_v0"] = float(np.mean(speed)) / v0
    out["max_speed_over_v0"] = float(np.max(speed)) / v0
    return out


def run_case(overrides, tiny: bool) -> dict:
    """One run of the paper box with ``overrides``; its observables, time and solver counts."""
    scene = make_scene(overrides, tiny)
    window = WINDOW_TINY if tiny else WINDOW
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = Simulation(scene, progress=False)
    store = MemoryStorage()
    rec = {"overrides": list(overrides), "grid": list(sim.grid.shape),
           "gdot_min": scene.material.gdot_min, "mu_cap": scene.material.mu_cap,
           "ok": False, "reason": "", "limits": dict(sim.limits)}
    t0 = time.perf_counter()
    try:
        with np.errstate(all="ignore"):
            res = sim.run(extra_trackers=[store.tracker(scene.run.save_every)])
    except (SimulationUnstable, ConvergenceError, FloatingPointError, ValueError) as exc:
        rec["reason"] = f"{type(exc).__name__}: {str(exc)[:200]}"
        rec["wall_s"] = time.perf_counter() - t0
        return rec
    rec["wall_s"] = res.wall_time
    si = res.info.get("solver", {}).get("semi_implicit", {})
    rec["steps"] = si.get("steps")
    rec["picard_total"] = si.get("picard_total")
    rec["mass_drift"] = float(res.trackers["mass_drift"].values[-1])
    times = np.asarray(store.times, dtype=float)
    data = np.asarray(store.data, dtype=float)
    rec["stored_times"] = len(times)
    rec["observables"] = observables(sim, times, data, window)
    rec["ok"] = bool(np.all(np.isfinite(data)))
    return rec


def file_observables(path, window: float | None = None, regular_only: bool = True) -> dict:
    """The observables of a stored run (an output file of ``pde-powder run`` or of the
    fine-grid benchmark), over its last ``window`` s (default: one wall period, the results
    page's second period T <= t <= 2T of a two-period run).

    ``regular_only`` keeps only the states on the scene's ``run.save_every`` grid: a run
    continued in pieces also stores the state where each piece stopped, which would weigh
    the averages towards those times. ``centre_eps_t0`` is taken from the scene's initial
    state (a continued file may not hold t = 0). Added: ``stored_times_used`` (s), and at the
    last of them ``eps_min_end``, ``eps_max_end`` and ``cells_below_eps_min_end`` (cells
    below the material's eps_min)."""
    run = load_run(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = Simulation(run.scene, progress=False)
    times = np.asarray(run.times, dtype=float)
    keep = np.ones(len(times), dtype=bool)
    every = run.scene.run.save_every
    if regular_only and every:
        k = np.round(times / every)
        keep = np.abs(times - k * every) <= 1e-9 * max(every, float(np.max(np.abs(times))))
    data = np.concatenate([run.eps[keep, None], run.v[keep]], axis=1)
    times = times[keep]
    window = run.period if window is None else float(window)
    out = observables(sim, times, data, window)
    ic = tuple(out["centre_cell"])
    out["centre_eps_t0"] = float(sim.state0.data[(0,) + ic])
    out["centre_eps_change"] = out["centre_eps"] - out["centre_eps_t0"]
    eps_end = data[-1, 0]
    out["stored_times_used"] = times.tolist()
    out["eps_min_end"] = float(eps_end.min())
    out["eps_max_end"] = float(eps_end.max())
    eps_min = getattr(sim.scene.material, "eps_min", None)  # a Newtonian fluid has none
    out["cells_below_eps_min_end"] = (None if eps_min is None
                                      else int(np.count_nonzero(eps_end < eps_min)))
    return out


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


def run(tiny: bool = False, out_dir="benchmarks/results") -> dict:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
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
            "default_gdot_min": DEFAULT_GDOT_MIN,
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
    cache: dict[tuple, dict] = {}
    for param, runs in variations(tiny).items():
        rows = []
        for spec in runs:
            key = tuple(spec["overrides"])
            if key not in cache:
                cache[key] = run_case(spec["overrides"], tiny)
                r = cache[key]
                print(f"  {param:<9} {spec['label']:<16} {'ok' if r['ok'] else r['reason']} "
                      f"({r['wall_s']:.1f} s)", flush=True)
            rows.append({"label": spec["label"], "value": spec["value"],
                         "default": not spec["overrides"], **cache[key]})
        results["parameters"][param] = {"runs": rows}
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
    import argparse
    import json

    parser = argparse.ArgumentParser(prog="python -m benchmarks.sensitivity",
                                     description=file_observables.__doc__.split("\n\n")[0])
    parser.add_argument("file", help="output file (HDF5) of a run with both fields stored")
    parser.add_argument("--window", type=float, default=None,
                        help="averaging window at the end of the run, s (default: one period)")
    args = parser.parse_args()
    print(json.dumps(file_observables(args.file, args.window), indent=1))
