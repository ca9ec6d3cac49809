"""Declarative scenes: frozen dataclasses, TOML I/O, validation and built-ins.

Modules by job: ``classes`` (the dataclasses), ``checks`` and ``validate`` (the one
validation, ``scene_from_dict``), ``convert`` (``scene_to_dict``), ``toml_io`` (TOML text,
files, ``--set`` overrides), ``builtins`` (the built-in scenes); ``schema`` gathers the
names of the first four.

Pure Python (stdlib only): importing this package never imports numpy,
numba, py-pde, h5py or matplotlib (``Wall.signal`` imports the waveform rule of
``pde_powder.physics.waveforms`` when it is called). All quantities are SI.
"""

from .builtins import builtin_scene, builtin_scene_data, builtin_scene_names
from .errors import SceneError
from . import schema
from .schema import *  # noqa: F401,F403 - re-export
from .toml_io import (
    apply_overrides,
    dict_to_toml,
    load_scene,
    override_strings,
    scene_from_toml,
    scene_to_toml,
)

__all__ = [
    *schema.__all__, "load_scene", "scene_to_toml", "scene_from_toml", "dict_to_toml",
    "apply_overrides", "builtin_scene_names", "builtin_scene", "builtin_scene_data",
    "override_strings",
]
