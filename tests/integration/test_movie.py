"""``pde-powder movie``: one frame per stored state, fixed colour scale, extremes where
the field has them."""

import imageio.v3 as iio
import imageio_ffmpeg
import matplotlib
import numpy as np
import pde
import pytest

from pde_powder.cli import main
from pde_powder.io import open_output
from pde_powder.scene import Box, Grid, builtin_scene, scene_to_toml
from pde_powder.viz.movie import parse_plane, plane_frames

SIZE, CELLS = (0.04, 0.04, 0.02), (8, 8, 4)
TIMES = (0.0, 0.1, 0.2, 0.3, 0.4)


def write_file(path):
    """v_x = 0 except a hot cell (+1 m/s) at x low, y high and a cold cell (-1 m/s) at x
    high, y low, in the cell layer z index 2; eps uniform."""
    scene = builtin_scene("paper-box").replace(box=Box(size=SIZE), grid=Grid(cells=CELLS))
    grid = pde.CartesianGrid([(0.0, s) for s in SIZE], list(CELLS))
    storage = open_output(path, scene_to_toml(scene))
    for k, t in enumerate(TIMES):
        data = np.zeros((4, *CELLS))
        data[0] = 0.55
        data[1, 1, 6, 2] = 1.0
        data[1, 6, 1, 2] = -1.0
        data[1, 3, 3, 0] = 5.0  # another layer: must not enter the colour scale
        fc = pde.FieldCollection([pde.ScalarField(grid, data[0]), pde.VectorField(grid, data[1:])])
        if k == 0:
            storage.start_writing(fc)
        storage.append(fc, t)
    storage.end_writing()
    storage.close()
    return path


def test_parse_plane():
    assert parse_plane("z=2.92cm") == (2, pytest.approx(0.0292))
    assert parse_plane("y = 10 mm") == (1, pytest.approx(0.01))
    assert parse_plane("x=0.1") == (0, 0.1)


def test_plane_frames_pick_the_layer(tmp_path):
    path = write_file(tmp_path / "run.h5")
    times, frames, axes, faces, where = plane_frames(path, "vx", "z=1.2cm")  # layer 2
    assert frames.shape == (5, 8, 8) and axes == ["x", "y"] and "cell 2" in where
    assert frames.max() == 1.0 and frames.min() == -1.0


def _colour_distance(frame, rgb):
    return np.abs(frame[..., :3].astype(float) - np.asarray(rgb) * 255).sum(axis=-1)


@pytest.mark.parametrize("suffix", [".mp4", ".gif"])
def test_movie_frames_and_extremes(tmp_path, capsys, suffix):
    path = write_file(tmp_path / "run.h5")
    out = tmp_path / f"m{suffix}"
    assert main(["movie", str(path), "--field", "vx", "--plane", "z=1.2cm", "--fps", "5",
                 "--out", str(out)]) == 0
    if suffix == ".mp4":
        reader = imageio_ffmpeg.read_frames(str(out))
        meta = reader.__next__()
        w, h = meta["size"]
        frames = [np.frombuffer(b, dtype=np.uint8).reshape(h, w, 3) for b in reader]
    else:
        frames = list(iio.imiter(out))
    assert len(frames) == len(TIMES)
    cmap = matplotlib.colormaps["viridis"]
    hot = _colour_distance(frames[-1], cmap(1.0)[:3]) < 60  # the colour scale's top
    cold = _colour_distance(frames[-1], cmap(0.0)[:3]) < 60
    # the colour bar has both colours in the same columns: leave those out
    bar = hot.any(axis=0) & cold.any(axis=0)
    hot[:, bar] = cold[:, bar] = False
    assert hot.sum() > 20 and cold.sum() > 20  # a cell each, drawn
    (hr, hc), (cr, cc) = [np.argwhere(m).mean(axis=0) for m in (hot, cold)]
    # the hot cell is at low x (left) and high y (top of the image), the cold one opposite
    assert hc < cc and hr < cr


def test_movie_bad_input(tmp_path, capsys):
    path = write_file(tmp_path / "run.h5")
    assert main(["movie", str(path), "--plane", "z=9cm", "--out", str(tmp_path / "m.gif")]) == 2
    assert "outside the box" in capsys.readouterr().err
    assert main(["movie", str(path), "--plane", "w=1", "--out", str(tmp_path / "m.gif")]) == 2
    assert main(["movie", str(path), "--plane", "z=1cm", "--out", str(tmp_path / "m.avi")]) == 2


def test_plane_file_frames_are_the_nearest_stored_plane(tmp_path):
    from pde_powder.io import plane_output

    scene = builtin_scene("paper-box").replace(box=Box(size=SIZE), grid=Grid(cells=CELLS))
    grid = pde.CartesianGrid([(0.0, s) for s in SIZE], list(CELLS))
    dz = SIZE[2] / CELLS[2]
    planes = plane_output(grid, [(2, 0, 0.5 * dz), (2, 2, 2.5 * dz)])
    path = tmp_path / "planes.h5"
    storage = open_output(path, scene_to_toml(scene), planes=planes)
    for k, t in enumerate(TIMES):
        data = np.zeros((4, *CELLS))
        data[0] = 0.55
        data[1, :, :, 2] = np.arange(8)[:, None] + t  # v_x grows along x in layer 2
        fc = pde.FieldCollection([pde.ScalarField(grid, data[0]), pde.VectorField(grid, data[1:])])
        fc = planes.transformation(fc, t)
        if k == 0:
            storage.start_writing(fc)
        storage.append(fc, t)
    storage.end_writing()
    storage.close()
    times, frames, axes, faces, where = plane_frames(path, "vx", "z=1.4cm")  # nearest: layer 2
    assert "cell 2" in where and axes == ["x", "y"]
    np.testing.assert_array_equal(frames[-1][:, 0], np.arange(8) + 0.4)
    np.testing.assert_allclose(faces[0], np.linspace(0, SIZE[0], 9), atol=1e-15)
