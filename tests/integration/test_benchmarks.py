"""The stepper-comparison benchmark in tiny mode: files, coverage, finite numbers,
and that the automatic step is stable (no timing assertions)."""

from __future__ import annotations

import json
import math

import pytest

from benchmarks import stepper_comparison
from pde_powder.stepping import STEPPERS

NUMBERS = ("dt_auto", "dt_max_stable", "ratio_dt_max_to_viscous", "viscous_limit",
           "wall_s", "compile_s", "error")


def test_stepper_comparison_tiny(tmp_path):
    results = stepper_comparison.run(tiny=True, out_dir=tmp_path)
    json_path = tmp_path / "stepper_comparison.json"
    png_path = tmp_path / "stepper_comparison.png"
    assert json_path.is_file() and png_path.is_file()
    assert png_path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    data = json.loads(json_path.read_text())
    machine = data["machine"]
    assert machine["cpu_count"] and machine["python"] and machine["platform"]
    assert "py-pde" in machine["versions"]
    assert set(data["cases"]) == {"glycerin-box", "paper-box"}
    for case, res in data["cases"].items():
        assert set(res["steppers"]) == set(STEPPERS), case
        for name, r in res["steppers"].items():
            assert r["auto_stable"], (case, name, r["auto_failure"])
            for key in NUMBERS:
                value = r[key]
                assert value is not None and math.isfinite(value), (case, name, key, value)
            assert r["dt_auto"] > 0 and r["wall_s"] > 0 and r["error"] >= 0
            assert r["dt_max_stable"] >= r["dt_auto"], (case, name)
        assert "wall_s semi-implicit/runge-kutta" in res["ratios"]
    # the returned dict is the one written to the file
    assert results["cases"]["paper-box"]["steppers"]["euler"]["dt_auto"] == pytest.approx(
        data["cases"]["paper-box"]["steppers"]["euler"]["dt_auto"])


def test_semi_implicit_benchmark_tiny(tmp_path):
    """Files written, every explicit stepper timed, the semi-implicit step sweep covers steps
    above the explicit limit, finite ratios (no timing assertions)."""
    from benchmarks import semi_implicit

    res = semi_implicit.run(tiny=True, out_dir=tmp_path)
    assert (tmp_path / "semi_implicit.json").is_file()
    assert (tmp_path / "semi_implicit.png").read_bytes()[:4] == b"\x89PNG"
    data = json.loads((tmp_path / "semi_implicit.json").read_text())
    for case in semi_implicit.CASES:
        r = data["cases"][case]
        assert set(r["explicit"]) == set(semi_implicit.EXPLICIT)
        assert r["largest_stable_ratio"] > 1  # beyond the explicit limit
        assert math.isfinite(r["wall_ratio_semi_over_explicit_at_equal_error"])
    u = res["cases"]["paper-box uncapped"]
    assert u["semi_stable"] and u["semi_mean_dt_over_explicit_limit"] > 100
