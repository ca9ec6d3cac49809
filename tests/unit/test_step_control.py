"""The semi-implicit stepper's step control on hand-made states (no compiled kernel): the
adaptive acceptance rule against its formula, non-finite states and errors rejected, the
halving of fixed steps, and the landing on wall switches."""

import math

import numpy as np
import pytest
from pde.solvers.base import ConvergenceError

from pde_powder.stepping.options import StepControlOptions
from pde_powder.stepping.step_control import (FAILED_STEP_FACTOR, make_halving_advance,
                                              next_break, on_break, propose_step)

SHAPE = (2, 3, 2)
V_REF = 0.13
TOL = 1e-3


def _propose(old, new, h, rate_prev=None):
    ctl = {"rate_prev": rate_prev}
    out = propose_step(old, new, h, ctl, np.full(3, 1.0 / 0.01), 0.64,
                       control=StepControlOptions(adaptive=True, tolerance=TOL, v_ref=V_REF),
                       picard_last=1, picard_max=30, implicit_pressure=True, pde=None)
    return out, ctl


def _states(dv):
    old = np.zeros((4,) + SHAPE)
    old[0] = 0.58
    new = old.copy()
    new[1] = dv
    return old, new


def test_a_small_step_is_accepted_with_the_formula_s_next_step():
    # no previous rate: err = (h/2) max|v^{n+1} - v^n| / h / v_ref
    h, dv = 1e-3, 1e-4
    old, new = _states(dv)
    (accept, h_next, err), ctl = _propose(old, new, h)
    err_ref = 0.5 * dv / V_REF
    assert accept and err == pytest.approx(err_ref, rel=1e-12)
    assert h_next == pytest.approx(h * min(2.0, 0.9 * math.sqrt(TOL / err_ref)), rel=1e-12)
    np.testing.assert_array_equal(ctl["rate_prev"], (new[1:] - old[1:]) / h)


def test_a_large_error_is_rejected():
    old, new = _states(5 * TOL * V_REF)  # err = 2.5 tol
    (accept, h_next, err), ctl = _propose(old, new, 1e-3)
    assert not accept and err == pytest.approx(2.5 * TOL) and h_next < 1e-3
    assert ctl["rate_prev"] is None


@pytest.mark.parametrize("where", ["velocity", "eps"])
@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_a_non_finite_state_is_rejected(where, bad):
    """NaN compares False with every bound (err > tol, h > 1.5 h_cfl), so a NaN velocity
    would pass a comparison-only test; it must be rejected and the step shrink."""
    h = 1e-3
    old, new = _states(1e-5)
    new[1 if where == "velocity" else 0, 1, 1, 0] = bad
    (accept, h_next, err), ctl = _propose(old, new, h)
    assert not accept
    assert h_next == pytest.approx(FAILED_STEP_FACTOR * h)
    assert ctl["rate_prev"] is None  # nothing of the rejected step is kept


def test_a_nan_error_from_the_rate_history_is_rejected():
    h = 1e-3
    old, new = _states(1e-5)
    rate_prev = np.zeros((3,) + SHAPE)
    rate_prev[2, 0, 0, 0] = math.nan
    (accept, h_next, err), _ = _propose(old, new, h, rate_prev)
    assert math.isnan(err) and not accept and h_next == pytest.approx(FAILED_STEP_FACTOR * h)


def test_halving_redoes_a_failed_step_as_two_halves_down_to_the_last_halving():
    """A solve that fails for steps longer than H/4: the step H is done as 4 steps of H/4
    in order, after 1 + 2 failed attempts; at the last halving (depth max_halvings) the
    solve is told it is the last resort, and its failure ends the step."""
    H = 1.0
    calls = []

    def solve(state, t, h, last_resort):
        calls.append((t, h, last_resort))
        if h > H / 4 + 1e-12:
            raise ConvergenceError("too long")
        state[0] += h

    stats = {"retries": 0}
    state = np.zeros(1)
    make_halving_advance(solve, stats, max_halvings=2)(state, 0.0, H)
    done = [(t, h) for t, h, _ in calls if h <= H / 4 + 1e-12]
    assert done == [(0.0, 0.25), (0.25, 0.25), (0.5, 0.25), (0.75, 0.25)]
    assert state[0] == pytest.approx(H) and stats["retries"] == 3
    assert all(last for _, h, last in calls if h == 0.25)
    assert not any(last for _, h, last in calls if h > 0.25)

    def never(state, t, h, last_resort):
        raise ConvergenceError("never")

    with pytest.raises(ConvergenceError, match="never"):
        make_halving_advance(never, {"retries": 0}, max_halvings=2)(np.zeros(1), 0.0, H)


def test_steps_land_on_the_wall_switches():
    bps = ((0.0, 0.88),)  # a square wave of period 1.76 s switches every 0.88 s
    assert next_break(0.1, 10.0, bps) == pytest.approx(0.88)
    assert next_break(0.88, 10.0, bps) == pytest.approx(1.76)
    assert next_break(0.1, 0.5, bps) == 0.5  # t_end first
    assert on_break(1.76, bps) and on_break(0.88, bps)
    assert not on_break(0.0, bps) and not on_break(1.0, bps)


def test_stepper_options_are_checked_by_name():
    from pde_powder.stepping.options import NonlinearOptions
    from pde_powder.stepping.semi_implicit import SemiImplicitSolver

    solver = SemiImplicitSolver(None, picard_tol=1e-4, adaptive=True, dt_min=1e-8)
    assert solver.options.picard_tol == 1e-4 and solver.adaptive
    assert solver.control.dt_min == 1e-8 and solver.options.picard_max == 30  # default
    with pytest.raises(TypeError, match="picard_tolerance"):
        SemiImplicitSolver(None, picard_tolerance=1e-4)  # a misspelt option is not ignored
    with pytest.raises(ValueError, match="krylov"):
        NonlinearOptions(krylov="petsc")
    with pytest.raises(ValueError, match="nonlinear"):
        NonlinearOptions(nonlinear="broyden")
