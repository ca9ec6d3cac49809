"""Powder verification against spec section 5: simple shear and compaction through the
discrete face stresses, the hydrostatic column, and repose on a slope."""

import math

import numpy as np
import pde
import pytest
from scipy import optimize

from pde_powder.model import PowderFlowPDE, make_grid
from pde_powder.physics import fv_kernel as K
from pde_powder.physics.reference import hydrostatic_powder_closed_form, repose_acceleration
from pde_powder.physics.rheology import pressure_np
from pde_powder.scene import load_scene
from pde_powder.simulation import Simulation

# these checks of the explicit path take the capped material and RK4 (the paper box's
# defaults, uncapped and semi-implicit, are checked in test_semi_implicit.py)
EXPLICIT = ['material={kind="powder",mu_cap=100.0}', 'run.stepper="runge-kutta"',
            "run.adaptive=false"]
COLUMN = [*EXPLICIT, "box.size=[0.01,0.01,0.0508]", "walls.x_lo={kind=\"periodic\"}",
          "walls.x_hi={kind=\"periodic\"}", "walls.y_lo={kind=\"periodic\"}",
          "walls.y_hi={kind=\"periodic\"}"]


def _shear_box(nx, ny, nz):
    scene = load_scene("paper-box", [*EXPLICIT, f"grid.cells=[{nx},{ny},{nz}]",
                                     "material={kind=\"powder\",gdot_min=1e-9}"])
    grid = make_grid(scene)
    return scene, grid, PowderFlowPDE.from_scene(scene)


@pytest.mark.parametrize("gdot", [0.1, 1.0, 10.0])
def test_simple_shear_face_stress_is_rate_independent(gdot):
    """v_x = gdot y with uniform eps: on every interior y-face |T_yx| = P sin(phi) and
    T_yy = P, whatever the rate (spec 5.2), from the fused kernel's face fluxes."""
    scene, grid, model = _shear_box(3, 6, 4)
    y = grid.axes_coords[1]
    data = np.zeros((4,) + grid.shape)
    data[0] = 0.58
    data[1] = gdot * y[None, :, None]
    dx, g, mat, kind, par = model.kernel_args(grid)
    fx, fy, fz = (np.empty((4, 4, 6, 4)), np.empty((4, 3, 7, 4)), np.empty((4, 3, 6, 5)))
    K.face_fluxes(data, 0.3, dx, mat, kind, par, fx, fy, fz)
    m = scene.material
    P = pressure_np(0.58, m.Fr, m.eps_min, m.eps_max, m.eta, m.p, m.delta)
    inner = fy[:, 1:-1, 1:-1, 1:-1]  # away from the walls of the box
    # momentum flux minus advection (rho v_y v = 0 here): T_yx and T_yy
    np.testing.assert_allclose(np.abs(inner[1]), P * math.sin(math.radians(m.phi_deg)), rtol=1e-9)
    np.testing.assert_allclose(inner[2], P, rtol=1e-9)
    np.testing.assert_allclose(inner[0], 0.0, atol=1e-15)


@pytest.mark.parametrize("d", [0.05, 2.0])
def test_uniaxial_compaction_face_stress(d):
    """v_z = -d z (D = diag(0, 0, d)): on z-faces T_zz/P = 2.155, on x-faces T_xx/T_zz = 0.799
    (spec 5.3); the advective part rho u_n v is removed using the face values."""
    scene, grid, model = _shear_box(4, 4, 6)
    z = grid.axes_coords[2]
    data = np.zeros((4,) + grid.shape)
    data[0] = 0.58
    data[3] = -d * z[None, None, :]
    dx, g, mat, kind, par = model.kernel_args(grid)
    fx, fy, fz = (np.empty((4, 5, 4, 6)), np.empty((4, 4, 5, 6)), np.empty((4, 4, 4, 7)))
    K.face_fluxes(data, 0.0, dx, mat, kind, par, fx, fy, fz)
    m = scene.material
    P = pressure_np(0.58, m.Fr, m.eps_min, m.eps_max, m.eta, m.p, m.delta)
    zf = np.arange(1, 6) * dx[2]
    vz_face = -d * zf
    adv = m.rho_s * 0.58 * vz_face**2
    Tzz = fz[3, 1:-1, 1:-1, 1:-1] - adv[None, None, :]
    Txx = fx[1, 1:-1, 1:-1, 1:-1]
    np.testing.assert_allclose(Tzz / P, 2.155, atol=5e-4)
    np.testing.assert_allclose(Txx[:, :, 1:-1] / Tzz[:, :, 1:-1].mean(), 0.799, atol=5e-4)


def _column(kind, nz, t_end, extra=()):
    scene = load_scene("paper-box", COLUMN + [f"grid.cells=[1,1,{nz}]", f"initial.kind=\"{kind}\"",
                                              "initial.eps=0.55", f"run.t_end={t_end}",
                                              f"run.save_every={t_end / 4!r}",
                                              "diagnostics.trackers=[\"mass_drift\",\"max_speed\","
                                              "\"wall_force\",\"instability_guard\"]", *extra])
    sim = Simulation(scene, progress=False)
    return sim, sim.run()


def _force_balance(sim, result):
    """(F_bottom - F_top) / weight - 1 at the end of the run."""
    wf = result.trackers["wall_force"].values[-1]
    weight = sim.pde.mass(result.state) * 9.81
    return (-wf["z_lo"][2] - wf["z_hi"][2]) / weight - 1.0


def test_hydrostatic_column_stays_at_rest():
    """Started at the spec 5.1 profile (mu_cap = 100 Pa s only damps the approach; the rest
    state itself is rate independent), the column stays at rest within 1e-3 v0 for 0.05 s
    (about 5 sound crossings of its height, c ~ 4.7 m/s), conserves mass to round-off,
    and the floor carries the weight (minus the lid's small load).

    Measured on this grid: the largest speed, 6.6e-4 v0, is reached in the first 0.01 s and
    decays after; the force imbalance decays from 1.2e-4 at 0.01 s to 5.1e-5 at 0.05 s
    (1.0e-5 at 0.15 s), so 0.05 s keeps a factor 2 on the 1e-4 bound."""
    sim, res = _column("hydrostatic", 10, 0.05)
    assert max(res.trackers["max_speed"].values) < 1e-3 * 0.13
    assert abs(res.trackers["mass_drift"].values[-1]) < 1e-12
    assert abs(_force_balance(sim, res)) < 1e-4
    # the floor pressure equals g times mass per area up to the lid load (a few Pa)
    wf = res.trackers["wall_force"].values[-1]
    area = 0.01 * 0.01
    g_mass = 9.81 * sim.pde.mass(res.state) / area
    assert abs(-wf["z_lo"][2] / area - g_mass) < 0.02 * g_mass


def test_uniform_column_settles_to_the_lidded_hydrostatic_profile():
    """Started uniform at eps = 0.55, the column compacts towards the hydrostatic profile with
    the lid pressure P_top (the rigid flat surface carries a load) that keeps its mass:
    eps(z) = eps_hydro(depth + d0) with d0 fixed by the mass; mass is conserved to round-off.

    Measured on this grid, the largest deviation from that profile over its start value
    err/err0 is 0.60 at 0.05 s, 0.17 at 0.2 s, 0.03 (4.6e-4) at 0.35-0.45 s, then it grows
    slowly again (0.125 and 2.0e-3 at 0.8 s), so the check is made at 0.4 s."""
    sim, res = _column("uniform", 10, 0.4)
    assert abs(res.trackers["mass_drift"].values[-1]) < 1e-12
    m = sim.scene.material
    H = sim.scene.box.size[2]
    z = sim.grid.axes_coords[2]
    eps_num = res.state.data[0, 0, 0, :]

    def profile(d0):
        return hydrostatic_powder_closed_form(H - z + d0, m.Fr, m.eps_min, m.eps_max, m.rho_s, 9.81)[0]

    d0 = optimize.brentq(lambda d: profile(d).mean() - 0.55, 0.0, 0.05)
    eps_ref = profile(d0)
    err0 = np.abs(sim.state0.data[0, 0, 0, :] - eps_ref).max()
    err = np.abs(eps_num - eps_ref).max()
    assert err < 0.15 * err0  # settled most of the way
    assert err < 2e-3
    assert abs(_force_balance(sim, res)) < 1e-2


@pytest.mark.parametrize("theta_deg, t_end", [(20.0, 0.08), (35.0, 0.12)])
def test_repose_on_an_inclined_layer(theta_deg, t_end):
    """A layer on a slope (gravity tilted by theta in the x-z plane, x periodic, no-slip floor,
    free surface): below tan(theta) = sin(phi) (26.57 deg) it does not accelerate; above, its
    upper half accelerates at g (sin theta - cos theta sin phi) (spec 5.4).

    gdot_min = 0.1 1/s instead of the default: the rate-independent law only yields the
    criterion at shear rates >> gdot_min, and the explicit step scales with gdot_min. Below
    the angle the regularised material then creeps steadily at a rate of order gdot_min
    (bounded, not accelerating); tolerance 3 % of the predicted acceleration above it.

    The acceleration is taken over the last 0.04 s, after the start-up transient. Measured
    on this grid (0.04 s windows): at 35 deg the error to the prediction is 27 % ending at
    0.04 s, 4.7 % at 0.08 s, 1.3 % at 0.12 s and 0.4 % at 0.16 s, hence t_end = 0.12 s; at
    20 deg |acc| is 0.06 g sin(theta) ending at 0.04 s and below 8e-4 g sin(theta) from
    0.06 s on, with the speed below 0.0081 m/s, hence t_end = 0.08 s."""
    g = 9.81
    th = math.radians(theta_deg)
    scene = load_scene("paper-box", COLUMN + [
        "grid.cells=[1,1,8]", f"gravity=[{g * math.sin(th)!r},0.0,{-g * math.cos(th)!r}]",
        "material={kind=\"powder\",gdot_min=0.1}", f"run.t_end={t_end!r}",
        "run.save_every=0.02"])
    sim = Simulation(scene, progress=False)
    storage = pde.MemoryStorage()
    sim.run([storage.tracker(0.02)])
    t = np.array(storage.times)
    assert t[-1] == pytest.approx(t_end) and t[-1] - t[-3] == pytest.approx(0.04)
    u = np.array([storage[i].data[1, 0, 0, 4:].mean() for i in range(len(t))])
    acc = (u[-1] - u[-3]) / (t[-1] - t[-3])
    expected = repose_acceleration(theta_deg, 30.0, g)
    if expected == 0:
        assert abs(acc) < 0.01 * g * math.sin(th)
        assert np.abs(u).max() < 0.02  # creep of order gdot_min * H
    else:
        assert acc == pytest.approx(expected, rel=0.03)
