"""Sweep specification without runs: --vary parsing, product and zip, variant names, the
sweep file, observable checks, and the table files (CSV and JSON agree)."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys

import pytest

from pde_powder.scene import SceneError, load_scene, scene_to_toml
from pde_powder.sweep import Sweep, read_sweep_file
from pde_powder.sweep.spec import expand, parse_vary, split_values, variant_names
from pde_powder.sweep.table import TABLE_CSV, TABLE_JSON, number, write_table

BASE = ["grid.cells=[2,8,3]", "run.t_end=0.05", "run.save_every=0.01"]


def test_split_values_splits_at_top_level_commas_only():
    assert split_values("1e-3, 2") == ["1e-3", "2"]
    assert split_values("[3,12,4],[5,20,7]") == ["[3,12,4]", "[5,20,7]"]
    assert split_values('{kind="powder",mu_cap=100.0},{kind="powder"}') == [
        '{kind="powder",mu_cap=100.0}', '{kind="powder"}']
    assert split_values('"a,b",c') == ['"a,b"', "c"]
    for bad in ("[1,2", "1,,2", "1]", '"open'):
        with pytest.raises(SceneError):
            split_values(bad)


def test_vary_values_parse_as_set_values_do():
    vary = parse_vary(["grid.cells=[3,12,4],[5,20,7]", "run.stepper=euler,\"runge-kutta\"",
                       'material={kind="powder",mu_cap=100.0}', "run.adaptive=true,false"])
    assert vary == {"grid.cells": [[3, 12, 4], [5, 20, 7]],
                    "run.stepper": ["euler", "runge-kutta"],
                    "material": [{"kind": "powder", "mu_cap": 100.0}],
                    "run.adaptive": [True, False]}
    # the same values through --set give the same scene
    one = load_scene("paper-box", ['material={kind="powder",mu_cap=100.0}'])
    assert one.material.mu_cap == 100.0
    with pytest.raises(SceneError, match="no_such_key"):
        parse_vary(["material.no_such_key=1,2"])
    with pytest.raises(SceneError, match="twice"):
        parse_vary(["run.t_end=1", "run.t_end=2"])


def test_product_and_zip():
    vary = {"a.x": [1, 2], "a.y": [10, 20]}
    assert expand(vary) == [{"a.x": 1, "a.y": 10}, {"a.x": 1, "a.y": 20},
                            {"a.x": 2, "a.y": 10}, {"a.x": 2, "a.y": 20}]
    assert expand(vary, zip_=True) == [{"a.x": 1, "a.y": 10}, {"a.x": 2, "a.y": 20}]
    with pytest.raises(SceneError, match="equal lengths"):
        expand({"a.x": [1, 2], "a.y": [1]}, zip_=True)
    assert expand({}) == [{}]


def test_variant_names_are_safe_unique_and_keep_signs():
    names = variant_names([{"walls.y_lo.speed": 0.13, "walls.y_hi.speed": -0.13,
                            "grid.cells": [3, 12, 4]},
                           {"walls.y_lo.speed": -0.13, "walls.y_hi.speed": 0.13,
                            "grid.cells": [3, 12, 4]}])
    assert names[0] == "y_lo.speed=0.13,y_hi.speed=-0.13,cells=3x12x4"
    assert len(set(names)) == 2
    odd = variant_names([{"description": "a/b c"}, {"description": "a b/c"}])
    assert all("/" not in n and " " not in n for n in odd) and len(set(odd)) == 2
    assert variant_names([{}]) == ["base"]


def test_bad_variant_is_kept_with_its_message_and_bad_observables_refused():
    s = Sweep("paper-box", vary={"material.gdot_min": [1e-3, -1.0]}, set=BASE)
    good, bad = s.variants
    assert good.scene is not None and bad.scene is None
    assert "material.gdot_min" in bad.error and "> 0" in bad.error
    with pytest.raises(SceneError, match="unknown"):
        Sweep("paper-box", vary={"run.t_end": [0.01]}, observables=["no_such_thing"])
    with pytest.raises(SceneError, match="diagnostics.trackers"):
        Sweep("paper-box", vary={"run.t_end": [0.01]}, observables=["tracker:kinetic_energy:last"])
    with pytest.raises(SceneError, match=r"\(0, 1\)"):
        Sweep("paper-box", vary={"run.t_end": [0.01]}, observables=["dead_zone_height:2"])


def test_what_cannot_reach_a_worker_is_refused_before_any_run():
    from pde_powder.sweep import register_observable
    from pde_powder.sweep.observables import OBSERVABLES

    with pytest.raises(SceneError, match="hook.*cannot be sent"):
        Sweep("paper-box", vary={"run.t_end": [0.01]}, hook=lambda sim: [])
    register_observable("local_one")(lambda ctx: 1.0)
    try:
        with pytest.raises(SceneError, match="observable local_one.*cannot be sent"):
            Sweep("paper-box", vary={"run.t_end": [0.01]}, observables=["local_one"])
    finally:
        del OBSERVABLES["local_one"]


def test_importing_the_package_imports_neither_numba_nor_py_pde():
    code = ("import sys, pde_powder.sweep, pde_powder.sweep.cli; "
            "assert not {'numba', 'pde'} & set(sys.modules), sorted(sys.modules)")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_sweep_file_round_trip(tmp_path):
    s = Sweep("paper-box", vary={"material.gdot_min": [1e-3, 1e-2], "grid.cells": [[2, 8, 3]]},
              set=BASE, observables=["centre_eps", "tracker:max_speed:last"], window=0.02)
    path = tmp_path / "sweep.toml"
    path.write_text(s.to_toml())
    again = Sweep.from_file(path)
    assert [v.name for v in again.variants] == [v.name for v in s.variants]
    assert again.base == s.base and again.observables == s.observables
    assert again.window == 0.02
    # a hand-written file naming a built-in scene and a scene file beside it
    (tmp_path / "box.toml").write_text(scene_to_toml(s.base))
    (tmp_path / "hand.toml").write_text(
        'scene = "box.toml"\nset = ["run.t_end=0.02"]\nzip = true\n'
        'observables = ["centre_eps"]\n[vary]\n"material.gdot_min" = [1e-3, 1e-2]\n'
        '"material.phi_deg" = [20.0, 30.0]\n')
    kw = read_sweep_file(tmp_path / "hand.toml")
    z = Sweep(**kw)
    assert [v.overrides for v in z.variants] == [
        {"material.gdot_min": 1e-3, "material.phi_deg": 20.0},
        {"material.gdot_min": 1e-2, "material.phi_deg": 30.0}]
    assert z.base.run.t_end == 0.02
    (tmp_path / "bad.toml").write_text('scene = "paper-box"\nvaryy = {}\n')
    with pytest.raises(SceneError, match="varyy"):
        read_sweep_file(tmp_path / "bad.toml")


def test_csv_and_json_tables_agree(tmp_path):
    rows = [{"name": "a", "status": "done", "overrides": {"grid.cells": [2, 8, 3], "k": 0.5},
             "observables": {"x": 0.1 + 0.2, "y": math.inf, "z": math.nan},
             "wall_time_s": 1.5, "steps": 7, "error": None},
            {"name": "b", "status": "failed", "overrides": {"grid.cells": [3, 12, 4], "k": 1.0},
             "observables": None, "error": "SceneError: bad, with a comma"}]
    header = {"varied_keys": ["grid.cells", "k"], "observables": ["x", "y", "z"]}
    write_table(tmp_path, header, rows)
    data = json.loads((tmp_path / TABLE_JSON).read_text())
    with (tmp_path / TABLE_CSV).open() as fh:
        table = list(csv.DictReader(fh))
    assert data["counts"] == {"done": 1, "failed": 1}
    for js, cs in zip(data["variants"], table):
        assert cs["name"] == js["name"] and cs["status"] == js["status"]
        assert json.loads(cs["grid.cells"]) == js["overrides"]["grid.cells"]
        for o in header["observables"]:
            assert number(cs[o]) == number((js["observables"] or {}).get(o))
        assert (cs["error"] or None) == js["error"]
    assert number(table[0]["x"]) == 0.1 + 0.2  # repr: every digit kept
    assert number(table[0]["y"]) == math.inf and table[0]["z"] == ""
