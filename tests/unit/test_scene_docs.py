"""The scene listings in docs/user-guide.md section 2 match what the code prints.

Each ```toml block of section 2 is read from the guide: a full scene (one with ``name``)
must be, line for line, what ``pde-powder scene NAME`` prints (``scene_to_toml`` of the
built-in); a shortened string ends in ``..."`` and matches the start of the printed one.
A fragment (a table without ``name``) must validate when merged into ``paper-box``.
"""

import math
import os
import pathlib
import re
import subprocess
import sys
import tomllib

import pytest

from pde_powder.scene import (
    apply_overrides,
    builtin_scene,
    builtin_scene_data,
    plane_cells,
    scene_from_dict,
    scene_to_toml,
)

REPO = pathlib.Path(__file__).resolve().parents[2]
GUIDE = REPO / "docs" / "user-guide.md"


def section(number: int) -> str:
    """The text of section ``number`` of the user guide (from its ``## N.`` heading to the
    next numbered one)."""
    text = GUIDE.read_text(encoding="utf-8")
    match = re.search(rf"^## {number}\. .*?(?=^## {number + 1}\. |\Z)", text, re.S | re.M)
    assert match, f"no section {number} in {GUIDE}"
    return match.group(0)


def toml_blocks(text: str) -> list[str]:
    """The contents of the ```toml fenced blocks of ``text``, in order."""
    return re.findall(r"^```toml\n(.*?)^```$", text, re.S | re.M)


def full_listings() -> list[str]:
    return [b for b in toml_blocks(section(2)) if re.match(r'name = "', b)]


def fragments() -> list[str]:
    return [b for b in toml_blocks(section(2)) if not re.match(r'name = "', b)]


def assert_listing_matches(doc: str, printed: str) -> None:
    """Line for line equal, except that a doc line ending in ``..."`` (a shortened string)
    matches a printed line that starts with its text before `` ..."``."""
    doc_lines, out_lines = doc.rstrip("\n").splitlines(), printed.rstrip("\n").splitlines()
    for i, (d, o) in enumerate(zip(doc_lines, out_lines)):
        if d.endswith(' ..."'):
            assert o.startswith(d[: -len(' ..."')]), f"line {i + 1}: {d!r} vs {o!r}"
        else:
            assert d == o, f"line {i + 1}: docs {d!r}, printed {o!r}"
    assert len(doc_lines) == len(out_lines), (
        f"docs listing has {len(doc_lines)} lines, the printed scene {len(out_lines)}")


def test_section_2_has_the_paper_box_listing():
    names = [tomllib.loads(re.sub(r' \.\.\."$', '"', b, flags=re.M))["name"]
             for b in full_listings()]
    assert "paper-box" in names


@pytest.mark.parametrize("index", range(len(full_listings())))
def test_full_listing_is_what_scene_to_toml_prints(index):
    doc = full_listings()[index]
    name = re.match(r'name = "([^"]+)"', doc).group(1)
    assert_listing_matches(doc, scene_to_toml(builtin_scene(name)))


def test_paper_box_listing_is_what_the_command_prints():
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    result = subprocess.run([sys.executable, "-m", "pde_powder.cli", "scene", "paper-box"],
                            cwd=REPO, env=env, capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    doc = next(b for b in full_listings() if b.startswith('name = "paper-box"'))
    assert_listing_matches(doc, result.stdout)


def test_a_stale_listing_is_caught():
    """The comparison fails on a changed value and on a missing line."""
    printed = scene_to_toml(builtin_scene("paper-box"))
    with pytest.raises(AssertionError):
        assert_listing_matches(printed.replace("cells = [14, 112, 26]", "cells = [5, 40, 9]"),
                               printed)
    with pytest.raises(AssertionError):
        assert_listing_matches(printed.replace('nonlinear = "picard"\n', ""), printed)


def merged(fragment: str, overrides: list[str] = ()) -> dict:
    """paper-box's raw dict with ``overrides`` and the tables of a TOML fragment merged in."""
    data = apply_overrides(builtin_scene_data("paper-box"), list(overrides))
    for key, value in tomllib.loads(fragment).items():
        if isinstance(value, dict):
            data.setdefault(key, {}).update(value)
        else:
            data[key] = value
    return data


@pytest.mark.parametrize("index", range(len(fragments())))
def test_fragments_validate_in_paper_box(index):
    scene_from_dict(merged(fragments()[index]))


def test_planes_example_numbers():
    """The planes example's cells, centres and value counts, from the fragment in the guide
    on the grid the text names; centres (i + 1/2) H / nz by hand: 3.10, 2.54, 4.80 cm."""
    text = section(2)
    grid = re.search(r"`--set grid\.cells=\[(\d+),(\d+),(\d+)\]` \(cells (\d+), (\d+) and (\d+) "
                     r"of (\d+), centres\s+z = ([\d.]+),\s+([\d.]+) and ([\d.]+) cm", text)
    assert grid, "the planes example does not name its grid, cells and centres"
    nx, ny, nz, *rest = (float(g) for g in grid.groups())
    cells, n_of, centres_cm = [int(c) for c in rest[:3]], int(rest[3]), rest[4:]
    fragment = next(b for b in fragments() if "planes" in b)
    scene = scene_from_dict(merged(fragment, [f"grid.cells=[{int(nx)},{int(ny)},{int(nz)}]"]))
    planes = scene.diagnostics.planes
    got = plane_cells(scene)
    assert n_of == nz
    assert [i for _, i, _ in got] == cells
    assert [c * 100 for _, _, c in got] == pytest.approx(centres_cm, abs=0.005)
    counts = re.search(r"(\d+) instead of (\d+)\s+values per stored time", text)
    per_plane = nx * ny * 4  # eps and three velocity components per cell
    assert int(counts.group(1)) == len(planes) * per_plane
    assert int(counts.group(2)) == math.prod(scene.grid.cells) * 4
