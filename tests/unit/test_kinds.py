"""The seam for wall and material kinds: every registered kind, compiled against its numpy
twin; the ghost rule against the condition it stands for; unknown codes and q = 0."""

import numpy as np
import pytest

from pde_powder.physics import fv_kernel as K
from pde_powder.physics import materials as M
from pde_powder.physics import wall_rules as WR
from pde_powder.physics.rheology import frictional_viscosities, frictional_viscosities_np

from .test_kernel import _boundaries, _material, _random_state

DX = np.array([0.004, 0.003, 0.005])


def _all_sides(code):
    """Boundary codes with ``code`` on every side, and moving-wall parameters."""
    bc_kind, bc_par = _boundaries([code] * 6)
    bc_par[0] = [0.07, 0.0, 0.6, 0.8, 3, 1.3, 0.2]
    bc_par[5] = [-0.11, 1.0, 0.0, 0.0, 2, 0.9, 0.0]
    return bc_kind, bc_par


@pytest.mark.parametrize("name", sorted(WR.WALL_KINDS))
def test_every_wall_kind_compiled_ghosts_match_the_numpy_twin(name):
    code = WR.WALL_KINDS[name].code
    bc_kind, bc_par = _all_sides(code)
    state = _random_state(np.random.default_rng(5), (3, 4, 5))
    pad_a = np.pad(state, ((0, 0), (1, 1), (1, 1), (1, 1)))
    pad_b = pad_a.copy()
    K.fill_ghosts(pad_a, 0.45, bc_kind, bc_par)
    K.fill_ghosts_np(pad_b, 0.45, bc_kind, bc_par)
    np.testing.assert_array_equal(pad_a, pad_b)
    for a in range(3):  # eps: zero normal gradient at every kind
        view = np.moveaxis(pad_a[0], a, 0)
        np.testing.assert_array_equal(view[0], view[1])


@pytest.mark.parametrize("name", sorted(WR.WALL_KINDS))
def test_every_wall_kind_preconditioner_factor_is_the_linearised_ghost(name):
    """With the walls at rest, the ghost of a unit interior velocity is ``a``; the diagonal
    factor of the preconditioners must be the face difference ``1 - a`` it leaves."""
    code = WR.WALL_KINDS[name].code
    bc_kind, bc_par = _all_sides(code)
    bc_par[:, 0] = 0.0
    pad = np.zeros((4, 5, 5, 5))
    pad[:, 1:-1, 1:-1, 1:-1] = 1.0
    K.fill_ghosts(pad, 0.0, bc_kind, bc_par)
    factors = WR.diagonal_factors(bc_kind)
    for side in range(6):
        a, upper = side // 2, side % 2
        ghost = np.moveaxis(pad[1:], 1 + a, 1)[:, -1 if upper else 0]  # (3, 5, 5)
        for c in range(3):
            assert factors[side, c] == 1.0 - ghost[c, 1, 1], (name, side, c)


def test_wall_and_free_surface_ghosts_give_their_face_conditions():
    """Independent of the table: the face mean at a wall is the wall velocity; at a free
    surface the normal component is 0 on the face and the tangential ones have no normal
    difference."""
    state = _random_state(np.random.default_rng(6), (3, 4, 5))
    t = 0.45
    bc_kind, bc_par = _all_sides(WR.BC_WALL)
    pad = np.pad(state, ((0, 0), (1, 1), (1, 1), (1, 1)))
    K.fill_ghosts(pad, t, bc_kind, bc_par)
    s = np.cos(2 * np.pi * (t - 0.2) / 1.3)  # x- side: cosine, period 1.3 s, phase 0.2 s
    face = 0.5 * (pad[1:, 0, 1:-1, 1:-1] + pad[1:, 1, 1:-1, 1:-1])
    for c, d in enumerate((0.0, 0.6, 0.8)):
        np.testing.assert_allclose(face[c], 0.07 * s * d, atol=1e-15)
    bc_kind, bc_par = _all_sides(WR.BC_FREE_SURFACE)
    pad = np.pad(state, ((0, 0), (1, 1), (1, 1), (1, 1)))
    K.fill_ghosts(pad, t, bc_kind, bc_par)
    inner = (slice(1, -1),) * 2
    for a in range(3):
        view = np.moveaxis(pad[1:], 1 + a, 1)
        for g, i in ((0, 1), (-1, -2)):
            np.testing.assert_allclose((view[a, g] + view[a, i])[inner], 0.0, atol=1e-15)
            for c in {0, 1, 2} - {a}:
                np.testing.assert_array_equal(view[c, g][inner], view[c, i][inner])


@pytest.mark.parametrize("name", sorted(M.MATERIAL_KINDS))
def test_every_material_kind_compiled_laws_match_the_numpy_twins(name):
    kind = M.MATERIAL_KINDS[name]
    mat = _material(kind.code)
    rng = np.random.default_rng(7)
    eps = rng.uniform(0.45, 0.63, 50)
    d = rng.normal(size=(7, 50))
    p_np = kind.pressure_np(eps, mat)
    mu_np, kap_np = kind.viscosities_np(*d, p_np, mat)
    for i in range(eps.size):
        p = kind.pressure(eps[i], mat)
        assert p == M.material_pressure(kind.code, eps[i], mat)  # the dispatch knows it
        assert p == pytest.approx(p_np[i], rel=1e-13, abs=1e-12)
        args = tuple(float(x) for x in d[:, i]) + (p, mat)
        mu, kap = kind.viscosities(*args)
        assert (mu, kap) == M.material_viscosities(kind.code, *args)
        assert mu == pytest.approx(mu_np[i], rel=1e-13) and kap == pytest.approx(kap_np[i],
                                                                                  rel=1e-13)
    if name == "powder":
        assert np.ptp(p_np) > 0 and np.ptp(mu_np) > 0  # not vacuous


def test_packing_follows_the_registry():
    class Powder:
        kind, rho_s, Fr, eps_min, eps_max, eta, p, delta = "powder", 1400.0, 1e3, 0.5, 0.64, 3, 3, .01
        phi_deg, gdot_min, mu_cap = 30.0, 1e-3, None

    mat = M.pack_material(Powder())
    assert mat[M.MAT_KIND] == M.KIND_POWDER and mat[M.MAT_SIN_PHI] == pytest.approx(0.5)
    assert mat[M.MAT_VISCOUS] == 1.0 and mat[M.MAT_MU_CAP] == 0.0
    Powder.kind = "mu_I"
    with pytest.raises(ValueError, match="material.kind = 'mu_I'.*allowed"):
        M.pack_material(Powder())


# ---------------------------------------------------------------------------
# unknown codes raise in both backends and when the rate is built
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("bad", [4, 7, -1])
def test_unknown_boundary_code_raises_in_both_backends(bad):
    state = _random_state(np.random.default_rng(8), (3, 4, 5))
    bc_kind, bc_par = _boundaries([WR.BC_WALL] * 6)
    bc_kind[3] = bad
    mat = _material(M.KIND_POWDER)
    g = np.zeros(3)
    with pytest.raises(ValueError, match="boundary code"):
        K.evolution_rate(state, 0.1, DX, g, mat, bc_kind, bc_par)
    with pytest.raises(ValueError, match=rf"y\+ \(bc_kind\[3\]\): boundary code {bad} is not"):
        K.evolution_rate_np(state, 0.1, DX, g, mat, bc_kind, bc_par)


def test_unknown_material_code_raises_in_both_backends():
    state = _random_state(np.random.default_rng(9), (3, 4, 5))
    bc_kind, bc_par = _boundaries([WR.BC_WALL] * 6)
    mat = _material(M.KIND_POWDER)
    mat[M.MAT_KIND] = 5
    with pytest.raises(ValueError, match="material code"):
        K.evolution_rate(state, 0.1, DX, np.zeros(3), mat, bc_kind, bc_par)
    with pytest.raises(ValueError, match="material code"):
        K.evolution_rate_np(state, 0.1, DX, np.zeros(3), mat, bc_kind, bc_par)


def test_unknown_boundary_code_raises_when_the_rate_is_built():
    import pde

    from pde_powder.boundaries.walls import FreeSurfaceBC
    from pde_powder.model.powder_pde import pack_boundaries

    class Odd(FreeSurfaceBC):
        names = ["odd_test_surface"]
        kind = 9

    grid = pde.CartesianGrid([(0, 1), (0, 1), (0, 1)], [2, 2, 2])
    data = {"x-": {"type": "no_slip"}, "x+": {"type": "no_slip"}, "y-": {"type": "no_slip"},
            "y+": {"type": "no_slip"}, "z-": {"type": "no_slip"},
            "z+": {"type": "odd_test_surface"}}
    bcs = grid.get_boundary_conditions(data, rank=1)
    with pytest.raises(ValueError, match=r"walls.z_hi \(bc_kind\[5\]\): boundary code 9 is "
                                         r"not registered; allowed: \{0: 'periodic'"):
        pack_boundaries(bcs)
    data["z+"] = {"type": "free_surface"}
    kind, par = pack_boundaries(grid.get_boundary_conditions(data, rank=1))
    assert list(kind) == [WR.BC_WALL] * 5 + [WR.BC_FREE_SURFACE] and par.shape == (6, WR.BC_PAR_SIZE)


def test_one_sided_periodic_axis_is_refused():
    with pytest.raises(ValueError, match="both sides periodic or neither"):
        WR.check_boundary_codes([0, 1, 1, 1, 1, 1])


# ---------------------------------------------------------------------------
# q = 0 (gdot_min = 0 at rest): finite viscosities and fluxes in both backends
# ---------------------------------------------------------------------------
def test_viscosities_stay_finite_at_zero_strain_rate():
    for cap in (0.0, 50.0):
        mu, kap = frictional_viscosities(400.0, 0.0, 0.0, 0.5, 0.0, cap)
        mu_np, kap_np = frictional_viscosities_np(np.array([400.0, 0.0]), 0.0, 0.0, 0.5, 0.0, cap)
        assert np.isfinite([mu, kap, *mu_np, *kap_np]).all()
        assert mu == mu_np[0] and kap == kap_np[0] and mu_np[1] == kap_np[1] == 0.0
        assert kap / mu == pytest.approx(4.0, rel=1e-14)  # the ratio 1/sin^2(phi) stays
        if cap:
            assert mu == pytest.approx(cap, rel=1e-14)


def test_rest_state_without_regularisation_has_finite_rate_in_both_backends():
    """eps uniform above eps_min (P > 0), v = 0, walls at rest, gdot_min = 0: q = 0 on every
    face. The rate is g exactly (no pressure gradient, no strain), not NaN."""
    state = np.zeros((4, 3, 4, 5))
    state[0] = 0.58
    bc_kind, bc_par = _boundaries([WR.BC_WALL] * 5 + [WR.BC_FREE_SURFACE])
    bc_par[:, 0] = 0.0
    mat = _material(M.KIND_POWDER)
    mat[M.MAT_GDOT_MIN] = 0.0
    g = np.array([0.0, 0.0, -9.81])
    for rate in (K.evolution_rate, K.evolution_rate_np):
        out = rate(state, 0.1, DX, g, mat, bc_kind, bc_par)
        np.testing.assert_array_equal(out[:3], 0.0)
        np.testing.assert_allclose(out[3], -9.81, rtol=1e-15)
    for mu, kap in K.face_viscosities_np(state, 0.1, DX, mat, bc_kind, bc_par):
        assert np.isfinite(mu).all() and np.isfinite(kap).all() and mu.min() > 0


def test_waveform_module_imports_without_compiling_and_twin_takes_scalars():
    """The scene calls ``waveform_value_np`` (lazily imported): importing the module must not
    compile, and a scalar time gives a 0-d float array."""
    import subprocess
    import sys
    from pathlib import Path

    code = ("import pde_powder.physics.waveforms as w\n"
            "print(len(w.waveform_value.signatures) + len(w._signal.signatures))\n"
            "v = w.waveform_value_np(w.WAVEFORM_CODES['square'], 0.3, 1.76, 0.0)\n"
            "print(v.ndim, v.dtype, float(v))\n")
    root = Path(__file__).resolve().parents[2]
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=root)
    assert res.stdout.split() == ["0", "0", "float64", "1.0"]
