"""``paper-box`` on a fine grid for two wall periods: wall time and solver effort.

``python -m benchmarks fine_grid [--tiny]``

Full: the scene's default run (uncapped powder, adaptive ``semi-implicit`` stepper with the
implicit pressure, tolerance 1e-3, two periods 2T = 3.52 s) on 14 x 112 x 26 cells (2 mm,
the scene's default grid), once, with the numba threads the machine has; on the 2-core
machine it takes about 8 minutes (``docs/benchmarks.md``, "Fine grid"), so it is not part of CI.
Tiny (the CI test): 3 x 16 x 5 cells for T/16. ``FINE_GRID_CELLS`` / ``FINE_GRID_T_END``
in the environment override the grid (e.g. ``[28,224,51]``, the paper's 1 mm) and the end
time (s); ``FINE_GRID_NAME`` names the result files (default ``fine_grid``).
``FINE_GRID_OUT`` stores the states (every T/16) in that HDF5 file, and with it
``FINE_GRID_RESUME=1`` continues the run stored there from its last state (a long run in
pieces: stop one with Ctrl-C / SIGINT or SIGTERM, the file keeps every stored state, the state of the
last accepted step, and each piece's wall time and solver counts as ``segments``, which the
JSON reports with their sum).
``FINE_GRID_NONLINEAR`` (``picard``, ``newton`` or ``auto``) sets ``run.nonlinear``, also
for one piece of a resumed run; ``FINE_GRID_PRECONDITIONER`` (a registered name, e.g.
``sgs``) sets ``run.preconditioner``; ``FINE_GRID_SET`` adds further ``key=value`` scene overrides
separated by ``;`` (e.g. ``run.picard_tol=3e-3``).

Progress (simulated time, wall time) is printed at every stored state. Reported: wall time of the run and, apart, the warm-up (numba compile + first steps on a
tiny grid), steps, accepted step range, Picard and GMRES totals, rejected steps, steps
accepted at the last halving, mass drift, and the device's observables at the end (x force
on the moving walls, max |v| / v0, centre eps). Writes ``fine_grid.json`` and
``fine_grid.png`` (the accepted step sizes over time).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np
from pde.trackers import CallbackTracker

from pde_powder.io import read_output
from pde_powder.scene import load_scene
from pde_powder.scene.builtins import T, V0
from pde_powder.simulation import Simulation

from ._common import finish
from .stepper_comparison import _fmt_list, machine_info

FULL = {"grid": [14, 112, 26], "t_end": 2 * T}
TINY = {"grid": [3, 16, 5], "t_end": T / 16}
TRACKERS = 'diagnostics.trackers=["mass_drift","max_speed","wall_force","instability_guard"]'


def _scene(grid, t_end, *overrides):
    """``paper-box`` on ``grid`` to ``t_end`` (s), stored every T/16, with the device
    trackers and no progress bar; ``overrides`` are further ``key=value`` strings."""
    return load_scene("paper-box", [f"grid.cells={_fmt_list(grid)}", f"run.t_end={t_end!r}",
                                    f"run.save_every={min(T / 16, t_end)!r}", TRACKERS,
                                    "diagnostics.progress=false", *overrides])


def run(tiny: bool = False, out_dir="benchmarks/results", *, grid=None, t_end=None,
        store=None, resume=None) -> dict:
    """Run the case; returns the dict written to ``fine_grid.json``. ``grid``, ``t_end``
    (s), ``store`` (HDF5 path) and ``resume`` default to the environment variables above
    (not read in tiny mode)."""
    spec = dict(TINY if tiny else FULL)
    env = {} if tiny else os.environ
    if grid is None and env.get("FINE_GRID_CELLS"):
        grid = json.loads(env["FINE_GRID_CELLS"])
    if t_end is None and env.get("FINE_GRID_T_END"):
        t_end = float(env["FINE_GRID_T_END"])
    spec["grid"] = spec["grid"] if grid is None else list(grid)
    spec["t_end"] = spec["t_end"] if t_end is None else float(t_end)
    store = env.get("FINE_GRID_OUT") or None if store is None else store
    if resume is None:
        resume = env.get("FINE_GRID_RESUME", "") not in ("", "0")
    resume = bool(store) and resume
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t0, load0 = time.perf_counter(), list(os.getloadavg())
    Simulation(_scene([2, 6, 3], T / 256), progress=False).run()  # compile (cached on disk)
    warm_up = time.perf_counter() - t0
    # FINE_GRID_NONLINEAR: run.nonlinear of this piece (a resumed piece may switch it)
    nonlinear = env.get("FINE_GRID_NONLINEAR")
    extra = [f'run.nonlinear="{nonlinear}"'] if nonlinear else []
    preconditioner = env.get("FINE_GRID_PRECONDITIONER")
    extra += [f'run.preconditioner="{preconditioner}"'] if preconditioner else []
    extra += [item for item in env.get("FINE_GRID_SET", "").split(";") if item.strip()]
    sim = Simulation(_scene(spec["grid"], spec["t_end"], *extra), store, progress=False,
                     resume=resume)
    t_start = time.perf_counter()

    def progress(state, t):
        # a run stopped early still shows how far it got
        print(f"  t = {t:.4f} s of {spec['t_end']:.4g} s after {time.perf_counter() - t_start:.1f} s "
              "wall", flush=True)

    # on the stored times' grid also after a resume from an interrupt between them
    every = sim.interrupts(min(T / 16, spec["t_end"]))
    res = sim.run([CallbackTracker(progress, interrupts=every)])
    st = res.info["solver"]["semi_implicit"]
    def last(name):
        # a short piece (FINE_GRID_T_END) may end before a tracker's first record
        values = res.trackers[name].values
        return values[-1] if values else None

    wf = last("wall_force")
    centre = tuple(n // 2 for n in sim.grid.shape)
    hist = st["history"]
    out = {
        "benchmark": "fine_grid", "tiny": bool(tiny), "machine": machine_info(),
        "grid": spec["grid"], "cells": int(np.prod(spec["grid"])),
        "cell_size_mm": [1e3 * d for d in sim.grid.discretization], "t_end_s": spec["t_end"],
        "threads": sim.threads, "openblas_threads_env": os.environ.get("OPENBLAS_NUM_THREADS"),
        "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY"), "warm_up_s": warm_up, "wall_s": res.wall_time,
        "preconditioner": sim.scene.run.preconditioner, "nonlinear": sim.scene.run.nonlinear,
        "picard_tol": sim.scene.run.picard_tol, "overrides": extra,
        "steps": st["steps"], "rejected": st["rejected"], "dt_min_s": st["dt_min_used"],
        "dt_max_s": st["dt_max_used"], "picard_total": st["picard_total"],
        "gmres_total": st["gmres_total"], "picard_unconverged": st["accepted_unconverged"],
        "retries": st["retries"], "precond_setups": st["precond_setups"],
        "limits_s": sim.limits, "mass_drift": last("mass_drift"),
        "max_speed_over_v0": float(np.sqrt((res.state.data[1:] ** 2).sum(axis=0)).max()) / V0,
        "wall_force_x_N": None if wf is None else {side: wf[side][0] for side in ("y_lo", "y_hi")},
        "centre_eps": float(res.state.data[(0,) + centre]),
        "history": [list(h) for h in hist],
    }
    out["wall_min"] = out["wall_s"] / 60
    ctl = res.info.get("controller", {})
    out.update(t_start_s=sim.t_start, t_final_s=ctl.get("t_final"),
               successful=bool(ctl.get("successful", False)))
    if sim.output is not None:
        segments = read_output_segments(sim.output)
        out["segments"] = segments
        out["segments_wall_s"] = sum(seg["wall_time_s"] for seg in segments)
        out["segments_gmres_total"] = sum(seg.get("gmres_total", 0) for seg in segments)
    print(f"paper-box {spec['grid']} to t = {spec['t_end']:.4g} s: {out['wall_s']:.1f} s "
          f"({out['wall_min']:.2f} min; warm-up {warm_up:.1f} s, {sim.threads} threads), "
          f"{out['steps']} steps (dt {out['dt_min_s']:.2e}..{out['dt_max_s']:.2e} s), "
          f"{out['picard_total']} Picard / {out['gmres_total']} GMRES iterations, "
          f"mass drift {out['mass_drift'] if out['mass_drift'] is not None else float('nan'):.2e}")
    # another grid or end time goes to its own file, so the 2 mm result is not overwritten
    name = os.environ.get("FINE_GRID_NAME", "fine_grid") if not tiny else "fine_grid"
    return finish(name, out, out_dir, plot, t0=t0, load0=load0)


def read_output_segments(path) -> list[dict]:
    """The ``segments`` (one per run that wrote the file) of an output file."""
    storage = read_output(path)
    try:
        return list(storage.info.get("segments", []))
    finally:
        storage.close()


def plot(out: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    h = np.array([row for row in out["history"] if row[2] > 0], dtype=float)
    fig, ax = plt.subplots(figsize=(6, 3.5))
    if len(h):
        ax.semilogy(h[:, 0], h[:, 1], ".", ms=3)
    ax.axhline(out["limits_s"]["acoustic"], color="0.5", ls=":", label="acoustic limit (t = 0)")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("step tried (s), Picard converged")
    ax.set_title(f"paper-box {out['grid']}: {out['wall_s']:.0f} s wall, {out['steps']} steps")
    ax.legend(fontsize=7)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
