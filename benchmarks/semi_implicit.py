"""Semi-implicit versus explicit: largest stable step and wall time to equal error.

``python -m benchmarks semi_implicit [--tiny]`` (default ~10 min on 2 cores, tiny ~1 min).

Cases, side by side in one run:

* ``glycerin-box`` [6,24,10] to T/4 and ``paper-box`` with the viscosity cap
  (mu_cap = 100 Pa s) [3,16,5] to T/16: explicit steppers can run these, so every explicit
  stepper runs at its automatic step (the best explicit one is the fastest stable one) and
  the semi-implicit stepper (implicit pressure, theta = 1/2) at fixed steps dt_auto * 2^k,
  k = -4..3 (dt_auto: half the advective limit of the wall speed);
  errors are max|v - v_ref| / v0 of the final state against runge-kutta at a quarter of its
  automatic step. Reported: the largest semi-implicit step that stays stable (finite, eps in
  range, max|v| <= 2 v0) as a multiple of the explicit limit min(viscous, acoustic), and the
  wall time the semi-implicit stepper needs to reach the best explicit stepper's error (the
  cheapest run with error <= that; if none, the first-order extrapolation from the most
  accurate run, marked as such).
* ``paper-box`` uncapped [5,40,9], one period: no explicit run is possible (viscous limit
  ~2e-8 s); the semi-implicit adaptive run (the scene default: tolerance 1e-3, implicit
  pressure) is timed and compared with a reference (explicit forward-backward pressure,
  steps capped at twice the acoustic limit, Picard to 1e-4), with the explicit-pressure run
  at the default Picard tolerance and with the implicit one at tolerance 1e-2; the RK4 time is
  projected as (steps needed at runge-kutta's limit) x (measured cost of an RK4 step on the
  same grid).

Wall times are medians of repeats after an untimed warm-up (numba compile time is reported
apart as first run minus median). Writes ``semi_implicit.json`` and ``semi_implicit.png``.
"""

from __future__ import annotations

import math
import statistics
import time
from pathlib import Path

import numpy as np

from pde_powder.scene import load_scene
from pde_powder.scene.builtins import T, V0
from pde_powder.simulation import Simulation
from pde_powder.stepping import STEPPERS, choose_dt

from ._common import finish
from .stepper_comparison import _fmt_list, machine_info

CASES = {
    "glycerin-box": {"grid": [6, 24, 10], "grid_tiny": [3, 8, 4], "t_end": T / 4,
                     "t_end_tiny": 0.055, "overrides": []},
    "paper-box": {"grid": [3, 16, 5], "grid_tiny": [2, 6, 3], "t_end": T / 16,
                  "t_end_tiny": T / 64, "overrides": ['material={kind="powder",mu_cap=100.0}']},
}
EXPLICIT = [name for name in STEPPERS if name != "semi-implicit"]


def _scene(case, stepper, tiny, dt=None, extra=()):
    spec = CASES[case]
    t_end = spec["t_end_tiny"] if tiny else spec["t_end"]
    grid = spec["grid_tiny"] if tiny else spec["grid"]
    ov = [f"grid.cells={_fmt_list(grid)}", f"run.t_end={t_end!r}", f"run.save_every={t_end!r}",
          f'run.stepper="{stepper}"', "run.adaptive=false", "diagnostics.progress=false",
          *spec["overrides"], *extra]
    if stepper == "semi-implicit":
        ov.append('run.pressure="implicit"')
    if dt is not None:
        ov.append(f"run.dt={float(dt)!r}")
    return load_scene(case, ov)


def _timed(case, stepper, tiny, dt, repeats):
    """Warm-up + repeats of one fixed-step run: (stable, median wall, first wall, v, why)."""
    def once():
        sim = Simulation(_scene(case, stepper, tiny, dt), progress=False)
        return _run_sim(sim)

    first = once()
    if not first["stable"]:
        return first | {"wall_s": math.nan, "first_s": first["wall_s"]}
    walls = [first["wall_s"]]
    for _ in range(repeats):
        r = once()
        walls.append(r["wall_s"])
    med = statistics.median(walls[1:]) if repeats else walls[0]
    return first | {"wall_s": med, "first_s": walls[0]}


def _run_sim(sim):
    from pde.solvers.base import ConvergenceError

    from pde_powder.diagnostics import SimulationUnstable

    out = {"stable": False, "wall_s": math.nan, "v": None, "reason": ""}
    t0 = time.perf_counter()
    try:
        with np.errstate(all="ignore"):
            res = sim.run()
    except (SimulationUnstable, ConvergenceError, FloatingPointError) as exc:
        out["reason"] = f"{type(exc).__name__}: {str(exc)[:100]}"
        out["wall_s"] = time.perf_counter() - t0
        return out
    data = res.state.data
    out["wall_s"] = res.wall_time
    if not np.all(np.isfinite(data)):
        out["reason"] = "non-finite"
        return out
    if float(np.sqrt((data[1:] ** 2).sum(axis=0)).max()) > 2 * V0:
        out["reason"] = "max |v| > 2 v0"
        return out
    out["stable"] = True
    out["v"] = data[1:].copy()
    out["info"] = res.info.get("solver", {}).get("semi_implicit")
    return out


def bench_explicit_case(case, tiny):
    repeats = 1 if tiny else 2
    probe = Simulation(_scene(case, "runge-kutta", tiny), progress=False)
    ref = _run_sim(Simulation(_scene(case, "runge-kutta", tiny, probe.dt / 4), progress=False))
    if not ref["stable"]:
        raise RuntimeError(f"{case}: reference unstable: {ref['reason']}")
    limit = min(probe.limits["viscous"], probe.limits["acoustic"])
    out = {"grid": CASES[case]["grid_tiny" if tiny else "grid"], "explicit_limit_s": limit,
           "limits": probe.limits, "explicit": {}, "semi_implicit": []}
    for name in EXPLICIT:
        dt = Simulation(_scene(case, name, tiny), progress=False).dt
        r = _timed(case, name, tiny, dt, repeats)
        out["explicit"][name] = {
            "dt": dt, "stable": r["stable"], "wall_s": r["wall_s"],
            "compile_s": r["first_s"] - r["wall_s"],
            "error": float(np.abs(r["v"] - ref["v"]).max()) / V0 if r["stable"] else math.nan}
    stable = {k: v for k, v in out["explicit"].items() if v["stable"]}
    best = min(stable, key=lambda k: stable[k]["wall_s"])
    out["best_explicit"] = best
    e_best = stable[best]["error"]
    dt_semi = Simulation(_scene(case, "semi-implicit", tiny), progress=False).dt
    ks = range(-2, 2) if tiny else range(-4, 4)
    for k in ks:
        dt = dt_semi * 2.0**k
        t_end = CASES[case]["t_end_tiny" if tiny else "t_end"]
        if dt > t_end:
            break
        dt = t_end / max(1, round(t_end / dt))
        r = _timed(case, "semi-implicit", tiny, dt, 1 if not tiny else 0)
        out["semi_implicit"].append({
            "dt": dt, "dt_over_explicit_limit": dt / limit, "stable": r["stable"],
            "why": r["reason"], "wall_s": r["wall_s"],
            "error": float(np.abs(r["v"] - ref["v"]).max()) / V0 if r["stable"] else math.nan})
    semi = [s for s in out["semi_implicit"] if s["stable"]]
    out["largest_stable_semi_dt"] = max((s["dt"] for s in semi), default=math.nan)
    out["largest_stable_ratio"] = out["largest_stable_semi_dt"] / limit
    ok = [s for s in semi if s["error"] <= e_best]
    if ok:
        cheapest = min(ok, key=lambda s: s["wall_s"])
        out["semi_wall_at_best_error"] = cheapest["wall_s"]
        out["semi_wall_at_best_error_how"] = "measured"
    else:
        acc = min(semi, key=lambda s: s["error"])
        out["semi_wall_at_best_error"] = acc["wall_s"] * acc["error"] / e_best
        out["semi_wall_at_best_error_how"] = "extrapolated (first order) from the most accurate run"
    out["best_explicit_error"] = e_best
    out["best_explicit_wall_s"] = stable[best]["wall_s"]
    out["wall_ratio_semi_over_explicit_at_equal_error"] = (out["semi_wall_at_best_error"]
                                                           / stable[best]["wall_s"])
    return out


def bench_uncapped(tiny):
    grid = [3, 16, 5] if tiny else [5, 40, 9]
    t_end = T / 16 if tiny else T
    ov = ['material={kind="powder"}', f"grid.cells={_fmt_list(grid)}", f"run.t_end={t_end!r}",
          f"run.save_every={t_end / 4!r}", 'run.stepper="semi-implicit"', "run.adaptive=true",
          "diagnostics.progress=false"]

    def variant(*extra):
        return _run_sim(Simulation(load_scene("paper-box", ov + list(extra)), progress=False))

    sim = Simulation(load_scene("paper-box", ov), progress=False)
    r = _run_sim(sim)  # the scene default: implicit pressure, tolerance 1e-3
    info = r.get("info") or {}
    # the reference: explicit (forward-backward) pressure, steps capped at twice the acoustic
    # limit, tolerance 1e-3 and Picard iterations to 1e-4
    ref = variant('run.pressure="explicit"', "run.picard_tol=1e-4")
    others = {"explicit_pressure": variant('run.pressure="explicit"'),
              "implicit_tolerance_1e-2": variant("run.tolerance=1e-2")}
    vmax_ref = float(np.abs(ref["v"]).max()) if ref["stable"] else math.nan

    def diff(x):
        return (float(np.abs(x["v"] - ref["v"]).max()) / vmax_ref
                if x["stable"] and ref["stable"] else math.nan)

    dv = diff(r) * vmax_ref
    rk_spec = STEPPERS["runge-kutta"]
    dt_rk = choose_dt(sim.limits, rk_spec, 0.5)
    n_probe = 10
    probe = Simulation(load_scene("paper-box", ov[:-4] + [
        'run.stepper="runge-kutta"', "run.adaptive=false", f"run.dt={dt_rk!r}",
        f"run.t_end={n_probe * dt_rk!r}", f"run.save_every={n_probe * dt_rk!r}"]),
        progress=False)
    _run_sim(probe)  # warm-up
    rk = _run_sim(probe)
    per_step = rk["wall_s"] / n_probe
    steps_needed = t_end / dt_rk
    return {"grid": grid, "t_end": t_end, "semi_stable": r["stable"], "semi_wall_s": r["wall_s"],
            "semi_steps": info.get("steps"), "semi_dt_range": [info.get("dt_min_used"),
                                                              info.get("dt_max_used")],
            "semi_mean_dt_over_explicit_limit": (t_end / info["steps"]) / sim.limits["viscous"]
            if info.get("steps") else math.nan,
            "viscous_limit_s": sim.limits["viscous"], "rk4_dt_s": dt_rk,
            "rk4_cost_per_step_s": per_step, "rk4_steps_needed": steps_needed,
            "rk4_projected_wall_s": per_step * steps_needed,
            "speedup_projected": per_step * steps_needed / r["wall_s"] if r["stable"] else math.nan,
            "picard_total": info.get("picard_total"), "gmres_total": info.get("gmres_total"),
            "picard_unconverged": info.get("accepted_unconverged"),
            "ref_wall_s": ref["wall_s"],
            "ref": "explicit pressure, tolerance 1e-3, picard_tol 1e-4",
            "variants": {name: {"wall_s": x["wall_s"], "stable": x["stable"],
                                "steps": (x.get("info") or {}).get("steps"),
                                "diff_to_ref_over_max_v_ref": diff(x)}
                         for name, x in others.items()},
            "speedup_implicit_over_explicit_pressure":
                others["explicit_pressure"]["wall_s"] / r["wall_s"] if r["stable"] else math.nan,
            "diff_to_ref_over_v0": dv / V0, "diff_to_ref_over_max_v_ref": dv / vmax_ref,
            "max_v_ref_over_v0": vmax_ref / V0}


def plot(results, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = [c for c in results["cases"] if c in CASES]
    fig, axes = plt.subplots(1, len(cases), figsize=(5.5 * len(cases), 4), squeeze=False)
    for ax, case in zip(axes[0], cases):
        res = results["cases"][case]
        for name, r in res["explicit"].items():
            if r["stable"]:
                ax.loglog([r["wall_s"]], [max(r["error"], 1e-16)], "o", ms=8, label=name)
        semi = [s for s in res["semi_implicit"] if s["stable"]]
        ax.loglog([s["wall_s"] for s in semi], [max(s["error"], 1e-16) for s in semi], "k.-",
                  label="semi-implicit (dt x2 per point)")
        ax.axhline(res["best_explicit_error"], color="0.6", ls=":", lw=1)
        ax.set_xlabel("wall time (s)")
        ax.set_ylabel("max |v - v_ref| / v0")
        ax.set_title(f"{case} {res['grid']}")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def run(tiny: bool = False, out_dir="benchmarks/results") -> dict:
    """Run all cases; returns the dict written to ``semi_implicit.json``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results = {"benchmark": "semi_implicit", "tiny": bool(tiny), "machine": machine_info(),
               "cases": {}}
    for case in CASES:
        results["cases"][case] = bench_explicit_case(case, tiny)
    results["cases"]["paper-box uncapped"] = bench_uncapped(tiny)
    results["total_s"] = time.perf_counter() - t0
    for case in CASES:
        r = results["cases"][case]
        print(f"{case:<13} best explicit {r['best_explicit']} wall {r['best_explicit_wall_s']:.3g} s "
              f"error {r['best_explicit_error']:.3g}; semi-implicit largest stable step "
              f"{r['largest_stable_ratio']:.3g} x explicit limit; wall to equal error "
              f"{r['semi_wall_at_best_error']:.3g} s ({r['semi_wall_at_best_error_how']}); "
              f"ratio {r['wall_ratio_semi_over_explicit_at_equal_error']:.3g}")
    u = results["cases"]["paper-box uncapped"]
    print(f"paper-box uncapped {u['grid']}: semi-implicit {u['semi_wall_s']:.3g} s, "
          f"{u['semi_steps']} steps, mean step {u['semi_mean_dt_over_explicit_limit']:.3g} x "
          f"viscous limit; RK4 projected {u['rk4_projected_wall_s']:.3g} s "
          f"(speed-up {u['speedup_projected']:.3g}); difference to the reference "
          f"({u['ref']}, {u['ref_wall_s']:.3g} s): {u['diff_to_ref_over_v0']:.3g} v0 = "
          f"{u['diff_to_ref_over_max_v_ref']:.3g} of its max |v|")
    for name, x in u["variants"].items():
        print(f"  {name}: {x['wall_s']:.3g} s, {x['steps']} steps, difference "
              f"{x['diff_to_ref_over_max_v_ref']:.3g} of max |v_ref|")
    return finish("semi_implicit", results, out_dir, plot)
