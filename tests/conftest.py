"""Test settings.

Under pytest-xdist (``-n auto``, the README's test command) each worker process runs numba
on one thread unless ``NUMBA_NUM_THREADS`` says otherwise: the workers already share the
machine's cores, and OpenMP threads of several processes on the same cores wait on each
other. The thread count has to be set before numba is imported; this file is loaded first.

The workers, and the programs the tests start, share one numba cache folder
(``$PDE_POWDER_CACHE``, see :mod:`pde_powder.physics`): :mod:`pde_powder.physics.cache_lock`
lets one process at a time look up, compile and save each kernel, so a kernel is compiled
once for the whole suite, and a worker that needs a kernel another one is compiling waits
for it and loads it from the cache.
"""

import os

if os.environ.get("PYTEST_XDIST_WORKER"):
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")


import pytest  # noqa: E402 - after the numba settings above


@pytest.fixture
def ctrl_c_in_gmres(monkeypatch):
    """``arm(armed, after=1)``: make ``krylov.gmres`` raise Ctrl-C as it reaches Python from
    inside a numba call (a SystemError caused by a KeyboardInterrupt) on its ``after``-th
    call once the list ``armed`` holds something."""
    def arm(armed, after=1):
        from pde_powder.stepping import krylov
        real, calls = krylov.gmres, []

        def gmres(*args, **kwargs):
            if armed:
                calls.append(1)
            if len(calls) == after:
                try:
                    raise KeyboardInterrupt
                except KeyboardInterrupt as exc:
                    raise SystemError("returned a result with an exception set") from exc
            return real(*args, **kwargs)

        monkeypatch.setattr(krylov, "gmres", gmres)
    return arm
