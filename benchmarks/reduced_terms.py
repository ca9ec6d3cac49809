"""Reduced rates and compile caching: time per rate evaluation of the full fused kernel
against the scene-specialised variants, and the start-up time of a first run (compiles
the variant) against a second run (loads it from the disk cache).

Rate timing (one process, one numba thread, as :class:`~pde_powder.simulation.Simulation`
runs grids below 20 000 cells): for each case the scene's initial state is given a
smooth, non-trivial velocity (walls' direction along x, plus small y and z parts where
those components are evolved) and the full kernel and the variant are timed on the same
state and arguments, their repeats alternating: ``per_call_s`` is the median over
``repeats`` (9, tiny 3) of the mean time of ``calls`` evaluations (about 0.1 s per
repeat, tiny 0.01 s), after one untimed call whose time is reported separately as
``first_call_s`` (compile or cache load). The clock is the process CPU time
(``time.process_time``): on a shared machine it is far steadier than wall time, and with
one thread it is the time the evaluation needs. ``ratio`` is full / reduced from the
same run. ``fresh_per_call_s``: the same variant timed the same way in a fresh
interpreter that calls nothing else (median of 5 repeats). It differs from ``per_call_s``
for the small 1D rates (plates: 22-25 us fresh against 9 us, reproducibly; one unrelated
``np.zeros`` in the fresh interpreter brings it to 9 us, no page faults are involved and
the full kernel shows no such change: a heap-placement effect whose cause is not known),
so both are reported. A time step of an explicit
stepper costs its stage count (RK4: 4) rate evaluations plus py-pde's loop overhead.

Cases: ``paper-box`` (powder, 3D; the all-terms variant against the full kernel shows
the cost of the template itself, then no gravity, Stokes (no advection) and frozen eps);
``glycerin-box`` (Newtonian, no gravity); ``cross-section`` (the paper box with one
periodic cell along x: a 2D y-z section); ``plates`` and ``stokes`` (1D: one face loop,
two velocity components).

Start-up (``startup``): two fresh interpreters in a row with an empty cache folder
(``PDE_POWDER_CACHE`` set to a temporary directory), each importing pde_powder,
building the Simulation of the scene and evaluating its rate once; ``first_s`` and
``second_s`` are the wall times of that sequence inside each interpreter, so their
difference is the compile time that the cache saves. With ``--tiny`` the two interpreters
use the cache folder already in use (``cache_base()``), so they only check that the
start-up sequence runs.

Writes ``reduced_terms.json`` and ``reduced_terms.png`` into ``out_dir`` and prints
the table.
"""

from __future__ import annotations

import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numba
import numpy as np

from benchmarks._common import finish
from benchmarks.stepper_comparison import machine_info
from pde_powder.physics import cache_base
from pde_powder.physics import fv_kernel as K
from pde_powder.physics.rate_variants import specialised_rate
from pde_powder.scene import load_scene
from pde_powder.simulation import Simulation

_CROSS = ['walls.x_lo={kind="periodic"}', 'walls.x_hi={kind="periodic"}']

#: the paper box with the capped material and RK4 (its default, the uncapped semi-implicit
#: run, always uses the full kernel and refuses the Stokes / frozen-eps options)
_EXPLICIT = ('material={kind="powder",mu_cap=100.0}', 'run.stepper="runge-kutta"',
             "run.adaptive=false")
#: case -> (scene, overrides, tiny overrides, variants: label -> extra overrides)
CASES: dict[str, dict] = {
    "paper-box": {
        "scene": "paper-box", "overrides": list(_EXPLICIT), "tiny": ["grid.cells=[3,8,4]"],
        "variants": {"all terms": [], "no gravity": ["gravity=[0.0,0.0,0.0]",
                                                     'initial={kind="uniform"}'],
                     "stokes (no advection)": ["model.inertia=false"],
                     "frozen eps": ["model.incompressible=true"]},
    },
    "glycerin-box": {
        "scene": "glycerin-box", "overrides": [], "tiny": ["grid.cells=[3,8,4]"],
        "variants": {"newtonian, no gravity": []},
    },
    "cross-section": {
        "scene": "paper-box", "overrides": [*_EXPLICIT, "grid.cells=[1,40,9]", *_CROSS],
        "tiny": ["grid.cells=[1,8,4]"],
        "variants": {"2D y-z": []},
    },
    "plates": {
        "scene": "plates", "overrides": [], "tiny": ["grid.cells=[1,32,1]"],
        "variants": {"1D, 2 components": []},
    },
    "stokes": {
        "scene": "stokes", "overrides": [], "tiny": ["grid.cells=[1,32,1]"],
        "variants": {"1D, 2 components": []},
    },
}

STARTUP_CASES = {"plates": [], "paper-box": list(_EXPLICIT)}
STARTUP_TINY = {"plates": ["grid.cells=[1,32,1]"]}

_STARTUP_CHILD = """
import time
t0 = time.perf_counter()
import sys
from pde_powder.scene import load_scene
from pde_powder.simulation import Simulation
scene = load_scene(sys.argv[1], sys.argv[2:])
sim = Simulation(scene, progress=False)
rate = sim.pde.compiled_rate(sim.grid)
rate(sim.state0.data, 0.0, *sim.pde.kernel_args(sim.grid))
print(time.perf_counter() - t0)
"""


_FRESH_CHILD = """
import statistics, sys, time
import numba
numba.set_num_threads(1)
from benchmarks.reduced_terms import _probe_state, _simulation
sim = _simulation(sys.argv[1], sys.argv[3:])
rate = sim.pde.compiled_rate(sim.grid)
args = (_probe_state(sim), 0.1, *sim.pde.kernel_args(sim.grid))
rate(*args)
t0 = time.process_time()
for _ in range(3):
    rate(*args)
calls = max(1, int(float(sys.argv[2]) / max((time.process_time() - t0) / 3, 1e-7)))
means = []
for _ in range(5):
    t0 = time.process_time()
    for _ in range(calls):
        rate(*args)
    means.append((time.process_time() - t0) / calls)
print(statistics.median(means))
"""


def _fresh_per_call(scene_name: str, overrides, target_s: float) -> float:
    """Time per call (s) of the scene's compiled rate in a fresh interpreter."""
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    root = Path(__file__).resolve().parents[1]
    res = subprocess.run([sys.executable, "-c", _FRESH_CHILD, scene_name, repr(target_s),
                          *overrides], capture_output=True, text=True, check=True, env=env,
                         cwd=root)
    return float(res.stdout.split()[-1])


def _simulation(scene_name: str, overrides) -> Simulation:
    return Simulation(load_scene(scene_name, ["diagnostics.progress=false", *overrides]),
                      progress=False)


def _probe_state(sim: Simulation) -> np.ndarray:
    """The initial state with a smooth velocity in every evolved component."""
    terms, _ = sim.pde.rate_terms(sim.grid)
    data = sim.state0.data.copy()
    coords = [np.linspace(0.1, 0.9, n) for n in sim.grid.shape]
    x, y, z = np.meshgrid(*coords, indexing="ij")
    shape = np.sin(np.pi * y) * (1.0 + 0.2 * np.cos(np.pi * x) * np.cos(np.pi * z))
    for c, amp in enumerate((0.1, 0.01, 0.01)):
        if terms.components[c]:
            data[1 + c] = amp * shape
    return data


def _time_calls(fns: dict, args, target_s: float, repeats: int) -> dict:
    """name -> (first_call_s, per_call_s, calls) for the functions ``fns``, all called
    on ``args``; the repeats of the functions alternate, so that a change of the load
    of the machine hits all of them alike."""
    first, calls = {}, {}
    for name, fn in fns.items():
        t0 = time.perf_counter()
        fn(*args)
        first[name] = time.perf_counter() - t0  # wall time: compile or cache load
        t0 = time.process_time()
        for _ in range(3):
            fn(*args)
        once = max((time.process_time() - t0) / 3, 1e-7)
        calls[name] = max(1, int(target_s / once))
    means = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = time.process_time()
            for _ in range(calls[name]):
                fn(*args)
            means[name].append((time.process_time() - t0) / calls[name])
    return {name: (first[name], statistics.median(means[name]), calls[name]) for name in fns}


def bench_case(name: str, spec: dict, tiny: bool, repeats: int, target_s: float) -> dict:
    base = spec["overrides"] + (spec["tiny"] if tiny else [])
    full_sim = _simulation(spec["scene"], base + ["model.specialise=false"])
    state = _probe_state(full_sim)
    args = (state, 0.1, *full_sim.pde.kernel_args(full_sim.grid))
    ((first, per_call, calls),) = _time_calls({"full": K.evolution_rate}, args, target_s,
                                             repeats).values()
    rows = {"full kernel": {"key": "fv_kernel.evolution_rate", "first_call_s": first,
                            "per_call_s": per_call, "calls": calls, "ratio": 1.0}}
    ref = K.evolution_rate(*args)
    for label, extra in spec["variants"].items():
        sim = _simulation(spec["scene"], base + extra)
        terms, _ = sim.pde.rate_terms(sim.grid)
        vstate = _probe_state(sim)
        vargs = (vstate, 0.1, *sim.pde.kernel_args(sim.grid))
        # the full kernel on the variant's own arguments (gravity, state) as well, so
        # that each ratio compares the same inputs
        timed = _time_calls({"variant": specialised_rate(terms), "full": K.evolution_rate},
                            vargs, target_s, repeats)
        first_v, per_v, calls_v = timed["variant"]
        per_full_v = timed["full"][1]
        rows[label] = {"key": terms.key, "first_call_s": first_v, "per_call_s": per_v,
                       "calls": calls_v, "full_per_call_s": per_full_v,
                       "ratio": per_full_v / per_v,
                       "fresh_per_call_s": _fresh_per_call(spec["scene"], base + extra,
                                                           target_s)}
        if terms.is_full():
            rows[label]["max_abs_diff_to_full"] = float(
                np.max(np.abs(specialised_rate(terms)(*args) - ref)))
    return {"scene": spec["scene"], "overrides": base, "grid": list(full_sim.grid.shape),
            "cells": int(full_sim.grid.num_cells), "rows": rows}


def bench_startup(scene: str, overrides, cache_dir: str) -> dict:
    env = dict(os.environ, PDE_POWDER_CACHE=cache_dir, NUMBA_NUM_THREADS="1")
    env.pop("NUMBA_CACHE_DIR", None)
    root = Path(__file__).resolve().parents[1]
    times = []
    for _ in range(2):
        t0 = time.perf_counter()
        res = subprocess.run([sys.executable, "-c", _STARTUP_CHILD, scene, *overrides],
                             capture_output=True, text=True, check=True, env=env, cwd=root)
        times.append({"inside_s": float(res.stdout.split()[-1]),
                      "process_s": time.perf_counter() - t0})
    first, second = times
    return {"scene": scene, "overrides": list(overrides),
            "first_s": first["inside_s"], "second_s": second["inside_s"],
            "first_process_s": first["process_s"], "second_process_s": second["process_s"],
            "saved_s": first["inside_s"] - second["inside_s"]}


def print_table(results: dict) -> None:
    head = (f"{'case':<14} {'grid':<12} {'rate':<24} {'per call (us)':>13} "
            f"{'full (us)':>10} {'full/red.':>9} {'fresh (us)':>10} {'first call (s)':>14}")
    print(head)
    print("-" * len(head))
    for case, res in results["cases"].items():
        grid = "x".join(map(str, res["grid"]))
        for label, r in res["rows"].items():
            full = r.get("full_per_call_s", r["per_call_s"])
            fresh = f"{1e6 * r['fresh_per_call_s']:10.1f}" if "fresh_per_call_s" in r else (
                f"{'-':>10}")
            print(f"{case:<14} {grid:<12} {label:<24} {1e6 * r['per_call_s']:13.1f} "
                  f"{1e6 * full:10.1f} {r['ratio']:9.2f} {fresh} {r['first_call_s']:14.3f}")
    print()
    print(f"{'start-up':<14} {'first run (s)':>14} {'second run (s)':>15} {'saved (s)':>10}")
    for s in results["startup"]:
        print(f"{s['scene']:<14} {s['first_s']:14.2f} {s['second_s']:15.2f} "
              f"{s['saved_s']:10.2f}")


def plot(results: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(12, 4.5),
                                 gridspec_kw={"width_ratios": [3, 1]})
    labels, full, red = [], [], []
    for case, res in results["cases"].items():
        for label, r in res["rows"].items():
            if label == "full kernel":
                continue
            labels.append(f"{case}\n{label}")
            full.append(1e6 * r["full_per_call_s"])
            red.append(1e6 * r["per_call_s"])
    pos = np.arange(len(labels))
    ax.bar(pos - 0.2, full, 0.4, label="full kernel")
    ax.bar(pos + 0.2, red, 0.4, label="specialised")
    ax.set_yscale("log")
    ax.set_xticks(pos, labels, fontsize=7, rotation=30, ha="right")
    ax.set_ylabel("time per rate evaluation (us)")
    ax.legend()
    ax.grid(True, axis="y", which="both", alpha=0.3)
    st = results["startup"]
    pos = np.arange(len(st))
    bx.bar(pos - 0.2, [s["first_s"] for s in st], 0.4, label="first run (compile)")
    bx.bar(pos + 0.2, [s["second_s"] for s in st], 0.4, label="second run (cache)")
    bx.set_xticks(pos, [s["scene"] for s in st])
    bx.set_ylabel("start-up to first rate (s)")
    bx.legend(fontsize=8)
    fig.suptitle("reduced rates and compile caching" + (" [tiny]" if results["tiny"] else ""))
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def run(tiny: bool = False, out_dir="benchmarks/results") -> dict:
    """Run the benchmark; returns the results dict that is also written as JSON."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    repeats, target_s = (3, 0.01) if tiny else (9, 0.1)
    t0 = time.perf_counter()
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        cases = {name: bench_case(name, spec, tiny, repeats, target_s)
                 for name, spec in CASES.items()}
    finally:
        numba.set_num_threads(threads)
    startup = []
    if tiny:
        # the smoke test runs the start-up code against the cache the tests already fill:
        # an empty folder would compile every kernel of the scene again (about a minute)
        for scene, overrides in STARTUP_TINY.items():
            startup.append(bench_startup(scene, overrides, cache_base()))
    else:
        with tempfile.TemporaryDirectory(prefix="pde_powder_cache_") as cache_dir:
            for scene, overrides in STARTUP_CASES.items():
                startup.append(bench_startup(scene, overrides, cache_dir))
    results = {"benchmark": "reduced_terms", "tiny": bool(tiny), "machine": machine_info(),
               "settings": {"repeats": repeats, "seconds_per_repeat": target_s,
                            "numba_threads": 1, "clock": "process CPU time",
                            "statistic": "median of repeat means",
                            "startup_clock": "wall time inside the child process"},
               "cases": cases, "startup": startup,
               "total_s": time.perf_counter() - t0}
    return finish("reduced_terms", results, out_dir, plot, print_table)
