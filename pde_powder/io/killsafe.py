"""A py-pde FileStorage whose file survives a hard kill at any moment.

py-pde's :class:`pde.FileStorage` keeps its file open while a run writes it, and writes
the file's attributes (the scene, the grid) only when writing ends: a run killed with
SIGKILL leaves a file that does not open, and a file that opens would still lack what a
reader needs. :class:`KillSafeStorage` writes the attributes when writing starts and
every stored state as its own change through :func:`pde_powder.io.atomic.update`, so the
file is closed and complete between stored states and a kill during a write leaves the
states stored before it. The file is the one py-pde writes (datasets ``times`` and
``data``, one gzip chunk per state, JSON attributes), so ``pde.FileStorage(path,
write_mode="readonly")`` reads it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pde
from pde.storage.base import StorageBase
from pde.tools.misc import hdf_write_attributes

from . import atomic


class KillSafeStorage(pde.FileStorage):
    """:class:`pde.FileStorage` with a file that is complete after every stored state.

    write_mode: "truncate" (a new file replaces ``filename`` when writing starts) or
    "append" (states are added to the file's). ``len``, ``times`` and ``data`` read the
    file; while writing they read the last committed state of it.

    ``hooks``: objects whose ``on_start(f, append)`` (when writing starts) and
    ``on_write(f, final)`` (with every stored state and when writing ends) add to the open
    change ``f`` of the file (e.g. :class:`~pde_powder.io.tracker_records.TrackerRecorder`),
    and whose ``committed(path, final)`` runs after each committed change (e.g. a sidecar
    file); ``final`` is True for the change that starts and the one that ends the writing.
    """

    def __init__(self, filename: str | Path, *, info: dict | None = None,
                 write_mode: str = "truncate"):
        if write_mode not in ("truncate", "append"):
            raise ValueError(f"write_mode must be 'truncate' or 'append', not {write_mode!r}")
        if write_mode == "truncate":
            # an existing file is replaced: its attributes must not be read into ``info``
            # (py-pde's constructor reads them, over the new ones)
            StorageBase.__init__(self, info=info, write_mode=write_mode)
            self.filename = Path(filename)
            self.compression, self.keep_opened = True, False
            self._file, self._is_writing = None, False
            self._data_length, self._max_length = None, None
            self._is_child_node = False
        else:
            super().__init__(str(filename), info=info, write_mode=write_mode,
                             keep_opened=False, check_mpi=False)
        self._stored = None  # number of committed states while writing
        self.hooks: list = []

    def _run_hooks(self, f, start: bool | None = None, final: bool = False) -> None:
        # final: the change that ends the writing (a hook that throttles catches up there)
        for hook in self.hooks:
            if start is not None and hasattr(hook, "on_start"):
                hook.on_start(f, start)
            hook.on_write(f, final=final or start is not None)

    def _committed(self, final: bool = False) -> None:
        for hook in self.hooks:
            if hasattr(hook, "committed"):
                hook.committed(self.filename, final=final)

    # -- reading -----------------------------------------------------------------
    def __len__(self) -> int:
        if self._is_writing:
            return self._stored
        return super().__len__()

    def _close_reader(self) -> None:
        # a reader keeps the file's lock; the next change must find it released
        if self._file is not None:
            self._file.close()
            self._file = None

    # -- writing -----------------------------------------------------------------
    def start_writing(self, field, info: dict | None = None) -> None:
        """Start writing states like ``field``: a new file (write mode "truncate") with
        the datasets and every attribute, or the file's attributes updated ("append")."""
        if self._is_writing:
            raise RuntimeError("KillSafeStorage is already writing")
        self._close_reader()
        truncate = self.write_mode == "truncate"
        if truncate:
            self._data_shape = self._dtype = None
        StorageBase.start_writing(self, field, info=info)
        if info:
            self.info.update(info)
        shape = tuple(self.data_shape)
        if truncate:
            self.info.pop("data_length", None)
            self.filename.parent.mkdir(parents=True, exist_ok=True)
            with atomic.create(self.filename) as f:
                kw = {"compression": "gzip"}
                f.create_dataset("times", shape=(0,), maxshape=(None,), chunks=(1,),
                                 dtype=float, **kw)
                f.create_dataset("data", shape=(0, *shape), maxshape=(None, *shape),
                                 chunks=(1, *shape), dtype=self._dtype, **kw)
                hdf_write_attributes(f, self.info)
                self._run_hooks(f, start=False)
            self._stored = 0
            self.write_mode = "append"  # a later start_writing adds to this file
        else:
            with atomic.update(self.filename) as f:
                if f["data"].shape[1:] != shape:
                    raise ValueError(f"{self.filename}: stores states of shape "
                                     f"{f['data'].shape[1:]}, not {shape}")
                self._stored = min(len(f["times"]), len(f["data"]),
                                   int(self.info.get("data_length", len(f["times"]))))
                self.info["data_length"] = self._stored
                hdf_write_attributes(f, self.info)
                self._run_hooks(f, start=True)
        self._is_writing = True
        self._committed()

    def _append_data(self, data: np.ndarray, time: float) -> None:
        """Store one state as one committed change of the file."""
        if not self._is_writing:
            raise RuntimeError("KillSafeStorage: call start_writing first")
        self._close_reader()
        n = self._stored
        if time is None:
            time = float(n)
        with atomic.update(self.filename) as f:
            for name, value in (("data", data), ("times", time)):
                ds = f[name]
                if ds.shape[0] != n + 1:
                    ds.resize(n + 1, axis=0)
                ds[n] = value
            hdf_write_attributes(f, {"data_length": n + 1})
            self._run_hooks(f)
        self._stored = n + 1
        self.info["data_length"] = n + 1
        self._committed()

    def end_writing(self) -> None:
        """Write every attribute (py-pde's info, e.g. the controller's) and delete the
        spare file the writing used."""
        if not self._is_writing:
            return
        self._close_reader()
        with atomic.update(self.filename, keep_spare=False) as f:
            hdf_write_attributes(f, self.info)
            self._run_hooks(f, final=True)
        atomic.remove_side_files(self.filename)
        self._committed(final=True)
        self._is_writing = False
        self._stored = None
