"""OpenFOAM peer: the glycerin box run by icoFoam and by us, side by side, with both errors.

``python -m benchmarks openfoam_peer [--tiny]`` runs, in one process:

1. our ``glycerin-box`` on ``GRID`` (4 mm cells) to ``T_END`` = 1 s, across the wall
   switch at T/2 = 0.88 s, at a fixed step ``dt``: our stable step rounded down so that
   ``WRITE_DT`` is a whole number of steps; a warm-up run (numba compile, recorded apart),
   then ``REPEATS`` timed runs on 1 and on 2 threads;
2. icoFoam (OpenFOAM, incompressible, PISO; case in :mod:`benchmarks.openfoam_case`) on the
   same mesh, end time and step, ``REPEATS`` timed runs on 1 and on 2 MPI ranks;
3. the reference: our solver on ``GRID_REF`` (2 mm, the finer grid that nests 2 x 2 x 2
   cells in each benchmark cell) at its own stable step, averaged onto the benchmark cells.

Both tools store the velocity every ``WRITE_DT``; the error at each time of ``TIMES`` is the
relative L2 norm ``|v - v_ref| / |v_ref|`` over the box. ``TIMES`` holds one time in the
developed flow of the first half period (0.44 s) and four just after the switch (0.02,
0.04, 0.08 and 0.12 s after it), where a weakly compressible model lags the wall by its
acoustic time (c = 2.6 m/s: 0.09 s across the box) and an incompressible one does not.

OpenFOAM is required: without ``blockMesh`` / ``icoFoam`` / ``mpirun`` on PATH the
benchmark stops with an error naming what is missing (``apt-get install -y openfoam``
gives Debian's v1912), except with ``--tiny``, which records the missing peer and runs the
rest. Wall times are medians of the repeats; load averages at start and end are recorded.
Writes ``openfoam_peer.json`` and ``openfoam_peer.png`` into the output folder.
"""

from __future__ import annotations

import math
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numba
import numpy as np

from benchmarks import openfoam_case as foam
from benchmarks._common import finish
from benchmarks.stepper_comparison import machine_info
from pde_powder.io.storage import read_output
from pde_powder.scene import load_scene
from pde_powder.scene.builtins import T, V0
from pde_powder.simulation import Simulation

GRID, GRID_REF = [7, 56, 13], [14, 112, 26]
T_END, WRITE_DT = 1.0, 0.02
TIMES = (0.44, 0.90, 0.92, 0.96, 1.00)
GRID_TINY, GRID_REF_TINY = [2, 8, 4], [4, 16, 8]
T_END_TINY, TIMES_TINY = 0.04, (0.02, 0.04)
REPEATS, CORES = 3, (1, 2)
CASE_DIR = "openfoam_glycerin_box"


def _scene(grid, t_end: float, dt: float | None):
    sets = ["grid.cells=[" + ",".join(map(str, grid)) + "]", f"run.t_end={t_end!r}",
            f"run.save_every={WRITE_DT!r}", "diagnostics.progress=false",
            'diagnostics.trackers=["instability_guard"]']
    if dt is not None:
        sets.append(f"run.dt={dt!r}")
    return load_scene("glycerin-box", sets)


def common_step(grid) -> tuple[float, float]:
    """(our automatic stable step on ``grid``, the step both tools use: the largest
    ``WRITE_DT / k`` not above it), in s."""
    auto = float(Simulation(_scene(grid, WRITE_DT, None), progress=False).dt)
    return auto, WRITE_DT / math.ceil(WRITE_DT / auto * (1 - 1e-12))


def stored_velocities(path: Path, times) -> dict[float, np.ndarray]:
    """time (s) -> stored velocity (3, nx, ny, nz) (m/s) of our output at each of ``times``."""
    storage = read_output(path)
    try:
        stored = np.asarray(storage.times)
        out = {}
        for t in times:
            i = int(np.argmin(np.abs(stored - t)))
            if abs(stored[i] - t) > 1e-9:
                raise RuntimeError(f"no stored state at t = {t} s in {path}")
            out[t] = np.array(storage[i].data[1:4])
    finally:
        storage.close()
    return out


def coarsen(v: np.ndarray, grid) -> np.ndarray:
    """Mean of each block of fine cells over the coarse ``grid`` cells (fine cells must
    nest: each fine count a whole multiple of the coarse one)."""
    c, *fine = v.shape
    f = [n // m for n, m in zip(fine, grid)]
    if any(n != m * k for n, m, k in zip(fine, grid, f)):
        raise ValueError(f"grid {fine} does not nest in {list(grid)}")
    return v.reshape(c, grid[0], f[0], grid[1], f[1], grid[2], f[2]).mean(axis=(2, 4, 6))


def rel_l2(v: np.ndarray, ref: np.ndarray) -> float:
    """|v - ref|_2 / |ref|_2 over all cells and components (-)."""
    return float(np.linalg.norm(v - ref) / np.linalg.norm(ref))


def _ours(grid, t_end, dt, times, repeats, work: Path) -> tuple[dict, dict]:
    scene = _scene(grid, t_end, dt)
    out = work / "ours.h5"
    t0 = time.perf_counter()
    Simulation(scene, output=out, progress=False, overwrite=True).run()
    rec = {"stepper": scene.run.stepper, "first_run_s": time.perf_counter() - t0,
           "steps": round(t_end / dt)}
    velocities = stored_velocities(out, times)
    for cores in CORES:
        walls = []
        for _ in range(repeats):
            sim = Simulation(scene, output=out, progress=False, overwrite=True)
            # numba cannot start more threads than NUMBA_NUM_THREADS (1 in the tests)
            sim.threads = min(cores, numba.config.NUMBA_NUM_THREADS)
            walls.append(sim.run().wall_time)
        rec[f"threads_{cores}"] = sim.threads
        rec[f"wall_s_{cores}"] = statistics.median(walls)
        rec[f"wall_repeats_{cores}"] = walls
    return rec, velocities


def _icofoam(grid, t_end, dt, times, repeats, work: Path) -> tuple[dict, dict]:
    steps = round(WRITE_DT / dt)
    rec, velocities = {"ddt": "backward", "write_every_steps": steps}, {}
    for cores in CORES:
        case = work / f"{CASE_DIR}_{cores}"
        walls = []
        for _ in range(repeats):
            shutil.rmtree(case, ignore_errors=True)
            files = foam.write_case(case, grid, t_end, dt, steps, ranks=cores)
            walls.append(foam.run_icofoam(case, ranks=cores))
        rec[f"wall_s_{cores}"] = statistics.median(walls)
        rec[f"wall_repeats_{cores}"] = walls
        rec["case_files"] = files
        velocities = {t: foam.read_velocity(case, t, grid) for t in times}
    rec["log_tail"] = (work / f"{CASE_DIR}_{CORES[-1]}" / "log.icoFoam").read_text()[-600:]
    return rec, velocities


def run(tiny: bool = False, out_dir="benchmarks/results") -> dict:
    """Run the benchmark (module docstring); ``tiny``: 2 x 8 x 4 cells, 0.04 s, one repeat,
    and a missing OpenFOAM is recorded instead of stopping the run."""
    t_start, load0 = time.perf_counter(), list(os.getloadavg())
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    grid, grid_ref = (GRID_TINY, GRID_REF_TINY) if tiny else (GRID, GRID_REF)
    t_end, times = (T_END_TINY, TIMES_TINY) if tiny else (T_END, TIMES)
    repeats = 1 if tiny else REPEATS
    try:
        foam.foam_tools()
        missing = None
    except foam.PeerMissing as exc:
        if not tiny:
            raise SystemExit(str(exc)) from None
        missing = str(exc)
        print(f"openfoam_peer --tiny: {missing}")
    dt_auto, dt = common_step(grid)
    res = {"benchmark": "openfoam_peer", "tiny": bool(tiny), "machine": machine_info(),
           "grid": grid, "grid_ref": grid_ref, "t_end": t_end, "times": list(times),
           "switch_s": T / 2, "dt_auto": dt_auto, "dt": dt, "nu": foam.NU, "v0": V0,
           "error": "relative L2 of v against the reference averaged onto the grid"}
    with tempfile.TemporaryDirectory(prefix="openfoam_peer_") as tmp:
        work = Path(tmp)
        res["ours"], ours_v = _ours(grid, t_end, dt, times, repeats, work)
        scene_ref = _scene(grid_ref, t_end, None)
        ref_sim = Simulation(scene_ref, output=work / "ref.h5", progress=False)
        res["reference"] = {"grid": grid_ref, "dt": float(ref_sim.dt),
                            "wall_s": ref_sim.run().wall_time}
        ref_v = {t: coarsen(v, grid)
                 for t, v in stored_velocities(work / "ref.h5", times).items()}
        res["ours"]["error"] = [rel_l2(ours_v[t], ref_v[t]) for t in times]
        if missing is None:
            res["openfoam"], foam_v = _icofoam(grid, t_end, dt, times, repeats, work)
            res["openfoam"]["error"] = [rel_l2(foam_v[t], ref_v[t]) for t in times]
            res["ours_vs_openfoam"] = [rel_l2(ours_v[t], foam_v[t]) for t in times]
            res["wall_ratio_ours_to_openfoam"] = {
                str(c): res["ours"][f"wall_s_{c}"] / res["openfoam"][f"wall_s_{c}"]
                for c in CORES}
            res["wall_ratio_best"] = (min(res["ours"][f"wall_s_{c}"] for c in CORES)
                                      / min(res["openfoam"][f"wall_s_{c}"] for c in CORES))
            # keep the serial case beside the JSON: its input files (and, tiny, the
            # written times too, for the tests to read)
            keep = None if tiny else shutil.ignore_patterns("[1-9]*", "0.*", "polyMesh",
                                                            "log.*")
            shutil.rmtree(out_dir / CASE_DIR, ignore_errors=True)
            shutil.copytree(work / f"{CASE_DIR}_1", out_dir / CASE_DIR, ignore=keep)
        else:
            res["openfoam"] = {"missing": missing}
    return finish("openfoam_peer", res, out_dir, plot, table, t0=t_start, load0=load0)


def table(res: dict) -> None:
    """Print wall times and errors."""
    peer = res["openfoam"]
    print(f"glycerin box {res['grid']}, to {res['t_end']} s at dt {res['dt']:.4g} s "
          f"(ours auto {res['dt_auto']:.4g} s); reference {res['grid_ref']}")
    for c in CORES:
        foam_s = peer.get(f"wall_s_{c}", float("nan"))
        print(f"  {c} core(s): ours {res['ours'][f'wall_s_{c}']:.3f} s, icoFoam "
              f"{foam_s:.3f} s")
    print(f"  {'t (s)':>6} {'ours err':>10} {'icoFoam err':>12}")
    for i, t in enumerate(res["times"]):
        fe = peer["error"][i] if "error" in peer else float("nan")
        print(f"  {t:6.3f} {res['ours']['error'][i]:10.4f} {fe:12.4f}")
    if "missing" in peer:
        print(f"  icoFoam not run: {peer['missing']}")


def plot(res: dict, path: Path) -> None:
    """Errors against time (left) and wall times per core count (right)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    ax1.plot(res["times"], res["ours"]["error"], "o-", label="pde_powder")
    if "error" in res["openfoam"]:
        ax1.plot(res["times"], res["openfoam"]["error"], "s-", label="icoFoam")
    ax1.axvline(res["switch_s"], color="0.6", ls=":", label="wall switch")
    ax1.set(xlabel="t (s)", ylabel="relative L2 error of v", yscale="log",
            title=f"error against {res['grid_ref']}")
    ax1.legend()
    x = np.arange(len(CORES))
    ax2.bar(x - 0.2, [res["ours"][f"wall_s_{c}"] for c in CORES], 0.4, label="pde_powder")
    ax2.bar(x + 0.2, [res["openfoam"].get(f"wall_s_{c}", 0.0) for c in CORES], 0.4,
            label="icoFoam")
    ax2.set(xticks=x, xticklabels=[f"{c} core(s)" for c in CORES], ylabel="wall time (s)",
            title=f"{res['grid']}, {res['t_end']} s simulated")
    ax2.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
