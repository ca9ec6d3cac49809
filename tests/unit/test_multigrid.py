"""The geometric multigrid preconditioner (pde_powder.stepping.multigrid): its kernels
against their numpy twins, its coarse operators against the rediscretised ones, its cycle's
contraction against a direct sparse solve, and GMRES with it against GMRES with SGS."""

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from pde_powder.physics import fv_kernel as K
from pde_powder.physics import viscous_ops as V
from pde_powder.stepping import krylov
from pde_powder.stepping.gauss_seidel import diagonal_from_weights
from pde_powder.stepping.multigrid import build_hierarchy, coarse_level
from pde_powder.stepping.multigrid_kernels import (line_factors, line_relax, line_relax_numpy,
                                                   residual, residual_numpy)
from pde_powder.physics.wall_rules import BC_PERIODIC
from pde_powder.stepping.preconditioners import (GMGPreconditioner, SGSPreconditioner,
                                                 compact_matrices, wall_factors)

from .test_kernel import BC_CASES, _boundaries

PERIODIC = [(False, False, False), (True, False, False), (False, True, True), (True, True, True)]


def _random_level(rng, shape, periodic):
    weights = [rng.random((3,) + tuple(n + (a == b) for b, n in enumerate(shape)))
               for a in range(3)]
    d = np.empty((3,) + shape)
    diagonal_from_weights(np.zeros(shape), *weights, np.full((6, 3), 2.0),
                          np.array(periodic), d)
    return d + 0.1 + rng.random((3,) + shape), weights


@pytest.mark.parametrize("periodic", PERIODIC)
@pytest.mark.parametrize("shape", [(5, 7, 3), (4, 6, 5), (1, 3, 1)])
def test_line_relax_and_residual_equal_their_twins(periodic, shape):
    rng = np.random.default_rng(1)
    d, w = _random_level(rng, shape, periodic)
    per = np.array(periodic)
    r, x0 = rng.standard_normal((2, 3) + shape)
    for colour in (0, 1):
        x = x0.copy()
        work = np.empty((3 * shape[0] * shape[1], shape[2]))
        cp, ib = np.empty_like(d), np.empty_like(d)
        line_factors(d, w[2], cp, ib)
        line_relax(colour, x, x0.copy(), r, *w, per, cp, ib, work)
        ref = line_relax_numpy(colour, x0, r, d, *w, per)
        np.testing.assert_allclose(x, ref, rtol=1e-12, atol=1e-12)
    out = np.empty_like(r)
    residual(x0, r, d, *w, per, out)
    np.testing.assert_allclose(out, residual_numpy(x0, r, d, *w, per), rtol=1e-12, atol=1e-12)


def test_halved_coarse_operator_of_uniform_coefficients_is_the_rediscretised_one(monkeypatch):
    """COARSE_SCALE 0.5, uniform weights w (s = 1/dx^2 folded in) on 8 x 8 x 8 cells: the
    coarse level, in units of the fine cell volume (8 children), is the operator of the
    2 dx grid, w / 4 per unit volume, i.e. 8 w / 4 = 2 w per coarse face; reaction 8 eps."""
    from pde_powder.stepping import multigrid as MG

    monkeypatch.setattr(MG, "COARSE_SCALE", 0.5)
    shape = (8, 8, 8)
    w = 0.7
    weights = [np.full((3,) + tuple(n + (a == b) for b, n in enumerate(shape)), w)
               for a in range(3)]
    react, coarse = coarse_level(np.full((3,) + shape, 0.4), weights, (True, True, True))
    np.testing.assert_allclose(react, 8 * 0.4)
    for a in range(3):
        assert coarse[a].shape[1 + a] == 5
        np.testing.assert_allclose(coarse[a], 2 * w)


@pytest.mark.parametrize("periodic", PERIODIC)
def test_unscaled_coarse_operator_is_the_galerkin_product(monkeypatch, periodic):
    """COARSE_SCALE 1: the coarse level's assembled operator equals P^T A P with the
    piecewise-constant P as a sparse matrix, on an odd-sized grid with walls."""
    from pde_powder.stepping import multigrid as MG
    from pde_powder.stepping.multigrid_kernels import assemble

    monkeypatch.setattr(MG, "COARSE_SCALE", 1.0)
    rng = np.random.default_rng(7)
    shape = (5, 7, 4)
    per = np.array(periodic)
    d, w = _random_level(rng, shape, periodic)
    wall = np.full((6, 3), 2.0)
    react = 0.1 + rng.random((3,) + shape)
    fine = MG.Level(react, w, wall, per)
    coarsened = MG.coarsen_axes(shape)
    react_c, w_c = coarse_level(react, w, coarsened)
    coarse = MG.Level(react_c, w_c, wall, per)
    parent = np.ravel_multi_index(tuple(np.indices(shape).reshape(3, -1) // 2),
                                  coarse.shape)
    P = sp.csr_matrix((np.ones(parent.size), (np.arange(parent.size), parent)))
    for c, (A, Ac) in enumerate(zip(assemble(fine.d, *fine.weights, per),
                                    assemble(coarse.d, *coarse.weights, per))):
        np.testing.assert_allclose((P.T @ A @ P).toarray(), Ac.toarray(), rtol=1e-12,
                                   atol=1e-12)


def _jump_system(shape, bcs, contrast=1e4):
    """Face viscosities (Pa s) of cells with mu = 1 in a low layer at the floor and near
    y = 0, mu = contrast elsewhere (harmonic mean on faces); eps, dx, scale."""
    mu = np.full(shape, contrast)
    mu[:, :, :1] = 1.0
    mu[:, :2, :] = 1.0
    faces = V.face_arrays(shape)
    for a, f in enumerate(faces):
        m = np.pad(mu, [(1, 1) if b == a else (0, 0) for b in range(3)], mode="edge")
        lo = np.take(m, range(0, shape[a] + 1), axis=a)
        hi = np.take(m, range(1, shape[a] + 2), axis=a)
        f[0] = 2.0 / (1.0 / lo + 1.0 / hi)
        f[1] = 0.3 * f[0]
        f[2] = 1.0
    eps = np.full(shape, 0.6)
    dx = np.array([2e-3, 2e-3, 2e-3])
    bc_kind, _ = _boundaries(bcs)
    return eps, dx, faces, 1e-5, bc_kind


@pytest.mark.parametrize("axes", ["z", "y", "zy"])
@pytest.mark.parametrize("bcs", [BC_CASES[0], BC_CASES[-1]])
def test_cycle_contracts_the_error_of_a_1e4_jump(axes, bcs):
    """As a stationary iteration x <- x + M (b - A x) on [4, 12, 6] cells with a 1e4
    viscosity jump, each cycle shrinks the error against scipy's direct solve of the
    independently assembled compact matrices by a factor bounded below 1."""
    shape = (4, 12, 6)
    eps, dx, faces, scale, bc_kind = _jump_system(shape, bcs)
    mats = compact_matrices(eps, dx, faces, scale, bc_kind)
    periodic = np.array([bc_kind[2 * a] == BC_PERIODIC for a in range(3)])
    h = build_hierarchy(eps, faces, scale / dx ** 2, wall_factors(bc_kind), periodic,
                        axes=axes, coarsest=8)
    assert len(h.levels) >= 3
    rng = np.random.default_rng(3)
    b = rng.standard_normal((3,) + shape)
    exact = np.stack([spla.spsolve(m.tocsc(), b[c].ravel()).reshape(shape)
                      for c, m in enumerate(mats)])
    x = np.zeros_like(b)
    errors = [np.abs(exact).max()]
    for _ in range(6):
        r = b - np.stack([(m @ x[c].ravel()).reshape(shape) for c, m in enumerate(mats)])
        x = x + h.apply(r)
        errors.append(np.abs(x - exact).max())
    factors = np.array(errors[1:]) / np.array(errors[:-1])
    assert factors.max() < 0.5, factors


def test_gmres_with_gmg_solves_the_systems_sgs_solves():
    """The full implicit operator (cross derivatives, walls) of a small paper-box state:
    GMRES with gmg reaches the same solution as with sgs, to the tolerance."""
    from pde_powder.scene import load_scene
    from pde_powder.simulation import Simulation
    from pde_powder.stepping.nonlinear import ViscousStep
    from pde_powder.stepping.options import NonlinearOptions

    sim = Simulation(load_scene("paper-box", ["grid.cells=[4,12,6]"]), progress=False)
    step = ViscousStep(sim.pde, sim.grid, NonlinearOptions(), {})
    state = sim.state0.data.copy()
    dt, t1 = 1e-3, 0.01
    scale = dt / step.mat[K.MAT_RHO_S]
    V.face_viscosities(state, t1, step.dx, step.mat, step.kind, step.par, *step.faces)
    b = (state[0] * state[1:] + scale * V.viscous_force_into(
        step.zeros, t1, step.dx, step.kind, step.par, *step.faces, *step.work)).ravel()
    matvec = step._operator(state[0], scale, t1, None)
    sols = {}
    for cls in (SGSPreconditioner, GMGPreconditioner):
        pc = cls(sim.grid.shape, step.dx, step.kind)
        pc.coarsest = 8
        pc.update(state[0], step.faces, scale)
        x, info = krylov.gmres(matvec, pc.apply, b, np.zeros_like(b), rtol=1e-10, restart=10,
                               maxiter=200)
        assert info == 0
        assert np.linalg.norm(b - matvec(x)) <= 1e-10 * np.linalg.norm(b) * 1.0001
        sols[cls.name] = x
    assert np.abs(sols["gmg"] - sols["sgs"]).max() <= 1e-8 * np.abs(sols["sgs"]).max()


@pytest.mark.parametrize("shape", [(5, 7, 3), (4, 6, 1), (2, 9, 8)])
def test_transfer_kernels_equal_their_twins(shape):
    from pde_powder.stepping.multigrid import coarsen_axes, prolong_add, restrict
    from pde_powder.stepping.multigrid_kernels import prolong_add_kernel, restrict_sum

    rng = np.random.default_rng(5)
    coarsened = coarsen_axes(shape)
    factors = tuple(2 if c else 1 for c in coarsened)
    fine = rng.standard_normal((3,) + shape)
    ref = restrict(fine, coarsened)
    out = np.full_like(ref, np.nan)
    restrict_sum(fine, *factors, out)
    np.testing.assert_allclose(out, ref, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(out.sum(axis=(1, 2, 3)), fine.sum(axis=(1, 2, 3)), rtol=1e-12)
    coarse = rng.standard_normal(ref.shape)
    x, x_ref = fine.copy(), fine.copy()
    prolong_add_kernel(x, coarse, *factors)
    prolong_add(x_ref, coarse, coarsened)
    np.testing.assert_allclose(x, x_ref, rtol=1e-13, atol=1e-13)
