"""Cost per stored state of output that survives a hard kill.

``python -m benchmarks storage [--tiny]``

Stores ``N_STATES`` states through three storages and times each ``append`` (one stored
state, what a run's storage tracker does at every ``save_every``):

* ``py-pde``: :class:`pde.FileStorage` as py-pde opens it by default (the file stays open
  while the run writes; a run killed with SIGKILL leaves it unreadable);
* ``kill-safe``: :class:`pde_powder.io.killsafe.KillSafeStorage`, what ``run`` writes: every
  state a change committed by renaming a flushed file over the output, with ``fsync``
  (:data:`pde_powder.io.atomic.DURABLE`, so a power cut or a lost node keeps it too);
* ``kill-safe, no fsync``: the same without ``fsync`` (a killed process cannot lose what
  it handed to the kernel, but a lost node can).

States are ``(4, nx, ny, nz)`` float64 arrays of uniform random numbers (gzip hardly
shrinks them: the worst case for the bytes written) on two grids: ``small`` (4 x 16 x 6,
12 kB per state) and ``2 mm`` (the 2 mm glycerin-box and paper-box grid, 14 x 112 x 26,
1.3 MB per state). The storages take turns within each of ``REPEATS`` repeats (the
machine is shared). Per storage and grid, medians over the repeats of: ``per_state_s``
(``per_state_cpu_s``), each repeat's median append, wall (CPU) time; ``end_s``, what
follows the last state (``end_writing``, and for kill-safe ``mark_output``: a change of
a file without a spare, one copy of the file); ``total_per_state_s``
(``total_cpu_per_state_s``), all appends and the end over the number of states. py-pde
compresses a state when HDF5 evicts it from its chunk cache, often at the end, so its
appends alone look cheaper than they are: ``overhead_per_state_s`` (kill-safe minus
py-pde) compares the totals.

Writes ``storage.json`` and ``storage.png`` (ms per stored state).
"""

from __future__ import annotations

import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import pde

from pde_powder.io import atomic, mark_output
from pde_powder.io.killsafe import KillSafeStorage

from ._common import finish
from .stepper_comparison import machine_info

GRIDS = {"small": (4, 16, 6), "2 mm": (14, 112, 26)}
N_STATES, REPEATS = 20, 5
N_STATES_TINY, REPEATS_TINY = 4, 2
METHODS = ("py-pde", "kill-safe", "kill-safe, no fsync")


def _storage(method: str, path: Path):
    if method == "py-pde":
        return pde.FileStorage(str(path), write_mode="truncate")
    return KillSafeStorage(path, info={"scene_toml": ""}, write_mode="truncate")


def time_one(method: str, cells, n_states: int, folder: Path) -> dict:
    """Store ``n_states`` random states with ``method``; seconds per append and at the end."""
    grid = pde.CartesianGrid([(0.0, 1.0)] * 3, list(cells))
    rng = np.random.default_rng(0)
    states = []
    for _ in range(n_states):
        d = rng.random((4, *cells))
        states.append(pde.FieldCollection([pde.ScalarField(grid, d[0]),
                                           pde.VectorField(grid, d[1:])]))
    path = folder / f"{method.replace(', ', '-').replace(' ', '_')}.h5"
    durable = atomic.DURABLE
    atomic.DURABLE = method != "kill-safe, no fsync"
    try:
        st = _storage(method, path)
        st.start_writing(states[0])
        appends, cpu = [], []
        for k, state in enumerate(states):
            t0, c0 = time.perf_counter(), time.process_time()
            st.append(state, 0.1 * k)
            appends.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        t0, c0 = time.perf_counter(), time.process_time()
        st.end_writing()
        st.close()
        if method != "py-pde":
            mark_output(path, {"stop_reason": "finished"})
        end, end_cpu = time.perf_counter() - t0, time.process_time() - c0
    finally:
        atomic.DURABLE = durable
    size = path.stat().st_size
    path.unlink()
    # the first append also creates the dataset's chunk index: not a typical state
    return {"append_s": statistics.median(appends[1:] or appends), "end_s": end,
            "append_cpu_s": statistics.median(cpu[1:] or cpu),
            "total_per_state_s": (sum(appends) + end) / n_states,
            "total_cpu_per_state_s": (sum(cpu) + end_cpu) / n_states, "file_bytes": size}


def run(tiny: bool = False, out_dir="benchmarks/results") -> dict:
    """Time the storages; returns the dict written to ``storage.json``."""
    t0, load0 = time.perf_counter(), list(os.getloadavg())
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    n_states, repeats = (N_STATES_TINY, REPEATS_TINY) if tiny else (N_STATES, REPEATS)
    grids = {}
    # next to the output a run writes: the same file system (tmpfs would hide fsync)
    with tempfile.TemporaryDirectory(dir=out_dir) as tmp:
        for label, cells in GRIDS.items():
            samples = {m: [] for m in METHODS}
            for _ in range(repeats):
                for method in METHODS:
                    samples[method].append(time_one(method, cells, n_states, Path(tmp)))
            methods = {}
            for method, rows in samples.items():
                methods[method] = {
                    "per_state_s": statistics.median(r["append_s"] for r in rows),
                    "per_state_cpu_s": statistics.median(r["append_cpu_s"] for r in rows),
                    "end_s": statistics.median(r["end_s"] for r in rows),
                    "total_per_state_s": statistics.median(r["total_per_state_s"] for r in rows),
                    "total_cpu_per_state_s": statistics.median(r["total_cpu_per_state_s"]
                                                               for r in rows),
                    "per_state_samples_s": [r["append_s"] for r in rows],
                    "file_bytes": rows[-1]["file_bytes"]}
            base = methods["py-pde"]["total_per_state_s"]
            grids[label] = {
                "cells": list(cells), "state_bytes": 8 * 4 * int(np.prod(cells)),
                "methods": methods,
                "overhead_per_state_s": {m: methods[m]["total_per_state_s"] - base
                                         for m in METHODS[1:]}}
    results = {"machine": machine_info(), "n_states": n_states, "repeats": repeats,
               "tiny": tiny, "grids": grids}
    return finish("storage", results, out_dir, plot, table, t0=t0, load0=load0)


def table(results: dict) -> None:
    """Print ms per stored state and at the end, per grid and storage."""
    print(f"{'grid':8s} {'storage':22s} {'append ms':>10s} {'cpu ms':>7s} {'end ms':>7s} "
          f"{'total ms/state':>15s} {'cpu':>6s} {'file MB':>8s}")
    for label, g in results["grids"].items():
        for method, r in g["methods"].items():
            print(f"{label:8s} {method:22s} {1e3 * r['per_state_s']:10.2f} "
                  f"{1e3 * r['per_state_cpu_s']:7.2f} {1e3 * r['end_s']:7.1f} "
                  f"{1e3 * r['total_per_state_s']:15.2f} {1e3 * r['total_cpu_per_state_s']:6.2f} "
                  f"{r['file_bytes'] / 1e6:8.2f}")


def plot(results: dict, path: Path) -> None:
    """Bar chart: ms per stored state, per grid and storage."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = list(results["grids"])
    fig, axes = plt.subplots(1, len(labels), figsize=(4 * len(labels), 3.2))
    for ax, label in zip(np.atleast_1d(axes), labels):
        g = results["grids"][label]
        ms = [1e3 * g["methods"][m]["total_per_state_s"] for m in METHODS]
        ax.bar(range(len(METHODS)), ms, color=["0.6", "C0", "C1"])
        ax.set_xticks(range(len(METHODS)), METHODS, rotation=15, fontsize=8)
        ax.set_ylabel("ms per stored state (with the end)")
        ax.set_title(f"{label} {tuple(g['cells'])}, {g['state_bytes'] / 1e6:.2g} MB/state",
                     fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
