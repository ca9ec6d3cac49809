"""Tests of the reference solutions (spec section 5) against independent checks."""

import math

import numpy as np
import pytest

from pde_powder.physics import reference as ref

NU = 1.41 / 1261  # glycerin, m^2/s
H, U, T = 0.2236, 0.13, 1.76
HYD = dict(Fr=1000.0, eps_min=0.50, eps_max=0.64, rho_s=1400.0, g=9.81)


@pytest.mark.parametrize("tau", [0.1, 0.5, 0.9, 1.5])
def test_square_wave_reaches_periodic_state(tau):
    y = np.concatenate([np.linspace(0, H, 23), [1e-3, H - 2e-3]])
    t = 20 * T + tau
    u_sw = ref.plates_square_wave(y, t, H, U, NU, T)
    u_per = ref.plates_periodic(y, t, H, U, NU, T)
    assert np.max(np.abs(u_sw - u_per)) < 1e-6 * U
    s = 1.0 if tau < T / 2 else -1.0
    assert u_per[0] == -U * s and u_per[22] == U * s
    # early on, the transient is still there: the check can fail
    early = ref.plates_square_wave(y, 0.5 * T + tau, H, U, NU, T)
    assert np.max(np.abs(early - ref.plates_periodic(y, 0.5 * T + tau, H, U, NU, T))) > 1e-3 * U


def test_step_response_bcs_and_initial_state():
    y = np.linspace(0, H, 11)
    u0 = ref.plates_step_response(y, 0.0, H, U, NU)
    assert u0[0] == -U and u0[-1] == U and np.all(u0[1:-1] == 0)
    for t in (1e-3, 0.2, 3.0):
        u = ref.plates_step_response(y, t, H, U, NU)
        assert u[0] == pytest.approx(-U, abs=1e-12) and u[-1] == pytest.approx(U, abs=1e-12)
    # short time: interior still nearly at rest, but the series has converged
    u = ref.plates_step_response(np.array([H / 2, H / 4]), 1e-3, H, U, NU)
    assert np.all(np.abs(u) < 1e-10)
    # long time: linear Couette profile
    u = ref.plates_step_response(y, 200.0, H, U, NU)
    np.testing.assert_allclose(u, U * (2 * y / H - 1), atol=1e-12)


@pytest.mark.parametrize("y0,t0", [(0.02, 0.05), (0.05, 0.3), (0.1, 1.0), (0.18, 2.5)])
def test_step_response_solves_diffusion(y0, t0):
    hy, ht = 1e-4 * H, 1e-4 * t0
    u = lambda yy, tt: ref.plates_step_response(np.array([yy]), tt, H, U, NU)[0]
    u_t = (u(y0, t0 + ht) - u(y0, t0 - ht)) / (2 * ht)
    u_yy = (u(y0 + hy, t0) - 2 * u(y0, t0) + u(y0 - hy, t0)) / hy**2
    assert abs(u_t) > 1e-4  # a non-trivial point
    assert u_t == pytest.approx(NU * u_yy, rel=1e-5)


def test_square_wave_and_device_convention():
    t = 0.75 * T  # second half-period: s = -1
    y = np.array([0.0, 0.05, H])
    u = ref.plates_square_wave(y, t, H, U, NU, T)
    assert u[0] == pytest.approx(U, abs=1e-12) and u[-1] == pytest.approx(-U, abs=1e-12)
    d = ref.plates_device(y, t, H, U, NU, T)
    np.testing.assert_array_equal(d, -u)
    # device: y = 0 wall moves at +v0 s(t)
    d1 = ref.plates_device(y, 0.25 * T, H, U, NU, T)
    assert d1[0] == pytest.approx(U, abs=1e-12) and d1[-1] == pytest.approx(-U, abs=1e-12)


def test_stokes_second_problem():
    per, Uw = 1.76, 0.13
    dep = ref.stokes_depth(NU, per)
    assert dep == pytest.approx(math.sqrt(2 * NU / (2 * math.pi / per)), rel=1e-15)
    for t in (0.0, 0.3, 1.1):
        assert ref.stokes_second_problem(0.0, t, Uw, NU, per) == pytest.approx(
            Uw * math.cos(2 * math.pi * t / per), rel=1e-14)
    for y0, t0 in [(0.005, 0.4), (0.02, 1.3), (0.04, 0.9)]:
        hy, ht = 1e-3 * dep, 1e-4 * per
        u = lambda yy, tt: float(ref.stokes_second_problem(yy, tt, Uw, NU, per))
        u_t = (u(y0, t0 + ht) - u(y0, t0 - ht)) / (2 * ht)
        u_yy = (u(y0 + hy, t0) - 2 * u(y0, t0) + u(y0 - hy, t0)) / hy**2
        scale = abs(u(y0, t0)) * 2 * math.pi / per + 1e-30
        assert abs(u_t - NU * u_yy) < 1e-5 * max(abs(u_t), scale)


def _p33(e):
    return 1000.0 * max(e - 0.5, 0.0) ** 3 / (0.64 - e) ** 3


def test_hydrostatic_closed_form_vs_quadrature():
    depth = np.array([0.0, 1e-5, 1e-3, 0.01, 0.0292, 0.0508, 0.5])
    eps, P = ref.hydrostatic_powder_closed_form(depth, **HYD)
    eps_q = ref.hydrostatic_eps_quadrature(depth, _p33, 0.5, 0.64, 1400.0, 9.81)
    np.testing.assert_allclose(eps_q, eps, rtol=0, atol=1e-8)
    assert eps[0] == 0.5 and P[0] == 0.0
    np.testing.assert_allclose(P[1:], [_p33(e) for e in eps[1:]], rtol=1e-10)
    assert np.all(np.diff(eps) > 0)
    # with the derivative given explicitly the answer is the same
    dp = lambda e: 3000.0 * (e - 0.5) ** 2 * (0.64 - e + (e - 0.5)) / (0.64 - e) ** 4
    eps_d = ref.hydrostatic_eps_quadrature(depth[:5], _p33, 0.5, 0.64, 1400.0, 9.81,
                                           dpressure_func=dp)
    np.testing.assert_allclose(eps_d, eps[:5], rtol=0, atol=1e-8)


def test_hydrostatic_bottom_pressure_is_weight():
    Hcol = 0.0508
    # fine grid graded towards the surface, where eps - eps_min ~ depth^(1/3)
    depth = Hcol * np.linspace(0.0, 1.0, 3001) ** 3
    eps, P = ref.hydrostatic_powder_closed_form(depth, **HYD)
    weight = HYD["g"] * HYD["rho_s"] * np.trapezoid(eps, depth)
    assert P[-1] == pytest.approx(weight, rel=1e-6)
    # near the surface P = rho_s g eps_min depth
    assert P[1] == pytest.approx(1400 * 9.81 * 0.5 * depth[1], rel=1e-4)
    # column_bottom_pressure: midpoint rule on a cell-centred profile
    nz = 4000
    dz = Hcol / nz
    eps_c, _ = ref.hydrostatic_powder_closed_form((np.arange(nz) + 0.5) * dz, **HYD)
    assert ref.column_bottom_pressure(eps_c, dz, 1400.0, 9.81) == pytest.approx(P[-1], rel=1e-5)
    assert ref.column_bottom_pressure(np.full(10, 0.55), 0.01, 1400.0, 9.81) == pytest.approx(
        9.81 * 1400 * 0.55 * 0.1, rel=1e-14)


def test_quadrature_raises_beyond_eps_max():
    floored = lambda e: 1000.0 * max(e - 0.5, 0.0) ** 3 / max(0.64 - e, 0.01) ** 3
    with pytest.raises(ValueError):
        ref.hydrostatic_eps_quadrature(np.array([1e4]), floored, 0.5, 0.64, 1400.0, 9.81)


def test_homogeneous_flows():
    assert ref.critical_repose_angle_deg(30.0) == pytest.approx(26.565, abs=5e-4)
    assert ref.repose_acceleration(26.0, 30.0, 9.81) == 0.0
    assert ref.repose_acceleration(26.6, 30.0, 9.81) > 0.0
    th = math.radians(35.0)
    assert ref.repose_acceleration(35.0, 30.0, 9.81) == pytest.approx(
        9.81 * (math.sin(th) - 0.5 * math.cos(th)), rel=1e-14)
    txy, tn = ref.simple_shear_stress(100.0, 30.0)
    assert txy == pytest.approx(50.0, rel=1e-14) and tn == 100.0
    tzz, txx = ref.uniaxial_compaction_stress(1.0, 30.0)
    assert round(tzz, 3) == 2.155 and round(txx / tzz, 3) == 0.799


def test_acoustic_speed_fd():
    # c^2 = P'/rho_s, P' by finite difference of the spec-2 law
    for e0 in (0.55, 0.6):
        h = 1e-6
        dp = (_p33(e0 + h) - _p33(e0 - h)) / (2 * h)
        c = ref.acoustic_speed(e0, 1400.0, 1000.0, 0.5, 0.64, 3.0, 3.0, 0.01)
        assert c == pytest.approx(math.sqrt(dp / 1400.0), rel=1e-7)
    assert ref.acoustic_speed(0.45, 1400.0, 1000.0, 0.5, 0.64, 3.0, 3.0, 0.01) == 0.0
