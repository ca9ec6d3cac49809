"""Tracker records in the output file and the CSV beside it; live lines and the live plot;
probes against an independent interpolation of the stored field."""

import csv
import math

import h5py
import numpy as np
import pde
import pytest
from scipy.interpolate import RegularGridInterpolator

from pde_powder.cli import main
from pde_powder.io import atomic, read_output, read_resume_point
from pde_powder.io.tracker_records import csv_path, read_tracker_records
from pde_powder.scene import load_scene
from pde_powder.simulation import Simulation

FIXED = ["grid.cells=[3,16,5]", "run.save_every=0.01", "run.adaptive=false", "run.dt=0.0025",
         "diagnostics.every=0.005",
         'diagnostics.trackers=["mass_drift", "max_speed", "kinetic_energy", "wall_force", '
         '"stable_dt", "instability_guard"]',
         'diagnostics.probes=[{name = "mid", at = [0.0093, 0.1, 0.03]}, '
         '{name = "corner", at = [0.0, 0.2236, 0.0508]}]']


def _scene(t_end, *extra):
    return load_scene("paper-box", FIXED + [f"run.t_end={t_end}", *extra])


@pytest.fixture(scope="module")
def whole(tmp_path_factory):
    """The unbroken run to 0.06 s, its result and its file."""
    out = tmp_path_factory.mktemp("whole") / "run.h5"
    res = Simulation(_scene(0.06), out, progress=False).run()
    return res, out


def test_stored_series_equal_the_run_result(whole):
    res, out = whole
    stored = read_tracker_records(out)
    assert set(stored) == set(res.trackers)
    for name, tracker in res.trackers.items():
        np.testing.assert_array_equal(stored[name].times, tracker.times)
    def column(name, key=None):
        return np.array([v if key is None else key(v) for v in res.trackers[name].values],
                        dtype=float)
    for name in ("mass_drift", "max_speed", "kinetic_energy"):
        np.testing.assert_array_equal(stored[name].columns["value"], column(name))
    np.testing.assert_array_equal(stored["instability_guard"].columns["value"], 1.0)
    for key in ("advective", "acoustic", "viscous", "solver_dt"):
        np.testing.assert_array_equal(stored["stable_dt"].columns[key],
                                      column("stable_dt", lambda v: v[key]))
    for side in ("x_lo", "y_hi", "z_lo"):
        for c, axis in enumerate("xyz"):
            np.testing.assert_array_equal(stored["wall_force"].columns[f"{side}.{axis}"],
                                          column("wall_force", lambda v: v[side][c]))
    np.testing.assert_array_equal(stored["probes"].columns["mid.v_y"],
                                  column("probes", lambda v: v["mid"]["v_y"]))
    # the tracker interval 0.005 s: 13 times from 0 to 0.06 s
    np.testing.assert_allclose(stored["max_speed"].times, np.arange(13) * 0.005, atol=1e-12)


def test_file_stays_a_py_pde_file_and_the_csv_equals_the_records(whole):
    res, out = whole
    st = pde.FileStorage(str(out), write_mode="readonly")
    assert len(st) == 7 and st[-1][0].data.shape == (3, 16, 5)
    st.close()
    assert read_resume_point(out).t == pytest.approx(0.06)
    stored = read_tracker_records(out)
    with open(csv_path(out), newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 13
    assert [float(r["t_s"]) for r in rows] == list(stored["max_speed"].times)
    assert [float(r["max_speed"]) for r in rows] == list(stored["max_speed"].columns["value"])
    assert [float(r["wall_force.y_lo.x"]) for r in rows] == list(
        stored["wall_force"].columns["y_lo.x"])
    assert [float(r["probes.corner.eps"]) for r in rows] == list(
        stored["probes"].columns["corner.eps"])


def test_probes_equal_an_independent_interpolation_of_the_stored_field(whole):
    res, out = whole
    st = read_output(out)
    times, data = np.asarray(st.times), np.asarray(st.data)
    st.close()
    size, cells = (0.0279, 0.2236, 0.0508), (3, 16, 5)
    centres = [(np.arange(n) + 0.5) * s / n for s, n in zip(size, cells)]
    probes = read_tracker_records(out)["probes"]
    for k, t in enumerate(times):
        row = int(np.argmin(np.abs(probes.times - t)))
        assert probes.times[row] == pytest.approx(t, abs=1e-12)
        for name, at in (("mid", (0.0093, 0.1, 0.03)), ("corner", (0.0, 0.2236, 0.0508))):
            # a point between a wall and the first cell centre is clamped to the centre
            point = [min(max(c, cc[0]), cc[-1]) for c, cc in zip(at, centres)]
            for r, field in enumerate(("eps", "v_x", "v_y", "v_z")):
                ref = RegularGridInterpolator(centres, data[k, r])(point)[0]
                assert probes.columns[f"{name}.{field}"][row] == pytest.approx(
                    ref, rel=1e-12, abs=1e-18)
    # the corner probe is the corner cell's value
    assert probes.columns["corner.eps"][-1] == pytest.approx(data[-1, 0, 0, -1, -1], rel=1e-14)


def test_records_survive_a_resume(whole, tmp_path):
    _, out_whole = whole
    out = tmp_path / "pieces.h5"
    Simulation(_scene(0.03), out, progress=False).run()
    Simulation(_scene(0.06), out, progress=False, resume=True).run()
    a, b = read_tracker_records(out), read_tracker_records(out_whole)
    assert set(a) == set(b)
    for name in b:
        np.testing.assert_allclose(a[name].times, b[name].times, rtol=0, atol=1e-13)
        assert set(a[name].columns) == set(b[name].columns)
        for col in b[name].columns:
            np.testing.assert_allclose(a[name].columns[col], b[name].columns[col],
                                       rtol=1e-11, atol=1e-15, err_msg=f"{name}.{col}")
    # the drift of the second piece is measured against the mass at t = 0
    assert a["mass_drift"].state["mass0_kg"] == b["mass_drift"].state["mass0_kg"]
    with open(csv_path(out)) as f:
        assert len(f.readlines()) == 1 + 13


def test_records_go_through_the_spare_without_whole_file_copies(tmp_path, monkeypatch):
    # every stored state is one kill-safe change brought up to date from the spare: the
    # records and views added with it must not make it fall back to copying the file
    copies = []
    real = atomic.shutil.copyfile
    monkeypatch.setattr(atomic.shutil, "copyfile",
                        lambda a, b: (copies.append(str(a)), real(a, b))[1])
    sim = Simulation(_scene(0.03), tmp_path / "r.h5", progress=False)
    stored = []
    orig = atomic.update

    def counting(path, keep_spare=True):
        stored.append(keep_spare)
        return orig(path, keep_spare)

    monkeypatch.setattr(atomic, "update", counting)
    sim.run()
    # the closing changes (end of writing, attributes) copy at most once each
    assert len(copies) <= stored.count(False)
    assert stored.count(True) == 4  # one change per stored state: t = 0, 0.01, 0.02, 0.03
    with h5py.File(tmp_path / "r.h5") as f:
        assert "trackers" in f and "xdmf" in f


def test_cli_trackers_live_and_live_plot(tmp_path, capsys):
    out = tmp_path / "c.h5"
    args = ["run", "paper-box", *sum((["--set", s] for s in FIXED), []),
            "--set", "run.t_end=0.02", "--out", str(out), "--quiet",
            "--live", "max_speed,probes", "--live-plot", str(tmp_path / "live.png")]
    assert main(args) == 0
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("t=")]
    assert len(lines) == 5  # every 0.005 s from 0 to 0.02 s
    assert "max_speed=" in lines[-1] and "probes.mid.v_x=" in lines[-1]
    assert "mass_drift" not in lines[-1]
    assert (tmp_path / "live.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(tmp_path.glob("*.tmp*"))
    assert main(["trackers", str(out)]) == 0
    text = capsys.readouterr().out.splitlines()
    assert text[0].startswith("t_s,") and len(text) == 6
    assert main(["trackers", str(out), "--plot", str(tmp_path / "tr.png")]) == 0
    assert (tmp_path / "tr.png").read_bytes()[:4] == b"\x89PNG"
    assert main(args[:-4] + ["--overwrite", "--live", "nosuch"]) == 2
    assert "--live: nosuch" in capsys.readouterr().err


def test_mass_drift_restored_keeps_the_reference():
    from pde_powder.diagnostics.trackers import MassDriftTracker

    tr = MassDriftTracker(model=None)
    tr.restore({"mass0_kg": 2.5})
    assert tr._mass0 == 2.5 and not math.isnan(tr._mass0)


def test_a_checkpoint_keeps_the_records_and_gets_its_sidecar(whole, tmp_path):
    from pde_powder.io import write_checkpoint
    from pde_powder.io.xdmf import xdmf_path

    _, out = whole
    ckpt = tmp_path / "ckpt.h5"
    assert write_checkpoint(out, ckpt) == pytest.approx(0.06)
    a, b = read_tracker_records(ckpt), read_tracker_records(out)
    for name in b:
        np.testing.assert_array_equal(a[name].times, b[name].times)
    assert a["mass_drift"].state == b["mass_drift"].state
    assert xdmf_path(ckpt).read_text().count("<Time ") == 1


def test_records_after_the_last_stored_state_are_redone_on_resume(whole, tmp_path):
    # Ctrl-C at 0.025 s, between stored times (0.02, 0.03): the records of 0.025 s may be
    # beyond the state a resume starts from; the resumed file has each time once and the
    # unbroken run's values
    from pde.trackers import CallbackTracker

    from pde_powder.simulation import RunInterrupted

    _, out_whole = whole
    out = tmp_path / "cut.h5"

    def stop(state, t):
        if t >= 0.025 - 1e-12:
            raise KeyboardInterrupt

    with pytest.raises(RunInterrupted):
        Simulation(_scene(0.06), out, progress=False).run([CallbackTracker(stop,
                                                                           interrupts=0.005)])
    assert read_tracker_records(out)["max_speed"].times[-1] == pytest.approx(0.025)
    st = read_output(out)
    assert float(st.times[-1]) == pytest.approx(0.02)  # the resume starts before the records end
    st.close()
    Simulation(_scene(0.06), out, progress=False, resume=True).run()
    a, b = read_tracker_records(out), read_tracker_records(out_whole)
    for name in b:
        np.testing.assert_allclose(a[name].times, b[name].times, rtol=0, atol=1e-13)
        for col in b[name].columns:
            np.testing.assert_allclose(a[name].columns[col], b[name].columns[col],
                                       rtol=1e-11, atol=1e-15, err_msg=f"{name}.{col}")
