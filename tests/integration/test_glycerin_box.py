"""The 3D glycerin box end to end from the CLI, and the box's symmetries."""

import json

import numpy as np
import pde
import pytest

from pde_powder.cli import main
from pde_powder.scene import builtin_scene, scene_from_toml

T = 1.76


@pytest.fixture(scope="module")
def glycerin_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("gb") / "glycerin.h5"
    code = main(["run", "glycerin-box", "--set", "grid.cells=[6,24,10]",
                 "--set", f"run.t_end={2.5 * T!r}", "--out", str(out), "--quiet"])
    assert code == 0
    return out


def test_file_is_self_describing(glycerin_run):
    st = pde.FileStorage(str(glycerin_run), write_mode="read_only")
    field = st[len(st) - 1]
    assert isinstance(field, pde.FieldCollection)
    assert [f.label for f in field] == ["eps", "v"]
    W, L, H = builtin_scene("glycerin-box").box.size
    np.testing.assert_allclose(np.array(field.grid.axes_bounds), [(0, W), (0, L), (0, H)])
    assert field.grid.shape == (6, 24, 10)
    scene = scene_from_toml(st.info["scene_toml"])
    assert scene.grid.cells == (6, 24, 10)
    assert "py-pde" in st.info["versions"] and "numba" in st.info["versions"]
    assert st.info["successful"] is True
    assert abs(st.times[-1] - 2.5 * T) < 1e-9


def _half_turn(v):
    """R v(W - x, L - y, z) with R = diag(-1, -1, 1)."""
    w = v[:, ::-1, ::-1, :].copy()
    w[0] *= -1
    w[1] *= -1
    return w


def _mirror(v):
    """M v(W - x, y, z) with M = diag(-1, 1, 1)."""
    w = v[:, ::-1, :, :].copy()
    w[0] *= -1
    return w


def test_half_turn_symmetry_to_round_off(glycerin_run):
    st = pde.FileStorage(str(glycerin_run), write_mode="read_only")
    vmax = 0.0
    for i in range(len(st)):
        v = st[i].data[1:]
        vmax = max(vmax, np.abs(v).max())
        assert np.abs(v - _half_turn(v)).max() < 1e-13
    assert vmax > 0.01  # the flow is not trivially zero


def test_mirror_image_half_a_period_later(glycerin_run):
    """Once periodic: v(x, y, z, t + T/2) = M v(W - x, y, z, t)."""
    st = pde.FileStorage(str(glycerin_run), write_mode="read_only")
    times = np.array(st.times)
    for t in (1.5 * T, 2 * T):
        i = int(np.argmin(abs(times - t)))
        # (a time due at a wall switch stores the state just before it: pair like with like)
        j = int(np.argmin(abs(times - times[i] - T / 2)))
        assert abs(times[j] - times[i] - T / 2) < 1e-9
        v_now, v_later = st[i].data[1:], st[j].data[1:]
        assert np.abs(v_now).max() > 0.005
        assert np.abs(v_later - _mirror(v_now)).max() < 1e-10 * 0.13


def test_closed_box_conserves_mass(glycerin_run):
    st = pde.FileStorage(str(glycerin_run), write_mode="read_only")
    m0 = st[0].data[0].sum()
    for i in range(len(st)):
        assert abs(st[i].data[0].sum() - m0) < 1e-12 * m0


def test_run_prints_a_json_summary(tmp_path, capsys):
    out = tmp_path / "g.h5"
    assert main(["run", "glycerin-box", "--set", "grid.cells=[4,8,4]", "--set", "run.t_end=0.11",
                 "--out", str(out), "--quiet"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["grid"] == [4, 8, 4] and abs(summary["mass_drift"]) < 1e-12
