"""The glycerin verification: exact plates solution, and grid convergence of the 3D box.

What it shows
    (a) ``plates``: glycerin between the two moving walls only (x and z
        periodic). The wall y = 0 moves at +v0 s(t) and y = L at -v0 s(t), with
        s a square wave, v0 = 13 cm/s and T = 1.76 s. The script compares v_x
        over two periods with the exact square-wave response from rest,
        ``pde_powder.physics.reference.plates_device``, at every stored time
        (every T/16). It skips the switch instants t = j T/2, where the state
        lies between the wall's two limits. It runs on 56, 112 and 224 cells
        (also 448 with ``--full``) with dt nu / dx^2 = 0.3 held fixed, so the
        time error falls with the space error. It prints the largest and the
        RMS error over y and t, both relative to v0, and the observed orders
        log2(e(n) / e(2n)). The scheme is second order.
    (b) ``glycerin-box``: glycerin in the full 3D device. The coarse grid
        [6, 24, 10] runs for 2.5 periods. v_x on the plane z = 2.92 cm (the
        plane of the paper's Fig. 3, from ``pde_powder.viz.interp_plane``) is
        compared with a finer run, interpolated (bilinear in x-y) to the coarse
        points. The script prints the fraction of coarse values within 0.5 cm/s
        of the finer run, at the last stored time t = 2.5 T and as the minimum
        over the stored times of the last period. The default finer run is
        [9, 36, 15]. ``--full`` uses the finest grid affordable here, [12, 48, 20]
        (refining further pushes the grid past 20 000 cells, where the kernel
        goes multi-threaded and slows down badly on a busy 2-core machine), and
        also reports [9, 36, 15] against it. The paper made the same kind of
        comparison against STAR-CCM+ and found 83.5 % of the values within
        0.5 cm/s. Here the reference is this code on a finer grid, so the
        number measures grid convergence and not agreement with another code.

How to run
    python examples/glycerin_verification.py           # default mode
    python examples/glycerin_verification.py --full    # adds plates 448, box [12, 48, 20]

How long it takes
    Default mode: 25 s on the 2-core VM of the benchmarks (one core busy
    with another job), with the numba kernels already cached: plates about 12 s and
    box about 11 s of solver time, plus start-up.
    ``--full``: an estimated 1.5-2 minutes. This is an estimate from measured
    times per step: plates 448 about 0.7 ms x 5.3e4 steps, box [12, 48, 20]
    about 5 ms x 7.3e3 steps.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
import pde
from scipy.interpolate import RegularGridInterpolator

from pde_powder.physics.reference import plates_device
from pde_powder.scene import load_scene
from pde_powder.scene import override_strings as as_overrides  # noqa: F401 (public)
from pde_powder.simulation import Simulation
from pde_powder.viz import interp_plane

T = 1.76  #: wall period (s)
DT_FACTOR = 0.3  #: dt nu / dx^2 of the plates runs
PLATES_CELLS = (56, 112, 224)
PLATES_CELLS_FULL = (56, 112, 224, 448)
COARSE = [6, 24, 10]
FINE = [9, 36, 15]
FINE_FULL = [12, 48, 20]
Z_PLANE = 0.0292  #: height (m) of the compared plane
TOLERANCE = 0.005  #: 0.5 cm/s, in m/s


# --------------------------------------------------------------------------- set-up


def setup(overrides: dict[str, object] | None = None, output=None) -> Simulation:
    """The 3D ``glycerin-box`` on the coarse grid [6, 24, 10] for 2.5 periods.

    ``overrides`` (dotted scene keys -> Python values) are applied after these
    defaults, so they win.
    """
    base = {"grid.cells": COARSE, "run.t_end": 2.5 * T}
    base.update(overrides or {})
    return Simulation(load_scene("glycerin-box", as_overrides(base)), output, progress=False)


def setup_plates(cells: int = 224, overrides: dict[str, object] | None = None,
                 output=None) -> Simulation:
    """The ``plates`` scene on ``cells`` cells across the gap.

    Unless ``run.dt`` is overridden, dt is the largest step with
    dt nu / dx^2 <= DT_FACTOR that divides run.save_every.
    """
    base = {"grid.cells": [1, int(cells), 1]}
    base.update(overrides or {})
    scene = load_scene("plates", as_overrides(base))
    if "run.dt" not in base:
        nu = scene.material.mu / (scene.material.rho_s * scene.initial.eps)
        dy = scene.spacing[1]
        save = scene.run.save_every
        base["run.dt"] = save / math.ceil(save / (DT_FACTOR * dy * dy / nu))
        scene = load_scene("plates", as_overrides(base))
    return Simulation(scene, output, progress=False)


# --------------------------------------------------------------------------- (a) plates


def run_stored(sim: Simulation) -> tuple[pde.MemoryStorage, object]:
    """Run ``sim``, keeping every ``run.save_every`` state in memory."""
    storage = pde.MemoryStorage()
    result = sim.run(extra_trackers=[storage.tracker(sim.scene.run.save_every)])
    return storage, result


def plates_errors(sim: Simulation) -> dict[str, float]:
    """Run a plates simulation; errors of v_x against ``plates_device`` relative to v0."""
    scene = sim.scene
    wall = scene.walls.y_lo
    v0, period, gap = wall.speed, wall.period, scene.box.size[1]
    nu = scene.material.mu / (scene.material.rho_s * scene.initial.eps)
    y = sim.grid.axes_coords[1]
    storage, result = run_stored(sim)
    max_err, squares = 0.0, []
    for t, field in storage.items():
        k = t / (period / 2)
        if abs(k - round(k)) < 1e-6:  # t = 0 and the switch instants
            continue
        err = field.data[1, 0, :, 0] - plates_device(y, t, gap, v0, nu, period)
        max_err = max(max_err, float(np.max(np.abs(err))))
        squares.append(float(np.mean(err**2)))
    return {"cells": sim.grid.shape[1], "dt": sim.dt, "max": max_err / abs(v0),
            "rms": math.sqrt(np.mean(squares)) / abs(v0), "n_times": len(squares),
            "mass_drift": result.trackers["mass_drift"].values[-1], "wall": result.wall_time}


# --------------------------------------------------------------------------- (b) 3D box


def vx_planes(sim: Simulation) -> dict[str, object]:
    """Run a box simulation; v_x (m/s) on the plane z = Z_PLANE at every stored time."""
    storage, result = run_stored(sim)
    x, y, z = sim.grid.axes_coords
    planes = [interp_plane(field.data[1], z, axis=2, value=Z_PLANE) for field in storage]
    return {"cells": list(sim.grid.shape), "x": x, "y": y, "times": np.array(storage.times),
            "planes": planes, "wall": result.wall_time,
            "mass_drift": result.trackers["mass_drift"].values[-1]}


def fraction_within(coarse: dict, fine: dict, index: int, tol: float = TOLERANCE) -> float:
    """Fraction of the coarse plane's v_x values within ``tol`` (m/s) of the fine
    plane, interpolated to the coarse (x, y) points, at stored time ``index``."""
    interp = RegularGridInterpolator((fine["x"], fine["y"]), fine["planes"][index])
    xx, yy = np.meshgrid(coarse["x"], coarse["y"], indexing="ij")
    ref = interp(np.stack([xx.ravel(), yy.ravel()], axis=-1)).reshape(xx.shape)
    return float(np.mean(np.abs(coarse["planes"][index] - ref) <= tol))


def compare(coarse: dict, fine: dict) -> tuple[float, float]:
    """(fraction at the last stored time, minimum over the stored times of the last period)."""
    assert np.allclose(coarse["times"], fine["times"]), "runs must store the same times"
    times = coarse["times"]
    last = [i for i, t in enumerate(times) if t >= times[-1] - T - 1e-9]
    fractions = [fraction_within(coarse, fine, i) for i in last]
    return fractions[-1], min(fractions)


# --------------------------------------------------------------------------- main


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--full", action="store_true",
                        help="plates up to 448 cells, box reference [12, 48, 20]")
    args = parser.parse_args(argv)
    t_start = time.perf_counter()

    print("(a) plates vs the exact square-wave solution, two periods, dt nu/dx^2 = "
          f"{DT_FACTOR}")
    print(f"{'cells':>6} {'dt (s)':>10} {'max err/v0':>11} {'order':>6} {'rms err/v0':>11} "
          f"{'order':>6} {'mass drift':>11} {'wall (s)':>9}")
    prev = None
    for n in PLATES_CELLS_FULL if args.full else PLATES_CELLS:
        e = plates_errors(setup_plates(n))
        orders = ("", "") if prev is None else (
            f"{math.log2(prev['max'] / e['max']):.2f}", f"{math.log2(prev['rms'] / e['rms']):.2f}")
        print(f"{e['cells']:6d} {e['dt']:10.3e} {e['max']:11.3e} {orders[0]:>6} "
              f"{e['rms']:11.3e} {orders[1]:>6} {e['mass_drift']:11.1e} {e['wall']:9.1f}",
              flush=True)
        prev = e

    print(f"\n(b) glycerin-box, 2.5 periods: v_x on z = {100 * Z_PLANE} cm, "
          f"|v_x - v_x(reference)| <= {100 * TOLERANCE} cm/s")
    ref_cells = FINE_FULL if args.full else FINE
    grids = [COARSE, FINE] if args.full else [COARSE]
    runs = [vx_planes(setup({"grid.cells": cells})) for cells in grids + [ref_cells]]
    ref = runs[-1]
    for run in runs:
        print(f"  {str(run['cells']):>13}: solver loop {run['wall']:5.1f} s, "
              f"mass drift {run['mass_drift']:.1e}")
    for run in runs[:-1]:
        final, worst = compare(run, ref)
        print(f"  {run['cells']} vs {ref['cells']}: {100 * final:.1f} % within "
              f"at t = {run['times'][-1]:.3g} s; at least {100 * worst:.1f} % over the last "
              "period's stored times")
    print("  (the paper: 83.5 % within 0.5 cm/s of STAR-CCM+)")
    print(f"\ntotal {time.perf_counter() - t_start:.1f} s")


if __name__ == "__main__":
    main()
