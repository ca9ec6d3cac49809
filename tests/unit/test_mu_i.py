"""The compressible mu(I) material (kind "mu-i"): the numba law against its numpy twin, the
closed forms of the friction coefficient and of simple shear, Barker & Gray's well-posedness
coefficient, and the scene keys."""

import math

import numpy as np
import pytest

from pde_powder.physics import fv_kernel as K
from pde_powder.physics import materials as M
from pde_powder.physics import mu_i
from pde_powder.scene import SceneError, load_scene, scene_from_toml, scene_to_toml
from pde_powder.scene.material_classes import MuIMaterial

MU_S, MU_2, I_0, D, RHO = 0.38, 0.64, 0.279, 5e-4, 1400.0


def _mat(regularisation="barker-gray", **kw):
    return M.pack_material(MuIMaterial(regularisation=regularisation, **kw))


def _plain(I):
    """GDR MiDi mu(I), written here from the formula."""
    return MU_S + (MU_2 - MU_S) / (1.0 + I_0 / I)


def _C(I, mu, dmu):
    nu = I * dmu / mu
    return 4 * nu**2 - 4 * nu + mu**2 * (1 - nu / 2) ** 2


def test_switch_point_is_the_lower_root_of_the_wellposedness_coefficient():
    """I_1^N: the smallest I where plain mu(I)'s C (Barker & Gray eq. 3.9) changes sign,
    found here by a fine scan; A_- makes the branch continuous there; plain mu(I) is
    well-posed (C < 0) between I_1^N and I_2^N only."""
    i1, a_reg, alpha = mu_i.regularisation_constants(MU_S, MU_2, I_0)
    I = np.geomspace(1e-8, 10.0, 200001)
    c = _C(I, _plain(I), (MU_2 - MU_S) * I_0 / (I + I_0) ** 2)
    first = I[np.argmax(c < 0)]
    last = I[len(I) - 1 - np.argmax(c[::-1] < 0)]
    assert i1 == pytest.approx(first, rel=3e-4)
    assert mu_i.well_posed_range(MU_S, MU_2, I_0)[1] == pytest.approx(last, rel=3e-4)
    assert alpha == 1.9
    assert math.sqrt(alpha / math.log(a_reg / i1)) == pytest.approx(_plain(i1), rel=1e-12)
    assert mu_i.regularisation_constants(MU_S, MU_2, I_0, "none") == (0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="mu_2 - mu_s"):
        mu_i.well_posed_range(0.38, 0.381, 0.279)


def test_regularised_coefficient_is_continuous_monotone_and_well_posed():
    """Barker-Gray mu(I): equal to plain mu(I) from I_1^N on, continuous and increasing
    across it, -> 0 as I -> 0, and its C (from mu and mu' written here) is negative on
    the whole low-I branch, where plain mu(I) has C > 0."""
    i1, a_reg, alpha = mu_i.regularisation_constants(MU_S, MU_2, I_0)
    I = np.geomspace(1e-12, 5.0, 4001)
    m = mu_i.friction_coefficient_np(I, MU_S, MU_2, I_0, i1, a_reg, alpha)
    above = I >= i1
    np.testing.assert_allclose(m[above], _plain(I[above]), rtol=1e-14)
    assert np.all(np.diff(m) > 0)
    eps = 1e-9 * i1
    lo = mu_i.friction_coefficient_np(i1 - eps, MU_S, MU_2, I_0, i1, a_reg, alpha)
    assert lo == pytest.approx(_plain(i1), rel=1e-8)
    assert mu_i.friction_coefficient_np(0.0, MU_S, MU_2, I_0, i1, a_reg, alpha) == 0.0
    low = I[I < i1]
    L = np.log(a_reg / low)
    mu_low = np.sqrt(alpha / L)
    dmu_low = np.sqrt(alpha) * L**-1.5 / (2 * low)
    assert np.all(_C(low, mu_low, dmu_low) < 0)
    assert np.all(_C(low, _plain(low), (MU_2 - MU_S) * I_0 / (low + I_0) ** 2) > 0)
    # the numba kernel gives the same values
    for x in (0.0, 1e-9, 0.5 * i1, i1, 0.3, 3.0):
        assert mu_i.friction_coefficient(x, MU_S, MU_2, I_0, i1, a_reg, alpha) == pytest.approx(
            float(mu_i.friction_coefficient_np(x, MU_S, MU_2, I_0, i1, a_reg, alpha)), rel=1e-14)


@pytest.mark.parametrize("regularisation", ["barker-gray", "none"])
@pytest.mark.parametrize("mu_cap", [None, 5.0])
def test_numba_law_matches_numpy_twin(regularisation, mu_cap):
    """The compiled material_viscosities of kind mu-i against the numpy twin, random
    strain rates over many decades of I (both branches), P = 0 included, to 1e-12."""
    mat = _mat(regularisation, mu_cap=mu_cap)
    rng = np.random.default_rng(3)
    n = 400
    d = rng.standard_normal((6, n)) * 10.0 ** rng.uniform(-5, 2, n)
    divv = rng.standard_normal(n) * 10.0 ** rng.uniform(-5, 1, n)
    p = 10.0 ** rng.uniform(-2, 3, n)
    p[:10] = 0.0
    mu_np, kap_np = M.material_viscosities_np(*d, divv, p, mat)
    for i in range(n):
        mu, kap = M.material_viscosities(M.KIND_MU_I, *d[:, i], divv[i], p[i], mat)
        assert mu == pytest.approx(mu_np[i], rel=1e-12, abs=0.0)
        assert kap == pytest.approx(kap_np[i], rel=1e-12, abs=0.0)
    assert np.all(mu_np[:10] == 0) and np.all(kap_np[:10] == 0)
    if mu_cap:
        assert np.any(mu_np == mu_cap) and np.all(mu_np <= mu_cap)


def test_constant_friction_equals_the_powder_law():
    """mu_s = mu_2 = sin(phi) (no regularisation): the mu-i viscosities are the powder's."""
    s = math.sin(math.radians(30.0))
    mat = _mat("none")
    mat[M.MAT_MU_S] = mat[M.MAT_MU_2] = mat[M.MAT_SIN_PHI] = s
    rng = np.random.default_rng(5)
    for _ in range(50):
        d = rng.standard_normal(6)
        divv, p = rng.standard_normal(), 10 ** rng.uniform(0, 3)
        a = M.material_viscosities(M.KIND_MU_I, *d, divv, p, mat)
        b = M.material_viscosities(M.KIND_POWDER, *d, divv, p, mat)
        np.testing.assert_allclose(a, b, rtol=1e-14)


@pytest.mark.parametrize("regularisation", ["barker-gray", "none"])
@pytest.mark.parametrize("gdot", [1e-3, 0.05, 40.0, 3000.0])
def test_simple_shear_face_flux_is_mu_of_I_times_P(regularisation, gdot):
    """v_x = gdot z at uniform eps: on the interior z faces the fused kernel's momentum
    flux is |T_xz| = mu(I) P gdot / sqrt(gdot^2 + (gdot_min / mu)^2) (-> mu(I) P) with
    I = gdot d / sqrt(P / rho_s) and mu(I) from the formulas here; T_zz = P; the I range
    spans both branches of the regularised law."""
    mat = _mat(regularisation)
    i1, a_reg, alpha = mat[M.MAT_I_SWITCH], mat[M.MAT_A_REG], mat[M.MAT_ALPHA]
    shape, dz = (2, 2, 8), 0.002
    z = (np.arange(shape[2]) + 0.5) * dz
    state = np.zeros((4,) + shape)
    state[0] = 0.57
    state[1] = gdot * z
    P = float(M.material_pressure_np(0.57, mat))
    kind = np.array([K.BC_PERIODIC] * 4 + [K.BC_WALL] * 2, dtype=np.int64)
    par = np.zeros((6, 7))
    par[:, 1] = 1.0
    fx, fy, fz = (np.zeros((4, 2 + (a == 0), 2 + (a == 1), 8 + (a == 2))) for a in range(3))
    K.face_fluxes(state, 0.0, np.array([0.01, 0.01, dz]), mat, kind, par, fx, fy, fz)
    I = gdot * D / math.sqrt(P / RHO)
    if regularisation == "barker-gray" and I < i1:
        m = math.sqrt(alpha / math.log(a_reg / I))
    else:
        m = _plain(I)
    gmin = mat[M.MAT_GDOT_MIN]
    expected = m * P * gdot / math.sqrt(gdot**2 + (gmin / m) ** 2)
    inner = fz[:, :, :, 2:-2]
    np.testing.assert_allclose(np.abs(inner[1]), expected, rtol=1e-12)
    np.testing.assert_allclose(inner[3], P, rtol=1e-12)
    if gdot >= 40.0:
        np.testing.assert_allclose(np.abs(inner[1]), m * P, rtol=1e-7)


@pytest.mark.parametrize("regularisation", ["barker-gray", "none"])
def test_fused_rate_matches_numpy_twin(regularisation):
    """The fused kernel's rate of a random state (walls, free surface, gravity) of kind
    mu-i against fv_kernel's independent numpy twin."""
    rng = np.random.default_rng(7)
    shape = (4, 5, 6)
    state = np.empty((4,) + shape)
    state[0] = 0.55 + 0.05 * rng.random(shape)
    state[1:] = 0.1 * rng.standard_normal((3,) + shape)
    mat = _mat(regularisation)
    kind = np.array([K.BC_WALL] * 5 + [K.BC_FREE_SURFACE], dtype=np.int64)
    par = np.zeros((6, 7))
    par[:, 1] = 1.0
    par[2, 0] = 0.13
    dx, g = np.array([0.004, 0.003, 0.005]), np.array([0.0, 0.0, -9.81])
    a = K.evolution_rate(state, 0.1, dx, g, mat, kind, par)
    b = K.evolution_rate_np(state, 0.1, dx, g, mat, kind, par)
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(b).max())


def test_scene_keys_ranges_and_round_trip():
    """The defaults, the errors naming the key and the range, and the TOML round trip."""
    s = load_scene("paper-box", ['material={kind="mu-i"}'])
    m = s.material
    assert (m.kind, m.mu_s, m.mu_2, m.i_0, m.grain_diameter, m.regularisation) == (
        "mu-i", 0.38, 0.64, 0.279, 5e-4, "barker-gray")
    assert scene_from_toml(scene_to_toml(s)) == s
    s2 = load_scene("paper-box", ['material={kind="mu-i",regularisation="none",mu_s=0.3,'
                                  'grain_diameter=1e-3,Fr=800.0}'])
    assert scene_from_toml(scene_to_toml(s2)) == s2
    for bad, match in [('mu_2=0.3', r"material.mu_2 = 0.3 must be .*> material.mu_s"),
                       ('mu_s=0.0', r"material.mu_s = 0.0 must be > 0"),
                       ('i_0=-1.0', r"material.i_0 = -1.0 must be > 0"),
                       ('grain_diameter=0.0', r"material.grain_diameter = 0.0 must be > 0"),
                       ('regularisation="x"', r"material.regularisation = 'x' must be one of"),
                       ('phi_deg=30.0', r"material.phi_deg is a key of kind 'powder'")]:
        with pytest.raises(SceneError, match=match):
            load_scene("paper-box", [f'material={{kind="mu-i",{bad}}}'])
    with pytest.raises(SceneError, match="material.mu_s is a key of kind 'mu-i'"):
        load_scene("paper-box", ['material={kind="powder",mu_s=0.4}'])


def test_pack_and_pressure_stiffness():
    """The packed slots; the pressure and dP/deps are the powder's (same keys)."""
    from pde_powder.model.limits import pressure_stiffness
    from pde_powder.scene.material_classes import PowderMaterial

    mat = _mat()
    assert mat[M.MAT_KIND] == M.KIND_MU_I == 2 and mat.size == M.MAT_SIZE
    assert (mat[M.MAT_MU_S], mat[M.MAT_MU_2], mat[M.MAT_I_0], mat[M.MAT_GRAIN_D]) == (
        MU_S, MU_2, I_0, D)
    eps = np.linspace(0.45, 0.63, 7)
    pw = M.pack_material(PowderMaterial())
    np.testing.assert_array_equal(M.material_pressure_np(eps, mat),
                                  M.material_pressure_np(eps, pw))
    for e in eps:
        assert M.material_pressure(M.KIND_MU_I, e, mat) == M.material_pressure(M.KIND_POWDER, e, pw)
    np.testing.assert_array_equal(pressure_stiffness(MuIMaterial(), eps),
                                  pressure_stiffness(PowderMaterial(), eps))


def test_no_well_posed_range_is_refused_when_packing():
    """mu_2 - mu_s so small that plain mu(I) is ill-posed for every I: Barker & Gray's
    switch does not exist, and packing the material (before any compile) says so, naming
    the keys; without the regularisation the same material packs."""
    with pytest.raises(ValueError, match=r"mu_s = 0.38, mu_2 = 0.381.*mu_2 - mu_s"):
        M.pack_material(MuIMaterial(mu_2=0.381))
    assert M.pack_material(MuIMaterial(mu_2=0.381, regularisation="none"))[M.MAT_I_SWITCH] == 0


def test_specialised_variant_compiles_the_mu_i_law():
    """RateTerms of code KIND_MU_I: its own key, and the scene-specialised rate (the
    material folded in as a constant) equals the fused kernel's rate bit for bit."""
    from pde_powder.physics.rate_variants import RateTerms, specialised_rate

    terms = RateTerms(code=M.KIND_MU_I)
    assert terms.powder and terms.material == M.KIND_MU_I and terms.key.startswith("mu_i-")
    assert RateTerms(powder=True).material == M.KIND_POWDER
    rng = np.random.default_rng(9)
    shape = (4, 5, 6)
    state = np.empty((4,) + shape)
    state[0] = 0.55 + 0.05 * rng.random(shape)
    state[1:] = 0.1 * rng.standard_normal((3,) + shape)
    mat = _mat()
    kind = np.array([K.BC_WALL] * 5 + [K.BC_FREE_SURFACE], dtype=np.int64)
    par = np.zeros((6, 7))
    par[:, 1] = 1.0
    par[2, 0] = 0.13
    dx, g = np.array([0.004, 0.003, 0.005]), np.array([0.0, 0.0, -9.81])
    np.testing.assert_array_equal(specialised_rate(terms)(state, 0.1, dx, g, mat, kind, par),
                                  K.evolution_rate(state, 0.1, dx, g, mat, kind, par))
