"""The reduced-terms benchmark in tiny mode: files, coverage and finite numbers (no
timing assertions)."""

from __future__ import annotations

import json
import math

from benchmarks import reduced_terms
from benchmarks.__main__ import BENCHMARKS


def test_reduced_terms_tiny(tmp_path):
    assert "reduced_terms" in BENCHMARKS
    results = reduced_terms.run(tiny=True, out_dir=tmp_path)
    json_path = tmp_path / "reduced_terms.json"
    png_path = tmp_path / "reduced_terms.png"
    assert json_path.is_file() and png_path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    data = json.loads(json_path.read_text())
    machine = data["machine"]
    assert machine["cpu_count"] and machine["python"] and "numba" in machine["versions"]
    assert set(data["cases"]) == set(reduced_terms.CASES)
    for case, res in data["cases"].items():
        rows = res["rows"]
        assert set(rows) == {"full kernel", *reduced_terms.CASES[case]["variants"]}, case
        for label, r in rows.items():
            for key in ("per_call_s", "first_call_s", "ratio"):
                assert r[key] is not None and math.isfinite(r[key]) and r[key] > 0, (
                    case, label, key)
            if label != "full kernel":
                assert r["fresh_per_call_s"] > 0 and math.isfinite(r["fresh_per_call_s"])
            if "max_abs_diff_to_full" in r:  # the all-terms variant is the full kernel
                assert r["max_abs_diff_to_full"] == 0.0
    # the 1D scenes really get a reduced variant
    assert "axes010" in data["cases"]["plates"]["rows"]["1D, 2 components"]["key"]
    (startup,) = data["startup"]
    assert startup["first_s"] > 0 and startup["second_s"] > 0
    assert results["startup"][0]["scene"] == "plates"
