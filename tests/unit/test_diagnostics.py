"""Trackers and reductions against exact values."""

import numpy as np
import pde

from pde_powder.diagnostics import TRACKERS, make_tracker
from pde_powder.diagnostics.reductions import eps_violation
from pde_powder.model import PowderFlowPDE, make_grid
from pde_powder.scene import load_scene


def test_wall_force_of_couette_flow_is_mu_u_over_l_times_area():
    """Steady linear shear between y = 0 (at rest) and y = L (moving at U): the fluid
    drags the upper wall back with mu U / L per unit area and the lower one forward."""
    U = 0.1
    scene = load_scene("plates", ["grid.cells=[1,16,1]", "walls.y_lo={kind=\"no_slip\"}",
                                  f"walls.y_hi={{kind=\"moving\",speed={U},waveform=\"constant\"}}"])
    grid = make_grid(scene)
    model = PowderFlowPDE.from_scene(scene)
    W, L, H = scene.box.size
    y = grid.axes_coords[1]
    v = np.zeros((3,) + grid.shape)
    v[0, 0, :, 0] = U * y / L
    state = pde.FieldCollection([pde.ScalarField(grid, 1.0), pde.VectorField(grid, v)])
    forces = make_tracker("wall_force", model, 0.1).measure(state, 0.5)
    tau = scene.material.mu * U / L
    np.testing.assert_allclose(forces["y_hi"], [-tau * W * H, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(forces["y_lo"], [tau * W * H, 0.0, 0.0], atol=1e-12)
    assert "x_lo" not in forces  # periodic sides carry no wall


def test_eps_violation_names_the_problem():
    assert eps_violation(np.array([0.5, 0.6]), 0.64) is None
    assert "eps_max" in eps_violation(np.array([0.5, 0.65]), 0.64)
    assert "<= 0" in eps_violation(np.array([-0.1, 0.6]), 0.64)
    assert "not finite" in eps_violation(np.array([np.nan, 0.6]), 0.64)


def test_every_registered_tracker_measures_a_state():
    scene = load_scene("glycerin-box", ["grid.cells=[3,6,4]"])
    grid = make_grid(scene)
    model = PowderFlowPDE.from_scene(scene)
    rng = np.random.default_rng(0)
    state = pde.FieldCollection([pde.ScalarField(grid, 1.0),
                                 pde.VectorField(grid, 0.01 * rng.standard_normal((3,) + grid.shape))])
    for name in TRACKERS:
        tracker = make_tracker(name, model, 0.1)
        tracker.initialize(state, {})
        tracker.handle(state, 0.0)
        assert tracker.times == [0.0] and tracker.values[0] is not None
