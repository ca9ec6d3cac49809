"""A tiny sweep on the local pool (2 jobs) of the paper box on 3 x 9 x 3 cells: one bad
value and one worker killed by SIGKILL mid-run are recorded and the others finish; a rerun
skips the finished variants and continues the killed one from its half-written output;
the observables agree with the stored fields read with h5py and with mass conservation."""

from __future__ import annotations

import csv
import json
import os
import signal
from pathlib import Path

import h5py
import numpy as np
import pytest

from pde_powder.sweep import Sweep, output_complete

BASE = ["grid.cells=[3,9,3]", "run.t_end=0.05", "run.save_every=0.01",
        'diagnostics.trackers=["mass_drift","max_speed","instability_guard"]']
GDOT = [1e-3, 1e-2, 3e-2, -1.0]  # the last is refused by validation
KILLED = 3e-2
OBSERVABLES = ["centre_eps", "mass_drift", "tracker:mass_drift:last", "max_speed",
               "wall_force_ratio", "dead_zone_height:0.05"]


class KillOnce:
    """A sweep hook: the run of ``gdot_min`` kills its own worker with SIGKILL once it has
    stored the state at ``t_kill`` s (a marker file makes it happen only once)."""

    def __init__(self, marker, gdot_min: float, t_kill: float = 0.03):
        self.marker, self.gdot_min, self.t_kill = str(marker), gdot_min, t_kill

    def __call__(self, sim):
        from pde.trackers import CallbackTracker

        if sim.scene.material.gdot_min != self.gdot_min or Path(self.marker).exists():
            return []
        marker, t_kill = self.marker, self.t_kill

        def kill(state, t):
            if t >= t_kill - 1e-12:
                Path(marker).touch()
                os.kill(os.getpid(), signal.SIGKILL)
        return [CallbackTracker(kill, interrupts=0.01)]


def make_sweep(marker) -> Sweep:
    return Sweep("paper-box", vary={"material.gdot_min": GDOT}, set=BASE,
                 observables=OBSERVABLES, hook=KillOnce(marker, KILLED))


@pytest.fixture(scope="module")
def first(tmp_path_factory):
    root = tmp_path_factory.mktemp("sweep")
    sweep = make_sweep(root / "killed-once")
    result = sweep.run(root / "out", jobs=2, progress=False)
    return root, sweep, result


def test_bad_value_and_killed_worker_are_recorded_and_the_others_finish(first):
    root, sweep, result = first
    rows = {r["overrides"]["material.gdot_min"]: r for r in result.rows}
    assert [r["status"] for r in result.rows] == ["done", "done", "failed", "failed"]
    assert "material.gdot_min" in rows[-1.0]["error"] and "SceneError" in rows[-1.0]["error"]
    assert "SIGKILL" in rows[KILLED]["error"]
    assert (root / "killed-once").exists()
    # the killed worker's output holds the states stored before the kill and is not done
    killed = root / "out" / rows[KILLED]["output"]
    with h5py.File(killed, "r") as f:
        assert f["times"][-1] == pytest.approx(0.03, abs=1e-9)
        assert "successful" not in f.attrs
    assert not output_complete(killed, sweep.variants[2].scene)
    assert not (root / "out" / rows[-1.0]["output"]).exists()
    for g in GDOT[:2]:
        assert rows[g]["steps"] > 0 and rows[g]["wall_time_s"] > 0
        # two workers share the cores: each got cores // 2 numba threads
        assert rows[g]["numba_threads"] == max(1, os.cpu_count() // 2)
    assert sorted(p.name for p in (root / "out" / "plots").iterdir()) == sorted(
        o.replace(":", "_") + ".png" for o in OBSERVABLES)


def test_observables_against_the_stored_fields(first):
    """centre eps: the mean over the window (one wall period covers the whole run) of the
    stored eps in the centre cell, read with h5py; mass drift: 0 for a conserving run."""
    root, _, result = first
    for r in result.rows[:2]:
        with h5py.File(root / "out" / r["output"], "r") as f:
            data = f["data"][:]
        assert data.shape[2:] == (3, 9, 3)  # odd counts: one centre cell, (1, 4, 1)
        centre = data[:, 0, 1, 4, 1]
        o = r["observables"]
        assert o["centre_eps"] == pytest.approx(float(np.mean(centre)), rel=1e-14)
        assert abs(o["mass_drift"]) < 1e-12 and abs(o["tracker:mass_drift:last"]) < 1e-12
        speed = np.sqrt(np.sum(data[:, 1:] ** 2, axis=1))
        assert o["max_speed"] == pytest.approx(float(speed.max()), rel=1e-14)
        assert 0.5 < o["wall_force_ratio"] <= 1.05  # at most the frictional limit


def test_table_files_agree(first):
    root, _, result = first
    data = json.loads((root / "out" / "sweep.json").read_text())
    with (root / "out" / "sweep.csv").open() as fh:
        table = list(csv.DictReader(fh))
    assert [r["name"] for r in table] == [r["name"] for r in data["variants"]]
    for js, cs in zip(data["variants"], table):
        assert cs["status"] == js["status"]
        assert float(cs["material.gdot_min"]) == js["overrides"]["material.gdot_min"]
        for o in OBSERVABLES:
            val = (js.get("observables") or {}).get(o)
            assert (float(cs[o]) if cs[o] else None) == val


def test_rerun_skips_finished_and_continues_the_killed_variant(first):
    root, sweep, result = first
    out = root / "out"
    done = [r["output"] for r in result.rows[:2]]
    mtimes = {n: os.stat(out / n).st_mtime_ns for n in done}
    again = sweep.run(out, jobs=2, progress=False)  # failed ones stay failed
    assert again.ran == [] and again.skipped == [r["name"] for r in result.rows[:2]]
    assert [r["status"] for r in again.rows] == ["done", "done", "failed", "failed"]
    retry = make_sweep(root / "killed-once").run(out, jobs=2, progress=False,
                                                 retry_failed=True)
    assert retry.ran == [result.rows[2]["name"]]  # the bad value is refused again, not run
    row = retry.row(result.rows[2]["name"])
    assert row["status"] == "done" and row["start"].startswith("resumed at t = 0.03")
    assert {n: os.stat(out / n).st_mtime_ns for n in done} == mtimes
    with h5py.File(out / row["output"], "r") as f:
        times = f["times"][:]
    assert np.allclose(times, [0, 0.01, 0.02, 0.03, 0.04, 0.05], atol=1e-9)
    assert abs(row["observables"]["mass_drift"]) < 1e-12
    # a new observable is measured from the files: nothing runs, nothing is rewritten
    more = Sweep("paper-box", vary={"material.gdot_min": GDOT}, set=BASE,
                 observables=[*OBSERVABLES, "mean_speed"]).run(out, progress=False)
    assert more.ran == [] and len(more.skipped) == 3
    assert {n: os.stat(out / n).st_mtime_ns for n in done} == mtimes
    for r in more.rows[:3]:
        with h5py.File(out / r["output"], "r") as f:
            speed = np.sqrt(np.sum(f["data"][:, 1:] ** 2, axis=1))
        assert r["observables"]["mean_speed"] == pytest.approx(float(speed.mean()), rel=1e-12)
        assert r["observables"]["centre_eps"] == retry.row(r["name"])["observables"]["centre_eps"]


def test_unstable_variant_is_recorded_with_the_guard_message(tmp_path):
    """Explicit Euler at 5 ms, far above its stability limits (viscous 1.4e-7 s, acoustic
    1.6e-3 s on this grid), blows up: the instability guard stops the run and the row says
    so, with the warning the run gave; the base scene's variant beside it finishes."""
    sweep = Sweep("paper-box", variants=[
        {"run.stepper": "euler", "run.adaptive": False, "run.dt": 5e-3}, {}],
        set=BASE[:3], observables=["centre_eps"])
    result = sweep.run(tmp_path, jobs=1, progress=False, plots=False)
    bad, good = result.rows
    assert bad["status"] == "failed" and bad["error"].startswith("unstable run: ")
    assert "simulation unstable" in bad["error"] and "eps_max" in bad["error"]
    assert any("stability limit" in w for w in bad["warnings"])
    assert good["status"] == "done"
