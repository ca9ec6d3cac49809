"""Coulomb wall friction (kind ``friction``): the compiled rule and ghost fill against their
numpy twins, the fused rate with friction walls against its twin, the stick limit, and
the scene keys."""

import math

import numpy as np
import pytest

from pde_powder.physics import fv_kernel as K
from pde_powder.physics import wall_rules as WR
from pde_powder.physics.waveforms import WAVEFORM_CODES
from pde_powder.scene import SceneError, load_scene
from tests.unit.test_kernel import _material, _random_state

R, W, F, P = WR.BC_FRICTION, WR.BC_WALL, WR.BC_FREE_SURFACE, WR.BC_PERIODIC
DX = np.array([0.004, 0.003, 0.005])
G = np.array([0.3, -0.2, -9.81])
FRICTION_CASES = [
    [R, W, R, R, R, F],  # friction on static and moving walls, a free surface on top
    [P, P, R, R, P, P],  # friction plates
    [F, R, P, P, R, F],
]


def _boundaries(kinds, tan_w=0.3):
    kind = np.array(kinds, dtype=np.int64)
    par = np.zeros((6, WR.BC_PAR_SIZE))
    par[:, 1], par[:, 5] = 1.0, 1.0
    par[2, :7] = [0.13, 1.0, 0.0, 0.0, WAVEFORM_CODES["square"], 1.76, 0.0]
    par[3, :7] = [-0.13, 0.0, 0.0, 1.0, WAVEFORM_CODES["sine"], 1.76, 0.2]
    par[4, :7] = [0.05, 0.6, 0.8, 0.0, WAVEFORM_CODES["cosine"], 1.0, 0.1]
    par[:, WR.PAR_TAN_PHI_W] = tan_w
    return kind, par


def test_friction_fraction_matches_twin_and_closed_form():
    """r = 1 while the stick traction |A + B| <= tan_w max(sigma_n, 0), else the face passes
    exactly that limit, |A + r B| = tan_w sigma_n, with r = tan_w sigma_n / |B| where A = 0."""
    rng = np.random.default_rng(3)
    n = 400
    sigma = 500.0 * rng.standard_normal(n)
    b1, b2 = 300.0 * rng.standard_normal((2, n))
    a1, a2 = 30.0 * rng.standard_normal((2, n))
    a1[: n // 2] = a2[: n // 2] = 0.0
    b1[:3] = b2[:3] = 0.0
    got = np.array([WR.friction_fraction(0.4, *x) for x in zip(sigma, a1, a2, b1, b2)])
    np.testing.assert_allclose(got, WR.friction_fraction_np(0.4, sigma, a1, a2, b1, b2),
                               rtol=1e-13, atol=1e-15)
    tau = 0.4 * np.maximum(sigma, 0.0)
    stick = (a1 + b1) ** 2 + (a2 + b2) ** 2 <= tau**2
    reach = ~stick & (a1**2 + a2**2 < tau**2)
    assert stick.sum() > 10 and reach.sum() > 10
    np.testing.assert_array_equal(got[stick | (b1**2 + b2**2 == 0)], 1.0)
    np.testing.assert_allclose(np.hypot(a1 + got * b1, a2 + got * b2)[reach], tau[reach],
                               rtol=1e-12)
    plain = reach & (a1 == 0)
    np.testing.assert_allclose(got[plain], tau[plain] / np.hypot(b1, b2)[plain], rtol=1e-14)
    assert np.all((got >= 0) & (got <= 1))


def test_friction_ghost_is_no_slip_at_r_one_and_mirror_at_zero():
    v, w = 0.37, -0.11
    assert WR.friction_ghost(1.0, v, w) == WR.ghost_value(W, False, v, w)
    assert WR.friction_ghost(0.0, v, w) == v
    r = np.array([0.0, 0.25, 1.0])
    np.testing.assert_array_equal(WR.friction_ghost_np(r, v, w),
                                  [WR.friction_ghost(x, v, w) for x in r])


@pytest.mark.parametrize("bcs", FRICTION_CASES)
def test_friction_ghost_fill_matches_numpy_twin(bcs):
    """Ghosts with random stick fractions on every friction side (edges and corners
    included) against the twin; the normal component keeps the impermeable rule."""
    rng = np.random.default_rng(4)
    state = _random_state(rng, (3, 4, 5))
    bc_kind, bc_par = _boundaries(bcs)
    shape = state.shape[1:]
    wx, wy, wz = K.friction_arrays(shape, bc_kind)
    fractions = {}
    for side in range(6):
        if bc_kind[side] == R:
            a = side // 2
            w = (wx, wy, wz)[a]
            r = rng.random(tuple(n for b, n in enumerate(shape) if b != a))
            np.moveaxis(w[2], a, 0)[-1 if side % 2 else 0] = r
            fractions[side] = r
    pad_a = np.pad(state, ((0, 0), (1, 1), (1, 1), (1, 1)))
    pad_b = pad_a.copy()
    K.fill_ghosts(pad_a, 0.7, bc_kind, bc_par, wx, wy, wz)
    K.fill_ghosts_np(pad_b, 0.7, bc_kind, bc_par, fractions)
    np.testing.assert_array_equal(pad_a, pad_b)


@pytest.mark.parametrize("kind", [K.KIND_NEWTONIAN, K.KIND_POWDER])
@pytest.mark.parametrize("bcs", FRICTION_CASES)
def test_rate_with_friction_walls_matches_numpy_twin(kind, bcs):
    """The fused rate and its face fluxes with friction walls (some faces stick, some slip)
    against the numpy twin; the friction rule itself against its twin."""
    rng = np.random.default_rng(1)
    state = _random_state(rng)
    bc_kind, bc_par = _boundaries(bcs)
    mat = _material(kind)
    shape = state.shape[1:]
    for t in (0.0, 0.3):
        a = K.evolution_rate(state, t, DX, G, mat, bc_kind, bc_par)
        b = K.evolution_rate_np(state, t, DX, G, mat, bc_kind, bc_par)
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(b).max())
    # the rule on the stick-trial state
    ref = K.friction_faces_np(state, 0.3, DX, mat, bc_kind, bc_par)
    pad = np.pad(state, ((0, 0), (1, 1), (1, 1), (1, 1)))
    K.fill_ghosts(pad, 0.3, bc_kind, bc_par)
    flat = pad.reshape((4, -1))
    pcell = np.empty(flat.shape[1])
    K.cell_pressure(flat, mat, pcell)
    ws = K.friction_arrays(shape, bc_kind)
    for a in range(3):
        K.friction_faces(flat, pcell, shape, 1.0 / DX, mat, bc_kind, bc_par, 0.3, ws[a], a)
    some_slip = False
    for side, (mu, kap, r) in ref.items():
        a = side // 2
        got = np.moveaxis(ws[a], 1 + a, 1)[:, -1 if side % 2 else 0]
        np.testing.assert_allclose(got[0], mu, rtol=1e-12)
        np.testing.assert_allclose(got[1], kap, rtol=1e-12)
        np.testing.assert_allclose(got[2], r, rtol=1e-12, atol=1e-15)
        some_slip |= bool((r < 1).any())
    assert some_slip


@pytest.mark.parametrize("bcs", FRICTION_CASES)
def test_friction_above_the_internal_limit_is_no_slip_to_the_last_bit(bcs):
    """The powder passes at most P sin(phi) at a no-slip face, so tan(phi_w) >= sin(phi)
    never slips: the rate equals the no-slip rate exactly."""
    rng = np.random.default_rng(5)
    state = _random_state(rng)
    mat = _material(K.KIND_POWDER)
    bc_kind, bc_par = _boundaries(bcs, tan_w=math.tan(math.radians(40.0)))
    no_slip = np.where(bc_kind == R, W, bc_kind)
    for t in (0.0, 0.3):
        a = K.evolution_rate(state, t, DX, G, mat, bc_kind, bc_par)
        b = K.evolution_rate(state, t, DX, G, mat, no_slip, bc_par)
        np.testing.assert_array_equal(a, b)


def test_slipping_face_passes_exactly_tan_phi_w_times_the_face_pressure():
    """The face flux (the traction the wall force adds up) of a slipping friction face is
    tan(phi_w) P(eps of the cell next to it) in magnitude, of a sticking one at most that;
    z_lo is a moving friction floor, the sides x are periodic."""
    from pde_powder.physics.materials import material_pressure_np

    rng = np.random.default_rng(12)
    state = _random_state(rng, (4, 5, 6))
    mat = _material(K.KIND_POWDER)
    bc_kind, bc_par = _boundaries([P, P, W, W, R, F], tan_w=0.2)
    shape = state.shape[1:]
    fx, fy, fz = (np.empty((4, n0, n1, n2)) for n0, n1, n2 in
                  ((shape[0] + 1,) + shape[1:], (shape[0], shape[1] + 1, shape[2]),
                   shape[:2] + (shape[2] + 1,)))
    K.face_fluxes(state, 0.3, DX, mat, bc_kind, bc_par, fx, fy, fz)
    traction = np.hypot(fz[1, :, :, 0], fz[2, :, :, 0])
    limit = 0.2 * material_pressure_np(state[0, :, :, 0], mat)
    r = K.friction_faces_np(state, 0.3, DX, mat, bc_kind, bc_par)[4][2]
    assert (r < 1).sum() > 5
    # the edges with the moving y walls have a normal-velocity part: checked away from them
    inner = np.zeros_like(r, dtype=bool)
    inner[:, 1:-1] = True
    np.testing.assert_allclose(traction[(r < 1) & inner], limit[(r < 1) & inner], rtol=1e-12)
    np.testing.assert_allclose(traction[r < 1], limit[r < 1], rtol=1e-9)
    assert np.all(traction[r == 1] <= limit[r == 1] * (1 + 1e-12))


def test_friction_slips_below_the_limit():
    """Below the limit the same state gives another rate (the test above can fail)."""
    rng = np.random.default_rng(5)
    state = _random_state(rng)
    mat = _material(K.KIND_POWDER)
    bc_kind, bc_par = _boundaries(FRICTION_CASES[0], tan_w=math.tan(math.radians(15.0)))
    no_slip = np.where(bc_kind == R, W, bc_kind)
    a = K.evolution_rate(state, 0.3, DX, G, mat, bc_kind, bc_par)
    b = K.evolution_rate(state, 0.3, DX, G, mat, no_slip, bc_par)
    assert np.abs(a - b).max() > 1e-3 * np.abs(b).max()


def test_unknown_boundary_code_is_rejected_when_the_rate_is_built():
    with pytest.raises(ValueError, match="not registered"):
        WR.check_boundary_codes([W, W, W, W, W, 7])
    bc_kind, bc_par = _boundaries([W, W, W, W, R, F], tan_w=0.0)
    with pytest.raises(ValueError, match=r"z-: tan\(phi_w\) = 0.0"):
        WR.check_boundary_codes(bc_kind, bc_par)
    bc_par[4, WR.PAR_TAN_PHI_W] = 0.3
    WR.check_boundary_codes(bc_kind, bc_par)


def _column(z_lo: str):
    return ["grid.cells=[1,1,4]", "box.size=[0.01,0.01,0.0508]",
            *(f'walls.{s}={{kind="periodic"}}' for s in ("x_lo", "x_hi", "y_lo", "y_hi")),
            f"walls.z_lo={z_lo}"]


@pytest.mark.parametrize("value", [0, 0.0, -5, 90, 95.0, "'steep'", "nan", "inf"])
def test_bad_friction_deg_is_a_scene_error_naming_key_and_range(value):
    with pytest.raises(SceneError, match=r"walls\.z_lo\.friction_deg.*\(0, 90\)"):
        load_scene("paper-box", _column(f'{{kind="no_slip", friction_deg={value}}}'))


def test_friction_deg_only_on_no_slip_and_moving_walls():
    with pytest.raises(SceneError, match=r"walls\.z_hi\.friction_deg is only allowed"):
        load_scene("paper-box", _column('{kind="no_slip"}')
                   + ['walls.z_hi={kind="free_surface", friction_deg=20}'])
    s = load_scene("paper-box", _column('{kind="no_slip", friction_deg=20}'))
    assert s.walls.z_lo.friction_deg == 20.0
    s = load_scene("paper-box", _column('{kind="moving", speed=0.1, waveform="constant", '
                                        'friction_deg=12.5}'))
    assert s.walls.z_lo.friction_deg == 12.5 and s.walls.z_lo.moving
    assert load_scene("paper-box", _column('{kind="no_slip"}')).walls.z_lo.friction_deg is None


def test_friction_deg_survives_the_toml_round_trip():
    from pde_powder.scene.toml_io import scene_from_toml, scene_to_toml

    scene = load_scene("paper-box", _column('{kind="no_slip", friction_deg=20}'))
    text = scene_to_toml(scene)
    assert text.count("friction_deg") == 1
    assert scene_from_toml(text) == scene


def test_friction_wall_packs_the_friction_code_and_tan():
    from pde_powder.model import PowderFlowPDE, make_grid

    scene = load_scene("paper-box", _column('{kind="moving", speed=0.1, waveform="constant", '
                                            'friction_deg=20}'))
    dx, kind, par = PowderFlowPDE.from_scene(scene).kernel_codes(make_grid(scene))
    assert kind[4] == R and kind[5] == F
    assert par[4, WR.PAR_TAN_PHI_W] == pytest.approx(math.tan(math.radians(20.0)), rel=1e-15)
    assert par[4, 0] == 0.1


# ---------------------------------------------------------------------------
# frozen-viscosity operators (semi-implicit stepper)
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("kind", [K.KIND_NEWTONIAN, K.KIND_POWDER])
@pytest.mark.parametrize("bcs", FRICTION_CASES)
def test_viscous_force_with_friction_is_the_viscous_part_of_the_rate(kind, bcs):
    """With (mu, kap, r) from the same state, the frozen operator's force equals
    rho_s eps (rate - rate without viscous stress) of the numpy twin; it is affine in v
    (walls at rest + walls alone), the split the stepper relies on."""
    from pde_powder.physics import viscous_ops as V

    rng = np.random.default_rng(5)
    state = _random_state(rng)
    bc_kind, bc_par = _boundaries(bcs)
    mat = _material(kind)
    faces = V.face_arrays(state.shape[1:])
    V.face_viscosities(state, 0.3, DX, mat, bc_kind, bc_par, *faces)
    assert min(f[2].min() for f in faces) < 1.0  # some friction faces slip
    f = V.viscous_force(state[1:], 0.3, DX, bc_kind, bc_par, *faces)
    no_visc = mat.copy()
    no_visc[K.MAT_VISCOUS] = 0.0
    ref = mat[K.MAT_RHO_S] * state[0] * (
        K.evolution_rate_np(state, 0.3, DX, G, mat, bc_kind, bc_par)[1:]
        - K.evolution_rate_np(state, 0.3, DX, G, no_visc, bc_kind, bc_par)[1:])
    np.testing.assert_allclose(f, ref, rtol=1e-11, atol=1e-11 * np.abs(ref).max())
    lin = V.viscous_force(state[1:], 0.3, DX, bc_kind, V.homogeneous_bc_par(bc_par), *faces)
    aff = V.viscous_force(np.zeros_like(state[1:]), 0.3, DX, bc_kind, bc_par, *faces)
    np.testing.assert_allclose(f, lin + aff, rtol=1e-12, atol=1e-12 * np.abs(f).max())


def _robin_faces(rng, shape, bc_kind):
    """Face arrays: mu 1.3 Pa s, kap 0, r random on friction faces and 1 elsewhere."""
    from pde_powder.physics import viscous_ops as V

    faces = V.face_arrays(shape)
    for a, f in enumerate(faces):
        f[0], f[1] = 1.3, 0.0
        for upper in (False, True):
            if bc_kind[2 * a + int(upper)] == R:
                end = np.moveaxis(f[2], a, 0)
                end[-1 if upper else 0] = rng.random(end.shape[1:])
    return faces


def test_friction_rows_of_the_compact_matrix_match_the_operator_and_a_dense_reference():
    """For v_x varying along y and z only (no cross couplings, kap = 0) the compact matrix
    with Robin rows (wall factor 2 r) is the matrix-free operator (walls at rest), and its
    boundary diagonal entries equal the hand-built Robin stencil
    eps + s mu / dx^2 (sum of interior faces + 2 r at a friction face + 2 at a no-slip one)."""
    from pde_powder.physics import viscous_ops as V
    from pde_powder.stepping.preconditioners import compact_diagonal, compact_matrices

    rng = np.random.default_rng(9)
    shape = (4, 6, 5)
    bc_kind, bc_par = _boundaries(FRICTION_CASES[0])
    par_h = V.homogeneous_bc_par(bc_par)
    faces = _robin_faces(rng, shape, bc_kind)
    eps = 0.5 + 0.1 * rng.random(shape)
    v = np.zeros((3,) + shape)
    v[0] = np.broadcast_to(rng.standard_normal(shape[1:]), shape)
    scale = 1e-3
    full = eps * v - scale * V.viscous_force(v, 0.0, DX, bc_kind, par_h, *faces)
    mats = compact_matrices(eps, DX, faces, scale, bc_kind)
    np.testing.assert_allclose((mats[0] @ v[0].ravel()).reshape(shape), full[0], rtol=1e-12,
                               atol=1e-12 * np.abs(full[0]).max())
    # dense reference of the diagonal of component x (tangential to y and z walls)
    s = scale * 1.3 / DX**2
    ref = eps.copy()
    ry_lo = np.moveaxis(faces[1][2], 1, 0)[0]
    ry_hi = np.moveaxis(faces[1][2], 1, 0)[-1]
    rz_lo = faces[2][2][:, :, 0]
    for i in range(shape[0]):
        for j in range(shape[1]):
            for k in range(shape[2]):
                d = 0.0
                # x faces: v_x is normal there, kap + mu/3 enters (kap = 0): 4/3 mu
                d += (4.0 / 3.0) * s[0] * ((2.0 if i == 0 else 1.0) + (2.0 if i == 3 else 1.0))
                d += s[1] * ((2 * ry_lo[i, k] if j == 0 else 1.0)
                             + (2 * ry_hi[i, k] if j == 5 else 1.0))
                d += s[2] * ((2 * rz_lo[i, j] if k == 0 else 1.0) + (0.0 if k == 4 else 1.0))
                ref[i, j, k] += d
    np.testing.assert_allclose(mats[0].diagonal().reshape(shape), ref, rtol=1e-13)
    np.testing.assert_allclose(compact_diagonal(eps, DX, faces, scale, bc_kind)[0], ref,
                               rtol=1e-13)


def test_sgs_weights_and_diagonal_with_friction_rows_match_the_compact_diagonal():
    from pde_powder.stepping.gauss_seidel import (
        diagonal_from_weights,
        face_weights,
        face_weights_numpy,
    )
    from pde_powder.stepping.preconditioners import compact_diagonal, wall_factors

    rng = np.random.default_rng(11)
    shape = (4, 6, 5)
    bc_kind, _ = _boundaries(FRICTION_CASES[0])
    faces = _robin_faces(rng, shape, bc_kind)
    for f in faces:
        f[0], f[1] = rng.random(f.shape[1:]), rng.random(f.shape[1:])
    eps = 0.5 + 0.1 * rng.random(shape)
    s = 1e-3 / DX**2
    w = face_weights(faces, s)
    for a, b in zip(w, face_weights_numpy(faces, s)):
        np.testing.assert_allclose(a, b, rtol=1e-14)
    periodic = np.array([bc_kind[2 * a] == P for a in range(3)])
    diag = np.empty((3,) + shape)
    diagonal_from_weights(eps, *w, wall_factors(bc_kind), periodic, diag)
    np.testing.assert_allclose(diag, compact_diagonal(eps, DX, faces, 1e-3, bc_kind),
                               rtol=1e-13)


def test_explain_names_the_friction_walls():
    from pde_powder.explain import explain
    from pde_powder.simulation import Simulation

    scene = load_scene("paper-box", _column('{kind="no_slip", friction_deg=20}')
                       + ['run.stepper="runge-kutta"', "run.t_end=0.01", "run.save_every=0.01"])
    text = explain(Simulation(scene, progress=False))
    line = next(x for x in text.splitlines() if x.strip().startswith("z_lo"))
    assert "Coulomb friction phi_w = 20 deg" in line and "tan 0.364" in line
    assert "friction" not in next(x for x in text.splitlines() if x.strip().startswith("z_hi"))


def test_reduced_variant_with_a_friction_floor_matches_the_numpy_twin():
    """The column's variant (x, y one periodic cell each, v_y not evolved, Stokes flow)
    with a moving friction floor against the twin with the same switches."""
    from pde_powder.physics.rate_variants import RateTerms, specialised_rate

    rng = np.random.default_rng(13)
    state = _random_state(rng, (1, 1, 8))
    state[2] = 0.0
    bc_kind, bc_par = _boundaries([P, P, P, P, R, F], tan_w=0.2)
    bc_par[4, :4] = [0.13, 1.0, 0.0, 0.0]
    mat = _material(K.KIND_POWDER)
    terms = RateTerms(powder=True, advection=False, axes=(False, False, True),
                      periodic=(True, True, False), components=(True, False, True))
    g = np.array([0.3, 0.0, -9.81])  # nothing drives v_y
    got = specialised_rate(terms)(state, 0.3, DX, g, mat, bc_kind, bc_par)
    ref = K.evolution_rate_np(state, 0.3, DX, g, mat, bc_kind, bc_par, advection=False)
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())
    assert K.friction_faces_np(state, 0.3, DX, mat, bc_kind, bc_par)[4][2].min() < 1


def test_newton_tangent_freezes_the_friction_faces():
    """face_tangents writes the (mu, kap, r) of face_viscosities and a zero flow direction
    on friction faces, so the tangent there is the frozen Robin operator."""
    from pde_powder.physics import viscous_ops as V

    rng = np.random.default_rng(14)
    state = _random_state(rng)
    bc_kind, bc_par = _boundaries(FRICTION_CASES[0], tan_w=0.2)
    mat = _material(K.KIND_POWDER)
    a, b = V.face_arrays(state.shape[1:]), V.face_arrays(state.shape[1:])
    tangents = V.tangent_arrays(state.shape[1:])
    V.face_viscosities(state, 0.3, DX, mat, bc_kind, bc_par, *a)
    V.face_tangents(state, 0.3, DX, mat, bc_kind, bc_par, *b, *tangents)
    for fa, fb in zip(a, b):
        np.testing.assert_array_equal(fa, fb)
    for side in range(6):
        if bc_kind[side] == R:
            ax = side // 2
            end = np.moveaxis(tangents[ax], 1 + ax, 1)[:, -1 if side % 2 else 0]
            assert np.all(end == 0.0)
            assert np.moveaxis(a[ax][2], ax, 0)[-1 if side % 2 else 0].min() < 1
    assert np.abs(tangents[1]).max() > 0  # the other faces keep their flow direction


def test_pypde_operators_of_a_friction_wall_warn_and_apply_the_stick_limit():
    import warnings

    import pde

    from pde_powder.boundaries import MovingWallBC

    grid = pde.CartesianGrid([(0, 1), (0, 1), (0, 1)], [2, 3, 4])
    bc = MovingWallBC(grid, 2, False, speed=0.1, waveform="constant", friction_deg=20.0)
    kind, par = bc.kernel_code()
    assert kind == R and par[WR.PAR_TAN_PHI_W] == pytest.approx(math.tan(math.radians(20)))
    plain = MovingWallBC(grid, 2, False, speed=0.1, waveform="constant")
    assert plain.kernel_code()[0] == W
    rng = np.random.default_rng(15)
    full = rng.standard_normal((3, 4, 5, 6))
    ref = full.copy()
    plain.set_ghost_cells(ref)
    with pytest.warns(UserWarning, match="stick limit"):
        bc.set_ghost_cells(full)
    np.testing.assert_array_equal(full, ref)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert bc.copy() == bc and bc.copy().friction_deg == 20.0
    with pytest.raises(ValueError, match="friction_deg"):
        MovingWallBC(grid, 2, False, speed=0.1, waveform="constant", friction_deg=90.0)
