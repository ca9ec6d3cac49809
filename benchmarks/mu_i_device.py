"""The device with the compressible mu(I) material: ``paper-box`` with
``material = {kind = "mu-i"}`` (glass-bead defaults, Barker & Gray regularisation), no-slip
walls as the scene has them, two wall periods (t_end = 2T = 3.52 s).

``python -m benchmarks mu_i_device --grid 5.6mm|2mm|1mm`` runs (or continues, or skips when
finished) the run of that grid, the same run as

    pde-powder run paper-box --set 'material={kind="mu-i"}' --set 'grid.cells=[NX,NY,NZ]' \\
        --out benchmarks/results/mu_i_device/mu-i-GRID.h5 [--resume]

into ``benchmarks/results/mu_i_device/mu-i-GRID.h5`` (not committed: ``*.h5`` is ignored) and
writes the record ``mu-i-GRID.json`` beside it: the wall study's observables of the file
(``benchmarks.wall_study.measure``: wall force, penetration of v_x, speeds, dead zone, eps
range, mass drift, over the last wall period), the cells below eps_min at the end
(``benchmarks.sensitivity.file_observables``), and the powder's record of the same grid
(``benchmarks/results/wall_study/as-written-GRID.json``) beside it. An interrupted run (kill,
machine gone) is continued by the same command: it resumes from the file's last state.
``--table`` prints the markdown table of the records with the change between grids of both
materials (``docs/results.md``). ``--tiny``: 3 x 16 x 5 cells to T/8, into ``--out``.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path

import numpy as np
from pde.solvers.base import ConvergenceError

from pde_powder.diagnostics import SimulationUnstable
from pde_powder.io import read_output, read_resume_point
from pde_powder.physics.rheology import pressure_np
from pde_powder.scene import load_scene
from pde_powder.scene.builtins import T, V0
from pde_powder.simulation import Simulation
from pde_powder.viz.rundata import load_run

from .sensitivity import file_observables
from .stepper_comparison import _json_safe
from .wall_study import measure

GRIDS = {"5.6mm": [5, 40, 9], "4mm": [7, 56, 13], "2mm": [14, 112, 26], "1mm": [28, 224, 51]}
MATERIAL = 'material={kind="mu-i"}'
OUT_DIR = Path("benchmarks/results/mu_i_device")
POWDER_DIR = Path("benchmarks/results/wall_study")
T_END = 2 * T
#: the observables of the table: (label, path in the record)
ROWS = (("wall force / N", ("wall_force", "force_N")),
        ("wall force / (sin(phi) or mu_s) sum P dA", ("wall_force", "ratio_s")),
        ("speed max / v0", ("speed_over_v0", "max")),
        ("speed mean / v0", ("speed_over_v0", "mean")),
        ("bulk speed max / v0", ("bulk_speed_over_v0", "max")),
        ("penetration y_lo at H/2 / cm", ("penetration_cm", "y_lo", "0.5H")),
        ("dead zone mean (1 % v0) / cm", ("dead_zone", "1%", "mean_cm")),
        ("dead zone mean (5 % v0) / cm", ("dead_zone", "5%", "mean_cm")),
        ("eps min", ("eps", "min")),
        ("eps max", ("eps", "max")),
        ("centre eps", ("centre_eps",)),
        ("cells below eps_min at the end", ("cells_below_eps_min_end",)))


def command(grid: str) -> str:
    """The command that starts or continues the run of ``grid``."""
    return f"python -m benchmarks mu_i_device --grid {grid}"


def scene_for(cells, t_end: float = T_END):
    """``paper-box`` with the mu-i material on ``cells`` to ``t_end`` (s)."""
    cells = ",".join(str(int(c)) for c in cells)
    return load_scene("paper-box", [MATERIAL, f"grid.cells=[{cells}]", f"run.t_end={t_end!r}"])


def run_grid(grid: str, *, cells=None, t_end: float = T_END, out_dir=OUT_DIR) -> dict:
    """Run or continue the run of ``grid`` (``cells`` overrides its cells: the tiny test)
    and write its record; returns the record."""
    cells = list(GRIDS[grid] if cells is None else cells)
    label = grid if cells == GRIDS.get(grid) else "x".join(map(str, cells))
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    out = out_dir / f"mu-i-{label}.h5"
    rec: dict = {"material": "mu-i", "grid": label, "cells": cells, "t_end_s": t_end,
                 "overrides": [MATERIAL], "command": command(label), "output": str(out)}
    done = out.is_file() and read_resume_point(out).t >= t_end * (1 - 1e-9)
    wall = 0.0
    if not done:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sim = Simulation(scene_for(cells, t_end), out, progress=False,
                             resume=out.is_file())
        t0 = time.perf_counter()
        try:
            with np.errstate(all="ignore"):
                result = sim.run()
        except (SimulationUnstable, ConvergenceError, FloatingPointError) as exc:
            rec.update(status="failed", reason=f"{type(exc).__name__}: {str(exc)[:300]}",
                       wall_time_s_this_call=time.perf_counter() - t0, **_history(out))
            return _write(out_dir / f"mu-i-{label}.json", rec)
        wall = time.perf_counter() - t0
        rec["counts"] = {k: result.info.get(k) for k in ("steps", "rejected", "picard_total",
                                                          "accepted_unconverged")
                         if k in result.info}
    rec["status"] = "ok"
    rec["wall_time_s_this_call"] = wall
    rec.update(measure(out))
    rec["cells_below_eps_min_end"] = file_observables(out)["cells_below_eps_min_end"]
    lim = wall_friction_limits(out, rec["window_s"])
    m = scene_for(cells, t_end).material
    lim["ratio_mu_s"] = rec["wall_force"]["force_N"] / (m.mu_s * lim["pressure_force_N"])
    lim["ratio_mu_2"] = rec["wall_force"]["force_N"] / (m.mu_2 * lim["pressure_force_N"])
    rec["wall_force"].update(lim)
    powder = POWDER_DIR / f"as-written-{label}.json"
    rec["powder_record"] = str(powder) if powder.is_file() else None
    rec["wall_force"]["ratio_s"] = rec["wall_force"]["ratio_mu_s"]
    return _write(out_dir / f"mu-i-{label}.json", rec)


def _history(out: Path) -> dict:
    """Stored times, smallest eps and largest |v| / v0 per stored state of a stopped run."""
    storage = read_output(out)
    try:
        times = [float(t) for t in storage.times]
        data = [np.asarray(f.data) for f in storage]
    finally:
        storage.close()
    return {"t_final_s": times[-1], "stored_times_s": times,
            "eps_min_per_state": [float(d[0].min()) for d in data],
            "speed_max_over_v0_per_state": [float(np.sqrt((d[1:] ** 2).sum(0)).max()) / V0
                                            for d in data]}


def _write(path: Path, rec: dict) -> dict:
    rec = _json_safe(rec)
    path.write_text(json.dumps(rec, indent=1) + "\n", encoding="utf-8")
    print(f"mu_i_device {rec['grid']}: {rec.get('status')}, t = {rec['t_final_s']:.4g} s "
          f"-> {path}", flush=True)
    return rec


def wall_friction_limits(path, window_s) -> dict:
    """The moving walls' pressure force ``sum P dA`` (N, mean of the two walls, averaged over
    the stored states in ``window_s``) and the wall force over ``mu_s`` and ``mu_2`` times
    it: the mu(I) analogue of the powder's frictional limit ``sum P sin(phi) dA``."""
    run = load_run(path)
    m = run.scene.material
    t = np.asarray(run.times)
    sel = (t >= window_s[0] - 1e-9) & (t <= window_s[1] + 1e-9) & (t > 0)
    P = pressure_np(run.eps[sel], m.Fr, m.eps_min, m.eps_max, m.eta, m.p, m.delta)
    W, L, H = run.size
    area = (W / P.shape[1]) * (H / P.shape[3])
    return {"pressure_force_N": float(0.5 * area * (P[:, :, 0].sum() + P[:, :, -1].sum())
                                      / max(1, P.shape[0]))}


def _get(rec, keys):
    for k in keys:
        if not isinstance(rec, dict) or k not in rec:
            return None
        rec = rec[k]
    return rec


def _fmt(x) -> str:
    return "-" if x is None else (f"{x:.4g}" if isinstance(x, float) else str(x))


def _change(fine, coarse) -> str:
    if fine is None or coarse is None or not isinstance(fine, (int, float)) or fine == 0:
        return "-"
    return f"{100.0 * (fine - coarse) / abs(fine):+.0f} %"


def table(results_dir=OUT_DIR, powder_dir=POWDER_DIR, grids=("5.6mm", "4mm", "2mm")) -> str:
    """Markdown table: mu-i and powder per grid, and the change between neighbouring grids
    of each ((finer - coarser) / |finer|); a failed or missing run shows "-"."""
    recs = {}
    for g in grids:
        for name, path in (("mu-i", Path(results_dir) / f"mu-i-{g}.json"),
                           ("powder", Path(powder_dir) / f"as-written-{g}.json")):
            rec = json.loads(path.read_text()) if path.is_file() else {}
            if rec.get("status") == "ok":
                if name == "powder":  # its frictional limit uses sin(phi)
                    rec["wall_force"]["ratio_s"] = rec["wall_force"]["ratio"]
                recs[name, g] = rec
    pairs = list(zip(grids[:-1], grids[1:]))
    head = (["observable (last period)"] + [f"{m} {g}" for g in grids for m in ("mu-i", "powder")]
            + [f"{m} {a}->{b}" for a, b in pairs for m in ("mu-i", "powder")])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for label, keys in ROWS:
        vals = {(m, g): _get(recs.get((m, g)), keys) for m in ("mu-i", "powder") for g in grids}
        cells = [_fmt(vals[m, g]) for g in grids for m in ("mu-i", "powder")]
        cells += [_change(vals[m, b], vals[m, a]) for a, b in pairs for m in ("mu-i", "powder")]
        lines.append("| " + " | ".join([label] + cells) + " |")
    return "\n".join(lines)


def run(tiny: bool = False, out_dir="benchmarks/results") -> dict:
    """``--tiny``: 3 x 16 x 5 cells to T/8 into ``out_dir``/mu_i_device; else 5.6 mm."""
    if tiny:
        return run_grid("tiny", cells=[3, 16, 5], t_end=T / 8,
                        out_dir=Path(out_dir) / "mu_i_device")
    return run_grid("5.6mm")


def main(argv=None, tiny: bool = False, out_dir="benchmarks/results") -> int:
    """The command line (module docstring)."""
    p = argparse.ArgumentParser(prog="python -m benchmarks mu_i_device", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--grid", choices=list(GRIDS), default=None)
    p.add_argument("--table", action="store_true", help="print the markdown table")
    args = p.parse_args(argv)
    if args.grid:
        run_grid(args.grid)
    elif not args.table:
        run(tiny=tiny, out_dir=out_dir)
    if args.table:
        print(table())
    return 0
