"""The scene schema in one import: dataclasses, key sets, validation and dict conversion.

The code lives by job in :mod:`.classes` (the frozen dataclasses and named constants),
:mod:`.validate` (the allowed keys and ``scene_from_dict``, the one place where a scene is
checked) and :mod:`.convert` (``scene_to_dict``); this module gathers their public names
(each module's ``__all__``).
"""

from . import classes, validate
from .classes import *  # noqa: F401,F403 - re-export
from .convert import scene_to_dict
from .errors import SceneError
from .validate import *  # noqa: F401,F403 - re-export

__all__ = [*classes.__all__, *validate.__all__, "scene_to_dict", "SceneError"]
