"""Storage of planes (``diagnostics.planes``): a plane run stores exactly the slices of
a full-state run of the same scene at every stored time, in a smaller, self-describing
py-pde file; readers that need 3D states refuse it clearly; ``--explain`` names it."""

import h5py
import numpy as np
import pde
import pytest

from pde_powder.cli import main
from pde_powder.io import OutputLayoutError, read_planes
from pde_powder.scene import load_scene
from pde_powder.simulation import Simulation
from pde_powder.viz import load_run

# glycerin-box (0.0279 x 0.2236 x 0.0508 m) on a small 3D grid, five stored times
SMALL = ["grid.cells=[6,16,8]", "run.t_end=0.22", "run.save_every=0.055",
         "diagnostics.progress=false"]
PLANES = {  # one run per axis (a file holds planes normal to one axis)
    "x": '[{axis = "x", index = 0}, {axis = "x", at = 0.01395}]',  # at = W/2: a face -> cell 3
    "y": '[{axis = "y", at = 0.1118}, {axis = "y", index = 15}, {axis = "y", index = 2}]',
    "z": '[{axis = "z", index = 7}, {axis = "z", at = 0.0292}]',
}
EXPECTED_INDEX = {"x": [0, 3], "y": [8, 15, 2], "z": [7, 4]}


def _run(tmp_path, name, extra=()):
    path = tmp_path / f"{name}.h5"
    Simulation(load_scene("glycerin-box", SMALL + list(extra)), path, progress=False).run()
    return path


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("planes")
    paths = {"full": _run(tmp, "full")}
    for axis, planes in PLANES.items():
        paths[axis] = _run(tmp, axis, [f"diagnostics.planes={planes}"])
    return paths


@pytest.mark.parametrize("axis", sorted(PLANES))
def test_stored_planes_equal_slices_of_the_full_run(runs, axis):
    a = "xyz".index(axis)
    with h5py.File(runs["full"], "r") as f:  # the full run, read without our reader
        full, t_full = f["data"][...], f["times"][...]
    assert full.shape == (5, 4, 6, 16, 8) and np.abs(full[-1, 1]).max() > 1e-3  # it moves
    data = read_planes(runs[axis])
    np.testing.assert_array_equal(data.times, t_full)
    assert [p.index for p in data.planes] == EXPECTED_INDEX[axis]
    grid = pde.CartesianGrid([(0, 0.0279), (0, 0.2236), (0, 0.0508)], [6, 16, 8])
    for p in data.planes:
        assert p.axis == axis
        assert p.coordinate == pytest.approx(grid.axes_coords[a][p.index], rel=1e-12)
        assert p.axes == tuple(c for c in "xyz" if c != axis)
        for got, k in zip(p.coords, [k for k in range(3) if k != a]):
            np.testing.assert_allclose(got, grid.axes_coords[k], rtol=1e-12)
        # eps (nt, n1, n2) and v (nt, 3, n1, n2): bit for bit the slice, every stored time
        np.testing.assert_array_equal(p.eps, np.take(full[:, 0], p.index, axis=1 + a))
        np.testing.assert_array_equal(p.v, np.take(full[:, 1:], p.index, axis=2 + a))


def test_plane_file_is_smaller_and_self_describing(runs):
    path = runs["z"]
    assert path.stat().st_size < runs["full"].stat().st_size  # both carry ~30 KB metadata
    with h5py.File(runs["full"], "r") as f:
        full_bytes = f["data"].id.get_storage_size()
    with h5py.File(path, "r") as f:
        assert f["data"].shape == (5, 8, 6, 16)  # 2 planes x (eps, v_x, v_y, v_z) on x-y
        # the stored values: 2 x 4 x 96 per time instead of 4 x 768 (a quarter, plus the
        # HDF5 chunks' slack)
        assert f["data"].id.get_storage_size() < 0.3 * full_bytes
    st = pde.FileStorage(str(path), write_mode="readonly")  # plain py-pde reads it
    try:
        last = st[-1]
        assert last.labels == ["eps@z7", "v_x@z7", "v_y@z7", "v_z@z7",
                               "eps@z4", "v_x@z4", "v_y@z4", "v_z@z4"]
        assert st.grid.shape == (6, 16) and st.grid.axes_bounds[1] == pytest.approx((0, 0.2236))
        info = st.info
    finally:
        st.close()
    assert info["layout"] == "planes" and info["plane_axis"] == "z"
    assert info["plane_grid_axes"] == ["x", "y"]
    assert len(info["plane_cell_centres_m"]["y"]) == 16
    assert [(p["index"], p["at_m"]) for p in info["planes"]] == [(7, None), (4, 0.0292)]
    assert info["planes"][1]["coordinate_m"] == pytest.approx(4.5 * 0.0508 / 8)
    assert "planes = [" in info["scene_toml"] and "py-pde" in info["versions"]
    assert info["successful"] and info["fields"] == ["eps", "v"]


def test_planes_of_one_field(tmp_path, runs):
    path = _run(tmp_path, "v_only", ['diagnostics.fields=["v"]',
                                     'diagnostics.planes=[{axis = "y", index = 15}]'])
    (plane,) = read_planes(path).planes
    assert plane.eps is None and plane.v.shape == (5, 3, 6, 8)
    (ref,) = [p for p in read_planes(runs["y"]).planes if p.index == 15]
    np.testing.assert_array_equal(plane.v, ref.v)


def test_readers_of_3d_states_refuse_plane_files(runs, tmp_path, capsys):
    with pytest.raises(OutputLayoutError, match="diagnostics.planes"):
        load_run(runs["z"])
    with pytest.raises(OutputLayoutError, match="full 3D states"):
        read_planes(runs["full"])
    out = tmp_path / "figs"
    assert main(["plot", str(runs["z"]), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "pde-powder: error:" in err and "holds only 2D planes (z index 7, z index 4" in err
    assert not out.exists()


def test_plot_refuses_a_one_field_file(tmp_path, capsys):
    path = _run(tmp_path, "eps_only", ['diagnostics.fields=["eps"]'])
    assert main(["plot", str(path), "--out", str(tmp_path / "figs")]) == 2
    assert "holds only the field(s) eps" in capsys.readouterr().err


def test_explain_says_what_is_stored(tmp_path, capsys):
    out = tmp_path / "never.h5"
    assert main(["run", "glycerin-box", *sum([["--set", s] for s in SMALL], []),
                 "--set", f"diagnostics.planes={PLANES['z']}", "--out", str(out),
                 "--explain"]) == 0
    text = capsys.readouterr().out
    assert "fields eps, v, every 0.055 s" in text
    assert "2 plane(s) normal to z (diagnostics.planes), each on the x-y grid (6, 16)" in text
    assert "plane z index 7: z = 0.047625 m (cell centre; asked by index)" in text
    assert "plane z index 4: z = 0.028575 m (cell centre; asked at 0.0292 m)" in text
    assert not out.exists()
    assert main(["run", "glycerin-box", *sum([["--set", s] for s in SMALL], []),
                 "--out", str(out), "--explain"]) == 0
    assert "stored: the full 3D fields on the (6, 16, 8) grid" in capsys.readouterr().out


def test_bad_planes_fail_before_running(tmp_path, capsys):
    out = tmp_path / "never.h5"
    code = main(["run", "glycerin-box", "--set", 'diagnostics.planes=[{axis = "z", index = 99}]',
                 "--out", str(out), "--quiet"])
    assert code == 2 and not out.exists()
    assert "diagnostics.planes[0].index = 99" in capsys.readouterr().err
