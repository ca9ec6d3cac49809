"""Live diagnostics as py-pde trackers, registered by name (see TRACKERS)."""

from .progress import RunProgress, progress_line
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
    "RunProgress",
    "SimulationUnstable",
    "StableStepTracker",
    "WallForceTracker",
    "make_tracker",
    "progress_line",
]
