"""Integration tests of pde_powder.viz: plane interpolation, time selection,
dead-zone detection and the figure driver, on synthetic stored runs."""

from __future__ import annotations

import csv
import re

import numpy as np
import pde
import pytest

from pde_powder.io import open_output
from pde_powder.scene import Box, Grid, builtin_scene, scene_to_toml
from pde_powder.viz import (
    CSV_FILE,
    FIGURE_FILES,
    RunData,
    dead_zone,
    dead_zone_csv,
    fig_velocity_profiles,
    interp_plane,
    load_run,
    make_all_figures,
    select_time,
)

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
V0, T = 0.13, 1.76  # paper-box wall speed (m/s) and period (s)


def centres(n: int, length: float) -> np.ndarray:
    """Cell centres (m) of n equal cells on [0, length] (m), computed independently of py-pde."""
    return (np.arange(n) + 0.5) * length / n


def make_scene(size, cells):
    return builtin_scene("paper-box").replace(box=Box(size=tuple(size)), grid=Grid(cells=tuple(cells)))


def write_run(path, size, cells, times, state):
    """Write a FileStorage file with states ``state(k, t) -> (4, nx, ny, nz)`` at ``times``."""
    grid = pde.CartesianGrid([(0.0, s) for s in size], list(cells))
    storage = open_output(path, scene_to_toml(make_scene(size, cells)))
    for k, t in enumerate(times):
        data = state(k, t)
        fc = pde.FieldCollection([pde.ScalarField(grid, data[0]), pde.VectorField(grid, data[1:])])
        if k == 0:
            storage.start_writing(fc)
        storage.append(fc, t)
    storage.end_writing()
    storage.close()
    return path


def run_in_memory(times, v, size, eps=None):
    """A RunData built directly from arrays (SI)."""
    nx, ny, nz = v.shape[-3:]
    scene = make_scene(size, (nx, ny, nz))
    eps = np.full((len(times), nx, ny, nz), 0.55) if eps is None else eps
    return RunData(times=np.asarray(times, float), eps=eps, v=v,
                   x=centres(nx, size[0]), y=centres(ny, size[1]), z=centres(nz, size[2]),
                   size=tuple(size), v0=V0, period=T, scene=scene)


# --------------------------------------------------------------------------- interp_plane


def test_interp_plane_reproduces_linear_field():
    size, cells = (0.0279, 0.2236, 0.0508), (7, 9, 5)
    x, y, z = (centres(n, s) for n, s in zip(cells, size))
    a, b = 1.5, np.array([20.0, -7.0, 31.0])  # f = a + b . r (dimensionless, r in m)

    def f(X, Y, Z):
        return a + b[0] * X + b[1] * Y + b[2] * Z

    field = f(*np.meshgrid(x, y, z, indexing="ij"))
    coords = (x, y, z)
    for axis in range(3):
        c, length = coords[axis], size[axis]
        # interior, exactly at a centre, and the two walls (half a cell beyond the outer centres)
        for value in (0.37 * length, c[2], 0.0, length, 0.5 * (c[-1] + length)):
            rest = [coords[k] for k in range(3) if k != axis]
            P, Q = np.meshgrid(*rest, indexing="ij")
            args = [P, Q]
            args.insert(axis, np.full_like(P, value))
            expected = f(*args)
            got = interp_plane(field, c, axis, value)
            assert got.shape == expected.shape
            np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
            # the (x, y, z) tuple form and leading component axes give the same
            np.testing.assert_allclose(interp_plane(field, coords, axis, value), expected, rtol=0, atol=1e-12)
            stacked = interp_plane(np.stack([field, -2.0 * field]), coords, axis, value)
            np.testing.assert_allclose(stacked[1], -2.0 * expected, rtol=0, atol=1e-12)
    with pytest.raises(ValueError):
        interp_plane(field, coords, 2, size[2] * 1.2)


# --------------------------------------------------------------------------- select_time


def test_select_time_picks_nearest_stored_time(tmp_path):
    times = [0.0, 0.4, 0.84, 1.28]
    path = write_run(tmp_path / "t.h5", (0.03, 0.04, 0.02), (3, 4, 2), times,
                     lambda k, t: np.full((4, 3, 4, 2), 0.5 + k))
    run = load_run(path)
    np.testing.assert_allclose(run.times, times)
    assert select_time(run) == 3
    assert select_time(run, 0.5) == 1  # 0.1 from 0.4, 0.34 from 0.84
    assert select_time(run, 0.7) == 2  # 0.14 from 0.84, 0.3 from 0.4
    assert select_time(run, 0.84) == 2
    assert select_time(run, -3.0) == 0
    assert select_time(run, 99.0) == 3
    # the stored state of that index is the one read
    assert np.all(run.eps[select_time(run, 0.45)] == 1.5)


# --------------------------------------------------------------------------- dead zone

# 6 x 16 x 8 cells of 1 cm: W, L, H = 6, 16, 8 cm
DZ_SIZE, DZ_CELLS = (0.06, 0.16, 0.08), (6, 16, 8)
DZ_TIMES = [0.0, 0.4, 0.84, 1.28, 1.72, 2.16, 2.6]  # the last period T = 1.76 s is 0.84 .. 2.6 s
APEX_CM = [1.2, 2.7, 4.1, 4.1, 2.7, 1.2]  # triangle apex height per x column (cm)
# By hand: the y centres nearest the apex (7.5, 8.5 cm) see z_top = 0.9375 * apex
# = 1.125, 2.53, 3.84 cm, so the dead cells there are those with centres 0.5 (1 cell),
# 0.5..2.5 (3 cells), 0.5..3.5 cm (4 cells): top faces 1, 3, 4 cm.
EXPECTED_H_CM = [1.0, 3.0, 4.0, 4.0, 3.0, 1.0]


def dead_geometry():
    """Dead cells (nx, ny, nz): the triangle z < apex(x) (1 - |y - L/2| / (L/2)) plus dead
    cells not connected to the floor (they must not raise h)."""
    xc, yc, zc = (centres(n, s) * 100 for n, s in zip(DZ_CELLS, DZ_SIZE))  # cm
    apex = np.asarray(APEX_CM)[:, None, None]
    z_top = apex * (1.0 - np.abs(yc[None, :, None] - 8.0) / 8.0)
    mask = zc[None, None, :] < z_top
    mask[0, 2:6, 6:8] = True  # floating blob at the top, over live gaps
    mask[2, 7, 5] = True  # above a 4-cell dead column, after a live gap
    mask[5, 8, 2] = True  # above a 1-cell dead column, after a live gap
    return mask


def dead_state(mask):
    """|v| per stored index k: dead cells v0 before the last period (k < 2), 0.04 v0 at k = 3,
    else 0; live cells v0 only at k = 4, 0.06 v0 at k = 5, else 0 (also at the last time)."""
    dead_speed = {0: V0, 1: V0, 3: 0.04 * V0}
    live_speed = {4: V0, 5: 0.06 * V0}
    directions = [(1.0, 0.0, 0.0), (0.6, 0.0, 0.8), (0.0, 1.0, 0.0), (0.0, 0.6, -0.8)]

    def state(k, t):
        speed = np.where(mask, dead_speed.get(k, 0.0), live_speed.get(k, 0.0))
        u = np.asarray(directions[k % len(directions)])
        data = np.empty((4,) + mask.shape)
        data[0] = 0.55
        data[1:] = u[:, None, None, None] * speed
        return data

    return state


def test_dead_zone_on_prescribed_triangle(tmp_path):
    mask = dead_geometry()
    path = write_run(tmp_path / "dz.h5", DZ_SIZE, DZ_CELLS, DZ_TIMES, dead_state(mask))
    run = load_run(path)
    assert run.period == pytest.approx(T) and run.v0 == pytest.approx(V0)

    dz = dead_zone(run)
    np.testing.assert_array_equal(dz.mask, mask)
    np.testing.assert_allclose(dz.x * 100, [0.5, 1.5, 2.5, 3.5, 4.5, 5.5], atol=1e-12)
    np.testing.assert_allclose(dz.height * 100, EXPECTED_H_CM, atol=1e-12)
    assert dz.threshold == pytest.approx(0.05 * V0)
    assert dz.window == pytest.approx((0.84, 2.6))
    # columns: the floating cells do not count
    assert dz.column_height[0, 2] == 0.0  # y = 2.5 cm: z_top = 0.375 cm, the floor cell is live
    assert dz.column_height[0, 3] == pytest.approx(0.01)  # y = 3.5 cm: z_top = 0.525 cm
    assert dz.column_height[2, 7] == pytest.approx(0.04)
    assert dz.column_height[5, 8] == pytest.approx(0.01)
    # the planes rise from the floor and narrow upwards; the 1-cell apex at x = 0.5, 5.5 cm
    # is too low to call a triangle
    np.testing.assert_array_equal(dz.triangle, [False, True, True, True, True, False])
    assert not dz.reaches_surface.any() and not dz.touches_y_walls.any()

    # a shorter window (2.16, 2.6 s): live cells reach 0.06 v0, still above 0.05 v0 ...
    short = dead_zone(run, window=0.5)
    assert short.window == pytest.approx((2.16, 2.6))
    np.testing.assert_array_equal(short.mask, mask)
    # ... but below 0.1 v0: then every cell is dead and h = H everywhere
    everything = dead_zone(run, threshold_fraction=0.1, window=0.5)
    assert everything.mask.all()
    np.testing.assert_allclose(everything.height, 0.08, atol=1e-12)
    assert everything.reaches_surface.all() and not everything.triangle.any()

    # CSV: a comment header with threshold and window, then x_cm,height_cm
    csv_path = dead_zone_csv(dz, tmp_path / "out" / "dead_zone.csv")
    lines = csv_path.read_text().splitlines()
    assert lines[0].startswith("#")
    thr = float(re.search(r"threshold = ([0-9.eE+-]+) m/s", lines[0]).group(1))
    t0, t1 = map(float, re.search(r"window = ([0-9.eE+-]+) s to ([0-9.eE+-]+) s", lines[0]).groups())
    assert thr == pytest.approx(0.0065) and (t0, t1) == pytest.approx((0.84, 2.6))
    rows = list(csv.reader(lines[1:]))
    assert rows[0] == ["x_cm", "height_cm", "reaches_surface", "triangle"]
    values = np.array(rows[1:], dtype=float)
    np.testing.assert_allclose(values[:, 0], [0.5, 1.5, 2.5, 3.5, 4.5, 5.5], atol=1e-9)
    np.testing.assert_allclose(values[:, 1], EXPECTED_H_CM, atol=1e-9)
    np.testing.assert_array_equal(values[:, 2], 0)
    np.testing.assert_array_equal(values[:, 3], [0, 1, 1, 1, 1, 0])


def test_dead_zone_uses_whole_run_when_shorter_than_period(tmp_path):
    mask = dead_geometry()
    path = write_run(tmp_path / "short.h5", DZ_SIZE, DZ_CELLS, DZ_TIMES[:3], dead_state(mask))
    dz = dead_zone(load_run(path))
    assert dz.window == pytest.approx((0.0, 0.84))
    # the dead cells moved at v0 at t = 0 and 0.4 s, the live cells never moved: those are dead
    np.testing.assert_array_equal(dz.mask, ~mask)


# --------------------------------------------------------------------------- figures


def test_velocity_profiles_are_in_cm_per_s_at_the_asked_height():
    size, cells = (0.0279, 0.2236, 0.03), (5, 12, 6)
    x, y, z = (centres(n, s) for n, s in zip(cells, size))
    X, Y, Z = np.meshgrid(x, y, z, indexing="ij")
    v = np.zeros((1, 3, *cells))
    v[0, 0] = 0.1 - 0.9 * Y + 4.0 * Z + 2.0 * X  # linear in x, y, z (m/s)
    run = run_in_memory([0.0], v, size)
    import matplotlib.pyplot as plt

    fig = fig_velocity_profiles(run, 0, "x", heights=[0.0123])
    (line,) = fig.axes[0].get_lines()[:1]
    expected = 100 * (0.1 - 0.9 * y + 4.0 * 0.0123 + 2.0 * size[0] / 2)
    np.testing.assert_allclose(line.get_xdata(), 100 * y, atol=1e-12)
    np.testing.assert_allclose(line.get_ydata(), expected, atol=1e-10)
    plt.close(fig)
    # the default heights 0.5 .. 4.5 cm are clipped to the box (H = 3 cm): 0.5, 1.5, 2.5 cm
    fig = fig_velocity_profiles(run, 0, "speed")
    labels = [ln.get_label() for ln in fig.axes[0].get_lines() if not ln.get_label().startswith("_")]
    assert labels == ["z = 0.5 cm", "z = 1.5 cm", "z = 2.5 cm"]
    assert "(cm/s)" in fig.axes[0].get_ylabel() and "(cm)" in fig.axes[0].get_xlabel()
    plt.close(fig)


def test_make_all_figures_writes_every_file(tmp_path):
    size, cells = (0.0279, 0.2236, 0.0508), (6, 16, 8)
    x, y, z = (centres(n, s) for n, s in zip(cells, size))
    X, Y, Z = np.meshgrid(x, y, z, indexing="ij")
    bump = np.sin(np.pi * X / size[0]) * (Z / size[2])

    def state(k, t):
        s = 1.0 if (t % T) < T / 2 else -1.0
        data = np.empty((4, *cells))
        data[0] = 0.55 + 0.01 * bump * np.cos(2 * np.pi * Y / size[1])
        data[1] = s * V0 * (1 - 2 * Y / size[1]) * bump
        data[2] = 0.2 * V0 * np.sin(np.pi * Y / size[1]) * bump
        data[3] = 0.05 * V0 * np.sin(2 * np.pi * Y / size[1]) * bump
        return data

    path = write_run(tmp_path / "run.h5", size, cells, np.linspace(0.0, T, 5), state)
    out = tmp_path / "figs"
    paths = make_all_figures(path, out, time=1.0)
    expected = [out / name for name in FIGURE_FILES] + [out / CSV_FILE]
    assert paths == expected
    assert len(FIGURE_FILES) == 10
    for p in expected[:-1]:
        data = p.read_bytes()
        assert len(data) > len(PNG_SIGNATURE) and data.startswith(PNG_SIGNATURE), p.name
    lines = (out / CSV_FILE).read_text().splitlines()
    assert lines[0].startswith("#") and lines[1] == "x_cm,height_cm,reaches_surface,triangle"
    assert len(lines) == 2 + cells[0]
    import matplotlib.pyplot as plt

    assert plt.get_fignums() == []  # every figure was closed
