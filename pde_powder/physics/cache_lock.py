"""One process at a time per cached kernel: a file lock around numba's load-or-compile.

numba's disk cache keeps, per function, an index file that maps signatures to numbered
data files. Saving reads the index, picks the first free number, and writes the index and
then the data file. Two processes that save the same function at once can both pick the
same number, so the index of one points at the data of the other, and a later load gets
the wrong machine code (numba issues 4807 and 10128). :func:`install` makes each cached
dispatcher hold an exclusive ``flock`` on ``<index file>.lock`` for the whole
look-up-compile-save of a signature. The index is then read and written by one process at
a time, and a process that waits for a kernel another one is compiling loads it from the
cache instead of compiling it again. So parallel runs (pytest-xdist workers, several
simulations) can share one cache folder.

No deadlock: a process holds locks only along one chain of nested compiles (a kernel
compiles the kernels it calls), so a wait cycle would need kernels that call each other,
which jitted code does not do. A lock dies with its process.
"""

from __future__ import annotations

import fcntl
import os
import warnings

from numba.core import dispatcher, sigutils

_HELD: dict[str, list] = {}  # lock path -> [open file, depth] held by this process


def lock_path(disp) -> str | None:
    """The lock file of a dispatcher's disk cache, or None if it is not cached on disk."""
    cache_file = getattr(getattr(disp, "_cache", None), "_cache_file", None)
    index = getattr(cache_file, "_index_path", None)
    return None if index is None else index + ".lock"


class held:
    """``with held(path):`` the exclusive lock ``path`` (re-entrant in one process)."""

    def __init__(self, path: str):
        self.path = path

    def __enter__(self):
        entry = _HELD.get(self.path)
        if entry is None:
            os.makedirs(os.path.dirname(self.path), exist_ok=True)
            f = open(self.path, "a+b")
            try:
                fcntl.flock(f, fcntl.LOCK_EX)
            except BaseException:
                f.close()
                raise
            _HELD[self.path] = [f, 1]
        else:
            entry[1] += 1
        return self

    def __exit__(self, *exc):
        entry = _HELD[self.path]
        entry[1] -= 1
        if entry[1] == 0:
            del _HELD[self.path]
            fcntl.flock(entry[0], fcntl.LOCK_UN)
            entry[0].close()


def install() -> None:
    """Wrap ``Dispatcher.compile`` so that a cached kernel's look-up-compile-save runs under
    its lock (once per process; a signature already compiled in the process takes no
    lock)."""
    original = dispatcher.Dispatcher.compile
    if getattr(original, "_pde_powder_locked", False):
        return

    def compile(self, sig):
        path = lock_path(self)
        if path is None or tuple(sigutils.normalize_signature(sig)[0]) in self.overloads:
            return original(self, sig)
        with dispatcher.global_compiler_lock:
            try:
                lock = held(path).__enter__()
            except OSError as exc:  # e.g. a read-only cache folder: numba copes with that
                warnings.warn(f"numba cache lock {path} not available ({exc}); compiling "
                              "without it", RuntimeWarning, stacklevel=2)
                return original(self, sig)
            try:
                return original(self, sig)
            finally:
                lock.__exit__(None, None, None)

    compile._pde_powder_locked = True
    compile.__doc__ = original.__doc__
    dispatcher.Dispatcher.compile = compile
