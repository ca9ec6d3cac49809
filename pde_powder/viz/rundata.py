"""A stored run as plain arrays, time selection and plane interpolation.

Everything here is SI: times in s, coordinates in m, velocities in m/s.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from ..io import OutputLayoutError, output_layout, read_output
from ..scene import Scene, scene_from_toml


@dataclass(frozen=True)
class RunData:
    """One output file in memory.

    times: stored times (s), shape (nt,); eps: solid volume fraction (-),
    shape (nt, nx, ny, nz); v: velocity (m/s), shape (nt, 3, nx, ny, nz);
    x, y, z: cell-centre coordinates (m); size: box (W, L, H) (m);
    v0: reference wall speed (m/s, ``scene.reference_speed``); period: wall
    period (s) of the moving walls, None if no moving wall has one; scene:
    the scene that produced the run; path: the file it was read from.
    """

    times: np.ndarray
    eps: np.ndarray
    v: np.ndarray
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    size: tuple[float, float, float]
    v0: float
    period: float | None
    scene: Scene
    path: Path | None = None

    @property
    def coords(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cell-centre coordinates (x, y, z) (m)."""
        return (self.x, self.y, self.z)

    def speed(self, i: int) -> np.ndarray:
        """|v| (m/s) of stored state ``i``, shape (nx, ny, nz)."""
        return np.sqrt(np.sum(self.v[i] ** 2, axis=0))


def wall_period(scene: Scene) -> float | None:
    """Period (s) of the moving walls: the largest period among them; None if none has one."""
    periods = [w.period for _, w in scene.walls.items() if w.moving and w.period is not None]
    return max(periods) if periods else None


def load_run(path: str | Path) -> RunData:
    """Read a FileStorage output file (states [eps, v]) into a :class:`RunData` (SI units).

    Raises :class:`~pde_powder.io.OutputLayoutError` for a file that holds planes
    (``diagnostics.planes``) or not both fields (``diagnostics.fields``)."""
    storage = read_output(path)
    try:
        if output_layout(storage.info) == "planes":
            planes = ", ".join(f"{p['axis']} index {p['index']}"
                               for p in storage.info.get("planes", []))
            raise OutputLayoutError(
                f"{path}: holds only 2D planes ({planes}; scene key diagnostics.planes), "
                "not the 3D states that the figures and the dead zone need; read it with "
                "pde_powder.io.read_planes, or rerun with diagnostics.planes = []")
        fields = storage.info.get("fields", ["eps", "v"])
        if list(fields) != ["eps", "v"]:
            raise OutputLayoutError(
                f"{path}: holds only the field(s) {', '.join(fields)} (scene key "
                "diagnostics.fields); the figures need both eps and v; rerun with "
                'diagnostics.fields = ["eps", "v"]')
        n = len(storage)
        if n == 0:
            raise ValueError(f"{path}: the file holds no stored states")
        times = np.asarray(storage.times[:n], dtype=float)
        data = np.asarray(storage.data[:n], dtype=float)
        grid = storage.grid
        scene = scene_from_toml(storage.info["scene_toml"])
    finally:
        storage.close()
    if data.ndim != 5 or data.shape[1] != 4:
        raise ValueError(f"{path}: expected states of shape (4, nx, ny, nz) "
                         f"(eps, v_x, v_y, v_z), got {data.shape[1:]}")
    x, y, z = (np.asarray(c, dtype=float) for c in grid.axes_coords)
    size = tuple(float(hi - lo) for lo, hi in grid.axes_bounds)
    return RunData(times=times, eps=data[:, 0], v=data[:, 1:4], x=x, y=y, z=z, size=size,
                   v0=float(scene.reference_speed), period=wall_period(scene), scene=scene,
                   path=Path(path))


def select_time(run: RunData, time: float | None = None) -> int:
    """Index of the stored time nearest to ``time`` (s); the last one if ``time`` is None."""
    if time is None:
        return len(run.times) - 1
    return int(np.argmin(np.abs(run.times - float(time))))


def _interp_along(arr: np.ndarray, coords: np.ndarray, axis: int, value: float) -> np.ndarray:
    """Linear interpolation of ``arr`` along array axis ``axis`` (cell centres ``coords``, m)
    to ``value`` (m); linear extrapolation up to half a cell beyond the outer centres."""
    coords = np.asarray(coords, dtype=float)
    n = coords.size
    if arr.shape[axis] != n:
        raise ValueError(f"{n} coordinates for an axis of {arr.shape[axis]} cells")
    if n == 1:
        return np.take(arr, 0, axis=axis)
    lo = coords[0] - 0.5 * (coords[1] - coords[0])
    hi = coords[-1] + 0.5 * (coords[-1] - coords[-2])
    tol = 1e-9 * (hi - lo)
    if not lo - tol <= value <= hi + tol:
        raise ValueError(f"plane at {value!r} m lies outside the cells' span [{lo!r}, {hi!r}] m")
    i0 = int(np.clip(np.searchsorted(coords, value) - 1, 0, n - 2))
    w = (value - coords[i0]) / (coords[i0 + 1] - coords[i0])
    return (1.0 - w) * np.take(arr, i0, axis=axis) + w * np.take(arr, i0 + 1, axis=axis)


def interp_plane(field3d: np.ndarray, coords: Sequence[np.ndarray] | np.ndarray,
                 axis: int, value: float) -> np.ndarray:
    """A cell-centred field interpolated linearly to the plane ``axis = value``.

    field3d: array whose last three axes are x, y, z (leading axes, e.g. the
    three velocity components, are kept); coords: the cell-centre coordinates
    (m) along ``axis``, or the tuple (x, y, z) of all three; axis: 0, 1, 2 for
    x, y, z; value: plane position (m), at most half a cell outside the outer
    cell centres (linear extrapolation there). Returns the field on the plane,
    in the field's units, with ``axis`` removed.
    """
    if not 0 <= axis <= 2:
        raise ValueError(f"axis must be 0, 1 or 2, got {axis!r}")
    arr = np.asarray(field3d)
    if arr.ndim < 3:
        raise ValueError(f"field3d must have at least 3 axes, got shape {arr.shape}")
    if isinstance(coords, (tuple, list)) and len(coords) == 3 and np.ndim(coords[0]) == 1:
        coords = coords[axis]
    return _interp_along(arr, coords, arr.ndim - 3 + axis, float(value))
