"""HDF5 output through py-pde's :class:`pde.FileStorage`.

Each stored state is the FieldCollection [eps, v] on the scene's grid (py-pde
keeps the grid, hence the coordinates in m, in the file). The file's attributes
also hold ``scene_toml`` (the scene that produced it), ``versions`` (package
versions), ``units`` and ``created``; a run that stopped early adds
``stop_reason``.
"""

from __future__ import annotations

import datetime
import json
import importlib.metadata
import platform
from pathlib import Path

import h5py
import pde


def package_versions() -> dict[str, str]:
    """Versions of Python and of the packages a result depends on."""
    out = {"python": platform.python_version()}
    for name in ("pde_powder", "py-pde", "numba", "numpy", "scipy", "h5py"):
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = "unknown"
    return out


def stored_fields(fields=("eps", "v")):
    """py-pde storage transformation that keeps only ``fields`` (names from "eps", "v")
    of the state [eps, v], or None when both are kept (the state is stored as is)."""
    fields = tuple(fields)
    if fields == ("eps", "v"):
        return None
    index = [("eps", "v").index(name) for name in fields]

    def transformation(state, t):
        return pde.FieldCollection([state[i].copy() for i in index], labels=list(fields))

    return transformation


def open_output(path: str | Path, scene_toml: str, fields=("eps", "v")) -> pde.FileStorage:
    """A FileStorage that truncates ``path`` and records the scene, versions and the
    names of the stored fields."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    info = {
        "scene_toml": scene_toml,
        "versions": package_versions(),
        "units": "SI: coordinates m, time s, v m/s, eps dimensionless",
        "fields": list(fields),
        "created": datetime.datetime.now(datetime.timezone.utc).isoformat(),
    }
    return pde.FileStorage(str(path), info=info, write_mode="truncate")


def read_output(path: str | Path) -> pde.FileStorage:
    """Open an output file read-only."""
    return pde.FileStorage(str(path), write_mode="readonly")


def mark_output(path: str | Path, meta: dict) -> None:
    """Add attributes (JSON-encoded, as py-pde reads them) to a closed output file,
    e.g. how and why the run ended."""
    with h5py.File(str(path), "a") as f:
        for key, value in meta.items():
            f.attrs[key] = json.dumps(value)
