"""``paper-box``: the adaptive semi-implicit step tolerance against accuracy and run time.

``python -m benchmarks tolerance [--tiny]``

Full (about 6 min on one thread): the scene default (uncapped powder, adaptive
``semi-implicit``, implicit pressure) on 7 x 56 x 13 cells (4 mm) for two wall periods at
``run.tolerance`` = 1e-2, 3e-3, 1e-3 (the default) and a reference at 1e-4, side by side in
one process, one run each (the runs are deterministic; the wall times are single
measurements, with the load averages recorded). Tiny (the CI test): 3 x 16 x 5 cells for
T/8, tolerances 1e-2 and 1e-3 against 1e-4.

Reported per tolerance: wall time, steps, rejected steps, Picard and GMRES iterations, and
against the reference:

- ``dv``: ``max|v - v_ref| / max|v_ref|`` of the final state;
- ``deps``: ``max|eps - eps_ref|`` of the final state;
- ``dF``: the largest difference of the x force on the y = 0 wall over the stored times,
  relative to the largest reference force.

Writes ``tolerance.json`` and ``tolerance.png`` (errors and wall time against tolerance).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from pde_powder.scene.builtins import T
from pde_powder.simulation import Simulation

from ._common import finish
from .fine_grid import _scene
from .stepper_comparison import machine_info

FULL = {"grid": [7, 56, 13], "t_end": 2 * T, "tolerances": [1e-2, 3e-3, 1e-3], "reference": 1e-4}
TINY = {"grid": [3, 16, 5], "t_end": T / 8, "tolerances": [1e-2, 1e-3], "reference": 1e-4}


def _run(grid, t_end, tol) -> dict:
    res = Simulation(_scene(grid, t_end, f"run.tolerance={tol!r}"), progress=False).run()
    st = res.info["solver"]["semi_implicit"]
    force = res.trackers["wall_force"]
    return {"tolerance": tol, "wall_s": res.wall_time, "steps": st["steps"],
            "rejected": st["rejected"], "picard": st["picard_total"], "gmres": st["gmres_total"],
            "mass_drift": res.trackers["mass_drift"].values[-1],
            "force_times": [float(t) for t in force.times],
            "force_x": [float(v["y_lo"][0]) for v in force.values],
            "state": res.state.data.copy()}


def run(tiny: bool = False, out_dir="benchmarks/results") -> dict:
    """Run the sweep; returns the dict written to ``tolerance.json``."""
    spec = TINY if tiny else FULL
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    load0 = list(os.getloadavg())
    _run([2, 6, 3], T / 256, 1e-2)  # compile (cached on disk) outside the timed runs
    ref = _run(spec["grid"], spec["t_end"], spec["reference"])
    v_ref, f_ref = ref["state"][1:], np.array(ref["force_x"])
    rows = []
    for tol in spec["tolerances"]:
        r = _run(spec["grid"], spec["t_end"], tol)
        f = np.array(r["force_x"])
        n = min(len(f), len(f_ref))
        r["dv"] = float(np.abs(r["state"][1:] - v_ref).max() / np.abs(v_ref).max())
        r["deps"] = float(np.abs(r["state"][0] - ref["state"][0]).max())
        r["dF"] = float(np.abs(f[:n] - f_ref[:n]).max() / np.abs(f_ref[:n]).max())
        del r["state"]
        rows.append(r)
    del ref["state"]
    out = {"benchmark": "tolerance", "tiny": bool(tiny), "machine": machine_info(),
           "grid": spec["grid"], "t_end_s": spec["t_end"], "reference": ref, "runs": rows}
    return finish("tolerance", out, out_dir, plot, table, t0=t0, load0=load0)


def table(out: dict) -> None:
    ref = out["reference"]
    print(f"paper-box {out['grid']} to t = {out['t_end_s']:.4g} s; reference tolerance "
          f"{ref['tolerance']:g}: {ref['wall_s']:.1f} s, {ref['steps']} steps")
    print(f"{'tolerance':>10} {'wall s':>8} {'steps':>6} {'rejected':>8} {'GMRES':>8} "
          f"{'dv':>8} {'deps':>9} {'dF':>8}")
    for r in out["runs"]:
        print(f"{r['tolerance']:>10g} {r['wall_s']:>8.1f} {r['steps']:>6d} {r['rejected']:>8d} "
              f"{r['gmres']:>8d} {r['dv']:>8.2%} {r['deps']:>9.2e} {r['dF']:>8.2%}")


def plot(out: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tol = [r["tolerance"] for r in out["runs"]]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.5))
    ax1.loglog(tol, [max(r["dv"], 1e-16) for r in out["runs"]], "o-", label="final v")
    ax1.loglog(tol, [max(r["dF"], 1e-16) for r in out["runs"]], "s-", label="wall-force history")
    ax1.set_xlabel("run.tolerance")
    ax1.set_ylabel("difference to the 1e-4 run (relative)")
    ax1.legend(fontsize=7)
    ax1.grid(True, which="both", alpha=0.3)
    ax2.semilogx(tol, [r["wall_s"] for r in out["runs"]], "o-")
    ax2.axhline(out["reference"]["wall_s"], color="0.5", ls=":", label="reference (1e-4)")
    ax2.set_xlabel("run.tolerance")
    ax2.set_ylabel("wall time (s)")
    ax2.legend(fontsize=7)
    ax2.grid(True, which="both", alpha=0.3)
    fig.suptitle(f"paper-box {out['grid']}, t_end = {out['t_end_s']:.3g} s")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
