"""The paper's powder device on a coarse grid, end to end from the CLI, and its plots."""

import numpy as np
import pde
import pytest

from pde_powder.cli import main
from pde_powder.scene import scene_from_toml

T = 1.76
V0 = 0.13


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("pb") / "paper.h5"
    code = main(["run", "paper-box", "--set", "grid.cells=[3,16,5]", "--set", f"run.t_end={T!r}",
                 "--set", f"run.save_every={T / 8!r}", "--out", str(out), "--quiet"])
    assert code == 0
    return out


def _states(path):
    st = pde.FileStorage(str(path), write_mode="read_only")
    return st, np.array(st.times), [st[i].data for i in range(len(st))]


def test_eps_stays_in_range_and_mass_is_conserved(paper_run):
    st, times, data = _states(paper_run)
    m = scene_from_toml(st.info["scene_toml"]).material
    m0 = data[0][0].sum()
    for d in data:
        assert d[0].min() > m.eps_min - 0.01 and d[0].max() < m.eps_max
        assert abs(d[0].sum() - m0) < 1e-12 * m0


def _half_turn_asymmetry(data) -> float:
    """Largest |v - R v| over the states, R the half turn about the box's vertical axis
    (x -> W - x, y -> L - y, v_x and v_y change sign), which maps the device onto itself."""
    worst = 0.0
    for d in data:
        v = d[1:]
        w = v[:, ::-1, ::-1, :].copy()
        w[:2] *= -1
        worst = max(worst, float(np.abs(v - w).max()))
    return worst


def test_half_turn_symmetry(paper_run, tmp_path):
    # the discretisation keeps the symmetry to round-off: with the Jacobi preconditioner,
    # which is symmetric itself, GMRES's iterates keep it too
    out = tmp_path / "jacobi.h5"
    assert main(["run", "paper-box", "--set", "grid.cells=[3,16,5]", "--set", f"run.t_end={T / 2!r}",
                 "--set", f"run.save_every={T / 8!r}", "--set", 'run.preconditioner="jacobi"',
                 "--out", str(out), "--quiet"]) == 0
    assert _half_turn_asymmetry(_states(out)[2]) < 1e-12
    # the default SGS sweeps in one order, so each linear solve keeps the symmetry only to
    # its tolerance (1e-4 of the solution)
    _, _, data = _states(paper_run)
    vmax = max(float(np.abs(d[1:]).max()) for d in data)
    assert _half_turn_asymmetry(data) < 1e-4 * vmax


def test_material_next_to_the_moving_walls_moves_with_them(paper_run):
    """In each half period the cells along y = 0 move in +x with the wall there, those along
    y = L in -x, and both reverse with the walls."""
    _, times, data = _states(paper_run)
    for t_check, sign in ((3 * T / 8, 1.0), (7 * T / 8, -1.0)):
        i = int(np.argmin(abs(times - t_check)))
        v = data[i][1:]
        assert sign * v[0, :, 0, :].mean() > 0
        assert sign * v[0, :, -1, :].mean() < 0
        # the wall layer moves faster than the middle of the box
        assert abs(v[0, :, 0, :]).mean() > 5 * abs(v[0, :, v.shape[2] // 2, :]).mean()


def test_dead_zone_forms_at_the_bottom(paper_run, tmp_path):
    from pde_powder.viz import dead_zone, load_run

    run = load_run(paper_run)
    dz = dead_zone(run, threshold_fraction=0.05)
    ny = dz.mask.shape[1]
    assert dz.mask[:, ny // 2, 0].all()  # the floor in the middle does not move
    assert np.all(dz.height > 0)


def test_plot_command_writes_every_figure(paper_run, tmp_path):
    from pde_powder.viz import CSV_FILE, FIGURE_FILES

    out = tmp_path / "figs"
    assert main(["plot", str(paper_run), "--out", str(out), "--threshold", "0.05"]) == 0
    for name in list(FIGURE_FILES) + [CSV_FILE]:
        path = out / name
        assert path.exists() and path.stat().st_size > 0
