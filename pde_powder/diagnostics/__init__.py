"""Live diagnostics as py-pde trackers, registered by name (see TRACKERS)."""

from .trackers import (
    TRACKERS,
    DiagnosticTracker,
    InstabilityGuard,
    KineticEnergyTracker,
    MassDriftTracker,
    MaxSpeedTracker,
    SimulationUnstable,
    StableStepTracker,
    WallForceTracker,
    make_tracker,
)

__all__ = [
    "TRACKERS",
    "DiagnosticTracker",
    "InstabilityGuard",
    "KineticEnergyTracker",
    "MassDriftTracker",
    "MaxSpeedTracker",
    "SimulationUnstable",
    "StableStepTracker",
    "WallForceTracker",
    "make_tracker",
]
