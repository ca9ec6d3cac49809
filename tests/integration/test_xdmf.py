"""The XDMF sidecar read by real readers (meshio; ParaView's pvpython where installed):
the values at each cell centre and time equal the field the file was written from."""

import json
import os
import shutil
import subprocess
import time
from pathlib import Path

import h5py
import numpy as np
import pde
import pytest

from pde_powder.cli import main
from pde_powder.io import open_output, plane_output
from pde_powder.io.xdmf import xdmf_path
from pde_powder.scene import Box, Grid, builtin_scene, scene_to_toml

meshio = pytest.importorskip("meshio")

SIZE, CELLS = (0.03, 0.05, 0.02), (3, 5, 4)  # non-cubic: every axis differs
TIMES = (0.0, 0.25, 0.5)
SCRIPT = Path(__file__).resolve().parents[2] / "examples" / "paraview_run.py"


def field(x, y, z, t):
    """An asymmetric field (eps, v_x, v_y, v_z) of the point (m) and time (s)."""
    return (0.5 + 3 * x + 0.7 * y + 11 * z + t,
            100 * x * (1 + t), -50 * y + 20 * z, 7 * x * y + 1000 * z ** 2 - t)


def _centres():
    return [(np.arange(n) + 0.5) * s / n for s, n in zip(SIZE, CELLS)]


def _state(t):
    X, Y, Z = np.meshgrid(*_centres(), indexing="ij")
    return np.array(field(X, Y, Z, t))


def _collection(grid, data):
    return pde.FieldCollection([pde.ScalarField(grid, data[0]), pde.VectorField(grid, data[1:])])


def write_state_file(path):
    scene = builtin_scene("paper-box").replace(box=Box(size=SIZE), grid=Grid(cells=CELLS))
    grid = pde.CartesianGrid([(0.0, s) for s in SIZE], list(CELLS))
    storage = open_output(path, scene_to_toml(scene))
    for k, t in enumerate(TIMES):
        fc = _collection(grid, _state(t))
        if k == 0:
            storage.start_writing(fc)
        storage.append(fc, t)
    storage.end_writing()
    storage.close()
    return path


def write_plane_file(path):
    scene = builtin_scene("paper-box").replace(box=Box(size=SIZE), grid=Grid(cells=CELLS))
    grid = pde.CartesianGrid([(0.0, s) for s in SIZE], list(CELLS))
    dz = SIZE[2] / CELLS[2]
    planes = plane_output(grid, [(2, 1, 1.5 * dz), (2, 3, 3.5 * dz)])
    storage = open_output(path, scene_to_toml(scene), planes=planes)
    for k, t in enumerate(TIMES):
        fc = planes.transformation(_collection(grid, _state(t)), t)
        if k == 0:
            storage.start_writing(fc)
        storage.append(fc, t)
    storage.end_writing()
    storage.close()
    return path


def _cell_centres(points, cells):
    return points[cells].mean(axis=1)


def _check(times, centres, eps, v):
    """``eps`` (nt, N), ``v`` (nt, N, 3) at the cell ``centres`` (N, 3) equal ``field``."""
    np.testing.assert_allclose(times, TIMES, rtol=0, atol=1e-15)
    for k, t in enumerate(times):
        ref = np.array(field(*centres.T, t))
        np.testing.assert_allclose(eps[k], ref[0], rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(v[k], ref[1:].T, rtol=1e-12, atol=1e-14)


def _read_meshio(path):
    with meshio.xdmf.TimeSeriesReader(str(path)) as reader:
        points, blocks = reader.read_points_cells()
        times, eps, v = [], [], []
        for k in range(reader.num_steps):
            t, _, cell_data = reader.read_data(k)
            times.append(t)
            eps.append(cell_data["eps"][0])
            v.append(cell_data["v"][0])
    return points, blocks, np.array(times), np.array(eps), np.array(v)


def test_meshio_reads_the_3d_sidecar_with_equal_values(tmp_path):
    out = write_state_file(tmp_path / "run.h5")
    assert xdmf_path(out).is_file()
    points, blocks, times, eps, v = _read_meshio(xdmf_path(out))
    assert blocks[0].type == "hexahedron" and len(blocks[0].data) == np.prod(CELLS)
    centres = _cell_centres(points, blocks[0].data)
    _check(times, centres, eps, v)
    # each hexahedron is the cell it says: corners at its centre +- half a cell
    half = np.array(SIZE) / np.array(CELLS) / 2
    np.testing.assert_allclose(np.abs(points[blocks[0].data] - centres[:, None, :]),
                               np.broadcast_to(half, (len(centres), 8, 3)), rtol=1e-12)
    # py-pde still opens it, and the views hold no copy of the field data
    st = pde.FileStorage(str(out), write_mode="readonly")
    np.testing.assert_array_equal(st[-1][0].data, _state(0.5)[0])
    st.close()
    with h5py.File(out) as f:
        assert all(f[f"xdmf/eps/{k:06d}"].is_virtual for k in range(3))


def test_meshio_reads_the_plane_sidecar_with_equal_values(tmp_path):
    out = write_plane_file(tmp_path / "planes.h5")
    points, blocks, times, eps, v = _read_meshio(xdmf_path(out))
    assert blocks[0].type == "quad" and len(blocks[0].data) == 2 * CELLS[0] * CELLS[1]
    centres = _cell_centres(points, blocks[0].data)
    dz = SIZE[2] / CELLS[2]
    assert sorted(set(np.round(centres[:, 2] / dz, 9))) == [1.5, 3.5]
    _check(times, centres, eps, v)


def test_export_writes_the_sidecar_of_a_file_without_one(tmp_path, capsys):
    new = write_state_file(tmp_path / "new.h5")
    old = tmp_path / "old.h5"
    with h5py.File(new) as src, h5py.File(old, "w") as dst:  # a file as written before
        for name in ("times", "data"):
            src.copy(src[name], dst, name)
        for key, value in src.attrs.items():
            dst.attrs[key] = value
    assert main(["export", str(old), "--xdmf"]) == 0
    assert capsys.readouterr().out.strip() == str(xdmf_path(old))
    points, blocks, times, eps, v = _read_meshio(xdmf_path(old))
    _check(times, _cell_centres(points, blocks[0].data), eps, v)
    assert main(["export", str(old)]) == 2  # nothing asked for


def _pvpython():
    return shutil.which("pvpython")


@pytest.mark.skipif(_pvpython() is None,
                    reason="pvpython (Debian/Ubuntu package paraview) is not installed")
@pytest.mark.parametrize("writer", [write_state_file, write_plane_file])
def test_paraview_reads_the_sidecar_with_equal_values(writer, tmp_path):
    out = writer(tmp_path / "run.h5")
    dump = tmp_path / "dump.json"
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    proc = subprocess.run([_pvpython(), str(SCRIPT), str(xdmf_path(out)), "--dump", str(dump)],
                          capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    d = json.loads(dump.read_text())
    _check(np.array(d["times"]), np.array(d["centres"]), np.array(d["eps"]), np.array(d["v"]))


def _xvfb_run(cmd, env):
    """Run ``cmd`` with an X server of its own (Xvfb on a free display, waited for until
    its socket exists: ``xvfb-run -a`` raced its own server here, 2 runs in 5)."""
    n = next(k for k in range(150, 400) if not Path(f"/tmp/.X{k}-lock").exists())
    xvfb = subprocess.Popen(["Xvfb", f":{n}", "-screen", "0", "1280x1024x24", "-nolisten", "tcp"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 30
        while not Path(f"/tmp/.X11-unix/X{n}").exists():
            assert time.monotonic() < deadline and xvfb.poll() is None, "Xvfb did not start"
            time.sleep(0.1)
        return subprocess.run(cmd, capture_output=True, text=True, timeout=300,
                              env={**env, "DISPLAY": f":{n}"})
    finally:
        xvfb.terminate()
        xvfb.wait()


@pytest.mark.skipif(_pvpython() is None or shutil.which("Xvfb") is None,
                    reason="pvpython and Xvfb (packages paraview, xvfb) are not installed")
def test_paraview_screenshot(tmp_path):
    out = write_state_file(tmp_path / "run.h5")
    png = tmp_path / "shot.png"
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    for _ in range(3):  # a loaded machine: the new server may refuse its first client
        proc = _xvfb_run([_pvpython(), str(SCRIPT), str(xdmf_path(out)), str(png)], env)
        if "bad X server connection" not in proc.stderr:
            break
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("planes", [None, '[{axis = "y", index = 3}, {axis = "y", at = 0.2}]'])
def test_a_run_gets_a_sidecar_that_equals_its_stored_states(planes, tmp_path):
    from pde_powder.io import read_output, read_planes
    from pde_powder.scene import load_scene
    from pde_powder.simulation import Simulation

    extra = [] if planes is None else [f"diagnostics.planes={planes}"]
    scene = load_scene("paper-box", ["grid.cells=[3,16,5]", "run.save_every=0.01",
                                     "run.t_end=0.02", "run.adaptive=false", "run.dt=0.0025",
                                     *extra])
    out = tmp_path / "run.h5"
    Simulation(scene, out, progress=False).run()
    points, blocks, times, eps, v = _read_meshio(xdmf_path(out))
    centres = _cell_centres(points, blocks[0].data)
    if planes is None:
        st = read_output(out)
        data = np.asarray(st.data)
        np.testing.assert_array_equal(times, np.asarray(st.times))
        st.close()
        np.testing.assert_array_equal(eps, data[:, 0].reshape(len(times), -1))
        np.testing.assert_array_equal(v, data[:, 1:].reshape(len(times), 3, -1).transpose(0, 2, 1))
        # cell (i, j, k) of the C order sits at its centre
        size = scene.box.size
        i, j, k = np.unravel_index(np.arange(len(centres)), scene.grid.cells)
        np.testing.assert_allclose(centres, np.stack([(i + 0.5) * size[0] / 3,
                                                      (j + 0.5) * size[1] / 16,
                                                      (k + 0.5) * size[2] / 5], axis=1))
    else:
        pd = read_planes(out)
        np.testing.assert_array_equal(times, pd.times)
        np.testing.assert_array_equal(eps, np.concatenate(
            [p.eps.reshape(len(times), -1) for p in pd.planes], axis=1))
        assert sorted(set(np.round(centres[:, 1], 12))) == sorted(
            round(p.coordinate, 12) for p in pd.planes)
