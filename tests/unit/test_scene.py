"""Unit tests of pde_powder.scene: round trips, validation messages, overrides, walls."""

import dataclasses
import logging
import math
import os
import pathlib
import subprocess
import sys

import pytest

from pde_powder.scene import (
    WALL_SIDES,
    NewtonianMaterial,
    PowderMaterial,
    Scene,
    SceneError,
    Wall,
    apply_overrides,
    builtin_scene,
    builtin_scene_data,
    builtin_scene_names,
    load_scene,
    scene_from_dict,
    scene_from_toml,
    scene_to_dict,
    scene_to_toml,
    side_axis,
)

REPO = pathlib.Path(__file__).resolve().parents[2]
T, V0 = 1.76, 0.13


def powder() -> dict:
    return builtin_scene_data("paper-box")


def glycerin() -> dict:
    return builtin_scene_data("plates")


def error_of(data: dict) -> str:
    with pytest.raises(SceneError) as info:
        scene_from_dict(data)
    return str(info.value)


# ------------------------------------------------------------------ built-ins, round trips


def test_builtin_names():
    assert builtin_scene_names() == ["paper-box", "glycerin-box", "plates", "stokes"]


@pytest.mark.parametrize("name", builtin_scene_names())
def test_round_trip_toml(name):
    scene = builtin_scene(name)
    assert isinstance(scene, Scene)
    assert scene.name == name and scene.description
    assert scene_from_toml(scene_to_toml(scene)) == scene
    assert scene_from_dict(scene_to_dict(scene)) == scene


@pytest.mark.parametrize("name", builtin_scene_names())
def test_round_trip_file(tmp_path, name):
    scene = builtin_scene(name)
    path = tmp_path / f"{name}.toml"
    path.write_text(scene_to_toml(scene), encoding="utf-8")
    assert load_scene(path) == scene
    assert load_scene(str(path)) == scene
    assert load_scene(name) == scene


def test_to_dict_is_plain():
    d = scene_to_dict(builtin_scene("paper-box"))
    assert d["box"]["size"] == [0.0279, 0.2236, 0.0508]
    assert d["grid"]["cells"] == [14, 112, 26]
    # None fields are left out; paper-box sets its tracker interval to its storage interval
    assert "dt" not in d["run"] and d["diagnostics"]["every"] == d["run"]["save_every"]
    assert "every" not in scene_to_dict(builtin_scene("glycerin-box"))["diagnostics"]
    assert d["walls"]["x_lo"] == {"kind": "no_slip"}
    assert d["material"]["kind"] == "powder"


def test_paper_box_contents():
    s = builtin_scene("paper-box")
    assert s.box.size == (0.0279, 0.2236, 0.0508)
    # the finest grid that runs in minutes: 2 mm cells, 14 x 112 x 26 (docs/results.md)
    assert s.grid.cells == (14, 112, 26)
    assert all(1.9e-3 < size / n < 2.1e-3 for size, n in zip(s.box.size, s.grid.cells))
    # the uncapped viscosity of the model (docs/theory.md), stepped semi-implicitly
    assert isinstance(s.material, PowderMaterial) and s.material.mu_cap is None
    assert s.run.stepper == "semi-implicit" and s.run.adaptive and s.run.pressure == "implicit"
    assert "uncapped" in s.description
    assert [s.walls[k].kind for k in WALL_SIDES] == [
        "no_slip", "no_slip", "moving", "moving", "no_slip", "free_surface"]
    assert s.walls.y_lo.speed == V0 and s.walls.y_hi.speed == -V0
    assert s.walls.y_lo.period == T and s.walls.y_lo.waveform == "square"
    assert s.gravity == (0.0, 0.0, -9.81)
    assert s.initial.kind == "hydrostatic" and s.initial.eps == pytest.approx(0.55)
    assert s.run.t_end == 2 * T and s.run.save_every == T / 16 and s.run.dt is None
    assert s.diagnostics.trackers == ("mass_drift", "max_speed", "stable_dt", "instability_guard")
    assert s.material.gdot_min == pytest.approx(2.559e-3, rel=1e-3)


def test_glycerin_scenes_contents():
    g = builtin_scene("glycerin-box")
    assert g.material == NewtonianMaterial() and g.material.eps_max == math.inf
    assert g.gravity == (0.0, 0.0, 0.0) and g.initial.eps == 1.0 and g.run.t_end == 2 * T
    p = builtin_scene("plates")
    assert p.grid.cells == (1, 224, 1) and p.periodic == (True, False, True)
    s = builtin_scene("stokes")
    assert s.box.size == (0.01, 0.30, 0.01) and s.grid.cells == (1, 120, 1)
    assert s.walls.y_lo.waveform == "cosine" and s.walls.y_hi.kind == "no_slip"
    assert s.run.t_end == pytest.approx(5 * T)


def test_unknown_builtin():
    with pytest.raises(SceneError, match="paper-box"):
        load_scene("no-such-scene")
    with pytest.raises(SceneError, match="not found"):
        load_scene(pathlib.Path("/nonexistent/scene.toml"))


# ------------------------------------------------------------------ bad input, one class each


def test_unknown_key_top_level():
    d = powder()
    d["gravty"] = [0, 0, -9.81]
    msg = error_of(d)
    assert "'gravty'" in msg and "allowed keys at top level" in msg and "gravity" in msg


def test_unknown_key_nested():
    d = powder()
    d["run"]["t_ned"] = 1.0
    msg = error_of(d)
    assert msg == ("unknown scene key 'run.t_ned'; allowed keys in [run]: adaptive, backend, "
                   "cfl, dt, dt_max, dt_min, linear_rtol, nonlinear, picard_max, picard_tol, "
                   "preconditioner, "
                   "pressure, pressure_theta, save_every, stepper, t_end, tolerance, wall_limit")
    d = powder()
    d["walls"]["y_lo"]["sped"] = 1.0
    msg = error_of(d)
    assert "'walls.y_lo.sped'" in msg and "[walls.y_lo]" in msg and "speed" in msg


def test_wrong_type():
    d = powder()
    d["run"]["t_end"] = "long"
    msg = error_of(d)
    assert "run.t_end" in msg and "number" in msg and "'long'" in msg
    d = powder()
    d["run"]["adaptive"] = 1
    msg = error_of(d)
    assert "run.adaptive" in msg and "boolean" in msg
    d = powder()
    d["material"]["Fr"] = True  # bools are never numbers
    msg = error_of(d)
    assert "material.Fr" in msg and "number" in msg and "true" in msg


def test_ints_accepted_as_floats():
    d = powder()
    d["run"]["t_end"] = 2
    d["box"]["size"] = [1, 2, 3]
    s = scene_from_dict(d)
    assert s.run.t_end == 2.0 and isinstance(s.run.t_end, float)
    assert s.box.size == (1.0, 2.0, 3.0) and all(isinstance(x, float) for x in s.box.size)


@pytest.mark.parametrize("size", [[-0.01, 0.2, 0.05], [0.0, 0.2, 0.05], [0.1, math.inf, 0.05],
                                  [0.1, 0.2], "big"])
def test_box_size_not_positive(size):
    d = powder()
    d["box"]["size"] = size
    msg = error_of(d)
    assert msg.startswith("box.size = ") and "must be three finite numbers > 0 m" in msg


@pytest.mark.parametrize("cells", [[0, 4, 4], [7.5, 56, 13], [7, True, 13], [7, 56]])
def test_cells_bad(cells):
    d = powder()
    d["grid"]["cells"] = cells
    msg = error_of(d)
    assert msg.startswith("grid.cells = [") and "must be three integers >= 1" in msg


def test_cells_zero_message():
    d = powder()
    d["grid"]["cells"] = [0, 4, 4]
    assert error_of(d) == "grid.cells = [0, 4, 4] must be three integers >= 1"


@pytest.mark.parametrize("eps", [0.7, 0.64, 0.0, -0.1])
def test_initial_eps_outside_range(eps):
    d = powder()
    d["initial"]["eps"] = eps
    msg = error_of(d)
    assert f"initial.eps = {float(eps)!r}" in msg
    assert "outside the allowed range (0, eps_max=0.64)" in msg


def test_initial_eps_newtonian():
    d = glycerin()
    d["initial"]["eps"] = 0.0
    msg = error_of(d)
    assert "initial.eps = 0.0" in msg and "> 0" in msg
    d["initial"]["eps"] = 5.0  # no upper limit for a fluid
    assert scene_from_dict(d).initial.eps == 5.0


@pytest.mark.parametrize("period", [0, -1.0])
def test_period_not_positive(period):
    d = powder()
    d["walls"]["y_lo"]["period"] = period
    assert error_of(d) == f"walls.y_lo.period = {float(period)!r} must be > 0 s"


def test_period_required_unless_constant():
    d = powder()
    del d["walls"]["y_hi"]["period"]
    assert "walls.y_hi.period" in error_of(d)
    d["walls"]["y_hi"]["waveform"] = "constant"
    assert scene_from_dict(d).walls.y_hi.period is None


@pytest.mark.parametrize("dt", [math.nan, math.inf])
def test_dt_not_finite(dt):
    d = powder()
    d["run"]["dt"] = dt
    assert error_of(d) == f"run.dt = {dt!r} must be a finite number > 0 s"


def test_dt_larger_than_t_end():
    d = powder()
    d["run"]["dt"] = 10.0
    assert "run.dt = 10.0 must be <= run.t_end" in error_of(d)


def test_short_t_end_alone_stores_at_t_end(caplog):
    """A t_end shorter than the scene's save_every (paper-box: T/16 = 0.11 s) is a short run:
    it stores t = 0 and t_end, and the log says so."""
    with caplog.at_level(logging.WARNING, logger="pde_powder.scene"):
        s = load_scene("paper-box", ["run.t_end=0.02"])
    assert s.run.t_end == 0.02 and s.run.save_every == 0.02
    notes = [r.getMessage() for r in caplog.records if r.name == "pde_powder.scene"]
    assert len(notes) == 1
    assert "run.save_every = 0.11 s is longer than run.t_end = 0.02 s" in notes[0]
    assert "t = t_end" in notes[0]
    # the stored scene holds the interval that is used: reading it back adds no note
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="pde_powder.scene"):
        assert scene_from_toml(scene_to_toml(s)) == s
    assert not caplog.records


def test_save_every_not_above_t_end_gives_no_note(caplog):
    with caplog.at_level(logging.WARNING, logger="pde_powder.scene"):
        s = load_scene("paper-box", ["run.t_end=0.22"])
        assert load_scene("paper-box", ["run.t_end=0.11"]).run.save_every == 0.11
    assert s.run.save_every == T / 16
    assert not caplog.records


@pytest.mark.parametrize("value", ["0", "-0.11", "nan", "inf", '"often"'])
def test_save_every_nonsense_is_refused(value):
    with pytest.raises(SceneError, match=r"run\.save_every .*(> 0 s|number)"):
        load_scene("paper-box", ["run.t_end=0.02", f"run.save_every={value}"])


def test_direction_not_tangential():
    d = powder()
    d["walls"]["y_lo"]["direction"] = [0.0, 1.0, 0.0]  # along the y wall's normal
    msg = error_of(d)
    assert "walls.y_lo.direction" in msg and "tangential" in msg and "y component" in msg


def test_direction_not_unit():
    d = powder()
    d["walls"]["y_hi"]["direction"] = [2.0, 0.0, 0.0]
    msg = error_of(d)
    assert "walls.y_hi.direction = [2.0, 0.0, 0.0]" in msg and "unit vector" in msg
    d["walls"]["y_hi"]["direction"] = [math.sqrt(0.5), 0.0, math.sqrt(0.5)]
    assert scene_from_dict(d).walls.y_hi.direction[2] == pytest.approx(math.sqrt(0.5))


def test_unpaired_periodic():
    d = glycerin()
    d["walls"]["z_hi"] = {"kind": "no_slip"}
    msg = error_of(d)
    assert "walls.z_lo.kind = 'periodic'" in msg and "walls.z_hi.kind = 'no_slip'" in msg
    assert "both sides" in msg


def test_material_keys_of_wrong_kind():
    d = powder()
    d["material"]["mu"] = 1.0
    msg = error_of(d)
    assert "material.mu" in msg and "'newtonian'" in msg and "'powder'" in msg
    d = glycerin()
    d["material"]["phi_deg"] = 30.0
    msg = error_of(d)
    assert "material.phi_deg" in msg and "'powder'" in msg and "'newtonian'" in msg


def test_moving_keys_on_static_wall():
    d = powder()
    d["walls"]["x_lo"]["speed"] = 0.1
    msg = error_of(d)
    assert "walls.x_lo.speed" in msg and "'moving'" in msg


def test_powder_ranges():
    d = powder()
    d["material"]["eps_min"] = 0.7
    assert error_of(d) == "material.eps_min = 0.7 is outside the allowed range (0, eps_max=0.64)"
    d = powder()
    d["material"]["phi_deg"] = 90
    assert "material.phi_deg = 90.0 is outside the allowed range (0, 90) deg" == error_of(d)


def test_missing_required():
    d = powder()
    del d["run"]["save_every"]
    assert "run.save_every" in error_of(d)
    d = powder()
    del d["walls"]["z_hi"]
    assert "[walls.z_hi]" in error_of(d)


# ------------------------------------------------------------------ overrides


def test_override_cells_and_t_end():
    s = load_scene("paper-box", ["grid.cells=[7,56,13]", "run.t_end=0.5", "run.save_every=0.05"])
    assert s.grid.cells == (7, 56, 13)
    assert s.run.t_end == 0.5
    assert builtin_scene("paper-box").grid.cells == (14, 112, 26)  # built-in untouched


def test_override_mu_cap_and_strings():
    s = load_scene("paper-box", ["material.mu_cap=50", "run.stepper=rk", 'run.backend="numpy"',
                                 "run.dt=1e-4", "run.adaptive=true"])
    assert s.material.mu_cap == 50.0 and isinstance(s.material.mu_cap, float)
    assert s.run.stepper == "rk" and s.run.backend == "numpy"
    assert s.run.dt == 1e-4 and s.run.adaptive is True


def test_override_creates_schema_key_and_table():
    d = builtin_scene_data("stokes")
    assert "diagnostics" not in d
    out = apply_overrides(d, ["diagnostics.every=0.01", 'walls.y_hi={kind="free_surface"}'])
    assert "diagnostics" not in d  # input not modified
    s = scene_from_dict(out)
    assert s.diagnostics.every == 0.01 and s.walls.y_hi.kind == "free_surface"


def test_override_unknown_key():
    with pytest.raises(SceneError) as info:
        apply_overrides(powder(), ["run.t_ned=1"])
    msg = str(info.value)
    assert "run.t_ned" in msg and "t_end" in msg
    with pytest.raises(SceneError, match="walls.y_mid"):
        load_scene("paper-box", ["walls.y_mid.kind=no_slip"])
    with pytest.raises(SceneError, match="dotted.key=VALUE"):
        apply_overrides(powder(), ["run.t_end"])


def test_override_value_validated():
    with pytest.raises(SceneError, match=r"grid.cells = \[0, 1, 1\]"):
        load_scene("paper-box", ["grid.cells=[0,1,1]"])


# ------------------------------------------------------------------ walls


def test_square_wave_velocity():
    w = Wall(kind="moving", speed=V0, direction=(1.0, 0.0, 0.0), waveform="square",
             period=T, phase=0.0)
    assert w.velocity(0.0) == (V0, 0.0, 0.0)
    assert w.velocity(0.5) == (V0, 0.0, 0.0)
    assert w.velocity(0.88) == (0.0, 0.0, 0.0)  # at a switch: the mean of the two limits
    assert w.velocity(0.9) == (-V0, 0.0, 0.0)  # second half
    assert w.velocity(1.5) == (-V0, 0.0, 0.0)
    assert w.velocity(1.76 + 0.1) == (V0, 0.0, 0.0)
    assert w.velocity(-0.1) == (-V0, 0.0, 0.0)  # (-0.1) % T = 1.66
    shifted = dataclasses.replace(w, phase=0.2)
    assert shifted.velocity(0.1) == (-V0, 0.0, 0.0)
    assert shifted.velocity(0.3) == (V0, 0.0, 0.0)


def test_builtin_wall_velocities():
    s = builtin_scene("paper-box")
    assert s.walls.y_lo.velocity(0.1) == (V0, 0.0, 0.0)
    assert s.walls.y_hi.velocity(0.1) == (-V0, 0.0, 0.0)
    assert s.walls.y_hi.velocity(1.0) == (V0, 0.0, 0.0)
    assert s.walls.z_hi.velocity(0.1) == (0.0, 0.0, 0.0)
    assert s.reference_speed == V0


def test_cosine_wave_velocity():
    w = builtin_scene("stokes").walls.y_lo
    # at t = 0 the value just after it: cos(2 pi 4e-9) = 1 - 3e-16
    assert w.velocity(0.0) == pytest.approx((V0, 0.0, 0.0), rel=1e-14, abs=0.0)
    assert w.velocity(T / 4)[0] == pytest.approx(0.0, abs=1e-15)
    assert w.velocity(T / 2)[0] == pytest.approx(-V0)
    assert w.velocity(T / 3)[0] == pytest.approx(V0 * -0.5)  # cos(2 pi / 3) = -1/2
    sine = dataclasses.replace(w, waveform="sine")
    assert sine.velocity(T / 4)[0] == pytest.approx(V0)


def test_periodic_property_and_sides():
    assert builtin_scene("paper-box").periodic == (False, False, False)
    assert builtin_scene("stokes").periodic == (True, False, True)
    assert side_axis("x_lo") == (0, False) and side_axis("z_hi") == (2, True)
    assert WALL_SIDES == ("x_lo", "x_hi", "y_lo", "y_hi", "z_lo", "z_hi")


def test_reference_speed_no_moving_walls():
    out = apply_overrides(glycerin(), ['walls.y_lo={kind="no_slip"}', 'walls.y_hi={kind="no_slip"}'])
    assert scene_from_dict(out).reference_speed == 0.0


def test_scene_is_frozen_and_replace_validates():
    s = builtin_scene("paper-box")
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.name = "x"
    with pytest.raises(SceneError, match="grid.cells"):
        s.replace(grid=dataclasses.replace(s.grid, cells=(0, 1, 1)))


# ------------------------------------------------------------------ import hygiene


def test_import_is_pure_python():
    code = (
        "import sys, pde_powder.scene\n"
        "heavy = ('numpy', 'numba', 'pde', 'h5py', 'matplotlib')\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in heavy)\n"
        "print(bad)\n"
        "sys.exit(1 if bad else 0)\n"
    )
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    result = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env,
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stdout + result.stderr


def test_semi_implicit_options_are_validated():
    s = load_scene("paper-box", ["run.picard_tol=1e-4", "run.picard_max=12"])
    assert s.run.picard_tol == 1e-4 and s.run.picard_max == 12
    with pytest.raises(SceneError, match="run.picard_max"):
        load_scene("paper-box", ["run.picard_max=0"])
    with pytest.raises(SceneError, match="run.picard_tol"):
        load_scene("paper-box", ["run.picard_tol=-1"])
    assert load_scene("paper-box", ["run.pressure_theta=1.0"]).run.pressure_theta == 1.0
    for bad in ("0.4", "1.5", "nan"):
        with pytest.raises(SceneError, match=r"run.pressure_theta .*\[0.5, 1\]"):
            load_scene("paper-box", [f"run.pressure_theta={bad}"])
    assert load_scene("paper-box").run.nonlinear == "picard"
    assert load_scene("paper-box", ['run.nonlinear="newton"']).run.nonlinear == "newton"
    assert load_scene("paper-box", ['run.nonlinear="auto"']).run.nonlinear == "auto"
    with pytest.raises(SceneError, match=r"run.nonlinear = 'anderson' must be one of 'auto', "
                                         r"'newton', 'picard'"):
        load_scene("paper-box", ['run.nonlinear="anderson"'])


# ------------------------------------------------------------------ diagnostics.planes


def _planes(planes: str, *more: str) -> Scene:
    """paper-box on cells 14 x 112 x 26 (box 0.0279 x 0.2236 x 0.0508 m) with these planes."""
    return load_scene("paper-box", ["grid.cells=[14,112,26]", f"diagnostics.planes={planes}",
                                    *more])


def test_planes_by_index_and_by_coordinate():
    from pde_powder.scene import Plane, plane_cells

    s = _planes('[{axis = "y", at = 0.1118}, {axis = "y", index = 0}, {axis = "y", at = 0.2236}]')
    assert s.diagnostics.planes == (Plane("y", at=0.1118), Plane("y", index=0),
                                    Plane("y", at=0.2236))
    dy = 0.2236 / 112
    cells = plane_cells(s)
    # at = L/2 lies on the face between cells 55 and 56: the upper cell; at = L: the last
    assert [(a, i) for a, i, _ in cells] == [(1, 56), (1, 0), (1, 111)]
    assert [c for _, _, c in cells] == pytest.approx([56.5 * dy, 0.5 * dy, 111.5 * dy])
    assert load_scene("paper-box").diagnostics.planes == ()  # default: the full state


def test_planes_round_trip_keep_at_and_index():
    s = _planes('[{axis = "z", at = 0.0292}, {axis = "z", index = 3}]')
    text = scene_to_toml(s)
    assert 'planes = [{axis = "z", at = 0.0292}, {axis = "z", index = 3}]' in text
    assert scene_from_toml(text) == s
    assert scene_from_dict(scene_to_dict(s)) == s


@pytest.mark.parametrize("planes, more, match", [
    ('[{axis = "w", index = 0}]', [], r"diagnostics\.planes\[0\]\.axis = 'w' must be one of 'x', 'y', 'z'"),
    ('[{axis = "z", index = 26}]', [], r"diagnostics\.planes\[0\]\.index = 26 .*\[0, 25\] \(grid\.cells along z = 26\)"),
    ('[{axis = "x", index = -1}]', [], r"diagnostics\.planes\[0\]\.index = -1 .*\[0, 13\]"),
    ('[{axis = "x", index = 1.0}]', [], r"diagnostics\.planes\[0\]\.index = 1\.0 must be an integer"),
    ('[{axis = "z", at = 0.06}]', [], r"diagnostics\.planes\[0\]\.at = 0\.06 m is outside the box: allowed range \[0, 0\.0508\] m"),
    ('[{axis = "y", at = -0.001}]', [], r"diagnostics\.planes\[0\]\.at = -0\.001 m is outside"),
    ('[{axis = "y", at = nan}]', [], r"diagnostics\.planes\[0\]\.at = nan m is outside"),
    ('[{axis = "z", index = 2}, {axis = "z", at = 0.005}]', [],
     r"diagnostics\.planes\[1\] selects the same plane as diagnostics\.planes\[0\] \(z cell index 2"),
    ('[{axis = "z", index = 2}, {axis = "z", index = 2}]', [], r"diagnostics\.planes\[1\] selects the same plane"),
    ('[{axis = "z", index = 2}, {axis = "x", index = 2}]', [], r"diagnostics\.planes\[1\]\.axis = 'x' but .*normal to one axis"),
    ('[{axis = "z"}]', [], r"diagnostics\.planes\[0\] needs exactly one of 'index' .* got neither"),
    ('[{axis = "z", index = 1, at = 0.01}]', [], r"diagnostics\.planes\[0\] needs exactly one .* got both"),
    ('[{index = 1}]', [], r"missing required scene key 'diagnostics\.planes\[0\]\.axis'"),
    ('[{axis = "z", idx = 1}]', [], r"unknown scene key 'diagnostics\.planes\[0\]\.idx'; .*at, axis, index"),
    ('{axis = "z", index = 1}', [], r"diagnostics\.planes = .* must be a list of tables"),
    ('["z"]', [], r"diagnostics\.planes\[0\] = 'z' must be a table"),
    ('[{axis = "z", index = 1}]', ["diagnostics.fields=[]"], r"diagnostics\.planes stores slices .*diagnostics\.fields = \[\]"),
])
def test_bad_planes_are_named(planes, more, match):
    with pytest.raises(SceneError, match=match):
        _planes(planes, *more)


def test_plane_index_is_checked_against_the_overridden_grid():
    assert _planes('[{axis = "z", index = 3}]', "grid.cells=[3,8,4]").diagnostics.planes
    with pytest.raises(SceneError, match=r"\[0, 3\] \(grid\.cells along z = 4\)"):
        _planes('[{axis = "z", index = 4}]', "grid.cells=[3,8,4]")
