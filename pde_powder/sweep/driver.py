"""The :class:`Sweep`: a base scene and its variants, run into one folder.

``Sweep(scene, vary={...}).run("DIR", jobs=2)`` validates every variant, warms the numba
cache, runs the variants (local pool or dask) and writes ``DIR/<variant>.h5``,
``DIR/sweep.json``, ``DIR/sweep.csv``, ``DIR/sweep.toml`` (the sweep file) and
``DIR/plots/``. Rerunning it skips the finished variants (status done in sweep.json and
the output file complete: a run that ended successfully at run.t_end, written by the
variant's scene), measuring from their files any observable they lack (a new one, or all
after a change of window; a ``tracker:`` one needs the run, so the variant runs again);
it continues or redoes unfinished ones, and retries failed ones only with
``retry_failed``.
"""

from __future__ import annotations

import datetime
import pickle
from dataclasses import dataclass, field
from pathlib import Path

from ..scene import Scene, SceneError, scene_to_dict, scene_to_toml
from . import spec as _spec
from .observables import check_observables, functions
from .table import plot_table, read_table, write_atomic, write_table
from .worker import STATUS_DONE, STATUS_FAILED, STATUS_INTERRUPTED, STATUS_PENDING


@dataclass
class SweepResult:
    """What :meth:`Sweep.run` returns: the table rows (one per variant, in order), the
    names run this time and those skipped as finished, and the plot files."""

    rows: list[dict]
    ran: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    plots: list[Path] = field(default_factory=list)
    folder: Path | None = None

    def row(self, name: str) -> dict:
        """The row of variant ``name``."""
        return next(r for r in self.rows if r["name"] == name)

    @property
    def failed(self) -> list[dict]:
        """The rows of the variants that did not finish."""
        return [r for r in self.rows if r["status"] != STATUS_DONE]


def _comparable(scene_dict: dict) -> dict:
    d = {k: dict(v) if isinstance(v, dict) else v for k, v in scene_dict.items()}
    d.pop("description", None)
    d.get("diagnostics", {}).pop("progress", None)
    return d


def output_complete(path: Path, scene: Scene) -> bool:
    """Whether ``path`` holds a finished run of ``scene``: it ended successfully at
    run.t_end, and its scene is ``scene`` (up to description and diagnostics.progress)."""
    if not path.is_file():
        return False
    from ..scene import scene_from_toml
    from .measures import output_info
    try:
        info = output_info(path)
        t_final = info.get("t_final")
        return (info.get("successful") is True and t_final is not None
                and t_final >= scene.run.t_end * (1 - 1e-9)
                and _comparable(scene_to_dict(scene_from_toml(info["scene_toml"])))
                == _comparable(scene_to_dict(scene)))
    except Exception:  # unreadable or foreign: not a finished run
        return False


class Sweep:
    """A parameter sweep of ``scene``.

    Args:
        scene: the base scene (a Scene, a built-in name or a scene TOML file)
        vary: dotted key -> list of values; the variants are every combination
        zip: pair the ``vary`` lists element by element instead (equal lengths)
        variants: an explicit list of override dicts instead of ``vary``
        observables: names of registered observables (:mod:`pde_powder.sweep.observables`)
        window: averaging window (s) of the observables (default: the wall period)
        set: ``"dotted.key=VALUE"`` overrides applied to the base scene first
        hook: ``hook(sim) -> trackers``, called in the worker with each variant's
            Simulation before it runs; the py-pde trackers it returns run with it
            (pickled by reference: an importable function or object)
    """

    def __init__(self, scene: Scene | str | Path, vary: dict | None = None, *, zip: bool = False,
                 variants: list[dict] | None = None, observables=_spec.DEFAULT_OBSERVABLES,
                 window: float | None = None, set: list[str] | None = None, hook=None):
        self.base = _spec.base_scene(scene, set)
        self.vary = {k: list(v) for k, v in (vary or {}).items()}
        self.zip = bool(zip)
        if variants is not None and self.vary:
            raise SceneError("give vary or variants, not both")
        self.explicit = None if variants is None else [dict(v) for v in variants]
        self.observables = list(observables)
        self.window = None if window is None else float(window)
        self.hook = hook
        overrides = self.explicit if self.explicit is not None else _spec.expand(self.vary, self.zip)
        self.variants = _spec.make_variants(self.base, overrides)
        check_observables(self.observables, {v.name: v.scene for v in self.variants if v.scene})
        for what, obj in (("hook", hook), *functions(self.observables).items()):
            try:  # the workers receive them pickled: refuse what cannot travel, here
                pickle.dumps(obj)
            except Exception as exc:
                label = "hook" if what == "hook" else f"observable {what}"
                raise SceneError(f"{label}: {obj!r} cannot be sent to a worker process ({exc}); "
                                 "define it at the top level of an importable module or "
                                 "script (not a lambda or a local function)") from None

    @classmethod
    def from_file(cls, path: str | Path, **kwargs) -> "Sweep":
        """The sweep of a sweep file (:func:`pde_powder.sweep.spec.read_sweep_file`)."""
        return cls(**{**_spec.read_sweep_file(path), **kwargs})

    @property
    def keys(self) -> list[str]:
        """The varied keys, in order."""
        keys: list[str] = []
        for v in self.variants:
            keys += [k for k in v.overrides if k not in keys]
        return keys

    def to_toml(self) -> str:
        """The sweep file of this sweep (read back by :meth:`from_file`)."""
        return _spec.sweep_to_toml(self.base, self.vary, self.zip, self.explicit,
                                   self.observables, self.window)

    def _header(self, jobs, dask) -> dict:
        return {"base_scene": scene_to_dict(self.base), "varied_keys": self.keys,
                "zip": self.zip, "observables": self.observables, "window_s": self.window,
                "executor": f"dask {dask}" if dask else f"local pool, {jobs} jobs",
                "updated": datetime.datetime.now(datetime.timezone.utc).isoformat()}

    def _previous(self, folder: Path) -> dict[str, dict]:
        old = read_table(folder)
        if old is None:
            return {}
        if _comparable(old.get("base_scene", {})) != _comparable(scene_to_dict(self.base)):
            raise SceneError(f"{folder} holds a sweep of another base scene "
                             f"({folder / 'sweep.json'}); choose another --out folder")
        same_window = old.get("window_s") == self.window
        return {r["name"]: {**r, "observables": r.get("observables") if same_window else {}}
                for r in old.get("variants", [])}

    def _measure_missing(self, row: dict, scene: Scene, out: Path) -> bool:
        """Measure the observables that the finished ``row`` lacks (new ones, or all after
        a change of window) from its file; False when one needs the run's trackers."""
        have = dict(row.get("observables") or {})
        missing = [o for o in self.observables if o not in have]
        if not missing:
            return True
        if any(o.startswith("tracker:") for o in missing):
            return False
        from .observables import RunContext, evaluate
        values, errors = evaluate(missing, RunContext(out, scene, self.window))
        row["observables"] = {**have, **values}
        if errors:
            row["observable_errors"] = {**row.get("observable_errors", {}), **errors}
        return True

    def _plan(self, folder: Path, retry_failed: bool):
        """(rows, tasks, skipped): the row of each variant as it stands, the tasks to run."""
        prev = self._previous(folder)
        funcs = functions(self.observables)
        rows, tasks, skipped = [], [], []
        for v in self.variants:
            out = folder / f"{v.name}.h5"
            base = {"name": v.name, "overrides": v.overrides, "output": out.name}
            old = prev.get(v.name)
            if v.scene is None:
                rows.append({**base, "status": STATUS_FAILED, "error": f"SceneError: {v.error}"})
                continue
            if (old is not None and old.get("status") == STATUS_DONE
                    and output_complete(out, v.scene)
                    and self._measure_missing(old, v.scene, out)):
                rows.append({**old, **base})
                skipped.append(v.name)
                continue
            if old is not None and old.get("status") == STATUS_FAILED and not retry_failed:
                rows.append({**old, **base})
                continue
            rows.append({**base, "status": STATUS_PENDING, "error": None})
            tasks.append({"name": v.name, "scene_toml": scene_to_toml(v.scene),
                          "output": str(out), "observables": self.observables,
                          "functions": funcs, "window": self.window, "hook": self.hook})
        return rows, tasks, skipped

    def run(self, out: str | Path, jobs: int = 1, *, dask: str | None = None,
            retry_failed: bool = False, progress: bool = True, warm: bool = True,
            plots: bool = True, threads: int | None = None) -> SweepResult:
        """Run the sweep into the folder ``out`` (see the module docstring).

        Args:
            jobs: worker processes of the local pool (or of ``dask="local"``)
            dask: ``None`` (local pool), ``"local"`` (a dask LocalCluster) or the address
                of a running dask.distributed scheduler (``tcp://host:8786``)
            retry_failed: run the variants recorded as failed again
            progress: print the live progress line (stderr)
            warm: compile the kernels once here before the workers start
            plots: draw ``out/plots/<observable>.png``
            threads: numba threads per worker (default: cores // jobs)

        A KeyboardInterrupt (Ctrl-C) stops the running variants (their output kept, to
        be continued by a rerun), writes the table and is raised again.
        """
        from .runner import DaskRunner, LocalPool, Progress, warm_cache

        folder = Path(out)
        folder.mkdir(parents=True, exist_ok=True)
        rows, tasks, skipped = self._plan(folder, retry_failed)
        write_atomic(folder / "sweep.toml", self.to_toml())
        header = self._header(jobs, dask)
        index = {r["name"]: i for i, r in enumerate(rows)}
        write_table(folder, header, rows)
        result = SweepResult(rows=rows, ran=[t["name"] for t in tasks], skipped=skipped,
                             folder=folder)
        bar = Progress(len(tasks), str(folder), enabled=progress)

        def report(row: dict) -> None:
            i = index[row["name"]]
            rows[i] = {**rows[i], **row}
            write_table(folder, header, rows)
            bar.finished(row)

        def started(name: str) -> None:
            rows[index[name]]["status"] = "running"
            bar.started(name)

        try:
            if tasks:
                if warm:
                    header["warm_up_s"] = warm_cache(
                        _spec.variant_scene(self.base, self.variants[
                            [v.name for v in self.variants].index(tasks[0]["name"])].overrides))
                runner = (LocalPool(jobs, threads) if dask is None
                          else DaskRunner(dask, jobs, threads))
                from ..run_control import terminate_as_interrupt
                with terminate_as_interrupt():  # SIGTERM stops the sweep as Ctrl-C does
                    runner.run(tasks, report, started)
        except KeyboardInterrupt:
            for r in rows:
                if r["status"] == "running":
                    r.update(status=STATUS_INTERRUPTED, error="stopped by Ctrl-C")
            write_table(folder, header, rows)
            raise
        finally:
            bar.close()
        write_table(folder, header, rows)
        if plots:
            result.plots = plot_table(folder, self.keys, self.observables, rows)
        return result
