"""Frozen-viscosity operator of the semi-implicit stepper vs the fused kernel's numpy twin."""

import numpy as np
import pytest

from pde_powder.physics import fv_kernel as K
from pde_powder.physics import viscous_ops as V

from .test_kernel import BC_CASES, _boundaries, _material, _random_state


@pytest.mark.parametrize("kind", [K.KIND_NEWTONIAN, K.KIND_POWDER])
@pytest.mark.parametrize("bcs", BC_CASES)
def test_viscous_force_is_the_viscous_part_of_the_rate(kind, bcs):
    """With viscosities from the same state, f_visc = rho_s eps (rate - rate without viscous
    stress), the latter two from the independent numpy twin."""
    rng = np.random.default_rng(5)
    state = _random_state(rng)
    dx = np.array([0.004, 0.003, 0.005])
    g = np.array([0.3, -0.2, -9.81])
    bc_kind, bc_par = _boundaries(bcs)
    mat = _material(kind)
    faces = V.face_arrays(state.shape[1:])
    V.face_viscosities(state, 0.3, dx, mat, bc_kind, bc_par, *faces)
    f = V.viscous_force(state[1:], 0.3, dx, bc_kind, bc_par, *faces)
    no_visc = mat.copy()
    no_visc[K.MAT_VISCOUS] = 0.0
    ref = mat[K.MAT_RHO_S] * state[0] * (
        K.evolution_rate_np(state, 0.3, dx, g, mat, bc_kind, bc_par)[1:]
        - K.evolution_rate_np(state, 0.3, dx, g, no_visc, bc_kind, bc_par)[1:])
    np.testing.assert_allclose(f, ref, rtol=1e-11, atol=1e-11 * np.abs(ref).max())


def test_viscous_force_is_affine_in_v():
    """f(v; walls) = f(v; walls at rest) + f(0; walls): the split the stepper relies on."""
    rng = np.random.default_rng(6)
    state = _random_state(rng)
    dx = np.array([0.004, 0.003, 0.005])
    bc_kind, bc_par = _boundaries(BC_CASES[0])
    faces = V.face_arrays(state.shape[1:])
    V.face_viscosities(state, 0.3, dx, _material(K.KIND_POWDER), bc_kind, bc_par, *faces)
    v = state[1:]
    full = V.viscous_force(v, 0.3, dx, bc_kind, bc_par, *faces)
    lin = V.viscous_force(v, 0.3, dx, bc_kind, V.homogeneous_bc_par(bc_par), *faces)
    aff = V.viscous_force(np.zeros_like(v), 0.3, dx, bc_kind, bc_par, *faces)
    np.testing.assert_allclose(full, lin + aff, rtol=1e-12, atol=1e-12 * np.abs(full).max())
    assert np.abs(aff).max() > 0  # the moving walls do contribute


def test_anderson_update_solves_a_linear_fixed_point_exactly():
    """For an affine map G(x) = A x + c (contraction), Anderson(m) with m >= dim converges in
    at most dim + 1 steps, unlike plain Picard."""
    from pde_powder.stepping.semi_implicit import _anderson_update

    rng = np.random.default_rng(7)
    A = 0.9 * np.diag([0.99, 0.5, -0.7])
    c = rng.standard_normal(3)
    exact = np.linalg.solve(np.eye(3) - A, c)
    x, xs, fs = np.zeros(3), [], []
    for _ in range(5):
        g = A @ x + c
        x = _anderson_update(x, g, g - x, xs, fs, depth=4)
    np.testing.assert_allclose(x, exact, rtol=1e-10)
    y = np.zeros(3)
    for _ in range(5):
        y = A @ y + c
    assert np.abs(y - exact).max() > 1e-2  # plain Picard is far from it


def test_anderson_update_equals_the_tall_least_squares_and_survives_collinear_history():
    """The normal-equation solve equals the direct least squares of type-II Anderson
    (np.linalg.lstsq on the n x k difference matrix) on a well-conditioned history, and a
    history with two equal residual differences (a singular Gram matrix) still gives a
    finite update that the direct solve's minimum-norm answer agrees with."""
    from pde_powder.stepping.semi_implicit import _anderson_update

    rng = np.random.default_rng(11)
    n = 500
    for collinear in (False, True):
        xs = [rng.standard_normal(n) for _ in range(4)]
        fs = [rng.standard_normal(n) for _ in range(4)]
        if collinear:
            fs[3] = fs[2] + (fs[2] - fs[1])  # dF columns 1 and 2 equal
        x, resid = rng.standard_normal(n), rng.standard_normal(n)
        g_x = x + resid
        # the history after the call: the oldest entry dropped, (x, resid) appended
        hx, hf = xs[1:] + [x], fs[1:] + [resid]
        dX = np.stack([b - a for a, b in zip(hx[:-1], hx[1:])], axis=1)
        dF = np.stack([b - a for a, b in zip(hf[:-1], hf[1:])], axis=1)
        gamma = np.linalg.lstsq(dF, resid, rcond=None)[0]
        ref = g_x - (dX + dF) @ gamma
        got = _anderson_update(x, g_x, resid, list(xs), list(fs), depth=3)
        assert np.all(np.isfinite(got))
        np.testing.assert_allclose(got, ref, rtol=1e-8, atol=1e-8 * np.abs(ref).max())


def test_compact_preconditioner_matrix_is_the_operator_on_one_component_shear():
    """For v = (v_x(y, z), 0, 0) with a constant viscosity every cross term vanishes, so the
    compact matrix of the x component applied to v_x equals eps v - s f(v) of the full
    matrix-free operator (walls at rest), boundary rows included."""
    from pde_powder.stepping.preconditioners import compact_matrices

    rng = np.random.default_rng(9)
    shape = (4, 6, 5)
    dx = np.array([0.004, 0.003, 0.005])
    bc_kind, bc_par = _boundaries(BC_CASES[0])
    par_h = V.homogeneous_bc_par(bc_par)
    faces = V.face_arrays(shape)
    for f in faces:
        f[0] = 1.3  # mu
        f[1] = 0.0  # kap
    eps = 0.5 + 0.1 * rng.random(shape)
    v = np.zeros((3,) + shape)
    v[0] = np.broadcast_to(rng.standard_normal(shape[1:]), shape)
    scale = 1e-3
    full = eps * v - scale * V.viscous_force(v, 0.0, dx, bc_kind, par_h, *faces)
    mats = compact_matrices(eps, dx, faces, scale, bc_kind)
    np.testing.assert_allclose((mats[0] @ v[0].ravel()).reshape(shape), full[0], rtol=1e-12,
                               atol=1e-12 * np.abs(full[0]).max())


def test_preconditioner_names_match_the_scene_schema():
    from pde_powder.scene.schema import PRECONDITIONER_NAMES
    from pde_powder.stepping.preconditioners import PRECONDITIONERS

    assert set(PRECONDITIONER_NAMES) == set(PRECONDITIONERS)


@pytest.mark.parametrize("bcs", BC_CASES)
def test_compact_diagonal_is_the_diagonal_of_the_compact_matrices(bcs):
    from pde_powder.stepping.preconditioners import compact_diagonal, compact_matrices

    rng = np.random.default_rng(10)
    shape = (4, 1, 5) if bcs[2] == K.BC_PERIODIC else (4, 6, 5)
    dx = np.array([0.004, 0.003, 0.005])
    bc_kind, _ = _boundaries(bcs)
    faces = V.face_arrays(shape)
    for f in faces:
        f[...] = rng.random(f.shape)
    eps = 0.5 + 0.1 * rng.random(shape)
    diag = compact_diagonal(eps, dx, faces, 1e-3, bc_kind)
    for c, m in enumerate(compact_matrices(eps, dx, faces, 1e-3, bc_kind)):
        np.testing.assert_allclose(diag[c].ravel(), m.diagonal(), rtol=1e-13)


def test_viscous_force_into_reused_buffers_matches_fresh_arrays():
    """The stepper's reused work arrays (here pre-filled with NaN, then reused for a second
    velocity) give the same force as fresh arrays: nothing stale is read."""
    rng = np.random.default_rng(10)
    state = _random_state(rng)
    dx = np.array([0.004, 0.003, 0.005])
    bc_kind, bc_par = _boundaries(BC_CASES[0])
    faces = V.face_arrays(state.shape[1:])
    V.face_viscosities(state, 0.3, dx, _material(K.KIND_POWDER), bc_kind, bc_par, *faces)
    work = V.force_buffers(state.shape[1:])
    for w in work:
        w[...] = np.nan
    for v in (state[1:], rng.standard_normal(state[1:].shape)):
        got = V.viscous_force_into(v, 0.3, dx, bc_kind, bc_par, *faces, *work).copy()
        np.testing.assert_array_equal(got, V.viscous_force(v, 0.3, dx, bc_kind, bc_par, *faces))


@pytest.mark.parametrize("bcs", BC_CASES)
def test_implicit_operator_into_is_eps_v_minus_scale_force(bcs):
    """The stepper's one-pass momentum operator equals its numpy twin ``eps v - s f(v)``
    (f from :func:`viscous_force`, itself checked against the fused kernel's twin above),
    with NaN-filled work arrays."""
    rng = np.random.default_rng(12)
    shape = (4, 1, 5) if bcs[2] == K.BC_PERIODIC else (4, 6, 5)
    state = _random_state(rng, shape)
    dx = np.array([0.004, 0.003, 0.005])
    bc_kind, bc_par = _boundaries(bcs)
    faces = V.face_arrays(shape)
    V.face_viscosities(state, 0.3, dx, _material(K.KIND_POWDER), bc_kind, bc_par, *faces)
    work = V.force_buffers(shape)
    for w in work:
        w[...] = np.nan
    v = rng.standard_normal(state[1:].shape)
    scale = 2e-7
    got = V.implicit_operator_into(v, state[0], scale, 0.3, dx, bc_kind, bc_par, *faces,
                                   *work[:4], np.full_like(v, np.nan))
    ref = state[0] * v - scale * V.viscous_force(v, 0.3, dx, bc_kind, bc_par, *faces)
    np.testing.assert_allclose(got, ref, rtol=1e-13, atol=1e-13 * np.abs(ref).max())


def _viscous_force_np(state, t, dx, mat, bc_kind, bc_par):
    """Nonlinear viscous force of ``state`` from the fused kernel's numpy twin (Pa/m)."""
    no_visc = mat.copy()
    no_visc[K.MAT_VISCOUS] = 0.0
    g = np.zeros(3)
    return mat[K.MAT_RHO_S] * state[0] * (
        K.evolution_rate_np(state, t, dx, g, mat, bc_kind, bc_par)[1:]
        - K.evolution_rate_np(state, t, dx, g, no_visc, bc_kind, bc_par)[1:])


@pytest.mark.parametrize("kind", [K.KIND_NEWTONIAN, K.KIND_POWDER])
@pytest.mark.parametrize("bcs", BC_CASES)
def test_tangent_operator_is_the_derivative_of_the_viscous_force(kind, bcs):
    """Newton's operator ``eps y - s f'(v) y`` equals ``eps y - s`` times the central
    difference of the nonlinear viscous force of the fused kernel's numpy twin, to the
    difference's O(h^2); with NaN-filled work arrays."""
    rng = np.random.default_rng(21)
    shape = (4, 1, 5) if bcs[2] == K.BC_PERIODIC else (4, 6, 5)
    state = _random_state(rng, shape)
    dx = np.array([0.004, 0.003, 0.005])
    bc_kind, bc_par = _boundaries(bcs)
    mat = _material(kind)
    faces = V.face_arrays(shape)
    tangents = V.tangent_arrays(shape)
    V.face_tangents(state, 0.3, dx, mat, bc_kind, bc_par, *faces, *tangents)
    work = V.force_buffers(shape)
    for w in work:
        w[...] = np.nan
    y = rng.standard_normal(state[1:].shape)
    scale = 2e-4
    got = V.tangent_operator_into(y, state[0], scale, 0.3, dx, bc_kind,
                                  V.homogeneous_bc_par(bc_par), *faces, *tangents, *work[:4],
                                  np.full_like(y, np.nan))
    h = 1e-5
    plus, minus = state.copy(), state.copy()
    plus[1:] += h * y
    minus[1:] -= h * y
    d_force = (_viscous_force_np(plus, 0.3, dx, mat, bc_kind, bc_par)
               - _viscous_force_np(minus, 0.3, dx, mat, bc_kind, bc_par)) / (2 * h)
    ref = state[0] * y - scale * d_force
    np.testing.assert_allclose(got, ref, rtol=1e-6, atol=1e-7 * np.abs(ref).max())
    # and it is not the frozen-viscosity (Picard) operator, whose difference is O(1)
    picard = V.implicit_operator_into(y, state[0], scale, 0.3, dx, bc_kind,
                                      V.homogeneous_bc_par(bc_par), *faces, *work[:4],
                                      np.empty_like(y))
    gap = np.abs(picard - ref).max() / np.abs(scale * d_force).max()
    assert (gap > 1e-2) if kind == K.KIND_POWDER else (gap < 1e-9)


def test_tangent_annihilates_the_velocity_of_a_rate_independent_law():
    """With gdot_min = 0 and the walls at rest the frictional force is homogeneous of degree
    0 in v (f(c v) = f(v)), so by Euler's theorem f'(v) v = 0: the Newton operator maps v
    to eps v, while the frozen-viscosity operator does not. :func:`face_tangents` also
    writes the same (mu, kap) as :func:`face_viscosities`."""
    rng = np.random.default_rng(22)
    state = _random_state(rng)
    dx = np.array([0.004, 0.003, 0.005])
    bc_kind, bc_par = _boundaries(BC_CASES[0])
    rest = V.homogeneous_bc_par(bc_par)
    mat = _material(K.KIND_POWDER)
    mat[K.MAT_GDOT_MIN] = 0.0
    a, b = V.face_arrays(state.shape[1:]), V.face_arrays(state.shape[1:])
    tangents = V.tangent_arrays(state.shape[1:])
    V.face_viscosities(state, 0.3, dx, mat, bc_kind, rest, *a)
    V.face_tangents(state, 0.3, dx, mat, bc_kind, rest, *b, *tangents)
    for fa, fb in zip(a, b):
        np.testing.assert_array_equal(fa, fb)
    work = V.force_buffers(state.shape[1:])
    v, eps, scale = state[1:], state[0], 2e-4
    newton = V.tangent_operator_into(v, eps, scale, 0.3, dx, bc_kind, rest, *b, *tangents,
                                     *work[:4], np.empty_like(v))
    force = np.abs(scale * V.viscous_force(v, 0.3, dx, bc_kind, rest, *b)).max()
    assert np.abs(newton - eps * v).max() < 1e-10 * force
    picard = V.implicit_operator_into(v, eps, scale, 0.3, dx, bc_kind, rest, *b, *work[:4],
                                      np.empty_like(v))
    assert np.abs(picard - eps * v).max() > 0.5 * force


def test_nonlinear_solver_names_match_the_scene_schema():
    from pde_powder.scene.schema import NONLINEAR_SOLVERS
    from pde_powder.stepping.semi_implicit import SemiImplicitSolver

    assert set(NONLINEAR_SOLVERS) == set(SemiImplicitSolver.NONLINEAR)
