"""Cost per stored state of the tracker records and the XDMF sidecar.

``python -m benchmarks.output_records [--tiny]``

Stores ``N_STATES`` random states (as :mod:`benchmarks.storage` does) through the
kill-safe storage three ways and times each ``append``: ``states only`` (no hooks),
``+ xdmf`` (the views of :mod:`pde_powder.io.xdmf` and the rewritten ``.xdmf``, what every
output file gets) and ``+ xdmf + records`` (also the records of seven trackers with 10
tracker times per stored state, 40 columns in all, and the CSV rewritten, what ``run``
writes). Medians over ``REPEATS`` repeats of each repeat's median append (wall s), the
methods taking turns. Writes ``output_records.json`` and ``output_records.png``.
"""

from __future__ import annotations

import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pde

from pde_powder.io.killsafe import KillSafeStorage
from pde_powder.io.tracker_records import TrackerRecorder
from pde_powder.io.xdmf import XdmfWriter

from ._common import finish
from .stepper_comparison import machine_info

GRIDS = {"small": (4, 16, 6), "2 mm": (14, 112, 26)}
N_STATES, REPEATS = 20, 5
N_STATES_TINY, REPEATS_TINY = 4, 2
METHODS = ("states only", "+ xdmf", "+ xdmf + records")
PER_STATE = 10  # tracker times per stored state


class _Series:
    """A stand-in tracker: ``times`` and ``values`` grown by the benchmark."""

    def __init__(self, make):
        self.times, self.values, self.make = [], [], make


def _trackers():
    rng = np.random.default_rng(1)
    return {
        "mass_drift": _Series(lambda: float(rng.normal())),
        "max_speed": _Series(lambda: float(rng.random())),
        "kinetic_energy": _Series(lambda: float(rng.random())),
        "instability_guard": _Series(lambda: True),
        "stable_dt": _Series(lambda: {k: float(rng.random()) for k in
                                      ("advective", "acoustic", "viscous", "solver_dt")}),
        "wall_force": _Series(lambda: {s: rng.normal(size=3).tolist() for s in
                                       ("x_lo", "x_hi", "y_lo", "y_hi", "z_lo", "z_hi")}),
        "probes": _Series(lambda: {"a": dict(zip(("eps", "v_x", "v_y", "v_z"),
                                                 rng.random(4).tolist()))}),
    }


def time_one(method: str, cells, n_states: int, folder: Path) -> dict:
    """Seconds per append of ``n_states`` random states stored with ``method``."""
    grid = pde.CartesianGrid([(0.0, 1.0)] * 3, list(cells))
    rng = np.random.default_rng(0)
    states = [pde.FieldCollection([pde.ScalarField(grid, d[0]), pde.VectorField(grid, d[1:])])
              for d in (rng.random((4, *cells)) for _ in range(n_states))]
    path = folder / f"{method.replace(' ', '_').replace('+', 'p')}.h5"
    st = KillSafeStorage(path, info={"scene_toml": "", "fields": ["eps", "v"]},
                         write_mode="truncate")
    trackers = _trackers()
    if method != "states only":
        st.hooks.append(XdmfWriter())
    if method == "+ xdmf + records":
        st.hooks.insert(0, TrackerRecorder(trackers, path))
    st.start_writing(states[0])
    appends = []
    for k, state in enumerate(states):
        for j in range(PER_STATE):
            for tr in trackers.values():
                tr.times.append(0.1 * (k + j / PER_STATE))
                tr.values.append(tr.make())
        t0 = time.perf_counter()
        st.append(state, 0.1 * k)
        appends.append(time.perf_counter() - t0)
    st.end_writing()
    st.close()
    size = path.stat().st_size
    for p in path.parent.glob(path.stem + "*"):
        p.unlink()
    return {"append_s": statistics.median(appends[1:] or appends), "file_bytes": size}


def run(tiny: bool = False, out_dir="benchmarks/results") -> dict:
    """Time the three ways; returns the dict written to ``output_records.json``."""
    t0, load0 = time.perf_counter(), list(os.getloadavg())
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    n_states, repeats = (N_STATES_TINY, REPEATS_TINY) if tiny else (N_STATES, REPEATS)
    grids = {}
    with tempfile.TemporaryDirectory(dir=out_dir) as tmp:
        for label, cells in GRIDS.items():
            samples = {m: [] for m in METHODS}
            for _ in range(repeats):
                for method in METHODS:
                    samples[method].append(time_one(method, cells, n_states, Path(tmp)))
            methods = {m: {"per_state_s": statistics.median(r["append_s"] for r in rows),
                           "file_bytes": rows[-1]["file_bytes"]}
                       for m, rows in samples.items()}
            base = methods["states only"]["per_state_s"]
            grids[label] = {"cells": list(cells), "methods": methods,
                            "extra_per_state_s": {m: methods[m]["per_state_s"] - base
                                                  for m in METHODS[1:]}}
    results = {"machine": machine_info(), "n_states": n_states, "repeats": repeats,
               "tracker_times_per_state": PER_STATE, "tiny": tiny, "grids": grids}
    return finish("output_records", results, out_dir, plot, table, t0=t0, load0=load0)


def table(results: dict) -> None:
    """Print ms per stored state per grid and way."""
    for label, g in results["grids"].items():
        for method, r in g["methods"].items():
            extra = g["extra_per_state_s"].get(method)
            print(f"{label:6s} {method:18s} {1e3 * r['per_state_s']:8.2f} ms/state"
                  + (f"  (+{1e3 * extra:.2f} ms)" if extra is not None else "")
                  + f"  file {r['file_bytes'] / 1e6:.2f} MB")


def plot(results: dict, path: Path) -> None:
    """Bar chart: ms per stored state, per grid and way."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = list(results["grids"])
    fig, axes = plt.subplots(1, len(labels), figsize=(4 * len(labels), 3.2))
    for ax, label in zip(np.atleast_1d(axes), labels):
        g = results["grids"][label]
        ax.bar(range(len(METHODS)), [1e3 * g["methods"][m]["per_state_s"] for m in METHODS],
               color=["0.6", "C0", "C1"])
        ax.set_xticks(range(len(METHODS)), METHODS, rotation=15, fontsize=8)
        ax.set_ylabel("ms per stored state")
        ax.set_title(f"{label} {tuple(g['cells'])}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    run(tiny="--tiny" in sys.argv[1:])
