"""HDF5 output through py-pde's :class:`pde.FileStorage`.

Layout "state" (the default): each stored state is the FieldCollection [eps, v]
(or the subset ``diagnostics.fields``) on the scene's 3D grid. Layout "planes"
(``diagnostics.planes``): each stored state is a FieldCollection of ScalarFields
on the 2D CartesianGrid of the planes' two in-plane axes, plane by plane, labelled
``"eps@z3"``, ``"v_x@z3"``, ``"v_y@z3"``, ``"v_z@z3"`` (field, axis, cell index); v
keeps its three components in the box frame. py-pde keeps the grid, hence the
coordinates in m, in the file. The file's attributes also hold ``layout``,
``scene_toml`` (the scene that produced it), ``versions`` (package versions),
``units``, ``fields`` and ``created``; plane files add ``plane_axis``,
``plane_grid_axes``, ``plane_cell_centres_m`` and ``planes``; after the run
``stop_reason`` and the other entries of :func:`mark_output`, among them ``segments``:
one ``{"t_start", "t_end", "wall_time_s"}`` per run that wrote to the file (a run
continued with ``resume`` appends to the file and adds a segment).
"""

from __future__ import annotations

import datetime
import json
import importlib.metadata
import platform
from pathlib import Path

from dataclasses import dataclass
from typing import Sequence

import h5py
import numpy as np
import pde

from . import atomic, tracker_records, xdmf
from .killsafe import KillSafeStorage

AXES = ("x", "y", "z")
#: stored field -> its rows of the state data (4, nx, ny, nz) and their names
FIELD_ROWS = {"eps": ((0, "eps"),), "v": ((1, "v_x"), (2, "v_y"), (3, "v_z"))}


class OutputLayoutError(ValueError):
    """An output file is not of the layout a reader needs (e.g. planes, not 3D states)."""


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


@dataclass(frozen=True)
class PlaneOutput:
    """What a plane file stores: the py-pde ``transformation`` (3D state -> collection
    on ``grid``, the 2D grid of the planes), the ``labels`` of the stored fields and
    the ``info`` entries that describe the planes."""

    grid: pde.CartesianGrid
    labels: tuple[str, ...]
    info: dict
    transformation: object


def plane_output(grid: pde.CartesianGrid, planes: Sequence[tuple[int, int, float]],
                 fields=("eps", "v"), at: Sequence[float | None] | None = None) -> PlaneOutput:
    """The storage of 2D planes of a 3D state on ``grid``.

    planes: ``(axis, index, coordinate)`` per plane (axis 0, 1, 2 = x, y, z; all the
    same axis; 0-based cell index; cell-centre coordinate in m), e.g. from
    :func:`pde_powder.scene.plane_cells`; fields: names from "eps", "v"; at: the
    coordinate (m) each plane was asked at, None where it was asked by index.
    """
    planes = [(int(a), int(i), float(c)) for a, i, c in planes]
    if not planes:
        raise ValueError("plane_output needs at least one plane")
    axis = planes[0][0]
    if any(a != axis for a, _, _ in planes):
        raise ValueError("all planes must be normal to one axis")
    keep = [a for a in range(3) if a != axis]
    grid2d = pde.CartesianGrid([grid.axes_bounds[a] for a in keep], [grid.shape[a] for a in keep],
                               periodic=[grid.periodic[a] for a in keep])
    rows = [row for name in fields for row in FIELD_ROWS[name]]
    at = list(at) if at is not None else [None] * len(planes)
    labels, described = [], []
    for (_, index, coord), asked in zip(planes, at):
        mine = [f"{name}@{AXES[axis]}{index}" for _, name in rows]
        labels += mine
        described.append({"axis": AXES[axis], "index": index, "coordinate_m": coord,
                          "at_m": None if asked is None else float(asked), "labels": mine})
    info = {
        "plane_axis": AXES[axis],
        "plane_grid_axes": [AXES[a] for a in keep],
        "plane_cell_centres_m": {AXES[a]: [float(c) for c in grid.axes_coords[a]] for a in keep},
        "planes": described,
    }
    indices = [index for _, index, _ in planes]
    row_index = [r for r, _ in rows]
    labels_t = tuple(labels)

    def transformation(state, t):
        data = np.take(state.data[row_index], indices, axis=1 + axis)  # (rows, ..., planes, ...)
        data = np.moveaxis(data, 1 + axis, 0)  # (planes, rows, n1, n2)
        flat = data.reshape(len(indices) * len(row_index), *grid2d.shape)
        return pde.FieldCollection([pde.ScalarField(grid2d, flat[k], label=labels_t[k])
                                    for k in range(flat.shape[0])])

    return PlaneOutput(grid=grid2d, labels=labels_t, info=info, transformation=transformation)


def open_output(path: str | Path, scene_toml: str, fields=("eps", "v"),
                planes: PlaneOutput | None = None, append: bool = False) -> KillSafeStorage:
    """A FileStorage that replaces ``path`` when writing starts and records the scene,
    versions, the names of the stored fields and, for a plane file, the planes; with
    ``append`` it keeps the file's states and attributes and adds to them (a resumed run).
    The file survives a hard kill at any moment with every state stored before it (see
    :mod:`pde_powder.io.killsafe`); it gets the XDMF views and the sidecar ``.xdmf``
    (:mod:`pde_powder.io.xdmf`)."""
    path = Path(path)
    if append:
        storage = KillSafeStorage(path, write_mode="append")
        storage.hooks.append(xdmf.XdmfWriter())
        return storage
    path.parent.mkdir(parents=True, exist_ok=True)
    info = {
        "layout": "state" if planes is None else "planes",
        "scene_toml": scene_toml,
        "versions": package_versions(),
        "units": "SI: coordinates m, time s, v m/s, eps dimensionless",
        "fields": list(fields),
        "created": datetime.datetime.now(datetime.timezone.utc).isoformat(),
    }
    if planes is not None:
        info.update(planes.info)
    storage = KillSafeStorage(path, info=info, write_mode="truncate")
    storage.hooks.append(xdmf.XdmfWriter())  # the ParaView sidecar, with every state
    return storage


def read_output(path: str | Path) -> pde.FileStorage:
    """Open an output file read-only."""
    return pde.FileStorage(str(path), write_mode="readonly")


@dataclass(frozen=True)
class ResumePoint:
    """The last stored state of a full-state output file, to continue a run from.

    Attributes:
        data: state data (4, nx, ny, nz): eps, then v (m/s)
        t: its time (s)
        scene_toml: the scene that wrote the file
        segments: the runs that wrote to it so far (see :func:`mark_output`)
        stop_reason: why the last of them ended
    """

    data: np.ndarray
    t: float
    scene_toml: str
    segments: list
    stop_reason: str


def read_resume_point(path: str | Path) -> ResumePoint:
    """Read the last stored state of ``path`` (layout "state" with both eps and v);
    raises OutputLayoutError for a file a run cannot continue from."""
    path = Path(path)
    if not path.is_file():
        raise OutputLayoutError(f"{path}: no such output file to resume from")
    storage = read_output(path)
    try:
        info = dict(storage.info)
        if output_layout(info) != "state" or list(info.get("fields", [])) != ["eps", "v"]:
            raise OutputLayoutError(
                f"{path}: resuming needs full states of eps and v (layout 'state', "
                f"diagnostics.fields = ['eps', 'v']); it holds layout "
                f"{output_layout(info)!r}, fields {info.get('fields')}")
        n = len(storage)
        if n == 0:
            raise OutputLayoutError(f"{path}: holds no stored state to resume from")
        data = np.array(storage.data[n - 1], dtype=float)
        t = float(storage.times[n - 1])
    finally:
        storage.close()
    return ResumePoint(data=data, t=t, scene_toml=info["scene_toml"],
                       segments=list(info.get("segments", [])),
                       stop_reason=str(info.get("stop_reason", "unknown")))


@dataclass(frozen=True)
class StoredPlane:
    """One plane of a plane file (SI): ``axis`` ("x" | "y" | "z") and cell ``index``
    along it, ``coordinate`` (m, the cell centre), ``at`` (m, as asked; None when
    asked by index), ``axes`` (the two in-plane axes, e.g. ("x", "y")), ``coords``
    (their cell centres, m), ``eps`` of shape (nt, n1, n2) and ``v`` (m/s, components
    x, y, z) of shape (nt, 3, n1, n2); None for a field that was not stored."""

    axis: str
    index: int
    coordinate: float
    at: float | None
    axes: tuple[str, str]
    coords: tuple[np.ndarray, np.ndarray]
    eps: np.ndarray | None
    v: np.ndarray | None


@dataclass(frozen=True)
class PlaneData:
    """A plane file in memory: stored ``times`` (s), the ``planes`` in the order the
    scene gave them, and the file's ``info`` attributes (``scene_toml``, ...)."""

    times: np.ndarray
    planes: tuple[StoredPlane, ...]
    info: dict
    path: Path | None = None


def output_layout(info: dict) -> str:
    """"state" or "planes": the layout of a file with py-pde ``info`` attributes."""
    return info.get("layout", "state")


def read_planes(path: str | Path) -> PlaneData:
    """Read a plane file (written with ``diagnostics.planes``) into arrays."""
    storage = read_output(path)
    try:
        info = dict(storage.info)
        if output_layout(info) != "planes":
            raise OutputLayoutError(f"{path}: holds full 3D states, not planes "
                                    "(read it with pde_powder.viz.load_run)")
        n = len(storage)
        times = np.asarray(storage.times[:n], dtype=float)
        data = np.asarray(storage.data[:n], dtype=float)  # (nt, rows, n1, n2)
        grid = storage.grid
    finally:
        storage.close()
    fields = list(info["fields"])
    per_plane = sum(len(FIELD_ROWS[f]) for f in fields)
    axes = tuple(info["plane_grid_axes"])
    coords = tuple(np.asarray(c, dtype=float) for c in grid.axes_coords)
    planes = []
    for k, p in enumerate(info["planes"]):
        block = data[:, k * per_plane:(k + 1) * per_plane]
        eps = v = None
        row = 0
        for name in fields:
            width = len(FIELD_ROWS[name])
            if name == "eps":
                eps = block[:, row]
            else:
                v = block[:, row:row + width]
            row += width
        planes.append(StoredPlane(axis=p["axis"], index=int(p["index"]),
                                  coordinate=float(p["coordinate_m"]), at=p.get("at_m"),
                                  axes=axes, coords=coords, eps=eps, v=v))
    return PlaneData(times=times, planes=tuple(planes), info=info, path=Path(path))


def mark_output(path: str | Path, meta: dict) -> None:
    """Add attributes (JSON-encoded, as py-pde reads them) to a closed output file,
    e.g. how and why the run ended (one change a kill cannot half-make)."""
    with atomic.update(path, keep_spare=False) as f:
        for key, value in meta.items():
            f.attrs[key] = json.dumps(value)


def append_state(path: str | Path, data: np.ndarray, t: float) -> None:
    """Append one stored state (``data`` as the file stores it, at time ``t`` in s) to a
    closed output file: the state of a run interrupted between its stored times (one
    change a kill cannot half-make)."""
    with atomic.update(path, keep_spare=False) as f:
        n = f["times"].shape[0]
        for name, value in (("times", t), ("data", data)):
            f[name].resize(n + 1, axis=0)
            f[name][n] = value
        if "data_length" in f.attrs:
            f.attrs["data_length"] = json.dumps(n + 1)
        if xdmf.GROUP in f:
            xdmf.add_views(f)


def write_checkpoint(src: str | Path, dst: str | Path) -> float:
    """Write ``dst``: a copy of the full-state output file ``src`` that keeps only its last
    stored state (with every attribute: scene, versions, segments, stop reason), compressed,
    so a long run can be kept small (e.g. in version control) and continued with ``resume``
    from ``dst``, with the tracker records and its own XDMF sidecar; the dropped stored
    times (s) are recorded in the attribute
    ``checkpoint`` with the source's path. Returns the checkpoint's time (s). Raises
    OutputLayoutError for a file a run cannot continue from."""
    point = read_resume_point(src)  # checks the layout, and that a state is stored
    src, dst = Path(src), Path(dst)
    if src.resolve() == dst.resolve():
        raise OutputLayoutError(f"{dst}: the checkpoint must not overwrite its source")
    dst.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(str(src), "r") as fin, atomic.create(dst) as fout:
        times = np.asarray(fin["times"])
        shape = point.data.shape
        # the datasets as py-pde's FileStorage makes them (growable along time, one chunk per
        # state), so a resumed run appends to them; shuffle makes float64 compress better
        fout.create_dataset("times", data=times[-1:], maxshape=(None,), chunks=(1,))
        fout.create_dataset("data", data=point.data[None].astype(fin["data"].dtype),
                            maxshape=(None, *shape), chunks=(1, *shape), compression="gzip",
                            shuffle=True)
        for key, value in fin.attrs.items():
            fout.attrs[key] = value
        if "data_length" in fout.attrs:
            fout.attrs["data_length"] = json.dumps(1)
        before = json.loads(fin.attrs["checkpoint"]) if "checkpoint" in fin.attrs else None
        fout.attrs["checkpoint"] = json.dumps({
            "source": str(src), "t_s": point.t,
            "dropped_times_s": ([] if before is None else before["dropped_times_s"])
            + [float(t) for t in times[:-1]],
            "written": datetime.datetime.now(datetime.timezone.utc).isoformat()})
        if tracker_records.GROUP in fin:  # small; a resume appends to them
            fin.copy(fin[tracker_records.GROUP], fout, tracker_records.GROUP)
        xdmf.add_views(fout)
    xdmf.write_xdmf(dst)
    return point.t
