"""Errors raised while reading or validating a scene."""


class SceneError(ValueError):
    """A scene (dict, TOML text, file or override) is invalid.

    The message names the offending dotted key (e.g. ``run.t_end``), what was
    expected (type, allowed range with units) and the value that was given.
    """
