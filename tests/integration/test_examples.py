"""The scripts in examples/: each one's ``setup`` builds a runnable Simulation, here run at
a tiny size, and the results are checked against properties the examples do not compute
themselves (mass conservation, finite states, eps bounds, the requested wall speed)."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pde
import pytest

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
TINY = [3, 8, 4]


def load_example(name: str):
    """Import ``examples/<name>.py`` by path, without running its main()."""
    path = EXAMPLES / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"pde_powder_example_{name}", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def check_state(sim, result, storage=None):
    """Mass conserved, every value finite and 0 < eps < eps_max in every state seen."""
    assert abs(result.trackers["mass_drift"].values[-1]) < 1e-12
    eps_max = getattr(sim.scene.material, "eps_max", math.inf)
    states = [result.state] + (list(storage) if storage is not None else [])
    for state in states:
        assert np.all(np.isfinite(state.data))
        eps = state.data[0]
        assert np.all(eps > 0) and np.all(eps < eps_max)
    # the independent mass check: sum(eps) is unchanged (uniform cells)
    m0 = sim.state0.data[0].sum()
    assert abs(result.state.data[0].sum() - m0) < 1e-12 * m0


@pytest.mark.parametrize("name", ["paper_box", "wall_speed_variation", "glycerin_verification",
                                  "long_run_in_pieces"])
def test_example_has_docstring_setup_and_main(name):
    module = load_example(name)
    doc = module.__doc__ or ""
    for part in ("What it shows", "How to run", "How long it takes", f"examples/{name}.py"):
        assert part in doc
    assert callable(module.setup) and callable(module.main)


def test_overrides_are_written_as_toml():
    module = load_example("paper_box")
    got = module.as_overrides({"grid.cells": [3, 8, 4], "run.t_end": 0.1, "run.stepper": "euler",
                               "run.adaptive": False, "walls.y_hi": {"kind": "no_slip"}})
    assert got == ["grid.cells=[3, 8, 4]", "run.t_end=0.1", 'run.stepper="euler"',
                   "run.adaptive=false", 'walls.y_hi={kind = "no_slip"}']
    sim = module.setup({"run.stepper": "euler", "grid.cells": TINY, "run.cfl": 0.25})
    assert sim.scene.run.stepper == "euler" and sim.scene.run.cfl == 0.25


def test_paper_box_tiny(tmp_path):
    module = load_example("paper_box")
    t_end = 2e-4
    out = tmp_path / "pb.h5"
    sim = module.setup({"grid.cells": TINY, "run.t_end": t_end, "run.save_every": t_end},
                       output=out)
    assert sim.scene.name == "paper-box" and sim.grid.shape == tuple(TINY)
    result = sim.run()
    check_state(sim, result)
    st = pde.FileStorage(str(out), write_mode="read_only")
    try:
        assert len(st) == 2 and abs(st.times[-1] - t_end) < 1e-12
        np.testing.assert_array_equal(st[-1].data, result.state.data)
    finally:
        st.close()
    # the "centre" cell: it touches (W/2, L/2, H/2), i.e. lies within half a cell of it
    index = module.centre_index(sim)
    assert index[0] == 1  # 3 cells in x: the middle one holds x = W/2
    for i, n, size in zip(index, TINY, sim.scene.box.size):
        centre = (i + 0.5) * size / n
        assert abs(centre - size / 2) <= 0.5 * size / n * (1 + 1e-9)


@pytest.mark.parametrize("v0", [0.065, 0.26])
def test_wall_speed_variation_tiny(v0):
    module = load_example("wall_speed_variation")
    t_end = 2e-4
    sim = module.setup({"grid.cells": TINY, "run.t_end": t_end, "run.save_every": t_end}, v0=v0)
    assert sim.scene.walls.y_lo.speed == v0
    assert sim.scene.walls.y_hi.speed == -v0
    assert {"kinetic_energy", "wall_force"} <= set(sim.scene.diagnostics.trackers)
    row = module.run_one(sim)
    assert row["v0"] == v0
    assert row["kinetic_energy"] > 0 and np.isfinite(row["Fx_y_lo"]) and np.isfinite(row["Fy_y_lo"])
    assert 0 < row["vmax_over_v0"] <= 1.0 + 1e-9  # the walls drive; nothing moves faster
    assert abs(row["mass_drift"]) < 1e-12


def test_glycerin_box_tiny(monkeypatch):
    """One run serves the state checks and the plane helper: the plane z = 2.92 cm is the
    linear interpolation between the two cell centres around it."""
    module = load_example("glycerin_verification")
    sim = module.setup({"grid.cells": TINY, "run.t_end": 0.011, "run.save_every": 0.011})
    assert sim.scene.name == "glycerin-box" and sim.grid.shape == tuple(TINY)
    kept, run_stored = {}, module.run_stored

    def keep(s):
        kept["out"] = run_stored(s)
        return kept["out"]

    monkeypatch.setattr(module, "run_stored", keep)
    run = module.vx_planes(sim)
    storage, result = kept["out"]
    check_state(sim, result, storage)
    assert run["mass_drift"] == result.trackers["mass_drift"].values[-1]
    z = sim.grid.axes_coords[2]
    k = int(np.searchsorted(z, module.Z_PLANE)) - 1
    assert z[k] < module.Z_PLANE < z[k + 1]
    w = (module.Z_PLANE - z[k]) / (z[k + 1] - z[k])
    for plane, field in zip(run["planes"], storage):
        vx = field.data[1]
        np.testing.assert_allclose(plane, (1 - w) * vx[:, :, k] + w * vx[:, :, k + 1],
                                   rtol=1e-12, atol=1e-15)
    assert run["planes"][-1].shape == (3, 8)
    assert np.max(np.abs(run["planes"][-1])) > 0  # the wall has set the fluid moving


def test_fraction_within_counts_the_values_inside_the_tolerance():
    """A linear v_x(x, y) is reproduced exactly by the interpolation to the coarse points,
    so offsets of 0.5 and 2 tolerances on known points give a known fraction."""
    module = load_example("glycerin_verification")
    tol = module.TOLERANCE

    def plane(x, y):
        xx, yy = np.meshgrid(x, y, indexing="ij")
        return 0.3 * xx - 0.7 * yy + 0.01

    fx, fy = np.linspace(0, 0.03, 13), np.linspace(0, 0.2, 41)
    cx, cy = np.linspace(0.002, 0.028, 3), np.linspace(0.01, 0.19, 8)
    offset = np.full((3, 8), 0.5 * tol)
    offset[0, :5] = -2.0 * tol
    offset[2, 7] = 2.0 * tol
    fine = {"x": fx, "y": fy, "planes": [plane(fx, fy)]}
    coarse = {"x": cx, "y": cy, "planes": [plane(cx, cy) + offset]}
    assert module.fraction_within(coarse, fine, 0) == pytest.approx(18 / 24)
    assert module.fraction_within(coarse, fine, -1, tol=3 * tol) == 1.0


def test_plates_tiny():
    module = load_example("glycerin_verification")
    sim = module.setup_plates(16, {"run.t_end": 0.22})
    scene = sim.scene
    nu = scene.material.mu / (scene.material.rho_s * scene.initial.eps)
    dy = scene.box.size[1] / 16
    assert sim.dt * nu / dy**2 <= module.DT_FACTOR + 1e-12
    n = scene.run.save_every / sim.dt
    assert abs(n - round(n)) < 1e-9  # the step divides save_every
    storage = pde.MemoryStorage()
    result = sim.run(extra_trackers=[storage.tracker(scene.run.save_every)])
    check_state(sim, result, storage)
    v0 = scene.walls.y_lo.speed
    vx = result.state.data[1, 0, :, 0]
    assert np.all(np.abs(vx) < v0) and vx[0] > 0 > vx[-1]  # dragged by +v0 / -v0 walls


def test_long_run_in_pieces_tiny(tmp_path):
    """Three pieces give one file with every stored time once, one segment per piece, and
    the mass of the first state (the pieces join without loss)."""
    module = load_example("long_run_in_pieces")
    out = tmp_path / "long.h5"
    over = {"grid.cells": TINY, "run.save_every": 0.01}
    segments = module.run_in_pieces(0.03, 0.01, over, out, log=lambda *_: None)
    assert [s["t_start"] for s in segments] == pytest.approx([0.0, 0.01, 0.02])
    st = pde.FileStorage(str(out), write_mode="read_only")
    try:
        np.testing.assert_allclose(st.times, [0.0, 0.01, 0.02, 0.03], atol=1e-12)
        data = np.asarray(st.data)
        assert st.info["successful"]
    finally:
        st.close()
    np.testing.assert_allclose(data[:, 0].sum(axis=(1, 2, 3)), data[0, 0].sum(), rtol=1e-13)
    # run again: nothing left to do, the file is unchanged
    assert len(module.run_in_pieces(0.03, 0.01, over, out, log=lambda *_: None)) == 3


def test_sweep_gdot_min_tiny(tmp_path):
    """The example's sweep at a tiny size on 2 workers: every variant done, the files the
    docstring names written, mass conserved, and the mean speed higher at a 1000 times
    higher strain-rate floor (it lowers the viscosity of the slowly sheared powder)."""
    module = load_example("sweep_gdot_min")
    doc = module.__doc__ or ""
    for part in ("What it shows", "How to run", "How long it takes", "examples/sweep_gdot_min.py"):
        assert part in doc
    assert callable(module.main)
    sweep = module.setup({"grid.cells": TINY, "run.t_end": 0.11, "run.save_every": 0.0275},
                         factors=(0.1, 100.0))
    result = sweep.run(tmp_path / "sweep", jobs=2, progress=False)
    assert [r["status"] for r in result.rows] == ["done", "done"]
    for name in ("sweep.json", "sweep.csv", "sweep.toml"):
        assert (tmp_path / "sweep" / name).is_file()
    assert len(result.plots) == len(module.OBSERVABLES)
    low, high = (r["observables"] for r in result.rows)
    for o in (low, high):
        assert abs(o["mass_drift"]) < 1e-12
    assert high["mean_speed_over_v0"] > low["mean_speed_over_v0"]
