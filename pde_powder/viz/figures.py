"""The paper's figures (Figs. 3-12) from a stored run, and a driver writing them all.

Inputs are SI (m, s, m/s); the plots are in cm and cm/s, as in the paper.
Each ``fig_*`` function returns a :class:`matplotlib.figure.Figure` made with
pyplot; close it with ``plt.close(fig)`` when done (``make_all_figures``
does). Planes in x-y are drawn with y (the length L) horizontal.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from .deadzone import DeadZone, dead_zone, dead_zone_csv
from .rundata import RunData, _interp_along, interp_plane, load_run, select_time

CM = 100.0  #: m -> cm and m/s -> cm/s
DEFAULT_HEIGHTS = (0.005, 0.015, 0.025, 0.035, 0.045)  #: profile heights (m)
COMPONENTS = {"x": (0, "v_x"), "y": (1, "v_y"), "z": (2, "v_z"), "speed": (None, "|v|")}
_ALIASES = {0: "x", 1: "y", 2: "z", "vx": "x", "v_x": "x", "vy": "y", "v_y": "y", "vz": "z",
            "v_z": "z", "|v|": "speed", "magnitude": "speed", "norm": "speed"}
FIGURE_FILES = (
    "fig03_vx_plane.png", "fig04_vx_profiles.png", "fig05_vy_profiles.png",
    "fig06_vector_field.png", "fig07_speed_profiles.png", "fig08_vz_profiles.png",
    "fig09_speed_yz.png", "fig10_speed_xz.png", "fig11_eps_plane.png", "fig12_dead_zone.png",
)
CSV_FILE = "dead_zone.csv"


# --------------------------------------------------------------------------- helpers


def _pyplot():
    """pyplot, choosing the Agg backend first if no backend has been chosen yet."""
    import sys

    import matplotlib

    if "matplotlib.pyplot" not in sys.modules:
        chosen = getattr(matplotlib.rcParams, "_get_backend_or_none", lambda: "set")()
        if chosen is None:
            matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _clip(value: float, upper: float) -> float:
    """``value`` (m) clipped into [0, upper] (m)."""
    return float(min(max(value, 0.0), upper))


def _edges_cm(n: int, length: float) -> np.ndarray:
    """Cell faces (cm) of ``n`` equal cells over [0, length] (m)."""
    return np.linspace(0.0, CM * length, n + 1)


def _sym_limit(values: np.ndarray, fallback: float) -> float:
    """Symmetric colour limit: max |values|, or ``fallback`` if that is 0."""
    m = float(np.max(np.abs(values))) if np.size(values) else 0.0
    return m if m > 0 else (fallback if fallback > 0 else 1.0)


def _aspect(ax, width: float, height: float) -> None:
    """Equal axis scales unless the panel is extremely elongated."""
    ratio = width / height if height > 0 else np.inf
    ax.set_aspect("equal" if 1 / 50 < ratio < 50 else "auto")


def _component_name(component) -> str:
    name = _ALIASES.get(component, component)
    if name not in COMPONENTS:
        raise ValueError(f"component must be one of {', '.join(map(repr, COMPONENTS))}, got {component!r}")
    return name


def _quantity(v: np.ndarray, name: str) -> np.ndarray:
    """Component ``name`` of velocity samples ``v`` (m/s), shape (3, ...)."""
    k = COMPONENTS[name][0]
    return np.sqrt(np.sum(v ** 2, axis=0)) if k is None else v[k]


def _time_label(run: RunData, i: int) -> str:
    return f"t = {run.times[i]:.4g} s"


def _xy_map(run: RunData, values: np.ndarray, title: str, label: str, **kwargs):
    """Colour map of ``values`` (nx, ny) over the x-y plane, y horizontal (cm)."""
    plt = _pyplot()
    W, L, _ = run.size
    fig, ax = plt.subplots(figsize=(10, 3.0), layout="constrained")
    mesh = ax.pcolormesh(_edges_cm(len(run.y), L), _edges_cm(len(run.x), W), values, **kwargs)
    fig.colorbar(mesh, ax=ax, label=label, location="bottom", shrink=0.5, aspect=40)
    ax.set_xlabel("y (cm)")
    ax.set_ylabel("x (cm)")
    ax.set_title(title)
    _aspect(ax, L, W)
    return fig


# --------------------------------------------------------------------------- figures


def fig_vx_plane(run: RunData, i: int, z: float = 0.0292):
    """Fig. 3: v_x (cm/s) on the plane z (m; default 2.92 cm) as a colour map over x-y (cm)."""
    z = _clip(z, run.size[2])
    vx = interp_plane(run.v[i, 0], run.z, 2, z)
    lim = CM * _sym_limit(vx, run.v0)
    return _xy_map(run, CM * vx, f"v_x on z = {CM * z:.3g} cm, {_time_label(run, i)}", "v_x (cm/s)",
                   cmap="RdBu_r", vmin=-lim, vmax=lim)


def fig_velocity_profiles(run: RunData, i: int, component="x",
                          heights: Sequence[float] | None = None):
    """Figs. 4, 5, 7, 8: profiles along y (cm) at x = W/2 of a velocity component (cm/s).

    component: "x", "y", "z" or "speed" (|v|); heights: z (m) of the profiles,
    default 0.5, 1.5, 2.5, 3.5, 4.5 cm; heights outside [0, H] are dropped
    (if none is left, z = H/2 is used).
    """
    plt = _pyplot()
    name = _component_name(component)
    W, L, H = run.size
    hs = [float(h) for h in (DEFAULT_HEIGHTS if heights is None else heights) if 0.0 <= h <= H]
    hs = hs or [0.5 * H]
    v_mid = interp_plane(run.v[i], run.x, 0, 0.5 * W)  # (3, ny, nz)
    fig, ax = plt.subplots(figsize=(8, 4.5), layout="constrained")
    for h in hs:
        profile = _quantity(_interp_along(v_mid, run.z, 2, h), name)
        ax.plot(CM * run.y, CM * profile, marker=".", label=f"z = {CM * h:.3g} cm")
    label = COMPONENTS[name][1]
    ax.set_xlabel("y (cm)")
    ax.set_ylabel(f"{label} (cm/s)")
    ax.set_xlim(0.0, CM * L)
    ax.axhline(0.0, color="0.7", lw=0.8, zorder=0)
    ax.set_title(f"{label} along y at x = W/2 = {CM * W / 2:.3g} cm, {_time_label(run, i)}")
    ax.legend(fontsize="small")
    return fig


def fig_vector_field(run: RunData, i: int, z: float = 0.0292):
    """Fig. 6: arrows of (v_x, v_y) on the plane z (m; default 2.92 cm) over x-y (cm),
    coloured by v_z (cm/s)."""
    plt = _pyplot()
    W, L, H = run.size
    z = _clip(z, H)
    v = CM * interp_plane(run.v[i], run.z, 2, z)  # (3, nx, ny), cm/s
    sx = max(1, int(np.ceil(len(run.x) / 15)))
    sy = max(1, int(np.ceil(len(run.y) / 60)))
    Y, X = np.meshgrid(CM * run.y[::sy], CM * run.x[::sx])
    vx, vy, vz = (c[::sx, ::sy] for c in v)
    lim = _sym_limit(vz, CM * run.v0)
    step = CM * min(W * sx / len(run.x), L * sy / len(run.y))  # arrow spacing (cm)
    vmax = float(np.max(np.hypot(vx, vy)))
    scale = vmax / (0.9 * step) if vmax > 0 else 1.0  # longest arrow ~ 0.9 spacing
    fig, ax = plt.subplots(figsize=(10, 3.0), layout="constrained")
    q = ax.quiver(Y, X, vy, vx, vz, cmap="coolwarm", clim=(-lim, lim), angles="xy",
                  scale_units="xy", scale=scale, pivot="mid")
    fig.colorbar(q, ax=ax, label="v_z (cm/s)", location="bottom", shrink=0.5, aspect=40)
    ax.set_xlim(0.0, CM * L)
    ax.set_ylim(0.0, CM * W)
    ax.set_xlabel("y (cm)")
    ax.set_ylabel("x (cm)")
    ax.set_title(f"(v_x, v_y) on z = {CM * z:.3g} cm (max {vmax:.3g} cm/s), {_time_label(run, i)}")
    _aspect(ax, L, W)
    return fig


def _speed_panels(run: RunData, i: int, axis: int, positions: Sequence[float], vertical: bool):
    """|v| (cm/s) on planes ``axis = position`` (m), one panel each, shared colour scale."""
    plt = _pyplot()
    size = run.size
    positions = [_clip(p, size[axis]) for p in positions]
    planes = [CM * _quantity(interp_plane(run.v[i], run.coords, axis, p), "speed") for p in positions]
    h_axis = 1 if axis == 0 else 0  # horizontal axis of the panel: y for YZ, x for XZ planes
    n_h, width = len(run.coords[h_axis]), size[h_axis]
    vmax = max(_sym_limit(np.concatenate([p.ravel() for p in planes]), CM * run.v0), 1e-12)
    n = len(planes)
    shape, figsize = ((n, 1), (10, 1.0 + 2.2 * n)) if vertical else ((1, n), (1.5 + 2.6 * n, 4.5))
    fig, axes = plt.subplots(*shape, figsize=figsize, layout="constrained", squeeze=False)
    axes = axes.ravel()
    mesh = None
    name = "xyz"[axis]
    for ax, p, values in zip(axes, positions, planes):
        mesh = ax.pcolormesh(_edges_cm(n_h, width), _edges_cm(len(run.z), size[2]), values.T,
                             cmap="viridis", vmin=0.0, vmax=vmax)
        ax.set_xlabel(f"{'xyz'[h_axis]} (cm)")
        ax.set_ylabel("z (cm)")
        ax.set_title(f"{name} = {CM * p:.3g} cm", fontsize="medium")
        _aspect(ax, width, size[2])
    fig.colorbar(mesh, ax=list(axes), label="|v| (cm/s)")
    fig.suptitle(f"|v| on {'YZ' if axis == 0 else 'XZ'} planes, {_time_label(run, i)}")
    return fig


def fig_speed_yz(run: RunData, i: int, xs: Sequence[float] | None = None):
    """Fig. 9: |v| (cm/s) on YZ planes (cm) at several x (m; default W/4, W/2, 3W/4)."""
    W = run.size[0]
    return _speed_panels(run, i, 0, (W / 4, W / 2, 3 * W / 4) if xs is None else xs, vertical=True)


def fig_speed_xz(run: RunData, i: int, ys: Sequence[float] | None = None):
    """Fig. 10: |v| (cm/s) on XZ planes (cm) at several y (m; default L/8, L/4, L/2)."""
    L = run.size[1]
    return _speed_panels(run, i, 1, (L / 8, L / 4, L / 2) if ys is None else ys, vertical=False)


def fig_eps_plane(run: RunData, i: int, z: float = 0.0252):
    """Fig. 11: solid volume fraction eps (-) on the plane z (m; default 2.52 cm) over x-y (cm)."""
    z = _clip(z, run.size[2])
    eps = interp_plane(run.eps[i], run.z, 2, z)
    return _xy_map(run, eps, f"eps on z = {CM * z:.3g} cm, {_time_label(run, i)}", "eps (-)",
                   cmap="viridis")


def fig_dead_zone(dz: DeadZone):
    """Fig. 12: dead-zone height h(x) (cm) against x (cm); open markers where the
    floor-anchored region reaches the free surface (no triangle, h = H)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 4), layout="constrained")
    line, = ax.plot(CM * dz.x, CM * dz.height, marker="o", label="h_s (simulation)")
    full = np.asarray(dz.reaches_surface, dtype=bool)
    if full.any():
        ax.plot(CM * dz.x[full], CM * dz.height[full], "o", mfc="white", mec=line.get_color(),
                label="reaches the free surface (no triangle)")
    ax.set_xlabel("x (cm)")
    ax.set_ylabel("dead-zone height h (cm)")
    ax.set_ylim(bottom=0.0)
    t0, t1 = dz.window
    ax.set_title(f"floor-anchored max |v| < {CM * dz.threshold:.3g} cm/s over t = {t0:.4g} "
                 f"to {t1:.4g} s", fontsize="medium")
    ax.legend(fontsize="small")
    return fig


# --------------------------------------------------------------------------- driver


def make_all_figures(path: str | Path, out_dir: str | Path, time: float | None = None,
                     threshold: float = 0.05) -> list[Path]:
    """Write Figs. 3-12 as PNGs and ``dead_zone.csv`` into ``out_dir``; return their paths.

    path: output file of a run; time: stored time (s) shown by Figs. 3-11
    (nearest stored one; default the last); threshold: dead-zone threshold
    as a fraction of v0 (-). Figures are closed after saving.
    """
    plt = _pyplot()
    run = load_run(path)
    i = select_time(run, time)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    dz = dead_zone(run, threshold)
    makers = (
        lambda: fig_vx_plane(run, i),
        lambda: fig_velocity_profiles(run, i, "x"),
        lambda: fig_velocity_profiles(run, i, "y"),
        lambda: fig_vector_field(run, i),
        lambda: fig_velocity_profiles(run, i, "speed"),
        lambda: fig_velocity_profiles(run, i, "z"),
        lambda: fig_speed_yz(run, i),
        lambda: fig_speed_xz(run, i),
        lambda: fig_eps_plane(run, i),
        lambda: fig_dead_zone(dz),
    )
    paths = []
    for name, make in zip(FIGURE_FILES, makers):
        fig = make()
        try:
            fig.savefig(out / name, dpi=120)
        finally:
            plt.close(fig)
        paths.append(out / name)
    paths.append(dead_zone_csv(dz, out / CSV_FILE))
    return paths
