"""Tracker time series in the output file (group ``trackers``) and in a CSV beside it.

Layout: one group ``trackers/<name>`` per tracker, with a dataset ``t`` (s, shape (n,))
and a float64 dataset ``values`` of shape (n, number of columns), whose attribute
``columns`` (JSON) names its columns. A tracker's value is flattened into
columns by :func:`flatten`: a number (or a bool, 1.0 / 0.0) is the column ``value``; a
dict gives one column per key, nested keys joined by ``.``; a list of three numbers
gives the keys ``x``, ``y``, ``z``, any other list ``0``, ``1``, ...; None is NaN. E.g.
``wall_force`` gives ``x_lo.x``, ``x_lo.y``, ..., ``probes`` ``wall_top.eps``,
``wall_top.v_x``. A column that appears later in a run holds NaN before (the dataset is
widened, a change that copies the file once). The group's attributes (JSON) are
``quantity``, ``unit`` and ``state`` (what a resumed run needs to
go on measuring as the unbroken run does, e.g. ``mass_drift``'s mass at t = 0).

The records are written by :class:`TrackerRecorder` inside the changes the kill-safe
storage makes anyway (with every stored state and when writing ends, see
:mod:`pde_powder.io.killsafe`): no second writer touches the file. A resumed run keeps
the records up to its start time and appends the later ones, so every time is recorded
once. py-pde's :class:`pde.FileStorage` ignores the group. The CSV ``<out>.trackers.csv``
(``run.h5`` -> ``run.trackers.csv``) has a column ``t_s`` and one column
``<tracker>.<column>`` per column (``<tracker>`` alone for a number), one row per time;
it is rewritten (atomically) at most every :data:`CSV_EVERY_S` s of wall time while the
run goes and when it ends.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

GROUP = "trackers"
SCALAR = "value"
#: records are appended in chunks of this many rows
CHUNK_ROWS = 64
#: s of wall time between rewrites of the CSV while a run goes (it is read from the file)
CSV_EVERY_S = 10.0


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
        cols = {}
        if "values" in group:
            values = group["values"]
            table = np.asarray(values, dtype=float).reshape(len(times), -1)
            cols = {c: table[:, j] for j, c in enumerate(_attr(values, "columns", []))}
        out[name] = TrackerSeries(name, times, cols, _attr(group, "quantity", ""),
                                  _attr(group, "unit", ""), _attr(group, "state", None))
    return out


def read_tracker_records(path: str | Path) -> dict[str, TrackerSeries]:
    """The tracker records of the output file ``path`` (see the module docstring)."""
    with h5py.File(path, "r") as f:
        return read_series(f)


def _values(group, n: int, columns: list[str]) -> h5py.Dataset:
    """The ``values`` dataset of a record group, widened to ``columns`` (NaN where a
    column was not recorded yet)."""
    old = group.get("values")
    have = _attr(old, "columns", []) if old is not None else []
    if old is not None and have == columns:
        return old
    table = np.full((n, len(columns)), math.nan)
    if old is not None:
        table[:, :len(have)] = np.asarray(old)[:n]
        del group["values"]
    ds = group.create_dataset("values", data=table, maxshape=(None, len(columns)),
                              chunks=(CHUNK_ROWS, max(1, len(columns))))
    ds.attrs["columns"] = json.dumps(columns)
    return ds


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
        self._columns: dict[str, list[str]] = {}  # columns of the rows written
        self._csv_at = -math.inf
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
                for key in ("t", "values"):
                    group[key].resize(keep, axis=0)
            if name in self._floor and keep:
                self._floor[name] = float(times[keep - 1])

    def on_write(self, f: h5py.File, final: bool = False) -> None:
        """Called inside every change of the file: append the records not yet in it."""
        top = f.require_group(GROUP)
        for name, tracker in self.trackers.items():
            times, values = tracker.times, tracker.values
            start = self._written[name]
            group = top.get(name)
            if group is None:
                group = top.create_group(name)
                group.create_dataset("t", shape=(0,), maxshape=(None,), chunks=(CHUNK_ROWS,),
                                     dtype=float)
                group.attrs["records"] = 1  # rows only grow: pde_powder.io.atomic's fast path
                group.attrs["quantity"] = json.dumps(getattr(tracker, "quantity", ""))
                group.attrs["unit"] = json.dumps(getattr(tracker, "unit", ""))
            self._persist(group, tracker)
            if start >= len(times):
                continue
            floor = self._floor[name]
            tol = 1e-12 * max(1.0, abs(floor)) if math.isfinite(floor) else 0.0
            rows = [(t, flatten(v)) for t, v in zip(times[start:], values[start:])
                    if t > floor + tol]
            self._written[name] = len(times)
            if not rows:
                continue
            n = group["t"].shape[0]
            columns = list(self._columns.get(name) or (
                _attr(group["values"], "columns", []) if "values" in group else []))
            for _, cols in rows:
                columns += [c for c in cols if c not in columns]
            m = n + len(rows)
            # the file's table has the columns of the rows written before (read once)
            same = self._columns.get(name) == columns and "values" in group
            ds = group["values"] if same else _values(group, n, columns)
            t = group["t"]
            ds.resize(m, axis=0)
            t.resize(m, axis=0)
            t[n:m] = [when for when, _ in rows]
            ds[n:m] = [[cols.get(c, math.nan) for c in columns] for _, cols in rows]
            self._columns[name] = columns
            self._floor[name] = float(rows[-1][0])

    def _persist(self, group, tracker) -> None:
        if not hasattr(tracker, "persist"):
            return
        try:
            state = json.dumps(tracker.persist())
        except AttributeError:  # not started yet
            return
        if group.attrs.get("state") != state:
            group.attrs["state"] = state

    def committed(self, path: Path, final: bool = False) -> None:
        """Called after each committed change: rewrite the CSV (at most every
        :data:`CSV_EVERY_S` s; :func:`write_csv` at the end of the run)."""
        now = time.monotonic()
        if self.csv and now - self._csv_at >= CSV_EVERY_S:
            write_csv(path)
            self._csv_at = now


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
