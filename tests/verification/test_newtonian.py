"""Newtonian verification: plates (spec 5.5) and Stokes' second problem (spec 5.6)."""

import functools
import math

import numpy as np
import pde
import pytest

from pde_powder.physics.reference import plates_device, stokes_depth, stokes_second_problem
from pde_powder.scene import load_scene
from pde_powder.simulation import Simulation

T = 1.76
V0 = 0.13


@functools.lru_cache(maxsize=None)
def _plates_errors(n, dt_factor=0.3):
    """Run plates on n cells across the gap for two periods; errors against the exact
    square-wave solution at every stored time that is not a switch instant (where the
    wall value jumps and the state is between its two limits)."""
    scene = load_scene("plates", [f"grid.cells=[1,{n},1]"])
    h = scene.box.size[1]
    nu = scene.material.mu / (scene.material.rho_s * scene.initial.eps)
    dx = h / n
    steps = math.ceil(scene.run.save_every / (dt_factor * dx * dx / nu))
    scene = load_scene("plates", [f"grid.cells=[1,{n},1]",
                                  f"run.dt={scene.run.save_every / steps!r}"])
    sim = Simulation(scene, progress=False)
    storage = pde.MemoryStorage()
    result = sim.run([storage.tracker(scene.run.save_every)])
    y = sim.grid.axes_coords[1]
    max_err, sq, times = 0.0, [], []
    for t, field in storage.items():
        k = t / (T / 2)
        if abs(k - round(k)) < 1e-6:
            continue
        err = field.data[1, 0, :, 0] - plates_device(y, t, h, V0, nu, T)
        max_err = max(max_err, float(np.max(np.abs(err))))
        sq.append(np.mean(err**2))
        times.append(t)
    assert times[-1] > 2 * T - scene.run.save_every - 1e-9  # two periods covered
    assert abs(result.trackers["mass_drift"].values[-1]) < 1e-12
    return max_err / V0, math.sqrt(np.mean(sq)) / V0


def test_plates_error_below_one_percent_of_v0():
    max_err, _ = _plates_errors(112)
    assert max_err < 0.01


@pytest.mark.filterwarnings("ignore:run.dt = .* times the stability limit:RuntimeWarning")
def test_plates_second_order_in_space():
    """dt scales with dx^2 (fixed dt nu/dx^2): the space-time RMS error falls 4x per
    refinement (measured orders 2.06 and 2.01). On 28 cells that step is above RK4's
    acoustic bound, which the run warns about; the plates flow has no v_y, so no acoustic
    mode is excited and the run stays stable."""
    errs = [_plates_errors(n)[1] for n in (28, 56, 112)]
    orders = [math.log2(errs[i] / errs[i + 1]) for i in range(2)]
    assert all(1.8 < p < 2.3 for p in orders), (errs, orders)


def test_stokes_amplitude_and_phase():
    """Fit u(y, t) = A(y) cos(w t - phi(y)) over the 5th period; compare with
    A = U exp(-y/d), phi = y/d for y < 3 d."""
    scene = load_scene("stokes")
    sim = Simulation(scene, progress=False)
    storage = pde.MemoryStorage()
    sim.run([storage.tracker(scene.run.save_every)])
    nu = scene.material.mu / (scene.material.rho_s * scene.initial.eps)
    d = stokes_depth(nu, T)
    w = 2 * math.pi / T
    y = sim.grid.axes_coords[1]
    ts = np.array(storage.times)
    sel = ts >= scene.run.t_end - T + 1e-9
    u = np.array([storage[i].data[1, 0, :, 0] for i in range(len(ts))])[sel]
    tt = ts[sel]
    assert len(tt) == 16
    c = 2 * np.mean(u * np.cos(w * tt)[:, None], axis=0)
    s = 2 * np.mean(u * np.sin(w * tt)[:, None], axis=0)
    amp = np.hypot(c, s)
    phase = np.arctan2(s, c)
    near = y < 3 * d
    assert near.sum() > 10
    np.testing.assert_allclose(amp[near], V0 * np.exp(-y[near] / d), atol=0.01 * V0)
    np.testing.assert_allclose(phase[near], y[near] / d, atol=0.03)
    # and pointwise against the periodic solution over that period
    exact = np.array([stokes_second_problem(y, t, V0, nu, T) for t in tt])
    assert np.max(np.abs(u - exact)) < 0.02 * V0
