"""Tests of the pointwise constitutive kernels (spec sections 2, 5.2, 5.3)."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from pde_powder.physics import reference as ref
from pde_powder.physics import rheology as rh

MAT = dict(Fr=1000.0, eps_min=0.50, eps_max=0.64, eta=3.0, p=3.0, delta=0.01)
PARAMS = tuple(MAT.values())


def material(phi_deg=30.0, gdot_min=1e-12, mu_cap=None):
    return SimpleNamespace(rho_s=1400.0, phi_deg=phi_deg, gdot_min=gdot_min,
                           mu_cap=mu_cap, **MAT)


@pytest.fixture(scope="module")
def eps_samples():
    rng = np.random.default_rng(1)
    # below eps_min, normal range, on the delta floor (eps > 0.63)
    eps = np.concatenate([rng.uniform(0.3, 0.5, 50), rng.uniform(0.5, 0.63, 100),
                          rng.uniform(0.63, 0.6399, 50), [0.5, 0.63]])
    branches = [(eps <= 0.5), (eps > 0.5) & (eps < 0.63), (eps >= 0.63)]
    assert all(b.sum() >= 10 for b in branches)
    return eps


@pytest.mark.parametrize("name", ["pressure", "dpressure_deps"])
def test_pressure_kernels_match_numpy(name, eps_samples):
    nb, npf = getattr(rh, name), getattr(rh, name + "_np")
    got = np.array([nb(float(e), *PARAMS) for e in eps_samples])
    np.testing.assert_allclose(got, npf(eps_samples, *PARAMS), rtol=1e-12, atol=0)
    assert np.all(got[eps_samples <= 0.5] == 0.0)
    assert np.all(got[eps_samples > 0.5] > 0.0)


def test_pressure_values():
    # independent hand values: normal branch and delta floor
    assert rh.pressure(0.6, *PARAMS) == pytest.approx(1000 * 0.1**3 / 0.04**3, rel=1e-14)
    assert rh.pressure(0.635, *PARAMS) == pytest.approx(1000 * 0.135**3 / 0.01**3, rel=1e-14)
    assert rh.pressure(0.45, *PARAMS) == 0.0


def test_sound_speed_and_newtonian_match_numpy(eps_samples):
    got = np.array([rh.sound_speed_powder(float(e), 1400.0, *PARAMS) for e in eps_samples])
    np.testing.assert_allclose(got, rh.sound_speed_powder_np(eps_samples, 1400.0, *PARAMS),
                               rtol=1e-12, atol=0)
    # spec 5.7 reference, written separately
    for e in (0.52, 0.58, 0.635):
        assert rh.sound_speed_powder(e, 1400.0, *PARAMS) == pytest.approx(
            ref.acoustic_speed(e, 1400.0, *PARAMS), rel=1e-12)
    eps = np.linspace(0.9, 1.1, 7)
    got = np.array([rh.pressure_newtonian(float(e), 1261.0, 20.0, 1.0) for e in eps])
    np.testing.assert_allclose(got, rh.pressure_newtonian_np(eps, 1261.0, 20.0, 1.0), rtol=1e-12)
    assert rh.pressure_newtonian(1.01, 1261.0, 20.0, 1.0) == pytest.approx(1261 * 400 * 0.01)


def test_dpressure_is_derivative(eps_samples):
    h = 1e-7
    for e in eps_samples:
        # stay away from the kinks at eps_min and at the floor edge eps_max - delta
        if abs(e - 0.5) < 1e-5 or abs(e - 0.63) < 1e-5:
            continue
        fd = (rh.pressure(e + h, *PARAMS) - rh.pressure(e - h, *PARAMS)) / (2 * h)
        assert rh.dpressure_deps(e, *PARAMS) == pytest.approx(fd, rel=1e-6, abs=1e-6)


def test_j2_and_viscosities_match_numpy():
    rng = np.random.default_rng(2)
    d = rng.normal(size=(6, 300))
    j2 = np.array([rh.j2_invariant(*map(float, col)) for col in d.T])
    np.testing.assert_allclose(j2, rh.j2_invariant_np(*d), rtol=1e-12)
    # independent: 1/2 devD:devD of the full symmetric tensor
    D = np.array([[d[0], d[3], d[5]], [d[3], d[1], d[4]], [d[5], d[4], d[2]]])
    dev = D - np.einsum("kkn->n", D) / 3 * np.eye(3)[..., None]
    np.testing.assert_allclose(j2, 0.5 * np.einsum("ijn,ijn->n", dev, dev), rtol=1e-12)

    P = rng.uniform(0, 500, 300)
    J2 = rng.uniform(0, 4, 300) ** 2
    divv = rng.normal(size=300)
    for cap in (0.0, -1.0, 50.0):
        mu_np, kap_np = rh.frictional_viscosities_np(P, J2, divv, 0.5, 1e-3, cap)
        res = np.array([rh.frictional_viscosities(P[i], J2[i], divv[i], 0.5, 1e-3, cap)
                        for i in range(300)])
        np.testing.assert_allclose(res[:, 0], mu_np, rtol=1e-12)
        np.testing.assert_allclose(res[:, 1], kap_np, rtol=1e-12)
        if cap > 0:
            active = mu_np >= cap
            assert 10 < active.sum() < 290  # both branches exercised
            assert np.all(mu_np <= cap)


def test_mu_cap_keeps_ratio():
    q = math.sqrt(4 * 0.25 * 1e-6 + 1e-3**2)
    mu0, kap0 = rh.frictional_viscosities(400.0, 1e-6, 0.0, 0.5, 1e-3, 0.0)
    assert mu0 == pytest.approx(400 * 0.25 / q, rel=1e-14) and mu0 > 100
    mu, kap = rh.frictional_viscosities(400.0, 1e-6, 0.0, 0.5, 1e-3, 100.0)
    assert mu == pytest.approx(100.0, rel=1e-14)
    assert kap / mu == pytest.approx(1 / 0.25, rel=1e-14)
    mu_np, kap_np = rh.frictional_viscosities_np(np.array([400.0]), 1e-6, 0.0, 0.5, 1e-3, 100.0)
    assert kap_np[0] / mu_np[0] == pytest.approx(4.0, rel=1e-14)


def _simple_shear_T(gdot, phi_deg, eps=0.58):
    G = np.zeros((3, 3))
    G[0, 1] = gdot  # v_x = gdot * y
    return rh.powder_stress_np(np.array(eps), G, material(phi_deg)), rh.pressure(eps, *PARAMS)


@pytest.mark.parametrize("phi_deg", [30.0, 40.0])
@pytest.mark.parametrize("gdot", [1e-3, 1.0, 37.0])
def test_simple_shear(phi_deg, gdot):
    T, P = _simple_shear_T(gdot, phi_deg)
    abs_txy, t_n = ref.simple_shear_stress(P, phi_deg)
    assert abs(T[0, 1]) == pytest.approx(abs_txy, rel=1e-10)
    assert T[0, 1] == pytest.approx(T[1, 0], rel=1e-14)
    for i in range(3):
        assert T[i, i] == pytest.approx(t_n, rel=1e-10)
    assert abs(T[0, 2]) < 1e-12 * P and abs(T[1, 2]) < 1e-12 * P
    # devD:devD instead of J2 would give P sin(phi)/sqrt(2): must NOT be that
    assert abs(abs(T[0, 1]) - abs_txy / math.sqrt(2)) > 0.2 * abs_txy


def test_simple_shear_half_P_at_30():
    T, P = _simple_shear_T(2.0, 30.0)
    assert abs(T[0, 1]) / P == pytest.approx(0.5, rel=1e-10)


@pytest.mark.parametrize("d", [1e-2, 1.0, 50.0])
def test_uniaxial_compaction(d):
    G = np.diag([0.0, 0.0, -d])  # D = -grad v = diag(0, 0, d), compression
    T = rh.powder_stress_np(np.array(0.58), G, material(30.0))
    P = rh.pressure(0.58, *PARAMS)
    tzz, txx = ref.uniaxial_compaction_stress(P, 30.0)
    assert T[2, 2] == pytest.approx(tzz, rel=1e-12)
    assert T[0, 0] == pytest.approx(txx, rel=1e-12)
    assert T[1, 1] == pytest.approx(txx, rel=1e-12)
    assert round(T[2, 2] / P, 3) == 2.155
    assert round(T[0, 0] / T[2, 2], 3) == 0.799


def test_stress_tensor_newtonian_form():
    # mu = mu_N, kap = 0 must give T = P I - 2 mu S + 2/3 mu (div v) I (spec 3)
    rng = np.random.default_rng(3)
    G = rng.normal(size=(5, 3, 3))
    T = rh.stress_tensor_np(np.full(5, 2.0), np.full(5, 1.41), np.zeros(5), G)
    S = 0.5 * (G + np.swapaxes(G, -1, -2))
    div = np.trace(G, axis1=1, axis2=2)[:, None, None]
    expect = 2.0 * np.eye(3) - 2 * 1.41 * S + 2 / 3 * 1.41 * div * np.eye(3)
    np.testing.assert_allclose(T, expect, rtol=1e-13, atol=1e-13)


def test_viscous_dt_limit():
    mat = material(30.0, gdot_min=1e-3)
    eps = np.array([0.45, 0.58])
    J2 = np.array([0.25, 0.25])
    dt = rh.viscous_dt_limit_powder_np(eps, J2, np.zeros(2), mat, 3 / 1e-3**2)
    assert np.isinf(dt[0])  # P = 0: no viscous limit
    P = rh.pressure(0.58, *PARAMS)
    q = math.sqrt(0.25 * 4 * 0.25 + 1e-6)
    # spec 4: rho dx^2 q / (2 d P (1 + 4/3 sin^2 phi))
    expect = 1400 * 0.58 * 1e-6 * q / (2 * 3 * P * (1 + 4 / 3 * 0.25))
    assert dt[1] == pytest.approx(expect, rel=1e-12)
