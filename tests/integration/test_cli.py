"""CLI: scene printing and round trip, and bad input failing fast with clear messages."""

import json
import subprocess
import sys

import numpy as np
import pytest

from pde_powder.cli import main
from pde_powder.scene import builtin_scene, builtin_scene_names, scene_from_toml


@pytest.mark.parametrize("name", builtin_scene_names())
def test_scene_output_reads_back_the_same(name, capsys):
    assert main(["scene", name]) == 0
    assert scene_from_toml(capsys.readouterr().out) == builtin_scene(name)


def test_scene_file_runs_like_the_builtin(tmp_path, capsys):
    main(["scene", "plates", "--set", "grid.cells=[1,16,1]", "--set", "run.t_end=0.11"])
    path = tmp_path / "p.toml"
    path.write_text(capsys.readouterr().out)
    assert main(["run", str(path), "--out", str(tmp_path / "p.h5"), "--quiet"]) == 0


BAD = [
    (["--set", "run.t_ned=1"], "run.t_ned"),
    (["--set", "box.size=[-0.01,0.2,0.05]"], "box.size"),
    (["--set", "grid.cells=[0,4,4]"], "grid.cells"),
    (["--set", "initial.kind=\"uniform\"", "--set", "initial.eps=0.7"], "eps_max"),
    (["--set", "walls.y_lo.period=0"], "walls.y_lo.period"),
    (["--set", "run.dt=nan"], "run.dt"),
    (["--set", "run.stepper=\"warp-drive\""], "run.stepper"),
    (["--set", "diagnostics.trackers=[\"nope\"]"], "diagnostics.trackers"),
    (["--set", 'diagnostics.planes=[{axis="z",index=99}]'], "diagnostics.planes[0].index"),
    (["--set", 'diagnostics.planes=[{axis="y",at=1.0}]'], "diagnostics.planes[0].at"),
]


@pytest.mark.parametrize("extra, key", BAD)
def test_bad_input_fails_before_running(extra, key, tmp_path, capsys):
    out = tmp_path / "never.h5"
    code = main(["run", "paper-box", *extra, "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2
    assert key in err
    assert not out.exists()


def test_console_script_is_installed():
    res = subprocess.run([sys.executable, "-m", "pde_powder.cli", "scene", "--list"],
                         capture_output=True, text=True, check=True)
    for name in builtin_scene_names():
        assert name in res.stdout


def test_run_with_progress_bar(tmp_path, capsys):
    """The README's main command runs with the progress bar shown (no --quiet)."""
    out = tmp_path / "g.h5"
    assert main(["run", "glycerin-box", "--set", "grid.cells=[4,8,4]", "--set", "run.t_end=0.11",
                 "--out", str(out)]) == 0
    assert out.exists()


def test_help_names_every_command_and_flag(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    text = capsys.readouterr().out
    for word in ("scene", "run", "checkpoint", "plot", "--resume", "--overwrite", "--explain"):
        assert word in text, word
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    text = capsys.readouterr().out
    for word in ("--resume", "--overwrite", "--out", "--no-out", "--quiet", "--set"):
        assert word in text, word


def test_existing_output_is_refused_before_anything_is_built(tmp_path, capsys, monkeypatch):
    out = tmp_path / "main-result.h5"
    out.write_bytes(b"the main job's result")
    import pde_powder.simulation as simulation

    def no_build(*args, **kwargs):
        raise AssertionError("the model was built before the refusal")

    monkeypatch.setattr(simulation.PowderFlowPDE, "from_scene", no_build)
    monkeypatch.setattr(simulation, "make_grid", no_build)
    code = main(["run", "plates", "--set", "grid.cells=[1,16,1]", "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2
    assert str(out) in err and "--overwrite" in err and "--resume" in err
    assert out.read_bytes() == b"the main job's result"
    from pde_powder.scene import SceneError
    with pytest.raises(SceneError, match="--overwrite"):
        simulation.Simulation(builtin_scene("plates"), out)


def test_overwrite_replaces_the_file(tmp_path, capsys):
    out = tmp_path / "p.h5"
    out.write_bytes(b"old")
    args = ["run", "plates", "--set", "grid.cells=[1,16,1]", "--set", "run.t_end=0.11",
            "--out", str(out), "--quiet"]
    assert main(args + ["--overwrite"]) == 0
    from pde_powder.io import read_output
    st = read_output(out)
    assert len(st) == 2 and st.info["successful"]
    st.close()
    assert main(args + ["--overwrite", "--resume"]) == 2
    assert "choose one" in capsys.readouterr().err


def test_summary_reports_t_end_and_the_state_there_is_stored(tmp_path, capsys):
    """t_end = 0.05 s is not a multiple of save_every = 0.011 s: the file still holds
    the state at t_end, the steps land on it and every record says t_end."""
    out = tmp_path / "p.h5"
    assert main(["run", "plates", "--set", "grid.cells=[1,16,1]", "--set", "run.t_end=0.05",
                 "--set", "run.save_every=0.011", "--out", str(out), "--quiet"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["t_final_s"] == 0.05
    from pde_powder.io import read_output
    st = read_output(out)
    np.testing.assert_allclose(st.times, [0, 0.011, 0.022, 0.033, 0.044, 0.05], rtol=0,
                               atol=1e-12)
    assert st.info["t_final"] == 0.05 and st.info["segments"][-1]["t_end"] == 0.05
    # the steps are a whole fraction of both intervals (py-pde takes whole steps)
    dt = st.info["dt"]
    for span in (0.011, 0.05 - 0.044):
        assert abs(span / dt - round(span / dt)) < 1e-7
    st.close()


def test_ctrl_c_message_gives_the_command_that_resumes(tmp_path, capsys, monkeypatch):
    from pde_powder.simulation import RunInterrupted, Simulation

    out = tmp_path / "p.h5"

    def interrupted(self, *args, **kwargs):
        raise RunInterrupted("run interrupted", self.output)

    monkeypatch.setattr(Simulation, "run", interrupted)
    code = main(["run", "plates", "--set", "grid.cells=[1,16,1]", "--set", "run.t_end=0.22",
                 "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert code == 130
    expected = (f"pde-powder run plates --set 'grid.cells=[1,16,1]' --set run.t_end=0.22 "
                f"--out {out} --resume --quiet")
    assert expected in err, err
