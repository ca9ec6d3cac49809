"""The tolerance benchmark in tiny mode: files, finite numbers, mass conserved, and a looser
step tolerance taking fewer steps and landing farther from the tight reference (no timing
assertions)."""

from __future__ import annotations

import json
import math


def test_tolerance_tiny(tmp_path):
    from benchmarks import tolerance

    tolerance.run(tiny=True, out_dir=tmp_path)
    data = json.loads((tmp_path / "tolerance.json").read_text())
    assert (tmp_path / "tolerance.png").read_bytes()[:4] == b"\x89PNG"
    loose, tight = data["runs"]  # tolerances 1e-2, 1e-3 against 1e-4
    assert loose["tolerance"] > tight["tolerance"]
    for r in data["runs"] + [data["reference"]]:
        assert math.isfinite(r["wall_s"]) and r["steps"] > 0
        assert abs(r["mass_drift"]) < 1e-12
    assert loose["steps"] < tight["steps"] < data["reference"]["steps"]
    # the local error control converges: the tighter run is closer to the reference
    assert tight["dv"] < loose["dv"], (tight["dv"], loose["dv"])
    assert all(math.isfinite(r[k]) for r in data["runs"] for k in ("dv", "deps", "dF"))
