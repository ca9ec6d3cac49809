"""The run loop of a :class:`~pde_powder.simulation.Simulation`: trackers, storage,
py-pde's controller, Ctrl-C / SIGTERM, and the output file's closing record.
"""

from __future__ import annotations

import contextlib
import logging
import math
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numba
from pde import FieldCollection
from pde.solvers import Controller
from pde.solvers.base import ConvergenceError
from pde.trackers.interrupts import InterruptsBase
from threadpoolctl import threadpool_limits

from .diagnostics import RunProgress, SimulationUnstable, make_tracker
from .diagnostics.live import live_trackers
from .diagnostics.probes import probe_tracker
from .io import append_state, mark_output, open_output, stored_fields
from .io.tracker_records import TrackerRecorder, write_csv
from .io.xdmf import write_xdmf
from .scene import scene_to_toml
from .stepping import make_solver
from .stepping.semi_implicit import is_interrupt

INTERRUPTED_PYPDE = "User interrupted simulation"
STOP_INTERRUPTED = "interrupted (SIGINT / Ctrl-C)"
"""str: ``stop_reason`` of an interrupted run (also by SIGTERM, see terminate_as_interrupt)"""

COUNT_KEYS = ("steps", "rejected", "accepted_unconverged", "picard_total", "newton_steps",
              "gmres_total", "dt_next")
"""tuple: counts of the semi-implicit stepper (``solver.info["semi_implicit"]``) copied
into each segment record of the output file and into the run's info"""


@contextlib.contextmanager
def terminate_as_interrupt():
    """While inside, SIGTERM stops the run as Ctrl-C does (the last accepted step kept).

    ``kill PID`` (SIGTERM) is how batch systems and scripts stop a job, and a command
    started in the background by a non-interactive shell ignores SIGINT (POSIX), so
    ``kill -INT`` cannot stop it. Only the main thread can set handlers, and a handler
    the caller installed is left alone; the previous handler comes back on exit."""
    if threading.current_thread() is not threading.main_thread() or (
            signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL):
        yield
        return

    def handler(signum, frame):
        raise KeyboardInterrupt(f"signal {signum} (SIGTERM)")

    signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


class _NoTrackerTimeWarning(logging.Filter):
    """Drops py-pde's "Spent more time on handling trackers" warning: our trackers (the
    guard, storage, diagnostics) are part of the run by design, and on small grids they
    outweigh the steps without anything being wrong."""

    def filter(self, record: logging.LogRecord) -> bool:
        return not str(record.msg).startswith("Spent more time on handling trackers")


@contextlib.contextmanager
def quiet_tracker_time_warning():
    """While inside, py-pde's controller logs no tracker-time warning (only that one)."""
    logger = logging.getLogger("pde.solvers.controller")
    filt = _NoTrackerTimeWarning()
    logger.addFilter(filt)
    try:
        yield
    finally:
        logger.removeFilter(filt)


class RunInterrupted(KeyboardInterrupt):
    """A run stopped by Ctrl-C / SIGINT / SIGTERM after its output file was closed and
    marked; ``output`` is its path (None without a file)."""

    def __init__(self, message: str, output: Path | None = None):
        super().__init__(message)
        self.output = output


class WallLimitReached(RunInterrupted):
    """A run stopped at its wall-clock limit (``run.wall_limit``), its output file closed,
    marked and resumable; ``output`` is its path (None without a file)."""

    exit_code = 4  # of pde-powder run


class RunTimes(InterruptsBase):
    """Tracker times ``k * every`` (s) from ``k = k_first`` on, below ``t_end``, and then
    ``t_end`` itself: the state at the end of the run is stored and checked also when
    ``t_end`` is not a multiple of ``every``.

    ``switches`` ((phase, interval) pairs in s, see :meth:`Simulation.breakpoints`) and
    ``before`` (s): a time that falls on a square-wave wall switch becomes ``before`` s
    earlier, so the state there is the one just before the switch, computed with the
    walls before it (at the switch itself the walls take the mean of the two sides, see
    :mod:`pde_powder.physics.waveforms`); a switch at ``t_end`` gives both times. Times
    at or before ``t_after`` (s) are skipped.
    """

    def __init__(self, every: float, k_first: int, t_end: float, switches=(),
                 before: float = 0.0, t_after: float = -math.inf):
        self.dt = float(every)
        self.k_first = int(k_first)
        self.t_end = float(t_end)
        # a grid time within round-off of t_end is t_end (stored once)
        self.k_last = math.ceil((self.t_end - 1e-9 * max(self.dt, abs(self.t_end))) / self.dt)
        self.switches = tuple(switches) if before > 0 else ()
        self.before = float(before)
        self.t_after = float(t_after)
        self._times = iter(())
        self._next = math.inf

    def __repr__(self):
        return f"RunTimes(every={self.dt:g}, k_first={self.k_first}, t_end={self.t_end:g})"

    def grid_time(self, k: int) -> float:
        """The ``k``-th time (s) before the switch rule: ``k * every``, then ``t_end``,
        then inf."""
        if k > self.k_last:
            return math.inf
        return self.t_end if k == self.k_last else k * self.dt

    def at_switch(self, t: float) -> bool:
        """Whether ``t`` (s) is a wall switch (t = 0 is not: nothing has happened yet)."""
        tol = 1e-9 * max(self.dt, abs(t))
        return t > tol and any(abs(t - (phase + round((t - phase) / interval) * interval)) < tol
                               for phase, interval in self.switches)

    def _generate(self):
        k = self.k_first
        while True:
            t = self.grid_time(k)
            if t == math.inf:
                return
            if self.at_switch(t):
                if t - self.before > self.t_after:
                    yield t - self.before
                if k == self.k_last:
                    yield t
            elif t > self.t_after:
                yield t
            k += 1

    def _advance(self) -> float:
        self._next = next(self._times, math.inf)
        return self._next

    def initialize(self, t: float) -> float:
        self._times = self._generate()
        return self._advance()

    def next(self, t: float) -> float:
        while self._advance() <= t:
            pass
        return self._next


@dataclass
class RunResult:
    """What a finished run returns.

    Attributes:
        state: final FieldCollection [eps, v]
        trackers: name -> tracker (with ``.times`` and ``.values``)
        dt: the (initial) time step in s
        limits: stability limits (s) of the initial state
        wall_time: s spent in the solver loop (including py-pde's stepper compile)
        info: py-pde controller diagnostics
        output: path of the HDF5 file, or None
    """

    state: FieldCollection
    trackers: dict[str, Any]
    dt: float
    limits: dict[str, float]
    wall_time: float
    info: dict[str, Any] = field(default_factory=dict)
    output: Path | None = None


def _solver(sim, adaptive_semi: bool, solver_options: dict | None):
    run = sim.scene.run
    return make_solver(sim.stepper, sim.pde, backend=run.backend,
                       adaptive=run.adaptive, tolerance=run.tolerance,
                       picard_tol=run.picard_tol, picard_max=run.picard_max,
                       linear_rtol=run.linear_rtol,
                       implicit_pressure=run.pressure == "implicit",
                       pressure_theta=run.pressure_theta,
                       preconditioner=run.preconditioner, nonlinear=run.nonlinear,
                       cfl=run.cfl,
                       v_ref=sim.scene.reference_speed,
                       dt_max=run.dt_max if run.dt_max is not None else run.save_every,
                       dt_min=run.dt_min, breakpoints=sim.breakpoints(),
                       **({"dt_resume": sim._resume_dt()} if adaptive_semi else {}),
                       **(solver_options or {}))


def run_simulation(sim, extra_trackers=(), solver_options: dict | None = None) -> RunResult:
    """Run ``sim`` (a :class:`~pde_powder.simulation.Simulation`) to ``run.t_end``; see
    :meth:`Simulation.run`."""
    scene, run = sim.scene, sim.scene.run
    interval = sim.tracker_interval()
    trackers = {name: make_tracker(name, sim.pde, sim.interrupts(interval, until_end=True))
                for name in scene.diagnostics.trackers}
    if scene.diagnostics.probes:
        trackers["probes"] = probe_tracker(sim, sim.interrupts(interval, until_end=True))
    guard = trackers.get("instability_guard")
    ordered = ([guard] if guard else []) + [t for n, t in trackers.items()
                                             if n != "instability_guard"]
    storage = None
    resumed = sim.resumed_from is not None
    if sim.output is not None:
        storage = open_output(sim.output, scene_to_toml(scene), fields=sim.fields,
                              planes=sim.planes, append=resumed)
        # tracker records and XDMF views go into the storage's own kill-safe changes
        storage.hooks.insert(0, TrackerRecorder(trackers, sim.output, sim.t_start, resumed))
        ordered.append(storage.tracker(sim.store_times(),
                                       transformation=stored_transformation(sim)))
    live, wall_limit = live_trackers(sim, trackers, interval)
    ordered.extend(live)
    ordered.extend(extra_trackers)
    adaptive_semi = run.adaptive and sim.stepper.name == "semi-implicit"
    if sim.progress:
        # adaptive steps land on every tracker time: a finer progress bar would cap them
        ordered.append(RunProgress(sim.interrupts(
            interval if adaptive_semi else max(run.t_end / 200, interval), until_end=True)))

    solver = _solver(sim, adaptive_semi, solver_options)
    controller = Controller(solver, t_range=(sim.t_start, run.t_end), tracker=ordered)
    state = sim.state0.copy()
    threads_before = numba.get_num_threads()
    numba.set_num_threads(sim.threads)
    t0 = time.perf_counter()
    solver_failure = None
    interrupted = False
    final = None
    try:
        dt_first = sim.dt
        if adaptive_semi:
            # py-pde fires trackers within half of this first step of their times; the
            # controller lands on them exactly and grows the step from here. The walls
            # start impulsively: a first step of a hundredth of the acoustic limit lets
            # the first Picard iterations converge (larger ones fail and are halved)
            dt_first = min(sim.dt, 1e-3 * interval, 1e-2 * sim.limits["acoustic"])
        # BLAS threads (scipy's GMRES, Anderson's least squares) and numba's OpenMP
        # workers would share the cores: on 2 cores with 2 numba threads the 2 mm paper
        # box ran 6x slower than with single-threaded BLAS (docs/benchmarks.md)
        with threadpool_limits(limits=1, user_api="blas"), terminate_as_interrupt(), \
                quiet_tracker_time_warning():
            final = controller.run(state, dt=dt_first)
    except ConvergenceError as exc:
        # the semi-implicit stepper gave up (Picard/GMRES/step control): an unstable run
        solver_failure = f"the stepper failed to converge: {exc}"
    except SystemError as exc:
        if not is_interrupt(exc):
            raise
        interrupted = True
    except KeyboardInterrupt:
        interrupted = True
    finally:
        wall = time.perf_counter() - t0
        numba.set_num_threads(threads_before)
        failure = (guard.failure if guard is not None else None) or solver_failure
        # py-pde ends its loop itself on an interrupt between steps
        interrupted = interrupted or controller.info.get("stop_reason") == INTERRUPTED_PYPDE
        stopped = wall_limit.stopped_at if wall_limit is not None else None
        _snap_to_t_end(controller, run.t_end, sim.dt)
        if storage is not None:
            finish_output(sim, storage, controller, failure, wall, interrupted or bool(stopped),
                          stopped=stopped)
    if stopped and not interrupted and not failure:
        where = (f"; output kept in {sim.output}, continue it with resume=True "
                 f"(pde-powder run SCENE --out {sim.output} --resume)" if sim.output else "")
        raise WallLimitReached(f"{wall_limit.message}{where}", sim.output)
    if interrupted:
        where = (f"; output so far kept in {sim.output}, continue it with resume=True "
                 f"(pde-powder run SCENE --out {sim.output} --resume)" if sim.output else "")
        raise RunInterrupted(f"run interrupted after {wall:.1f} s wall{where}", sim.output)
    info = controller.diagnostics
    counts = getattr(controller.solver, "info", {}).get("semi_implicit", {})
    info["counts"] = {k: counts[k] for k in COUNT_KEYS if k in counts}
    result = RunResult(state=final if final is not None else state, trackers=trackers,
                       dt=sim.dt, limits=sim.limits, wall_time=wall, info=info,
                       output=sim.output)
    if failure:
        where = f"; output so far kept in {sim.output}" if sim.output else ""
        raise SimulationUnstable(failure + where)
    return result


def _snap_to_t_end(controller, t_end: float, dt: float) -> None:
    """A run that reached its end reports ``t_end`` itself: the steps' sum differs from it
    by round-off only (py-pde stops within 1e-6 steps of it)."""
    info = controller.info
    t_final = info.get("t_final")
    if (info.get("successful") and t_final is not None
            and abs(t_final - t_end) <= 1e-6 * dt + 1e-12 * abs(t_end)):
        info["t_final"] = t_end


def stored_transformation(sim):
    """The py-pde storage transformation of what the file stores (None: the state)."""
    return stored_fields(sim.fields) if sim.planes is None else sim.planes.transformation


def finish_output(sim, storage, controller, failure, wall, interrupted=False,
                  stopped=None) -> None:
    """Close the output file of a run and record how it ended (segments, stop reason,
    counts; see :func:`pde_powder.io.mark_output`), after storing the last accepted
    state of an interrupted adaptive semi-implicit run, or ``stopped`` (``{"t", "data"}``,
    the state where the wall-clock limit stopped the run); then rewrite the XDMF sidecar
    and the tracker CSV."""
    info = controller.info
    before = sim.resumed_from.segments if sim.resumed_from is not None else []
    n = len(storage)
    t_stored = float(storage.times[n - 1]) if n else None
    # t_end: how far the run computed (unknown after an interrupt inside py-pde's own
    # steppers); t_stored: the last stored state, where a resumed run starts
    t_end = None if interrupted else info.get("t_final")
    # the adaptive semi-implicit stepper hands over its last accepted state on an
    # interrupt (Ctrl-C): it is stored too, so a resume loses none of the piece's work
    solver_info = getattr(controller.solver, "info", {})
    last = solver_info.get("interrupted_at") if interrupted else None
    last = stopped if stopped is not None else last
    keep_last = (last is not None and failure is None
                 and (t_stored is None or last["t"] > t_stored + 1e-12 * max(1.0, last["t"])))
    if keep_last:
        t_end = t_stored = last["t"]
    segment = {"t_start": sim.t_start, "t_end": t_end, "t_stored": t_stored,
               "wall_time_s": wall}
    counts = solver_info.get("semi_implicit", {})
    segment.update({k: counts[k] for k in COUNT_KEYS if k in counts})
    if counts:  # the semi-implicit stepper: which nonlinear solver this piece used
        segment["nonlinear"] = sim.scene.run.nonlinear
    meta = {
        "segments": [*before, segment],
        "stop_reason": failure or (STOP_INTERRUPTED if interrupted and stopped is None
                                   else info.get("stop_reason", "unknown")),
        "successful": failure is None and not interrupted and bool(info.get("successful", False)),
        # one time for "how far": the segment's end when known, else the last stored state
        "t_final": t_end if t_end is not None else t_stored,
        "dt": sim.dt,
        "stepper": sim.stepper.name,
        "wall_time_s": wall,
    }
    # the whole file's counts (all segments), next to its stop reason
    totals = {}
    for seg in meta["segments"]:
        for key in COUNT_KEYS:
            if key != "dt_next" and key in seg:
                totals[key] = totals.get(key, 0) + seg[key]
    if totals:
        meta["counts"] = totals
    # py-pde writes the file's info attributes (scene, layout, fields) when writing ends,
    # which an exception through its loop skips
    storage.end_writing()
    storage.close()
    if keep_last:
        state = sim.state0.copy()
        state.data[...] = last["data"]
        transform = stored_transformation(sim)
        stored = state if transform is None else transform(state, last["t"])
        append_state(sim.output, stored.data, last["t"])
    mark_output(sim.output, meta)
    write_xdmf(sim.output)
    write_csv(sim.output)
