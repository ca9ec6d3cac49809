"""CLI: scene printing and round trip, and bad input failing fast with clear messages."""

import subprocess
import sys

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
