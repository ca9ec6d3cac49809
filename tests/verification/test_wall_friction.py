"""Coulomb wall friction against the closed form of spec 7.1: a powder column (x, y
periodic, free top) on a floor moving at constant V along x moves with mass-mean velocity
min(g tan(phi_w) t, V) while tan(phi_w) < sin(phi), the floor passing tan(phi_w) times the
weight while it slips; above the internal limit the wall sticks and the run equals the
no-slip run; mass is conserved to round-off."""

import math

import numpy as np
import pde
import pytest

from pde_powder.physics.reference import friction_column_velocity
from pde_powder.scene import load_scene
from pde_powder.simulation import Simulation

V = 0.13
G = 9.81
COLUMN = ["box.size=[0.01,0.01,0.0508]", "grid.cells=[1,1,8]", "run.adaptive=false",
          *(f'walls.{s}={{kind="periodic"}}' for s in ("x_lo", "x_hi", "y_lo", "y_hi")),
          'diagnostics.trackers=["mass_drift","max_speed","wall_force","instability_guard"]']
# explicit: the capped material (mu_cap bounds the explicit viscous step, as in
# test_powder.py); the mass-mean velocity follows from the floor force alone, whatever
# the column's internal shear
EXPLICIT = ['material={kind="powder",mu_cap=100.0}', 'run.stepper="runge-kutta"']


def _floor(friction_deg=None):
    extra = "" if friction_deg is None else f", friction_deg={friction_deg}"
    return (f'walls.z_lo={{kind="moving", speed={V}, direction=[1.0,0.0,0.0], '
            f'waveform="constant"{extra}}}')


def _run(options, t_end, every):
    scene = load_scene("paper-box", COLUMN + options + [f"run.t_end={t_end}",
                                                        f"run.save_every={every}"])
    sim = Simulation(scene, progress=False)
    storage = pde.MemoryStorage()
    res = sim.run([storage.tracker(every)])
    t = np.array(storage.times)
    vmean = np.array([(s.data[0] * s.data[1]).sum() / s.data[0].sum() for s in storage])
    weight = G * sim.pde.mass(res.state)
    wf = res.trackers["wall_force"]
    floor = np.array([[-v["z_lo"][0], -v["z_lo"][2]] for v in wf.values]) / weight
    return t, vmean, np.array(wf.times), floor, res, storage


def _check_slipping(t, vmean, tf, floor, phi_w, t_slip, *, n_min, v_atol, f_rtol):
    """While the column slips: mean v_x against the closed form min(g tan(phi_w) t, V)
    (to ``v_atol`` V, at least ``n_min`` stored times) and the floor force over the weight
    against tan(phi_w) (to ``f_rtol``, away from the start and the catch-up); returns the
    mask of the tracker times used for the force."""
    ref = friction_column_velocity(t, V, phi_w, 30.0, G)
    slipping = t <= 0.8 * t_slip
    assert slipping.sum() >= n_min
    np.testing.assert_allclose(vmean[slipping], ref[slipping], atol=v_atol * V)
    mid = (tf > 0.2 * t_slip) & (tf <= 0.8 * t_slip)
    assert mid.sum() >= 4
    np.testing.assert_allclose(floor[mid, 0], math.tan(math.radians(phi_w)), rtol=f_rtol)
    return mid


@pytest.mark.parametrize("phi_w, t_end", [(10.0, 0.095), (15.0, 0.065)])
def test_column_on_a_moving_floor_explicit(phi_w, t_end):
    """Mass-mean v_x within 1 % of V of min(g tan(phi_w) t, V) while the floor slips
    (t <= 0.8 V / a); after the first settling of the column (t > 0.2 V / a) the floor
    force is tan(phi_w) times the weight within 2 % and times the floor's normal force
    within 1.5 % (the face passes tan(phi_w) P, the normal force also has the viscous
    normal stress of the capped material's internal shear); mass to round-off."""
    tan_w = math.tan(math.radians(phi_w))
    a = G * tan_w
    t_slip = V / a
    t, vmean, tf, floor, res, _ = _run(EXPLICIT + ["run.dt=2e-5", _floor(phi_w)], t_end,
                                       0.005)
    mid = _check_slipping(t, vmean, tf, floor, phi_w, t_slip, n_min=6, v_atol=0.01,
                          f_rtol=0.02)
    np.testing.assert_allclose(floor[mid, 0] / floor[mid, 1], tan_w, rtol=0.015)
    assert abs(res.trackers["mass_drift"].values[-1]) < 1e-12
    # the floor has caught up: the column approaches V and the friction drops
    assert vmean[-1] > 0.97 * V and floor[-1, 0] < 0.5 * tan_w


def test_friction_above_the_internal_limit_equals_no_slip_explicit():
    """phi_w = 40 deg (tan 0.84 > sin 30 deg): the same stored states as the no-slip floor,
    to the last bit."""
    _, v_f, _, f_f, res_f, st_f = _run(EXPLICIT + [_floor(40.0)], 0.02, 0.005)
    _, v_n, _, f_n, res_n, st_n = _run(EXPLICIT + [_floor()], 0.02, 0.005)
    for a, b in zip(st_f, st_n):
        np.testing.assert_array_equal(a.data, b.data)
    np.testing.assert_array_equal(f_f, f_n)
    assert v_f[-1] > 0.05 * V  # the no-slip floor does drag the column
    assert abs(res_f.trackers["mass_drift"].values[-1]) < 1e-12


# semi-implicit: the uncapped material (the paper box's default), at a step far above the
# explicit viscous limit; the friction rows are frozen per Picard iterate
SEMI = ['material={kind="powder"}', 'run.stepper="semi-implicit"', "run.dt=2e-4"]


@pytest.mark.parametrize("nonlinear", ["picard", "newton"])
def test_column_on_a_moving_floor_semi_implicit(nonlinear):
    """As the explicit test, phi_w = 15 deg, with the Picard tolerance of the scene
    (1e-3): mean v_x within 1.5 % of V of the closed form while slipping, floor force /
    weight within 3 % of tan(phi_w); mass to round-off. Newton's tangent keeps the friction
    rows frozen (viscous_ops), and converges to the same result."""
    phi_w = 15.0
    tan_w = math.tan(math.radians(phi_w))
    t_slip = V / (G * tan_w)
    t, vmean, tf, floor, res, _ = _run(SEMI + [_floor(phi_w), f'run.nonlinear="{nonlinear}"'],
                                       0.064, 0.004)
    _check_slipping(t, vmean, tf, floor, phi_w, t_slip, n_min=5, v_atol=0.015, f_rtol=0.03)
    assert abs(res.trackers["mass_drift"].values[-1]) < 1e-12
    assert vmean[-1] > 0.97 * V


def test_friction_above_the_internal_limit_equals_no_slip_semi_implicit():
    """phi_w = 40 deg on the semi-implicit stepper: the stored states equal the no-slip
    floor's to the last bit (every Picard iterate sticks, so the operators are the no-slip
    ones)."""
    _, v_f, _, f_f, _, st_f = _run(SEMI + [_floor(40.0)], 0.01, 0.005)
    _, v_n, _, f_n, _, st_n = _run(SEMI + [_floor()], 0.01, 0.005)
    for a, b in zip(st_f, st_n):
        np.testing.assert_array_equal(a.data, b.data)
    assert v_f[-1] > 0.05 * V
