"""The measurements of a stored run that the studies and the sweep observables share.

``observables`` (of states in memory) and ``file_observables`` (of an output file) give the
sensitivity study's numbers; ``measure`` gives the wall study's record. Definitions (all
over the last ``window`` s of the run, the wall period by default):

* dead zone: :func:`pde_powder.viz.deadzone.dead_zone` at the fractions ``DEAD_FRACTIONS``
  of v0 (mean height in cm, h(x), the share of dead cells);
* wall force: the x force that the powder passes to the moving walls, ``(|F_x(y_lo)| +
  |F_x(y_hi)|) / 2`` from the scheme's face fluxes, against its frictional limit ``sum P(eps)
  sin(phi) dA`` over the wall faces (:func:`wall_force_samples`), at every stored state that
  is not at t = 0 or at a wall switch (the wall speed is 0 there by construction);
* centre eps: eps of the cell nearest the box centre (:func:`centre_cell`), averaged;
* speeds: the volume mean and the largest |v| over v0.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from ..diagnostics.reductions import wall_forces
from ..io import read_output
from ..physics.rheology import (frictional_viscosities_np, j2_invariant_np, pressure_np)
from ..physics.waveforms import SWITCH_TOL
from ..simulation import Simulation
from ..viz.deadzone import dead_zone, window_indices
from ..viz.penetration import mean_abs_vx, wall_penetration
from ..viz.rundata import RunData, load_run, wall_period

DEAD_FRACTIONS = (0.05, 0.005, 0.0005)
"""tuple: dead-zone thresholds of the sensitivity observables, fractions of v0"""
THRESHOLDS = (0.01, 0.05)
"""tuple: dead-zone thresholds of the wall study's record, fractions of v0"""
HEIGHTS = (0.25, 0.5, 0.75)
"""tuple: penetration heights of the wall study's record, fractions of H"""


def quiet_simulation(scene, output=None, **kwargs) -> Simulation:
    """A Simulation of ``scene`` without a progress bar or set-up warnings (a measurement
    rebuilds the run's grid and model; its warnings were given when it ran)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return Simulation(scene, output, progress=False, **kwargs)


def _at_switch(t: float, period: float) -> bool:
    frac = (t / period) % 0.5
    return min(frac, 0.5 - frac) < 1e3 * SWITCH_TOL


def window_mask(times: np.ndarray, window: float) -> np.ndarray:
    """The stored times (s) in the last ``window`` s (with a round-off tolerance)."""
    tol = 1e-9 * max(abs(float(times[-1])), window)
    return times >= times[-1] - window - tol


def centre_cell(coords, size) -> tuple[int, int, int]:
    """Index of the cell nearest (W/2, L/2, H/2): ``coords`` the cell centres (m) per axis,
    ``size`` (W, L, H) (m)."""
    return tuple(int(np.argmin(np.abs(np.asarray(c) - s / 2))) for c, s in zip(coords, size))


def centre_eps_mean(eps: np.ndarray, coords, size) -> float:
    """eps of the centre cell (:func:`centre_cell`), mean over the states ``eps`` (nt, ...)."""
    i, j, k = centre_cell(coords, size)
    return float(np.mean(eps[:, i, j, k]))


def speed_stats(v: np.ndarray) -> tuple[float, float]:
    """(mean, max) of |v| (m/s) over the cells and states of ``v`` (nt, 3, ...)."""
    speed = np.sqrt(np.sum(v ** 2, axis=1))
    return float(np.mean(speed)), float(np.max(speed))


def on_save_grid(times: np.ndarray, every: float, before: float = 0.0) -> np.ndarray:
    """The stored times (s) of the regular grid ``k * every``: on it, or ``before`` s
    ahead of it (a state due on a square-wave wall switch is stored just before the switch,
    :meth:`Simulation.store_times`). A run continued in pieces also stores the state where
    each piece stopped; those are left out."""
    t = np.asarray(times, dtype=float)
    tol = 1e-9 * max(every, float(np.max(np.abs(t))))
    off = t - np.round(t / every) * every
    return (np.abs(off) <= tol) | ((off < 0) & (off >= -(before + tol)))


def wall_force_samples(sim: Simulation, times: np.ndarray, data: np.ndarray):
    """The moving walls' x force and its frictional limit at every stored state of ``data``
    (nt, 4, ...) that is neither at t = 0 nor at a wall switch: ``(indices, force_N,
    limit_N)``, with force ``(|F_x(y_lo)| + |F_x(y_hi)|) / 2`` from the scheme's face fluxes
    and limit ``sum P(eps) sin(phi) dA`` over the two walls' faces, halved (NaN for a
    Newtonian material, which has no frictional limit)."""
    scene, grid, m = sim.scene, sim.grid, sim.scene.material
    period = wall_period(scene)
    dx = grid.discretization
    area_y = float(dx[0] * dx[2])
    powder = m.kind == "powder"
    sin_phi = math.sin(math.radians(m.phi_deg)) if powder else math.nan
    idx, force, limit = [], [], []
    for i, t in enumerate(times):
        if (period is not None and _at_switch(float(t), period)) or t <= 0:
            continue
        state = sim.state0.copy()
        state.data[...] = data[i]
        f = wall_forces(sim.pde.face_fluxes(state, float(t)), dx, grid.periodic)
        lim = math.nan
        if powder:
            P = pressure_np(data[i, 0], m.Fr, m.eps_min, m.eps_max, m.eta, m.p, m.delta)
            lim = 0.5 * area_y * sin_phi * (P[:, 0, :].sum() + P[:, -1, :].sum())
        idx.append(i)
        force.append(0.5 * (abs(f["y_lo"][0]) + abs(f["y_hi"][0])))
        limit.append(lim)
    return np.asarray(idx, dtype=int), np.asarray(force, float), np.asarray(limit, float)


def run_data(sim: Simulation, times: np.ndarray, data: np.ndarray) -> RunData:
    """States ``data`` (nt, 4, ...) at ``times`` (s) of ``sim``'s grid as a RunData."""
    grid = sim.grid
    x, y, z = (np.asarray(c, dtype=float) for c in grid.axes_coords)
    size = tuple(float(hi - lo) for lo, hi in grid.axes_bounds)
    return RunData(times=times, eps=data[:, 0], v=data[:, 1:4], x=x, y=y, z=z, size=size,
                   v0=float(sim.scene.reference_speed), period=wall_period(sim.scene),
                   scene=sim.scene)


def observables(sim: Simulation, times: np.ndarray, data: np.ndarray, window: float,
                before: float = 0.0) -> dict:
    """The sensitivity observables (module docstring) of the stored states ``data``
    (nt, 4, ...) at ``times`` (s) over the last ``window`` s, reaching ``before`` s further
    back: a file stores the state due on a wall switch that much before it
    (:func:`on_save_grid`), and a window that starts at a switch takes that state."""
    run = run_data(sim, times, data)
    v0 = run.v0
    window = window + before
    out: dict = {}
    for frac in DEAD_FRACTIONS:
        dz = dead_zone(run, threshold_fraction=frac, window=window)
        sfx = "" if frac == DEAD_FRACTIONS[0] else f"_{100 * frac:g}pct"
        out["dead_zone_height_cm" + sfx] = 100.0 * float(np.mean(dz.height))
        out["dead_zone_h_of_x_cm" + sfx] = (100.0 * dz.height).tolist()
        out["dead_fraction" + sfx] = float(np.mean(dz.mask))
        out["window"] = list(dz.window)
    in_win = window_mask(times, window)
    idx, fx, lim = wall_force_samples(sim, times, data)
    win = in_win[idx]
    with np.errstate(invalid="ignore", divide="ignore"):
        out["wall_force_N"] = float(np.mean(fx[win]))
        out["friction_limit_N"] = float(np.mean(lim[win]))
        out["force_ratio"] = float(np.mean(fx[win] / lim[win]))
        out["force_ratio_max"] = float(np.max(fx / lim)) if len(fx) else math.nan
    out["n_force_samples"] = int(np.count_nonzero(win))
    ic = centre_cell(run.coords, run.size)
    out["centre_cell"] = list(ic)
    out["centre_eps"] = centre_eps_mean(data[in_win, 0], run.coords, run.size)
    out["centre_eps_t0"] = float(data[0, 0][ic])
    out["centre_eps_change"] = out["centre_eps"] - out["centre_eps_t0"]
    mean, top = speed_stats(data[in_win, 1:4])
    out["mean_speed_over_v0"] = mean / v0 if v0 else math.nan
    out["max_speed_over_v0"] = top / v0 if v0 else math.nan
    return out


def file_observables(path, window: float | None = None, regular_only: bool = True) -> dict:
    """The observables of a stored run (an output file of ``pde-powder run`` or of a
    sweep), over its last ``window`` s (default: one wall period, the results page's
    second period T <= t <= 2T of a two-period run).

    ``regular_only`` keeps only the states of the scene's ``run.save_every`` grid
    (:func:`on_save_grid`): a run continued in pieces also stores the state where each
    piece stopped, which would weigh the averages towards those times. ``centre_eps_t0``
    is taken from the scene's initial state (a continued file may not hold t = 0). Added:
    ``stored_times_used`` (s), and at the last of them ``eps_min_end``, ``eps_max_end`` and
    ``cells_below_eps_min_end`` (cells below the material's eps_min)."""
    run = load_run(path)
    sim = quiet_simulation(run.scene)
    times = np.asarray(run.times, dtype=float)
    keep = np.ones(len(times), dtype=bool)
    every = run.scene.run.save_every
    if regular_only and every:
        keep = on_save_grid(times, every, sim.before_switch)
    data = np.concatenate([run.eps[keep, None], run.v[keep]], axis=1)
    times = times[keep]
    window = (run.period or math.inf) if window is None else float(window)
    out = observables(sim, times, data, window, sim.before_switch if regular_only else 0.0)
    out["window_reach_s"] = window + (sim.before_switch if regular_only else 0.0)
    ic = tuple(out["centre_cell"])
    out["centre_eps_t0"] = float(sim.state0.data[(0,) + ic])
    out["centre_eps_change"] = out["centre_eps"] - out["centre_eps_t0"]
    eps_end = data[-1, 0]
    out["stored_times_used"] = times.tolist()
    out["eps_min_end"] = float(eps_end.min())
    out["eps_max_end"] = float(eps_end.max())
    eps_min = getattr(sim.scene.material, "eps_min", None)  # a Newtonian fluid has none
    out["cells_below_eps_min_end"] = (None if eps_min is None
                                      else int(np.count_nonzero(eps_end < eps_min)))
    return out


def mass_drift(run: RunData) -> float:
    """Relative change of the total mass between the first and the last stored state,
    (M_end - M_0) / M_0 (uniform cells: the sum of eps)."""
    total = run.eps.reshape(len(run.times), -1).sum(axis=1)
    return float((total[-1] - total[0]) / total[0])


def penetration(run: RunData, idx, heights, fraction=None) -> dict[str, dict[float, float]]:
    """Penetration length (m) of v_x per moving y wall at the heights ``heights`` (m),
    from the mean |v_x| over the stored states ``idx`` (:mod:`pde_powder.viz.penetration`;
    ``fraction`` of the wall speed, default 1/e)."""
    speeds = {side: abs(w.speed) for side, w in run.scene.walls.items()
              if side in ("y_lo", "y_hi") and w.moving and w.speed}
    kw = {} if fraction is None else {"fraction": float(fraction)}
    return wall_penetration(mean_abs_vx(run, idx), run.y, run.z, run.size, list(heights),
                            speeds, x_coords=run.x, **kw)


def effective_viscosity(run: RunData, idx) -> np.ndarray:
    """The powder's mu (Pa s) of every cell of the stored states ``idx``, from central
    differences of the cell-centred v (one-sided at the walls): an estimate of the
    bulk's viscosity, not the scheme's face values."""
    m = run.scene.material
    dx = [c[1] - c[0] if len(c) > 1 else 1.0 for c in run.coords]
    sin_phi = math.sin(math.radians(m.phi_deg))
    out = []
    for i in idx:
        g = np.zeros(run.v.shape[2:] + (3, 3))
        for a in range(3):
            for b in range(3):
                if run.v.shape[2 + b] > 1:
                    g[..., a, b] = np.gradient(run.v[i, a], dx[b], axis=b)
        D = -0.5 * (g + np.swapaxes(g, -1, -2))
        J2 = j2_invariant_np(D[..., 0, 0], D[..., 1, 1], D[..., 2, 2], D[..., 0, 1],
                             D[..., 1, 2], D[..., 0, 2])
        P = pressure_np(run.eps[i], m.Fr, m.eps_min, m.eps_max, m.eta, m.p, m.delta)
        mu, _ = frictional_viscosities_np(P, J2, np.trace(g, axis1=-2, axis2=-1), sin_phi,
                                          m.gdot_min, m.mu_cap or 0.0)
        out.append(mu)
    return np.asarray(out)


def _dz_summary(dz) -> dict:
    h = 100.0 * dz.height
    return {"threshold_m_s": dz.threshold, "h_of_x_cm": h.tolist(),
            "mean_cm": float(h.mean()), "min_cm": float(h.min()), "max_cm": float(h.max()),
            "triangle": dz.triangle.tolist(), "reaches_surface": dz.reaches_surface.tolist(),
            "touches_y_walls": dz.touches_y_walls.tolist(),
            "triangle_planes": int(dz.triangle.sum()), "planes": int(len(h))}


def measure(path, window: float | None = None) -> dict:
    """The wall study's observables of the output file ``path`` over its last ``window`` s
    (default one wall period): see :mod:`benchmarks.wall_study` and docs/results.md. The
    states and the window are those of :func:`file_observables`."""
    obs = file_observables(path, window)
    full = load_run(path)
    keep = np.isin(full.times, np.asarray(obs["stored_times_used"]))
    run = RunData(**{**full.__dict__, "times": full.times[keep], "eps": full.eps[keep],
                     "v": full.v[keep]})
    scene, m = run.scene, run.scene.material
    window = obs["window_reach_s"] if math.isfinite(obs["window_reach_s"]) else None
    idx = window_indices(run, window)
    out: dict = {"window_s": [float(run.times[idx[0]]), float(run.times[idx[-1]])],
                 "t_final_s": float(run.times[-1]), "stored_states": int(len(run.times))}
    wf = {"force_N": obs["wall_force_N"], "material_limit_N": obs["friction_limit_N"],
          "ratio": obs["force_ratio"], "ratio_max": obs["force_ratio_max"],
          "samples": obs["n_force_samples"]}
    phi_w = getattr(scene.walls.y_lo, "friction_deg", None)
    if phi_w is not None and m.kind == "powder":
        # the Coulomb wall's own limit, tan(phi_w) sum P dA, from the same wall pressure
        lim = obs["friction_limit_N"] * math.tan(math.radians(phi_w)) / math.sin(
            math.radians(m.phi_deg))
        wf.update(wall_friction_deg=phi_w, wall_limit_N=lim, wall_ratio=obs["wall_force_N"] / lim)
    out["wall_force"] = wf
    H = run.size[2]
    pen = penetration(run, idx, [f * H for f in HEIGHTS])
    # "inf": the level is not reached before the middle of the box (JSON has no infinity)
    out["penetration_cm"] = {side: {f"{f:g}H": 100.0 * lengths[f * H]
                                    if math.isfinite(lengths[f * H]) else "inf"
                                    for f in HEIGHTS}
                             for side, lengths in pen.items()}
    speed = np.sqrt(np.sum(run.v[idx] ** 2, axis=1)) / run.v0
    bulk = speed[:, 1:-1, 1:-1, 1:]  # cells with no face on a wall (the top layer is free)
    out["speed_over_v0"] = {"mean": float(speed.mean()), "max": float(speed.max())}
    out["bulk_speed_over_v0"] = ({"mean": float(bulk.mean()), "max": float(bulk.max())}
                                 if bulk.size else {"mean": None, "max": None})
    out["dead_zone"] = {f"{100 * f:g}%": _dz_summary(dead_zone(run, f, window))
                        for f in THRESHOLDS}
    eps_w = run.eps[idx]
    out["eps"] = {"min": float(eps_w.min()), "max": float(eps_w.max()),
                  "min_end": obs["eps_min_end"], "max_end": obs["eps_max_end"],
                  "min_all": float(run.eps.min()), "max_all": float(run.eps.max())}
    out["centre_eps"], out["centre_eps_t0"] = obs["centre_eps"], obs["centre_eps_t0"]
    out["mass_drift"] = mass_drift(run)
    if m.kind == "powder":
        mu = effective_viscosity(run, idx)
        q = np.percentile(mu, [25, 50, 75])
        out["viscosity_Pa_s"] = {"q25": float(q[0]), "median": float(q[1]), "q75": float(q[2])}
    return out


def output_info(path) -> dict:
    """The attributes of an output file (scene, segments, stop reason, counts)."""
    storage = read_output(path)
    try:
        return dict(storage.info)
    finally:
        storage.close()
