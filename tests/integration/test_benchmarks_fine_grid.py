"""The fine-grid benchmark in tiny mode: files, finite numbers, mass conserved, steps far
above the explicit viscous limit and the antiphase walls' opposite forces (no timing
assertions)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest


@pytest.fixture(scope="module")
def first_piece(tmp_path_factory):
    """One tiny run that stores its states: the benchmark's output and the first piece of
    the run in pieces."""
    from benchmarks import fine_grid

    out_dir = tmp_path_factory.mktemp("fine_grid")
    store = out_dir / "run.h5"
    return out_dir, store, fine_grid.run(tiny=True, out_dir=out_dir, store=store)


def test_fine_grid_tiny(first_piece):
    from benchmarks import fine_grid

    tmp_path, _, out = first_piece
    data = json.loads((tmp_path / "fine_grid.json").read_text())
    assert (tmp_path / "fine_grid.png").read_bytes()[:4] == b"\x89PNG"
    assert data["grid"] == fine_grid.TINY["grid"]
    for key in ("wall_s", "warm_up_s", "dt_min_s", "dt_max_s", "centre_eps", "max_speed_over_v0"):
        assert math.isfinite(data[key]) and data[key] > 0, key
    assert data["steps"] > 0 and data["picard_total"] >= data["steps"]
    assert abs(data["mass_drift"]) < 1e-12
    # steps far above the explicit viscous limit (the point of the stepper)
    assert data["dt_max_s"] > 100 * data["limits_s"]["viscous"]
    # the walls slide in antiphase: opposite x forces; the powder moves slower than the walls
    fx = data["wall_force_x_N"]
    assert np.sign(fx["y_lo"]) == -np.sign(fx["y_hi"])
    assert data["max_speed_over_v0"] < 1.0
    assert out["history"] and len(out["history"]) >= data["steps"]


def test_fine_grid_in_pieces_reports_every_segment(first_piece):
    from benchmarks import fine_grid
    from pde_powder.scene.builtins import T

    tmp_path, store, first = first_piece
    second = fine_grid.run(tiny=True, out_dir=tmp_path / "second", store=store, resume=True,
                           t_end=T / 8)
    assert first["t_final_s"] == second["t_start_s"] == T / 16
    assert second["successful"] and second["t_final_s"] == T / 8
    segs = second["segments"]
    assert [s["t_start"] for s in segs] == [0.0, T / 16]
    assert [s["steps"] for s in segs] == [first["steps"], second["steps"]]
    assert second["segments_wall_s"] == sum(s["wall_time_s"] for s in segs)
    assert second["segments_gmres_total"] == first["gmres_total"] + second["gmres_total"]
