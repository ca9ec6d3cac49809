"""The throughput and scaling benchmarks in tiny mode: files written, metadata, coverage
of grids and threads, finite numbers, the stock-operator composition agreeing with the
fused rate to truncation level, and the one timing fact that holds on any machine (more
cells take longer); the ratios the benchmark derives from its timings are not re-derived
here."""

from __future__ import annotations

import json
import math

import numba
import numpy as np

from benchmarks import scaling, throughput

PNG = b"\x89PNG\r\n\x1a\n"


def _finite_positive(x) -> bool:
    return x is not None and math.isfinite(x) and x > 0


def _check_files(tmp_path, name: str) -> dict:
    json_path, png_path = tmp_path / f"{name}.json", tmp_path / f"{name}.png"
    assert json_path.is_file() and png_path.is_file()
    assert png_path.read_bytes()[:8] == PNG
    data = json.loads(json_path.read_text())
    machine = data["machine"]
    assert machine["cpu_count"] and machine["python"] and machine["platform"]
    assert {"py-pde", "numba", "numpy"} <= set(machine["versions"])
    assert data["tiny"] is True
    return data


def test_throughput_tiny(tmp_path):
    throughput.run(tiny=True, out_dir=tmp_path)
    data = _check_files(tmp_path, "throughput")
    expected_threads = [n for n in throughput.THREADS if n <= numba.config.NUMBA_NUM_THREADS]
    assert [int(t) for t in data["threads"]] == expected_threads
    assert data["settings"]["threads_skipped"] == [
        n for n in throughput.THREADS if n not in expected_threads]
    grids = [list(g) for g in throughput.GRIDS_TINY]
    for th, per in data["threads"].items():
        bw = per["bandwidth"]
        assert _finite_positive(bw["copy_Bps"]) and _finite_positive(bw["triad_Bps"])
        assert bw["bound_Bps"] == max(bw["copy_Bps"], bw["triad_Bps"])
        assert set(per["materials"]) == set(throughput.CASES)
        for mat, rows in per["materials"].items():
            assert [r["cells"] for r in rows] == grids, (th, mat)
            for r in rows:
                assert r["n_cells"] == int(np.prod(r["cells"]))
                for key in ("fused", "stock", "bound", "face_fluxes_prealloc", "alloc_touch"):
                    assert _finite_positive(r[key]["Mcells_per_s"]), (th, mat, key)
                assert r["fused"]["compile_s"] >= 0
            # eight times the cells take longer in the fused kernel (the timing measures
            # the kernel, not a constant call overhead)
            small, large = rows
            assert large["fused"]["s"] > small["fused"]["s"], (th, mat)
    for mat in throughput.CASES:
        a = data["agreement"][mat]
        # the two discretisations differ by truncation error: the difference shrinks at
        # close to second order under refinement and is small on the finer grid
        for key in ("deps_dt", "dv_dt"):
            assert a["observed_order"][key] > 1.5, (mat, key, a)
            assert a["rel_diff_fine"][key] < 0.05, (mat, key, a)
        assert a["truncation_level"] is True
    assert isinstance(data["goal"]["met"], bool)


def test_stock_rate_is_an_independent_composition():
    """Both rates reproduce an exact value: for uniform eps and the linear shear flow
    v = (gdot (y - y_mean), 0, 0) without gravity, the pressure gradient, the advection
    ((v.grad) v_x = v_y gdot = 0) and the viscous force (lap v = grad div v = 0) vanish,
    so the rate is zero in the interior (the walls, which do not match the field, only
    act on the two outer layers)."""
    model, grid = throughput.make_case("glycerin", [6, 18, 8], box=throughput.BOX_TINY)
    y = grid.cell_coords[..., 1]
    data = np.zeros((4,) + grid.shape)
    data[0] = 1.0
    data[1] = 0.05 * (y - y.mean())
    sl = (slice(None),) + throughput.interior_slices(grid)
    for rate in (throughput.make_stock_rate(model, grid, "scipy"),
                 throughput.make_fused_rate(model, grid)):
        assert np.max(np.abs(rate(data, 0.1)[sl])) < 1e-10


def test_scaling_tiny(tmp_path, monkeypatch):
    # two grids (a factor 8 in cells) give the slopes; each grid is a fresh interpreter
    monkeypatch.setattr(scaling, "FACTORS_TINY", (1.0, 2.0))
    scaling.run(tiny=True, out_dir=tmp_path)
    data = _check_files(tmp_path, "scaling")
    rows = data["grids"]
    assert [r["cells"] for r in rows] == scaling.grids(tiny=True)
    n = [r["n_cells"] for r in rows]
    assert n == sorted(n) and n[-1] > n[0]
    for r in rows:
        assert r["n_cells"] == int(np.prod(r["cells"]))
        assert r["n_steps"] == scaling.N_STEPS_TINY and r["threads"] == 1
        for key in ("step_s", "rate_s", "peak_rss_bytes", "traced_peak_bytes"):
            assert _finite_positive(r[key]), key
        assert math.isfinite(r["rss_delta_per_cell"]) and r["compile_s"] >= 0
    for key in ("step_exponent", "rate_exponent", "rss_slope_bytes_per_cell"):
        assert math.isfinite(data["fit"][key]), key
    # the slope of the rate time over the cell count: positive (more cells take longer)
    # and at most linear-plus-noise (the rate is O(N))
    assert 0 < data["fit"]["rate_exponent"] < 1.5, data["fit"]
