"""Changes to an HDF5 file that a hard kill (SIGKILL, the OOM killer, a lost node) at any
moment cannot damage.

HDF5 keeps metadata (chunk indices, object headers, free space) in memory and writes it
back in place, in no order a reader could rely on, so a file whose writer dies while it
is open is often unreadable ("bad object header version number"), and so is a file
killed inside a short open-append-close. Here the file ``path`` is therefore never
written: every change is made to a second file, ``<path>.next``, which is closed and
flushed to disk and then renamed over ``path`` (``os.replace``, atomic on POSIX file
systems). At every moment ``path`` is a closed, complete HDF5 file holding every change
committed before.

To avoid copying the whole file for every change, the version that a commit replaces is
kept as ``<path>.spare`` (through a hard link ``<path>.prev`` during the commit). The next
change starts from the spare: renamed to ``<path>.next``, brought up to date (the states
appended since, copied as their compressed chunks, and the attributes) and changed. A
spare is only ever a complete committed version, because a file being changed is always
named ``.next`` and a ``.next`` left by a kill is deleted, never reused. Supported
changes: appending rows to the file's datasets, adding groups and small datasets (the
tracker records, the views of :mod:`pde_powder.io.xdmf`) and setting attributes (what
py-pde's FileStorage and :mod:`pde_powder.io.storage` do); anything else found in the
spare (e.g. rows dropped) makes it be rebuilt by a copy of ``path``.
"""

from __future__ import annotations

import contextlib
import os
import shutil
from pathlib import Path

import h5py
import numpy as np

#: fsync the changed file before it replaces the output, and the folder after: needed to
#: survive a power cut or a lost node, not only a killed process
DURABLE = True


def side_files(path: str | Path) -> dict[str, Path]:
    """The files next to ``path`` that its changes use: ``spare`` (the version before the
    last change), ``next`` (a change being made), ``prev`` (a commit in progress)."""
    path = Path(path)
    return {k: path.with_name(f"{path.name}.{k}") for k in ("spare", "next", "prev")}


def tidy(path: str | Path) -> None:
    """Finish or undo what a killed commit left next to ``path``; ``path`` itself is
    complete either way (see the module docstring)."""
    side = side_files(path)
    if side["next"].exists():  # killed before its commit: the change is not in ``path``
        side["next"].unlink()
        side["prev"].unlink(missing_ok=True)
    elif side["prev"].exists():  # killed after its commit: keep the replaced version
        os.replace(side["prev"], side["spare"])


def remove_side_files(path: str | Path) -> None:
    """Delete the spare (and leftovers of a killed change) of ``path``."""
    for p in side_files(path).values():
        p.unlink(missing_ok=True)


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _same_layout(a: h5py.Dataset, b: h5py.Dataset) -> bool:
    return (a.shape[1:] == b.shape[1:] and a.dtype == b.dtype and a.chunks == b.chunks
            and a.maxshape == b.maxshape and a.compression == b.compression
            and a.compression_opts == b.compression_opts and a.shuffle == b.shuffle)


def _rows_chunked(ds: h5py.Dataset) -> bool:
    return ds.chunks is not None and ds.chunks[0] == 1 and ds.chunks[1:] == ds.shape[1:]


def _catch_up(dst: h5py.Group, src: h5py.Group) -> bool:
    """Make ``dst`` (an earlier version of ``src``) equal ``src``: append the rows ``src``
    has beyond it, copy the objects it has and ``dst`` lacks (e.g. a new group of tracker
    records, a virtual dataset of a new stored state), set its attributes, in every group.
    False when ``dst`` is not such a version."""
    names = list(src)
    if not set(dst) <= set(names):
        return False
    if "times" in names and "times" in dst:
        a, b = dst["times"], src["times"]
        n = a.shape[0]
        if not (isinstance(a, h5py.Dataset) and a.shape[0] <= b.shape[0]
                and np.array_equal(a[:n], b[:n])):
            return False
    have = set(dst)
    if src.attrs.get("views") == 1:  # immutable members (pde_powder.io.xdmf): new ones only
        names = [name for name in names if name not in have]
    elif src.attrs.get("records") == 1 and have == set(names):
        return _catch_up_records(dst, src, names)
    for name in names:
        b = src[name]
        if name not in have:
            src.copy(b, dst, name)  # small: new records, views (no field data)
            continue
        a = dst[name]
        if isinstance(b, h5py.Group):
            if not (isinstance(a, h5py.Group) and _catch_up(a, b)):
                return False
            continue
        if not (isinstance(a, h5py.Dataset) and isinstance(b, h5py.Dataset)):
            return False
        if a.is_virtual or b.is_virtual:
            if not (a.is_virtual and b.is_virtual and a.shape == b.shape):
                return False
            continue  # a view: its mapping does not change once made
        if not (a.ndim >= 1 and _same_layout(a, b) and a.shape[0] <= b.shape[0]):
            return False
        n, m = a.shape[0], b.shape[0]
        if n == m:
            continue
        a.resize(m, axis=0)
        if _rows_chunked(b):
            zeros = (0,) * (b.ndim - 1)
            for i in range(n, m):  # the compressed bytes as they are: no recompression
                mask, raw = b.id.read_direct_chunk((i, *zeros))
                a.id.write_direct_chunk((i, *zeros), raw, filter_mask=mask)
        else:
            a[n:m] = b[n:m]
    old, new = dict(dst.attrs.items()), dict(src.attrs.items())
    for key in set(old) - set(new):
        del dst.attrs[key]
    for key, value in new.items():
        if key not in old or not _equal(old[key], value):
            dst.attrs[key] = value
    return True


def _catch_up_records(dst: h5py.Group, src: h5py.Group, names) -> bool:
    """The fast path of :func:`_catch_up` for a group of tracker records
    (:mod:`pde_powder.io.tracker_records`): datasets that only grow by rows, and the one
    attribute that changes, ``state``."""
    for name in names:
        a, b = dst[name], src[name]
        n, m = a.shape[0], b.shape[0]
        if a.shape[1:] != b.shape[1:] or n > m:
            return False
        if m > n:
            a.resize(m, axis=0)
            a[n:m] = b[n:m]
    # the group's other attributes are written when it is made (and copied with it)
    value = src.attrs.get("state")
    if value is not None and not _equal(dst.attrs.get("state"), value):
        dst.attrs["state"] = value
    return True


def _equal(a, b) -> bool:
    try:
        return type(a) is type(b) and bool(np.array_equal(a, b))
    except (TypeError, ValueError):
        return False


def _open_next(path: Path, side: dict[str, Path]) -> h5py.File:
    """``<path>.next`` open for writing, equal to ``path``: the spare brought up to date,
    or a copy of ``path`` where there is no usable spare."""
    if side["spare"].exists():
        os.replace(side["spare"], side["next"])
        try:
            # a reader that still has this version open holds a lock: open fails, and a copy
            # (a new file) leaves the reader's version alone
            f = h5py.File(side["next"], "a")
        except OSError:
            f = None
        if f is not None:
            try:
                with h5py.File(path, "r") as src:
                    ok = _catch_up(f, src)
            except Exception:  # e.g. a spare damaged by a kill outside these changes
                ok = False
            except BaseException:
                f.close()
                raise
            if ok:
                return f
            f.close()
        side["next"].unlink()
    shutil.copyfile(path, side["next"])
    return h5py.File(side["next"], "a")


@contextlib.contextmanager
def update(path: str | Path, keep_spare: bool = True):
    """Change the HDF5 file ``path`` so that a kill at any moment leaves it either as it
    was or with the whole change: yields an open :class:`h5py.File` equal to ``path``; its
    changes (rows appended, attributes set) replace ``path`` when the block ends without
    an exception, and are dropped with one. ``keep_spare``: keep the replaced version as
    ``<path>.spare`` for the next change (False: delete it, for a one-off change)."""
    path = Path(path)
    side = side_files(path)
    tidy(path)
    with _committed(path, side, _open_next(path, side), keep_spare) as f:
        yield f


@contextlib.contextmanager
def _committed(path: Path, side: dict[str, Path], f: h5py.File, keep_spare: bool):
    """Yield ``f`` (open on ``<path>.next``); commit it over ``path`` when the block ends
    without an exception, delete it with one."""
    try:
        yield f
    except BaseException:
        f.close()
        side["next"].unlink(missing_ok=True)
        raise
    f.close()
    _commit(path, side, keep_spare)


def _commit(path: Path, side: dict[str, Path], keep_spare: bool) -> None:
    if DURABLE:
        _fsync(side["next"])
    kept = False
    if keep_spare:
        try:
            os.link(path, side["prev"])
            kept = True
        except OSError:  # a file system without hard links: the next change copies
            pass
    os.replace(side["next"], path)  # the commit
    if kept:
        os.replace(side["prev"], side["spare"])
    if DURABLE:
        _fsync(path.parent)


@contextlib.contextmanager
def create(path: str | Path):
    """Write a new HDF5 file ``path`` (replacing any file there, and its spare) so that a
    kill leaves either the old file or the whole new one: yields an h5py.File opened "w"
    on ``<path>.next``, renamed to ``path`` when the block ends without an exception."""
    path = Path(path)
    side = side_files(path)
    remove_side_files(path)
    with _committed(path, side, h5py.File(side["next"], "w"), keep_spare=False) as f:
        yield f
