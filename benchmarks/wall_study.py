"""The wall study: which modelling choice gives the paper's dead zone (``docs/results.md``,
"Wall study").

``python -m benchmarks wall_study --variant NAME [--grid 2mm|4mm|5.6mm] [--t-end S]`` runs one
variant of the ``paper-box`` scene (``VARIANTS``: a name and ``--set`` overrides) on one grid
(``GRIDS``; default 2 mm, two periods), stores its states in ``out/wall_study/NAME-GRID.h5``
and writes its record ``benchmarks/results/wall_study/NAME-GRID.json``. A rerun continues an
unfinished output file (``Simulation(..., resume=True)``, as ``pde-powder run --resume``) and
skips the run of a finished one (the record is rewritten from the file). A variant whose
overrides fail scene validation (a key this version does not have) is recorded with
``status = "not available"`` and the validation message, and nothing runs.
``--table`` prints the markdown table of all records (``_wall_study_report.table``);
``--figures`` draws Figs. 3, 9 and 12 side by side for every variant whose output file is
present, into ``docs/figures/wall-study/NAME-GRID.png``.

The record's observables (all over the last wall period T of the run, the stored states
with T < t <= 2T for the default two periods; ``measure`` gives the definitions):
wall force against the frictional limit (``pde_powder.sweep.measures.file_observables``),
penetration length of v_x per moving wall at z = H/4, H/2, 3H/4
(:func:`pde_powder.viz.penetration.wall_penetration`), mean and max |v| in the bulk (the
cells not touching a wall), the dead-zone height h(x) at 1 % and 5 % of v0 with its
triangle flags (:func:`pde_powder.viz.deadzone.dead_zone`), the smallest and largest eps,
the median effective viscosity (powder), mass drift and the run's wall time
(:func:`pde_powder.sweep.measures.measure`). The run itself is the sweep's single-variant
runner (:func:`pde_powder.sweep.worker.run_variant`: it continues a half-written output of
the same scene, else starts it afresh); a finished output (a successful run to t_end of the
same scene, :func:`pde_powder.sweep.output_complete`) is measured without running.

``newtonian`` takes its material from the ``as-written`` record of the same grid: viscosity
= the median effective viscosity of that run over its last period, density rho_s = 1400
kg/m^3 with eps0 = its centre eps at t = 0 (the same bulk density), and sound speed = the
larger of the powder's acoustic speed sqrt(dP/deps / rho_s) at that eps and the speed at
which the viscous stress mu v0 / (W/2) changes the density by ``NEWTONIAN_DENSITY_TOL``
(1 %; with mu of the still bulk, about 2e4 Pa s, that is about 100 m/s, so the fluid stays
nearly incompressible); its ``run.tolerance`` is ``NEWTONIAN_TOLERANCE`` = 1e-2 (see there).
Run ``as-written`` first.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from pde_powder.physics.rheology import sound_speed_powder_np
from pde_powder.scene import SceneError, load_scene
from pde_powder.scene.builtins import T, V0, W
from pde_powder.sweep import output_complete
from pde_powder.sweep.measures import measure, output_info
from pde_powder.sweep.runner import warm_cache
from pde_powder.sweep.worker import run_variant as run_in_process

from .stepper_comparison import _json_safe

SCENE = "paper-box"
GRIDS = {"2mm": [14, 112, 26], "4mm": [7, 56, 13], "5.6mm": [5, 40, 9]}
DEFAULT_GRID = "2mm"
T_END = 2 * T
OUT_DIR = Path("out/wall_study")
RESULTS_DIR = Path("benchmarks/results/wall_study")
FIGURES_DIR = Path("docs/figures/wall-study")
STICK = ["walls.y_lo.stick_layer=true", "walls.y_hi.stick_layer=true"]
#: MFiX's viscosity cap (spec, model.md section 2), which also let the explicit RK4 run of
#: docs/results.md step at 5.1e-6 s on 5.6 mm cells (uncapped: about 2e-8 s)
MU_CAP = 100.0
#: the cap and floor with which the stick layer runs on paper-box (4 mm, semi-implicit and
#: RK4 at 2.5e-4 s): the layer carries eps v0 along the moving wall into the end walls, and
#: near the lid, where eps < eps_min and P = 0, only a low viscosity lets the powder flow
#: back; with mu_cap = 0.5 or none the upstream top cell empties by t = 0.03-0.09 s
MU_CAP_STICK, GDOT_MIN_STICK = 0.05, 1.0
#: the stepper of the capped stick layer: RK4 at 0.4 of its automatic (acoustic) step; the
#: adaptive semi-implicit stepper stops with the layer just after the first switch (4 mm:
#: step below dt_min at t = 0.95 s with an error estimate of 2e-13, so not the error
#: control), RK4 at 2.5e-4 s passes it with eps >= 0.1
STICK_STEPPER = ['run.stepper="runge-kutta"', "run.adaptive=false", "run.cfl=0.2"]
#: gdot_min at which P sin^2(phi) / gdot_min meets the cap at the floor pressure (about
#: 400 Pa): the still bulk then has a viscosity proportional to P, so growing with depth
GDOT_MIN_PRESSURE = 1.0
#: the newtonian variant's largest density change under its viscous stress (see
#: newtonian_overrides): a fluid as stiff as the powder (c = 3.6 m/s) and as viscous as its
#: still bulk would be compressed by an order of one where the no-slip walls drag it
NEWTONIAN_DENSITY_TOL = 0.01
#: the newtonian variant's run.tolerance (the scene's is 1e-3): on 4 mm cells the adaptive
#: step's error estimate after the impulsive start of the no-slip walls stays at 1.5e-3 to
#: 1.8e-3 down to steps of 1e-9 s, so 1e-3 stops the run at t = 0; 1e-2 passes
NEWTONIAN_TOLERANCE = 1e-2


def _friction(deg: float) -> list[str]:
    return [f"walls.y_lo.friction_deg={deg!r}", f"walls.y_hi.friction_deg={deg!r}"]


#: name -> --set overrides of paper-box and what the variant tests
VARIANTS: dict[str, dict] = {
    "as-written": {"overrides": [], "note": "the scene as it is: no slip on every wall face, "
                   "uncapped viscosity"},
    "stick-layer": {"overrides": STICK, "note": "the first cell layer at each moving wall "
                    "carries the wall velocity (the paper's assumption)"},
    "stick-layer-capped": {
        "overrides": [*STICK, f"material.mu_cap={MU_CAP_STICK!r}",
                      f"material.gdot_min={GDOT_MIN_STICK!r}", *STICK_STEPPER],
        "note": "stick layer with the cap and strain-rate floor with which it runs, stepped "
                "explicitly as the paper's scheme"},
    **{f"friction-{d}": {"overrides": _friction(float(d)),
                         "note": f"Coulomb moving walls, phi_w = {d} deg; static walls no slip"}
       for d in (15, 25, 40)},
    "newtonian": {"overrides": None, "note": "constant viscosity of the bulk's order (derived "
                  "from the as-written record of the same grid)"},
    "capped-friction-walls": {
        "overrides": [f"material.mu_cap={MU_CAP!r}", f"material.gdot_min={GDOT_MIN_PRESSURE!r}"],
        "note": "a capped frictional viscosity that grows with pressure (depth) everywhere, "
                "behind no-slip walls"},
}


def grid_label(cells) -> str:
    """A grid's name in ``GRIDS``, else ``NXxNYxNZ``."""
    for name, g in GRIDS.items():
        if list(g) == list(cells):
            return name
    return "x".join(str(int(c)) for c in cells)


def record_path(name: str, grid: str, results_dir=RESULTS_DIR) -> Path:
    """The record file of variant ``name`` on grid ``grid``."""
    return Path(results_dir) / f"{name}-{grid}.json"


def command(name: str, grid: str, t_end: float | None = None) -> str:
    """The command that makes the record ``name``-``grid``."""
    words = ["python -m benchmarks wall_study --variant", name]
    if grid != DEFAULT_GRID:
        words += ["--grid", grid]
    if t_end is not None and abs(t_end - T_END) > 1e-12:
        words += ["--t-end", f"{t_end:g}"]
    return " ".join(words)


def newtonian_overrides(base: dict) -> tuple[list[str], dict]:
    """The ``newtonian`` material from an ``as-written`` record (module docstring)."""
    from pde_powder.scene.classes import PowderMaterial

    m = PowderMaterial()
    eps0 = float(base["centre_eps_t0"])
    mu = float(base["viscosity_Pa_s"]["median"])
    c_powder = float(sound_speed_powder_np(eps0, m.rho_s, m.Fr, m.eps_min, m.eps_max, m.eta,
                                           m.p, m.delta))
    c_stress = math.sqrt(mu * V0 / (0.5 * W) / (m.rho_s * NEWTONIAN_DENSITY_TOL))
    c = max(c_powder, c_stress)
    derived = {"mu_Pa_s": mu, "rho_s": m.rho_s, "eps0": eps0, "sound_speed_m_s": c,
               "sound_speed_powder_m_s": c_powder, "sound_speed_stress_m_s": c_stress,
               "from": f"as-written-{base['grid']}.json: mu = its median effective viscosity "
                       "over the last period; eps0 = its centre eps at t = 0; c = the larger "
                       "of the powder's sqrt(dP/deps / rho_s) at eps0 and the speed at which "
                       "the viscous stress mu v0 / (W/2) compresses the fluid by "
                       f"{NEWTONIAN_DENSITY_TOL:g} (P = rho_s c^2 (eps/eps0 - 1))"}
    table = (f'material={{kind="newtonian",mu={mu!r},rho_s={m.rho_s!r},eps0={eps0!r},'
             f'sound_speed={c!r}}}')
    derived["tolerance"] = NEWTONIAN_TOLERANCE
    return [table, f"run.tolerance={NEWTONIAN_TOLERANCE!r}"], derived


def scene_for(overrides, cells, t_end, save_every: float | None = None):
    """paper-box on ``cells`` to ``t_end`` (s) with ``overrides``, storing every
    ``save_every`` s (default the scene's, T/16) (raises SceneError)."""
    base = [f"grid.cells=[{','.join(str(int(c)) for c in cells)}]", f"run.t_end={t_end!r}",
            "diagnostics.progress=false"]
    if save_every is not None:
        base += [f"run.save_every={save_every!r}", f"diagnostics.every={save_every!r}"]
    return load_scene(SCENE, [*base, *overrides])


def run_variant(name: str, grid: str = DEFAULT_GRID, *, cells=None, t_end: float | None = None,
                out_dir=OUT_DIR, results_dir=RESULTS_DIR) -> dict:
    """Run (or continue, or skip when finished) one variant and write its record; returns
    it. ``cells`` overrides the grid of ``grid`` (a test's tiny grid; the record is then
    named by the cell counts); ``t_end`` (s) defaults to two periods."""
    if name not in VARIANTS:
        raise SystemExit(f"unknown variant {name!r}; choose from {', '.join(VARIANTS)}")
    cells = list(GRIDS[grid] if cells is None else cells)
    label = grid if cells == GRIDS.get(grid) else grid_label(cells)
    t_end = T_END if t_end is None else float(t_end)
    rec: dict = {"variant": name, "grid": label, "cells": cells, "t_end_s": t_end,
                 "note": VARIANTS[name]["note"], "command": command(name, label, t_end)}
    path = record_path(name, label, results_dir)
    path.parent.mkdir(parents=True, exist_ok=True)
    overrides = VARIANTS[name]["overrides"]
    if overrides is None:
        base_path = record_path("as-written", label, results_dir)
        if not base_path.is_file():
            raise SystemExit(f"{name}: needs the as-written record {base_path} first: "
                             f"{command('as-written', label, t_end)}")
        overrides, rec["derived"] = newtonian_overrides(json.loads(base_path.read_text()))
    rec["overrides"] = list(overrides)
    try:
        scene = scene_for(overrides, cells, t_end)
    except SceneError as exc:
        rec.update(status="not available", reason=str(exc))
        return _write(path, rec)
    out = Path(out_dir) / f"{name}-{label}.h5"
    out.parent.mkdir(parents=True, exist_ok=True)
    rec["output"] = str(out)
    if not output_complete(out, scene):
        # compile (or load from the cache) this variant's kernels outside the timed run
        warm_cache(scene)
        row = run_in_process(f"{name}-{label}", scene, out)
        if row["status"] == "interrupted":  # the output is kept: a rerun continues it
            raise KeyboardInterrupt(f"{row['error']}; continue it with: {rec['command']}")
        if row["status"] != "done":
            rec.update(status="failed", reason=str(row["error"])[:300],
                       wall_time_s=row.get("worker_wall_s"))
            return _write(path, rec)
    info = output_info(out)
    segments = list(info.get("segments", []))
    rec["wall_time_s"] = float(sum(s.get("wall_time_s", 0.0) for s in segments))
    rec["segments"] = len(segments)
    rec["counts"] = dict(info.get("counts", {}))
    rec["stop_reason"] = info.get("stop_reason")
    rec.update(measure(out))
    rec["status"] = "ok"
    return _write(path, rec)


def _write(path: Path, rec: dict) -> dict:
    rec = _json_safe(rec)  # NaN and inf as null, as in the file
    path.write_text(json.dumps(rec, indent=1) + "\n", encoding="utf-8")
    print(f"wall_study {rec['variant']} {rec['grid']}: {rec['status']}"
          + (f" ({rec['reason']})" if rec.get("reason") else "") + f" -> {path}", flush=True)
    return rec


def load_records(results_dir=RESULTS_DIR) -> list[dict]:
    """Every record in ``results_dir``, in the order of ``VARIANTS`` and then ``GRIDS``."""
    recs = [json.loads(p.read_text()) for p in sorted(Path(results_dir).glob("*.json"))]
    order = {n: i for i, n in enumerate(VARIANTS)}
    grids = {g: i for i, g in enumerate(GRIDS)}
    return sorted(recs, key=lambda r: (order.get(r["variant"], 99), grids.get(r["grid"], 99),
                                       r["grid"]))


def run(tiny: bool = False, out_dir="benchmarks/results") -> dict:
    """``python -m benchmarks wall_study [--tiny]`` without options: ``as-written`` and
    ``newtonian`` (tiny: on 3 x 16 x 5 cells for T/8, into ``out_dir``/wall_study)."""
    results = Path(out_dir) / "wall_study"
    kw = dict(cells=[3, 16, 5], t_end=T / 8, out_dir=Path(out_dir) / "wall_study_out") if tiny else {}
    return {n: run_variant(n, "5.6mm" if not tiny else DEFAULT_GRID, results_dir=results, **kw)
            for n in ("as-written", "newtonian")}


def main(argv=None, tiny: bool = False, out_dir="benchmarks/results") -> int:
    """The command line (module docstring); ``out_dir`` holds ``wall_study/`` records."""
    from . import _wall_study_report as report

    p = argparse.ArgumentParser(prog="python -m benchmarks wall_study", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--variant", choices=list(VARIANTS), help="run this variant")
    p.add_argument("--grid", choices=list(GRIDS), default=DEFAULT_GRID)
    p.add_argument("--t-end", type=float, default=None, help="end time (s), default 2T")
    p.add_argument("--table", action="store_true", help="print the markdown table")
    p.add_argument("--figures", action="store_true", help="draw Figs. 3, 9, 12 per variant")
    args = p.parse_args(argv)
    results = Path(out_dir) / "wall_study"
    if not (args.variant or args.table or args.figures):
        run(tiny=tiny, out_dir=out_dir)
    if args.variant:
        run_variant(args.variant, args.grid, t_end=args.t_end, results_dir=results)
    if args.table:
        print(report.table(load_records(results)))
    if args.figures:
        for path in report.figures(load_records(results), FIGURES_DIR):
            print(f"wrote {path}")
    return 0
