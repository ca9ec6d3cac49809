"""One variant in one process: run (or continue) it, measure it, return its table row.

This module imports only the standard library at import time, so that a worker process
can set ``NUMBA_NUM_THREADS`` before numba is first imported.
"""

from __future__ import annotations

import os
import socket
import sys
import time
import traceback
import warnings
from pathlib import Path

STATUS_DONE, STATUS_FAILED = "done", "failed"
STATUS_INTERRUPTED, STATUS_PENDING = "interrupted", "pending"


def set_numba_threads(threads: int | None) -> None:
    """Give numba ``threads`` threads in this process, if numba is not imported yet."""
    if threads and "numba" not in sys.modules:
        os.environ["NUMBA_NUM_THREADS"] = str(int(threads))


def _open(scene, out: Path):
    """The variant's Simulation: continuing a half-written output of the same scene
    (a killed or interrupted worker's), else writing a new one."""
    from ..io.atomic import tidy
    from ..scene import SceneError
    from ..simulation import Simulation

    if out.exists():
        tidy(out)
        try:
            sim = Simulation(scene, out, progress=False, resume=True)
            return sim, f"resumed at t = {sim.t_start:.6g} s"
        except SceneError as exc:  # another scene, complete, or no state: start again
            return Simulation(scene, out, progress=False, overwrite=True), f"redone ({exc})"
    return Simulation(scene, out, progress=False), "new"


def run_task(task: dict) -> dict:
    """Run the variant ``task`` (name, scene_toml, output, observables, functions, window,
    threads, hook) in this process and return its row (:func:`run_variant`)."""
    set_numba_threads(task.get("threads"))
    from ..scene import scene_from_toml

    return run_variant(task["name"], scene_from_toml(task["scene_toml"]), task["output"],
                       observables=task.get("observables", ()), functions=task.get("functions"),
                       window=task.get("window"), hook=task.get("hook"))


def run_variant(name: str, scene, output, *, observables=(), functions=None,
                window: float | None = None, hook=None) -> dict:
    """Run ``scene`` into the file ``output`` in this process (continuing a half-written
    output of the same scene, else starting it afresh), measure ``observables`` and
    return the row: status done / failed / interrupted, error, observables, wall time
    (s, all pieces of the file), steps, start (new / resumed / redone), warnings."""
    t0 = time.perf_counter()
    row = {"name": name, "status": STATUS_FAILED, "error": None,
           "host": socket.gethostname(), "pid": os.getpid()}
    caught: list = []
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            _run(scene, Path(output), row, list(observables), functions, window, hook)
    except KeyboardInterrupt as exc:  # RunInterrupted as well: the output is kept
        row.update(status=STATUS_INTERRUPTED, error=str(exc) or "interrupted")
    except Exception as exc:
        from ..diagnostics import SimulationUnstable
        kind = "unstable run" if isinstance(exc, SimulationUnstable) else type(exc).__name__
        row["error"] = f"{kind}: {exc}"
        if not isinstance(exc, (SimulationUnstable, ValueError)):
            row["traceback"] = traceback.format_exc(limit=6)
    row["warnings"] = sorted({f"{w.category.__name__}: {w.message}" for w in caught})
    numba = sys.modules.get("numba")
    row["numba_threads"] = numba.config.NUMBA_NUM_THREADS if numba is not None else None
    row["worker_wall_s"] = time.perf_counter() - t0
    return row


def _run(scene, out: Path, row: dict, observables, functions, window, hook) -> None:
    import numpy as np

    from .measures import output_info
    from .observables import RunContext, evaluate

    sim, row["start"] = _open(scene, out)
    extra = list(hook(sim) or ()) if hook is not None else []
    with np.errstate(all="ignore"):  # the guard judges the states, not floating-point flags
        result = sim.run(extra_trackers=extra)
    info = output_info(out)
    counts = info.get("counts", {}) or result.info.get("counts", {})
    row.update(status=STATUS_DONE,
               wall_time_s=float(sum(s.get("wall_time_s", 0.0) for s in info.get("segments", []))
                                 or result.wall_time),
               steps=counts.get("steps", result.info.get("solver", {}).get("steps")),
               dt_s=sim.dt, limits_s=dict(sim.limits))
    if observables:
        ctx = RunContext(out, scene, window, sim=sim,
                         trackers={n: list(t.values) for n, t in result.trackers.items()})
        row["observables"], errors = evaluate(observables, ctx, functions)
        if errors:
            row["observable_errors"] = errors


def serve(conn, threads: int | None = None) -> None:
    """A pool worker's loop: receive a task, send back its row, until None arrives.

    Ctrl-C at a terminal reaches every process of the group: the worker ignores SIGINT
    and is stopped by the SIGTERM that the pool sends (a run takes it as Ctrl-C), so one
    signal, not two, reaches a run that is storing its last state."""
    import signal
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    set_numba_threads(threads)
    try:
        while True:
            task = conn.recv()
            if task is None:
                return
            conn.send(run_task(task))
    except (KeyboardInterrupt, EOFError, BrokenPipeError):
        return
