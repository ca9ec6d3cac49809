"""Tiny-mode run of the sensitivity benchmark: files written, every variation run, finite
numbers, and two physics checks that hold on any grid (no timing assertions)."""

from __future__ import annotations

import json
import math

import pytest

from benchmarks import sensitivity
from benchmarks.__main__ import BENCHMARKS

PNG = b"\x89PNG\r\n\x1a\n"


def _finite(x) -> bool:
    return x is not None and math.isfinite(x)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    out = tmp_path_factory.mktemp("sensitivity")
    sensitivity.run(tiny=True, out_dir=out)
    assert (out / "sensitivity.png").read_bytes()[:8] == PNG
    return json.loads((out / "sensitivity.json").read_text())


def _runs(data):
    return [r for p in data["parameters"].values() for r in p["runs"]]


def test_sensitivity_tiny_json(data):
    assert "sensitivity" in BENCHMARKS
    assert data["machine"]["python"] and "py-pde" in data["machine"]["versions"]
    assert data["tiny"] is True
    assert set(data["parameters"]) == {"gdot_min", "mu_cap", "grid"}
    expected = sensitivity.variations(tiny=True)
    for param, res in data["parameters"].items():
        assert [r["label"] for r in res["runs"]] == [s["label"] for s in expected[param]]
        assert sum(r["default"] for r in res["runs"]) == 1, param
    for r in _runs(data):
        assert r["ok"], (r["label"], r["reason"])
        assert r["observables"]["n_force_samples"] >= 1
        for k in sensitivity.OBSERVABLES:
            assert _finite(r["observables"][k]), (r["label"], k)
        for k in sensitivity.HEADLINE:
            assert _finite(r["relative_change"][k]), (r["label"], k)
        assert abs(r["mass_drift"]) < 1e-10
        if r["default"]:
            assert all(v == 0 for v in r["relative_change"].values() if v is not None)
    gc = data["grid_convergence"]
    for k in sensitivity.HEADLINE:
        assert isinstance(gc[k]["converged"], bool) and _finite(gc[k]["change_default_to_fine"])


def test_wall_force_stays_at_or_below_the_frictional_limit(data):
    """The shear stress of the frictional law, 2 mu D_xy with mu = P sin^2(phi) / q and
    q >= 2 sin(phi) sqrt(J2) >= 2 sin(phi) |D_xy|, is at most P sin(phi): the moving walls can
    pass on at most sum P sin(phi) dA. With sin(phi) in mu instead of sin^2(phi) (the paper's
    printed yield function) the ratio would be near 1 / sin(phi) = 2. The walls slide under
    the powder at yield, so they pass on most of the limit (0.87-0.92 in tiny mode, 0.97-0.99
    in the full run)."""
    for r in _runs(data):
        o = r["observables"]
        assert o["force_ratio_max"] <= 1.05, r["label"]
        assert 0.5 < o["force_ratio"] <= 1.05, r["label"]
        assert 0 < o["wall_force_N"] <= 1.05 * o["friction_limit_N"], r["label"]


def test_the_viscosity_cap_lets_the_powder_move_more(data):
    """A cap lowers the viscosity where it binds, and never raises it: the bulk moves faster,
    the lower the cap the faster (100 Pa s > 1000 Pa s > uncapped)."""
    runs = {r["label"]: r["observables"]["mean_speed_over_v0"]
            for r in data["parameters"]["mu_cap"]["runs"]}
    assert runs["mu_cap 100"] > runs["mu_cap 1000"] > runs["uncapped"]


def test_file_observables_match_the_run_in_memory_and_skip_states_off_the_save_grid(tmp_path):
    """The observables read back from an output file equal those of the same run's states
    in memory; a state stored between the save times (where a piece of a long run stopped)
    is left out unless asked for, and with it the numbers would differ."""
    import numpy as np
    from pde import MemoryStorage

    from pde_powder.io import append_state
    from pde_powder.simulation import Simulation

    scene = sensitivity.make_scene([], tiny=True)
    path = tmp_path / "run.h5"
    sim = Simulation(scene, path, progress=False)
    mem = MemoryStorage()
    sim.run(extra_trackers=[mem.tracker(scene.run.save_every)])
    times, data = np.asarray(mem.times, dtype=float), np.asarray(mem.data, dtype=float)
    window = sensitivity.WINDOW_TINY
    ref = sensitivity.observables(sim, times, data, window)
    got = sensitivity.file_observables(path, window)
    assert got["stored_times_used"] == pytest.approx(times.tolist(), rel=0, abs=1e-12)
    for key in (*sensitivity.OBSERVABLES, "centre_eps_t0", "force_ratio_max"):
        assert got[key] == pytest.approx(ref[key], rel=1e-12, abs=1e-15), key
    assert got["eps_min_end"] == pytest.approx(float(data[-1, 0].min()), rel=1e-15)

    # a piece that stopped half a save interval after the end, in a dilated state
    odd = data[-1].copy()
    odd[0] = 0.3
    append_state(path, odd, float(times[-1] + 0.5 * scene.run.save_every))
    again = sensitivity.file_observables(path, window)
    for key in sensitivity.OBSERVABLES:
        assert again[key] == pytest.approx(got[key], rel=1e-12, abs=1e-15), key
    with np.errstate(invalid="ignore"):  # no pressure at eps = 0.3: force / limit is 0 / 0
        every_state = sensitivity.file_observables(path, window, regular_only=False)
    assert every_state["eps_min_end"] == pytest.approx(0.3)
    assert every_state["cells_below_eps_min_end"] == odd[0].size
    assert every_state["centre_eps"] != pytest.approx(got["centre_eps"], rel=1e-6)
