"""Step control of the semi-implicit stepper: recursive halving of a failed fixed step, and
the adaptive controller (error estimate, target Courant number, Picard effort, steps that
land on tracker times and wall switches and restart small after a switch).
"""

from __future__ import annotations

import math

import numpy as np
from pde.solvers.base import ConvergenceError

from ..physics import fv_kernel as K
from .options import StepControlOptions

#: rejected adaptive steps in a row that end a run (ConvergenceError) instead of looping
MAX_REJECTIONS_IN_A_ROW = 60
#: the next adaptive step after a failed solve or a non-finite state, relative to the step
FAILED_STEP_FACTOR = 0.25


def is_interrupt(exc: BaseException) -> bool:
    """Whether ``exc`` is Ctrl-C: a KeyboardInterrupt, or the SystemError a numba call
    raises when the interrupt arrives inside it."""
    return isinstance(exc, KeyboardInterrupt) or (
        isinstance(exc, SystemError)
        and isinstance(exc.__cause__ or exc.__context__, KeyboardInterrupt))


def make_halving_advance(solve, stats: dict, max_halvings: int):
    """``advance(state_data, t, h, depth=0)``: one fixed step of h (s) in place by
    ``solve(state_data, t, h, last_resort)``; a step that raises ConvergenceError is redone
    as two half steps, recursively, at most ``max_halvings`` times (counted in
    ``stats["retries"]``). The last halving's solve is called with ``last_resort`` (see
    :meth:`.nonlinear.ViscousStep.solve`); its failure ends the run."""

    def advance(state_data, t, h, depth=0):
        backup = state_data.copy()
        try:
            solve(state_data, t, h, depth >= max_halvings)
        except ConvergenceError:
            if depth >= max_halvings:
                raise
            stats["retries"] += 1
            state_data[...] = backup
            advance(state_data, t, h / 2, depth + 1)
            advance(state_data, t + h / 2, h / 2, depth + 1)

    return advance


def next_break(t: float, t_end: float, breakpoints) -> float:
    """The first wall switch after t (s), or t_end if that comes first."""
    t_b = t_end
    for phase, interval in breakpoints:
        k = math.floor((t - phase) / interval + 1e-9) + 1
        t_b = min(t_b, phase + k * interval)
    return t_b


def on_break(t: float, breakpoints) -> bool:
    """Whether t is a wall switch (also when it coincides with a tracker time: the
    switches of the paper box fall on its stored states)."""
    tol_t = 1e-12 * max(1.0, abs(t))
    for phase, interval in breakpoints:
        k = round((t - phase) / interval)
        if t > tol_t and abs(t - (phase + k * interval)) < tol_t:
            return True
    return False


def propose_step(old, new, h, ctl, inv_dx, eps_max, *, control: StepControlOptions,
                 picard_last: int, picard_max: int, implicit_pressure: bool, pde):
    """Accept or reject the step old -> new of h (s) and propose the next step (s):
    (accept, next step, error estimate).

    - error: the local error of the first-order step, estimated from the change of
      the velocity rate between this and the previous step,
      ``h/2 max|(v^{n+1}-v^n)/h - (v^n-v^{n-1})/h_prev|``, relative to the wall speed
      ``v_ref``; without a previous step (start, after a wall switch) the whole change
      ``max|v^{n+1}-v^n|/2`` counts, so steps start small after every switch;
      accepted if it is below ``tolerance``; next step ``h * 0.9 sqrt(tol / err)``
      (within 0.2..2 h);
    - a non-finite error or state is rejected, the next step :data:`FAILED_STEP_FACTOR` h;
    - target Courant number: ``h <= cfl / max sum_a |v_a| / dx_a`` of the new state;
    - eps must stay in (0, eps_max) and change by at most 0.02 per step (the
      linearised implicit pressure is accurate only for small changes);
    - Picard effort: more than half of ``picard_max`` iterations shrinks the next step.

    ``ctl["rate_prev"]`` (the last accepted velocity rate, or None) is updated on
    acceptance.
    """
    tol = control.tolerance
    v_ref = control.v_ref if control.v_ref > 0 else max(float(np.abs(new[1:]).max()), 1e-12)
    rate = (new[1:] - old[1:]) / h
    if ctl["rate_prev"] is None:
        err = 0.5 * h * float(np.abs(rate).max()) / v_ref
    else:
        err = 0.5 * h * float(np.abs(rate - ctl["rate_prev"]).max()) / v_ref
    if not (math.isfinite(err) and np.isfinite(new).all()):
        # NaN compares False with every bound below: reject explicitly
        return False, FAILED_STEP_FACTOR * h, err
    d_eps = float(np.abs(new[0] - old[0]).max())
    bad_eps = not (np.all(new[0] > 0) and np.all(new[0] < eps_max)) or d_eps > 0.02
    factor = 2.0 if err == 0 else min(2.0, max(0.2, 0.9 * math.sqrt(tol / err)))
    if picard_last > picard_max // 2:
        factor = min(factor, 0.7)
    adv_rate = sum(np.abs(new[1 + a]) * inv_dx[a] for a in range(3))
    adv = float(np.max(adv_rate))
    h_cfl = control.cfl / adv if adv > 0 else math.inf
    if not implicit_pressure:
        # forward-backward pressure: stable up to twice the acoustic limit
        c = np.sqrt(np.maximum(pde.pressure_stiffness(new[0]), 0.0) / pde.mat[K.MAT_RHO_S])
        ac = float(np.max(c * math.sqrt(float(np.sum(inv_dx**2))) + adv_rate))
        if ac > 0:
            h_cfl = min(h_cfl, 2.0 * control.cfl / ac)
    if bad_eps or err > tol or h > 1.5 * h_cfl:
        return False, min(h * min(factor, 0.5 if bad_eps else 1.0), h_cfl), err
    ctl["rate_prev"] = rate
    return True, min(h * factor, h_cfl), err


def make_adaptive_stepper(solver, state, solve, post_step_hook):
    """py-pde's inner stepper ``(state_data, t_start, t_end) -> t`` for the adaptive
    controller of ``solver`` (a :class:`~.semi_implicit.SemiImplicitSolver`): steps by
    ``solve(state_data, t, h, last_resort, rate_guess)``, judged by
    ``solver.step_size_control``."""
    control: StepControlOptions = solver.control
    info = solver.info
    stats = info["semi_implicit"]
    stats.update(rejected=0, dt_min_used=math.inf, dt_max_used=0.0)
    info["dt_adaptive"] = True
    dx = np.asarray(state.grid.discretization, dtype=float)
    active = np.array([n > 1 for n in state.grid.shape])
    inv_dx = np.where(active, 1.0 / dx, 0.0)
    mat = solver.pde.mat
    eps_max = mat[K.MAT_EPS_MAX] if mat[K.MAT_KIND] != K.KIND_NEWTONIAN else math.inf
    restart_dt = float(info["dt"])  # the first step (Simulation keeps it small)
    # a run resumed between wall switches goes on with the step its last piece proposed
    # (the error history is not kept: the first step's rate is not extrapolated)
    ctl = {"dt": float(control.dt_resume or restart_dt), "rate_prev": None}
    dt_max, dt_min, breakpoints = control.dt_max, control.dt_min, control.breakpoints

    def adaptive_stepper(state_data: np.ndarray, t_start: float, t_end: float) -> float:
        """Advance from t_start to exactly t_end with controlled steps (see
        :func:`propose_step`). On Ctrl-C the last accepted state and its time go
        to ``info["interrupted_at"]`` (the run stores them) before the interrupt
        goes on."""
        t = t_start
        in_a_row = 0
        stepping = False  # state_data is in the middle of a step from backup
        try:
            while t < t_end - 1e-12 * max(1.0, abs(t_end)):
                t_b = next_break(t, t_end, breakpoints)
                h = min(ctl["dt"], dt_max, t_b - t)
                if 0.0 < t_b - (t + h) < 0.2 * h:
                    # no sliver before a breakpoint: two equal steps, each shorter than
                    # the proposal (stretching this one to the breakpoint would retry a
                    # step the control just rejected, forever)
                    h = 0.5 * (t_b - t)
                backup = state_data.copy()
                stepping = True
                try:
                    # a failed solve is a rejected step here (shrunk by the controller),
                    # not a recursive halving: that would redo up to 2^4 sub-steps of
                    # failing iterations right after a wall switch
                    solve(state_data, t, h, False,
                          ctl["rate_prev"] if control.extrapolate else None)
                    accept, h_new, err = solver.step_size_control(backup, state_data, h, ctl,
                                                                  inv_dx, eps_max)
                except ConvergenceError:
                    stats["retries"] += 1
                    accept, h_new, err = False, FAILED_STEP_FACTOR * h, math.inf
                if not accept:
                    stats["rejected"] += 1
                    in_a_row += 1
                    state_data[...] = backup
                    stepping = False
                    if in_a_row > MAX_REJECTIONS_IN_A_ROW:
                        raise ConvergenceError(
                            f"semi-implicit: {in_a_row} steps in a row rejected at "
                            f"t = {t:.6g} s (last step {h:.3g} s, error estimate "
                            f"{err:.3g}); the step control is stuck")
                    if h_new < dt_min:
                        raise ConvergenceError(
                            f"semi-implicit: step {h_new:.3g} s below run.dt_min at "
                            f"t = {t:.6g} s (error estimate {err:.3g}); the flow changes "
                            "faster than the controller can follow")
                    ctl["dt"] = h_new
                    continue
                # one statement: CPython checks for signals only at calls and jumps,
                # so an interrupt sees either the old time and the backup or both new
                t, stepping = t + h, False
                in_a_row = 0
                stats["steps"] += 1
                stats["dt_min_used"] = min(stats["dt_min_used"], h)
                stats["dt_max_used"] = max(stats["dt_max_used"], h)
                stats["dt_last"] = h
                ctl["dt"] = max(h_new, dt_min)
                if on_break(t, breakpoints):
                    ctl["rate_prev"] = None  # the walls jump here: no history across it
                    # and they start impulsively, as at t = 0: restart from the first step
                    ctl["dt"] = min(ctl["dt"], restart_dt)
                state_data, info["post_step_data"] = post_step_hook(
                    state_data, t, info["post_step_data"])
                info["steps"] += 1
        except (KeyboardInterrupt, SystemError) as exc:
            if not is_interrupt(exc):
                raise
            if stepping:
                state_data[...] = backup
            info["interrupted_at"] = {"t": t, "data": state_data.copy()}
            stats["dt_next"] = ctl["dt"]
            raise
        # info["dt"] keeps the first step: py-pde derives its tracker tolerance (half of
        # it) from this value, and our steps land exactly on the tracker times
        stats["dt_next"] = ctl["dt"]
        return t

    return adaptive_stepper
