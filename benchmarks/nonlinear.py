"""Picard, Newton and auto (``run.nonlinear``) on ``paper-box``, in the two regimes of the run.

``python -m benchmarks nonlinear [--tiny]``

Full (about 30 min on the 2-core machine): 14 x 112 x 26 cells (2 mm), adaptive
semi-implicit stepper with the implicit pressure (the scene's default run), side by side in
one process:

- ``start``: from rest, the walls starting impulsively, 0 -> 0.44 s (T/4);
- ``developed``: from the state at t = 0.44 s (computed once with Picard and stored), to the
  next wall switch at 0.88 s: the flow between two switches, where Picard stalls on a few
  wall cells. The resumed run goes on with the step the stored piece proposed;
- ``switch``: from the state at the first wall switch, t = T/2 = 0.88 s (the same stored
  Picard run, continued), to 0.99 s (T/16 after it): the walls reverse, the step falls by
  orders of magnitude and climbs back, and Newton's tangent of the nonsmooth law can
  mislead (the 1 mm run spent about 1300 s on each such 0.11 s).

Each regime runs ``repeats`` times per solver (2; tiny 1), the solvers alternating within
each repeat, after a warm-up (numba compile and first steps on a tiny grid, reported
apart); ``wall_s`` is the median over the repeats, the counts are those of the first repeat
(the runs are deterministic). Reported: wall time, steps (rejected), nonlinear iterations (Newton
steps among them), Newton solves dropped at their GMRES budget, attempts auto kept
Picard-only after a drop, GMRES iterations, and the
largest difference of the final states (v relative to the wall speed, eps). Tiny (the CI
test): 3 x 16 x 5 cells, 0 -> T/32, T/32 -> T/16 and T/2 -> T/2 + T/64. Writes ``nonlinear.json`` and
``nonlinear.png``.
"""

from __future__ import annotations

import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from pde_powder.scene.builtins import T, V0
from pde_powder.simulation import Simulation

from ._common import finish
from .fine_grid import _scene
from .stepper_comparison import machine_info

#: regime -> (t_start, t_end) in s; a regime with t_start > 0 resumes a stored Picard state
FULL = {"grid": [14, 112, 26], "repeats": 2,
        "regimes": {"start": (0.0, T / 4), "developed": (T / 4, T / 2),
                    "switch": (T / 2, T / 2 + T / 16)}}
TINY = {"grid": [3, 16, 5], "repeats": 1,
        "regimes": {"start": (0.0, T / 32), "developed": (T / 32, T / 16),
                    "switch": (T / 2, T / 2 + T / 64)}}
SOLVERS = ("picard", "newton", "auto")


def _one(grid, t_end, nonlinear, save_every, store=None) -> tuple[dict, np.ndarray]:
    """Run to ``t_end`` (s), resumed from ``store`` when given; (row, final state)."""
    scene = _scene(grid, t_end, f'run.nonlinear="{nonlinear}"', f"run.save_every={save_every!r}")
    sim = Simulation(scene, store, progress=False, resume=store is not None)
    t0 = time.perf_counter()
    res = sim.run()
    wall = time.perf_counter() - t0
    st = res.info["solver"]["semi_implicit"]
    row = {"nonlinear": nonlinear, "t_start_s": sim.t_start, "t_end_s": t_end, "wall_s": wall,
           "steps": st["steps"], "rejected": st["rejected"],
           "iterations": st["picard_total"], "newton_steps": st["newton_steps"],
           "newton_dropped": st["newton_dropped"], "newton_waited": st["newton_waited"],
           "gmres_total": st["gmres_total"],
           "mass_drift": res.trackers["mass_drift"].values[-1]}
    return row, res.state.data.copy()


def _start_states(grid, times, save_every, tmp) -> dict:
    """Picard states at ``times`` (s, > 0), not timed: one run from rest, each file continuing
    a copy of the one before; {time: file}."""
    files, prev = {}, None
    for t in sorted(set(times)):
        path = Path(tmp) / f"start_{len(files)}.h5"
        if prev is not None:
            shutil.copy(prev, path)
        Simulation(_scene(grid, t, f"run.save_every={save_every!r}"), path, progress=False,
                   resume=prev is not None).run()
        files[t] = prev = path
    return files


def run(tiny: bool = False, out_dir="benchmarks/results") -> dict:
    """Run every regime with every solver; returns the dict written to ``nonlinear.json``."""
    spec = TINY if tiny else FULL
    grid = spec["grid"]
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    for nl in SOLVERS:  # compile (cached on disk) outside the timings
        Simulation(_scene([2, 6, 3], T / 256, f'run.nonlinear="{nl}"'), progress=False).run()
    warm_up = time.perf_counter() - t0
    out = {"benchmark": "nonlinear", "tiny": bool(tiny), "machine": machine_info(),
           "grid": grid, "warm_up_s": warm_up, "repeats": spec["repeats"], "regimes": {}}
    regimes = spec["regimes"]
    # every run stores at the same interval, so the later regimes can resume
    save_every = min([T / 16] + [t for t, _ in regimes.values() if t > 0])
    with tempfile.TemporaryDirectory() as tmp:
        starts = _start_states(grid, [t for t, _ in regimes.values() if t > 0], save_every, tmp)
        for regime, (t_start, t_end) in regimes.items():
            rows, states, walls = {}, {}, {nl: [] for nl in SOLVERS}
            for _ in range(spec["repeats"]):
                for nl in SOLVERS:
                    store = None
                    if t_start > 0:
                        store = Path(tmp) / f"{nl}.h5"
                        shutil.copy(starts[t_start], store)
                    row, state = _one(grid, t_end, nl, save_every, store)
                    walls[nl].append(row["wall_s"])
                    rows.setdefault(nl, row)
                    states.setdefault(nl, state)
            for nl in SOLVERS:
                rows[nl]["wall_s"] = statistics.median(walls[nl])
                rows[nl]["wall_repeats_s"] = walls[nl]
            rows, states = [rows[nl] for nl in SOLVERS], [states[nl] for nl in SOLVERS]
            ref = states[0]
            for row, state in zip(rows, states):
                row["dv_over_v0"] = float(np.abs(state[1:] - ref[1:]).max()) / V0
                row["deps"] = float(np.abs(state[0] - ref[0]).max())
            for row in rows[1:]:
                row["speedup_vs_picard"] = rows[0]["wall_s"] / row["wall_s"]
            out["regimes"][regime] = rows
    return finish("nonlinear", out, out_dir, plot, table, t0=t0)


def table(out: dict) -> None:
    print(f"paper-box {out['grid']}, warm-up {out['warm_up_s']:.1f} s, wall: median of "
          f"{out.get('repeats', 1)} repeats")
    print("| regime | solver | wall | steps (rej) | iterations (Newton) | dropped | waited | "
          "GMRES | max dv / v0 | max deps |")
    for regime, rows in out["regimes"].items():
        for r in rows:
            print(f"| {regime} {r['t_start_s']:.3g}-{r['t_end_s']:.3g} s | {r['nonlinear']} | "
                  f"{r['wall_s']:.1f} s | {r['steps']} ({r['rejected']}) | {r['iterations']} "
                  f"({r['newton_steps']}) | {r['newton_dropped']} | {r.get('newton_waited', 0)} | "
                  f"{r['gmres_total']} | "
                  f"{r['dv_over_v0']:.1e} | {r['deps']:.1e} |")


def plot(out: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(8, 3.2))
    regimes = list(out["regimes"])
    x = np.arange(len(regimes))
    for ax, key, label in ((axes[0], "wall_s", "wall time (s)"),
                           (axes[1], "gmres_total", "GMRES iterations")):
        width = 0.8 / len(SOLVERS)
        for k, nl in enumerate(SOLVERS):
            vals = [out["regimes"][r][k][key] for r in regimes]
            ax.bar(x + (k - 0.5 * (len(SOLVERS) - 1)) * width, vals, width, label=nl)
        ax.set_xticks(x, regimes)
        ax.set_ylabel(label)
    axes[0].legend()
    fig.suptitle(f"paper-box {out['grid']}: Picard, Newton and auto")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
