"""``pde-powder sweep`` as a user runs it: the table and exit codes, and Ctrl-C (SIGINT to
the sweep) stopping a running variant, which the same command then continues."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import pytest

from pde_powder.cli import main

SMALL = ["--set", "grid.cells=[3,9,3]", "--set", "run.save_every=0.01"]


def test_cli_sweep_table_and_exit_codes(tmp_path, capsys):
    out = tmp_path / "s"
    args = ["sweep", "paper-box", *SMALL, "--set", "run.t_end=0.02",
            "--vary", "material.gdot_min=1e-3,-1", "--observable", "centre_eps",
            "--out", str(out), "--quiet"]
    assert main(args) == 1  # one variant refused: recorded, exit 1
    text = capsys.readouterr().out
    assert "1 of 2 variants done" in text and "must be > 0" in text
    rows = json.loads((out / "sweep.json").read_text())["variants"]
    assert [r["status"] for r in rows] == ["done", "failed"]
    assert main(args) == 1 and "skipped as finished" in capsys.readouterr().out
    # the folder's sweep file is the same sweep: run from it, nothing runs again
    assert main(["sweep", str(out / "sweep.toml"), "--out", str(out), "--quiet"]) == 1
    assert "(0 run, 1 skipped as finished)" in capsys.readouterr().out
    assert main(["sweep", "paper-box", "--vary", "material.no_such=1", "--out",
                 str(tmp_path / "x")]) == 2
    assert main(["sweep", "paper-box", *SMALL, "--vary", "run.t_end=0.02", "--observable",
                 "nope", "--out", str(tmp_path / "y")]) == 2
    assert not (tmp_path / "y").exists()  # refused before anything is written


def _states(path: Path) -> int:
    """Stored states of a running variant's output (0 while it cannot be read). No HDF5 file
    lock: the writer's own hooks read the file between its changes, and a locked open would
    read as 0 until the run ends."""
    try:
        with h5py.File(path, "r", locking=False) as f:
            return len(f["times"])
    except (OSError, KeyError):
        return 0


def test_ctrl_c_keeps_what_finished_and_the_rerun_continues(tmp_path):
    out = tmp_path / "s"
    cmd = [sys.executable, "-m", "pde_powder.cli", "sweep", "paper-box", *SMALL,
           # 3 s simulated (about 12 s of compute): long enough that the interrupt after the
           # third stored state cannot come after the variant's end on a fast machine
           "--set", "run.t_end=3.0", "--vary", "material.gdot_min=1e-3,1e-2",
           "--out", str(out), "--jobs", "1", "--quiet"]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    first = out / "gdot_min=0.001.h5"
    deadline = time.monotonic() + 240
    while _states(first) < 3 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)
    assert proc.poll() is None, proc.communicate()
    os.kill(proc.pid, signal.SIGINT)  # to the sweep process alone, not its workers
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    rows = {r["name"]: r for r in json.loads((out / "sweep.json").read_text())["variants"]}
    assert rows["gdot_min=0.001"]["status"] == "interrupted"
    assert rows["gdot_min=0.01"]["status"] == "pending"
    with h5py.File(first, "r") as f:
        t_stop = f["times"][-1]
        assert json.loads(f.attrs["stop_reason"]).startswith("interrupted")
    assert 0.02 <= t_stop < 3.0
    again = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    rows = {r["name"]: r for r in json.loads((out / "sweep.json").read_text())["variants"]}
    assert [r["status"] for r in rows.values()] == ["done", "done"]
    assert rows["gdot_min=0.001"]["start"] == f"resumed at t = {t_stop:.6g} s"
    with h5py.File(first, "r") as f:
        assert f["times"][-1] == pytest.approx(3.0, abs=1e-9)
