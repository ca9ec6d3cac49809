"""The paper's powder scene: dense powder in the oscillatory shear box.

What it shows
    The built-in scene ``paper-box``: powder (frictional plastic-potential
    rheology with the paper's uncapped viscosity) in the 2.79 x 22.36 x
    5.08 cm box. The walls y = 0 and y = L slide along x in antiphase
    (+v0 / -v0, v0 = 13 cm/s) as a square wave of period T = 1.76 s. The side
    walls and the floor are no-slip and the top is a free surface. The powder
    starts at rest from the hydrostatic eps profile and runs two periods with
    the adaptive semi-implicit stepper (implicit viscous stress, implicit
    linearised pressure). The script runs the scene on its built-in grid
    (14 x 112 x 26 cells, 2 mm), writes the stored states to ``paper-box.h5`` and the
    paper's Figs. 3-12 plus ``dead_zone.csv`` to ``paper-box-figures/``. It
    then prints eps in the cell nearest the box centre (W/2, L/2, H/2) before
    and after the run, the relative mass drift and the largest speed |v|.

How to run
    python examples/paper_box.py            # two periods, t_end = 2T = 3.52 s
    python examples/paper_box.py --quick    # smoke run, t_end = T/8 = 0.22 s

    Both write ``paper-box.h5`` and ``paper-box-figures/`` into the current
    folder; an existing ``paper-box.h5`` is refused unless ``--overwrite`` is given.

How long it takes
    On the 2-core x86_64 VM of the benchmarks (2 numba threads, nothing else
    running) the two periods on 14 x 112 x 26 cells take 455 s of solver time
    (7.6 min; 898 steps, 5559 Picard and 77 346 GMRES iterations; the
    ``fine_grid`` record, docs/benchmarks.md "Fine grid"), the figures 3 s more. ``--quick`` is not timed: it holds the start-up transient, whose
    short steps make it dearer than its eighth of the run. If the numba kernels
    are not cached yet, the first run needs another 30-90 s to compile them.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from pde_powder.scene import load_scene
from pde_powder.scene import override_strings as as_overrides  # noqa: F401 (public)
from pde_powder.simulation import Simulation
from pde_powder.viz import make_all_figures

SCENE = "paper-box"
T = 1.76  #: wall period (s)


def setup(overrides: dict[str, object] | None = None, output=None,
          overwrite: bool = False) -> Simulation:
    """The ``paper-box`` simulation.

    Args:
        overrides: dotted scene keys -> Python values, e.g.
            ``{"grid.cells": [3, 8, 4], "run.t_end": 2e-4}``
        output: HDF5 path for the stored states, or None (store nothing)
        overwrite: replace an existing ``output`` (else it is refused)
    """
    scene = load_scene(SCENE, as_overrides(overrides))
    return Simulation(scene, output, progress=False, overwrite=overwrite)


def centre_index(sim: Simulation) -> tuple[int, int, int]:
    """Index of the cell whose centre is nearest to (W/2, L/2, H/2)."""
    return tuple(int(np.argmin(np.abs(c - 0.5 * s)))
                 for c, s in zip(sim.grid.axes_coords, sim.scene.box.size))


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="run only T/8 (a smoke run)")
    parser.add_argument("--overwrite", action="store_true", help="replace paper-box.h5")
    args = parser.parse_args(argv)

    output = Path(f"{SCENE}.h5")
    overrides = {"run.t_end": T / 8} if args.quick else {}
    sim = setup(overrides, output=output, overwrite=args.overwrite)
    run = sim.scene.run
    steps = ("adaptive steps" if run.adaptive
             else f"{math.ceil(run.t_end / sim.dt - 1e-9)} steps")
    print(f"{SCENE}: grid {sim.grid.shape}, stepper {sim.stepper.name}, first dt = "
          f"{sim.dt:.3g} s, {steps} to t = {run.t_end:.4g} s")

    t0 = time.perf_counter()
    result = sim.run()
    print(f"solver loop: {result.wall_time:.1f} s")

    figures = Path(f"{SCENE}-figures")
    paths = make_all_figures(output, figures)
    print(f"wrote {output} and {len(paths)} files in {figures}/ "
          f"({time.perf_counter() - t0:.1f} s in all)")

    idx = centre_index(sim)
    centre = tuple(float(c[i]) for c, i in zip(sim.grid.axes_coords, idx))
    eps0 = float(sim.state0.data[0][idx])
    eps1 = float(result.state.data[0][idx])
    speed = np.sqrt(np.sum(result.state.data[1:] ** 2, axis=0))
    print(f"centre cell {idx} at ({', '.join(f'{100 * c:.3g}' for c in centre)}) cm: "
          f"eps = {eps0:.6f} at t = 0, {eps1:.6f} at t = {run.t_end:.4g} s")
    if "mass_drift" in result.trackers:
        print(f"mass drift (M(t) - M(0)) / M(0) = {result.trackers['mass_drift'].values[-1]:.3e}")
    print(f"max |v| at the end = {100 * speed.max():.3f} cm/s")
    if "max_speed" in result.trackers:
        vmax = max(result.trackers["max_speed"].values)
        print(f"max |v| over the run (max_speed tracker) = {100 * vmax:.3f} cm/s "
              f"= {vmax / sim.scene.reference_speed:.3f} v0")


if __name__ == "__main__":
    main()
