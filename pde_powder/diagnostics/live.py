"""What a run shows and decides while it goes: live lines (``--live``), a live plot
(``--live-plot``) and the wall-clock limit (``run.wall_limit``, ``--wall-limit``).

All three are py-pde trackers placed after the run's own trackers and its storage, at
the tracker interval, so they see the values just recorded and the state just stored.
"""

from __future__ import annotations

import math
import os
import sys
import time
from pathlib import Path

from pde.trackers.base import TrackerBase

#: trackers ``live = "all"`` leaves out: the guard is 1 while the run goes, and the
#: solver counts are on every line anyway
LIVE_QUIET = ("instability_guard", "solver_stats")
#: solver counts a live line shows (semi-implicit stepper), in this order
LIVE_COUNTS = ("steps", "rejected", "picard_total", "newton_steps", "gmres_total")


def _solver_info(info: dict) -> tuple[float, dict]:
    """(the last step in s, NaN if unknown; the semi-implicit stepper's counts, or py-pde's
    step count for its own steppers)."""
    solver = info.get("solver", {}) if info else {}
    semi = solver.get("semi_implicit", {}) or {}
    dt = semi.get("dt_last") or solver.get("dt")
    if not semi and solver.get("steps") is not None:  # py-pde's explicit steppers
        semi = {"steps": solver["steps"]}
    return (float(dt) if dt is not None else math.nan), semi


def _flat_values(trackers: dict, names) -> dict[str, float]:
    from pde_powder.io.tracker_records import SCALAR, flatten

    out = {}
    for name in names:
        tr = trackers.get(name)
        if tr is None or not tr.values:
            continue
        for col, value in flatten(tr.values[-1]).items():
            out[name if col == SCALAR else f"{name}.{col}"] = value
    return out


def live_line(t: float, dt: float, values: dict[str, float], counts: dict) -> str:
    """One live line: ``t=... s dt=... s name=value ... steps=... picard=... gmres=...``."""
    parts = [f"t={t:.6g} s", f"dt={dt:.3g} s"]
    parts += [f"{k}={v:.6g}" for k, v in values.items()]
    parts += [f"{k}={counts[k]}" for k in LIVE_COUNTS if k in counts]
    return "  ".join(parts)


class LiveTracker(TrackerBase):
    """Prints :func:`live_line` at each of its times (to ``stream``, default stderr), with
    the values of the trackers ``names`` (None: all of ``trackers``)."""

    name = "live"

    def __init__(self, trackers: dict, interrupts, names=None, stream=None):
        super().__init__(interrupts=interrupts)
        self.trackers = trackers
        self.names = list(trackers) if names is None else list(names)
        self.stream = stream
        self._info: dict = {}

    def initialize(self, field, info=None) -> float:
        self._info = info if info is not None else {}
        return super().initialize(field, info)

    def handle(self, field, t: float) -> None:
        dt, counts = _solver_info(self._info)
        line = live_line(t, dt, _flat_values(self.trackers, self.names), counts)
        print(line, file=self.stream or sys.stderr, flush=True)


class LivePlotTracker(TrackerBase):
    """Keeps a PNG of the series of the trackers ``names`` (None: all numeric ones) up to
    date while the run goes: redrawn at its times, at most every ``min_wall`` s of wall
    time and never more often than 20 times the last redraw's duration (a redraw takes
    0.5-2.5 s on the 2-core VM, so the plot costs at most 5 % of the run), and at the end
    of the run; each PNG is written to ``<path>.tmp.png`` and renamed over ``path``, so a
    viewer never sees a half-written one.

    py-pde's PlotTracker draws the state's fields, not tracker series, hence this one."""

    name = "live_plot"

    def __init__(self, trackers: dict, interrupts, path: str | Path, names=None,
                 min_wall: float = 5.0):
        super().__init__(interrupts=interrupts)
        self.trackers = trackers
        self.path = Path(path)
        self.names = names
        self.min_wall = float(min_wall)
        self._last = -math.inf
        self._cost = 0.0  # s, the last redraw
        self.redraws = 0

    def handle(self, field, t: float) -> None:
        if time.monotonic() - self._last >= max(self.min_wall, 20 * self._cost):
            self.draw()

    def finalize(self, info=None) -> None:
        super().finalize(info)
        self.draw()

    def draw(self) -> None:
        """Redraw the PNG now."""
        from pde_powder.viz.tracker_plot import plot_series

        series = {name: (tr.times, tr.values) for name, tr in self.trackers.items()
                  if self.names is None or name in self.names}
        tmp = self.path.with_name(f"{self.path.stem}.tmp{self.path.suffix or '.png'}")
        start = time.monotonic()
        if plot_series(series, tmp):
            os.replace(tmp, self.path)
            self.redraws += 1
        self._last = time.monotonic()
        self._cost = self._last - start


class WallClockLimit(TrackerBase):
    """Stops the run before ``limit`` s of wall time since ``started`` (time.monotonic()).

    At each of its times it estimates the wall time to the next one (the longest interval
    so far, times 1.5) and the time to finish the output, and stops the run (py-pde ends it
    cleanly after a tracker raises StopIteration) when these would pass the limit. The
    state of that time is kept in ``stopped_at`` (``{"t", "data"}``) for the output file."""

    name = "wall_limit"

    def __init__(self, interrupts, limit: float, started: float, finish_s: float = 1.0):
        super().__init__(interrupts=interrupts)
        self.limit = float(limit)
        self.started = float(started)
        self.finish_s = float(finish_s)
        self._last = None
        self._longest = 0.0
        self.stopped_at: dict | None = None
        self.message = ""

    def handle(self, field, t: float) -> None:
        now = time.monotonic()
        if self._last is not None:
            self._longest = max(self._longest, now - self._last)
        self._last = now
        used = now - self.started
        if used + 1.5 * self._longest + self.finish_s >= self.limit:
            self.stopped_at = {"t": float(t), "data": field.data.copy()}
            self.message = (f"wall-clock limit of {self.limit:g} s reached: stopped at "
                            f"t = {t:.6g} s after {used:.1f} s wall")
            raise StopIteration(self.message)


def live_trackers(sim, trackers: dict, interval: float):
    """The live trackers a :class:`~pde_powder.simulation.Simulation` asks for (its
    ``live``: None, ``"all"`` or tracker names; ``live_plot``: a PNG path or None;
    ``wall_limit``: s or None, counted from ``sim.created``), at the tracker interval.
    Returns (the trackers in order, the WallClockLimit or None)."""
    out = []
    live = getattr(sim, "live", None)
    if live:
        names = ([n for n in trackers if n not in LIVE_QUIET] if live == "all"
                 else list(live))
        missing = [n for n in names if n not in trackers]
        if missing:
            raise ValueError(f"--live: {', '.join(missing)} not among the run's trackers "
                             f"({', '.join(trackers)}; diagnostics.trackers, probes)")
        out.append(LiveTracker(trackers, sim.interrupts(interval, until_end=True), names))
    plot = getattr(sim, "live_plot", None)
    if plot:
        out.append(LivePlotTracker(trackers, sim.interrupts(interval, until_end=True), plot,
                                   None if live in (None, "all") else list(live)))
    wall = None
    limit = getattr(sim, "wall_limit", None)
    if limit:
        wall = WallClockLimit(sim.interrupts(interval, until_end=True), limit,
                              getattr(sim, "created", time.monotonic()))
        out.append(wall)
    return out, wall
