"""``run.wall_limit`` / ``--wall-limit``: the run stops cleanly before the limit, the file
stays resumable and ``--resume`` finishes it; ``pde-powder info`` reports it."""

import time

import numpy as np
import pytest

from pde_powder.cli import main
from pde_powder.io import read_output
from pde_powder.io.tracker_records import read_tracker_records
from pde_powder.scene import SceneError, load_scene
from pde_powder.scene.validate_output import parse_duration
from pde_powder.simulation import Simulation

BOX = ["--set", "grid.cells=[3,16,5]", "--set", "run.save_every=0.01",
       "--set", "run.adaptive=false", "--set", "run.dt=0.0005", "--set", "diagnostics.every=0.005"]


@pytest.mark.parametrize("text, seconds", [("2h", 7200.0), ("90m", 5400.0), ("3600s", 3600.0),
                                           ("1.5h", 5400.0), (120, 120.0), ("45", 45.0),
                                           ("10 min", 600.0)])
def test_durations(text, seconds):
    assert parse_duration("run.wall_limit", text) == seconds


@pytest.mark.parametrize("bad", ["2 days", "-1h", "0", 0, -5, True, "h", float("nan"), [1]])
def test_bad_wall_limit_names_the_key(bad):
    with pytest.raises(SceneError, match=r"run\.wall_limit"):
        load_scene("paper-box", [f"run.wall_limit={bad!r}" if not isinstance(bad, str)
                                 else f'run.wall_limit="{bad}"'])


def test_bad_cli_wall_limit_before_compile(tmp_path, capsys):
    assert main(["run", "paper-box", *BOX, "--out", str(tmp_path / "a.h5"), "--quiet",
                 "--wall-limit", "soon"]) == 2
    assert "--wall-limit = 'soon' must be a duration" in capsys.readouterr().err
    assert not (tmp_path / "a.h5").exists()


def test_wall_limit_stops_cleanly_and_resume_finishes(tmp_path, capsys):
    out = tmp_path / "run.h5"
    args = ["run", "paper-box", *BOX, "--set", "run.t_end=0.2", "--out", str(out), "--quiet"]
    # the cached kernels loaded, the whole run takes several times the limit
    t0 = time.monotonic()
    code = main(args + ["--wall-limit", "3s"])
    wall = time.monotonic() - t0
    err = capsys.readouterr().err
    assert code == 4, err
    # the limit counts from the Simulation's creation, this from before the scene is read
    assert wall < 3.0 + 0.2
    assert "wall-clock limit of 3 s reached" in err
    assert "--resume" in err and f"--out {out}" in err
    st = read_output(out)
    info, times = dict(st.info), np.asarray(st.times)
    st.close()
    assert info["successful"] is False
    assert info["stop_reason"].startswith("wall-clock limit of 3 s reached")
    stopped = info["segments"][0]["t_stored"]
    assert 0 < stopped < 0.2 and times[-1] == pytest.approx(stopped)
    # the state where it stopped is stored (off the save grid unless it fell on it)
    assert read_tracker_records(out)["max_speed"].times[-1] == pytest.approx(stopped)
    assert main(["info", str(out)]) == 0
    text = capsys.readouterr().out
    assert "ended: wall-clock limit of 3 s reached" in text
    assert f"last {stopped:.6g} s" in text and "scene: paper-box, grid.cells = [3, 16, 5]" in text
    # resume with the command the message gave (the limit is left out): it finishes
    assert main(args + ["--resume"]) == 0
    capsys.readouterr()
    st = read_output(out)
    info, times = dict(st.info), np.asarray(st.times)
    st.close()
    assert info["successful"] and info["t_final"] == pytest.approx(0.2)
    assert len(info["segments"]) == 2
    grid = np.arange(21) * 0.01
    assert set(np.round(grid, 9)) <= set(np.round(times, 9))
    assert np.all(np.diff(times) > 0)
    # the tracker records have each time once, across the stop
    rec = read_tracker_records(out)["max_speed"].times
    assert np.all(np.diff(rec) > 0) and rec[-1] == pytest.approx(0.2)


def test_scene_wall_limit_is_used_and_may_change_on_resume(tmp_path):
    scene = load_scene("paper-box", [a for a in BOX if a != "--set"]
                       + ["run.t_end=0.02", 'run.wall_limit="1h"'])
    assert scene.run.wall_limit == 3600.0
    sim = Simulation(scene, tmp_path / "a.h5", progress=False)
    assert sim.wall_limit == 3600.0
    assert "run.wall_limit" in Simulation.RESUME_MAY_CHANGE
