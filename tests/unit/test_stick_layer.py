"""Stick layers (physics/stick_layer.py): the compiled kernels against their numpy twins,
the layer cells, the constraint force against a numpy momentum balance of the layer's
cells, the waveform helpers against their definitions, the scene key's checks."""

import math

import numpy as np
import pytest

from pde_powder.physics import fv_kernel as K
from pde_powder.physics import stick_layer as S
from pde_powder.physics import waveforms as WF
from pde_powder.scene import SceneError, builtin_scene_data, scene_from_dict, scene_to_toml
from pde_powder.scene.toml_io import scene_from_toml
from pde_powder.scene.validate import WALL_KEYS

from .test_kernel import _boundaries, _material, _random_state

DX = np.array([0.004, 0.003, 0.005])
SHAPE = (4, 5, 6)
W, F = K.BC_WALL, K.BC_FREE_SURFACE
# x_lo static wall, y_lo square wave (+0.13 along x), y_hi sine (-0.13 along z),
# z_lo cosine (0.05 along (0.6, 0.8, 0)), z_hi free surface; layers on four walls
KINDS = [W, W, W, W, W, F]
ON = (True, False, True, True, True, False)


def _layers():
    bc_kind, bc_par = _boundaries(KINDS)
    return bc_kind, bc_par, S.layer_cells(SHAPE, ON), S.pack_layers(ON, bc_par)


def test_layer_cells_one_per_cell_later_side_owns_an_edge():
    cells = S.layer_cells(SHAPE, ON)
    ijk = [tuple(c[:3]) for c in cells]
    assert len(ijk) == len(set(ijk))  # each cell once
    expected = {}
    for side in range(6):  # independent: a loop over all cells in side order
        if not ON[side]:
            continue
        axis, upper = divmod(side, 2)
        for idx in np.ndindex(SHAPE):
            if idx[axis] == (SHAPE[axis] - 1 if upper else 0):
                expected[idx] = side
    assert {tuple(c[:3]): int(c[3]) for c in cells} == expected
    assert expected[(0, 0, 0)] == 4  # x_lo, y_lo and z_lo meet: z_lo is the last


def test_layer_cells_leave_out_the_cells_a_moving_layer_would_push_into_a_wall():
    """y_lo moves along x, y_hi along z, z_lo along (0.6, 0.8, 0), x_lo is at rest: a
    moving side's layer drops the cells at the ends of the axes its wall moves along (all
    sides are walls or the free surface here); the last eligible side owns a cell."""
    bc_kind, bc_par, _, spar = _layers()
    cells = S.layer_cells(SHAPE, ON, spar, walled=(True,) * 6)
    expected = {}
    for idx in np.ndindex(SHAPE):
        for side in range(6):
            axis, upper = divmod(side, 2)
            if not ON[side] or idx[axis] != (SHAPE[axis] - 1 if upper else 0):
                continue
            moves = [b for b in range(3) if b != axis and bc_par[side, 0] != 0
                     and bc_par[side, 1 + b] != 0]
            if all(0 < idx[b] < SHAPE[b] - 1 for b in moves):
                expected[idx] = side
    got = {tuple(c[:3]): int(c[3]) for c in cells}
    assert got == expected
    assert (0, 0, 2) in got and got[(0, 0, 2)] == 0  # x_lo (at rest) keeps its edge with y_lo
    assert (1, 0, 2) in got and got[(1, 0, 2)] == 2
    assert (3, 0, 2) not in got  # y_lo would push it into x_hi, which has no layer
    periodic_x = S.layer_cells(SHAPE, ON, spar, walled=(False, False) + (True,) * 4)
    assert (3, 0, 2) in {tuple(c[:3]) for c in periodic_x}


def test_layer_cells_refuse_a_grid_without_interior():
    with pytest.raises(ValueError, match="y_lo.stick_layer.*at least 3 cells"):
        S.layer_cells((3, 2, 3), (False, False, True, True, False, False),
                      names=tuple(f"walls.{s}.stick_layer" for s in
                                  ("x_lo", "x_hi", "y_lo", "y_hi", "z_lo", "z_hi")))
    with pytest.raises(ValueError, match="at least 2 cells"):
        S.layer_cells((1, 4, 4), (True,) + (False,) * 5)
    S.layer_cells((3, 2, 3), (False, False, True, False, False, False))  # one side: fine


@pytest.mark.parametrize("t", [0.0, 0.3, 0.88, 1.76, 2.1])
def test_impose_velocity_and_rate_match_numpy_twins_and_the_walls(t):
    bc_kind, bc_par, cells, spar = _layers()
    state = _random_state(np.random.default_rng(3), SHAPE)
    a, b = state.copy(), state.copy()
    S.impose_velocity(a, cells, spar, t)
    S.impose_velocity_np(b, cells, spar, t)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a[0], state[0])  # eps untouched
    for i, j, k, side in cells:  # the wall velocity just after t, from its definition
        p = bc_par[side]
        code = int(p[4])  # a square wave's value just after t; smooth ones at t
        s = WF.waveform_value_np(code, t + (1e-7 if code == 1 else 0.0), p[5], p[6])
        np.testing.assert_allclose(a[1:, i, j, k], p[0] * s * p[1:4], rtol=1e-13, atol=1e-15)
    rate = _random_state(np.random.default_rng(4), SHAPE)
    ra, rb = rate.copy(), rate.copy()
    S.impose_rate(ra, cells, spar, t)
    S.impose_rate_np(rb, cells, spar, t)
    np.testing.assert_allclose(ra, rb, rtol=1e-14, atol=1e-16)
    np.testing.assert_array_equal(ra[0], rate[0])
    h = 1e-6
    for i, j, k, side in cells:  # the wall acceleration, by central differences of s(t)
        p = bc_par[side]
        code = int(p[4])
        if code == 1:
            ds = 0.0
        else:
            ds = (WF.waveform_value_np(code, t + h, p[5], p[6])
                  - WF.waveform_value_np(code, t - h, p[5], p[6])) / (2 * h)
        np.testing.assert_allclose(ra[1:, i, j, k], p[0] * ds * p[1:4], atol=1e-7)


def test_waveform_after_at_square_switches_and_twins():
    period, phase = 1.76, 0.0
    for t in (0.0, 0.88, 1.76, 0.3, 1.2):
        after = WF.waveform_value_np(1, t + 1e-6, period, phase)
        assert WF.waveform_after(1, t, period, phase) == after
        assert float(WF.waveform_after_np(1, t, period, phase)) == after
    ts = np.linspace(0.01, 3.0, 17)
    for code in (0, 2, 3):
        np.testing.assert_allclose([WF.waveform_after(code, t, 1.3, 0.2) for t in ts],
                                   WF.waveform_value_np(code, ts, 1.3, 0.2), rtol=1e-14)
        np.testing.assert_allclose([WF.waveform_rate(code, t, 1.3, 0.2) for t in ts],
                                   WF.waveform_rate_np(code, ts, 1.3, 0.2), rtol=1e-12,
                                   atol=1e-14)
    w = 2 * math.pi / 1.3
    np.testing.assert_allclose(WF.waveform_rate_np(2, ts, 1.3, 0.2), w * np.cos(w * (ts - 0.2)))


def _momentum_balance(state, t, g, mat, bc_kind, bc_par):
    """(3, nx, ny, nz) m a_free (N) of every cell from the face fluxes: the net inflow of
    momentum and gravity, less v times the net mass inflow (m a = d(m v)/dt - v dm/dt)."""
    fluxes = K.face_fluxes_np(state, t, DX, mat, bc_kind, bc_par)
    vol = float(np.prod(DX))
    rho_s = mat[K.MAT_RHO_S]
    inflow = np.zeros((4,) + state.shape[1:])
    for a, f in enumerate(fluxes):
        area = vol / DX[a]
        n = state.shape[1 + a]
        lo = np.take(f, range(0, n), axis=1 + a)
        hi = np.take(f, range(1, n + 1), axis=1 + a)
        inflow += (lo - hi) * area
    out = np.empty((3,) + state.shape[1:])
    for c in range(3):
        out[c] = inflow[1 + c] + rho_s * state[0] * vol * g[c] - state[1 + c] * rho_s * inflow[0]
    return out


@pytest.mark.parametrize("t", [0.3, 1.1])
@pytest.mark.parametrize("kind", [K.KIND_NEWTONIAN, K.KIND_POWDER])
def test_constraint_force_is_the_layer_cells_momentum_balance(kind, t):
    bc_kind, bc_par, cells, spar = _layers()
    mat = _material(kind)
    g = np.array([0.0, 0.0, -9.81])
    state = _random_state(np.random.default_rng(7), SHAPE)
    S.impose_velocity_np(state, cells, spar, t)
    free = K.evolution_rate_np(state, t, DX, g, mat, bc_kind, bc_par)
    vol = float(np.prod(DX))
    f_nb = S.constraint_forces(state[0], free, cells, spar, t, mat[K.MAT_RHO_S], vol)
    f_np = S.constraint_forces_np(state[0], free, cells, spar, t, mat[K.MAT_RHO_S], vol)
    np.testing.assert_allclose(f_nb, f_np, rtol=1e-12, atol=1e-15)
    ma = _momentum_balance(state, t, g, mat, bc_kind, bc_par)
    expected = np.zeros((6, 3))
    for i, j, k, side in cells:
        p = bc_par[side]
        code = int(p[4])
        ds = 0.0 if code == 1 else float(WF.waveform_rate_np(code, t, p[5], p[6]))
        m = mat[K.MAT_RHO_S] * state[0, i, j, k] * vol
        expected[side] += m * p[0] * ds * p[1:4] - ma[:, i, j, k]
    np.testing.assert_allclose(f_np, expected, rtol=1e-10, atol=1e-12 * np.abs(expected).max())
    assert np.all(f_np[[1, 5]] == 0.0)  # sides without layers
    assert np.abs(f_np).max() > 0


def _paper_box(**walls):
    data = builtin_scene_data("paper-box")
    for side, extra in walls.items():
        data["walls"][side] = {**data["walls"][side], **extra}
    return data


def test_scene_key_accepted_on_moving_and_no_slip_and_round_trips():
    scene = scene_from_dict(_paper_box(y_lo={"stick_layer": True}, x_lo={"stick_layer": True},
                                       y_hi={"stick_layer": False}))
    assert scene.walls.y_lo.stick_layer is True and scene.walls.x_lo.stick_layer is True
    assert not scene.walls.y_hi.stick_layer and not scene.walls.z_lo.stick_layer
    assert scene_from_toml(scene_to_toml(scene)) == scene


@pytest.mark.parametrize("side, value, message", [
    ("z_hi", True, "walls.z_hi.stick_layer is only allowed on kind 'moving' and 'no_slip'"),
    ("z_hi", False, "walls.z_hi.stick_layer is only allowed"),
    ("y_lo", 1, "walls.y_lo.stick_layer must be a boolean"),
    ("x_lo", "yes", "walls.x_lo.stick_layer must be a boolean"),
])
def test_scene_key_refused_with_its_name(side, value, message):
    with pytest.raises(SceneError, match=message):
        scene_from_dict(_paper_box(**{side: {"stick_layer": value}}))


def test_scene_key_refused_on_a_periodic_side():
    data = builtin_scene_data("plates")
    data["walls"]["x_lo"] = {"kind": "periodic", "stick_layer": True}
    with pytest.raises(SceneError, match="walls.x_lo.stick_layer is only allowed"):
        scene_from_dict(data)


@pytest.mark.skipif("friction_deg" not in WALL_KEYS, reason="no walls.SIDE.friction_deg key")
def test_scene_key_refused_with_wall_friction():
    with pytest.raises(SceneError, match="walls.y_lo.stick_layer = true and "
                                         "walls.y_lo.friction_deg"):
        scene_from_dict(_paper_box(y_lo={"stick_layer": True, "friction_deg": 20.0}))


def test_simulation_refuses_a_layer_the_grid_cannot_hold_before_compiling():
    from pde_powder.scene import load_scene
    from pde_powder.simulation import Simulation

    scene = load_scene("plates", ["grid.cells=[1,2,1]", "walls.y_lo.stick_layer=true",
                                  "walls.y_hi.stick_layer=true"])
    with pytest.raises(SceneError, match="walls.y_lo.stick_layer: a stick layer needs at "
                                         "least 3 cells along y"):
        Simulation(scene, progress=False)


def test_initial_state_carries_the_wall_velocity_in_the_layers():
    from pde_powder.scene import load_scene
    from pde_powder.simulation import Simulation

    scene = load_scene("paper-box", ["grid.cells=[4,6,5]", "walls.y_hi.stick_layer=true"])
    sim = Simulation(scene, progress=False)
    v = sim.state0.data[1:]
    np.testing.assert_array_equal(v[:, 1:3, -1, :], np.broadcast_to(
        np.array(scene.walls.y_hi.velocity(0.0))[:, None, None], (3, 2, 5)))
    np.testing.assert_array_equal(v[:, [0, 3], :, :], 0.0)  # against the end walls: solved
    assert "stick layer" in sim.explain()
