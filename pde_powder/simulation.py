"""Scene -> grid, state, PDE, stepper, trackers, storage -> run.

Keeps apart what is solved (the scene's PDE), how it is stepped (the stepper
and its step), when things happen (tracker intervals) and what is recorded
(trackers and storage). Everything that can be checked is checked before any
kernel is compiled.
"""

from __future__ import annotations

import contextlib
import json
import math
import signal
import threading
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numba
import numpy as np
from pde import FieldCollection
from pde.solvers.base import ConvergenceError
from pde.solvers import Controller
from pde.trackers import ProgressTracker
from pde.trackers.interrupts import ConstantInterrupts
from threadpoolctl import threadpool_limits

from .diagnostics import TRACKERS, InstabilityGuard, SimulationUnstable, make_tracker
from .io import (OutputLayoutError, append_state, mark_output, open_output, plane_output,
                 read_resume_point, stored_fields)
from .model import PowderFlowPDE, initial_state, make_grid
from .scene import Scene, SceneError, plane_cells, scene_to_dict, scene_to_toml
from .scene.toml_io import scene_from_toml
from .stepping import choose_dt, make_solver, resolve_stepper
from .stepping.semi_implicit import is_interrupt


PARALLEL_MIN_CELLS = 20_000
"""int: grids with fewer cells run the kernel on one thread"""

MAX_STEPS = 1e9
"""float: a fixed run.dt that needs more steps than this to reach run.t_end is refused
(at a microsecond per step that is a quarter of an hour; such a run looks hung)"""


INTERRUPTED_PYPDE = "User interrupted simulation"
STOP_INTERRUPTED = "interrupted (SIGINT / Ctrl-C)"
"""str: ``stop_reason`` of an interrupted run (also by SIGTERM, see terminate_as_interrupt)"""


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


class RunInterrupted(KeyboardInterrupt):
    """A run stopped by Ctrl-C / SIGINT / SIGTERM after its output file was closed and
    marked."""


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


class Simulation:
    """A scene made runnable.

    Args:
        scene: a validated :class:`~pde_powder.scene.Scene`
        output: HDF5 path for stored states (None: store nothing)
        progress: show a progress bar (default: ``scene.diagnostics.progress``)
        rate: ``"numba"`` or ``"numpy"`` implementation of the rate (numpy: the
            twin, for tests only)
        resume: continue the run stored in ``output`` from its last state (at time
            ``t_start``) to ``run.t_end``, appending to the file; the file must hold full
            states of eps and v, written by the same scene (only the keys of
            :attr:`RESUME_MAY_CHANGE` may differ)
    """

    #: scene keys a resumed run may change: none changes the equations or the tolerances
    #: they are solved to (run.nonlinear and run.preconditioner only change how a step's
    #: systems are solved, so a long run can continue with a faster solver)
    RESUME_MAY_CHANGE = ("run.t_end", "diagnostics.progress", "description", "run.nonlinear",
                         "run.preconditioner")

    def __init__(self, scene: Scene, output: str | Path | None = None, *,
                 progress: bool | None = None, rate: str = "numba", resume: bool = False):
        self.scene = scene
        run = scene.run
        try:
            self.stepper = resolve_stepper(run.stepper, run.adaptive)
            for name in scene.diagnostics.trackers:
                if name not in TRACKERS:
                    raise ValueError(
                        f"diagnostics.trackers: {name!r} is not a registered tracker; "
                        f"choose from {sorted(TRACKERS)}")
            model = scene.model
            if self.stepper.name == "semi-implicit" and (not model.inertia
                                                         or model.incompressible):
                raise ValueError(
                    "run.stepper = 'semi-implicit' supports only model.inertia = true and "
                    "model.incompressible = false (its explicit part is the full kernel); "
                    "use an explicit stepper (euler, runge-kutta, adams-bashforth)")
            if not model.specialise and (not model.inertia or model.incompressible):
                raise ValueError(
                    "model.specialise = false needs model.inertia = true and "
                    "model.incompressible = false (the full kernel has all terms)")
            self.grid = make_grid(scene)
            self.pde = PowderFlowPDE.from_scene(scene, rate=rate)
            self.state0 = initial_state(scene, self.grid)
        except ValueError as err:
            raise SceneError(str(err)) from err
        # diagnostics.fields = [] asks for no output: no file is written at all
        self.fields = scene.diagnostics.fields
        self.output = Path(output) if output is not None and self.fields else None
        self.t_start = 0.0  # s
        self.resumed_from = None
        if resume:
            self._resume_from_output()
        self._check_initial_state()
        # diagnostics.planes: only these 2D slices of the fields are stored
        self.planes = None
        if scene.diagnostics.planes:
            self.planes = plane_output(self.grid, plane_cells(scene), self.fields,
                                       at=[p.at for p in scene.diagnostics.planes])
        self.progress = scene.diagnostics.progress if progress is None else progress
        self.limits = self.initial_limits()
        self.dt = self._choose_dt()
        self._warn_if_above_limit()
        # a parallel region costs more than it saves on small grids (and threads
        # spinning on a shared machine slow everyone down)
        n_cells = int(np.prod(self.grid.shape))
        self.threads = 1 if n_cells < PARALLEL_MIN_CELLS else numba.config.NUMBA_NUM_THREADS

    # ------------------------------------------------------------------
    def _resume_from_output(self) -> None:
        """Replace the initial state with the output file's last state (checked first)."""
        if self.output is None:
            raise SceneError("resume: needs an output file to continue (and "
                             "diagnostics.fields = ['eps', 'v'])")
        try:
            point = read_resume_point(self.output)
        except OutputLayoutError as err:
            raise SceneError(f"resume: {err}") from err
        differ = _scene_differences(scene_from_toml(point.scene_toml), self.scene,
                                    ignore=self.RESUME_MAY_CHANGE)
        if differ:
            raise SceneError(
                f"resume: {self.output} was written by a different scene ({', '.join(differ)} "
                f"differ); only {', '.join(self.RESUME_MAY_CHANGE)} may change")
        t_end = self.scene.run.t_end
        if not point.t < t_end * (1 - 1e-12):
            raise SceneError(f"resume: {self.output} already reaches t = {point.t:.6g} s; "
                             f"run.t_end = {t_end:.6g} s must be later")
        self.state0.data[...] = point.data
        self.t_start = point.t
        self.resumed_from = point

    def _check_initial_state(self) -> None:
        eps = self.state0.data[0]
        eps_max = getattr(self.scene.material, "eps_max", math.inf)
        if not (np.all(np.isfinite(self.state0.data)) and np.all(eps > 0)
                and np.all(eps < eps_max)):
            raise SceneError(
                f"{'resumed' if self.resumed_from else 'initial'} state: eps in [{eps.min():.4g}, {eps.max():.4g}] is outside the "
                f"allowed range (0, eps_max={eps_max:g})")

    def initial_limits(self) -> dict[str, float]:
        """Stability limits (s) at t = 0, with the walls' reference speed as |v|."""
        probe = self.state0.copy()
        limits = self.pde.stability_limits(probe)
        v_ref = self.scene.reference_speed
        if v_ref > 0:
            active = [n > 1 for n in self.grid.shape]
            rate = sum(v_ref / d for d, a in zip(self.grid.discretization, active) if a)
            if rate > 0:
                limits["advective"] = min(limits["advective"], 1.0 / rate)
                limits["acoustic"] = 1.0 / (1.0 / limits["acoustic"] + rate)
        return limits

    @property
    def implicit_pressure(self) -> bool:
        """Whether the stepper treats the pressure implicitly (no acoustic step limit)."""
        return self.stepper.name == "semi-implicit" and self.scene.run.pressure == "implicit"

    def _choose_dt(self) -> float:
        """Fixed step, or the first step of an adaptive run (s)."""
        run = self.scene.run
        if run.dt is not None:
            steps = run.t_end / run.dt
            if not run.adaptive and steps > MAX_STEPS:
                raise SceneError(
                    f"run.dt = {run.dt!r} s needs {steps:.3g} steps to reach run.t_end = "
                    f"{run.t_end!r} s (more than {MAX_STEPS:.0e}): increase run.dt or "
                    "reduce run.t_end")
            return float(run.dt)
        limits = dict(self.limits)
        if self.implicit_pressure and not run.adaptive:
            limits["acoustic"] = math.inf
        try:
            dt = choose_dt(limits, self.stepper, run.cfl, sync_interval=run.save_every)
        except ValueError:
            # e.g. grid.cells = [1, 1, 1] at rest: no axis with two cells, nothing limits dt
            lim = ", ".join(f"{k} {v:.3g} s" for k, v in self.limits.items())
            raise SceneError(
                f"no finite automatic time step for grid.cells = {list(self.grid.shape)} "
                f"(stability limits: {lim}); set run.dt (s) or use more cells") from None
        return min(dt, run.dt_max) if run.dt_max is not None else dt

    def breakpoints(self) -> tuple[tuple[float, float], ...]:
        """(phase, interval) in s of the square-wave wall switches: adaptive steps land on
        them and keep no error history across them."""
        points = set()
        for _, wall in self.scene.walls.items():
            if wall.moving and wall.waveform == "square":
                points.add((float(wall.phase or 0.0), float(wall.period) / 2.0))
        return tuple(sorted(points))

    def _resume_dt(self) -> float | None:
        """The first step (s) of an adaptive semi-implicit run resumed between wall switches:
        the step its last piece proposed (segment ``dt_next``), capped by run.dt_max. ``None``
        for a fresh run, a resume on a wall switch (the walls restart impulsively, so the
        step restarts small) or a file written before segments recorded it."""
        if self.resumed_from is None or not self.resumed_from.segments:
            return None
        dt_next = self.resumed_from.segments[-1].get("dt_next")
        if dt_next is None or not math.isfinite(dt_next) or dt_next <= 0:
            return None
        t = self.t_start
        for phase, interval in self.breakpoints():
            if abs(t - (phase + round((t - phase) / interval) * interval)) < 1e-12 * max(1.0, t):
                return None
        run = self.scene.run
        return min(float(dt_next), run.dt_max if run.dt_max is not None else run.save_every)

    def _warn_if_above_limit(self) -> None:
        """Warn when a fixed run.dt exceeds an explicit stepper's stability limit: the guard
        stops a blow-up, but a run of only a few such steps can end with a finite,
        valid-looking and wrong state (e.g. run.dt = run.t_end). Not for the semi-implicit
        stepper, which is meant to step beyond these limits (and does so accurately in the
        verification tests)."""
        run = self.scene.run
        if run.dt is None or run.adaptive or not math.isfinite(self.stepper.real_stability):
            return
        try:
            dt_stable = choose_dt(self.limits, self.stepper, 1.0)
        except ValueError:  # no finite limit: nothing to compare with
            return
        if self.dt > dt_stable:
            lim = ", ".join(f"{k} {v:.3g} s" for k, v in self.limits.items())
            warnings.warn(
                f"run.dt = {self.dt!r} s is {self.dt / dt_stable:.3g} times the stability limit "
                f"{dt_stable:.3g} s of run.stepper = {self.stepper.name!r} (limits: {lim}); "
                "expect a blow-up, or an inaccurate state if the run has few steps",
                RuntimeWarning, stacklevel=3)

    def tracker_interval(self) -> float:
        """Interval (s) of diagnostics: divides run.save_every so that the guard runs
        before every stored state."""
        save = self.scene.run.save_every
        every = self.scene.diagnostics.every or save / 10
        return save / max(1, math.ceil(save / every - 1e-9))

    def interrupts(self, every: float, after_start: bool = False) -> ConstantInterrupts:
        """Tracker times every ``every`` s on the grid ``k * every`` of the whole run (s),
        from ``t_start`` on (``after_start``: the first after it). A run resumed from an
        interrupted piece (which keeps its state at the interrupt, off that grid) thus
        stores, tracks and lands its steps where the unbroken run does; pass it as the
        ``interrupts`` of an extra tracker for the same."""
        k = (math.floor(self.t_start / every + 1e-9) + 1 if after_start
             else math.ceil(self.t_start / every - 1e-9))
        return ConstantInterrupts(every, t_start=k * every)

    # ------------------------------------------------------------------
    def run(self, extra_trackers=(), solver_options: dict | None = None) -> RunResult:
        """Run to ``run.t_end``; raises SimulationUnstable (output kept) on blow-up.

        Args:
            extra_trackers: further py-pde trackers (e.g. ``MemoryStorage().tracker(dt)``)
            solver_options: expert keyword arguments of the semi-implicit stepper that the
                scene does not carry (e.g. ``gmres_restart``, ``extrapolate``, ``anderson``;
                see :class:`~pde_powder.stepping.semi_implicit.SemiImplicitSolver`);
                ignored by py-pde's steppers
        """
        scene, run = self.scene, self.scene.run
        interval = self.tracker_interval()
        trackers = {name: make_tracker(name, self.pde, self.interrupts(interval))
                    for name in scene.diagnostics.trackers}
        guard = trackers.get("instability_guard")
        ordered = ([guard] if guard else []) + [t for n, t in trackers.items()
                                                 if n != "instability_guard"]
        storage = None
        resumed = self.resumed_from is not None
        if self.output is not None:
            storage = open_output(self.output, scene_to_toml(scene), fields=self.fields,
                                  planes=self.planes, append=resumed)
            transformation = self._stored_transformation()
            # a resumed run does not store its first state again (the file has it)
            every = self.interrupts(run.save_every, after_start=resumed)
            ordered.append(storage.tracker(every, transformation=transformation))
        ordered.extend(extra_trackers)
        adaptive_semi = run.adaptive and self.stepper.name == "semi-implicit"
        if self.progress:
            # adaptive steps land on every tracker time: a finer progress bar would cap them
            ordered.append(ProgressTracker(interrupts=self.interrupts(
                interval if adaptive_semi else max(run.t_end / 200, interval))))

        solver = make_solver(self.stepper, self.pde, backend=run.backend,
                             adaptive=run.adaptive, tolerance=run.tolerance,
                             picard_tol=run.picard_tol, picard_max=run.picard_max,
                             linear_rtol=run.linear_rtol,
                             implicit_pressure=run.pressure == "implicit",
                             pressure_theta=run.pressure_theta,
                             preconditioner=run.preconditioner, nonlinear=run.nonlinear,
                             cfl=run.cfl,
                             v_ref=self.scene.reference_speed,
                             dt_max=run.dt_max if run.dt_max is not None else run.save_every,
                             dt_min=run.dt_min, breakpoints=self.breakpoints(),
                             **({"dt_resume": self._resume_dt()} if adaptive_semi else {}),
                             **(solver_options or {}))
        controller = Controller(solver, t_range=(self.t_start, run.t_end), tracker=ordered)
        state = self.state0.copy()
        threads_before = numba.get_num_threads()
        numba.set_num_threads(self.threads)
        t0 = time.perf_counter()
        solver_failure = None
        interrupted = False
        final = None
        try:
            dt_first = self.dt
            if adaptive_semi:
                # py-pde fires trackers within half of this first step of their times; the
                # controller lands on them exactly and grows the step from here. The walls
                # start impulsively: a first step of a hundredth of the acoustic limit lets
                # the first Picard iterations converge (larger ones fail and are halved)
                dt_first = min(self.dt, 1e-3 * interval, 1e-2 * self.limits["acoustic"])
            # BLAS threads (scipy's GMRES, Anderson's least squares) and numba's OpenMP
            # workers would share the cores: on 2 cores with 2 numba threads the 2 mm paper
            # box ran 6x slower than with single-threaded BLAS (docs/benchmarks.md)
            with threadpool_limits(limits=1, user_api="blas"), terminate_as_interrupt():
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
            if storage is not None:
                self._finish_output(storage, controller, failure, wall, interrupted)
        if interrupted:
            where = (f"; output so far kept in {self.output}, continue it with resume"
                     if self.output else "")
            raise RunInterrupted(f"run interrupted after {wall:.1f} s wall{where}")
        result = RunResult(state=final if final is not None else state, trackers=trackers,
                           dt=self.dt, limits=self.limits, wall_time=wall,
                           info=controller.diagnostics, output=self.output)
        if failure:
            where = f"; output so far kept in {self.output}" if self.output else ""
            raise SimulationUnstable(failure + where)
        return result

    def explain(self) -> str:
        """What this run computes and why: the terms of the compiled rate, the boundary
        operators, the stepper, the trackers and the output (nothing is compiled)."""
        scene, run = self.scene, self.scene.run
        terms, why = self.pde.rate_terms(self.grid)
        lines = [f"scene {scene.name}: grid {self.grid.shape}, {self.grid.num_cells} cells, "
                 f"threads {self.threads}"]
        if scene.model.specialise:
            lines.append(f"rate: specialised variant {terms.key} "
                         f"({'all terms' if terms.is_full() else 'reduced'}; compiled once, "
                         "then loaded from the disk cache)")
        else:
            lines.append("rate: full fused kernel (model.specialise = false)")
        for name, reason in why.items():
            lines.append(f"  {name:13s} {reason}")
        lines.append("boundary operators:")
        for side in ("x_lo", "x_hi", "y_lo", "y_hi", "z_lo", "z_hi"):
            wall = scene.walls[side]
            detail = ""
            if wall.moving:
                detail = (f": speed {wall.speed:g} m/s along {wall.direction}, "
                          f"{wall.waveform} waveform" + (f", period {wall.period:g} s"
                                                         if wall.period else ""))
            axis = "xyz"[("x_lo", "x_hi", "y_lo", "y_hi", "z_lo", "z_hi").index(side) // 2]
            skipped = not terms.axes["xyz".index(axis)]
            lines.append(f"  {side:5s} {wall.kind}{detail}"
                         + ("  (not applied: no face loop along this axis)" if skipped else ""))
        lines.append(f"stepper: {self.stepper.name}, dt {self.dt:.4g} s, t_end {run.t_end:g} s "
                     f"(~{math.ceil(run.t_end / self.dt)} steps), backend {run.backend}")
        if self.stepper.name == "semi-implicit":
            lines.append("  its explicit part and mass update evaluate the full fused kernel "
                         "(all terms), not the variant above")
        interval = self.tracker_interval()
        if scene.diagnostics.trackers:
            lines.append(f"trackers (every {interval:.4g} s): "
                         + ", ".join(scene.diagnostics.trackers))
        else:
            lines.append("trackers: none")
        lines.extend(self.explain_output())
        return "\n".join(lines)

    def explain_output(self) -> list[str]:
        """Lines of :meth:`explain` on what is stored: file, fields, planes, interval."""
        run = self.scene.run
        if self.output is None:
            why_none = ("diagnostics.fields = []" if not self.fields else "no output file asked")
            return [f"output: none ({why_none})"]
        n_cells = int(np.prod(self.grid.shape))
        full = sum(1 if f == "eps" else 3 for f in self.fields) * n_cells
        n_saves = math.floor(run.t_end / run.save_every + 1e-9) + 1
        lines = [f"output: {self.output}, fields {', '.join(self.fields)}, every "
                 f"{run.save_every:.4g} s (about {n_saves} stored times)"]
        if self.planes is None:
            lines.append(f"  stored: the full 3D fields on the {self.grid.shape} grid "
                         f"({full} values per stored time; diagnostics.planes stores 2D "
                         "slices only)")
            return lines
        info = self.planes.info
        size = len(self.planes.labels) * int(np.prod(self.planes.grid.shape))
        axes = "-".join(info["plane_grid_axes"])
        lines.append(f"  stored: {len(info['planes'])} plane(s) normal to {info['plane_axis']} "
                     f"(diagnostics.planes), each on the {axes} grid {self.planes.grid.shape}: "
                     f"{size} values per stored time instead of {full} for the 3D fields")
        for p in info["planes"]:
            asked = (f"asked at {p['at_m']:g} m" if p["at_m"] is not None
                     else "asked by index")
            lines.append(f"  plane {p['axis']} index {p['index']}: {p['axis']} = "
                         f"{p['coordinate_m']:.6g} m (cell centre; {asked}), "
                         f"{', '.join(p['labels'])}")
        return lines

    def _stored_transformation(self):
        """The py-pde storage transformation of what the file stores (None: the state)."""
        return (stored_fields(self.fields) if self.planes is None
                else self.planes.transformation)

    def _finish_output(self, storage, controller, failure, wall, interrupted=False) -> None:
        info = controller.info
        before = self.resumed_from.segments if self.resumed_from is not None else []
        n = len(storage)
        t_stored = float(storage.times[n - 1]) if n else None
        # t_end: how far the run computed (unknown after an interrupt inside py-pde's own
        # steppers); t_stored: the last stored state, where a resumed run starts
        t_end = None if interrupted else info.get("t_final")
        # the adaptive semi-implicit stepper hands over its last accepted state on an
        # interrupt (Ctrl-C): it is stored too, so a resume loses none of the piece's work
        last = getattr(controller.solver, "info", {}).get("interrupted_at") if interrupted else None
        keep_last = (last is not None and failure is None
                     and (t_stored is None or last["t"] > t_stored + 1e-12 * max(1.0, last["t"])))
        if keep_last:
            t_end = t_stored = last["t"]
        segment = {"t_start": self.t_start, "t_end": t_end, "t_stored": t_stored,
                   "wall_time_s": wall}
        counts = getattr(controller.solver, "info", {}).get("semi_implicit", {})
        segment.update({k: counts[k] for k in ("steps", "rejected", "picard_total",
                                               "newton_steps", "gmres_total", "dt_next")
                        if k in counts})
        if counts:  # the semi-implicit stepper: which nonlinear solver this piece used
            segment["nonlinear"] = self.scene.run.nonlinear
        meta = {
            "segments": [*before, segment],
            "stop_reason": failure or (STOP_INTERRUPTED if interrupted
                                       else info.get("stop_reason", "unknown")),
            "successful": failure is None and not interrupted and bool(info.get("successful", False)),
            "t_final": info.get("t_final"),
            "dt": self.dt,
            "stepper": self.stepper.name,
            "wall_time_s": wall,
        }
        # py-pde writes the file's info attributes (scene, layout, fields) when writing ends,
        # which an exception through its loop skips
        storage.end_writing()
        storage.close()
        if keep_last:
            state = self.state0.copy()
            state.data[...] = last["data"]
            transform = self._stored_transformation()
            stored = state if transform is None else transform(state, last["t"])
            append_state(self.output, stored.data, last["t"])
        mark_output(self.output, meta)


def _flat(data: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in data.items():
        if isinstance(value, dict):
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def _scene_differences(a: Scene, b: Scene, ignore=()) -> list[str]:
    """Dotted keys whose values differ between two scenes (keys in ``ignore`` skipped)."""
    fa, fb = _flat(scene_to_dict(a)), _flat(scene_to_dict(b))
    return sorted(k for k in set(fa) | set(fb) if k not in ignore and fa.get(k) != fb.get(k))


def run_scene(scene: Scene, output: str | Path | None = None, **kwargs) -> RunResult:
    """Build and run a scene in one call (see :class:`Simulation`)."""
    return Simulation(scene, output, **kwargs).run()
