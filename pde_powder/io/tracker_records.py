"""Tracker time series in the output file (group ``trackers``) and in a CSV beside it.

Layout: one group ``trackers/<name>`` per tracker, with a dataset ``t`` (s, shape (n,))
and one float64 dataset per column (shape (n,)). A tracker's value is flattened into
columns by :func:`flatten`: a number (or a bool, 1.0 / 0.0) is the column ``value``; a
dict gives one column per key, nested keys joined by ``.``; a list of three numbers
gives the keys ``x``, ``y``, ``z``, any other list ``0``, ``1``, ...; None is NaN. E.g.
``wall_force`` gives ``x_lo.x``, ``x_lo.y``, ..., ``probes`` ``wall_top.eps``,
``wall_top.v_x``. A column that appears later in a run holds NaN before. The group's
attributes (JSON) are ``quantity``, ``unit`` and ``state`` (what a resumed run needs to
go on measuring as the unbroken run does, e.g. ``mass_drift``'s mass at t = 0).

The records are written by :class:`TrackerRecorder` inside the changes the kill-safe
storage makes anyway (with every stored state and when writing ends, see
:mod:`pde_powder.io.killsafe`): no second writer touches the file. A resumed run keeps
the records up to its start time and appends the later ones, so every time is recorded
once. py-pde's :class:`pde.FileStorage` ignores the group. The CSV ``<out>.trackers.csv``
(``run.h5`` -> ``run.trackers.csv``) has a column ``t_s`` and one column
``<tracker>.<column>`` per column (``<tracker>`` alone for a number), one row per time.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

GROUP = "trackers"
SCALAR = "value"
#: records are appended in chunks of this many rows
CHUNK_ROWS = 256


def flatten(value: Any, prefix: str = "") -> dict[str, float]:
    """Columns (name -> float) of one tracker value (see the module docstring)."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, dict):
        out = {}
        for key, item in value.items():
            out.update(flatten(item, f"{prefix}{key}."))
        return out
    if isinstance(value, (list, tuple)):
        names = ("x", "y", "z") if len(value) == 3 else tuple(str(i) for i in range(len(value)))
        out = {}
        for key, item in zip(names, value):
            out.update(flatten(item, f"{prefix}{key}."))
        return out
    name = prefix[:-1] if prefix else SCALAR
    if value is None:
        return {name: math.nan}
    if isinstance(value, (bool, np.bool_)):
        return {name: 1.0 if value else 0.0}
    try:
        return {name: float(value)}
    except (TypeError, ValueError):  # a string or another object: not a series
        return {}


def csv_path(path: str | Path) -> Path:
    """The CSV beside an output file: ``run.h5`` -> ``run.trackers.csv``."""
    path = Path(path)
    return path.with_name(f"{path.stem}.trackers.csv")


@dataclass(frozen=True)
class TrackerSeries:
    """One tracker's records: ``times`` (s), ``columns`` (name -> array, one value per
    time), ``quantity``, ``unit`` and the persisted ``state``."""

    name: str
    times: np.ndarray
    columns: dict[str, np.ndarray]
    quantity: str = ""
    unit: str = ""
    state: dict | None = None


def _attr(group, key, default):
    if key not in group.attrs:
        return default
    try:
        return json.loads(group.attrs[key])
    except (TypeError, ValueError):
        return default


def read_series(f: h5py.File) -> dict[str, TrackerSeries]:
    """The records of an open output file (empty when it has none)."""
    out = {}
    if GROUP not in f:
        return out
    for name, group in f[GROUP].items():
        times = np.asarray(group["t"], dtype=float)
        cols = {c: np.asarray(group[c], dtype=float) for c in _attr(group, "columns", [])
                if c in group}
        out[name] = TrackerSeries(name, times, cols, _attr(group, "quantity", ""),
                                  _attr(group, "unit", ""), _attr(group, "state", None))
    return out


def read_tracker_records(path: str | Path) -> dict[str, TrackerSeries]:
    """The tracker records of the output file ``path`` (see the module docstring)."""
    with h5py.File(path, "r") as f:
        return read_series(f)


def _grow(group, name: str, n: int) -> h5py.Dataset:
    if name in group:
        return group[name]
    # a column that appears now: NaN for the rows before it
    return group.create_dataset(name, data=np.full(n, math.nan), maxshape=(None,),
                                chunks=(CHUNK_ROWS,))


class TrackerRecorder:
    """Writes the records of ``trackers`` (name -> tracker with ``.times``, ``.values``,
    optional ``quantity``, ``unit``, ``persist()`` and ``restore()``) into an output file
    being written; the hook object of :class:`~pde_powder.io.killsafe.KillSafeStorage`.

    t_start (s): where the run starts; with ``resumed`` the file's records after it are
    dropped when writing starts, those up to it kept, and the trackers' persisted state is
    restored now (call before the run starts). ``csv``: also keep the CSV beside the file.
    """

    def __init__(self, trackers: dict, path: str | Path, t_start: float = 0.0,
                 resumed: bool = False, csv: bool = True):
        self.trackers = trackers
        self.path = Path(path)
        self.t_start = float(t_start)
        self.resumed = resumed
        self.csv = csv
        self._written = {name: 0 for name in trackers}  # values of each tracker handled
        self._floor = {name: -math.inf for name in trackers}  # last time in the file
        if resumed and self.path.is_file():
            for name, series in read_tracker_records(self.path).items():
                if name in trackers and series.state and hasattr(trackers[name], "restore"):
                    trackers[name].restore(series.state)

    def on_start(self, f: h5py.File, append: bool) -> None:
        """Called inside the change that starts the writing."""
        if not append or GROUP not in f:
            return
        tol = 1e-12 * max(1.0, abs(self.t_start))
        for name, group in f[GROUP].items():
            times = np.asarray(group["t"])
            keep = int(np.searchsorted(times, self.t_start + tol, side="right"))
            if keep < len(times):  # records of an interrupted piece after its last state
                for key in group:
                    group[key].resize(keep, axis=0)
            if name in self._floor and keep:
                self._floor[name] = float(times[keep - 1])

    def on_write(self, f: h5py.File) -> None:
        """Called inside every change of the file: append the records not yet in it."""
        top = f.require_group(GROUP)
        for name, tracker in self.trackers.items():
            times, values = tracker.times, tracker.values
            start = self._written[name]
            if start >= len(times):
                continue
            floor = self._floor[name]
            tol = 1e-12 * max(1.0, abs(floor)) if math.isfinite(floor) else 0.0
            rows = [(t, flatten(v)) for t, v in zip(times[start:], values[start:])
                    if t > floor + tol]
            self._written[name] = len(times)
            group = top.require_group(name)
            if "t" not in group:
                group.create_dataset("t", shape=(0,), maxshape=(None,), chunks=(CHUNK_ROWS,),
                                     dtype=float)
                group.attrs["quantity"] = json.dumps(getattr(tracker, "quantity", ""))
                group.attrs["unit"] = json.dumps(getattr(tracker, "unit", ""))
            if hasattr(tracker, "persist"):
                try:
                    group.attrs["state"] = json.dumps(tracker.persist())
                except AttributeError:  # not started yet
                    pass
            if not rows:
                continue
            n = group["t"].shape[0]
            columns = list(_attr(group, "columns", []))
            for _, cols in rows:
                columns += [c for c in cols if c not in columns]
            m = n + len(rows)
            group.attrs["columns"] = json.dumps(columns)
            for col in ["t", *columns]:
                ds = _grow(group, col, n)
                ds.resize(m, axis=0)
                ds[n:m] = ([t for t, _ in rows] if col == "t"
                           else [cols.get(col, math.nan) for _, cols in rows])
            self._floor[name] = float(rows[-1][0])

    def committed(self, path: Path) -> None:
        """Called after each committed change: rewrite the CSV."""
        if self.csv:
            write_csv(path)


def csv_text(series: dict[str, TrackerSeries]) -> str:
    """The CSV of the records (see the module docstring)."""
    names, times = [], set()
    for name, s in series.items():
        for col in s.columns:
            names.append((name, col, name if col == SCALAR else f"{name}.{col}"))
        times.update(float(t) for t in s.times)
    order = sorted(times)
    index = {t: i for i, t in enumerate(order)}
    table = np.full((len(order), len(names)), math.nan)
    for j, (name, col, _) in enumerate(names):
        s = series[name]
        rows = [index[float(t)] for t in s.times]
        table[rows, j] = s.columns[col]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["t_s", *[label for _, _, label in names]])
    for t, row in zip(order, table):
        w.writerow([repr(t), *["" if math.isnan(x) else repr(float(x)) for x in row]])
    return buf.getvalue()


def write_text_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file renamed over it."""
    tmp = path.with_name(f"{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def write_csv(path: str | Path, out: str | Path | None = None) -> Path:
    """Write the CSV of the records of the output file ``path`` (default: beside it)."""
    out = Path(out) if out is not None else csv_path(path)
    write_text_atomic(out, csv_text(read_tracker_records(path)))
    return out
