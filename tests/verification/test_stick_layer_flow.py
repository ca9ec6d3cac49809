"""Stick layers in runs, on py-pde's explicit steppers and on ``semi-implicit``: the layer
carries the wall velocity at every stored time (a square wave switching inside the run),
mass is conserved to round-off, and steady plane Couette flow between two walls with
layers has its closed form, the wall force included.

Couette closed form. Walls at -U (y = 0) and +U (y = h), stick layers on both, Newtonian
viscosity mu. The layers hold the cell centres j = 0 and j = N-1 at -U and +U; the
material between them is sheared uniformly, so the steady profile is linear through the
layers' centres, ``v_j = -U + 2U j / (N - 1)``, with the effective gap ``h_eff = h - dy``
between them (the scheme's velocity is a cell-centre value: the layer's velocity acts at
its centre, half a cell from the wall). The wall-layer face carries no viscous stress (the
layer moves with the wall), so the whole wall force per area is the constraint force that
holds the layer against the shear stress of the material: ``mu 2U / h_eff``, along +x on
the wall at y = 0 (the material drags it forward) and -x on the other.
"""

import math

import numpy as np
import pde
import pytest

from pde_powder.scene import load_scene
from pde_powder.simulation import Simulation

T = 0.2  # s, square-wave period: one switch at T/2 inside the run
U = 0.1  # m/s


def _walls(waveform="square", period=T):
    extra = f", waveform='{waveform}'" + (f", period={period}" if period else "")
    return [f"walls.y_lo={{kind='moving', speed={U}, direction=[1,0,0]{extra}, stick_layer=true}}",
            f"walls.y_hi={{kind='moving', speed={-U}, direction=[1,0,0]{extra}, "
            "stick_layer=true}"]


STEPPERS = [
    pytest.param(["run.stepper='runge-kutta'"], id="runge-kutta"),
    pytest.param(["run.stepper='euler'", "run.adaptive=true", "run.tolerance=1e-4"],
                 id="euler-adaptive"),
    # py-pde jit-compiles the whole stepper (not cached): about a minute
    pytest.param(["run.stepper='adams-bashforth'", "run.backend='numba'"],
                 id="adams-bashforth-numba", marks=pytest.mark.slow),
    pytest.param(["run.stepper='semi-implicit'", "run.dt=0.005"], id="semi-implicit"),
    pytest.param(["run.stepper='semi-implicit'", "run.adaptive=true", "run.tolerance=1e-3"],
                 id="semi-implicit-adaptive"),
]


@pytest.mark.parametrize("stepper", STEPPERS)
def test_layer_carries_the_wall_velocity_at_every_stored_time(stepper):
    """Glycerin plates, 12 cells, square wave switching at T/2; states every T/16 (the
    switch instants included: there the layer carries the new half period's value)."""
    scene = load_scene("plates", ["grid.cells=[1,12,1]", "box.size=[0.01,0.02,0.01]",
                                  f"run.t_end={T}", f"run.save_every={T / 8}", *_walls(),
                                  *stepper])
    sim = Simulation(scene, progress=False)
    storage = pde.MemoryStorage()
    result = sim.run([storage.tracker(T / 16)])
    assert len(storage) == 17
    walls = {0: scene.walls.y_lo, -1: scene.walls.y_hi}
    for t, field in storage.items():
        k = t / (T / 2)
        at_switch = abs(k - round(k)) < 1e-9
        for j, wall in walls.items():
            expected = wall.velocity(t + (1e-6 * T if at_switch else 0.0))
            np.testing.assert_array_equal(field.data[1:, 0, j, 0], expected)
        assert abs(field.data[1, 0, 1, 0]) < U  # the next cell is solved, not imposed
    assert abs(result.trackers["mass_drift"].values[-1]) < 1e-14


@pytest.mark.parametrize("stepper", [
    pytest.param(["run.stepper='runge-kutta'", "run.dt=5e-4", "material.mu_cap=0.5"],
                 id="runge-kutta-capped"),
    pytest.param(["run.stepper='euler'", "run.dt=1e-4", "material.mu_cap=0.5",
                  "material.gdot_min=1.0"], id="euler-capped-floor"),
    pytest.param(["run.stepper='adams-bashforth'", "run.dt=2.5e-4", "material.mu_cap=0.5"],
                 id="adams-bashforth-capped"),
    pytest.param(["run.stepper='semi-implicit'", "run.dt=0.002", "run.pressure='implicit'"],
                 id="semi-implicit"),
    pytest.param(["run.stepper='semi-implicit'", "run.dt=0.002", "run.pressure='implicit'",
                  "run.nonlinear='newton'", "run.preconditioner='jacobi'",
                  "material.mu_cap=0.5", "material.gdot_min=1.0"],
                 id="semi-implicit-newton-capped-floor"),
])
def test_powder_box_mass_conserved_with_stick_layers(stepper):
    """The device on 4 x 6 x 5 cells with layers on the moving walls and on the floor:
    mass stays constant to round-off while the layers' eps moves by continuity. The
    moving walls' layers leave out the cells against the end walls x = 0, W
    (physics/stick_layer.py layer_cells), which the floor's layer takes at the floor."""
    scene = load_scene("paper-box", [
        "grid.cells=[4,6,5]", "run.t_end=0.01", "run.save_every=0.005", "run.adaptive=false",
        "walls.y_lo.stick_layer=true", "walls.y_hi.stick_layer=true",
        "walls.z_lo={kind='no_slip', stick_layer=true}",
        "diagnostics.trackers=['mass_drift', 'instability_guard', 'wall_force']", *stepper])
    sim = Simulation(scene, progress=False)
    storage = pde.MemoryStorage()
    result = sim.run([storage.tracker(0.005)])
    drift = result.trackers["mass_drift"].values
    assert max(abs(d) for d in drift) < 1e-13, drift
    first, last = storage[0].data, storage[-1].data
    np.testing.assert_array_equal(last[1:, 1:3, 0, 1:], np.broadcast_to(
        np.array(scene.walls.y_lo.velocity(0.01))[:, None, None], (3, 2, 4)))
    np.testing.assert_array_equal(last[1:, :, :, 0], 0.0)  # the floor layer at rest
    assert np.all(last[1, [0, 3], 0, 1:] != scene.walls.y_lo.velocity(0.01)[0])  # solved
    assert np.abs(last[0, :, 0, :] - first[0, :, 0, :]).max() > 1e-9  # layer eps moves
    force = result.trackers["wall_force"].values[-1]
    assert all(np.all(np.isfinite(force[side])) for side in force)


def _couette(stepper, n=10, h=0.01):
    scene = load_scene("plates", [
        f"grid.cells=[1,{n},1]", f"box.size=[0.01,{h},0.01]", "run.t_end=0.4",
        "run.save_every=0.1", *_walls("constant", None),
        "walls.y_lo.speed=-0.1", "walls.y_hi.speed=0.1",
        "diagnostics.trackers=['mass_drift', 'wall_force', 'instability_guard']", *stepper])
    sim = Simulation(scene, progress=False)
    result = sim.run()
    return scene, sim, result


@pytest.mark.parametrize("stepper", [
    pytest.param(["run.stepper='runge-kutta'"], id="runge-kutta"),
    pytest.param(["run.stepper='semi-implicit'", "run.dt=0.01"], id="semi-implicit"),
])
def test_couette_with_stick_layers_closed_form(stepper):
    n, h = 10, 0.01
    scene, sim, result = _couette(stepper, n, h)
    dy = h / n
    h_eff = h - dy
    v = result.state.data[1, 0, :, 0]
    exact = -U + 2 * U * np.arange(n) / (n - 1)
    np.testing.assert_allclose(v, exact, rtol=0, atol=1e-9 * U)
    np.testing.assert_array_equal(result.state.data[2:], 0.0)
    mu = scene.material.mu
    area = scene.box.size[0] * scene.box.size[2]
    tau = mu * 2 * U / h_eff  # Pa
    force = result.trackers["wall_force"].values[-1]
    np.testing.assert_allclose(force["y_lo"][0] / area, +tau, rtol=1e-8)
    np.testing.assert_allclose(force["y_hi"][0] / area, -tau, rtol=1e-8)
    # the closed form with the gap h (no layer) or h - 2 dy is 10-11 % off: the test can tell
    assert abs(mu * 2 * U / h - tau) > 0.05 * tau and abs(mu * 2 * U / (h - 2 * dy) - tau) > 0.05 * tau
    # all of it is the layers' constraint force: the wall faces carry no shear
    layer = sim.pde.stick_layer_forces(result.state, scene.run.t_end)
    np.testing.assert_allclose(-layer["y_lo"][0] / area, tau, rtol=1e-8)
    assert math.isfinite(result.trackers["mass_drift"].values[-1])
