"""XDMF sidecar of an output file, so that ParaView (and meshio) open a run directly.

``run.h5`` gets ``run.xdmf`` beside it: an XDMF 3 temporal collection, one grid per stored
time, with the cell-centred ``eps`` (Scalar) and ``v`` (Vector, m/s) as ``Center="Cell"``
attributes. The mesh is the grid's cells as hexahedra (a plane file: the planes' cells
as quadrilaterals, placed at their cell-centre coordinate, all planes in one mesh) with
the true coordinates (m): the point and cell lists are written once into the output
file (group ``xdmf``, ``points`` and ``cells``), cells numbered in the C order of py-pde's
arrays (x slowest, z fastest), so the fields need no reordering.

Why not a ``3DCoRectMesh`` with hyperslabs of ``data``: XDMF's structured meshes take the
fastest array index as x, py-pde's arrays have z fastest, so ParaView would show x and z
swapped (a mirror image) without a transposed copy; and meshio reads neither structured
meshes nor hyperslabs. The attributes therefore point at HDF5 virtual datasets
(``xdmf/eps/000003``, ``xdmf/v/000003``): views of the rows of py-pde's ``data`` dataset
of one stored time, no copy of any field value (a few hundred bytes of mapping each).
Virtual datasets need HDF5 >= 1.10, which ParaView, h5py and meshio have. py-pde's
:class:`pde.FileStorage` ignores the group.

The views are added inside the changes of the kill-safe storage, and the ``.xdmf`` text is
rewritten (atomically) after them: when writing starts and ends, and in between at most
every :data:`SIDECAR_EVERY_S` s of wall time (:class:`XdmfWriter`).
``pde-powder export FILE.h5 --xdmf`` writes both for a file without them.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from xml.sax.saxutils import escape

import h5py
import numpy as np

from . import atomic
from .tracker_records import write_text_atomic

GROUP = "xdmf"
#: HDF5 path of a stored field's view of stored time ``k``
VIEW = GROUP + "/{field}/{k:06d}"


def xdmf_path(path: str | Path) -> Path:
    """The sidecar of an output file: ``run.h5`` -> ``run.xdmf``."""
    return Path(path).with_suffix(".xdmf")


def _info(f: h5py.File, key: str, default=None):
    if key not in f.attrs:
        return default
    value = f.attrs[key]
    try:
        return json.loads(value)
    except (TypeError, ValueError):
        return value


def _grid(f: h5py.File) -> tuple[list, list]:
    """(bounds, shape) of the grid py-pde stored with the fields (``field_attributes``)."""
    attrs = _info(f, "field_attributes")
    if "fields" in attrs:  # a FieldCollection: its fields share one grid
        attrs = json.loads(attrs["fields"])[0]
    grid = json.loads(attrs["grid"])
    return grid["bounds"], grid["shape"]


def _cell_axes(f: h5py.File):
    """(the face coordinates (m) along x, y, z, the cells along x, y, z, and for a plane
    file (normal axis, cell-centre coordinates of the planes (m)), else None)."""
    bounds, shape = _grid(f)
    if _info(f, "layout", "state") != "planes":
        faces = [np.linspace(lo, hi, n + 1) for (lo, hi), n in zip(bounds, shape)]
        return faces, tuple(shape), None
    normal = "xyz".index(_info(f, "plane_axis"))
    faces, cells = [np.zeros(1)] * 3, [1, 1, 1]
    for name, (lo, hi), n in zip(_info(f, "plane_grid_axes"), bounds, shape):
        faces["xyz".index(name)] = np.linspace(lo, hi, n + 1)
        cells["xyz".index(name)] = n
    coords = [float(p["coordinate_m"]) for p in _info(f, "planes")]
    return faces, tuple(cells), (normal, coords)


def _mesh(f: h5py.File):
    """Points (P, 3) and cells (N, 8 or 4) of the file's mesh (see the module docstring)."""
    faces, cells, planes = _cell_axes(f)
    if planes is None:
        X, Y, Z = np.meshgrid(*faces, indexing="ij")
        points = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
        ny, nz = cells[1] + 1, cells[2] + 1
        i, j, k = np.meshgrid(*[np.arange(n) for n in cells], indexing="ij")
        base = ((i * ny + j) * nz + k).ravel()
        dx, dy, dz = ny * nz, nz, 1
        # VTK's hexahedron order: the bottom face (z low) counter-clockwise, then the top
        corners = [0, dx, dx + dy, dy, dz, dx + dz, dx + dy + dz, dy + dz]
        return points, base[:, None] + np.array(corners)[None, :]
    normal, coords = planes
    a, b = [ax for ax in range(3) if ax != normal]
    na, nb = cells[a] + 1, cells[b] + 1
    pts, conn = [], []
    for p, c in enumerate(coords):
        A, B = np.meshgrid(faces[a], faces[b], indexing="ij")
        block = np.empty((na * nb, 3))
        block[:, a], block[:, b], block[:, normal] = A.ravel(), B.ravel(), c
        pts.append(block)
        i, j = np.meshgrid(np.arange(cells[a]), np.arange(cells[b]), indexing="ij")
        base = (p * na * nb + i * nb + j).ravel()
        conn.append(base[:, None] + np.array([0, nb, nb + 1, 1])[None, :])
    return np.concatenate(pts), np.concatenate(conn)


def _rows(f: h5py.File) -> tuple[list[str], int]:
    """The stored fields and the number of data rows of one plane (or of the state)."""
    fields = list(_info(f, "fields", ["eps", "v"]))
    return fields, sum(1 if name == "eps" else 3 for name in fields)


def add_views(f: h5py.File) -> None:
    """Add the mesh and the views of every stored time that has none to an open output
    file (see the module docstring)."""
    if "data" not in f or "field_attributes" not in f.attrs:
        return
    n = min(f["times"].shape[0], f["data"].shape[0])
    group = f.require_group(GROUP)
    if "points" not in group:
        points, cells = _mesh(f)
        group.create_dataset("points", data=points, compression="gzip")
        group.create_dataset("cells", data=cells.astype(np.int64), compression="gzip")
    fields, per = _rows(f)
    data = f["data"]
    planes = data.shape[1] // per
    block = int(np.prod(data.shape[2:]))  # cells of one plane (or of the state)
    src = h5py.VirtualSource(".", "data", shape=data.shape, dtype=data.dtype)
    have = {}
    for name in fields:
        views = group.require_group(name)
        views.attrs["views"] = 1  # immutable members: a spare's catch-up skips them
        have[name] = set(views)
    for k in range(n):
        row = 0
        for name in fields:
            width = 1 if name == "eps" else 3
            path = VIEW.format(field=name, k=k)
            if path.rsplit("/", 1)[1] not in have[name]:
                shape = (planes * block,) if width == 1 else (planes * block, 3)
                layout = h5py.VirtualLayout(shape=shape, dtype=data.dtype)
                for p in range(planes):
                    cells = slice(p * block, (p + 1) * block)
                    if width == 1:
                        layout[cells] = src[k, p * per + row]
                    for c in range(width if width > 1 else 0):
                        layout[cells, c] = src[k, p * per + row + c]
                f.create_virtual_dataset(path, layout, fillvalue=np.nan)
            row += width


def xdmf_text(f: h5py.File, h5_name: str) -> str:
    """The XDMF document of an open output file with views; ``h5_name``: the output file's
    name as the sidecar refers to it (relative to the sidecar's folder)."""
    g = f[GROUP]
    points, cells = g["points"], g["cells"]
    n_cells, corners = cells.shape
    topology = "Hexahedron" if corners == 8 else "Quadrilateral"
    fields, _ = _rows(f)
    times = np.asarray(f["times"])
    n = min(len(times), f["data"].shape[0])
    ref = escape(h5_name)
    mesh = (f'   <Topology TopologyType="{topology}" NumberOfElements="{n_cells}">\n'
            f'    <DataItem Dimensions="{n_cells} {corners}" NumberType="Int" Precision="8" '
            f'Format="HDF">{ref}:/{GROUP}/cells</DataItem>\n   </Topology>\n'
            f'   <Geometry GeometryType="XYZ">\n'
            f'    <DataItem Dimensions="{points.shape[0]} 3" NumberType="Float" Precision="8" '
            f'Format="HDF">{ref}:/{GROUP}/points</DataItem>\n   </Geometry>\n')
    out = ['<?xml version="1.0" ?>', '<Xdmf Version="3.0">', ' <Domain>',
           '  <Grid Name="run" GridType="Collection" CollectionType="Temporal">']
    have = set(g[fields[0]]) if fields[0] in g else set()
    for k in range(n):
        if f"{k:06d}" not in have:
            break
        out.append(f'  <Grid Name="t{k:06d}" GridType="Uniform">')
        out.append(mesh.rstrip("\n"))
        out.append(f'   <Time Value="{float(times[k])!r}"/>')
        for name in fields:
            kind, dims = ("Scalar", f"{n_cells}") if name == "eps" else ("Vector", f"{n_cells} 3")
            out.append(f'   <Attribute Name="{name}" AttributeType="{kind}" Center="Cell">')
            out.append(f'    <DataItem Dimensions="{dims}" NumberType="Float" Precision="8" '
                       f'Format="HDF">{ref}:/{VIEW.format(field=name, k=k)}</DataItem>')
            out.append('   </Attribute>')
        out.append('  </Grid>')
    out += ['  </Grid>', ' </Domain>', '</Xdmf>', '']
    return "\n".join(out)


def write_xdmf(path: str | Path, out: str | Path | None = None) -> Path:
    """Write the sidecar of the output file ``path`` (default ``run.xdmf`` beside it) from
    the views it holds."""
    path = Path(path)
    out = Path(out) if out is not None else xdmf_path(path)
    with h5py.File(path, "r") as f:
        if GROUP not in f:
            raise ValueError(f"{path}: has no XDMF views; add them with "
                             f"'pde-powder export {path} --xdmf'")
        beside = path.resolve().parent == out.resolve().parent
        text = xdmf_text(f, path.name if beside else str(path.resolve()))
    write_text_atomic(out, text)
    return out


def export_xdmf(path: str | Path) -> Path:
    """Add the views to an output file that has none (one kill-safe change) and write its
    sidecar; returns the sidecar's path."""
    path = Path(path)
    with h5py.File(path, "r") as f:
        n = min(f["times"].shape[0], f["data"].shape[0])
        field = _rows(f)[0][0]
        have = set(f[GROUP][field]) if GROUP in f and field in f[GROUP] else set()
        missing = any(f"{k:06d}" not in have for k in range(n))
    if missing:
        with atomic.update(path, keep_spare=False) as f:
            add_views(f)
    return write_xdmf(path)


#: the sidecar (and the views it needs) is refreshed at most this often while a run writes
#: (wall s); always when writing starts and ends. A killed run's sidecar may therefore list
#: fewer states than the file holds: ``pde-powder export FILE.h5 --xdmf`` brings it up to date.
SIDECAR_EVERY_S = 10.0


class XdmfWriter:
    """The hook of :class:`~pde_powder.io.killsafe.KillSafeStorage` that keeps the views
    and the sidecar up to date: at the first and last change of the writing, and in
    between at most every :data:`SIDECAR_EVERY_S` s of wall time (a view and a sidecar
    rewrite per stored state cost about as much as storing a small state)."""

    def __init__(self):
        self._at = -math.inf
        self._due = False

    def on_write(self, f: h5py.File, final: bool = False) -> None:
        """Add the views of the stored states (inside the storage's change) when due."""
        now = time.monotonic()
        self._due = final or now - self._at >= SIDECAR_EVERY_S
        if self._due:
            add_views(f)
            self._at = now

    def committed(self, path: Path, final: bool = False) -> None:
        """Rewrite the sidecar when the change just committed added its views."""
        if not (self._due or final):
            return
        with h5py.File(path, "r") as f:
            if GROUP not in f or "points" not in f[GROUP]:
                return
        write_xdmf(path)
