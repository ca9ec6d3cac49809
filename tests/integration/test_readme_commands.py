"""The README works as written: its commands are sound, and they run top to bottom in a fresh
clone and a fresh shell (at small size; ``tests/readme_commands.py`` says what it replaces)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import h5py
import pytest

_SPEC = importlib.util.spec_from_file_location(
    "readme_commands", Path(__file__).resolve().parents[1] / "readme_commands.py")
rc = importlib.util.module_from_spec(_SPEC)
sys.modules.setdefault("readme_commands", rc)  # its dataclass looks itself up there
_SPEC.loader.exec_module(rc)

BAD = """
```bash
pde-powder scene --list
. .venv/bin/activate
pde-powder run paper-box --set grid.cells=[5,40,9] --out a.h5
pde-powder run paper-box --set 'grid.cells=[5,40,9]'
pde-powder run paper-box --set 'grid.cellz=[5,40,9]' --out b.h5
pde-powder run paper-box --set run.t_end=-1 --out c.h5
pde-powder run paper-box --out a.h5
pde-powder run paper-box --out d.h5 --resume
```
"""


def test_the_checker_finds_what_a_new_user_trips_on():
    # a README written with each mistake once: the checker names every one, by line
    found = rc.problems(rc.extract(BAD))
    expected = {3: "before the virtual environment", 5: "not quoted", 6: "without --out",
                7: "grid.cellz", 8: "run.t_end", 9: "also written by README.md:5",
                10: "no earlier line writes"}
    for line, words in expected.items():
        assert any(f"README.md:{line}:" in f and words in f for f in found), (line, found)
    assert len(found) == len(expected), found


def test_every_readme_command_is_sound():
    cmds = rc.extract(rc.README.read_text(encoding="utf-8"))
    runs = [c for c in cmds if " run " in f" {c.text} "]
    assert len(runs) >= 6, [c.text for c in cmds]
    assert rc.problems(cmds) == []


@pytest.mark.slow
def test_readme_runs_top_to_bottom_in_a_fresh_clone(tmp_path):
    proc = rc.run_readme(tmp_path, small=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-6000:]
    clone = tmp_path / "clone"
    for name in ("my.toml", "run.h5", "coarse.h5", "fine.h5", "fine-checkpoint.h5",
                 "capped.h5", "paper-box.h5"):
        assert (clone / name).is_file(), name
    assert any((clone / "figures").iterdir())
    # the --resume line continued fine.h5 to twice the small t_end, in a second segment
    with h5py.File(clone / "fine.h5", "r") as f:
        times = f["times"][:]
    assert times[-1] == pytest.approx(2 * rc.T_SMALL, rel=1e-6)
