"""Probes: trilinear interpolation of cell-centred fields (against scipy) and the checks of
``diagnostics.probes``."""

import numpy as np
import pytest
from scipy.interpolate import RegularGridInterpolator

from pde_powder.diagnostics.probes import interpolate
from pde_powder.scene import SceneError, load_scene, scene_from_toml, scene_to_toml

SIZE, CELLS = (0.03, 0.2, 0.05), (3, 7, 4)


def _centres(size=SIZE, cells=CELLS):
    return [(np.arange(n) + 0.5) * s / n for s, n in zip(size, cells)]


def test_interpolation_equals_scipy_inside_and_clamped_at_the_walls():
    rng = np.random.default_rng(3)
    data = rng.normal(size=(4, *CELLS))
    centres = _centres()
    for point in rng.uniform(0, 1, size=(50, 3)) * np.array(SIZE):
        clamped = [min(max(c, cc[0]), cc[-1]) for c, cc in zip(point, centres)]
        ref = [RegularGridInterpolator(centres, data[r])(clamped)[0] for r in range(4)]
        np.testing.assert_allclose(interpolate(data, point, SIZE), ref, rtol=1e-12, atol=1e-14)
    # at a cell centre: the cell's value
    np.testing.assert_allclose(interpolate(data, [c[1] for c in centres], SIZE),
                               data[:, 1, 1, 1], rtol=1e-14)


def test_interpolation_wraps_on_a_periodic_axis():
    rng = np.random.default_rng(4)
    data = rng.normal(size=(1, *CELLS))
    centres = _centres()
    dx = SIZE[0] / CELLS[0]
    # the field extended by one cell on each side along x, as the periodic axis has it
    ext = np.concatenate([data[:, -1:], data, data[:, :1]], axis=1)
    xs = np.concatenate([[centres[0][0] - dx], centres[0], [centres[0][-1] + dx]])
    ref = RegularGridInterpolator([xs, centres[1], centres[2]], ext[0])
    for x in (0.0, 0.2 * dx, SIZE[0] - 0.1 * dx, SIZE[0]):
        point = [x, 0.1, 0.02]
        got = interpolate(data, point, SIZE, periodic=(True, False, False))
        assert got[0] == pytest.approx(ref(point)[0], rel=1e-12)


def test_one_cell_axis_has_the_cell_value():
    data = np.arange(1 * 1 * 5 * 1, dtype=float).reshape(1, 1, 5, 1)
    assert interpolate(data, [0.3, 0.5, 0.9], (1.0, 1.0, 1.0))[0] == pytest.approx(
        np.interp(0.5, (np.arange(5) + 0.5) / 5, data[0, 0, :, 0]))


def _scene(probes):
    return load_scene("paper-box", [f"diagnostics.probes={probes}"])


def test_probes_round_trip_and_are_left_out_when_empty():
    s = _scene('[{name = "top", at = [0.01, 0.1, 0.05]}, {name = "b", at = [0, 0, 0]}]')
    assert [(p.name, p.at) for p in s.diagnostics.probes] == [
        ("top", (0.01, 0.1, 0.05)), ("b", (0.0, 0.0, 0.0))]
    assert scene_from_toml(scene_to_toml(s)) == s
    assert "probes" not in scene_to_toml(load_scene("paper-box"))


@pytest.mark.parametrize("probes, match", [
    ('[{name = "a", at = [0.01, 0.3, 0.01]}]',
     r"diagnostics\.probes\[0\]\.at = \[0\.01, 0\.3, 0\.01\] m is outside the box: y = 0\.3 m "
     r"must be in \[0, 0\.2236\] m"),
    ('[{name = "a", at = [0.01, 0.1, 0.01]}, {name = "b", at = [-0.001, 0.1, 0.01]}]',
     r"diagnostics\.probes\[1\]\.at .* x = -0\.001 m must be in \[0, 0\.0279\] m"),
    ('[{name = "a", at = [nan, 0.1, 0.01]}]', r"diagnostics\.probes\[0\]\.at .* x = nan"),
    ('[{name = "a", at = [0.01, 0.1]}]', r"diagnostics\.probes\[0\]\.at = .* three numbers"),
    ('[{name = "a", at = [0.01, 0.1, 0.01]}, {name = "a", at = [0.02, 0.1, 0.01]}]',
     r"diagnostics\.probes\[1\]\.name = 'a' is also diagnostics\.probes\[0\]\.name"),
    ('[{name = "", at = [0.01, 0.1, 0.01]}]', r"diagnostics\.probes\[0\]\.name"),
    ('[{at = [0.01, 0.1, 0.01]}]', r"diagnostics\.probes\[0\]\.name"),
    ('[{name = "a", at = [0.01, 0.1, 0.01], radius = 1}]', r"radius"),
    ('"top"', r"diagnostics\.probes = 'top' must be a list"),
])
def test_bad_probes_name_the_entry(probes, match):
    with pytest.raises(SceneError, match=match):
        _scene(probes)
