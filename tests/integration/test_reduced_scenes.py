"""A scene pays only for what it uses: the terms chosen from a scene, reduced runs
against full ones, the scene keys that switch terms off, output only when asked, and
``pde-powder run --explain``."""

import functools

import h5py
import numpy as np
import pytest

from pde_powder.cli import main
from pde_powder.model import PowderFlowPDE, make_grid
from pde_powder.scene import SceneError, load_scene
from pde_powder.simulation import Simulation

PLATES_SHORT = ["grid.cells=[1,16,1]", "run.t_end=0.11", "run.save_every=0.11",
                "diagnostics.progress=false"]


def _terms(name, overrides=()):
    scene = load_scene(name, list(overrides))
    return PowderFlowPDE.from_scene(scene).rate_terms(make_grid(scene))[0]


def test_builtin_scenes_get_the_terms_they_need():
    paper = _terms("paper-box")
    assert paper.powder and paper.is_full()
    glyc = _terms("glycerin-box")
    assert not glyc.powder and not glyc.gravity and all(glyc.axes)
    for name in ("plates", "stokes"):
        t = _terms(name)
        assert t.axes == (False, True, False), name  # x, z: one periodic cell
        assert t.components == (True, True, False), name  # walls slide along x only
        assert not t.gravity and t.advection and t.continuity
    stokes_flow = _terms("plates", ["model.inertia=false", "model.incompressible=true"])
    assert not stokes_flow.advection and not stokes_flow.continuity
    # a velocity component that starts non-zero is evolved
    assert _terms("plates", ['initial.velocity=[0.0,0.0,0.01]']).components[2]


def _final(overrides):
    """Final state of the short plates run with ``overrides`` (each run once per module)."""
    return _final_cached(tuple(overrides)).copy()


@functools.lru_cache(maxsize=None)
def _final_cached(overrides):
    scene = load_scene("plates", PLATES_SHORT + list(overrides))
    return Simulation(scene, progress=False).run().state.data


def test_specialised_plates_run_equals_the_full_kernel_run():
    full = _final(["model.specialise=false"])
    assert np.abs(full[1]).max() > 0.01  # the walls have set the fluid moving
    np.testing.assert_allclose(_final([]), full, rtol=0, atol=1e-13)


@pytest.mark.parametrize("key", ["model.inertia=false", "model.incompressible=true"])
def test_plates_shear_needs_neither_advection_nor_continuity(key):
    """Plane shear between the plates: v = v_x(y), eps uniform, so the advection and
    the continuity update vanish and the reduced run equals the full one."""
    np.testing.assert_allclose(_final([key]), _final(["model.specialise=false"]),
                               rtol=0, atol=1e-13)


@pytest.mark.parametrize("bad, key", [
    ('model.inertia="no"', "model.inertia"),
    ("model.incompressible=1", "model.incompressible"),
    ("model.reduce=true", "model.reduce"),
    ('diagnostics.fields=["p"]', "diagnostics.fields"),
    ('diagnostics.fields=["v","v"]', "diagnostics.fields"),
])
def test_bad_keys_are_named(bad, key):
    with pytest.raises(SceneError, match=key.replace(".", r"\.")):
        load_scene("plates", [bad])


def test_semi_implicit_refuses_dropped_terms():
    scene = load_scene("plates", PLATES_SHORT + ['run.stepper="semi-implicit"',
                                                 "model.inertia=false"])
    with pytest.raises(SceneError, match="model.inertia"):
        Simulation(scene)


def test_no_fields_asked_writes_no_file(tmp_path):
    out = tmp_path / "none.h5"
    scene = load_scene("plates", PLATES_SHORT + ["diagnostics.fields=[]"])
    result = Simulation(scene, out, progress=False).run()
    assert result.output is None and not out.exists()
    assert result.trackers["max_speed"].values  # trackers still ran


def test_only_the_asked_fields_are_stored(tmp_path):
    out = tmp_path / "v.h5"
    scene = load_scene("plates", PLATES_SHORT + ['diagnostics.fields=["v"]'])
    state = Simulation(scene, out, progress=False).run().state
    with h5py.File(out, "r") as f:
        data = f["data"][...]
    assert data.shape[1:] == (3, 1, 16, 1)  # v only, no eps row
    np.testing.assert_array_equal(data[-1], state.data[1:])


def test_explain_prints_terms_and_runs_nothing(tmp_path, capsys):
    out = tmp_path / "never.h5"
    assert main(["run", "plates", "--set", "model.inertia=false", "--out", str(out),
                 "--explain"]) == 0
    text = capsys.readouterr().out
    assert "advection     dropped: Stokes flow" in text
    assert "axis x        no face loop" in text
    assert "component vz  not evolved" in text
    assert "trackers" in text and "output:" in text
    assert not out.exists()


def test_default_powder_scene_is_bit_identical_to_the_full_kernel():
    """paper-box drops nothing: its compiled variant reproduces the full kernel's run
    bit for bit."""
    over = ["grid.cells=[3,8,4]", "run.t_end=0.00275", "run.save_every=0.00275",
            "diagnostics.progress=false"]
    runs = [Simulation(load_scene("paper-box", over + [f"model.specialise={s}"]),
                       progress=False).run().state.data for s in ("true", "false")]
    assert np.abs(runs[1][1:]).max() > 1e-4  # the walls have set the powder moving
    np.testing.assert_array_equal(runs[0], runs[1])
