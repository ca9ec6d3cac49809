"""Plots of stored runs: the paper's Figs. 3-12 and the dead-zone height.

Importing this package does not import matplotlib; the figure functions pick
the Agg backend when they first run, unless a backend was already chosen.
"""

from .deadzone import DeadZone, dead_zone, dead_zone_csv, dead_zone_of_speed, floor_region
from .figures import (
    CSV_FILE,
    FIGURE_FILES,
    fig_dead_zone,
    fig_eps_plane,
    fig_speed_xz,
    fig_speed_yz,
    fig_vector_field,
    fig_velocity_profiles,
    fig_vx_plane,
    make_all_figures,
)
from .penetration import penetration_length, wall_penetration
from .rundata import RunData, interp_plane, load_run, select_time, wall_period

__all__ = [
    "RunData", "load_run", "select_time", "interp_plane", "wall_period",
    "DeadZone", "dead_zone", "dead_zone_csv", "dead_zone_of_speed", "floor_region",
    "penetration_length", "wall_penetration",
    "fig_vx_plane", "fig_velocity_profiles", "fig_vector_field", "fig_speed_yz",
    "fig_speed_xz", "fig_eps_plane", "fig_dead_zone", "make_all_figures",
    "FIGURE_FILES", "CSV_FILE",
]
