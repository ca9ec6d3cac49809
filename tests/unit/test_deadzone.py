"""The floor-anchored dead zone and the penetration length on constructed fields whose
answers are known by construction (cell counts, exact exponentials)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pde_powder.viz.deadzone import dead_zone_of_speed, floor_region
from pde_powder.viz.penetration import (
    ONE_OVER_E,
    mean_abs_vx,
    penetration_length,
    wall_penetration,
)
from pde_powder.viz.rundata import RunData
from pde_powder.scene import builtin_scene

V0 = 0.13  # m/s
# 3 x 20 x 10 cells of 1 cm
SIZE, CELLS = (0.03, 0.20, 0.10), (3, 20, 10)
DZ = 0.01  # cell height (m)


def centres(n: int, length: float) -> np.ndarray:
    return (np.arange(n) + 0.5) * length / n


def triangle_field():
    """|v| (m/s): low (0.02 v0) in a triangle of cells rising from the floor, 0.2 v0 elsewhere.

    Plane x0: column j holds K_j = max(0, 6 - |j - 9.5| + 0.5) low cells from the floor
    (6 at j = 9, 10 down to 1 at j = 4, 15): apex 6 cells = 6 cm, floor row 12 cells wide,
    top row 2. Plus a cell (j = 11, k = 6) that touches the triangle only at a corner
    (k = 5 at j = 10) and a floating blob at the top: neither is part of the region.
    Plane x1: the same shape, apex 3 cells (K_j = max(0, 3 - |j - 9.5| + 0.5)).
    Plane x2: everything moves."""
    speed = np.full(CELLS, 0.2 * V0)
    j = np.arange(CELLS[1])
    for i, apex in ((0, 6), (1, 3)):
        K = np.maximum(0, apex - np.abs(j - 9.5) + 0.5).astype(int)
        for jj, kk in zip(j, K):
            speed[i, jj, :kk] = 0.02 * V0
    speed[0, 11, 6] = 0.02 * V0  # diagonal contact only
    speed[0, 2:5, 8:10] = 0.02 * V0  # floating, reaches the surface
    return speed


def test_known_triangle_has_its_exact_apex_height():
    dz = dead_zone_of_speed(triangle_field(), SIZE, 0.05 * V0)
    np.testing.assert_allclose(dz.height, [0.06, 0.03, 0.0], rtol=0, atol=1e-15)
    # 4-connectivity: with diagonal contacts the corner cell would give 7 cm
    assert not dz.region[0, 11, 6] and dz.mask[0, 11, 6]
    assert not dz.region[0, 2:5, 8:10].any()
    np.testing.assert_array_equal(dz.triangle, [True, True, False])
    np.testing.assert_array_equal(dz.reaches_surface, [False, False, False])
    np.testing.assert_array_equal(dz.touches_y_walls, [False, False, False])
    # widths (m) by rows: 12, 10, 8, 6, 4, 2 cells of 1 cm in plane 0
    np.testing.assert_allclose(dz.width[0, :6], [0.12, 0.10, 0.08, 0.06, 0.04, 0.02], atol=1e-15)
    assert np.all(dz.width[0, 6:] == 0)
    assert dz.column_height[0, 9] == pytest.approx(0.06) and dz.column_height[0, 4] == pytest.approx(0.01)
    assert dz.column_height[0, 3] == 0.0
    np.testing.assert_allclose(dz.x, centres(3, SIZE[0]), atol=1e-15)


def test_still_box_is_full_height_without_a_triangle():
    dz = dead_zone_of_speed(np.zeros(CELLS), SIZE, 0.05 * V0)
    np.testing.assert_allclose(dz.height, SIZE[2], rtol=1e-15)
    assert dz.region.all() and dz.reaches_surface.all() and dz.touches_y_walls.all()
    assert not dz.triangle.any()


def test_box_moving_everywhere_has_no_dead_zone():
    dz = dead_zone_of_speed(np.full(CELLS, V0), SIZE, 0.05 * V0)
    assert np.all(dz.height == 0) and not dz.mask.any() and not dz.region.any()
    assert not (dz.triangle.any() or dz.reaches_surface.any() or dz.touches_y_walls.any())


def test_height_is_proportional_to_the_threshold_for_a_linear_speed():
    """|v| = v0 z / H: the low cells are those with centre below f H, a layer of height f H
    (to half a cell) over the whole length; it is not a triangle."""
    nz, H = 40, 0.05
    size = (0.02, 0.10, H)
    z = centres(nz, H)
    speed = np.broadcast_to(V0 * z / H, (2, 10, nz)).copy()
    fs = np.linspace(0.05, 0.95, 19)
    heights = []
    for f in fs:
        dz = dead_zone_of_speed(speed, size, f * V0)
        assert np.all(np.abs(dz.height - f * H) <= 0.5 * H / nz + 1e-15), f
        assert not dz.triangle.any() and not dz.reaches_surface.any() and dz.touches_y_walls.all()
        heights.append(dz.height[0])
    slope = np.polyfit(fs, heights, 1)[0]
    assert slope == pytest.approx(H, rel=0.01)


def test_x_planes_are_labelled_separately():
    low = np.zeros((2, 4, 3), dtype=bool)
    low[0, 1, :] = True  # a column from the floor to the top in plane 0
    low[1, 1, 1:] = True  # the same cells above the floor in plane 1: not anchored there
    region = floor_region(low)
    assert region[0].sum() == 3 and not region[1].any()
    with pytest.raises(ValueError):
        floor_region(low[0])


# --------------------------------------------------------------------------- penetration


def test_penetration_length_of_an_exponential_is_exact():
    ell, U = 0.0123, V0
    d = centres(30, 0.1)
    assert penetration_length(U * np.exp(-d / ell), d, U) == pytest.approx(ell, rel=1e-12)
    # another level: fraction f at ell * ln(1/f)
    assert penetration_length(U * np.exp(-d / ell), d, U, 0.05) == pytest.approx(
        ell * math.log(20.0), rel=1e-12)


def test_penetration_length_edge_cases():
    d = np.array([0.01, 0.02, 0.03])
    assert penetration_length(np.full(3, 0.9), d, 1.0) == math.inf
    # below the level at the first centre: between the wall (d = 0, U) and d = 1 cm
    ell = penetration_length(np.array([0.1, 0.0, 0.0]), d, 1.0)
    assert ell == pytest.approx(0.01 * math.log(1.0 / ONE_OVER_E) / math.log(10.0), rel=1e-12)
    # a zero sample: linear interpolation between 0.5 at 1 cm and 0 at 2 cm
    ell = penetration_length(np.array([0.5, 0.0, 0.0]), d, 1.0)
    assert ell == pytest.approx(0.01 + 0.01 * (0.5 - ONE_OVER_E) / 0.5, rel=1e-12)
    with pytest.raises(ValueError):
        penetration_length(np.ones(3), d, 0.0)
    with pytest.raises(ValueError):
        penetration_length(np.ones(3), d[::-1], 1.0)


def test_wall_penetration_per_wall_and_height_from_stored_states():
    """v_x = s(t) U [exp(-y / l_lo) - exp(-(L - y) / l_hi(z))] with s = +-1 alternating in
    time; l_hi grows with z. Each exponential is below 2e-6 of U in the other half, so
    the time average of |v_x| is the exponential of the near wall to 1e-6 relative."""
    W, L, H = 0.03, 0.2, 0.04
    nx, ny, nz = 3, 200, 4
    x, y, z = centres(nx, W), centres(ny, L), centres(nz, H)
    l_lo = 0.006
    l_hi = 0.004 + 0.1 * z  # 0.0045 .. 0.0075 m
    Y = y[None, :, None]
    prof = np.exp(-Y / l_lo) - np.exp(-(L - Y) / l_hi[None, None, :])
    prof = np.broadcast_to(prof, (nx, ny, nz))
    times = np.array([0.0, 0.5, 1.0, 1.5])
    v = np.zeros((4, 3, nx, ny, nz))
    for k, s in enumerate((1.0, -1.0, 1.0, -1.0)):
        v[k, 0] = s * V0 * prof
    run = RunData(times=times, eps=np.full((4, nx, ny, nz), 0.55), v=v, x=x, y=y, z=z,
                  size=(W, L, H), v0=V0, period=1.0, scene=builtin_scene("paper-box"))
    mean = mean_abs_vx(run, range(4))
    np.testing.assert_allclose(mean, V0 * np.abs(prof), rtol=1e-14)
    out = wall_penetration(mean, y, z, run.size, z, {"y_lo": V0, "y_hi": V0}, x_coords=x)
    for h, lh in zip(z, l_hi):
        assert out["y_lo"][float(h)] == pytest.approx(l_lo, rel=1e-5)
        assert out["y_hi"][float(h)] == pytest.approx(lh, rel=1e-5)
    with pytest.raises(ValueError):
        wall_penetration(mean, y, z, run.size, z, {"x_lo": V0})
