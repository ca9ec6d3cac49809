"""py-pde's Runge-Kutta solver with the fixed-step loop compiled around our rate.

``run.stepper = "runge-kutta"`` with a fixed step runs :class:`PowderRungeKuttaSolver`: py-pde's
``RungeKuttaSolver`` whose fixed-step stepper hands each stretch between two tracker times to
the compiled loop :func:`pde_powder.physics.rk_loop.rk4_advance` of the scene's rate variant
(same stages and operations as py-pde's step, so the states agree to the last bit). The
adaptive Runge-Kutta-Fehlberg stepper is py-pde's, unchanged.

The compiled loop needs the PDE's compiled rate and no post-step hook. It is not used (and
py-pde's own loop is) when the rate is the numpy twin (``Simulation(rate="numpy")``), when a side
has a stick layer (its post-step hook sets the layer's velocity after each step), when the
PDE is not a :class:`~pde_powder.model.PowderFlowPDE`, or with py-pde's numba backend (which
compiles its own loop). ``solver.info["compiled_loop"]`` says which loop ran and why, and
``--explain`` prints it.
"""

from __future__ import annotations

from pde.solvers.runge_kutta import RungeKuttaSolver

from ..physics.rk_loop import rk4_advance as _full_kernel_loop
from ..physics.rate_variants import variant_module


def compiled_loop_reason(pde, grid, adaptive: bool, backend: str) -> tuple[bool, str]:
    """(whether the compiled RK4 loop runs for ``pde`` on ``grid`` with the py-pde
    ``backend`` name, the reason in words); see the module doc."""
    if not hasattr(pde, "compiled_rate") or not hasattr(pde, "stick_arrays"):
        return False, "py-pde's loop: the PDE is not a PowderFlowPDE"
    if adaptive:
        return False, "py-pde's adaptive Runge-Kutta-Fehlberg loop"
    if getattr(pde, "rate", "numba") != "numba":
        return False, "py-pde's loop: the rate is the numpy twin (Simulation(rate=\"numpy\"))"
    if pde.stick_arrays(grid) is not None:
        return False, "py-pde's loop: a stick layer needs the post-step hook after each step"
    if backend != "numpy":
        return False, "py-pde's numba backend compiles its own loop"
    return True, "compiled RK4 loop around the scene's rate (pde_powder.physics.rk_loop)"


class PowderRungeKuttaSolver(RungeKuttaSolver):
    """py-pde's ``RungeKuttaSolver`` with a compiled fixed-step loop (see the module doc)."""

    name = "powder-runge-kutta"

    def compiled_loop_reason(self, state) -> tuple[bool, str]:
        """(whether the compiled loop can run for ``state``, the reason in words)."""
        return compiled_loop_reason(self.pde, state.grid, self.adaptive, self.backend.name)

    def _loop_function(self, state):
        self.pde.compiled_rate(state.grid)  # raises the PDE's own error for a bad combination
        if self.pde.specialise:
            return variant_module(self.pde.rate_terms(state.grid)[0]).rk4_advance
        return _full_kernel_loop

    def _make_inner_stepper(self, state):
        usable, reason = self.compiled_loop_reason(state)
        self.info["compiled_loop"] = reason
        if not usable:
            return super()._make_inner_stepper(state)
        dt = float(self.info["dt"])
        loop = self._loop_function(state)
        args = self.pde.kernel_args(state.grid)

        def fixed_stepper(state_data, t_start: float, t_end: float) -> float:
            # the step count and end time of py-pde's fixed stepper (solvers/base.py)
            steps = max(1, round((t_end - t_start) / dt))
            bad = loop(state_data, float(t_start), dt, steps, *args)
            done = bad if bad else steps
            self.info["steps"] += done
            return t_start + (done - 1) * dt + dt

        return fixed_stepper


__all__ = ["PowderRungeKuttaSolver", "compiled_loop_reason"]
