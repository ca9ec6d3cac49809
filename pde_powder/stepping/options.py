"""Options of the semi-implicit stepper (:class:`~.semi_implicit.SemiImplicitSolver`
takes them as keyword arguments): those of the nonlinear and linear solves of a step, and
those of the step control. The defaults here are the stepper's defaults."""

from __future__ import annotations

import math
from dataclasses import dataclass

#: values of ``nonlinear`` (the scene's run.nonlinear; a test keeps the two equal)
NONLINEAR = ("auto", "newton", "picard")


@dataclass(frozen=True)
class NonlinearOptions:
    """Options of the nonlinear and linear solves of a step.

    Attributes:
        picard_tol: relative change of v (max norm) that ends the iterations
        picard_max: most iterations per attempt (more: the attempt fails)
        anderson: depth of the Anderson acceleration of Picard (0: plain Picard)
        linear_rtol: relative residual of each GMRES solve
        implicit_pressure, pressure_theta: the theta scheme of the acoustic pair (module
            docstring of :mod:`pde_powder.physics.pressure_ops`, ``docs/theory.md``)
        preconditioner: registered name (:data:`~.preconditioners.PRECONDITIONERS`)
        rebuild_iters, reuse_steps: an AMG setup is redone when a solve needed more than
            ``rebuild_iters`` GMRES iterations, or at the first iteration of a step once it
            is ``reuse_steps`` steps old
        gmres_restart: GMRES restart length (10: on the paper box's 2 mm grid fewer
            iterations and cheaper orthogonalisation than 20; docs/benchmarks.md)
        krylov: ``"numba"`` (:func:`.krylov.gmres`) or ``"scipy"``
            (:func:`scipy.sparse.linalg.gmres`)
        nonlinear: ``"picard"`` (frozen viscosities, Anderson-accelerated) or ``"newton"``:
            one Picard iteration, then Newton steps with the exact tangent of the frictional
            law (:func:`~pde_powder.physics.viscous_ops.tangent_operator_into`). Where the
            law is rate-independent Picard contracts slowly (a handful of wall cells hold the
            1 mm paper box at 10-20 iterations a step), Newton does not. A Newton step whose
            change grows, or whose GMRES solve needs more than ``newton_gmres`` times the
            last Picard solve's iterations (at least ``newton_gmres_min``; the solve is then
            dropped), is followed by a Picard iteration; after two such failures the step
            ends with Picard (from its best iterate when the last failure was a growing
            change). Both stop on the same change criterion, so they solve the same step to
            ``picard_tol``. ``"auto"``: Newton with :class:`~.nonlinear.AutoBackoff`
        newton_gmres, newton_gmres_min: the Newton solves' GMRES budget (above)
    """

    picard_tol: float = 1e-3
    picard_max: int = 30
    anderson: int = 4
    linear_rtol: float = 1e-8
    implicit_pressure: bool = False
    pressure_theta: float = 0.5
    preconditioner: str = "amg"
    rebuild_iters: int = 25
    reuse_steps: int = 5
    gmres_restart: int = 10
    krylov: str = "numba"
    nonlinear: str = "picard"
    newton_gmres: int = 10
    newton_gmres_min: int = 100

    def __post_init__(self):
        if self.krylov not in ("numba", "scipy"):
            raise ValueError(f"krylov: {self.krylov!r} is not 'numba' or 'scipy'")
        if self.nonlinear not in NONLINEAR:
            raise ValueError(f"nonlinear: {self.nonlinear!r} is not one of {NONLINEAR}")


@dataclass(frozen=True)
class StepControlOptions:
    """Options of the step control.

    Attributes:
        adaptive: our adaptive controller (:func:`~.step_control.propose_step`) instead of fixed steps
        tolerance: the controller's local error bound (relative to ``v_ref``)
        cfl: target Courant number of the actual velocity
        v_ref: reference speed (m/s) of the error; 0: the largest speed of the new state
        dt_max, dt_min: bounds of the adaptive step (s); below ``dt_min`` the run fails
        breakpoints: (phase, interval) in s of the wall switches: steps land on them and
            restart from the run's first step after each
        dt_resume: adaptive mode's first step (s) when it differs from the first step after
            a wall switch: a run resumed between switches goes on with the step its last
            piece proposed (``None``: the ``dt`` the run starts with)
        max_halvings: fixed steps: a failed step is redone as two half steps, recursively,
            at most this many times
        extrapolate: adaptive mode starts each step's iterations from
            ``v^n + dt (dv/dt)_last`` (the last accepted step's rate) instead of v^n: the
            first viscosities are closer to the converged ones (about 15 % fewer Picard
            iterations on the paper box); the converged step does not depend on it
    """

    adaptive: bool = False
    tolerance: float = 1e-3
    cfl: float = 0.5
    v_ref: float = 0.0
    dt_max: float = math.inf
    dt_min: float = 1e-9
    breakpoints: tuple = ()
    dt_resume: float | None = None
    max_halvings: int = 4
    extrapolate: bool = True

    def __post_init__(self):
        object.__setattr__(self, "breakpoints", tuple(tuple(b) for b in self.breakpoints))
