"""Scene -> grid, state, PDE, stepper, trackers, storage -> run.

Keeps apart what is solved (the scene's PDE), how it is stepped (the stepper
and its step), when things happen (tracker intervals) and what is recorded
(trackers and storage). Everything that can be checked is checked before any
kernel is compiled.
"""

from __future__ import annotations

import logging
import math
import time
import warnings
from pathlib import Path

import numba
import numpy as np
from pde.trackers.interrupts import ConstantInterrupts

from . import explain as _explain
from . import preflight
from .diagnostics import TRACKERS, SimulationUnstable
from .io import OutputLayoutError, plane_output, read_resume_point
from .model import PowderFlowPDE, initial_state, make_grid
from .run_control import (INTERRUPTED_PYPDE, STOP_INTERRUPTED, RunInterrupted, RunResult,
                          RunTimes, WallLimitReached, run_simulation, terminate_as_interrupt)
from .scene import Scene, SceneError, plane_cells, scene_to_dict
from .scene.toml_io import scene_from_toml
from .stepping import choose_dt, resolve_stepper

_logger = logging.getLogger(__name__)

__all__ = ["INTERRUPTED_PYPDE", "MAX_STEPS", "PARALLEL_MIN_CELLS", "STOP_INTERRUPTED",
           "RunInterrupted", "RunResult", "Simulation", "SimulationUnstable", "WallLimitReached",
           "run_scene", "terminate_as_interrupt"]


PARALLEL_MIN_CELLS = 20_000
"""int: grids with fewer cells run the kernel on one thread"""

MAX_STEPS = 1e9
"""float: a fixed run.dt that needs more steps than this to reach run.t_end is refused
(at a microsecond per step that is a quarter of an hour; such a run looks hung)"""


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
        overwrite: replace an existing ``output`` file; without it (and without
            ``resume``) an existing file is refused before anything is compiled
        live: print a line per tracker interval (``"all"`` or tracker names), live_plot:
            a PNG kept up to date, wall_limit: s of wall time (default run.wall_limit);
            see :mod:`pde_powder.diagnostics.live`

    Before any array of the grid is allocated, the run's memory is estimated
    (:func:`~pde_powder.preflight.check_memory`) and the output path checked.

    The file stores a state every run.save_every s and the state at run.t_end; a state
    due on a square-wave wall switch is stored just before it, computed with the walls
    before the switch (:meth:`store_times`).
    """

    #: scene keys a resumed run may change: none changes the equations or the tolerances
    #: they are solved to (run.nonlinear and run.preconditioner only change how a step's
    #: systems are solved, so a long run can continue with a faster solver)
    RESUME_MAY_CHANGE = ("run.t_end", "diagnostics.progress", "description", "run.nonlinear",
                         "run.preconditioner", "run.wall_limit")

    def __init__(self, scene: Scene, output: str | Path | None = None, *,
                 progress: bool | None = None, rate: str = "numba", resume: bool = False,
                 overwrite: bool = False, live=None, live_plot=None,
                 wall_limit: float | None = None):
        self.created = time.monotonic()  # the wall-clock limit counts from here
        self.scene = scene
        # --live / --live-plot / --wall-limit (pde_powder.diagnostics.live)
        self.live, self.live_plot = live, live_plot
        self.wall_limit = wall_limit if wall_limit is not None else scene.run.wall_limit
        run = scene.run
        # diagnostics.fields = [] asks for no output: no file is written at all
        self.fields = scene.diagnostics.fields
        self.output = Path(output) if output is not None and self.fields else None
        if self.output is not None:
            if not resume and not overwrite:
                preflight.check_overwrite(self.output)
            preflight.check_output_path(self.output, append=resume)
        try:
            self.stepper = resolve_stepper(run.stepper, run.adaptive)
            preflight.check_memory(scene.grid.cells, self.stepper.name)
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
            # stick layers start at their walls' velocity (a resumed state has it already)
            self.pde.impose_stick_layers(self.state0.data, 0.0, self.grid)
        except ValueError as err:
            raise SceneError(str(err)) from err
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
        self.progress = self.progress and not live  # the live lines show how far it is
        if run.save_every > run.t_end - self.t_start and self.output is not None:
            _logger.warning("run.save_every = %g s is longer than the run (from %g s to "
                            "run.t_end = %g s): %s stores no state between its start and "
                            "t_end", run.save_every, self.t_start, run.t_end, self.output)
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
            span = run.t_end - self.t_start
            if not run.adaptive and abs(span / run.dt - round(span / run.dt)) > 1e-7:
                warnings.warn(
                    f"run.dt = {run.dt!r} s is not a whole fraction of the run's "
                    f"{span:.6g} s: the last step ends within half a step of run.t_end = "
                    f"{run.t_end!r} s, not on it (leave run.dt unset to have it chosen)",
                    RuntimeWarning, stacklevel=3)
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
        dt = min(dt, run.dt_max) if run.dt_max is not None else dt
        return dt if run.adaptive else self._land_on_t_end(dt)

    def _land_on_t_end(self, dt: float) -> float:
        """A fixed step (s) at most ``dt`` that divides run.save_every and whose
        steps also end on run.t_end: py-pde takes a whole number of steps between tracker
        times, so a step that does not divide the last, shorter interval ends the run
        past or before t_end. Shortens the step by at most a factor 2 (else warns)."""
        run = self.scene.run
        span = run.t_end - self.t_start
        save = run.save_every
        if span <= save * (1 + 1e-9):  # no full save interval: steps of the span
            return span / math.ceil(span / dt - 1e-9)
        n0 = max(1, round(save / dt))
        if abs(save / n0 - dt) > 1e-9 * dt:  # run.dt_max broke the sync: keep it
            n0 = math.ceil(save / dt - 1e-9)
        q = span / save
        for n in range(n0, max(2 * n0, n0 + 16) + 1):
            if abs(n * q - round(n * q)) < 1e-7:
                return save / n
        warnings.warn(
            f"run.t_end = {run.t_end!r} s is not a whole number of steps of about "
            f"{save / n0:.3g} s that divide run.save_every = {save!r} s: the last step ends "
            "within half a step of it, not on it", RuntimeWarning, stacklevel=4)
        return save / n0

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

    def interrupts(self, every: float, after_start: bool = False,
                   until_end: bool = False) -> ConstantInterrupts | RunTimes:
        """Tracker times every ``every`` s on the grid ``k * every`` of the whole run (s),
        from ``t_start`` on (``after_start``: the first after it); ``until_end``: up to
        run.t_end and then at run.t_end itself, also when it is off the grid (what the
        run's own trackers use). A run resumed from an interrupted piece (which keeps its
        state at the interrupt, off that grid) thus stores, tracks and lands its steps
        where the unbroken run does; pass it as the ``interrupts`` of an extra tracker for
        the same."""
        k = (math.floor(self.t_start / every + 1e-9) + 1 if after_start
             else math.ceil(self.t_start / every - 1e-9))
        if until_end:
            return RunTimes(every, k, self.scene.run.t_end)
        return ConstantInterrupts(every, t_start=k * every)

    def store_times(self) -> RunTimes:
        """When the output file stores a state: every run.save_every s on the grid of the
        whole run and at run.t_end; a stored time on a square-wave wall switch stores the
        state just before it (:attr:`before_switch` s earlier), computed with the walls
        before the switch, and a switch at run.t_end stores both."""
        run = self.scene.run
        resumed = self.resumed_from is not None
        k = (math.floor(self.t_start / run.save_every + 1e-9) + 1 if resumed
             else math.ceil(self.t_start / run.save_every - 1e-9))
        # a resumed run does not store its first state again (the file has it)
        return RunTimes(run.save_every, k, run.t_end, switches=self.breakpoints(),
                        before=self.before_switch,
                        t_after=self.t_start if resumed else -math.inf)

    @property
    def before_switch(self) -> float:
        """How long (s) before a wall switch a state due at the switch is stored: one step
        with fixed steps (they land there); with adaptive ones a sliver that puts the
        walls clearly on the side before the switch (beyond the waveform's switch
        tolerance, and at least twice run.dt_min)."""
        run = self.scene.run
        if not run.adaptive:
            return self.dt
        shortest = min((interval for _, interval in self.breakpoints()), default=0.0)
        return max(1e-8 * shortest, 2 * run.dt_min)

    # ------------------------------------------------------------------
    def run(self, extra_trackers=(), solver_options: dict | None = None) -> RunResult:
        """Run to ``run.t_end``; raises SimulationUnstable (output kept) on blow-up and
        RunInterrupted (output kept and marked) on Ctrl-C / SIGTERM.

        Args:
            extra_trackers: further py-pde trackers (e.g. ``MemoryStorage().tracker(dt)``)
            solver_options: expert keyword arguments of the semi-implicit stepper that the
                scene does not carry (e.g. ``gmres_restart``, ``extrapolate``, ``anderson``;
                see :class:`~pde_powder.stepping.semi_implicit.SemiImplicitSolver`);
                ignored by py-pde's steppers
        """
        return run_simulation(self, extra_trackers, solver_options)

    def explain(self) -> str:
        """What this run computes and why: the terms of the compiled rate, the boundary
        operators, the stepper, the trackers and the output (nothing is compiled)."""
        return _explain.explain(self)

    def explain_output(self) -> list[str]:
        """Lines of :meth:`explain` on what is stored: file, fields, planes, interval."""
        return _explain.explain_output(self)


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
