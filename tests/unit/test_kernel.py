"""The fused numba kernel against its independent numpy twin, and its invariants."""

import numpy as np
import pytest

from pde_powder.physics import fv_kernel as K
from pde_powder.physics.waveforms import WAVEFORM_CODES, waveform_value, waveform_value_np


def _material(kind):
    mat = np.zeros(K.MAT_SIZE)
    mat[K.MAT_KIND] = kind
    mat[K.MAT_RHO_S] = 1400.0
    mat[K.MAT_MU_N], mat[K.MAT_C], mat[K.MAT_EPS0] = 1.41, 2.6, 0.56
    mat[K.MAT_FR], mat[K.MAT_EPS_MIN], mat[K.MAT_EPS_MAX] = 1000.0, 0.5, 0.64
    mat[K.MAT_ETA], mat[K.MAT_P], mat[K.MAT_DELTA] = 3.0, 3.0, 0.01
    mat[K.MAT_SIN_PHI], mat[K.MAT_GDOT_MIN], mat[K.MAT_MU_CAP] = 0.5, 1e-3, 0.0
    mat[K.MAT_VISCOUS] = 1.0
    return mat


def _boundaries(kinds):
    kind = np.array(kinds, dtype=np.int64)
    par = np.zeros((6, 7))
    par[:, 1], par[:, 5] = 1.0, 1.0
    par[2] = [0.13, 1.0, 0.0, 0.0, WAVEFORM_CODES["square"], 1.76, 0.0]
    par[3] = [-0.13, 0.0, 0.0, 1.0, WAVEFORM_CODES["sine"], 1.76, 0.2]
    par[4] = [0.05, 0.6, 0.8, 0.0, WAVEFORM_CODES["cosine"], 1.0, 0.1]
    return kind, par


W, F, P = K.BC_WALL, K.BC_FREE_SURFACE, K.BC_PERIODIC
BC_CASES = [
    [W, W, W, W, W, F],  # the device: static/moving walls and a free surface
    [P, P, W, W, P, P],  # plates
    [P, P, P, P, P, P],  # fully periodic
    [F, W, P, P, W, F],
]


def _random_state(rng, shape=(5, 7, 6)):
    state = np.empty((4,) + shape)
    state[0] = 0.55 + 0.05 * rng.random(shape)
    state[1:] = 0.1 * rng.standard_normal((3,) + shape)
    return state


@pytest.mark.parametrize("kind", [K.KIND_NEWTONIAN, K.KIND_POWDER])
@pytest.mark.parametrize("bcs", BC_CASES)
def test_numba_rate_matches_numpy_twin(kind, bcs):
    rng = np.random.default_rng(1)
    state = _random_state(rng)
    dx = np.array([0.004, 0.003, 0.005])
    g = np.array([0.3, -0.2, -9.81])
    bc_kind, bc_par = _boundaries(bcs)
    mat = _material(kind)
    for t in (0.0, 0.3, 1.1):
        a = K.evolution_rate(state, t, dx, g, mat, bc_kind, bc_par)
        b = K.evolution_rate_np(state, t, dx, g, mat, bc_kind, bc_par)
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(b).max())


@pytest.mark.parametrize("bcs", BC_CASES)
def test_ghost_cells_match_numpy_twin(bcs):
    rng = np.random.default_rng(2)
    state = _random_state(rng, (3, 4, 5))
    bc_kind, bc_par = _boundaries(bcs)
    pad_a = np.pad(state, ((0, 0), (1, 1), (1, 1), (1, 1)))
    pad_b = pad_a.copy()
    K.fill_ghosts(pad_a, 0.7, bc_kind, bc_par)
    K.fill_ghosts_np(pad_b, 0.7, bc_kind, bc_par)
    np.testing.assert_array_equal(pad_a, pad_b)


def test_wall_faces_see_the_wall_velocity_and_periodic_edges_wrap():
    """Face value (ghost + interior)/2 equals the wall velocity; periodic corners wrap."""
    rng = np.random.default_rng(3)
    state = _random_state(rng, (4, 5, 3))
    bc_kind, bc_par = _boundaries([P, P, W, W, P, P])
    pad = np.pad(state, ((0, 0), (1, 1), (1, 1), (1, 1)))
    t = 0.3
    K.fill_ghosts(pad, t, bc_kind, bc_par)
    s_lo = waveform_value_np(WAVEFORM_CODES["square"], t, 1.76, 0.0)
    face_lo = 0.5 * (pad[1:, :, 0, :] + pad[1:, :, 1, :])
    np.testing.assert_allclose(face_lo[0], 0.13 * s_lo, atol=1e-15)
    np.testing.assert_allclose(face_lo[1:], 0.0, atol=1e-15)
    # x is periodic: the x-ghost layer (including its y-ghost edge) is the image of x = n
    np.testing.assert_array_equal(pad[:, 0], pad[:, -2])
    np.testing.assert_array_equal(pad[:, -1], pad[:, 1])


@pytest.mark.parametrize("kind", [K.KIND_NEWTONIAN, K.KIND_POWDER])
def test_mass_rate_vanishes_on_closed_box(kind):
    """The continuity fluxes telescope: sum(deps/dt) = 0 up to round-off."""
    rng = np.random.default_rng(4)
    state = _random_state(rng, (6, 8, 5))
    dx = np.array([0.004, 0.003, 0.005])
    bc_kind, bc_par = _boundaries([W, W, W, W, W, F])
    rate = K.evolution_rate(state, 0.2, dx, np.array([0, 0, -9.81]), _material(kind), bc_kind, bc_par)
    scale = np.abs(rate[0]).sum()
    assert scale > 1.0  # the test is not vacuous
    assert abs(rate[0].sum()) < 1e-13 * scale


def test_uniform_rest_state_has_only_gravity():
    """At rest with uniform eps, static walls: dv/dt = g exactly, deps/dt = 0."""
    state = np.zeros((4, 3, 4, 5))
    state[0] = 0.57
    g = np.array([0.0, 0.0, -9.81])
    bc_kind, bc_par = _boundaries([W, W, W, W, W, F])
    bc_par[:, 0] = 0.0  # every wall at rest
    for kind in (K.KIND_NEWTONIAN, K.KIND_POWDER):
        rate = K.evolution_rate(state, 0.1, np.array([0.01, 0.01, 0.01]), g, _material(kind),
                                bc_kind, bc_par)
        np.testing.assert_allclose(rate[0], 0.0, atol=1e-14)
        np.testing.assert_allclose(rate[1:3], 0.0, atol=1e-12)
        np.testing.assert_allclose(rate[3], -9.81, rtol=1e-12)


def test_linear_shear_is_a_steady_newtonian_solution():
    """Couette flow v_x = U y / L between walls at 0 and U: zero rate (exact for linear v)."""
    ny = 8
    L = 0.08
    dy = L / ny
    y = (np.arange(ny) + 0.5) * dy
    U = 0.1
    state = np.zeros((4, 1, ny, 1))
    state[0] = 1.0
    state[1, 0, :, 0] = U * y / L
    kind = np.array([P, P, W, W, P, P], dtype=np.int64)
    par = np.zeros((6, 7))
    par[:, 1], par[:, 5] = 1.0, 1.0
    par[3] = [U, 1.0, 0.0, 0.0, WAVEFORM_CODES["constant"], 1.0, 0.0]
    mat = _material(K.KIND_NEWTONIAN)
    mat[K.MAT_EPS0] = 1.0
    rate = K.evolution_rate(state, 0.5, np.array([0.01, dy, 0.01]), np.zeros(3), mat, kind, par)
    np.testing.assert_allclose(rate, 0.0, atol=1e-12)


@pytest.mark.parametrize("name", sorted(WAVEFORM_CODES))
def test_waveform_twins_agree(name):
    code = WAVEFORM_CODES[name]
    ts = np.concatenate([np.linspace(-1.0, 4.0, 101), [0.0, 0.88, 1.76, 2.64]])
    vals_np = waveform_value_np(code, ts, 1.76, 0.0)
    vals_nb = np.array([waveform_value(code, float(t), 1.76, 0.0) for t in ts])
    np.testing.assert_array_equal(vals_nb, vals_np)


def test_square_wave_values():
    code = WAVEFORM_CODES["square"]
    T = 1.76
    assert waveform_value(code, 0.0, T, 0.0) == 1.0  # the run starts: value just after
    assert waveform_value(code, 0.3, T, 0.0) == 1.0
    assert waveform_value(code, 0.88, T, 0.0) == 0.0  # mean at a switch
    assert waveform_value(code, 1.0, T, 0.0) == -1.0
    assert waveform_value(code, 1.76, T, 0.0) == 0.0
    assert waveform_value(code, 1.9, T, 0.0) == 1.0
