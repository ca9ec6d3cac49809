"""A parameter sweep: how the paper box's observables depend on the strain-rate floor.

What it shows
    ``pde_powder.sweep.Sweep`` on the built-in ``paper-box`` scene (uncapped powder,
    adaptive semi-implicit stepper) on 3 x 24 x 5 cells (``GRID``). One key is varied:
    ``material.gdot_min``, the floor of the strain rate q in the frictional viscosity
    mu = P sin^2(phi) / max(q, gdot_min), at 0.1, 1, 10 and 100 times the scene's default
    (``FACTORS``; the default is 1e-3 v0 / H = 2.56e-3 1/s). A higher floor lowers the
    viscosity of the slowly sheared bulk, so the box moves more: the mean speed grows
    with gdot_min and the share of still cells falls. Each variant runs in its own worker
    process, two at a time. The sweep writes ``sweep-gdot-min/`` with one HDF5 file per
    variant, ``sweep.json``, ``sweep.csv``, ``sweep.toml`` (the sweep file of this sweep)
    and ``plots/``, one PNG per observable. The script prints the table. A second run of
    the script skips the finished variants.
    The same sweep from the command line:
    ``pde-powder sweep paper-box --set 'grid.cells=[3,24,5]' --set run.t_end=0.44
    --vary material.gdot_min=0.000256,0.00256,0.0256,0.256 --jobs 2 --out sweep-gdot-min``.

How to run
    python examples/sweep_gdot_min.py                 # t_end = T/4, 2 workers
    python examples/sweep_gdot_min.py --dask local    # the same on a dask LocalCluster
    python examples/sweep_gdot_min.py --full          # 5 x 40 x 9 cells, t_end = T

How long it takes
    The default mode: 25 s in all on the shared 2-core development machine (load about 7,
    the kernels cached), of which the four runs' solver loops took 2.5-6.4 s each; the
    rest is the two workers' start (imports, kernels loaded from the numba cache),
    writing and measuring. ``--full`` is not timed here: the sensitivity benchmark's runs
    of that grid and length take 21-34 s each on an idle machine, two at a time here.
    A first run compiles the kernels first (a minute or more).
"""

from __future__ import annotations

import argparse

from pde_powder.scene.schema import DEFAULT_GDOT_MIN
from pde_powder.sweep import Sweep

SCENE = "paper-box"
GRID = (3, 24, 5)  #: cells: coarse, so that four runs take seconds
T = 1.76  #: wall period (s)
FACTORS = (0.1, 1.0, 10.0, 100.0)  #: gdot_min relative to the scene's default
OBSERVABLES = ["centre_eps", "mean_speed_over_v0", "max_speed_over_v0", "wall_force_ratio",
               "dead_fraction:0.005", "mass_drift"]


def setup(overrides: dict[str, object] | None = None, *, factors=FACTORS) -> Sweep:
    """The sweep of ``material.gdot_min`` over ``factors`` x the default on ``paper-box``.

    Defaults on top of the built-in scene: ``GRID`` cells, t_end = T/4, a state stored
    every T/32. ``overrides`` (dotted scene keys -> Python values) are applied to the base
    scene after these, so they win.
    """
    base = {"grid.cells": list(GRID), "run.t_end": T / 4, "run.save_every": T / 32}
    base.update(overrides or {})
    from pde_powder.scene import override_strings
    return Sweep(SCENE, vary={"material.gdot_min": [DEFAULT_GDOT_MIN * f for f in factors]},
                 set=override_strings(base), observables=OBSERVABLES)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--full", action="store_true", help="5 x 40 x 9 cells, t_end = T")
    parser.add_argument("--dask", default=None, help="'local' or a scheduler address")
    parser.add_argument("--jobs", type=int, default=2, help="workers (default 2)")
    parser.add_argument("--out", default="sweep-gdot-min", help="output folder")
    args = parser.parse_args(argv)
    sweep = setup({"grid.cells": [5, 40, 9], "run.t_end": T} if args.full else None)
    result = sweep.run(args.out, jobs=args.jobs, dask=args.dask)

    print(f"\n{args.out}: {len(result.ran)} run, {len(result.skipped)} skipped as finished")
    print(f"{'gdot_min (1/s)':>14} {'status':>7} {'wall s':>7} {'centre eps':>10} "
          f"{'<|v|>/v0':>9} {'F/F_lim':>8} {'still 0.5%':>10} {'mass drift':>11}")
    for r in result.rows:
        o = r.get("observables") or {}
        if r["status"] != "done":
            print(f"{r['overrides']['material.gdot_min']:14.3g} {r['status']:>7}  {r['error']}")
            continue
        print(f"{r['overrides']['material.gdot_min']:14.3g} {r['status']:>7} "
              f"{r['wall_time_s']:7.1f} {o['centre_eps']:10.5f} "
              f"{o['mean_speed_over_v0']:9.2e} {o['wall_force_ratio']:8.3f} "
              f"{o['dead_fraction:0.005']:10.3f} {o['mass_drift']:11.1e}")
    print(f"plots: {', '.join(str(p) for p in result.plots)}")


if __name__ == "__main__":
    main()
