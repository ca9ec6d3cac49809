"""The AMG preconditioner's own V-cycle against pyamg's solver loop, and the preconditioners
with the implicit-pressure blocks."""

import numpy as np
import pyamg
import scipy.sparse as sp

from pde_powder.physics import fv_kernel as K
from pde_powder.physics import viscous_ops as V
from pde_powder.physics.pressure_ops import PressureOperators
from pde_powder.stepping.preconditioners import AMGPreconditioner, compact_matrices

from .test_kernel import BC_CASES, _boundaries, _material, _random_state

DX = np.array([0.004, 0.003, 0.005])


def _compact(shape=(9, 14, 11)):
    rng = np.random.default_rng(21)
    state = _random_state(rng, shape)
    bc_kind, bc_par = _boundaries(BC_CASES[0])
    faces = V.face_arrays(shape)
    V.face_viscosities(state, 0.3, DX, _material(K.KIND_POWDER), bc_kind, bc_par, *faces)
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
