"""The semi-implicit stepper: exact Newtonian solutions at steps above the explicit viscous
limit (first order in time, as claimed), and the powder cases at 100x and more."""

import math

import numpy as np
import pde

from pde_powder.physics.reference import plates_device, stokes_depth
from pde_powder.physics.rheology import pressure_np
from pde_powder.scene import load_scene
from pde_powder.simulation import Simulation

T = 1.76
V0 = 0.13
SEMI = 'run.stepper="semi-implicit"'
FIXED = "run.adaptive=false"
COLUMN = [FIXED, "box.size=[0.01,0.01,0.0508]", "walls.x_lo={kind=\"periodic\"}",
          "walls.x_hi={kind=\"periodic\"}", "walls.y_lo={kind=\"periodic\"}",
          "walls.y_hi={kind=\"periodic\"}"]
TRACKERS = 'diagnostics.trackers=["mass_drift","max_speed","wall_force","instability_guard"]'


def _plates_error(dt):
    scene = load_scene("plates", ["grid.cells=[1,112,1]", SEMI, f"run.dt={dt!r}"])
    sim = Simulation(scene, progress=False)
    storage = pde.MemoryStorage()
    res = sim.run([storage.tracker(scene.run.save_every)])
    h = scene.box.size[1]
    nu = scene.material.mu / scene.material.rho_s
    y = sim.grid.axes_coords[1]
    err = 0.0
    for t, field in storage.items():
        k = t / (T / 2)
        if abs(k - round(k)) > 1e-6:  # skip the switch instants
            err = max(err, float(np.abs(field.data[1, 0, :, 0] - plates_device(y, t, h, V0, nu, T)).max()))
    assert abs(res.trackers["mass_drift"].values[-1]) < 1e-12
    return err / V0, dt / sim.limits["viscous"]


def test_plates_first_order_in_time_beyond_the_explicit_limit():
    results = [_plates_error(T / 2 / n) for n in (80, 160, 320)]
    errors = [e for e, _ in results]
    assert results[0][1] > 8 and results[-1][1] > 2  # far above the explicit viscous step
    orders = [math.log2(errors[i] / errors[i + 1]) for i in range(2)]
    assert all(0.85 < p < 1.2 for p in orders), (errors, orders)
    assert errors[-1] < 0.006


def test_stokes_amplitude_and_phase_at_five_times_the_explicit_step():
    scene = load_scene("stokes", [SEMI, f"run.dt={T / 160!r}"])
    sim = Simulation(scene, progress=False)
    assert sim.dt > 5 * sim.limits["viscous"]
    storage = pde.MemoryStorage()
    sim.run([storage.tracker(scene.run.save_every)])
    nu = scene.material.mu / scene.material.rho_s
    d, w = stokes_depth(nu, T), 2 * math.pi / T
    y = sim.grid.axes_coords[1]
    ts = np.array(storage.times)
    sel = ts >= scene.run.t_end - T + 1e-9
    u = np.array([storage[i].data[1, 0, :, 0] for i in range(len(ts))])[sel]
    c = 2 * np.mean(u * np.cos(w * ts[sel])[:, None], axis=0)
    s = 2 * np.mean(u * np.sin(w * ts[sel])[:, None], axis=0)
    near = y < 3 * d
    np.testing.assert_allclose(np.hypot(c, s)[near], V0 * np.exp(-y[near] / d), atol=0.02 * V0)
    np.testing.assert_allclose(np.arctan2(s, c)[near], y[near] / d, atol=0.05)


def test_uncapped_hydrostatic_column_stays_at_rest_at_1000x_the_explicit_step():
    scene = load_scene("paper-box", COLUMN + [
        "grid.cells=[1,1,10]", "material={kind=\"powder\"}", "run.t_end=0.2",
        "run.save_every=0.05", SEMI, "run.dt=1e-4", TRACKERS])
    sim = Simulation(scene, progress=False)
    assert sim.dt > 1000 * sim.limits["viscous"]
    res = sim.run()
    assert max(res.trackers["max_speed"].values) < 1e-4 * V0
    assert abs(res.trackers["mass_drift"].values[-1]) < 1e-12
    wf = res.trackers["wall_force"].values[-1]
    weight = 9.81 * sim.pde.mass(res.state)
    assert abs((-wf["z_lo"][2] - wf["z_hi"][2]) / weight - 1) < 1e-5


def test_uncapped_powder_shear_transmits_p_sin_phi_at_1000x_the_explicit_step():
    """Powder between walls sliding at +-U (uniform eps, no gravity): the wall shear stress
    is P sin(phi), independent of the rate (spec 5.2), reached with dt >> explicit limit."""
    scene = load_scene("plates", [
        "material={kind=\"powder\"}", "initial.kind=\"uniform\"", "initial.eps=0.58",
        "grid.cells=[1,16,1]", "walls.y_lo={kind=\"moving\",speed=0.05,waveform=\"constant\"}",
        "walls.y_hi={kind=\"moving\",speed=-0.05,waveform=\"constant\"}", SEMI,
        "run.t_end=0.03", "run.save_every=0.01", "run.dt=1e-4", TRACKERS])
    sim = Simulation(scene, progress=False)
    assert sim.dt > 1000 * sim.limits["viscous"]
    res = sim.run()
    m = scene.material
    P = pressure_np(0.58, m.Fr, m.eps_min, m.eps_max, m.eta, m.p, m.delta)
    W, _, H = scene.box.size
    wf = res.trackers["wall_force"].values[-1]
    for side in ("y_lo", "y_hi"):
        np.testing.assert_allclose(abs(wf[side][0]) / (W * H), P * math.sin(math.radians(m.phi_deg)),
                                   rtol=1e-3)
    assert abs(res.trackers["mass_drift"].values[-1]) < 1e-12


def test_implicit_pressure_settles_the_uncapped_column_at_ten_times_the_acoustic_step():
    """Started uniform at eps = 0.55 without the viscosity cap, the column compacts to the
    lidded hydrostatic profile of spec 5.1 (the same reference as the explicit test in
    test_powder.py) with steps 10x the acoustic limit and ~1e5x the viscous one, which the
    linearised implicit pressure allows; mass to round-off, floor carries the weight."""
    from scipy import optimize

    from pde_powder.physics.reference import hydrostatic_powder_closed_form

    scene = load_scene("paper-box", COLUMN + [
        "grid.cells=[1,1,10]", "material={kind=\"powder\"}", "initial.kind=\"uniform\"",
        "initial.eps=0.55", "run.t_end=0.8", "run.save_every=0.2", SEMI, "run.dt=0.01",
        TRACKERS])
    sim = Simulation(scene, progress=False)
    assert sim.dt > 10 * sim.limits["acoustic"] and sim.dt > 1e4 * sim.limits["viscous"]
    res = sim.run()
    assert abs(res.trackers["mass_drift"].values[-1]) < 1e-12
    m = scene.material
    H = scene.box.size[2]
    z = sim.grid.axes_coords[2]

    def profile(d0):
        return hydrostatic_powder_closed_form(H - z + d0, m.Fr, m.eps_min, m.eps_max, m.rho_s,
                                              9.81)[0]

    d0 = optimize.brentq(lambda d: profile(d).mean() - 0.55, 0.0, 0.05)
    eps_ref = profile(d0)
    err0 = np.abs(sim.state0.data[0, 0, 0, :] - eps_ref).max()
    err = np.abs(res.state.data[0, 0, 0, :] - eps_ref).max()
    assert err < 0.15 * err0 and err < 2e-3, (err, err0)
    wf = res.trackers["wall_force"].values[-1]
    weight = 9.81 * sim.pde.mass(res.state)
    assert abs((-wf["z_lo"][2] - wf["z_hi"][2]) / weight - 1) < 1e-2


def test_implicit_pressure_is_stable_where_explicit_pressure_is_not():
    """Glycerin in the device (weakly compressible, c = 2.6 m/s) at 4x the acoustic limit:
    the explicit-pressure step (forward-backward, stable up to the acoustic limit) blows up
    or stops, the implicit one stays bounded by the wall speed and conserves mass."""
    from pde.solvers.base import ConvergenceError

    from pde_powder.diagnostics import SimulationUnstable

    base = ["grid.cells=[3,12,5]", SEMI, "run.t_end=0.22", "run.save_every=0.055"]
    probe = Simulation(load_scene("glycerin-box", base), progress=False)
    dt = 4 * probe.limits["acoustic"]
    dt = 0.055 / math.ceil(0.055 / dt)  # whole steps per save interval
    assert dt > 3 * probe.limits["acoustic"]
    res = Simulation(load_scene("glycerin-box", base + [f"run.dt={dt!r}"]), progress=False).run()
    assert float(np.abs(res.state.data[1:]).max()) < 1.01 * V0
    assert abs(res.trackers["mass_drift"].values[-1]) < 1e-12
    explicit = Simulation(load_scene("glycerin-box", base + [f"run.dt={dt!r}",
                                                             "run.pressure=\"explicit\""]),
                          progress=False)
    try:
        out = explicit.run()
    except (SimulationUnstable, ConvergenceError):
        return
    assert float(np.abs(out.state.data[1:]).max()) > 2 * V0 or not np.all(np.isfinite(out.state.data))
