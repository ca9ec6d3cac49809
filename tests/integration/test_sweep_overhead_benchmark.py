"""Tiny-mode run of the sweep_overhead benchmark: files written, every way measured, the
overhead and the speed-up consistent with the recorded wall times (no timing assertions)."""

from __future__ import annotations

import json

import pytest

from benchmarks import sweep_overhead
from benchmarks.__main__ import BENCHMARKS


def test_sweep_overhead_tiny(tmp_path):
    assert "sweep_overhead" in BENCHMARKS
    sweep_overhead.run(tiny=True, out_dir=tmp_path)
    data = json.loads((tmp_path / "sweep_overhead.json").read_text())
    assert (tmp_path / "sweep_overhead.png").read_bytes()[:4] == b"\x89PNG"
    assert data["tiny"] is True and len(data["load_avg_start"]) == 3
    ways = data["ways"]
    assert set(ways) == {"in_process", "jobs_1", "jobs_2"}
    n = data["settings"]["variants"]
    for way in ways.values():
        # the runs' own solver time is part of the wall time of the way that ran them
        assert 0 < way["runs_wall_s"] < way["wall_s"] * (2 if way is ways["jobs_2"] else 1)
    assert data["overhead_per_variant_s"]["jobs_1"] == pytest.approx(
        (ways["jobs_1"]["wall_s"] - ways["jobs_1"]["runs_wall_s"]) / n)
    assert data["speedup_jobs2_over_jobs1"] == pytest.approx(
        ways["jobs_1"]["wall_s"] / ways["jobs_2"]["wall_s"])
