"""Semi-implicit stepper: implicit viscous stress (Picard on the viscosities), explicit or
implicit (linearised, theta scheme) pressure, explicit advection, as a py-pde solver
registered as ``semi-implicit``.

One step from t to t + dt (first order in time):

1. velocity: ``eps^n (v* - v^n)/dt = eps^n a_exp(eps^n, v^n) + f_visc(v*; mu, kap)/rho_s``
   where ``a_exp`` is the fused kernel's velocity rate without the viscous stress
   (advection, pressure, gravity) and ``f_visc`` the viscous force with the face
   viscosities frozen at the last Picard iterate and the walls at mid-step; Picard
   iterations repeat the solve with viscosities from the new velocity (Anderson-accelerated)
   until the relative change is below ``picard_tol`` (a Newtonian fluid needs one solve).
   With ``implicit_pressure`` the momentum also sees ``theta P' (eps^{n+1} - eps^n)``
   through the grad-div operator of :mod:`pde_powder.physics.pressure_ops`;
2. continuity: ``eps^{n+1} = eps^n - dt div(eps^n v)`` through the kernel's face fluxes
   with ``v = v*`` (explicit pressure: forward-backward, stable to the acoustic limit) or
   ``v = (1 - theta) v^n + theta v*`` (implicit pressure, no acoustic limit), so mass is
   conserved to round-off and the explicit viscous limit does not apply.

The linear systems ``eps x - (dt/rho_s) f_visc(x) [- grad-div] = b`` are solved
matrix-free by restarted GMRES (the discrete operator with averaged cross derivatives is
not symmetric) with an SGS, Jacobi, geometric-multigrid or AMG preconditioner
(:mod:`.preconditioners`); the operator
is one numba pass of :mod:`pde_powder.physics.viscous_ops` plus the fused grad-div kernel.
The GMRES is :func:`.krylov.gmres`: scipy's algorithm and stopping rule with threaded,
fused Gram-Schmidt, faster than scipy's on the 1 mm grid for the same iterations
(``python -m benchmarks linear_solver``; ``krylov="scipy"`` selects scipy's).

The code is in three modules: :mod:`.nonlinear` (Picard, Newton, ``auto``'s back-off, the
linear solves), :mod:`.step_control` (halving of fixed steps, the adaptive controller) and
this one (the py-pde solver that joins them).
"""

from __future__ import annotations

from dataclasses import fields

import numpy as np
from pde.solvers.base import SolverBase

from .nonlinear import AUTO_WAIT_MAX, UnconvergedStepWarning, ViscousStep
from .nonlinear import anderson_update as _anderson_update
from .options import NONLINEAR, NonlinearOptions, StepControlOptions
from .step_control import MAX_REJECTIONS_IN_A_ROW, is_interrupt, make_adaptive_stepper, \
    make_halving_advance, propose_step

__all__ = ["MAX_REJECTIONS_IN_A_ROW", "SemiImplicitSolver", "UnconvergedStepWarning",
           "_anderson_update", "is_interrupt"]

_CONTROL_KEYS = frozenset(f.name for f in fields(StepControlOptions))
_NONLINEAR_KEYS = frozenset(f.name for f in fields(NonlinearOptions))


class SemiImplicitSolver(SolverBase):
    """Implicit viscous stress, explicit or implicit pressure, explicit advection (see the
    module docstring).

    Args:
        pde: a :class:`~pde_powder.model.PowderFlowPDE`
        backend: ignored (always the numpy loop around compiled kernels)
        **options: keyword options with their defaults and meanings in
            :class:`~.nonlinear.NonlinearOptions` (picard_tol, picard_max, anderson,
            linear_rtol, implicit_pressure, pressure_theta, preconditioner, rebuild_iters,
            reuse_steps, gmres_restart, krylov, nonlinear, newton_gmres, newton_gmres_min)
            and :class:`~.step_control.StepControlOptions` (adaptive, tolerance, cfl,
            v_ref, dt_max, dt_min, breakpoints, dt_resume, max_halvings, extrapolate); an
            unknown name is a TypeError

    Failed solves. With ``adaptive`` a failed solve (GMRES, or the nonlinear iterations
    at ``picard_max``), a non-finite state or error estimate is a rejected step: the
    step shrinks, and the run ends with a ConvergenceError when it would go below
    ``dt_min`` or after :data:`~.step_control.MAX_REJECTIONS_IN_A_ROW` rejections in a
    row. With fixed steps a failed step is redone as two half steps, recursively, at most
    ``max_halvings`` times (counted in ``retries``). At the last halving an attempt whose
    iterations end at ``picard_max`` with a smallest relative change below
    :data:`~.nonlinear.LAST_RESORT_CHANGE` (1: not diverging) is *accepted* with its best
    iterate, as fixed outer iterations of a PIMPLE loop are: the run warns once
    (:class:`~.nonlinear.UnconvergedStepWarning`) and counts every such step in
    ``info["semi_implicit"]["accepted_unconverged"]`` (0 when none; the largest change in
    ``accepted_worst_change``), which the run summary and the output file's attributes
    show. A larger change, a GMRES failure or a non-finite iterate at the last halving
    ends the run with a ConvergenceError that names run.dt and run.picard_max.

    ``info["semi_implicit"]`` also holds: steps, retries, rejected (adaptive),
    picard_last / picard_max / picard_total / picard_failed (iterations), picard_change,
    gmres_total, precond_setups, newton_steps / newton_dropped / newton_stalled /
    newton_given_up / newton_waited (:class:`~.nonlinear.AutoBackoff`), history ((t, h,
    iterations, negative when failed, GMRES iterations) of every attempt), and in adaptive
    mode dt_min_used, dt_max_used, dt_last, dt_next.
    """

    name = "semi-implicit"
    #: values of ``nonlinear`` (the scene's run.nonlinear; a test keeps the two equal)
    NONLINEAR = NONLINEAR
    #: most steps ``auto`` waits with Picard after a dropped Newton solve
    AUTO_WAIT_MAX = AUTO_WAIT_MAX

    def __init__(self, pde, *, backend: str = "numpy", **options):
        super().__init__(pde, backend="numpy")
        unknown = set(options) - _CONTROL_KEYS - _NONLINEAR_KEYS
        if unknown:
            raise TypeError(f"semi-implicit: unknown options {sorted(unknown)}; known: "
                            f"{sorted(_CONTROL_KEYS | _NONLINEAR_KEYS)}")
        self.control = StepControlOptions(
            **{k: v for k, v in options.items() if k in _CONTROL_KEYS})
        self.options = NonlinearOptions(
            **{k: v for k, v in options.items() if k in _NONLINEAR_KEYS})

    @property
    def adaptive(self) -> bool:
        """Whether our adaptive controller steps (``StepControlOptions.adaptive``)."""
        return self.control.adaptive

    def _make_step(self, state) -> ViscousStep:
        """A fresh :class:`ViscousStep` with fresh statistics in ``info["semi_implicit"]``."""
        stats = self.info["semi_implicit"] = {}
        return ViscousStep(self.pde, state.grid, self.options, stats)

    def _make_single_step_fixed_dt(self, state, dt: float):
        step = self._make_step(state)
        stats = self.info["semi_implicit"]
        advance = make_halving_advance(step.solve, stats, self.control.max_halvings)

        def single_step(state_data: np.ndarray, t: float) -> np.ndarray:
            """One step of dt; a step that fails is redone as two half steps (recursively,
            at most ``max_halvings`` times)."""
            advance(state_data, t, dt)
            stats["steps"] += 1
            return state_data

        return single_step

    def _make_inner_stepper(self, state):
        """Fixed steps (py-pde's loop) or, with ``adaptive``, our step-size controller."""
        if not self.control.adaptive:
            return super()._make_inner_stepper(state)
        step = self._make_step(state)
        return make_adaptive_stepper(self, state, step.solve, self._make_post_step_hook(state))

    def step_size_control(self, old, new, h, ctl, inv_dx, eps_max):
        """Accept or reject the step old -> new of h (s) and propose the next step (s):
        (accept, next step, error estimate); the rules are those of
        :func:`~.step_control.propose_step`."""
        return propose_step(old, new, h, ctl, inv_dx, eps_max, control=self.control,
                            picard_last=self.info["semi_implicit"]["picard_last"],
                            picard_max=self.options.picard_max,
                            implicit_pressure=self.options.implicit_pressure, pde=self.pde)
