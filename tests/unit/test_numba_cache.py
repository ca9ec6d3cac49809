"""Where the compiled kernels are cached: a folder per source hash, under $PDE_POWDER_CACHE,
or $NUMBA_CACHE_DIR as the user sets it, shared by concurrent processes, which take turns
per kernel (pde_powder.physics.cache_lock)."""

import importlib
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numba
import pytest

import pde_powder.physics  # sets numba's cache folder

ROOT = Path(__file__).resolve().parents[2]
PRINT_DIR = "import pde_powder.physics, numba; print(numba.config.CACHE_DIR)"


def _cache_dir(**env) -> str:
    clean = {k: v for k, v in os.environ.items()
             if k not in ("NUMBA_CACHE_DIR", "PDE_POWDER_CACHE")}
    out = subprocess.run([sys.executable, "-c", PRINT_DIR], env={**clean, **env},
                         capture_output=True, text=True, check=True)
    return out.stdout.strip()


def test_cache_folder_is_under_pde_powder_cache_and_named_by_a_source_hash(tmp_path):
    got = _cache_dir(PDE_POWDER_CACHE=str(tmp_path))
    assert os.path.dirname(got) == str(tmp_path)
    assert re.fullmatch(r"numba-[0-9a-f]{12}", os.path.basename(got)), got


def test_a_user_set_numba_cache_dir_is_left_alone(tmp_path):
    assert _cache_dir(NUMBA_CACHE_DIR=str(tmp_path), PDE_POWDER_CACHE="/elsewhere") == str(tmp_path)


@pytest.mark.skipif(bool(os.environ.get("NUMBA_CACHE_DIR")), reason="NUMBA_CACHE_DIR set by the user")
def test_xdist_workers_share_one_cache_folder():
    """Every process of the suite (controller, workers, the programs they start) uses
    ``$PDE_POWDER_CACHE/numba-<hash>``: the kernels compiled by one are loaded by all."""
    parts = numba.config.CACHE_DIR.split(os.sep)
    assert not any(p.startswith("xdist-") for p in parts), numba.config.CACHE_DIR
    assert os.path.dirname(numba.config.CACHE_DIR) == pde_powder.physics.cache_base()


KERNEL = "import numba\n\n\n@numba.njit(cache=True)\ndef f(x):\n    return 2 * x + 1\n"
WAITER = (
    "import sys\n"
    "import pde_powder.physics\n"
    "sys.path.insert(0, sys.argv[1])\n"
    "import kernel_under_lock as m\n"
    "print('ready', flush=True)\n"
    "assert m.f(20) == 41\n"
    "print(len(m.f.stats.cache_misses), sum(m.f.stats.cache_hits.values()), flush=True)\n"
)


def test_a_kernel_compiled_elsewhere_is_waited_for_and_loaded(tmp_path, monkeypatch):
    """A process that needs a kernel while another process holds its cache lock (is
    compiling it) waits, then loads the other's result from the cache: no second compile,
    and no index written by two processes at once."""
    from pde_powder.physics import cache_lock

    src = tmp_path / "kernel_under_lock.py"
    src.write_text(KERNEL)
    cache = tmp_path / "cache"
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "kernel_under_lock", raising=False)
    saved = numba.config.CACHE_DIR
    numba.config.CACHE_DIR = str(cache)  # read as the kernel is made
    try:
        mod = importlib.import_module("kernel_under_lock")
    finally:
        numba.config.CACHE_DIR = saved
    path = cache_lock.lock_path(mod.f)
    assert path is not None and path.startswith(str(cache))
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache),
           "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    with cache_lock.held(path):
        waiter = subprocess.Popen([sys.executable, "-c", WAITER, str(tmp_path)], env=env,
                                  stdout=subprocess.PIPE, text=True)
        assert waiter.stdout.readline().strip() == "ready"
        time.sleep(1.0)  # the waiter is at its first call of f now
        assert waiter.poll() is None, "the waiter did not wait for the lock"
        assert mod.f(20) == 41  # compiled and saved here, under the held lock
    out, _ = waiter.communicate(timeout=120)
    assert waiter.returncode == 0
    misses, hits = map(int, out.split())
    assert (misses, hits) == (0, 1)


def test_a_lock_that_cannot_be_taken_warns_and_compiles_without_it(tmp_path, monkeypatch):
    from pde_powder.physics import cache_lock

    (tmp_path / "kernel_without_lock.py").write_text(KERNEL)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "kernel_without_lock", raising=False)
    saved = numba.config.CACHE_DIR
    numba.config.CACHE_DIR = str(tmp_path / "cache")
    try:
        mod = importlib.import_module("kernel_without_lock")
    finally:
        numba.config.CACHE_DIR = saved

    def refuse(path):
        raise PermissionError(13, "Permission denied", path)

    monkeypatch.setattr(cache_lock, "held", refuse)
    with pytest.warns(RuntimeWarning, match="cache lock .* not available"):
        assert mod.f(3) == 7
