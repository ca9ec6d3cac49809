"""Step-size choice from the explicit stability limits."""

from __future__ import annotations

import math

from .registry import StepperSpec


def choose_dt(limits: dict[str, float], spec: StepperSpec, cfl: float,
              sync_interval: float | None = None) -> float:
    """Fixed step (s) for stepper ``spec`` from stability limits (s).

    dt = cfl * min(viscous * real_stability, acoustic * imag_stability, advective),
    where a stepper without imaginary-axis stability (forward Euler) gets half the
    acoustic limit and relies on viscous damping of the waves; then shortened so that
    ``sync_interval`` (e.g. the save interval) is a whole number of steps, which keeps
    stored times and wall switches on step boundaries.

    Args:
        limits: ``advective``, ``acoustic``, ``viscous`` (s), see
            :meth:`PowderFlowPDE.stability_limits`
        spec: the stepper
        cfl: safety factor in (0, 1]
        sync_interval: s, optional
    """
    wave_factor = spec.imag_stability if spec.imag_stability > 0 else 0.5
    candidates = [
        limits["viscous"] * spec.real_stability,
        limits["acoustic"] * wave_factor,
        limits["advective"],
    ]
    dt = cfl * min(candidates)
    if not math.isfinite(dt) or dt <= 0:
        raise ValueError(f"no finite stable time step from limits {limits}")
    if sync_interval is not None and sync_interval > 0:
        n = math.ceil(sync_interval / dt - 1e-9)
        dt = sync_interval / n
    return dt
