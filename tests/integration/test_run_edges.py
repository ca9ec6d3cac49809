"""The edges a new user meets in a run: a short t_end, the records of an interrupted
run, py-pde's tracker-time warning, the progress bar, --explain's step count and the
semi-implicit counts in the summary."""

import dataclasses
import json
import logging
import time

import numpy as np
import pytest
from pde.trackers import CallbackTracker
from pde.trackers.base import TrackerBase

from pde_powder.cli import main
from pde_powder.diagnostics import progress_line
from pde_powder.io import read_output
from pde_powder.run_control import COUNT_KEYS
from pde_powder.scene import load_scene
from pde_powder.simulation import RunInterrupted, Simulation

BOX = ["grid.cells=[3,16,5]", "run.save_every=0.01", "diagnostics.progress=false"]
PLATES = ["grid.cells=[1,16,1]", "diagnostics.progress=false"]


def test_save_interval_longer_than_the_run_stores_the_start_and_t_end(tmp_path, caplog):
    scene = load_scene("plates", PLATES + ["run.t_end=0.11"])
    # save_every > t_end (the scene accepts it): only the first state and the one at t_end
    scene = dataclasses.replace(scene, run=dataclasses.replace(scene.run, t_end=0.02))
    with caplog.at_level(logging.WARNING, logger="pde_powder"):
        sim = Simulation(scene, tmp_path / "p.h5")
    assert "run.save_every = 0.11 s is longer than the run" in caplog.text
    res = sim.run()
    st = read_output(tmp_path / "p.h5")
    np.testing.assert_allclose(st.times, [0.0, 0.02], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(st.data[-1], res.state.data)
    assert res.info["controller"]["t_final"] == 0.02 == st.info["t_final"]
    st.close()


@pytest.mark.parametrize("inside_a_step", [True, False])
def test_interrupted_run_records_agree(tmp_path, ctrl_c_in_gmres, inside_a_step):
    """After Ctrl-C the file's t_final, its segment and its last stored time agree, and
    the message names resume."""
    armed = []
    if inside_a_step:
        ctrl_c_in_gmres(armed, after=20)
        stop = CallbackTracker(lambda s, t: armed.append(t) if t >= 0.02 - 1e-12 else None,
                               interrupts=0.01)
    else:
        def callback(state, t):
            if t >= 0.02 - 1e-12:
                raise KeyboardInterrupt
        stop = CallbackTracker(callback, interrupts=0.01)
    out = tmp_path / "a.h5"
    with pytest.raises(RunInterrupted, match="--resume"):
        Simulation(load_scene("paper-box", BOX + ["run.t_end=0.05"]), out).run([stop])
    st = read_output(out)
    (seg,) = st.info["segments"]
    t_last = float(st.times[len(st) - 1])
    assert seg["t_stored"] == t_last
    assert st.info["t_final"] == (seg["t_end"] if seg["t_end"] is not None else t_last)
    assert st.info["t_final"] == t_last  # what a resume starts from
    assert t_last >= 0.02 - 1e-12
    st.close()


class _SlowTracker(TrackerBase):
    """Spends 1.2 s of CPU once (py-pde's profiler counts process time): more than the
    steps of a tiny run, which makes py-pde warn."""

    def __init__(self):
        super().__init__(interrupts=1e9)

    def handle(self, field, t):
        start = time.process_time()
        while time.process_time() - start < 1.2:
            pass


def test_tracker_time_warning_is_silenced_in_runs_only(caplog):
    scene = load_scene("plates", PLATES + ["run.t_end=0.011", "run.save_every=0.011"])
    logger = logging.getLogger("pde.solvers.controller")
    with caplog.at_level(logging.WARNING, logger="pde.solvers.controller"):
        Simulation(scene).run([_SlowTracker()])
        assert not [r for r in caplog.records if "handling trackers" in r.getMessage()]
        # the filter is ours for the run only: the message itself still gets through after
        logger.warning("Spent more time on handling trackers (%.3g) than on the actual "
                       "simulation (%.3g)", 2.0, 1.0)
    assert [r for r in caplog.records if "handling trackers" in r.getMessage()]


def test_progress_shows_phase_rate_and_eta(capsys):
    scene = load_scene("plates", PLATES + ["run.t_end=0.11", "run.save_every=0.011"])
    Simulation(scene, progress=True).run()
    err = capsys.readouterr().err
    for word in ("compiling", "first step", "running", "sim s/wall s", "ETA", "done"):
        assert word in err, (word, err)
    assert "s/it" not in err


def test_progress_line_arithmetic():
    # 0.2 s left at 0.01 simulated s per wall s: 20 s
    line = progress_line("running", 0.3, 0.0, 0.5, 12.0, 0.01)
    assert "60.0%" in line and "ETA 20s" in line and "0.01 sim s/wall s" in line
    assert "ETA 1h23m" in progress_line("running", 0.0, 0.0, 5.0, 1.0, 0.001)


def test_explain_step_count_against_the_steps_taken(tmp_path, capsys):
    """Fixed steps: the count --explain gives is the count py-pde takes. Adaptive: it
    says the error control sets it and gives a lower bound the run respects."""
    fixed = PLATES + ["run.t_end=0.05", "run.save_every=0.011"]
    assert main(["run", "plates", *sum([["--set", s] for s in fixed], []), "--no-out",
                 "--explain"]) == 0
    text = capsys.readouterr().out
    res = Simulation(load_scene("plates", fixed)).run()
    assert f"({res.info['solver']['steps']} steps)" in text
    adaptive = BOX + ["run.t_end=0.03"]
    assert main(["run", "paper-box", *sum([["--set", s] for s in adaptive], []), "--no-out",
                 "--explain"]) == 0
    text = capsys.readouterr().out
    assert "the error control" in text and "sets the count" in text
    low = int(text.split("sets the count, at least ")[1].split(" steps")[0])
    res = Simulation(load_scene("paper-box", adaptive)).run()
    assert low <= res.info["solver"]["semi_implicit"]["steps"]


def test_semi_implicit_counts_reach_the_file_and_the_summary(tmp_path, capsys):
    out = tmp_path / "a.h5"
    args = ["run", "paper-box", *sum([["--set", s] for s in BOX], []), "--set",
            "run.t_end=0.02", "--out", str(out), "--quiet"]
    assert main(args) == 0
    summary = json.loads(capsys.readouterr().out)
    st = read_output(out)
    (seg,) = st.info["segments"]
    counts = st.info["counts"]
    st.close()
    present = [k for k in COUNT_KEYS if k in seg]
    assert "steps" in present and "rejected" in present
    for key in present:
        assert summary[key] == seg[key], key
        if key != "dt_next":
            assert counts[key] == seg[key], key
    assert seg["steps"] > 0


def test_state_due_at_a_wall_switch_is_the_one_just_before_it(tmp_path):
    """plates, t_end = T/2: the state due at the switch is stored one step before it and
    matches the exact square-wave solution there; at t_end (also the switch) the state
    is stored as well, with the wall cells between the two sides (the walls' mean)."""
    from pde_powder.physics.reference import plates_device

    scene = load_scene("plates", ["grid.cells=[1,64,1]", "run.t_end=0.88",
                                  "diagnostics.progress=false"])
    sim = Simulation(scene, tmp_path / "p.h5")
    sim.run()
    st = read_output(tmp_path / "p.h5")
    times, data = np.asarray(st.times), np.asarray(st.data)
    st.close()
    T, v0 = 1.76, 0.13
    np.testing.assert_allclose(times[-2:], [T / 2 - sim.dt, T / 2], rtol=0, atol=1e-12)
    assert sim.dt > 0 and not np.any(np.abs(times[:-1] - T / 2) < 1e-9)
    y, h = sim.grid.axes_coords[1], scene.box.size[1]
    nu = scene.material.mu / scene.material.rho_s
    before = data[-2, 1, 0, :, 0]
    exact = plates_device(y, times[-2], h, v0, nu, T)
    # the grid's error at 64 cells (measured 4e-4 v0), with the walls at +-v0
    assert np.abs(before - exact).max() < 1e-3 * v0
    at_switch = data[-1, 1, 0, :, 0]
    assert abs(at_switch[0] - exact[0]) > 0.03 * v0  # the mean of the two sides there
