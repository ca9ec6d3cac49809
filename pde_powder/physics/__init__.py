"""Pure kernels on plain arrays: equation of state, rheology, fluxes, references.

No py-pde, no scene objects, no I/O. Each numba kernel has a numpy twin.

Compiled kernels are cached on disk. numba keys its cache on the file of the
cached function only, so a change in an inlined helper in another file would
load a stale kernel; the cache therefore lives in a folder named by a hash of
all sources of this package (``~/.cache/pde_powder/numba-<hash>``, or under
``$PDE_POWDER_CACHE``), unless ``NUMBA_CACHE_DIR`` is set by the user. Processes that
share the folder take turns per kernel (:mod:`.cache_lock`).
"""

import hashlib
import os
import pathlib

import numba


def cache_base() -> str:
    """The folder that holds the numba cache folders: ``$PDE_POWDER_CACHE``, else
    ``~/.cache/pde_powder``."""
    return os.environ.get("PDE_POWDER_CACHE") or os.path.join(
        os.path.expanduser("~"), ".cache", "pde_powder")


def configure_numba_cache() -> None:
    """Point numba's cache at ``cache_base()/numba-<hash of this package's sources>``,
    unless ``NUMBA_CACHE_DIR`` is set. Run at import; run again after changing
    ``$PDE_POWDER_CACHE``, before any kernel module is imported."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    sources = sorted(pathlib.Path(__file__).parent.glob("*.py"))
    digest = hashlib.sha1(b"".join(p.read_bytes() for p in sources)).hexdigest()[:12]
    numba.config.CACHE_DIR = os.path.join(cache_base(), f"numba-{digest}")


configure_numba_cache()

from . import cache_lock  # noqa: E402 - after the cache folder is set

cache_lock.install()
