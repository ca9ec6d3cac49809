"""The Picard / Newton / auto benchmark in tiny mode: files, every regime and all solvers,
the same states to the Picard tolerance, mass conserved, Newton actually used (no timing
assertions)."""

from __future__ import annotations

import json


def test_nonlinear_tiny(tmp_path):
    from benchmarks import nonlinear

    nonlinear.run(tiny=True, out_dir=tmp_path)
    data = json.loads((tmp_path / "nonlinear.json").read_text())
    assert (tmp_path / "nonlinear.png").read_bytes()[:4] == b"\x89PNG"
    assert set(data["regimes"]) == {"start", "developed", "switch"}
    for rows in data["regimes"].values():
        assert [r["nonlinear"] for r in rows] == list(nonlinear.SOLVERS)
        picard, newton, auto = rows
        assert picard["newton_steps"] == 0 and newton["newton_steps"] > 0
        assert auto["newton_steps"] > 0
        for r in rows:
            assert r["t_start_s"] == picard["t_start_s"]
            assert r["steps"] > 0 and abs(r["mass_drift"]) < 1e-12
        # the adaptive steps differ, so the states agree to the step tolerance (1e-3 v0)
        for r in (newton, auto):
            assert r["dv_over_v0"] < 1e-2 and r["deps"] < 1e-3
    assert data["regimes"]["developed"][0]["t_start_s"] > 0
    # the switch regime starts from the stored state at the first wall switch
    from pde_powder.scene.builtins import T
    assert abs(data["regimes"]["switch"][0]["t_start_s"] - T / 2) < 1e-9
