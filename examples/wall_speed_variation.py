"""A parameter variation: the paper's powder box driven at three wall speeds.

What it shows
    The built-in ``paper-box`` scene (on 5 x 40 x 9 cells) run with wall speed amplitude
    v0 = 0.065, 0.13 (the paper's value) and 0.26 m/s. The wall y = 0 moves at
    +v0 and the wall y = L at -v0, through the overrides
    ``walls.y_lo.speed = v0`` and ``walls.y_hi.speed = -v0``. The
    ``kinetic_energy`` and ``wall_force`` trackers are added to
    ``diagnostics.trackers``. The script prints one table row per v0: the
    largest speed over the run relative to v0, the kinetic energy at the end,
    and the force the powder exerts on the y = 0 wall at the end (Fx along the
    wall motion, Fy normal to the wall). The states are kept in memory with a
    ``pde.MemoryStorage``, and nothing is written to disk.

How to run
    python examples/wall_speed_variation.py          # t_end = T/8 = 0.22 s per speed
    python examples/wall_speed_variation.py --full   # t_end = T = 1.76 s per speed

How long it takes
    The script runs the scene's uncapped powder and adaptive semi-implicit
    stepper on 5 x 40 x 9 cells (``GRID``; the scene's own default is the
    2 mm grid, which would take minutes per speed). Measured on the development
    machine with another 2-thread job running: the default mode 9.7 s in all
    (about 3 s per speed), ``--full`` 26 s, after the numba kernels are cached.
"""

from __future__ import annotations

import argparse
import math

import numpy as np
import pde

from pde_powder.scene import load_scene
from pde_powder.scene import override_strings as as_overrides  # noqa: F401 (public)
from pde_powder.simulation import Simulation

SCENE = "paper-box"
GRID = (5, 40, 9)  #: cells: coarser than the scene's 2 mm default, so three runs take seconds
T = 1.76  #: wall period (s)
SPEEDS = (0.065, 0.13, 0.26)  #: wall speed amplitudes v0 (m/s)
TRACKERS = ["mass_drift", "max_speed", "kinetic_energy", "wall_force", "instability_guard"]


def setup(overrides: dict[str, object] | None = None, output=None, *,
          v0: float = 0.13) -> Simulation:
    """The ``paper-box`` simulation with wall speed ``v0`` (m/s).

    Defaults on top of the built-in scene: t_end = T/8, the walls y_lo and y_hi at
    +v0 and -v0, and the trackers in ``TRACKERS`` (including ``kinetic_energy``
    and ``wall_force``). ``overrides`` (dotted scene keys -> Python values) are
    applied after these, so they win.
    """
    base = {
        "grid.cells": list(GRID),
        "run.t_end": T / 8,
        "walls.y_lo.speed": float(v0),
        "walls.y_hi.speed": -float(v0),
        "diagnostics.trackers": TRACKERS,
    }
    base.update(overrides or {})
    scene = load_scene(SCENE, as_overrides(base))
    return Simulation(scene, output, progress=False)


def run_one(sim: Simulation) -> dict[str, float]:
    """Run ``sim`` with its states kept in memory; return the table row."""
    v0 = sim.scene.walls.y_lo.speed
    storage = pde.MemoryStorage()
    result = sim.run(extra_trackers=[storage.tracker(sim.scene.run.save_every)])
    speeds = [np.sqrt(np.sum(field.data[1:] ** 2, axis=0)).max() for field in storage]
    vmax = max(max(result.trackers["max_speed"].values), max(speeds))
    force = result.trackers["wall_force"].values[-1]["y_lo"]
    return {
        "v0": v0,
        "vmax_over_v0": vmax / abs(v0),
        "kinetic_energy": result.trackers["kinetic_energy"].values[-1],
        "Fx_y_lo": force[0],
        "Fy_y_lo": force[1],
        "mass_drift": result.trackers["mass_drift"].values[-1],
        "wall_time": result.wall_time,
    }


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--full", action="store_true", help="one period per speed (T = 1.76 s)")
    args = parser.parse_args(argv)
    t_end = T if args.full else T / 8

    rows = []
    for v0 in SPEEDS:
        sim = setup({"run.t_end": t_end}, v0=v0)
        print(f"v0 = {v0} m/s: grid {sim.grid.shape}, dt = {sim.dt:.3g} s, "
              f"{math.ceil(t_end / sim.dt - 1e-9)} steps to t = {t_end:.4g} s", flush=True)
        rows.append(run_one(sim))

    print(f"\nt_end = {t_end:.4g} s; end values unless noted")
    print(f"{'v0 (m/s)':>9} {'max|v|/v0':>10} {'E_kin (J)':>11} {'Fx y_lo (N)':>12} "
          f"{'Fy y_lo (N)':>12} {'mass drift':>11} {'wall (s)':>9}")
    for r in rows:
        print(f"{r['v0']:9.3f} {r['vmax_over_v0']:10.3f} {r['kinetic_energy']:11.3e} "
              f"{r['Fx_y_lo']:12.4e} {r['Fy_y_lo']:12.4e} {r['mass_drift']:11.1e} "
              f"{r['wall_time']:9.1f}")


if __name__ == "__main__":
    main()
