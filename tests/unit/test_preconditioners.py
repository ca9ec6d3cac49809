"""The AMG preconditioner's own V-cycle against pyamg's solver loop, the SGS kernel against
its twin, and the preconditioners with the implicit-pressure blocks."""

import numpy as np
import pyamg
import pytest
import scipy.sparse as sp

from pde_powder.physics import fv_kernel as K
from pde_powder.physics import viscous_ops as V
from pde_powder.physics.pressure_ops import PressureOperators
from pde_powder.stepping.gauss_seidel import (block_sgs_numpy, diagonal_from_weights, face_weights,
                                               face_weights_numpy)
from pde_powder.stepping.preconditioners import (AMGPreconditioner, JacobiPreconditioner,
                                                 SGSPreconditioner, compact_diagonal,
                                                 compact_matrices, wall_factors)

from .test_kernel import BC_CASES, _boundaries, _material, _random_state

DX = np.array([0.004, 0.003, 0.005])


def _powder_faces(shape, bcs, seed):
    """A random powder state, its boundary codes and its face viscosities (Pa s)."""
    rng = np.random.default_rng(seed)
    state = _random_state(rng, shape)
    bc_kind, bc_par = _boundaries(bcs)
    faces = V.face_arrays(shape)
    V.face_viscosities(state, 0.3, DX, _material(K.KIND_POWDER), bc_kind, bc_par, *faces)
    return rng, state, bc_kind, faces


def _compact(shape=(9, 14, 11)):
    _, state, bc_kind, faces = _powder_faces(shape, BC_CASES[0], 21)
    return state, faces, bc_kind, compact_matrices(state[0], DX, faces, 1e-4, bc_kind)


def test_v_cycle_equals_pyamgs_v_cycle():
    """Our lean cycle is pyamg's V-cycle (symmetric Gauss-Seidel, pinv coarse solve) from
    x = 0, to round-off, on a compact operator with several levels."""
    _, _, _, mats = _compact()
    rng = np.random.default_rng(22)
    A = mats[0]
    ml = pyamg.ruge_stuben_solver(A, max_coarse=200)
    assert len(ml.levels) >= 3
    b = rng.standard_normal(A.shape[0])
    ref = ml.aspreconditioner(cycle="V").matvec(b)
    levels = [(lv.A.tocsr(), lv.P.tocsr(), lv.R.tocsr()) for lv in ml.levels[:-1]]
    got = AMGPreconditioner.v_cycle(levels, np.linalg.pinv(ml.levels[-1].A.toarray()), b)
    np.testing.assert_allclose(got, ref, rtol=1e-10, atol=1e-12 * np.abs(ref).max())


def test_amg_preconditioned_gmres_solves_the_compact_system_with_pressure_blocks():
    """With the implicit-pressure blocks added, preconditioned GMRES reaches 1e-8 on the
    assembled block-diagonal system in far fewer iterations than without preconditioning."""
    from scipy.sparse.linalg import gmres

    state, faces, bc_kind, _ = _compact()
    shape = state.shape[1:]
    ops = PressureOperators(shape, DX, bc_kind)
    stiffness = np.full(shape, 1e4)
    extra = [-b for b in ops.grad_div(state[0], stiffness, 1e-6).diagonal_blocks()]
    pre = AMGPreconditioner(shape, DX, bc_kind)
    pre.update(state[0], faces, 1e-4, extra)
    A = sp.block_diag([m + e for m, e in zip(compact_matrices(state[0], DX, faces, 1e-4, bc_kind),
                                              extra)]).tocsr()
    b = np.random.default_rng(23).standard_normal(A.shape[0])
    counts = {}
    for name, M in (("amg", pre.operator()), ("none", None)):
        n = [0]
        x, info = gmres(A, b, rtol=1e-8, atol=0.0, restart=60, maxiter=50, M=M,
                        callback=lambda _: n.__setitem__(0, n[0] + 1), callback_type="pr_norm")
        counts[name] = (n[0], info, np.linalg.norm(A @ x - b) / np.linalg.norm(b))
    assert counts["amg"][1] == 0 and counts["amg"][2] < 1e-7
    assert counts["amg"][0] * 3 < counts["none"][0], counts


@pytest.mark.parametrize("bcs", BC_CASES)
@pytest.mark.parametrize("blocks", [1, 2, 3])
@pytest.mark.parametrize("shape", [(5, 7, 6), (1, 9, 1), (4, 2, 3)])
def test_block_sgs_kernel_equals_its_twin(bcs, blocks, shape):
    """The numba sweep (stencil from the face viscosities) equals the same block
    Gauss-Seidel run by pyamg on the assembled compact matrices, on every boundary case,
    with periodic axes of one cell, slabs of one cell and with the grad-div diagonal."""
    rng, state, bc_kind, faces = _powder_faces(shape, bcs, 31)
    extra_diag = rng.uniform(0.0, 2.0, (3,) + shape)
    pre = SGSPreconditioner(shape, DX, bc_kind)
    pre.blocks = blocks
    extra = [sp.diags(extra_diag[c].ravel()) for c in range(3)]
    pre.update(state[0], faces, 1e-4, extra)
    mats = [m + e for m, e in zip(compact_matrices(state[0], DX, faces, 1e-4, bc_kind), extra)]
    r = rng.standard_normal(3 * state[0].size)
    got = pre.apply(r).reshape((3,) + shape)
    ref = block_sgs_numpy(r.reshape((3,) + shape), mats, shape, min(blocks, shape[1]))
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-14 * np.abs(ref).max())
    # a linear operator (GMRES needs a fixed preconditioner)
    r2 = rng.standard_normal(r.size)
    np.testing.assert_allclose(pre.apply(2.0 * r - r2), 2.0 * pre.apply(r) - pre.apply(r2),
                               rtol=1e-10, atol=1e-12 * np.abs(ref).max())


def test_sgs_is_a_better_preconditioner_than_jacobi():
    """On the compact system with the pressure blocks, SGS-preconditioned GMRES needs
    fewer iterations than Jacobi-preconditioned GMRES (both reach 1e-8)."""
    from scipy.sparse.linalg import gmres

    state, faces, bc_kind, _ = _compact()
    shape = state.shape[1:]
    ops = PressureOperators(shape, DX, bc_kind)
    extra = [-b for b in ops.grad_div(state[0], np.full(shape, 1e4), 1e-6).diagonal_blocks()]
    A = sp.block_diag([m + e for m, e in zip(compact_matrices(state[0], DX, faces, 1e-2, bc_kind),
                                              extra)]).tocsr()
    b = np.random.default_rng(24).standard_normal(A.shape[0])
    counts = {}
    for cls in (JacobiPreconditioner, SGSPreconditioner):
        pre = cls(shape, DX, bc_kind)
        pre.update(state[0], faces, 1e-2, extra)
        n = [0]
        x, info = gmres(A, b, rtol=1e-8, atol=0.0, restart=10, maxiter=100, M=pre.operator(),
                        callback=lambda _: n.__setitem__(0, n[0] + 1), callback_type="pr_norm")
        assert info == 0 and np.linalg.norm(A @ x - b) <= 1e-8 * np.linalg.norm(b)
        counts[cls.name] = n[0]
    assert counts["sgs"] < 0.75 * counts["jacobi"], counts


def test_face_weights_kernel_equals_its_twin():
    rng = np.random.default_rng(41)
    faces = [rng.uniform(0.0, 3.0, (2,) + shp) for shp in ((5, 4, 3), (4, 5, 3), (4, 4, 4))]
    s = np.array([2.0, 0.5, 3.0])
    for got, ref in zip(face_weights(faces, s), face_weights_numpy(faces, s)):
        np.testing.assert_allclose(got, ref, rtol=1e-14)


@pytest.mark.parametrize("bcs", BC_CASES)
@pytest.mark.parametrize("shape", [(5, 7, 6), (1, 9, 1)])
def test_diagonal_from_weights_equals_compact_diagonal(bcs, shape):
    _, state, bc_kind, faces = _powder_faces(shape, bcs, 43)
    w = face_weights(faces, 1e-4 / DX ** 2)
    got = np.empty((3,) + shape)
    periodic = np.array([bc_kind[2 * a] == K.BC_PERIODIC for a in range(3)])
    diagonal_from_weights(state[0], *w, wall_factors(bc_kind), periodic, got)
    np.testing.assert_allclose(got, compact_diagonal(state[0], DX, faces, 1e-4, bc_kind),
                               rtol=1e-13)
