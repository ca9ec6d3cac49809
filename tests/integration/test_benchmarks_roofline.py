"""The roofline benchmark: its flop counter against hand-countable expressions, its hand
count of the kernel against the counted numpy twin, and a tiny run whose record is
consistent with itself (rates, intensities and bounds from the same counts and times)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from benchmarks import roofline as R
from benchmarks.__main__ import BENCHMARKS


def test_counter_on_hand_countable_expressions():
    n = 37
    a, b, c = np.linspace(1, 2, n), np.full(n, 3.0), np.arange(n, dtype=float)
    assert R.count_ops(lambda a, b, c: a * b + c, a, b, c) == {"addmul": 2 * n, "flops": 2 * n}
    got = R.count_ops(lambda a, b: np.sqrt(a) / b - np.maximum(a, 1.5), a, b)
    assert got == {"sqrt": n, "div": n, "cmp": n, "addmul": n, "flops": 4 * n}
    # a reduction over m elements costs m - 1 adds; a power is counted apart from flops
    got = R.count_ops(lambda a: np.sum(a ** 3.0), a)
    assert got["pow"] == n and got["addmul"] == n - 1 and got["flops"] == n - 1
    # where is a select, not a flop; integer and boolean arithmetic is not counted
    got = R.count_ops(lambda a, c: np.where(a > 1.5, a, c), a, c)
    assert got == {"cmp": n, "select": n, "flops": n}
    assert R.count_ops(lambda i: (i + 1) * 2, np.arange(n)) == {"flops": 0}


def test_grid_counts_and_structural_bytes_from_shapes():
    g = R.grid_counts([2, 3, 4])
    assert g == {"cells": 24, "faces": 3 * 3 * 4 + 2 * 4 * 4 + 2 * 3 * 5, "padded": 4 * 5 * 6}
    b = R.structural_bytes([2, 3, 4])
    # 4 float64 rows: state (cells), padded state (padded), pressure (padded), fluxes
    n, p, f = 24, 120, 98
    assert b["total"] == 8 * (4 * n + 4 * p + 2 * p + 3 * 5 * p + 2 * 4 * f + 8 * n)


@pytest.mark.parametrize("case", list(R.CASES))
def test_hand_count_matches_counted_twin(case):
    f = R.flop_counts(case, [8, 12, 10])
    # the twin differs by its documented extras and by the ghost fills (boundary only)
    assert abs(f["cross_check"]["rel_diff"]) < 0.02
    assert f["cross_check"]["pow_equal"]
    assert f["kernel"]["flops"] < f["twin"]["flops"]


def test_roofline_tiny(tmp_path):
    assert "roofline" in BENCHMARKS
    R.run(tiny=True, out_dir=tmp_path)
    data = json.loads((tmp_path / "roofline.json").read_text())
    assert (tmp_path / "roofline.png").read_bytes()[:4] == b"\x89PNG"
    assert data["tiny"] is True and len(data["load_avg_end"]) == 3
    assert {p["case"] for p in data["points"]} == set(R.CASES)
    for p in data["points"]:
        al = p["alongside"]
        peak, bw = al["peak_flops_per_s"], al["bound_Bps"]
        assert peak == max(al["peak_fma"], al["peak_plain"]) > 0
        assert bw == max(al["copy"], al["triad"]) > 0
        flops = p["flops_per_cell"] * p["n_cells"]
        assert p["gflops_per_s"] == pytest.approx(flops / p["s"] / 1e9)
        assert p["fraction_of_peak"] == pytest.approx(flops / p["s"] / peak)
        for name, nbytes in (("compulsory", 64 * p["n_cells"]),
                             ("structural", p["structural_bytes_per_cell"] * p["n_cells"])):
            q = p[name]
            assert q["ai_flop_per_byte"] == pytest.approx(flops / nbytes)
            assert q["roofline_bound_gflops"] == pytest.approx(
                min(peak, q["ai_flop_per_byte"] * bw) / 1e9)
            assert q["fraction_of_bandwidth"] == pytest.approx(nbytes / p["s"] / bw)
        # more bytes, lower intensity: the structural count is the larger one
        assert p["structural"]["ai_flop_per_byte"] < p["compulsory"]["ai_flop_per_byte"]
    # the face loop's assembly was read (a census of an empty listing would count zeros)
    for census in data["vectorisation"].values():
        assert census["_faces_along"]["available"] and census["_faces_along"]["lines"] > 100
