"""The semi-implicit stepper's linear solver, side by side: GMRES (ours or scipy's) x
preconditioner (``sgs``, ``jacobi``), on the paper box.

``python -u -m benchmarks linear_solver [--tiny]``

Full: ``paper-box`` on 28 x 224 x 51 cells (the paper's 1 mm grid) for its first
``T_END`` = 0.001 s (18 steps), each variant once, in one process, with the threads the
machine has. About 15 minutes on the 2-core machine. ``LINEAR_SOLVER_CELLS`` /
``LINEAR_SOLVER_T_END`` in the environment override the grid and the end time (s).
Tiny (the CI test): 3 x 16 x 5 cells to T/64.

Reported per variant: wall time of the run (numba compile excluded: a warm-up run first),
steps, Picard and GMRES iterations, ms per GMRES iteration, and the largest difference of
the final velocity from the first variant's, relative to its max |v| (the variants solve
the same systems to the same tolerance, so it is of the order of that tolerance). Writes
``linear_solver.json`` and ``linear_solver.png``.
"""

from __future__ import annotations

import json
import os
import time

import numpy as np

from pde_powder.scene.builtins import T
from pde_powder.simulation import Simulation

from ._common import finish
from .fine_grid import _scene
from .stepper_comparison import machine_info

VARIANTS = (("numba", "sgs"), ("numba", "jacobi"), ("scipy", "jacobi"))
FULL = {"grid": [28, 224, 51], "t_end": 0.001}
TINY = {"grid": [3, 16, 5], "t_end": T / 64}


def run(tiny: bool = False, out_dir="benchmarks/results") -> dict:
    """Run every variant; returns the dict written to ``linear_solver.json``."""
    spec = dict(TINY if tiny else FULL)
    if not tiny and os.environ.get("LINEAR_SOLVER_CELLS"):
        spec["grid"] = json.loads(os.environ["LINEAR_SOLVER_CELLS"])
    if not tiny and os.environ.get("LINEAR_SOLVER_T_END"):
        spec["t_end"] = float(os.environ["LINEAR_SOLVER_T_END"])
    t0 = time.perf_counter()
    for krylov, pc in VARIANTS:  # compile every kernel the variants use (disk-cached)
        Simulation(_scene([2, 6, 3], T / 256, f'run.preconditioner="{pc}"'),
                   progress=False).run(solver_options={"krylov": krylov})
    rows, first = [], None
    for krylov, pc in VARIANTS:
        sim = Simulation(_scene(spec["grid"], spec["t_end"], f'run.preconditioner="{pc}"'),
                         progress=False)
        res = sim.run(solver_options={"krylov": krylov})
        st = res.info["solver"]["semi_implicit"]
        v = res.state.data[1:]
        first = v if first is None else first
        row = {"krylov": krylov, "preconditioner": pc, "wall_s": res.wall_time,
               "steps": st["steps"], "picard_total": st["picard_total"],
               "gmres_total": st["gmres_total"],
               "ms_per_gmres": 1e3 * res.wall_time / max(st["gmres_total"], 1),
               "dv_rel": float(np.abs(v - first).max() / max(np.abs(first).max(), 1e-300)),
               "mass_drift": float(res.trackers["mass_drift"].values[-1])}
        rows.append(row)
        print(f"  {krylov:5s} GMRES, {pc:6s}: {row['wall_s']:7.1f} s, {row['steps']} steps, "
              f"{row['picard_total']} Picard, {row['gmres_total']} GMRES "
              f"({row['ms_per_gmres']:.1f} ms each), dv {row['dv_rel']:.1e}", flush=True)
    out = {"benchmark": "linear_solver", "tiny": bool(tiny), "machine": machine_info(),
           "grid": spec["grid"], "t_end_s": spec["t_end"], "threads": sim.threads,
           "variants": rows}
    return finish("linear_solver", out, out_dir, plot, t0=t0, load0=list(os.getloadavg()))


def plot(out: dict, path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = out["variants"]
    labels = [f"{r['krylov']}\n{r['preconditioner']}" for r in rows]
    fig, ax = plt.subplots(figsize=(5, 3.2))
    ax.bar(labels, [r["wall_s"] for r in rows])
    for i, r in enumerate(rows):
        ax.text(i, r["wall_s"], f"{r['gmres_total']} its", ha="center", va="bottom", fontsize=7)
    ax.set_ylabel("wall (s)")
    ax.set_title(f"paper-box {out['grid']} to {out['t_end_s']:g} s: GMRES x preconditioner",
                 fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
