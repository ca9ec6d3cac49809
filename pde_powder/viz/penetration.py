"""How far the moving walls' motion reaches into the box: the penetration length of v_x.

Definition (per moving wall, per height z): take the time average of |v_x| (m/s) over the
stored states of the window, on the plane x = W/2 (linear interpolation between cell
centres, as the figures do) and at height z; read it along y as a function of the
distance d (m) from the wall face, starting from the wall's own speed at d = 0; the
penetration length is the smallest d at which the profile falls to ``fraction`` (default
1/e) of the wall speed. Between two samples the crossing is interpolated linearly in
log |v_x| (exact for an exponential profile), or linearly where a sample is 0. Only the
half of the box nearer the wall is searched; where the profile stays above the level
up to the box's middle the length is ``inf``. A length below half a cell means the
first cell centre is already below the level (a wall that slips under the powder).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from .rundata import RunData, _interp_along, interp_plane

#: default level: the wall speed divided by e
ONE_OVER_E = math.exp(-1.0)


def penetration_length(profile, distance, wall_speed: float,
                       fraction: float = ONE_OVER_E) -> float:
    """Distance (m) from the wall at which ``profile`` falls to ``fraction * wall_speed``.

    profile: |v_x| (m/s) at ``distance`` (m, increasing, > 0) from the wall face; the wall
    itself (distance 0) moves at ``wall_speed`` (m/s, > 0). Returns the first crossing,
    interpolated in log |v_x| between the samples around it (linearly where one of them is
    0), or ``inf`` if the profile never falls to the level.
    """
    if not wall_speed > 0:
        raise ValueError(f"wall_speed must be > 0 m/s, got {wall_speed!r}")
    if not 0 < fraction < 1:
        raise ValueError(f"fraction must lie in (0, 1), got {fraction!r}")
    d = np.concatenate([[0.0], np.asarray(distance, dtype=float)])
    u = np.concatenate([[float(wall_speed)], np.abs(np.asarray(profile, dtype=float))])
    if d.shape != u.shape or np.any(np.diff(d) <= 0):
        raise ValueError("distance must be increasing, > 0, and as long as profile")
    level = fraction * float(wall_speed)
    below = np.flatnonzero(u <= level)
    if below.size == 0:
        return math.inf
    j = int(below[0])  # u[j - 1] > level >= u[j], j >= 1
    u0, u1, d0, d1 = u[j - 1], u[j], d[j - 1], d[j]
    if u1 > 0:
        s = math.log(u0 / level) / math.log(u0 / u1)
    else:
        s = (u0 - level) / (u0 - u1)
    return float(d0 + s * (d1 - d0))


def mean_abs_vx(run: RunData, idx: Sequence[int]) -> np.ndarray:
    """Time average of |v_x| (m/s) over the stored states ``idx``, shape (nx, ny, nz)."""
    return np.mean(np.abs(run.v[np.asarray(idx), 0]), axis=0)


def wall_penetration(mean_vx: np.ndarray, y: np.ndarray, z: np.ndarray, size,
                     heights: Sequence[float], wall_speeds: dict[str, float],
                     x_coords: np.ndarray | None = None,
                     fraction: float = ONE_OVER_E) -> dict[str, dict[float, float]]:
    """Penetration length (m) per moving wall and height (the module docstring).

    mean_vx: time-averaged |v_x| (m/s), shape (nx, ny, nz); y, z: cell centres (m);
    size: (W, L, H) (m); heights: z (m) of the profiles; wall_speeds: ``{"y_lo": U,
    "y_hi": U}`` (m/s, > 0), the moving walls at y = 0 and y = L; x_coords: cell-centre x
    (m) for the plane x = W/2 (default: nx equal cells). Returns
    ``{wall: {height: length}}``.
    """
    mean_vx = np.asarray(mean_vx, dtype=float)
    nx, ny, _ = mean_vx.shape
    if x_coords is None:
        x_coords = (np.arange(nx) + 0.5) * float(size[0]) / nx
    mid = interp_plane(mean_vx, x_coords, 0, 0.5 * float(size[0]))  # (ny, nz)
    L = float(size[1])
    y = np.asarray(y, dtype=float)
    out: dict[str, dict[float, float]] = {}
    for wall, speed in wall_speeds.items():
        if wall not in ("y_lo", "y_hi"):
            raise ValueError(f"wall must be 'y_lo' or 'y_hi', got {wall!r}")
        lengths = {}
        for h in heights:
            prof = _interp_along(mid, z, 1, float(h))  # (ny,)
            d, p = (y, prof) if wall == "y_lo" else ((L - y)[::-1], prof[::-1])
            near = d <= 0.5 * L  # the half of the box nearer this wall
            d, p = d[near], p[near]
            lengths[float(h)] = penetration_length(p, d, speed, fraction)
        out[wall] = lengths
    return out
