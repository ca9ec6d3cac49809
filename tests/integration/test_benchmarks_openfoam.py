"""The OpenFOAM peer benchmark: the case it writes, how it reads OpenFOAM's fields, and
(where OpenFOAM is installed) icoFoam run beside our solver on the tiny box."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest

from benchmarks import openfoam_case as foam
from benchmarks import openfoam_peer

try:
    foam.foam_tools()
    HAVE_FOAM = True
except foam.PeerMissing:
    HAVE_FOAM = False


def test_coarsen_is_the_block_mean():
    rng = np.random.default_rng(1)
    fine = rng.normal(size=(3, 4, 6, 2))
    coarse = openfoam_peer.coarsen(fine, [2, 3, 1])
    for i in range(2):
        for j in range(3):
            block = fine[:, 2 * i:2 * i + 2, 2 * j:2 * j + 2, :]
            np.testing.assert_allclose(coarse[:, i, j, 0], block.mean(axis=(1, 2, 3)))
    with pytest.raises(ValueError, match="does not nest"):
        openfoam_peer.coarsen(fine, [3, 3, 1])


def test_read_velocity_orders_cells_x_fastest(tmp_path):
    """A U file written in blockMesh's order (x fastest, then y, then z) comes back as
    (3, nx, ny, nz) with each cell's own value."""
    nx, ny, nz = 2, 3, 4
    rows = [(i + 10 * j + 100 * k, -i, k) for k in range(nz) for j in range(ny)
            for i in range(nx)]
    (tmp_path / "0.5").mkdir()
    (tmp_path / "0.5" / "U").write_text(
        "internalField   nonuniform List<vector>\n%d\n(\n%s)\n;\n"
        % (len(rows), "".join(f"({a} {b} {c})\n" for a, b, c in rows)))
    v = foam.read_velocity(tmp_path, 0.5, [nx, ny, nz])
    assert v.shape == (3, nx, ny, nz)
    i, j, k = np.meshgrid(range(nx), range(ny), range(nz), indexing="ij")
    np.testing.assert_array_equal(v[0], i + 10 * j + 100 * k)
    np.testing.assert_array_equal(v[1], -i)
    np.testing.assert_array_equal(v[2], k)
    with pytest.raises(RuntimeError, match="no time 0.7"):
        foam.read_velocity(tmp_path, 0.7, [nx, ny, nz])


def test_square_table_switches_at_half_periods():
    table = foam.square_table(0.13, 1.0)
    pairs = [tuple(map(float, m)) for m in re.findall(r"\(([0-9.eE+-]+) \(([0-9.eE+-]+) 0", table)]
    switch = openfoam_peer.T / 2
    assert pairs[0] == (0.0, 0.13)
    assert any(abs(t - (switch + foam.RAMP_S)) < 1e-12 and v == -0.13 for t, v in pairs)
    assert all(v == 0.13 for t, v in pairs if t < switch - foam.RAMP_S / 2)


def test_without_openfoam_the_full_benchmark_stops(monkeypatch, tmp_path):
    """'Skipped' is not a result: with no OpenFOAM on PATH the full run exits with the
    install hint before running anything."""
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(SystemExit, match="apt-get install -y openfoam"):
        openfoam_peer.run(tiny=False, out_dir=tmp_path)
    assert not (tmp_path / "openfoam_peer.json").exists()


def test_openfoam_peer_tiny(tmp_path):
    res = openfoam_peer.run(tiny=True, out_dir=tmp_path)
    data = json.loads((tmp_path / "openfoam_peer.json").read_text())
    assert data["tiny"] is True and data["grid"] == openfoam_peer.GRID_TINY
    # the common step divides the write interval and does not exceed our stable step
    steps = openfoam_peer.WRITE_DT / data["dt"]
    assert abs(steps - round(steps)) < 1e-9 and data["dt"] <= data["dt_auto"] * (1 + 1e-12)
    for c in openfoam_peer.CORES:
        assert math.isfinite(data["ours"][f"wall_s_{c}"]) and data["ours"][f"wall_s_{c}"] > 0
    assert all(math.isfinite(e) and 0 < e < 2 for e in data["ours"]["error"])
    if not HAVE_FOAM:
        assert "not found on PATH" in data["openfoam"]["missing"]
        return
    case = tmp_path / openfoam_peer.CASE_DIR
    nx, ny, nz = openfoam_peer.GRID_TINY
    bmd = (case / "system/blockMeshDict").read_text()
    assert re.search(rf"hex \(0 1 2 3 4 5 6 7\) \({nx} {ny} {nz}\)", bmd)
    nu = float(re.search(r"\] ([0-9.eE+-]+);",
                         (case / "constant/transportProperties").read_text()).group(1))
    assert abs(nu - 1.41 / 1261) < 1e-12
    assert "End" in (case / "log.icoFoam").read_text()
    for c in openfoam_peer.CORES:
        assert data["openfoam"][f"wall_s_{c}"] > 0
    # icoFoam's written times are the benchmark's times, and its answer is the same flow:
    # by the end of the tiny run (0.04 s, half the acoustic time across this box) the two
    # differ by 10 % (measured); an index-order or sign error would be of order 100 %
    assert set(openfoam_peer.TIMES_TINY) <= set(foam.time_dirs(case))
    assert data["ours_vs_openfoam"][-1] < 0.2
    assert res["wall_ratio_best"] > 0
