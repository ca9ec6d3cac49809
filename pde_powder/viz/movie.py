"""A movie of one field on one plane over the stored states (``pde-powder movie``).

The colour scale is fixed over all frames (the field's minimum and maximum over the
plane and all stored times), each frame is labelled with its time, and the plane is the
cell layer that contains the coordinate asked for (a plane file: the stored plane nearest
to it). MP4 is written with matplotlib's FFMpegWriter through the ffmpeg binary that
imageio-ffmpeg ships (no system ffmpeg needed), GIF with PillowWriter.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from pde_powder.io import OutputLayoutError, read_output, read_planes
from pde_powder.io.storage import output_layout
from pde_powder.scene import SceneError

#: movie field -> (label, unit)
FIELDS = {"eps": ("eps", "-"), "vx": ("v_x", "m/s"), "vy": ("v_y", "m/s"),
          "vz": ("v_z", "m/s"), "speed": ("|v|", "m/s")}
_UNITS = {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "": 1.0}
_PLANE = re.compile(r"^\s*([xyz])\s*=\s*([-+0-9.eE]+)\s*(m|cm|mm)?\s*$")


def parse_plane(text: str) -> tuple[int, float]:
    """``"z=2.92cm"`` -> (2, 0.0292): the axis index and the coordinate (m)."""
    m = _PLANE.match(text or "")
    if not m:
        raise SceneError(f"--plane {text!r} must look like z=2.92cm, y=0.1m or x=3mm "
                         "(axis x, y or z; a number alone is in m)")
    try:
        value = float(m.group(2)) * _UNITS[m.group(3) or ""]
    except ValueError:
        raise SceneError(f"--plane {text!r}: {m.group(2)!r} is not a number") from None
    return "xyz".index(m.group(1)), value


def _component(eps, v, field: str) -> np.ndarray:
    if field == "eps":
        if eps is None:
            raise SceneError("--field eps: the file stores no eps (diagnostics.fields)")
        return eps
    if v is None:
        raise SceneError(f"--field {field}: the file stores no v (diagnostics.fields)")
    if field == "speed":
        return np.sqrt((v ** 2).sum(axis=1))
    return v[:, "xyz".index(field[1])]


def plane_frames(path: str | Path, field: str, plane: str):
    """(times (s), frames (nt, n1, n2), the in-plane axes' names, their face coordinates
    (m), a description of the plane) of ``field`` on ``plane`` of the output file."""
    if field not in FIELDS:
        raise SceneError(f"--field {field!r}: choose from {', '.join(FIELDS)}")
    axis, at = parse_plane(plane)
    storage = read_output(path)
    try:
        info = dict(storage.info)
        if output_layout(info) == "planes":
            storage.close()
            return _from_planes(path, field, axis, at)
        n = len(storage)
        times = np.asarray(storage.times[:n], dtype=float)
        data = np.asarray(storage.data[:n], dtype=float)
        grid = storage.grid
    finally:
        storage.close()
    fields = list(info.get("fields", ["eps", "v"]))
    eps = data[:, 0] if "eps" in fields else None
    v = data[:, (1 if "eps" in fields else 0):][:, :3] if "v" in fields else None
    values = _component(eps, v, field)  # (nt, nx, ny, nz)
    lo, hi = grid.axes_bounds[axis]
    if not lo <= at <= hi:
        raise SceneError(f"--plane {plane!r}: {'xyz'[axis]} = {at:.6g} m is outside the box "
                         f"[{lo:.6g}, {hi:.6g}] m")
    cells = grid.shape[axis]
    index = min(cells - 1, max(0, math.floor((at - lo) / grid.discretization[axis] + 1e-9)))
    frames = np.take(values, index, axis=1 + axis)
    keep = [a for a in range(3) if a != axis]
    faces = [np.linspace(*grid.axes_bounds[a], grid.shape[a] + 1) for a in keep]
    centre = lo + (index + 0.5) * grid.discretization[axis]
    where = f"{'xyz'[axis]} = {100 * centre:.3g} cm (cell {index})"
    return times, frames, ["xyz"[a] for a in keep], faces, where


def _from_planes(path, field, axis, at):
    pd = read_planes(path)
    same = [p for p in pd.planes if p.axis == "xyz"[axis]]
    if not same:
        raise OutputLayoutError(f"{path}: stores planes normal to {pd.planes[0].axis}, not "
                                f"{'xyz'[axis]}")
    p = min(same, key=lambda q: abs(q.coordinate - at))
    frames = _component(p.eps, p.v, field)
    faces = []
    for c in p.coords:
        d = c[1] - c[0] if len(c) > 1 else 2 * c[0]
        faces.append(np.concatenate([c - d / 2, [c[-1] + d / 2]]))
    where = f"{p.axis} = {100 * p.coordinate:.3g} cm (stored plane, cell {p.index})"
    return pd.times, frames, list(p.axes), faces, where


def make_movie(path: str | Path, out: str | Path, field: str = "vx", plane: str = "z=0",
               fps: float = 10.0, cmap: str = "viridis", dpi: int = 100) -> Path:
    """Write the movie ``out`` (.mp4 or .gif): one frame per stored state of ``field``
    ("eps", "vx", "vy", "vz", "speed") on ``plane`` (e.g. "z=2.92cm"), first in-plane axis
    horizontal, fixed colour scale, time label. Returns ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import animation

    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in (".mp4", ".gif"):
        raise SceneError(f"--out {str(out)!r}: the movie must be .mp4 or .gif")
    if not (math.isfinite(fps) and fps > 0):
        raise SceneError(f"--fps {fps!r} must be > 0")
    times, frames, axes, faces, where = plane_frames(path, field, plane)
    if len(times) == 0:
        raise SceneError(f"{path}: holds no stored state")
    vmin, vmax = float(np.nanmin(frames)), float(np.nanmax(frames))
    if vmax <= vmin:
        vmax = vmin + max(abs(vmin), 1.0) * 1e-12
    label, unit = FIELDS[field]
    width = faces[0][-1] - faces[0][0]
    height = faces[1][-1] - faces[1][0]
    aspect = min(4.0, max(0.25, height / width))
    fig, ax = plt.subplots(figsize=(6.4, max(2.4, min(9.0, 6.4 * aspect))))
    image = ax.pcolormesh(faces[0] * 100, faces[1] * 100, frames[0].T, cmap=cmap,
                          vmin=vmin, vmax=vmax, shading="flat")
    ax.set_aspect("equal" if 0.25 < height / width < 4 else "auto")
    ax.set_xlabel(f"{axes[0]} (cm)")
    ax.set_ylabel(f"{axes[1]} (cm)")
    fig.colorbar(image, ax=ax, label=f"{label} ({unit})")
    title = ax.set_title("")
    fig.tight_layout()

    def draw(k):
        image.set_array(frames[k].T.ravel())
        title.set_text(f"{label} at {where}, t = {times[k]:.4g} s")
        return image, title

    anim = animation.FuncAnimation(fig, draw, frames=len(times), blit=False)
    if suffix == ".mp4":
        import imageio_ffmpeg

        matplotlib.rcParams["animation.ffmpeg_path"] = imageio_ffmpeg.get_ffmpeg_exe()
        # even pixel sizes for yuv420p; the default codec, libx264
        writer = animation.FFMpegWriter(fps=fps, extra_args=["-pix_fmt", "yuv420p",
                                                             "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2"])
    else:
        writer = animation.PillowWriter(fps=fps)
    out.parent.mkdir(parents=True, exist_ok=True)
    anim.save(str(out), writer=writer, dpi=dpi)
    plt.close(fig)
    return out
