"""What the semi-implicit stepper does when a step's solve fails: a fixed step accepted
unconverged at the last halving warns once and is counted, one that does not approach a
solution ends the run with a clear error, and an adaptive step with a NaN is rejected."""

import warnings

import numpy as np
import pde
import pytest

from pde_powder.diagnostics import SimulationUnstable
from pde_powder.scene import load_scene
from pde_powder.simulation import Simulation
from pde_powder.stepping.nonlinear import UnconvergedStepWarning, ViscousStep
from pde_powder.stepping.options import StepControlOptions

DT = 1e-3


def _fixed_box(*extra, steps=2):
    """The tiny paper box (walls start at t = 0) with fixed semi-implicit steps of DT."""
    return Simulation(load_scene("paper-box", [
        "grid.cells=[3,8,4]", f"run.t_end={steps * DT!r}", f"run.save_every={steps * DT!r}",
        "run.adaptive=false", f"run.dt={DT!r}", 'diagnostics.trackers=["mass_drift"]',
        *extra]), progress=False)


def test_unconverged_fixed_steps_are_accepted_with_one_warning_and_counted():
    """picard_max = 2 cannot reach picard_tol = 1e-12: every attempt fails, each step is
    halved max_halvings times, and each of its 2**max_halvings pieces is accepted at the
    last halving (its change after two iterations is far below 1). One warning per run,
    every accepted piece in the count."""
    steps = 2
    pieces = 2 ** StepControlOptions().max_halvings
    sim = _fixed_box("run.picard_max=2", "run.picard_tol=1e-12", steps=steps)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = sim.run()
    ours = [w for w in caught if issubclass(w.category, UnconvergedStepWarning)]
    assert len(ours) == 1
    assert "accepted_unconverged" in str(ours[0].message) and "run.picard_max" in str(
        ours[0].message)
    st = res.info["solver"]["semi_implicit"]
    assert st["steps"] == steps
    assert st["accepted_unconverged"] == steps * pieces
    assert st["retries"] == steps * (pieces - 1)  # 1 + 2 + 4 + 8 failed attempts a step
    assert 1e-12 < st["accepted_worst_change"] < 1.0
    assert np.all(np.isfinite(res.state.data))
    assert abs(res.trackers["mass_drift"].values[-1]) < 1e-12  # continuity still exact


def test_a_converged_run_counts_no_unconverged_step():
    with warnings.catch_warnings():
        warnings.simplefilter("error", UnconvergedStepWarning)
        res = _fixed_box().run()
    st = res.info["solver"]["semi_implicit"]
    assert st["accepted_unconverged"] == 0 and st["accepted_worst_change"] == 0.0


def test_iterations_that_do_not_approach_a_solution_end_the_run():
    """One iteration from rest changes v by 100 % (the first iterate is v^n = 0), so even
    the last halving has nothing to accept: the stepper's ConvergenceError, which the run
    reports as SimulationUnstable, names the keys to change."""
    with pytest.raises(SimulationUnstable,
                       match=r"converge.*run\.picard_max = 1.*reduce run\.dt"):
        _fixed_box("run.picard_max=1", "run.picard_tol=1e-12").run()


def test_an_adaptive_step_with_a_nan_is_rejected_and_the_run_goes_on(monkeypatch):
    """A NaN written into the velocity of one solved step (as an overflow would) must be
    rejected by the step control, not accepted because NaN > tol is False: the run retries
    with a shorter step and ends at t_end with finite states only."""
    finish = ViscousStep._finish
    calls = [0]

    def poisoned(self, state_data, *args):
        finish(self, state_data, *args)
        calls[0] += 1
        if calls[0] == 3:
            state_data[1, 0, 0, 0] = np.nan

    monkeypatch.setattr(ViscousStep, "_finish", poisoned)
    t_end = 8 * DT
    scene = load_scene("paper-box", ["grid.cells=[2,8,3]", f"run.t_end={t_end!r}",
                                     f"run.save_every={t_end / 2!r}", "run.adaptive=true",
                                     'diagnostics.trackers=["mass_drift"]'])
    storage = pde.MemoryStorage()
    res = Simulation(scene, progress=False).run([storage.tracker(t_end / 2)])
    st = res.info["solver"]["semi_implicit"]
    assert calls[0] > 3 and st["rejected"] >= 1
    np.testing.assert_allclose(storage.times[-1], t_end, rtol=1e-12)
    for _, field in storage.items():
        assert np.all(np.isfinite(field.data))
