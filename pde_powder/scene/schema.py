"""The scene schema in one import: dataclasses, key sets, validation and dict conversion.

The code lives by job in :mod:`.classes` (the frozen dataclasses and named constants),
:mod:`.validate` (the allowed keys and ``scene_from_dict``, the one place where a scene is
checked) and :mod:`.convert` (``scene_to_dict``); this module gathers their names.
"""

from .classes import (
    BACKENDS,
    DEFAULT_GDOT_MIN,
    DEFAULT_GRAVITY,
    DEFAULT_TRACKERS,
    DIRECTION_TOL,
    INITIAL_KINDS,
    MATERIAL_KINDS,
    NONLINEAR_SOLVERS,
    PLANE_AXES,
    PLANE_KEYS,
    PRECONDITIONER_NAMES,
    PRESSURE_TREATMENTS,
    STORED_FIELDS,
    WALL_KINDS,
    WALL_SIDE_AXIS,
    WALL_SIDES,
    WAVEFORMS,
    Box,
    Diagnostics,
    Grid,
    Initial,
    Material,
    Model,
    NewtonianMaterial,
    Plane,
    PowderMaterial,
    Run,
    Scene,
    Wall,
    Walls,
    plane_cell,
    plane_cells,
    side_axis,
)
from .convert import scene_to_dict
from .errors import SceneError
from .validate import (
    BOX_KEYS,
    DIAGNOSTICS_KEYS,
    GRID_KEYS,
    INITIAL_KEYS,
    MODEL_KEYS,
    NEWTONIAN_KEYS,
    POWDER_KEYS,
    RUN_KEYS,
    SCHEMA_TABLES,
    TOP_KEYS,
    WALL_KEYS,
    scene_from_dict,
)

__all__ = [
    "BACKENDS", "DEFAULT_GDOT_MIN", "DEFAULT_GRAVITY", "DEFAULT_TRACKERS", "DIRECTION_TOL",
    "INITIAL_KINDS", "MATERIAL_KINDS", "NONLINEAR_SOLVERS", "PLANE_AXES", "PLANE_KEYS",
    "PRECONDITIONER_NAMES", "PRESSURE_TREATMENTS", "STORED_FIELDS", "WALL_KINDS",
    "WALL_SIDE_AXIS", "WALL_SIDES", "WAVEFORMS", "Box", "Diagnostics", "Grid", "Initial",
    "Material", "Model", "NewtonianMaterial", "Plane", "PowderMaterial", "Run", "Scene", "Wall",
    "Walls", "plane_cell", "plane_cells", "side_axis", "scene_to_dict", "SceneError", "BOX_KEYS",
    "DIAGNOSTICS_KEYS", "GRID_KEYS", "INITIAL_KEYS", "MODEL_KEYS", "NEWTONIAN_KEYS",
    "POWDER_KEYS", "RUN_KEYS", "SCHEMA_TABLES", "TOP_KEYS", "WALL_KEYS", "scene_from_dict",
]
