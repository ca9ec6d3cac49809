"""A progress bar that says what the run is doing: the phase ("compiling", "first step",
"running"), the simulated seconds per wall second and the time left."""

from __future__ import annotations

import sys
import time

from pde.trackers.base import TrackerBase


def _duration(seconds: float) -> str:
    """``seconds`` as ``1h02m``, ``3m05s`` or ``12s``."""
    if seconds != seconds or seconds == float("inf"):
        return "?"
    s = int(round(seconds))
    if s >= 3600:
        return f"{s // 3600}h{s % 3600 // 60:02d}m"
    if s >= 60:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s}s"


def progress_line(phase: str, t: float, t_start: float, t_end: float, wall: float,
                  rate: float | None, final: bool = False) -> str:
    """One status line: phase, simulated time against t_end (s), percent, wall time,
    simulated s per wall s and the estimated time left (from ``rate``, sim s / wall s);
    ``final``: the rate over the whole run (compile included), no time left."""
    span = t_end - t_start
    frac = 0.0 if span <= 0 else min(1.0, max(0.0, (t - t_start) / span))
    width = 20
    filled = int(round(frac * width))
    bar = "#" * filled + "-" * (width - filled)
    text = f"{phase:10s} [{bar}] {100 * frac:5.1f}%  t = {t:.4g}/{t_end:.4g} s  " \
           f"wall {_duration(wall)}"
    if final:
        if rate is not None and rate > 0:
            text += f"  {rate:.3g} sim s/wall s overall"
    elif rate is not None and rate > 0:
        text += f"  {rate:.3g} sim s/wall s  ETA {_duration((t_end - t) / rate)}"
    return text


class RunProgress(TrackerBase):
    """Progress of a run on stderr, one line rewritten in place (a new line per update
    when stderr is not a terminal, so log files stay readable). It is initialised before
    py-pde compiles the stepper ("compiling"), handles the start state after it ("first
    step": the first steps also compile our kernels) and then shows the rate measured
    since the first step ended and the time left at that rate.

    Args:
        interrupts: py-pde interrupts (times in s of simulated time)
        stream: where to write (default: sys.stderr)
    """

    name = "run_progress"

    def __init__(self, interrupts, stream=None):
        super().__init__(interrupts=interrupts)
        self.stream = stream
        self.lines: list[str] = []

    def _show(self, text: str, final: bool = False) -> None:
        self.lines.append(text)
        out = self.stream if self.stream is not None else sys.stderr
        tty = getattr(out, "isatty", lambda: False)()
        end = "\n" if (final or not tty) else ""
        out.write(("\r" + text + "\x1b[K" if tty else text) + end)
        out.flush()

    def initialize(self, field, info=None) -> float:
        controller = {} if info is None else info.get("controller", {})
        self.t_start = float(controller.get("t_start", 0.0))
        self.t_end = float(controller.get("t_end", 0.0))
        self.wall0 = time.perf_counter()
        self.first: tuple[float, float] | None = None  # (t, wall) after the first step
        self.calls = 0
        self.t_last = self.t_start
        self._show(progress_line("compiling", self.t_start, self.t_start, self.t_end, 0.0, None))
        return super().initialize(field, info)

    def handle(self, field, t: float) -> None:
        now = time.perf_counter()
        self.calls += 1
        self.t_last = t
        wall = now - self.wall0
        if self.calls == 1:  # the start state: the stepper is compiled, stepping begins
            self._show(progress_line("first step", t, self.t_start, self.t_end, wall, None))
            return
        if self.first is None:
            self.first = (t, now)
            rate = None
        else:
            dt_wall = now - self.first[1]
            rate = (t - self.first[0]) / dt_wall if dt_wall > 0 else None
        self._show(progress_line("running", t, self.t_start, self.t_end, wall, rate))

    def finalize(self, info=None) -> None:
        wall = time.perf_counter() - self.wall0
        phase = "done" if self.t_last >= self.t_end - 1e-9 * max(1.0, abs(self.t_end)) \
            else "stopped"
        span = self.t_last - self.t_start
        self._show(progress_line(phase, self.t_last, self.t_start, self.t_end, wall,
                                 span / wall if wall > 0 else None, final=True), final=True)
        super().finalize(info)
