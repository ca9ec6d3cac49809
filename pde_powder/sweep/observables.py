"""Observables: numbers measured from each finished variant, registered by name.

An observable is a function ``f(ctx, *args) -> float`` of a :class:`RunContext` (the
variant's output file, scene, states and tracker values); ``args`` are the strings after
the name in ``NAME:ARG1:ARG2`` (e.g. ``dead_zone_height:0.01``, ``tracker:max_speed:last``).
Add one with the :func:`register_observable` decorator; it is pickled by reference into the
worker processes, so define it in an importable module (or the script that runs the sweep).

Built-in (SI units; windows are the last ``window`` s of the run, by default one wall
period, or the whole run without one):

=======================  ================================================================
``centre_eps``           eps of the cell nearest the box centre, mean over the window
``max_speed``            largest |v| (m/s) over the window's states; ``mean_speed``: volume
                         and time mean of |v| (m/s); ``max_speed_over_v0``,
                         ``mean_speed_over_v0``: the same divided by the scene's v0 (NaN
                         without moving walls)
``wall_force``           x force (N) the powder passes to the moving walls, mean over the
                         window (``pde_powder.sweep.measures``); ``friction_limit``: its
                         limit sum P sin(phi) dA (N); ``wall_force_ratio``: their ratio
``dead_zone_height:F``   mean over x of the dead-zone height h(x) (m) at |v| < F v0
                         (default F = 0.05, :mod:`pde_powder.viz.deadzone`);
                         ``dead_fraction:F``: the share of dead cells
``penetration_length:S:Z``  penetration length (m) of v_x from wall S (y_lo, y_hi;
                         default y_lo) at height Z H (default 0.5), :mod:`pde_powder.viz.penetration`;
                         inf where the level is not reached before the middle
``mass_drift``           (M_end - M_0) / M_0 from the first and last stored states
``tracker:NAME:STAT``    the last (STAT = last) or mean (STAT = mean) value of the scalar
                         tracker NAME of the run (it must be in diagnostics.trackers; a
                         resumed variant has the values of its last piece)
=======================  ================================================================
"""

from __future__ import annotations

import math
from functools import cached_property
from pathlib import Path
from typing import Callable

from ..scene import Scene, SceneError

OBSERVABLES: dict[str, Callable] = {}
"""dict: registered name -> observable function ``f(ctx, *args) -> float``"""


def register_observable(name: str, check: Callable | None = None):
    """Decorator: register ``f(ctx, *args) -> float`` as the observable ``name``.
    ``check(scene, *args)``, if given, raises SceneError for arguments or a scene the
    observable cannot measure; it runs for every variant before any run starts."""
    if not name or ":" in name:
        raise ValueError(f"observable name {name!r}: non-empty, without ':'")

    def deco(fn):
        fn.observable_check = check
        OBSERVABLES[name] = fn
        return fn
    return deco


def split_name(spec: str) -> tuple[str, list[str]]:
    """``"tracker:max_speed:last"`` -> ``("tracker", ["max_speed", "last"])``."""
    name, *args = spec.split(":")
    return name, args


def check_observables(specs, scenes: dict[str, Scene]) -> None:
    """Raise SceneError (naming the observable and the variant) for an unknown observable
    or one that cannot be measured on a variant's scene (``scenes``: name -> scene)."""
    for spec in specs:
        name, args = split_name(spec)
        if name not in OBSERVABLES:
            raise SceneError(f"observable {spec!r}: unknown; registered: "
                             f"{', '.join(sorted(OBSERVABLES))}")
        check = getattr(OBSERVABLES[name], "observable_check", None)
        for vname, scene in scenes.items():
            if check is not None:
                try:
                    check(scene, *args)
                except SceneError as exc:
                    raise SceneError(f"observable {spec!r} (variant {vname}): {exc}") from None
                except TypeError:
                    raise SceneError(f"observable {spec!r}: wrong number of arguments") from None


def functions(specs) -> dict[str, Callable]:
    """The registered functions that ``specs`` need (to send to the workers)."""
    return {split_name(s)[0]: OBSERVABLES[split_name(s)[0]] for s in specs}


class RunContext:
    """What an observable sees of one finished variant.

    path: its output file; scene: its scene; window: the averaging window (s, None: the
    wall period, or the whole run without one); trackers: tracker name -> values of the
    run (empty when measured from the file alone); sim: its Simulation, if at hand.
    """

    def __init__(self, path: str | Path, scene: Scene, window: float | None = None,
                 trackers: dict | None = None, sim=None):
        self.path = Path(path)
        self.scene = scene
        self.window = window
        self.trackers = dict(trackers or {})
        if sim is not None:
            self.__dict__["sim"] = sim

    @cached_property
    def sim(self):
        """A Simulation of the scene (grid, model, initial state; nothing is run)."""
        from .measures import quiet_simulation
        return quiet_simulation(self.scene)

    @cached_property
    def run(self):
        """The stored states on the scene's save grid as a RunData (see
        :func:`pde_powder.sweep.measures.on_save_grid`)."""
        from ..viz.rundata import load_run
        from .measures import on_save_grid
        full = load_run(self.path)
        keep = on_save_grid(full.times, self.scene.run.save_every, self.sim.before_switch)
        return type(full)(**{**full.__dict__, "times": full.times[keep],
                             "eps": full.eps[keep], "v": full.v[keep]})

    @property
    def window_s(self) -> float:
        """The window (s): ``window``, else the wall period, else inf (the whole run)."""
        if self.window is not None:
            return float(self.window)
        return float(self.run.period) if self.run.period else math.inf

    @property
    def reach_s(self) -> float:
        """The window (s) reaching back to the state stored just before a wall switch at
        its start (see :func:`pde_powder.sweep.measures.observables`)."""
        return self.window_s + self.sim.before_switch

    @cached_property
    def in_window(self):
        """Boolean mask of the run's stored states inside the window."""
        from .measures import window_mask
        return window_mask(self.run.times, self.reach_s)

    @cached_property
    def forces(self) -> dict:
        """Wall force (N), its frictional limit (N) and their ratio over the window."""
        import numpy as np

        from .measures import wall_force_samples
        run = self.run
        data = np.concatenate([run.eps[:, None], run.v], axis=1)
        idx, fx, lim = wall_force_samples(self.sim, run.times, data)
        win = self.in_window[idx]
        with np.errstate(invalid="ignore", divide="ignore"):
            return {"force": float(np.mean(fx[win])), "limit": float(np.mean(lim[win])),
                    "ratio": float(np.mean(fx[win] / lim[win]))}


def evaluate(specs, ctx: RunContext, funcs: dict | None = None) -> tuple[dict, dict]:
    """``({spec: value}, {spec: error message})`` of the observables ``specs`` on ``ctx``;
    an observable that raises gets the value None and its message."""
    funcs = funcs or functions(specs)
    values, errors = {}, {}
    for spec in specs:
        name, args = split_name(spec)
        try:
            values[spec] = float(funcs[name](ctx, *args))
        except Exception as exc:  # one failing measurement must not lose the others
            values[spec] = None
            errors[spec] = f"{type(exc).__name__}: {exc}"
    return values, errors


# -- built-in observables ---------------------------------------------------------------
def _fraction(what: str, raw: str, default: float) -> float:
    try:
        f = float(raw) if raw else default
    except ValueError:
        raise SceneError(f"{what} {raw!r} must be a number in (0, 1)") from None
    if not 0 < f < 1:
        raise SceneError(f"{what} {f!r} must lie in (0, 1)")
    return f


def _needs_walls(scene: Scene, *args) -> None:
    if not scene.reference_speed > 0:
        raise SceneError("needs a moving wall (the scene's v0 is 0)")


def _speeds(ctx: RunContext):
    from .measures import speed_stats
    return speed_stats(ctx.run.v[ctx.in_window])


@register_observable("centre_eps")
def centre_eps(ctx: RunContext) -> float:
    """eps of the cell nearest the box centre, mean over the window."""
    from .measures import centre_eps_mean
    run = ctx.run
    return centre_eps_mean(run.eps[ctx.in_window], run.coords, run.size)


@register_observable("max_speed")
def max_speed(ctx: RunContext) -> float:
    """Largest |v| (m/s) over the window's stored states."""
    return _speeds(ctx)[1]


@register_observable("mean_speed")
def mean_speed(ctx: RunContext) -> float:
    """Mean |v| (m/s) over the cells and the window's stored states."""
    return _speeds(ctx)[0]


@register_observable("max_speed_over_v0")
def max_speed_over_v0(ctx: RunContext) -> float:
    """Largest |v| over the window divided by the scene's v0 (NaN for v0 = 0)."""
    v0 = ctx.scene.reference_speed
    return _speeds(ctx)[1] / v0 if v0 else math.nan


@register_observable("mean_speed_over_v0")
def mean_speed_over_v0(ctx: RunContext) -> float:
    """Mean |v| over the window divided by the scene's v0 (NaN for v0 = 0)."""
    v0 = ctx.scene.reference_speed
    return _speeds(ctx)[0] / v0 if v0 else math.nan


@register_observable("wall_force", check=_needs_walls)
def wall_force(ctx: RunContext) -> float:
    """The moving walls' x force (N), mean over the window."""
    return ctx.forces["force"]


@register_observable("friction_limit", check=_needs_walls)
def friction_limit(ctx: RunContext) -> float:
    """sum P(eps) sin(phi) dA over the moving walls' faces (N), mean over the window."""
    return ctx.forces["limit"]


@register_observable("wall_force_ratio", check=_needs_walls)
def wall_force_ratio(ctx: RunContext) -> float:
    """Wall force over its frictional limit, mean over the window's states."""
    return ctx.forces["ratio"]


def _check_fraction(scene: Scene, fraction: str = "") -> None:
    _needs_walls(scene)
    _fraction("dead-zone threshold (fraction of v0)", fraction, 0.05)


@register_observable("dead_zone_height", check=_check_fraction)
def dead_zone_height(ctx: RunContext, fraction: str = "") -> float:
    """Mean over x of the dead-zone height h(x) (m) at |v| < fraction v0 (default 0.05)."""
    import numpy as np

    from ..viz.deadzone import dead_zone
    dz = dead_zone(ctx.run, _fraction("threshold", fraction, 0.05), ctx.reach_s)
    return float(np.mean(dz.height))


@register_observable("dead_fraction", check=_check_fraction)
def dead_fraction(ctx: RunContext, fraction: str = "") -> float:
    """The share of cells whose |v| stays below fraction v0 (default 0.05) in the window."""
    import numpy as np

    from ..viz.deadzone import dead_zone
    dz = dead_zone(ctx.run, _fraction("threshold", fraction, 0.05), ctx.reach_s)
    return float(np.mean(dz.mask))


def _check_penetration(scene: Scene, side: str = "y_lo", height: str = "") -> None:
    if side not in ("y_lo", "y_hi"):
        raise SceneError(f"wall {side!r} must be y_lo or y_hi")
    wall = getattr(scene.walls, side)
    if not (wall.moving and wall.speed):
        raise SceneError(f"walls.{side} does not move")
    _fraction("height (fraction of H)", height, 0.5)


@register_observable("penetration_length", check=_check_penetration)
def penetration_length(ctx: RunContext, side: str = "y_lo", height: str = "") -> float:
    """Penetration length (m) of v_x from wall ``side`` at height ``height`` H."""
    import numpy as np

    from .measures import penetration
    z = _fraction("height", height, 0.5) * ctx.run.size[2]
    return penetration(ctx.run, np.flatnonzero(ctx.in_window), [z])[side][z]


@register_observable("mass_drift")
def mass_drift(ctx: RunContext) -> float:
    """(M_end - M_0) / M_0 from the first and last stored states."""
    from .measures import mass_drift as drift
    return drift(ctx.run)


def _check_tracker(scene: Scene, name: str = "", stat: str = "last") -> None:
    if name not in scene.diagnostics.trackers:
        raise SceneError(f"tracker {name!r} is not in diagnostics.trackers "
                         f"({', '.join(scene.diagnostics.trackers)}); add it with "
                         f"--set 'diagnostics.trackers=[...]'")
    if stat not in ("last", "mean"):
        raise SceneError(f"statistic {stat!r}: choose last or mean")


@register_observable("tracker", check=_check_tracker)
def tracker(ctx: RunContext, name: str, stat: str = "last") -> float:
    """The last or mean value of the run's scalar tracker ``name``."""
    values = ctx.trackers.get(name)
    if not values:
        raise ValueError(f"no values of tracker {name!r} (it runs only during a run)")
    vals = [float(v) for v in values]
    return vals[-1] if stat == "last" else sum(vals) / len(vals)
