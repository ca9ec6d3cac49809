"""Tiny-mode run of the sensitivity benchmark: files written, every variation run, finite
numbers, and two physics checks that hold on any grid (no timing assertions)."""

from __future__ import annotations

import json
import math

import pytest

from benchmarks import sensitivity
from benchmarks.__main__ import BENCHMARKS

PNG = b"\x89PNG\r\n\x1a\n"


def _finite(x) -> bool:
    return x is not None and math.isfinite(x)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    out = tmp_path_factory.mktemp("sensitivity")
    sensitivity.run(tiny=True, out_dir=out)
    assert (out / "sensitivity.png").read_bytes()[:8] == PNG
    return json.loads((out / "sensitivity.json").read_text())


def _runs(data):
    return [r for p in data["parameters"].values() for r in p["runs"]]


def test_sensitivity_tiny_json(data):
    assert "sensitivity" in BENCHMARKS
    assert data["machine"]["python"] and "py-pde" in data["machine"]["versions"]
    assert data["tiny"] is True
    assert set(data["parameters"]) == {"gdot_min", "mu_cap", "grid"}
    expected = sensitivity.variations(tiny=True)
    for param, res in data["parameters"].items():
        assert [r["label"] for r in res["runs"]] == [s["label"] for s in expected[param]]
        assert sum(r["default"] for r in res["runs"]) == 1, param
    for r in _runs(data):
        assert r["ok"], (r["label"], r["reason"])
        assert r["observables"]["n_force_samples"] >= 1
        for k in sensitivity.OBSERVABLES:
            assert _finite(r["observables"][k]), (r["label"], k)
        for k in sensitivity.HEADLINE:
            assert _finite(r["relative_change"][k]), (r["label"], k)
        assert abs(r["mass_drift"]) < 1e-10
        if r["default"]:
            assert all(v == 0 for v in r["relative_change"].values() if v is not None)
    gc = data["grid_convergence"]
    for k in sensitivity.HEADLINE:
        assert isinstance(gc[k]["converged"], bool) and _finite(gc[k]["change_default_to_fine"])


def test_wall_force_stays_at_or_below_the_frictional_limit(data):
    """The shear stress of the frictional law, 2 mu D_xy with mu = P sin^2(phi) / q and
    q >= 2 sin(phi) sqrt(J2) >= 2 sin(phi) |D_xy|, is at most P sin(phi): the moving walls can
    pass on at most sum P sin(phi) dA. With sin(phi) in mu instead of sin^2(phi) (the paper's
    printed yield function) the ratio would be near 1 / sin(phi) = 2. The walls slide under
    the powder at yield, so they pass on most of the limit (0.87-0.92 in tiny mode, 0.97-0.99
    in the full run)."""
    for r in _runs(data):
        o = r["observables"]
        assert o["force_ratio_max"] <= 1.05, r["label"]
        assert 0.5 < o["force_ratio"] <= 1.05, r["label"]
        assert 0 < o["wall_force_N"] <= 1.05 * o["friction_limit_N"], r["label"]


def test_the_viscosity_cap_lets_the_powder_move_more(data):
    """A cap lowers the viscosity where it binds, and never raises it: the bulk moves faster,
    the lower the cap the faster (100 Pa s > 1000 Pa s > uncapped)."""
    runs = {r["label"]: r["observables"]["mean_speed_over_v0"]
            for r in data["parameters"]["mu_cap"]["runs"]}
    assert runs["mu_cap 100"] > runs["mu_cap 1000"] > runs["uncapped"]
