"""Running the variants: a local pool of worker processes or a dask.distributed cluster.

The local pool is a scheduler of its own over ``jobs`` worker processes (``spawn``
start method, one variant at a time each): a worker that dies (SIGKILL, the OOM killer)
fails only the variant it held, and a new worker takes the next one. (A
``concurrent.futures.ProcessPoolExecutor`` breaks as a whole when one of its workers is
killed.) On dask, each variant is one task; a worker that dies is restarted by its nanny
and the scheduler retries the task (``distributed.scheduler.allowed-failures``) before it
reports ``KilledWorker``, which fails the variant.

Numba threads: each worker gets ``NUMBA_NUM_THREADS = cores // workers`` (at least 1) in
its environment before numba is imported, so the workers do not oversubscribe the cores.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import sys
import time
from contextlib import contextmanager
from multiprocessing.connection import wait

from .worker import STATUS_FAILED, STATUS_INTERRUPTED, serve

#: how long (s) interrupted workers get to store their last state and report
STOP_GRACE_S = 60.0


def threads_per_worker(workers: int, cores: int | None = None) -> int:
    """Numba threads per worker: ``cores // workers``, at least 1."""
    cores = cores or os.cpu_count() or 1
    return max(1, cores // max(1, workers))


@contextmanager
def _environment(**values):
    """``os.environ`` with ``values`` while inside (inherited by processes started there)."""
    old = {k: os.environ.get(k) for k in values}
    os.environ.update({k: str(v) for k, v in values.items()})
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _death(proc) -> str:
    code = proc.exitcode
    if code is not None and code < 0:
        try:
            return f"worker killed by signal {signal.Signals(-code).name}"
        except ValueError:
            return f"worker killed by signal {-code}"
    return f"worker process exited with code {code} before reporting"


class LocalPool:
    """``jobs`` worker processes on this machine (see the module docstring)."""

    def __init__(self, jobs: int, threads: int | None = None):
        self.jobs = max(1, int(jobs))
        self.threads = threads or threads_per_worker(self.jobs)
        self._ctx = mp.get_context("spawn")

    def _start(self):
        parent, child = self._ctx.Pipe()
        with _environment(NUMBA_NUM_THREADS=self.threads):
            proc = self._ctx.Process(target=serve, args=(child, self.threads), daemon=True)
            proc.start()
        child.close()
        return {"proc": proc, "conn": parent, "task": None}

    def run(self, tasks: list[dict], report, started=None) -> None:
        """Run ``tasks``; ``report(row)`` for each finished one (also a failed one), and
        ``started(name)`` when one starts. On KeyboardInterrupt the running variants
        are stopped as by Ctrl-C (their output kept), reported as interrupted, and the
        interrupt is raised again."""
        queue = list(tasks)
        workers: list[dict] = []
        try:
            while queue or any(w["task"] for w in workers):
                while queue and len(workers) < self.jobs:
                    workers.append(self._start())
                for w in workers:
                    if w["task"] is None and queue:
                        w["task"] = queue.pop(0)
                        w["conn"].send(w["task"])
                        if started:
                            started(w["task"]["name"])
                busy = [w for w in workers if w["task"]]
                ready = wait([w["conn"] for w in busy] + [w["proc"].sentinel for w in busy],
                             timeout=1.0)
                for w in busy:
                    if w["conn"] in ready or w["proc"].sentinel in ready:
                        row = self._collect(w)
                        if row is None:  # the worker died: drop it, the next task gets a new one
                            row = {"name": w["task"]["name"], "status": STATUS_FAILED,
                                   "error": _death(w["proc"])}
                            workers.remove(w)
                            w["conn"].close()
                        w["task"] = None
                        report(row)
                # idle workers beyond what the queue needs are let go
                for w in [w for w in workers if w["task"] is None][len(queue):]:
                    self._stop(w)
                    workers.remove(w)
        except KeyboardInterrupt:
            self._interrupt(workers, report)
            raise
        finally:
            for w in workers:
                self._stop(w)

    @staticmethod
    def _collect(w) -> dict | None:
        try:
            if w["conn"].poll() or w["proc"].is_alive():
                return w["conn"].recv()
        except (EOFError, OSError):  # the pipe closed: the worker is dying or dead
            pass
        w["proc"].join()
        return None

    @staticmethod
    def _stop(w) -> None:
        try:
            w["conn"].send(None)
        except (BrokenPipeError, OSError):
            pass
        w["proc"].join(timeout=10)
        if w["proc"].is_alive():
            w["proc"].kill()
            w["proc"].join()
        w["conn"].close()

    def _interrupt(self, workers, report) -> None:
        """Stop the running workers as Ctrl-C stops a run (SIGTERM: the run keeps its last
        accepted step) and report their rows."""
        busy = [w for w in workers if w["task"]]
        for w in busy:
            if w["proc"].is_alive():
                os.kill(w["proc"].pid, signal.SIGTERM)
        deadline = time.monotonic() + STOP_GRACE_S
        for w in busy:
            row = None
            while row is None and time.monotonic() < deadline:
                try:
                    if w["conn"].poll(0.2):
                        row = w["conn"].recv()
                    elif not w["proc"].is_alive():
                        break
                except (EOFError, OSError, KeyboardInterrupt):
                    break
            if row is None:  # no report: the worker was stopped before it could give one
                row = {"name": w["task"]["name"], "status": STATUS_INTERRUPTED,
                       "error": "stopped by Ctrl-C"}
            # a worker that finished (done or failed) just as the interrupt came keeps its row
            w["task"] = None
            report(row)
        for w in workers:
            if w["proc"].is_alive():
                w["proc"].kill()


class DaskRunner:
    """The variants as tasks of a dask.distributed scheduler: ``address`` of a running
    one, or ``"local"`` for a LocalCluster of ``jobs`` single-threaded worker processes."""

    def __init__(self, address: str, jobs: int = 2, threads: int | None = None):
        self.address = address
        self.jobs = max(1, int(jobs))
        # a remote worker's cores are its own: it keeps the NUMBA_NUM_THREADS of its job
        # unless ``threads`` is given
        self.threads = threads or (threads_per_worker(self.jobs) if address == "local" else None)

    def run(self, tasks: list[dict], report, started=None) -> None:
        """As :meth:`LocalPool.run`; interrupted tasks are cancelled (a variant's output
        keeps the states stored so far and is continued by a rerun)."""
        from distributed import Client, LocalCluster, as_completed

        from .worker import run_task

        cluster = None
        if self.address == "local":
            with _environment(NUMBA_NUM_THREADS=self.threads):  # the nannies' environment
                cluster = LocalCluster(n_workers=self.jobs, threads_per_worker=1,
                                       processes=True, dashboard_address=None,
                                       env={"NUMBA_NUM_THREADS": str(self.threads)})
            client = Client(cluster)
        else:
            client = Client(self.address)
        futures = {}
        try:
            for task in tasks:
                fut = client.submit(run_task, {**task, "threads": self.threads}, pure=False,
                                    key=f"pde-powder-sweep-{task['name']}-{os.getpid()}")
                futures[fut] = task["name"]
                if started:
                    started(task["name"])
            for fut in as_completed(list(futures)):
                try:
                    row = fut.result()
                except Exception as exc:  # KilledWorker and the like
                    row = {"name": futures[fut], "status": STATUS_FAILED,
                           "error": f"{type(exc).__name__}: {exc}"}
                report(row)
        except KeyboardInterrupt:
            pending = [f for f in futures if not f.done()]
            client.cancel(pending)
            for f in pending:
                report({"name": futures[f], "status": STATUS_INTERRUPTED,
                        "error": "stopped by Ctrl-C (dask task cancelled)"})
            raise
        finally:
            client.close()
            if cluster is not None:
                cluster.close()


class Progress:
    """The live progress line: finished, failed, running and waiting variants."""

    def __init__(self, total: int, label: str, stream=None, enabled: bool = True):
        self.total, self.label = total, label
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.done = self.failed = self.running = 0
        self.t0 = time.perf_counter()
        self.tty = getattr(self.stream, "isatty", lambda: False)()

    def started(self, name: str) -> None:
        """A variant has started."""
        self.running += 1
        self.show()

    def finished(self, row: dict) -> None:
        """A variant has ended with ``row``."""
        self.running = max(0, self.running - 1)
        if row.get("status") == "done":
            self.done += 1
        else:
            self.failed += 1
        self.show(row)

    def show(self, row: dict | None = None) -> None:
        """Print the line (rewritten in place on a terminal)."""
        if not self.enabled:
            return
        waiting = self.total - self.done - self.failed - self.running
        line = (f"sweep {self.label}: {self.done}/{self.total} finished, {self.failed} failed, "
                f"{self.running} running, {waiting} waiting "
                f"[{time.perf_counter() - self.t0:.0f} s]")
        if row is not None and row.get("status") != "done":
            line += f"  {row['name']}: {row.get('status')} ({str(row.get('error'))[:80]})"
        self.stream.write(("\r\x1b[K" + line) if self.tty else line + "\n")
        self.stream.flush()

    def close(self) -> None:
        """End the line."""
        if self.enabled and self.tty:
            self.stream.write("\n")
            self.stream.flush()


def warm_cache(scene) -> float:
    """Compile (or load) the kernels of ``scene`` once in this process, on a grid of at
    most 4 cells per axis for a few steps, so that the workers find them in the numba
    cache instead of compiling them at once; returns the seconds it took."""
    import warnings

    from ..scene import SceneError, apply_overrides, scene_from_dict, scene_to_dict
    from ..simulation import Simulation

    t0 = time.perf_counter()
    cells = [min(int(n), 4) for n in scene.grid.cells]
    t_end = min(scene.run.t_end, 10 * scene.run.dt if scene.run.dt else 0.01)
    try:
        small = scene_from_dict(apply_overrides(scene_to_dict(scene), [
            f"grid.cells=[{','.join(map(str, cells))}]", f"run.t_end={t_end!r}",
            f"run.save_every={t_end!r}", "diagnostics.progress=false", "diagnostics.planes=[]"]))
    except SceneError:
        small = scene
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            Simulation(small, progress=False).run()
        except Exception:  # an unstable tiny run has compiled its kernels all the same
            pass
    return time.perf_counter() - t0
