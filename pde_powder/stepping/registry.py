"""Registry of steppers selectable by ``run.stepper``.

Every entry maps a scene name onto a py-pde solver class (its registered
``name``) and says whether it supports adaptive stepping and how far the
stable step reaches relative to the forward-Euler diffusion bound (the real
axis of its stability region). Our own steppers register here too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pde.solvers.base import SolverBase

from . import compiled_rk  # noqa: F401  (registers the 'powder-runge-kutta' py-pde solver)
from . import semi_implicit  # noqa: F401  (registers the 'semi-implicit' py-pde solver)


@dataclass(frozen=True)
class StepperSpec:
    """A selectable stepper.

    Attributes:
        name: scene name (``run.stepper``)
        solver: registered py-pde solver name
        adaptive: whether ``run.adaptive = true`` is supported
        real_stability: extent of the stability region on the negative real axis
            divided by 2 (forward Euler: 1, classical RK4: 2.785/2)
        imag_stability: extent on the imaginary axis (classical RK4: 2 sqrt(2); 0:
            undamped waves are unstable, as for forward Euler and Adams-Bashforth 2)
        description: one line for ``--explain`` and the docs
    """

    name: str
    solver: str
    adaptive: bool
    real_stability: float
    imag_stability: float
    description: str


STEPPERS: dict[str, StepperSpec] = {
    s.name: s
    for s in (
        StepperSpec("euler", "euler", True, 1.0, 0.0,
                    "py-pde forward Euler (1st order); adaptive: Euler with step doubling"),
        StepperSpec("runge-kutta", "powder-runge-kutta", True, 2.785 / 2, 2.0 * math.sqrt(2.0),
                    "classical RK4 (fixed; py-pde's step in a compiled loop) / py-pde's "
                    "Runge-Kutta-Fehlberg 4(5) (adaptive)"),
        StepperSpec("adams-bashforth", "adams-bashforth", False, 0.5, 0.0,
                    "py-pde 2-step Adams-Bashforth (2nd order, fixed step)"),
        StepperSpec("semi-implicit", "semi-implicit", True, math.inf, 2.0,
                    "ours: implicit viscous stress (Picard + GMRES) and linearised implicit "
                    "pressure (run.pressure), explicit advection (1st order); adaptive: "
                    "local-error, Courant-number and Picard-effort step control"),
    )
}
"""dict: scene name -> :class:`StepperSpec`"""


def resolve_stepper(name: str, adaptive: bool = False) -> StepperSpec:
    """Look up ``run.stepper``; clear error naming the key and the registered names."""
    try:
        spec = STEPPERS[name]
    except KeyError:
        raise ValueError(
            f"run.stepper = {name!r} is not a registered stepper; choose from {sorted(STEPPERS)}"
        ) from None
    if adaptive and not spec.adaptive:
        adaptive_ones = sorted(k for k, s in STEPPERS.items() if s.adaptive)
        raise ValueError(
            f"run.adaptive = true is not supported by run.stepper = {name!r}; "
            f"adaptive steppers: {adaptive_ones}"
        )
    return spec


def make_solver(spec: StepperSpec, pde, *, backend: str, adaptive: bool, tolerance: float,
                **options):
    """Instantiate the py-pde solver of ``spec`` for ``pde``; ``options`` go to solvers
    that take them (the semi-implicit stepper: the fields of
    :class:`~.options.NonlinearOptions` and :class:`~.options.StepControlOptions`)."""
    cls = SolverBase._subclasses[spec.solver]
    kwargs = {"backend": backend}
    if spec.adaptive:
        kwargs.update(adaptive=adaptive, tolerance=tolerance)
    if spec.name == "semi-implicit":
        kwargs.update(options)
    solver = cls(pde, **kwargs)
    if hasattr(pde, "bind_solver"):  # the stick layers' post-step hook reads the solver
        pde.bind_solver(solver)
    return solver
