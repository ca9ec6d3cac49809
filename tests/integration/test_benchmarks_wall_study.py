"""The wall-study harness on a tiny grid for a short time: records of ``as-written`` and
``newtonian`` checked against the stored files and against bounds the physics sets, an
unavailable variant, the skip of a finished run, and the table."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from benchmarks import wall_study
from benchmarks.__main__ import BENCHMARKS, main
from pde_powder.io import read_output
from pde_powder.scene import scene_from_toml
from pde_powder.scene.builtins import T, V0

CELLS = [3, 16, 5]
T_END = T / 8  # two stored states after t = 0 (save_every = T/16)


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    root = tmp_path_factory.mktemp("wall_study")
    kw = dict(cells=CELLS, t_end=T_END, out_dir=root / "out", results_dir=root / "wall_study")
    recs = {name: wall_study.run_variant(name, "5.6mm", **kw) for name in ("as-written", "newtonian")}
    return root, kw, recs


def _stored(path):
    storage = read_output(path)
    try:
        n = len(storage)
        return (np.asarray(storage.times[:n], float), np.asarray(storage.data[:n], float),
                scene_from_toml(storage.info["scene_toml"]))
    finally:
        storage.close()


def test_records_match_the_stored_files(study):
    root, _, recs = study
    assert "wall_study" in BENCHMARKS
    for name, rec in recs.items():
        assert rec["status"] == "ok", (name, rec.get("reason"))
        path = root / "wall_study" / f"{name}-3x16x5.json"
        assert json.loads(path.read_text())["variant"] == name
        times, data, scene = _stored(rec["output"])
        assert times[-1] == pytest.approx(T_END) and rec["t_final_s"] == pytest.approx(T_END)
        assert list(scene.grid.cells) == CELLS
        # mass: the finite-volume update conserves the cell sum of eps to round-off
        total = data[:, 0].reshape(len(times), -1).sum(axis=1)
        assert abs(total[-1] / total[0] - 1) < 1e-12 and abs(rec["mass_drift"]) < 1e-12
        # eps bounds over the window (the whole run here: shorter than one period)
        assert rec["window_s"] == pytest.approx([0.0, T_END])
        assert rec["eps"]["min"] == data[:, 0].min() and rec["eps"]["max"] == data[:, 0].max()
        speed = np.sqrt((data[:, 1:] ** 2).sum(axis=1)) / V0
        assert rec["speed_over_v0"]["max"] == pytest.approx(speed.max(), rel=1e-12)
        assert rec["bulk_speed_over_v0"]["max"] <= rec["speed_over_v0"]["max"]
        assert rec["wall_time_s"] > 0 and rec["segments"] == 1
        assert rec["command"].startswith("python -m benchmarks wall_study --variant " + name)
        for key in ("1%", "5%"):
            d = rec["dead_zone"][key]
            assert len(d["h_of_x_cm"]) == CELLS[0]
            assert all(0 <= h <= 5.08 + 1e-9 for h in d["h_of_x_cm"])
        assert set(rec["penetration_cm"]) == {"y_lo", "y_hi"}


def test_as_written_slips_at_its_frictional_limit(study):
    """The frictional stress is at most P sin(phi), so the walls pass at most
    sum P sin(phi) dA; they slip under the powder, whose cells at the wall move far slower
    than the wall (the 1/e level is reached inside the first half cell), and the middle of
    the box stays below 5 % of v0 from the floor to the surface (h = H, no triangle)."""
    rec = study[2]["as-written"]
    assert 0 < rec["wall_force"]["ratio"] <= 1.05
    half_cell_cm = 100 * 0.2236 / CELLS[1] / 2
    for side in ("y_lo", "y_hi"):
        assert all(v < half_cell_cm for v in rec["penetration_cm"][side].values())
    d = rec["dead_zone"]["5%"]
    assert d["h_of_x_cm"] == pytest.approx([5.08] * CELLS[0]) and all(d["reaches_surface"])
    assert d["triangle_planes"] == 0
    assert rec["viscosity_Pa_s"]["q25"] <= rec["viscosity_Pa_s"]["median"] <= rec["viscosity_Pa_s"]["q75"]


def test_newtonian_material_comes_from_the_as_written_record(study):
    rec, base = study[2]["newtonian"], study[2]["as-written"]
    _, data, scene = _stored(rec["output"])
    m = scene.material
    assert m.kind == "newtonian"
    assert m.mu == pytest.approx(base["viscosity_Pa_s"]["median"], rel=1e-12)
    assert m.eps0 == pytest.approx(base["centre_eps_t0"], rel=1e-12) and m.rho_s == 1400.0
    assert scene.run.tolerance == wall_study.NEWTONIAN_TOLERANCE
    # the larger of the powder's acoustic speed at eps0, sqrt(dP/deps / rho_s) (by hand from
    # P(eps)), and the speed at which mu v0 / (W/2) changes the density by 1 %
    e, h = m.eps0, 1e-6
    P = lambda x: 1000.0 * (x - 0.5) ** 3 / (0.64 - x) ** 3  # noqa: E731
    c_powder = math.sqrt((P(e + h) - P(e - h)) / (2 * h) / 1400.0)
    c_stress = math.sqrt(m.mu * V0 / (0.5 * 0.0279) / (1400.0 * 0.01))
    assert m.sound_speed == pytest.approx(max(c_powder, c_stress), rel=1e-6)
    # then the density stays within a few % of rho_s eps0 (the viscous stress scale is an
    # estimate, the corners concentrate it)
    assert 0.9 * m.eps0 < data[:, 0].min() and data[:, 0].max() < 1.1 * m.eps0
    assert rec["derived"]["mu_Pa_s"] == m.mu
    # a Newtonian fluid has no frictional limit: the ratio is not defined
    assert rec["wall_force"]["ratio"] is None and rec["wall_force"]["force_N"] > 0
    assert "viscosity_Pa_s" not in rec


def test_finished_run_is_skipped_and_unavailable_variant_recorded(study, monkeypatch):
    root, kw, recs = study
    again = wall_study.run_variant("as-written", "5.6mm", **kw)
    assert again["wall_time_s"] == recs["as-written"]["wall_time_s"] and again["segments"] == 1
    monkeypatch.setitem(wall_study.VARIANTS, "no-such-key",
                        {"overrides": ["walls.y_lo.no_such_key=true"], "note": "test"})
    rec = wall_study.run_variant("no-such-key", "5.6mm", **kw)
    assert rec["status"] == "not available" and "no_such_key" in rec["reason"]
    assert not (root / "out" / "no-such-key-3x16x5.h5").exists()
    saved = json.loads((root / "wall_study" / "no-such-key-3x16x5.json").read_text())
    assert saved["status"] == "not available"


def test_figures_of_every_record_with_its_file(study, tmp_path):
    from benchmarks import _wall_study_report as report

    records = wall_study.load_records(study[0] / "wall_study")
    paths = report.figures(records, tmp_path)
    assert sorted(p.name for p in paths) == ["as-written-3x16x5.png", "newtonian-3x16x5.png"]
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in paths)


def test_newtonian_needs_the_as_written_record(tmp_path):
    with pytest.raises(SystemExit, match="as-written"):
        wall_study.run_variant("newtonian", "5.6mm", cells=CELLS, t_end=T_END,
                               out_dir=tmp_path / "o", results_dir=tmp_path / "r")


def test_table_lists_records_and_placeholders(study, capsys):
    root = study[0]
    assert main(["wall_study", "--table", "--out", str(root)]) == 0
    text = capsys.readouterr().out
    lines = [ln for ln in text.splitlines() if ln.startswith("| ")]
    rows = {tuple(c.strip() for c in ln.strip("|").split("|")[:3]) for ln in lines[1:]}
    assert ("as-written", "3x16x5", "ok") in rows and ("newtonian", "3x16x5", "ok") in rows
    for name in wall_study.VARIANTS:
        assert (name, "2mm", "no record yet") in rows
    assert any("--variant friction-25" in ln for ln in lines)


def test_table_rows_of_failed_and_unavailable_records_have_every_column():
    from benchmarks import _wall_study_report as report

    recs = [{"variant": "stick-layer", "grid": "5.6mm", "status": "failed", "wall_time_s": 12.0,
             "reason": "SimulationUnstable: a | b", "command": "python -m benchmarks x"},
            {"variant": "friction-15", "grid": "2mm", "status": "not available",
             "reason": "unknown scene key", "command": "python -m benchmarks y"}]
    lines = report.table(recs).splitlines()
    n = len(report.COLUMNS)
    for ln in lines[2:]:
        cells = [c for c in ln.replace("\\|", "").strip("|").split("|")]
        assert len(cells) == n, ln
    assert sum("no record yet" in ln for ln in lines) == len(wall_study.VARIANTS) - 1
    assert any("| stick-layer | 5.6mm | failed | 12 |" in ln for ln in lines)
