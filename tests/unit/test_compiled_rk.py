"""The compiled RK4 loop against py-pde's own RK4 step (its independent reference), and
when the loop is used."""

from __future__ import annotations

import numpy as np
import pde
import pytest
from pde.solvers.runge_kutta import RungeKuttaSolver

from pde_powder.physics import rk_loop
from pde_powder.scene import load_scene
from pde_powder.simulation import Simulation
from pde_powder.stepping.compiled_rk import PowderRungeKuttaSolver
from pde_powder.stepping.registry import STEPPERS

CASES = {
    # moving walls with a square-wave switch inside the run, gravity, the variant rate
    "glycerin": ("glycerin-box", ["grid.cells=[3,12,5]", "run.t_end=0.02", "run.dt=5e-4"]),
    # frictional powder (capped), a Coulomb friction floor, hydrostatic start
    "powder": ("paper-box", ["grid.cells=[3,12,5]", 'material={kind="powder",mu_cap=100.0}',
                             "walls.z_lo.friction_deg=15.0", "run.t_end=0.004", "run.dt=2e-4"]),
}


def _run(solver_cls, sim, t0, t1, dt):
    """(solver, final state) of a fixed-step run of ``sim``'s PDE from t0 to t1 (s); the
    interval tracker splits the run into stretches, as a real run's trackers do."""
    solver = solver_cls(sim.pde, backend="numpy")
    tracker = pde.trackers.CallbackTracker(lambda s, t: None, interrupts=(t1 - t0) / 3)
    final = pde.Controller(solver, t_range=(t0, t1), tracker=[tracker]).run(
        sim.state0.copy(), dt=dt)
    return solver, final


@pytest.mark.parametrize("case", sorted(CASES))
def test_compiled_loop_equals_py_pdes_rk4_to_the_last_bit(case):
    name, over = CASES[case]
    sim = Simulation(load_scene(name, over), progress=False)
    run = sim.scene.run
    # across the glycerin box's first half period (T/2 = 0.88 s is far; start just before)
    t0 = 0.88 - 0.01 if case == "glycerin" else 0.0
    ours, a = _run(PowderRungeKuttaSolver, sim, t0, t0 + run.t_end, run.dt)
    ref, b = _run(RungeKuttaSolver, sim, t0, t0 + run.t_end, run.dt)
    assert ours.info["compiled_loop"].startswith("compiled RK4 loop")
    assert ours.info["steps"] == ref.info["steps"] > 10
    assert np.array_equal(a.data, b.data)
    assert not np.array_equal(a.data, sim.state0.data)  # the run moved something


def test_full_kernel_loop_equals_py_pdes_rk4():
    """model.specialise = false: the loop of rk_loop itself (full fused kernel)."""
    name, over = CASES["glycerin"]
    sim = Simulation(load_scene(name, over + ["model.specialise=false"]), progress=False)
    ours, a = _run(PowderRungeKuttaSolver, sim, 0.0, 0.005, 5e-4)
    ref, b = _run(RungeKuttaSolver, sim, 0.0, 0.005, 5e-4)
    assert ours._loop_function(sim.state0) is rk_loop.rk4_advance
    assert np.array_equal(a.data, b.data)


@pytest.mark.parametrize("extra, rate, reason", [
    (["run.adaptive=true"], "numba", "adaptive"),
    ([], "numpy", "numpy twin"),
    (["walls.z_lo.stick_layer=true"], "numba", "stick layer"),
])
def test_py_pdes_loop_runs_where_the_compiled_one_cannot(extra, rate, reason):
    name, over = CASES["glycerin"]
    sim = Simulation(load_scene(name, over + extra), progress=False, rate=rate)
    solver = PowderRungeKuttaSolver(sim.pde, backend="numpy",
                                    adaptive=sim.scene.run.adaptive)
    usable, why = solver.compiled_loop_reason(sim.state0)
    assert not usable and reason in why


def test_the_scene_stepper_runge_kutta_is_the_compiled_solver():
    assert STEPPERS["runge-kutta"].solver == PowderRungeKuttaSolver.name


def test_a_blow_up_stops_the_loop_at_the_first_non_finite_step():
    name, over = CASES["glycerin"]
    sim = Simulation(load_scene(name, over), progress=False)
    state = sim.state0.data.copy()
    args = sim.pde.kernel_args(sim.grid)
    loop = PowderRungeKuttaSolver(sim.pde, backend="numpy")._loop_function(sim.state0)
    # far above the acoustic limit (about 2e-3 s here): grows by orders per step
    bad = loop(state, 0.0, 0.5, 400, *args)
    assert 1 <= bad < 400
    assert not np.all(np.isfinite(state))
    assert loop(sim.state0.data.copy(), 0.0, 1e-4, 3, *args) == 0
