"""``python -m benchmarks mu_i_device --tiny``: the paper box with the mu-i material on 3 x
16 x 5 cells to T/8 runs, conserves mass and writes its record with the wall study's
observables; a second call finds the run finished and only re-measures it."""

import json

from benchmarks import mu_i_device
from pde_powder.scene.builtins import T


def test_mu_i_device_tiny(tmp_path):
    rec = mu_i_device.run(tiny=True, out_dir=tmp_path)
    path = tmp_path / "mu_i_device" / "mu-i-3x16x5.json"
    on_disk = json.loads(path.read_text())
    assert on_disk["material"] == "mu-i" and on_disk["cells"] == [3, 16, 5]
    assert abs(rec["t_final_s"] - T / 8) < 1e-9
    assert abs(rec["mass_drift"]) < 1e-12
    assert 0.0 < rec["speed_over_v0"]["max"] < 1.5  # the walls drive it, nothing runs away
    assert rec["eps"]["max"] < 0.64
    again = mu_i_device.run(tiny=True, out_dir=tmp_path)
    assert again["wall_time_s_this_call"] == 0.0 and again["t_final_s"] == rec["t_final_s"]
