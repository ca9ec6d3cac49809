"""The dead (no-motion) zone at the bottom of the box and its height along x (Fig. 12)."""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .rundata import RunData


@dataclass(frozen=True)
class DeadZone:
    """Dead zone of a run.

    x: cell-centre x (m), shape (nx,); height: dead-zone height h(x) (m),
    shape (nx,); column_height: height (m) of the bottom-connected dead run
    of each (x, y) column, shape (nx, ny); mask: dead cells (max |v| over the
    window < threshold), shape (nx, ny, nz); threshold: speed threshold
    (m/s); fraction: threshold / v0 (-); v0: reference wall speed (m/s);
    window: (t0, t1), the first and last stored times used (s).
    """

    x: np.ndarray
    height: np.ndarray
    column_height: np.ndarray
    mask: np.ndarray
    threshold: float
    fraction: float
    v0: float
    window: tuple[float, float]


def _window_indices(times: np.ndarray, length: float | None) -> np.ndarray:
    """Indices of the stored times (s) in the last ``length`` s; all if None or longer than the run."""
    t_first, t_last = float(times[0]), float(times[-1])
    if length is None or length >= t_last - t_first:
        return np.arange(len(times))
    tol = 1e-9 * max(abs(t_last), length, 1e-300)
    return np.flatnonzero(times >= t_last - length - tol)


def dead_zone(run: RunData, threshold_fraction: float = 0.05,
              window: float | None = None) -> DeadZone:
    """Dead cells and dead-zone height h(x) (m) of a run.

    Over the window (the last ``window`` s of the run; default the wall
    period of the scene, or the whole run if it is shorter or the period is
    unknown) take the max over stored times of |v| (m/s) per cell; a cell is
    dead where that max < threshold_fraction * v0 (v0 = run.v0, m/s; with
    v0 = 0 no cell is dead). Per (x, y) column, the dead height is the top
    face (m) of the contiguous run of dead cells starting at the bottom cell
    (0 if that cell is live); h(x) is its maximum over y.
    """
    if window is not None and not window > 0:
        raise ValueError(f"window must be > 0 s, got {window!r}")
    length = run.period if window is None else float(window)
    idx = _window_indices(run.times, length)
    max_speed = np.max(np.sqrt(np.sum(run.v[idx] ** 2, axis=1)), axis=0)
    threshold = float(threshold_fraction) * run.v0
    mask = max_speed < threshold
    nz = mask.shape[2]
    z_faces = np.linspace(0.0, run.size[2], nz + 1)
    n_bottom = np.cumprod(mask, axis=2).sum(axis=2)  # contiguous dead cells from z = 0
    column_height = z_faces[n_bottom]
    return DeadZone(x=run.x.copy(), height=column_height.max(axis=1), column_height=column_height,
                    mask=mask, threshold=threshold, fraction=float(threshold_fraction),
                    v0=run.v0, window=(float(run.times[idx[0]]), float(run.times[idx[-1]])))


def dead_zone_csv(dz: DeadZone, path: str | Path) -> Path:
    """Write h(x) as CSV columns ``x_cm,height_cm`` (cm) after a ``#`` comment line
    stating the threshold (m/s) and the time window (s); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    t0, t1 = dz.window
    with path.open("w", newline="") as fh:
        fh.write(f"# dead zone: max |v| over the window < threshold; threshold = {dz.threshold!r} m/s "
                 f"({dz.fraction!r} * v0, v0 = {dz.v0!r} m/s); window = {t0!r} s to {t1!r} s\n")
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(["x_cm", "height_cm"])
        for x, h in zip(dz.x, dz.height):
            writer.writerow([repr(100.0 * float(x)), repr(100.0 * float(h))])
    return path
