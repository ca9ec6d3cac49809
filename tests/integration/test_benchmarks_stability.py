"""Tiny-mode runs of the stability, well-posedness, work-precision and OpenFOAM-peer
benchmarks: files written, coverage of steppers and grids, finite numbers (no timing
assertions)."""

from __future__ import annotations

import json
import math

from benchmarks import stability, wellposedness, work_precision
from pde_powder.stepping import STEPPERS

PNG = b"\x89PNG\r\n\x1a\n"


def _finite(x) -> bool:
    return x is not None and math.isfinite(x)


def _load(tmp_path, name):
    data = json.loads((tmp_path / f"{name}.json").read_text())
    assert data["machine"]["python"] and "py-pde" in data["machine"]["versions"]
    assert data["tiny"] is True
    return data


def test_stability_tiny(tmp_path):
    stability.run(tiny=True, out_dir=tmp_path)
    assert (tmp_path / "stability.png").read_bytes()[:8] == PNG
    data = _load(tmp_path, "stability")
    assert set(data["cases"]) == set(stability.CASES)
    for case, rows in data["cases"].items():
        assert len(rows) >= 2, case
        dxs = [g["dx_min"] for g in rows]
        assert dxs == sorted(dxs, reverse=True) and len(set(dxs)) == len(dxs)
        for g in rows:
            assert all(_finite(g["limits"][k]) for k in ("advective", "acoustic", "viscous"))
            assert set(g["steppers"]) == set(STEPPERS)
            for name, r in g["steppers"].items():
                assert _finite(r["dt_predicted"]) and r["dt_predicted"] > 0
                # the no-blow-up step is never below the accurate one where both exist
                if _finite(r["dt_no_blowup"]) and _finite(r["dt_accurate"]):
                    assert r["dt_no_blowup"] >= r["dt_accurate"] * (1 - 1e-12), (case, name)
                assert r["tried"], (case, name)


def test_wellposedness_tiny(tmp_path):
    wellposedness.run(tiny=True, out_dir=tmp_path)
    assert (tmp_path / "wellposedness.png").read_bytes()[:8] == PNG
    data = _load(tmp_path, "wellposedness")
    assert set(data["bases"]) == {"isochoric", "dilating", "compacting"}
    for base, res in data["bases"].items():
        assert [r["n"] for r in res["spectral"]] == list(wellposedness.SPECTRUM_N_TINY)
        for r in res["spectral"]:
            assert _finite(r["sigma_max"]) and _finite(r["lambda_min_real"])
        fracs = [r["dt_over_viscous"] for r in res["runs"]]
        assert fracs == list(wellposedness.RUN_DT_FRACTIONS)
        for r in res["runs"][:2]:
            assert _finite(r["sigma"]) and _finite(r["sigma_predicted_rk4"])


def test_work_precision_tiny(tmp_path, monkeypatch):
    # one timed run per point: no timing is asserted, the repeats only steady the medians
    monkeypatch.setattr(work_precision, "REPEATS", 1)
    work_precision.run(tiny=True, out_dir=tmp_path)
    assert (tmp_path / "work_precision.png").read_bytes()[:8] == PNG
    data = _load(tmp_path, "work_precision")
    assert set(data["cases"]) == {"plates", "glycerin-box", "powder-2d"}
    for case, res in data["cases"].items():
        assert set(res["steppers"]) == set(STEPPERS)
        for name, pts in res["steppers"].items():
            assert {tuple(p["grid"]) for p in pts} == {tuple(g) for g in res["grids"]}
            for p in pts:
                assert p["ok"], (case, name, p["reason"])
                assert _finite(p["error"]) and p["error"] >= 0
                assert _finite(p["wall_s"]) and p["wall_s"] > 0
        assert _finite(res["convergence"]["observed_order"])
