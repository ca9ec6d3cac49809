"""Stability limits: the largest stable fixed step of every registered stepper versus the
grid spacing, on a Newtonian and two powder cases, against the predicted explicit limits.

Cases (``CASES``), each on three grids whose cell sizes halve:

* ``glycerin``: ``glycerin-box`` (Newtonian, weakly compressible), grids [2,8,4],
  [4,16,8], [8,32,16];
* ``powder-capped``: ``paper-box`` with its default ``mu_cap = 100`` Pa s, same grids;
* ``powder-uncapped``: ``material = {kind="powder"}`` (no cap) in the periodic shear box
  of :mod:`benchmarks.wellposedness` (2 cm, x periodic, walls +-1 cm/s, shear rate 1/s,
  eps 0.58, gravity 0) on n x n x 1 cells, n = 4, 8, 16, started from the steady base
  flow plus a 1e-3 relative noise (the same seed in every run). The uncapped paper-box
  itself starts at rest, where q = gdot_min makes the viscous limit ~1e-11 s: no explicit
  run of it is affordable.

Predicted limits (the lines of the plot) are ``Simulation(...).limits`` (advective,
acoustic, viscous; for the shear box those of the base flow, from
``PowderFlowPDE.stability_limits``). Each stepper's own prediction is
``choose_dt(limits, stepper, cfl=1)``.

Every run goes ``N_STEPS_REF`` steps of the RK4 prediction dt_pred(RK4) (``t_end =
N_STEPS_REF * dt_pred``; the same physical time for every stepper and step on a grid).
Two criteria, both reported:

* ``no_blowup``: the run finishes (no SimulationUnstable / ConvergenceError), the state is
  finite and 0 < eps < eps_max (the instability guard checks this);
* ``accurate``: no_blowup and ``max|v - v_ref| <= ACCURACY * max|v_ref|`` at t_end, where
  ``v_ref`` is RK4 at dt_pred(RK4) / 4. "No NaN" alone is not enough: the frictional
  viscosity mu ~ 1/q self-limits a growing grid mode, which then saturates into a wrong,
  finite state.

The largest step for each criterion is found by bisection on log dt (``N_BISECT`` steps)
in ``[dt_pred / 4, min(64 dt_pred, t_end / 4)]`` (semi-implicit: dt_pred is the RK4 one).
A value equal to the upper end is a lower bound (flag ``+``), NaN means even the lower end
failed. Numba compile time is taken apart by a warm-up run of each stepper per case.

Writes ``stability.json`` and ``stability.png`` into ``out_dir`` and prints a table.
"""

from __future__ import annotations

import json
import logging
import math
import time
import warnings
from pathlib import Path

import numpy as np
from pde.solvers.base import ConvergenceError

from benchmarks import wellposedness as WP
from benchmarks.stepper_comparison import _json_safe, machine_info
from pde_powder.diagnostics import SimulationUnstable
from pde_powder.scene import load_scene
from pde_powder.simulation import Simulation
from pde_powder.stepping import STEPPERS, choose_dt

GRIDS_BOX = ([2, 8, 4], [4, 16, 8], [8, 32, 16])
GRIDS_BOX_TINY = ([1, 4, 2], [2, 8, 4])
GRIDS_SHEAR = (4, 8, 16)
GRIDS_SHEAR_TINY = (4, 8)
CASES = ("glycerin", "powder-capped", "powder-uncapped")
N_STEPS_REF = 200
N_STEPS_REF_TINY = 20
N_BISECT = 5
N_BISECT_TINY = 1
ACCURACY = 0.10
SHEAR_NOISE = 1e-3


def _fmt(cells) -> str:
    return "[" + ",".join(str(int(c)) for c in cells) + "]"


def make_scene(case: str, grid, t_end: float, stepper: str, dt: float | None = None):
    common = [f"run.t_end={t_end!r}", f"run.save_every={t_end!r}", f'run.stepper="{stepper}"',
              "run.adaptive=false", "diagnostics.progress=false",
              'diagnostics.trackers=["instability_guard"]']
    if dt is not None:
        common.append(f"run.dt={float(dt)!r}")
    if case == "powder-uncapped":
        return WP.make_scene(grid, t_end, dt, stepper)
    if case == "glycerin":
        return load_scene("glycerin-box", [f"grid.cells={_fmt(grid)}", *common])
    # the capped powder (the paper box's default material is uncapped)
    return load_scene("paper-box", [f"grid.cells={_fmt(grid)}",
                                    'material={kind="powder",mu_cap=100.0}', *common])


def new_sim(case: str, grid, t_end: float, stepper: str, dt=None) -> Simulation:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = Simulation(make_scene(case, grid, t_end, stepper, dt), progress=False)
    if case == "powder-uncapped":
        WP.base_state(sim, 0.0)
        rng = np.random.default_rng(7)
        d = sim.state0.data
        d[0] += SHEAR_NOISE * 1e-2 * rng.standard_normal(d[0].shape)
        d[1:3] += SHEAR_NOISE * WP.U * rng.standard_normal(d[1:3].shape)
    return sim


def predicted_limits(case: str, grid) -> dict:
    sim = new_sim(case, grid, 1.0, "runge-kutta")
    if case == "powder-uncapped":
        lim = sim.pde.stability_limits(sim.state0)
    else:
        lim = sim.limits
    dx = float(min(d for d, n in zip(sim.grid.discretization, sim.grid.shape) if n > 1))
    return {k: float(v) for k, v in lim.items()}, dx, sim


class _quiet:
    """Silence py-pde's controller warning on an aborted run (the result records it)."""

    def __enter__(self):
        self.log = logging.getLogger("pde.solvers.controller")
        self.level = self.log.level
        self.log.setLevel(logging.ERROR)

    def __exit__(self, *exc):
        self.log.setLevel(self.level)


def run_once(case, grid, t_end, stepper, dt) -> dict:
    sim = new_sim(case, grid, t_end, stepper, dt)
    eps_max = getattr(sim.scene.material, "eps_max", math.inf)
    out = {"dt": dt, "no_blowup": False, "v": None, "reason": "", "wall_s": math.nan}
    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"), _quiet():
            warnings.simplefilter("ignore")
            res = sim.run()
    except (SimulationUnstable, ConvergenceError, FloatingPointError, OverflowError,
            ValueError) as exc:
        out["reason"] = f"{type(exc).__name__}: {str(exc)[:100]}"
        return out
    data = res.state.data
    out["wall_s"] = res.wall_time
    if not np.all(np.isfinite(data)):
        out["reason"] = "non-finite state"
        return out
    if not (np.all(data[0] > 0) and np.all(data[0] < eps_max)):
        out["reason"] = "eps outside (0, eps_max)"
        return out
    out["no_blowup"] = True
    out["v"] = np.array(data[1:], copy=True)
    out["max_speed"] = float(np.max(np.sqrt(np.sum(data[1:] ** 2, axis=0))))
    return out


def bisect(ok, lo: float, hi: float, n: int) -> dict:
    """Largest dt in [lo, hi] with ok(dt), bisection on log dt (ok assumed monotone)."""
    if ok(hi):
        return {"dt": hi, "bracket": [hi, None], "flag": "lower_bound"}
    if not ok(lo):
        return {"dt": math.nan, "bracket": [None, lo], "flag": "below_range"}
    for _ in range(n):
        mid = math.sqrt(lo * hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return {"dt": lo, "bracket": [lo, hi], "flag": ""}


def bench_grid(case: str, grid, tiny: bool) -> dict:
    limits, dx, _ = predicted_limits(case, grid)
    dt_rk4 = choose_dt(limits, STEPPERS["runge-kutta"], 1.0)
    t_end = (N_STEPS_REF_TINY if tiny else N_STEPS_REF) * dt_rk4
    ref = run_once(case, grid, t_end, "runge-kutta", dt_rk4 / 4)
    if not ref["no_blowup"]:
        raise RuntimeError(f"{case} {grid}: reference unstable: {ref['reason']}")
    v_ref = ref["v"]
    vmax = float(np.max(np.abs(v_ref)))
    out = {"grid": grid, "dx_min": dx, "limits": limits, "t_end": t_end,
           "reference": {"stepper": "runge-kutta", "dt": dt_rk4 / 4, "max_abs_v": vmax},
           "steppers": {}}
    nb = N_BISECT_TINY if tiny else N_BISECT
    for name, spec in STEPPERS.items():
        pred = (choose_dt(limits, spec, 1.0) if math.isfinite(spec.real_stability)
                else dt_rk4)
        cache: dict[float, dict] = {}

        def get(dt, name=name):
            if dt not in cache:
                r = run_once(case, grid, t_end, name, dt)
                r["error"] = (float(np.max(np.abs(r["v"] - v_ref))) / vmax
                              if r["no_blowup"] else math.nan)
                r["accurate"] = bool(r["no_blowup"] and r["error"] <= ACCURACY)
                cache[dt] = r
            return cache[dt]

        lo, hi = pred / 4, min(64 * pred, t_end / 4)
        nob = bisect(lambda d: get(d)["no_blowup"], lo, hi, nb)
        acc = bisect(lambda d: get(d)["accurate"], lo, hi, nb)
        tried = [{"dt": d, "no_blowup": r["no_blowup"], "accurate": r["accurate"],
                  "error": r["error"], "reason": r["reason"]}
                 for d, r in sorted(cache.items())]
        out["steppers"][name] = {
            "dt_predicted": pred, "dt_no_blowup": nob["dt"], "no_blowup_flag": nob["flag"],
            "dt_accurate": acc["dt"], "accurate_flag": acc["flag"],
            "ratio_no_blowup_to_predicted": nob["dt"] / pred,
            "ratio_accurate_to_predicted": acc["dt"] / pred,
            "ratio_no_blowup_to_viscous": nob["dt"] / limits["viscous"],
            "tried": tried,
            "n_runs": len(cache),
            "wall_s_total": float(np.nansum([r["wall_s"] for r in cache.values()])),
        }
    return out


def run(tiny: bool = False, out_dir="benchmarks/results") -> dict:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results = {"benchmark": "stability", "tiny": bool(tiny), "machine": machine_info(),
               "settings": {"accuracy": ACCURACY, "n_bisect": N_BISECT_TINY if tiny else N_BISECT,
                            "n_steps_ref": N_STEPS_REF_TINY if tiny else N_STEPS_REF,
                            "bracket": "[dt_pred/4, min(64 dt_pred, t_end/4)]",
                            "reference": "runge-kutta at dt_pred(RK4)/4"},
               "compile_s": {}, "cases": {}}
    for case in CASES:
        grids = ((GRIDS_SHEAR_TINY if tiny else GRIDS_SHEAR) if case == "powder-uncapped"
                 else (GRIDS_BOX_TINY if tiny else GRIDS_BOX))
        # warm-up: compile / load every stepper once on the smallest grid
        tw = time.perf_counter()
        limits, _, _ = predicted_limits(case, grids[0])
        dtw = choose_dt(limits, STEPPERS["runge-kutta"], 0.5)
        for name in STEPPERS:
            run_once(case, grids[0], 4 * dtw, name, dtw)
        results["compile_s"][case] = time.perf_counter() - tw
        results["cases"][case] = [bench_grid(case, g, tiny) for g in grids]
    results["total_s"] = time.perf_counter() - t0
    print_table(results)
    (out_dir / "stability.json").write_text(json.dumps(_json_safe(results), indent=2),
                                           encoding="utf-8")
    plot(results, out_dir / "stability.png")
    print(f"wrote {out_dir / 'stability.json'} and {out_dir / 'stability.png'} "
          f"({results['total_s']:.1f} s)")
    return results


def _flag(f: str) -> str:
    return {"lower_bound": "+", "below_range": "-"}.get(f, " ")


def print_table(results: dict) -> None:
    head = (f"{'case':<16} {'grid':<11} {'dx (m)':>9} {'visc':>9} {'acoust':>9} "
            f"{'stepper':<16} {'pred':>9} {'no_blowup':>10} {'accurate':>10} {'nb/pred':>8} "
            f"{'acc/pred':>8}")
    print(head)
    print("-" * len(head))
    for case, rows in results["cases"].items():
        for g in rows:
            for name, r in g["steppers"].items():
                print(f"{case:<16} {_fmt(g['grid']) if isinstance(g['grid'], list) else g['grid']!s:<11} "
                      f"{g['dx_min']:9.2e} {g['limits']['viscous']:9.2e} "
                      f"{g['limits']['acoustic']:9.2e} {name:<16} {r['dt_predicted']:9.2e} "
                      f"{r['dt_no_blowup']:9.2e}{_flag(r['no_blowup_flag'])} "
                      f"{r['dt_accurate']:9.2e}{_flag(r['accurate_flag'])} "
                      f"{r['ratio_no_blowup_to_predicted']:8.3g} "
                      f"{r['ratio_accurate_to_predicted']:8.3g}")
    print("+: stable at the upper end of the bracket (a lower bound); -: failed at the lower end")


def plot(results: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = list(results["cases"])
    fig, axes = plt.subplots(1, len(cases), figsize=(5.5 * len(cases), 4.5), squeeze=False)
    colors = dict(zip(STEPPERS, ["C0", "C1", "C2", "C3", "C4"]))
    for ax, case in zip(axes[0], cases):
        rows = results["cases"][case]
        dx = [g["dx_min"] for g in rows]
        for key, ls in (("advective", ":"), ("acoustic", "--"), ("viscous", "-")):
            ax.loglog(dx, [g["limits"][key] for g in rows], "k" + ls, lw=1,
                      label=f"{key} limit")
        for name in STEPPERS:
            nb = [g["steppers"][name]["dt_no_blowup"] for g in rows]
            ac = [g["steppers"][name]["dt_accurate"] for g in rows]
            ax.loglog(dx, nb, "o", mfc="none", color=colors[name], ms=8,
                      label=f"{name}: no blow-up")
            ax.loglog(dx, ac, "x-", color=colors[name], ms=7, lw=0.8,
                      label=f"{name}: accurate")
        ax.set_xlabel("smallest cell size dx (m)")
        ax.set_ylabel("largest stable fixed dt (s)")
        ax.set_title(case)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6)
    fig.suptitle("largest stable step vs grid spacing (o: no blow-up, x: within "
                 f"{results['settings']['accuracy']:.0%} of the reference)"
                 + (" [tiny]" if results["tiny"] else ""))
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
