"""The dead (low-speed) zone rising from the floor and its height along x (Figs. 9 and 12).

The paper's dead zone is "a triangular shape of low to zero velocity [...] formed from the
bottom to the top" in each YZ plane (Fig. 9), and Fig. 12 plots "the maximum height of the
triangular behavior presented in the plane YZ along the X-direction". The measure here
follows that reading, plane by plane:

1. Low-speed cells: a cell is low-speed where its largest |v| over the stored states of the
   window is below ``threshold`` (m/s). Taking the largest speed means the cell never moved
   faster than the threshold in the window.
2. Floor-anchored region: in each YZ plane (fixed x), the low-speed cells that are connected
   to a floor cell (z index 0) through low-speed cells. Connectivity is 4-connectivity in
   y-z: two cells are neighbours when they share a face (y +- 1 or z +- 1); diagonal
   contacts do not connect, so a region cannot leak through a corner.
3. Height h(x): the top face (m) of the highest cell of that region, the apex of the
   triangle; 0 where no floor cell is low-speed. The resolution is one cell height H / nz.
4. Flags per plane: ``reaches_surface`` when the region holds a cell of the top layer (the
   region then touches the free surface; h = H and the plane has no triangle);
   ``touches_y_walls`` when the region holds a cell of the first or last y column (the
   moving walls of the paper's box); ``triangle`` when the region rises from the floor
   and narrows upwards: it does not reach the surface, it is at least two cells high,
   its width w(z) (m, the number of region cells in the row times dy) never grows from
   one row to the next, and the top row is narrower than the floor row.

A region that fills the whole plane (a box at rest) reaches the surface: h = H, no
triangle. A box moving everywhere has no low-speed cell: h = 0.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import ndimage

from .rundata import RunData

#: neighbours in the y-z plane only (4-connectivity); x planes are labelled separately
_YZ_FACES = np.zeros((3, 3, 3), dtype=bool)
_YZ_FACES[1] = [[False, True, False], [True, True, True], [False, True, False]]


@dataclass(frozen=True)
class DeadZone:
    """Dead zone of a run (the definition is in the module docstring).

    x: cell-centre x (m), shape (nx,); height: h(x) (m), shape (nx,);
    column_height: top face (m) of the highest region cell of each (x, y)
    column (0 where the column holds none), shape (nx, ny); width: w(x, z) (m),
    shape (nx, nz); mask: low-speed cells, region: floor-anchored low-speed
    cells, both shape (nx, ny, nz); reaches_surface, touches_y_walls,
    triangle: flags per x plane, shape (nx,); threshold: speed threshold (m/s);
    fraction: threshold / v0 (-); v0: reference wall speed (m/s); window:
    (t0, t1), the first and last stored times used (s).
    """

    x: np.ndarray
    height: np.ndarray
    column_height: np.ndarray
    width: np.ndarray
    mask: np.ndarray
    region: np.ndarray
    reaches_surface: np.ndarray
    touches_y_walls: np.ndarray
    triangle: np.ndarray
    threshold: float
    fraction: float
    v0: float
    window: tuple[float, float]


def floor_region(low: np.ndarray) -> np.ndarray:
    """The cells of ``low`` (bool, shape (nx, ny, nz)) connected to the floor (z index 0)
    through ``low`` cells, face neighbours in y-z only, each x plane on its own."""
    low = np.asarray(low, dtype=bool)
    if low.ndim != 3:
        raise ValueError(f"low must have shape (nx, ny, nz), got {low.shape}")
    labels, _ = ndimage.label(low, structure=_YZ_FACES)
    anchored = np.unique(labels[:, :, 0])
    return np.isin(labels, anchored[anchored > 0])


def region_profile(region: np.ndarray, size) -> dict[str, np.ndarray]:
    """Height, width and flags per x plane of a floor-anchored region.

    region: bool (nx, ny, nz); size: box (W, L, H) (m). Returns ``height`` (m, (nx,)),
    ``column_height`` (m, (nx, ny)), ``width`` (m, (nx, nz)) and the bool flags
    ``reaches_surface``, ``touches_y_walls``, ``triangle`` ((nx,)) of the module docstring.
    """
    region = np.asarray(region, dtype=bool)
    _, ny, nz = region.shape
    z_faces = np.linspace(0.0, float(size[2]), nz + 1)
    k = np.arange(nz)
    top_col = np.where(region, k + 1, 0).max(axis=2)  # cells up to the highest one, per column
    column_height = z_faces[top_col]
    n_top = top_col.max(axis=1)
    height = z_faces[n_top]
    cells_per_row = region.sum(axis=1)  # (nx, nz)
    width = cells_per_row * (float(size[1]) / ny)
    reaches = region[:, :, -1].any(axis=1)
    touches = region[:, 0, :].any(axis=1) | region[:, -1, :].any(axis=1)
    triangle = np.zeros(len(height), dtype=bool)
    for i, n in enumerate(n_top):
        w = cells_per_row[i, :n]
        triangle[i] = (not reaches[i] and n >= 2 and bool(np.all(np.diff(w) <= 0))
                       and w[-1] < w[0])
    return {"height": height, "column_height": column_height, "width": width,
            "reaches_surface": reaches, "touches_y_walls": touches, "triangle": triangle}


def dead_zone_of_speed(max_speed: np.ndarray, size, threshold: float, *, x=None,
                       fraction: float = float("nan"), v0: float = float("nan"),
                       window=(float("nan"), float("nan"))) -> DeadZone:
    """The dead zone of a speed field (the module docstring's definition).

    max_speed: largest |v| (m/s) of each cell over the window, shape (nx, ny, nz);
    size: box (W, L, H) (m); threshold: speed (m/s) below which a cell is low-speed;
    x: cell-centre x (m), default the centres of nx equal cells over [0, W];
    fraction, v0, window: carried into the result for its labels.
    """
    max_speed = np.asarray(max_speed, dtype=float)
    if max_speed.ndim != 3:
        raise ValueError(f"max_speed must have shape (nx, ny, nz), got {max_speed.shape}")
    nx = max_speed.shape[0]
    if x is None:
        x = (np.arange(nx) + 0.5) * float(size[0]) / nx
    mask = max_speed < float(threshold)
    region = floor_region(mask)
    prof = region_profile(region, size)
    return DeadZone(x=np.asarray(x, dtype=float).copy(), mask=mask, region=region,
                    threshold=float(threshold), fraction=float(fraction), v0=float(v0),
                    window=(float(window[0]), float(window[1])), **prof)


def _window_indices(times: np.ndarray, length: float | None) -> np.ndarray:
    """Indices of the stored times (s) in the last ``length`` s; all if None or longer than the run."""
    t_first, t_last = float(times[0]), float(times[-1])
    if length is None or length >= t_last - t_first:
        return np.arange(len(times))
    tol = 1e-9 * max(abs(t_last), length, 1e-300)
    return np.flatnonzero(times >= t_last - length - tol)


def window_indices(run: RunData, window: float | None = None) -> np.ndarray:
    """Indices of the stored states in the last ``window`` s of ``run`` (default: the
    wall period; the whole run if it is shorter or the period is unknown)."""
    if window is not None and not window > 0:
        raise ValueError(f"window must be > 0 s, got {window!r}")
    return _window_indices(run.times, run.period if window is None else float(window))


def dead_zone(run: RunData, threshold_fraction: float = 0.05,
              window: float | None = None) -> DeadZone:
    """Dead zone of a run: :func:`dead_zone_of_speed` of the largest |v| (m/s) of each
    cell over the last ``window`` s (default the wall period of the scene, or the whole run
    if it is shorter or the period is unknown), with threshold ``threshold_fraction * v0``
    (v0 = run.v0, m/s; with v0 = 0 no cell is low-speed)."""
    idx = window_indices(run, window)
    max_speed = np.max(np.sqrt(np.sum(run.v[idx] ** 2, axis=1)), axis=0)
    return dead_zone_of_speed(max_speed, run.size, float(threshold_fraction) * run.v0, x=run.x,
                              fraction=float(threshold_fraction), v0=run.v0,
                              window=(float(run.times[idx[0]]), float(run.times[idx[-1]])))


def dead_zone_csv(dz: DeadZone, path: str | Path) -> Path:
    """Write h(x) as CSV columns ``x_cm,height_cm,reaches_surface,triangle`` (cm; the flags
    0 or 1) after a ``#`` comment line stating the threshold (m/s) and the time window (s);
    returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    t0, t1 = dz.window
    with path.open("w", newline="") as fh:
        fh.write(f"# dead zone: floor-anchored region of max |v| over the window < threshold; "
                 f"threshold = {dz.threshold!r} m/s ({dz.fraction!r} * v0, v0 = {dz.v0!r} m/s); "
                 f"window = {t0!r} s to {t1!r} s\n")
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(["x_cm", "height_cm", "reaches_surface", "triangle"])
        for x, h, r, tri in zip(dz.x, dz.height, dz.reaches_surface, dz.triangle):
            writer.writerow([repr(100.0 * float(x)), repr(100.0 * float(h)), int(r), int(tri)])
    return path
