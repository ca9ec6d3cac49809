"""How the system is stepped: the stepper registry and step-size choice."""

from .registry import STEPPERS, StepperSpec, make_solver, resolve_stepper
from .timestep import choose_dt

__all__ = ["STEPPERS", "StepperSpec", "choose_dt", "make_solver", "resolve_stepper"]
