"""Trackers for live diagnostics. Each one records (t, value) pairs in ``.times`` /
``.values``, registered by name in py-pde's tracker registry and in :data:`TRACKERS`.

Names: ``mass_drift``, ``kinetic_energy``, ``max_speed``, ``stable_dt``,
``wall_force``, ``solver_stats``, ``instability_guard``.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np
from pde.trackers.base import TrackerBase

from .reductions import eps_violation, max_speed, wall_forces

_logger = logging.getLogger("pde_powder.diagnostics")


class SimulationUnstable(RuntimeError):
    """Raised after a run stopped because its state became invalid."""


class DiagnosticTracker(TrackerBase):
    """Base: compute ``measure(state, t)`` at the tracker interval and keep it.

    Args:
        model: the :class:`~pde_powder.model.PowderFlowPDE` being solved
        interval (float): tracking interval in s of simulated time (or py-pde
            interrupts, e.g. :meth:`Simulation.interrupts`, to fix where they fall)
        verbose (bool): log each value at INFO level
    """

    quantity = "value"
    unit = ""

    def __init__(self, model, interval: float = 0.01, *, verbose: bool = False):
        super().__init__(interrupts=interval)
        self.model = model
        self.verbose = verbose
        self.times: list[float] = []
        self.values: list[Any] = []
        self._info: dict = {}

    def initialize(self, field, info=None) -> float:
        self._info = info if info is not None else {}
        self.start(field)
        return super().initialize(field, info)

    def start(self, field) -> None:
        """Hook called once before the first step."""

    def persist(self) -> dict:
        """What a resumed run needs to go on measuring as the unbroken run does (JSON
        values; stored with the tracker's records, :mod:`pde_powder.io.tracker_records`)."""
        return {}

    def restore(self, state: dict) -> None:
        """Take back what :meth:`persist` returned, before the run starts."""

    def measure(self, field, t: float):
        raise NotImplementedError

    def handle(self, field, t: float) -> None:
        value = self.measure(field, t)
        self.times.append(float(t))
        self.values.append(value)
        if self.verbose:
            _logger.info("t=%.6g s  %s = %s %s", t, self.quantity, value, self.unit)

    def summary(self) -> dict[str, Any]:
        """JSON-friendly record of the tracked series."""
        vals = [v.tolist() if isinstance(v, np.ndarray) else v for v in self.values]
        return {"quantity": self.quantity, "unit": self.unit, "t": self.times, "values": vals}


class MassDriftTracker(DiagnosticTracker):
    """Relative change of the total mass, (M(t) - M(0)) / M(0)."""

    name = "mass_drift"
    quantity = "relative mass drift"

    _mass0 = None  # kg, the mass at the start of the whole run when resumed

    def start(self, field) -> None:
        self.mass0 = self.model.mass(field) if self._mass0 is None else self._mass0

    def persist(self) -> dict:
        return {"mass0_kg": float(self.mass0)}

    def restore(self, state: dict) -> None:
        # a resumed run measures the drift against the mass at t = 0, not at the resume
        if state.get("mass0_kg") is not None:
            self._mass0 = float(state["mass0_kg"])

    def measure(self, field, t):
        return (self.model.mass(field) - self.mass0) / self.mass0


class KineticEnergyTracker(DiagnosticTracker):
    """Total kinetic energy (J)."""

    name = "kinetic_energy"
    quantity = "kinetic energy"
    unit = "J"

    def measure(self, field, t):
        return self.model.kinetic_energy(field)


class MaxSpeedTracker(DiagnosticTracker):
    """Largest |v| (m/s)."""

    name = "max_speed"
    quantity = "max |v|"
    unit = "m/s"

    def measure(self, field, t):
        return max_speed(field.data[1:])


class StableStepTracker(DiagnosticTracker):
    """Explicit stability limits (s) of the current state and the solver's step."""

    name = "stable_dt"
    quantity = "stable step"
    unit = "s"

    def measure(self, field, t):
        limits = self.model.stability_limits(field, t)
        solver = self._info.get("solver", {})
        # adaptive semi-implicit runs: the last accepted step (info["dt"] is py-pde's tolerance)
        solver_dt = solver.get("semi_implicit", {}).get("dt_last") or solver.get("dt")
        limits["solver_dt"] = float(solver_dt) if solver_dt is not None else math.nan
        return limits


class SolverStatsTracker(DiagnosticTracker):
    """Iteration counts of our implicit steppers: steps, Picard iterations (last, max,
    total), GMRES iterations, the last Picard change and the step halvings; empty for
    explicit steppers."""

    name = "solver_stats"
    quantity = "solver statistics"

    def measure(self, field, t):
        stats = self._info.get("solver", {}).get("semi_implicit")
        # the per-attempt history stays in the solver's info (it grows with the run)
        return {k: v for k, v in stats.items() if k != "history"} if stats else {}


class WallForceTracker(DiagnosticTracker):
    """Force (N) that the material exerts on each non-periodic side: the momentum flux
    through its faces, minus the constraint force on its stick layer if it has one (the
    force the wall spends holding the layer at its velocity)."""

    name = "wall_force"
    quantity = "wall force"
    unit = "N"

    def measure(self, field, t):
        fluxes = self.model.face_fluxes(field, t)
        layers = getattr(self.model, "stick_layer_forces", None)
        forces = wall_forces(fluxes, field.grid.discretization, field.grid.periodic,
                             layers(field, t) if layers is not None else None)
        return {side: f.tolist() for side, f in forces.items()}


class InstabilityGuard(DiagnosticTracker):
    """Stop the run when the state is invalid.

    Checks that every value is finite and 0 < eps < eps_max. On a violation it
    stores a message in ``.failure`` and raises ``StopIteration``, so py-pde ends
    the run cleanly, finalises storage (the output so far stays readable) and the
    caller raises :class:`SimulationUnstable` with the message.
    """

    name = "instability_guard"
    quantity = "state valid"

    def __init__(self, model, interval: float = 0.01, *, verbose: bool = False):
        super().__init__(model, interval, verbose=verbose)
        self.failure: str | None = None

    def measure(self, field, t):
        eps_max = getattr(self.model.material, "eps_max", math.inf)
        problem = eps_violation(field.data[0], eps_max)
        if problem is None and not np.all(np.isfinite(field.data[1:])):
            problem = "velocity is not finite (NaN or inf)"
        if problem is not None:
            dt = self._info.get("solver", {}).get("dt")
            self.failure = (
                f"simulation unstable at t = {t:.6g} s: {problem}"
                + (f" (time step {dt:.3g} s)" if dt else "")
                + "; reduce run.dt or run.cfl, or choose another run.stepper"
            )
            self.times.append(float(t))
            self.values.append(False)
            raise StopIteration(self.failure)
        return True


TRACKERS: dict[str, type[DiagnosticTracker]] = {
    cls.name: cls
    for cls in (MassDriftTracker, KineticEnergyTracker, MaxSpeedTracker, StableStepTracker,
                WallForceTracker, SolverStatsTracker, InstabilityGuard)
}
"""dict: registered name -> tracker class"""


def make_tracker(name: str, model, interval: float, **kwargs) -> DiagnosticTracker:
    """Create the tracker registered as ``name`` (error lists the registered names)."""
    try:
        cls = TRACKERS[name]
    except KeyError:
        raise ValueError(
            f"diagnostics.trackers: {name!r} is not a registered tracker; "
            f"choose from {sorted(TRACKERS)}"
        ) from None
    return cls(model, interval, **kwargs)
