"""The sparse divergence and pressure gradient of the implicit pressure vs the fused
kernel's numpy twin (its continuity rate and its pressure force)."""

import numpy as np
import pytest

from pde_powder.physics import fv_kernel as K
from pde_powder.physics.pressure_ops import PressureOperators
from pde_powder.physics.rheology import pressure_np

from .test_kernel import BC_CASES, _boundaries, _material, _random_state

DX = np.array([0.004, 0.003, 0.005])


@pytest.mark.parametrize("bcs", BC_CASES)
@pytest.mark.parametrize("shape", [(5, 7, 6), (1, 4, 3)])
def test_divergence_is_the_kernels_continuity_rate(bcs, shape):
    """-D(v) equals deps/dt of the fused rate (numpy twin) on a random state."""
    rng = np.random.default_rng(11)
    state = _random_state(rng, shape)
    bc_kind, bc_par = _boundaries(bcs)
    ops = PressureOperators(shape, DX, bc_kind)
    D = ops.divergence(state[0])
    div = sum(D[a] @ state[1 + a].ravel() for a in range(3)).reshape(shape)
    rate = K.evolution_rate_np(state, 0.3, DX, np.zeros(3), _material(K.KIND_POWDER), bc_kind,
                               bc_par)[0]
    np.testing.assert_allclose(-div, rate, rtol=1e-12, atol=1e-12 * np.abs(rate).max())


@pytest.mark.parametrize("bcs", BC_CASES)
def test_gradient_is_the_kernels_pressure_force(bcs):
    """At rest, without gravity and viscosity, the twin's velocity rate is
    -G(P) / (rho_s eps)."""
    rng = np.random.default_rng(12)
    state = _random_state(rng)
    state[1:] = 0.0
    bc_kind, bc_par = _boundaries(bcs)
    bc_par[:, 0] = 0.0  # walls at rest: no viscous or advective flux from the ghosts
    mat = _material(K.KIND_POWDER)
    mat[K.MAT_VISCOUS] = 0.0
    ops = PressureOperators(state.shape[1:], DX, bc_kind)
    p = pressure_np(state[0], mat[K.MAT_FR], mat[K.MAT_EPS_MIN], mat[K.MAT_EPS_MAX],
                    mat[K.MAT_ETA], mat[K.MAT_P], mat[K.MAT_DELTA]).ravel()
    rate = K.evolution_rate_np(state, 0.3, DX, np.zeros(3), mat, bc_kind, bc_par)[1:]
    for a in range(3):
        force = -(ops.G[a] @ p).reshape(state.shape[1:])
        ref = rate[a] * mat[K.MAT_RHO_S] * state[0]
        np.testing.assert_allclose(force, ref, rtol=1e-10, atol=1e-10 * np.abs(ref).max())


@pytest.mark.parametrize("bcs", BC_CASES)
@pytest.mark.parametrize("shape", [(5, 7, 6), (1, 4, 3)])
def test_fused_grad_div_matches_its_sparse_twin_and_blocks(bcs, shape):
    """The numba kernel equals G(k D(y)) from the assembled sparse matrices, and the
    component-on-component blocks equal the operator applied to one component alone."""
    rng = np.random.default_rng(13)
    state = _random_state(rng, shape)
    bc_kind, _ = _boundaries(bcs)
    ops = PressureOperators(shape, DX, bc_kind)
    k = 1.0 + rng.random(shape)
    gd = ops.grad_div(state[0], k, 2.0)
    y = rng.standard_normal(3 * state[0].size)
    ref = gd.apply_sparse(y)
    np.testing.assert_allclose(gd.apply(y), ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())
    base = rng.standard_normal((3,) + shape)
    np.testing.assert_allclose(gd.subtract_from(y, base.copy()).ravel(), base.ravel() - ref,
                               rtol=1e-12, atol=1e-12 * np.abs(ref).max())
    n = state[0].size
    blocks = gd.diagonal_blocks()
    for a in range(3):
        ya = np.zeros(3 * n)
        ya[a * n:(a + 1) * n] = y[a * n:(a + 1) * n]
        np.testing.assert_allclose(gd.apply(ya)[a * n:(a + 1) * n], blocks[a] @ ya[a * n:(a + 1) * n],
                                   rtol=1e-11, atol=1e-11 * np.abs(ref).max())
