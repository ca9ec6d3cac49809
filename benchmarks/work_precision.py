"""Work-precision: error against an independent reference versus wall time, for every
registered stepper on several grids (like DifferentialEquations.jl work-precision
diagrams; one panel per case, steppers as lines).

Cases:

* ``plates``: the built-in 1D scene (1 x ny x 1, x and z periodic), ny in ``PLATES_NY``,
  to ``t_end = 3T/8`` (not on a wall switch). Reference: the exact square-wave solution
  ``pde_powder.physics.reference.plates_device`` at the cell centres.
* ``glycerin-box``: the device box with glycerin on grids ``BOX_GRIDS`` (each doubles
  the last), to ``t_end = T/8``. Reference: RK4 at dt_auto / 2 on ``BOX_REF_GRID`` (the
  next doubling). Every solution is block-averaged onto the coarsest grid before
  comparing (finite-volume cell means). The reference's own convergence check: the
  observed order ``p = log2(|u_2 - u_3| / |u_3 - u_ref|)`` from the RK4 runs at dt_auto
  on the two finest grids (u_2, u_3) and the reference (max norms on the coarsest grid).
* ``powder-2d``: ``paper-box`` (capped, mu_cap = 100 Pa s, gravity, hydrostatic start)
  reduced to its y-z cross-section: one cell in x, x periodic, so the walls y = 0, L
  shear the powder out of plane; grids ``POWDER_GRIDS``, reference RK4 at dt_auto / 2
  on ``POWDER_REF_GRID``, ``t_end = 0.0275`` s; same comparison and order check.

Points: each grid at ``dt = f * dt_auto`` for f in ``DT_FACTORS`` (dt_auto: the scene's
automatic step of that stepper, cfl 0.5; semi-implicit: its own, from the advective
limit). Error: ``max |v - v_ref| / v0`` (v0 = 0.13 m/s) at t_end. Wall time:
``RunResult.wall_time``, median of ``REPEATS`` runs (one run if a run takes more than
``SLOW_S``) after an untimed warm-up of each stepper per case, whose excess over the
median is reported as ``compile_s`` (numba compilation / cache load).

Writes ``work_precision.json`` and ``work_precision.png`` into ``out_dir``, prints a table.
"""

from __future__ import annotations

import json
import logging
import math
import statistics
import time
import warnings
from pathlib import Path

import numpy as np
from pde.solvers.base import ConvergenceError

from benchmarks.stepper_comparison import _json_safe, machine_info
from pde_powder.diagnostics import SimulationUnstable
from pde_powder.physics.reference import plates_device
from pde_powder.scene import load_scene
from pde_powder.scene.builtins import L, T, V0
from pde_powder.simulation import Simulation
from pde_powder.stepping import STEPPERS

PLATES_NY = (28, 56, 112)
PLATES_NY_TINY = (14, 28)
BOX_GRIDS = ([2, 8, 4], [4, 16, 8], [8, 32, 16])
BOX_GRIDS_TINY = ([1, 4, 2], [2, 8, 4])
BOX_REF_GRID = [16, 64, 32]
BOX_REF_GRID_TINY = [4, 16, 8]
POWDER_GRIDS = ([1, 8, 3], [1, 16, 6], [1, 32, 12])
POWDER_GRIDS_TINY = ([1, 4, 2], [1, 8, 4])
POWDER_REF_GRID = [1, 64, 24]
POWDER_REF_GRID_TINY = [1, 16, 8]
DT_FACTORS = (1.0, 0.25)
DT_FACTORS_TINY = (1.0,)
REPEATS = 3
SLOW_S = 5.0
T_END = {"plates": 3 * T / 8, "glycerin-box": T / 8, "powder-2d": 0.0275}
T_END_TINY = {"plates": T / 16, "glycerin-box": T / 64, "powder-2d": 2.75e-4}


def _fmt(cells) -> str:
    return "[" + ",".join(str(int(c)) for c in cells) + "]"


def make_scene(case: str, grid, t_end: float, stepper: str, dt: float | None = None):
    ov = [f"grid.cells={_fmt(grid)}", f"run.t_end={t_end!r}", f"run.save_every={t_end!r}",
          f'run.stepper="{stepper}"', "run.adaptive=false", "diagnostics.progress=false",
          'diagnostics.trackers=["instability_guard"]']
    if dt is not None:
        ov.append(f"run.dt={float(dt)!r}")
    if case == "plates":
        return load_scene("plates", ov)
    if case == "glycerin-box":
        return load_scene("glycerin-box", ov)
    ov += ['walls.x_lo={kind="periodic"}', 'walls.x_hi={kind="periodic"}']
    return load_scene("paper-box", ov)


class _quiet:
    """Silence py-pde's controller warning on an aborted run (the result records it)."""

    def __enter__(self):
        self.log = logging.getLogger("pde.solvers.controller")
        self.level = self.log.level
        self.log.setLevel(logging.ERROR)

    def __exit__(self, *exc):
        self.log.setLevel(self.level)


def run_once(case, grid, t_end, stepper, dt=None) -> dict:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = Simulation(make_scene(case, grid, t_end, stepper, dt), progress=False)
    out = {"dt": float(sim.dt), "ok": False, "v": None, "wall_s": math.nan, "reason": ""}
    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"), _quiet():
            warnings.simplefilter("ignore")
            res = sim.run()
    except (SimulationUnstable, ConvergenceError, FloatingPointError) as exc:
        out["reason"] = f"{type(exc).__name__}: {str(exc)[:100]}"
        return out
    data = res.state.data
    if not np.all(np.isfinite(data)):
        out["reason"] = "non-finite"
        return out
    out.update(ok=True, v=np.array(data[1:], copy=True), wall_s=res.wall_time,
               y=sim.grid.cell_coords[..., 1])
    return out


def restrict(v: np.ndarray, coarse) -> np.ndarray:
    """Block means of v (3, nx, ny, nz) onto the coarse cell counts (divisors)."""
    _, nx, ny, nz = v.shape
    cx, cy, cz = coarse
    return v.reshape(3, cx, nx // cx, cy, ny // cy, cz, nz // cz).mean(axis=(2, 4, 6))


def error(case: str, r: dict, v_ref_coarse, coarse, t_end: float) -> float:
    if case == "plates":
        nu = 1.41 / 1261.0
        exact = plates_device(r["y"][0, :, 0], t_end, L, V0, nu, T)
        return float(np.max(np.abs(r["v"][0, 0, :, 0] - exact))) / V0
    return float(np.max(np.abs(restrict(r["v"], coarse) - v_ref_coarse))) / V0


def timed(case, grid, t_end, stepper, dt) -> dict:
    first = run_once(case, grid, t_end, stepper, dt)
    if not first["ok"]:
        return first
    walls = [first["wall_s"]]
    if first["wall_s"] < SLOW_S:
        walls = []
        for _ in range(REPEATS):
            r = run_once(case, grid, t_end, stepper, dt)
            walls.append(r["wall_s"])
    first["wall_s"] = statistics.median(walls)
    first["repeats"] = walls
    return first


def bench_case(case: str, tiny: bool) -> dict:
    t_end = (T_END_TINY if tiny else T_END)[case]
    factors = DT_FACTORS_TINY if tiny else DT_FACTORS
    if case == "plates":
        grids = [[1, n, 1] for n in (PLATES_NY_TINY if tiny else PLATES_NY)]
        ref_grid = None
    elif case == "glycerin-box":
        grids = list(BOX_GRIDS_TINY if tiny else BOX_GRIDS)
        ref_grid = BOX_REF_GRID_TINY if tiny else BOX_REF_GRID
    else:
        grids = list(POWDER_GRIDS_TINY if tiny else POWDER_GRIDS)
        ref_grid = POWDER_REF_GRID_TINY if tiny else POWDER_REF_GRID
    coarse = grids[0]
    out = {"t_end": t_end, "grids": grids, "reference_grid": ref_grid, "steppers": {},
           "compile_s": {}}
    v_ref_c = None
    if ref_grid is not None:
        dt_auto = Simulation(make_scene(case, ref_grid, t_end, "runge-kutta"),
                             progress=False).dt
        ref = run_once(case, ref_grid, t_end, "runge-kutta", dt_auto / 2)
        if not ref["ok"]:
            raise RuntimeError(f"{case}: reference failed: {ref['reason']}")
        v_ref_c = restrict(ref["v"], coarse)
        out["reference"] = {"grid": ref_grid, "stepper": "runge-kutta", "dt": dt_auto / 2,
                            "wall_s": ref["wall_s"]}
    for name in STEPPERS:
        tw = time.perf_counter()
        warm = run_once(case, grids[0], t_end, name)          # warm-up (compile)
        warm_s = time.perf_counter() - tw
        pts = []
        for g in grids:
            dt_auto = Simulation(make_scene(case, g, t_end, name), progress=False).dt
            for f in factors:
                r = timed(case, g, t_end, name, dt_auto * f if f != 1.0 else None)
                pts.append({"grid": g, "dt_factor": f, "dt": r["dt"], "ok": r["ok"],
                            "reason": r["reason"], "wall_s": r["wall_s"],
                            "repeats": r.get("repeats", []),
                            "error": error(case, r, v_ref_c, coarse, t_end) if r["ok"]
                            else math.nan})
        first = next((p for p in pts if p["grid"] == grids[0] and p["dt_factor"] == 1.0), None)
        out["compile_s"][name] = (warm_s - first["wall_s"]
                                  if warm["ok"] and first and first["ok"] else math.nan)
        out["steppers"][name] = pts
    if ref_grid is not None:
        rk = {tuple(p["grid"]): p for p in out["steppers"]["runge-kutta"]
              if p["dt_factor"] == 1.0}
        # observed order from the two finest RK4 runs and the reference
        u2 = run_once(case, grids[-2], t_end, "runge-kutta")
        u3 = run_once(case, grids[-1], t_end, "runge-kutta")
        d23 = float(np.max(np.abs(restrict(u2["v"], coarse) - restrict(u3["v"], coarse))))
        d3r = float(np.max(np.abs(restrict(u3["v"], coarse) - v_ref_c)))
        out["convergence"] = {"diff_two_finest": d23 / V0, "diff_finest_to_reference": d3r / V0,
                              "observed_order": math.log2(d23 / d3r) if d3r > 0 else math.nan,
                              "rk4_points": len(rk)}
    else:
        errs = [p["error"] for p in out["steppers"]["runge-kutta"] if p["dt_factor"] == 1.0]
        out["convergence"] = {"errors_rk4": errs,
                              "observed_order": math.log2(errs[-2] / errs[-1])}
    return out


def run(tiny: bool = False, out_dir="benchmarks/results") -> dict:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results = {"benchmark": "work_precision", "tiny": bool(tiny), "machine": machine_info(),
               "settings": {"dt_factors": DT_FACTORS_TINY if tiny else DT_FACTORS,
                            "repeats": REPEATS, "slow_s": SLOW_S, "error": "max|v-v_ref|/v0"},
               "cases": {}}
    for case in ("plates", "glycerin-box", "powder-2d"):
        results["cases"][case] = bench_case(case, tiny)
    results["total_s"] = time.perf_counter() - t0
    print_table(results)
    (out_dir / "work_precision.json").write_text(json.dumps(_json_safe(results), indent=2),
                                                encoding="utf-8")
    plot(results, out_dir / "work_precision.png")
    print(f"wrote {out_dir / 'work_precision.json'} and {out_dir / 'work_precision.png'} "
          f"({results['total_s']:.1f} s)")
    return results


def print_table(results: dict) -> None:
    print(f"{'case':<13} {'stepper':<16} {'grid':<12} {'dt/auto':>7} {'dt (s)':>10} "
          f"{'wall_s':>8} {'error':>10}")
    for case, res in results["cases"].items():
        for name, pts in res["steppers"].items():
            for p in pts:
                print(f"{case:<13} {name:<16} {_fmt(p['grid']):<12} {p['dt_factor']:7.3g} "
                      f"{p['dt']:10.3e} {p['wall_s']:8.3f} {p['error']:10.3e}"
                      + ("" if p["ok"] else f"  FAILED {p['reason'][:40]}"))
            print(f"{case:<13} {name:<16} compile_s = {res['compile_s'][name]:.2f}")
        c = res["convergence"]
        print(f"{case}: observed order (RK4, two finest) = {c['observed_order']:.3g}")


def plot(results: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = list(results["cases"])
    fig, axes = plt.subplots(1, len(cases), figsize=(5.5 * len(cases), 4.5), squeeze=False)
    for ax, case in zip(axes[0], cases):
        res = results["cases"][case]
        for i, (name, pts) in enumerate(res["steppers"].items()):
            for f, ls in zip(sorted({p["dt_factor"] for p in pts}, reverse=True), ("-", "--")):
                sel = [p for p in pts if p["dt_factor"] == f and p["ok"]
                       and math.isfinite(p["error"])]
                if sel:
                    ax.loglog([p["wall_s"] for p in sel], [max(p["error"], 1e-16) for p in sel],
                              ls + "o", color=f"C{i}", ms=5,
                              label=f"{name} dt={f:g} dt_auto")
        ax.set_xlabel("wall time (s), median")
        ax.set_ylabel("max |v - v_ref| / v0")
        ref = "exact" if case == "plates" else f"RK4 on {res['reference_grid']}"
        ax.set_title(f"{case} (reference: {ref})")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6)
    fig.suptitle("work-precision: points along a line = grids refined"
                 + (" [tiny]" if results["tiny"] else ""))
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
