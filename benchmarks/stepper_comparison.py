"""Stepper comparison: largest stable fixed step, wall time and accuracy of every
registered stepper on the glycerin box and the (capped-viscosity) powder box.

For each case and each stepper in :data:`pde_powder.stepping.STEPPERS` (adaptive off):

* ``dt_max_stable``: the largest stable fixed step, by bisection on a log scale between
  ``dt_lo = 0.5 * dt_auto`` and ``dt_hi = min(1000 * dt_lo, max(t_end / 4, dt_auto))`` (at most 6 bisection steps, 3
  in tiny mode). "Stable" means the run to ``t_end`` finishes without
  SimulationUnstable / ConvergenceError / non-finite state and with
  max |v| <= 2 * wall speed. The run at ``dt_auto`` (timed below) is stable or not;
  when it is, it seeds the lower end of the bracket, so ``dt_max_stable >= dt_auto``
  whenever the automatic step is stable. ``dt_hi`` is tried first; if it is stable the
  bisection is skipped and ``dt_max_stable = dt_hi`` (a lower bound only).
* at ``dt_auto``: ``wall_s`` (median of 3 repeats, 1 in tiny mode, after an untimed
  warm-up run), ``compile_s = first_run_s - wall_s`` (numba compilation, near 0 once the
  on-disk cache is warm), and ``error = max|v - v_ref| / v0`` of the final state against
  runge-kutta at ``dt_auto(runge-kutta) / 4`` on the same grid.

Writes ``stepper_comparison.json`` and ``stepper_comparison.png`` (error vs wall time,
one marker per stepper, one panel per case) into ``out_dir`` and prints a table.
"""

from __future__ import annotations

import json
import math
import os
import platform
import statistics
import time
import warnings
from pathlib import Path

import numpy as np
from pde.solvers.base import ConvergenceError

from pde_powder.diagnostics import SimulationUnstable
from pde_powder.io.storage import package_versions
from pde_powder.scene import load_scene
from pde_powder.scene.builtins import T, V0
from pde_powder.simulation import Simulation
from pde_powder.stepping import STEPPERS

#: case -> (default grid, tiny grid, default t_end, tiny t_end, extra overrides)
CASES: dict[str, dict] = {
    "glycerin-box": {
        "grid": [6, 24, 10], "grid_tiny": [3, 8, 4],
        "t_end": T / 4, "t_end_tiny": 0.055,
        "overrides": [],
    },
    "paper-box": {
        "grid": [3, 16, 5], "grid_tiny": [2, 6, 3],
        "t_end": 0.0275, "t_end_tiny": 0.00275,
        # the same (capped) equations for explicit and semi-implicit steppers
        "overrides": ['material={kind="powder",mu_cap=100.0}'],
    },
}

SPEED_FACTOR = 2.0
"""float: a run is unstable if max |v| exceeds this times the wall speed"""

MIN_STEPS = 4
"""int: dt_hi is capped at t_end / MIN_STEPS (run.dt must be <= t_end, and a stability
test of one or two steps says little)"""

REFERENCE_STEPPER = "runge-kutta"
REFERENCE_REFINEMENT = 4
RATIO_PAIRS = (("semi-implicit", "runge-kutta"), ("semi-implicit", "euler"),
               ("adams-bashforth", "runge-kutta"), ("euler", "runge-kutta"))


def _fmt_list(values) -> str:
    return "[" + ",".join(str(int(v)) for v in values) + "]"


def make_scene(case: str, stepper: str, tiny: bool, dt: float | None = None):
    """The benchmark scene of ``case`` for ``stepper`` (fixed step ``dt``, or automatic)."""
    spec = CASES[case]
    t_end = spec["t_end_tiny"] if tiny else spec["t_end"]
    grid = spec["grid_tiny"] if tiny else spec["grid"]
    overrides = [f"grid.cells={_fmt_list(grid)}", f"run.t_end={t_end!r}",
                 f"run.save_every={t_end!r}", f'run.stepper="{stepper}"',
                 "run.adaptive=false", "diagnostics.progress=false", *spec["overrides"]]
    if dt is not None:
        overrides.append(f"run.dt={float(dt)!r}")
    return load_scene(case, overrides)


def run_once(case: str, stepper: str, tiny: bool, dt: float | None = None) -> dict:
    """One run; returns stable, wall_s, max_speed, state data (None if unstable), why."""
    scene = make_scene(case, stepper, tiny, dt)
    sim = Simulation(scene, progress=False)
    v_wall = scene.reference_speed or V0
    out = {"stable": False, "wall_s": math.nan, "max_speed": math.nan, "v": None,
           "reason": "", "sim": sim}
    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            result = sim.run()
    except (SimulationUnstable, ConvergenceError, FloatingPointError, OverflowError) as exc:
        out["reason"] = f"{type(exc).__name__}: {str(exc)[:120]}"
        return out
    data = result.state.data
    out["wall_s"] = result.wall_time
    if not np.all(np.isfinite(data)):
        out["reason"] = "non-finite state"
        return out
    v = data[1:]
    speed = float(np.max(np.sqrt(np.sum(v**2, axis=0))))
    out["max_speed"] = speed
    if speed > SPEED_FACTOR * v_wall:
        out["reason"] = f"max |v| = {speed:.3g} m/s > {SPEED_FACTOR:g} * {v_wall:g} m/s"
        return out
    out["stable"] = True
    out["v"] = np.array(v, copy=True)
    return out


def largest_stable_dt(case: str, stepper: str, tiny: bool, dt_auto: float,
                      auto_stable: bool) -> dict:
    """Log-scale bisection for the largest stable fixed step."""
    n_bisect = 3 if tiny else 6
    dt_lo0 = 0.5 * dt_auto
    t_end = make_scene(case, stepper, tiny).run.t_end
    # the scene requires run.dt <= run.t_end; a stability test needs a few steps
    # (never below dt_auto, which divides t_end)
    dt_hi0 = min(1000.0 * dt_lo0, max(t_end / MIN_STEPS, dt_auto))
    tried: list[tuple[float, bool]] = []

    def stable(dt: float) -> bool:
        ok = run_once(case, stepper, tiny, dt)["stable"]
        tried.append((dt, ok))
        return ok

    if stable(dt_hi0):
        return {"dt_max_stable": dt_hi0, "dt_lo": dt_lo0, "dt_hi": dt_hi0,
                "bracket": [dt_hi0, None], "at_upper_bound": True, "tried": tried}
    if auto_stable:
        lo = dt_auto                      # known stable: the timed run at dt_auto
    elif stable(dt_lo0):
        lo = dt_lo0
    else:
        return {"dt_max_stable": math.nan, "dt_lo": dt_lo0, "dt_hi": dt_hi0,
                "bracket": [None, dt_lo0], "at_upper_bound": False, "tried": tried}
    hi = dt_hi0
    for _ in range(n_bisect):
        mid = math.sqrt(lo * hi)
        if stable(mid):
            lo = mid
        else:
            hi = mid
    return {"dt_max_stable": lo, "dt_lo": dt_lo0, "dt_hi": dt_hi0, "bracket": [lo, hi],
            "at_upper_bound": False, "tried": tried}


def bench_case(case: str, tiny: bool) -> dict:
    repeats = 1 if tiny else 3
    # reference: runge-kutta at a quarter of its automatic step
    dt_auto_ref = Simulation(make_scene(case, REFERENCE_STEPPER, tiny), progress=False).dt
    ref = run_once(case, REFERENCE_STEPPER, tiny, dt_auto_ref / REFERENCE_REFINEMENT)
    if not ref["stable"]:
        raise RuntimeError(f"{case}: reference run unstable ({ref['reason']})")
    v_ref = ref["v"]
    out = {"reference": {"stepper": REFERENCE_STEPPER,
                         "dt": dt_auto_ref / REFERENCE_REFINEMENT,
                         "wall_s": ref["wall_s"]},
           "t_end": make_scene(case, REFERENCE_STEPPER, tiny).run.t_end,
           "grid": CASES[case]["grid_tiny" if tiny else "grid"],
           "steppers": {}}
    for name in STEPPERS:
        sim = Simulation(make_scene(case, name, tiny), progress=False)
        dt_auto, viscous = float(sim.dt), float(sim.limits["viscous"])
        t0 = time.perf_counter()
        first = run_once(case, name, tiny)           # warm-up, untimed (compiles)
        first_s = first["wall_s"] if first["stable"] else time.perf_counter() - t0
        walls, last = [], first
        if first["stable"]:
            for _ in range(repeats):
                last = run_once(case, name, tiny)
                if not last["stable"]:
                    break
                walls.append(last["wall_s"])
        auto_stable = first["stable"] and last["stable"]
        wall = statistics.median(walls) if auto_stable and walls else math.nan
        error = (float(np.max(np.abs(last["v"] - v_ref))) / V0 if auto_stable else math.nan)
        dtmax = largest_stable_dt(case, name, tiny, dt_auto, auto_stable)
        d = dtmax["dt_max_stable"]
        out["steppers"][name] = {
            "dt_auto": dt_auto,
            "auto_stable": auto_stable,
            "auto_failure": "" if auto_stable else (last["reason"] or first["reason"]),
            "dt_max_stable": d,
            "dt_max_at_upper_bound": dtmax["at_upper_bound"],
            "dt_bracket": dtmax["bracket"],
            "dt_tried": dtmax["tried"],
            "viscous_limit": viscous,
            "ratio_dt_max_to_viscous": d / viscous if math.isfinite(d) else math.nan,
            "ratio_dt_auto_to_viscous": dt_auto / viscous,
            "wall_s": wall,
            "wall_repeats": walls,
            "first_run_s": first_s,
            "compile_s": first_s - wall if math.isfinite(wall) else math.nan,
            "error": error,
            "max_speed": last["max_speed"],
        }
    st = out["steppers"]
    ratios = {}
    for a, b in RATIO_PAIRS:
        if a in st and b in st:
            ratios[f"wall_s {a}/{b}"] = _div(st[a]["wall_s"], st[b]["wall_s"])
            ratios[f"dt_max_stable {a}/{b}"] = _div(st[a]["dt_max_stable"],
                                                    st[b]["dt_max_stable"])
            ratios[f"error {a}/{b}"] = _div(st[a]["error"], st[b]["error"])
    out["ratios"] = ratios
    return out


def _div(a: float, b: float) -> float:
    return a / b if (math.isfinite(a) and math.isfinite(b) and b != 0) else math.nan


def _json_safe(obj):
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def machine_info() -> dict:
    return {"platform": platform.platform(), "machine": platform.machine(),
            "processor": platform.processor(), "cpu_count": os.cpu_count(),
            "python": platform.python_version(), "versions": package_versions()}


def print_table(results: dict) -> None:
    head = (f"{'case':<13} {'stepper':<16} {'dt_auto':>10} {'dt_max':>10} {'max/visc':>9} "
            f"{'wall_s':>9} {'compile_s':>9} {'error':>10}")
    print(head)
    print("-" * len(head))
    for case, res in results["cases"].items():
        for name, r in res["steppers"].items():
            print(f"{case:<13} {name:<16} {r['dt_auto']:10.3e} {r['dt_max_stable']:10.3e}"
                  f"{'+' if r['dt_max_at_upper_bound'] else ' '}"
                  f"{r['ratio_dt_max_to_viscous']:8.3g} {r['wall_s']:9.4f} "
                  f"{r['compile_s']:9.3f} {r['error']:10.3e}")
        for k, v in res["ratios"].items():
            if k.startswith("wall_s"):
                print(f"  {case}: {k} = {v:.3g}")
    print("(+: stable at the upper end of the bracket, a lower bound)")


def plot(results: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = list(results["cases"])
    fig, axes = plt.subplots(1, len(cases), figsize=(5 * len(cases), 4), squeeze=False)
    markers = dict(zip(STEPPERS, "osD^v<>"))
    for ax, case in zip(axes[0], cases):
        for name, r in results["cases"][case]["steppers"].items():
            w, e = r["wall_s"], r["error"]
            if math.isfinite(w) and math.isfinite(e):
                ax.loglog([w], [max(e, 1e-16)], markers.get(name, "o"), ms=8, label=name)
        ax.set_xlabel("wall time at dt_auto (s)")
        ax.set_ylabel("max |v - v_ref| / v0")
        ax.set_title(f"{case}  grid {results['cases'][case]['grid']}")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("stepper comparison (work-precision)" + (" [tiny]" if results["tiny"] else ""))
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def run(tiny: bool = False, out_dir="benchmarks/results") -> dict:
    """Run the benchmark; returns the results dict that is also written as JSON."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results = {"benchmark": "stepper_comparison", "tiny": bool(tiny),
               "machine": machine_info(),
               "settings": {"speed_factor": SPEED_FACTOR, "wall_speed": V0,
                            "repeats": 1 if tiny else 3, "bisection_steps": 3 if tiny else 6,
                            "reference": f"{REFERENCE_STEPPER} at dt_auto/"
                                         f"{REFERENCE_REFINEMENT}"},
               "cases": {}}
    for case in CASES:
        results["cases"][case] = bench_case(case, tiny)
    results["total_s"] = time.perf_counter() - t0
    print_table(results)
    json_path = out_dir / "stepper_comparison.json"
    json_path.write_text(json.dumps(_json_safe(results), indent=2), encoding="utf-8")
    plot(results, out_dir / "stepper_comparison.png")
    print(f"wrote {json_path} and {out_dir / 'stepper_comparison.png'} "
          f"({results['total_s']:.1f} s)")
    return results
