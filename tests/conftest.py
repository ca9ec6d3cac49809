"""Test settings.

Under pytest-xdist (``-n auto``, the README's test command) each worker process:

- runs numba on one thread unless ``NUMBA_NUM_THREADS`` says otherwise: the workers already
  share the machine's cores, and OpenMP threads of several processes on the same cores wait
  on each other;
- keeps its own numba cache folder (``<cache>/xdist-<worker>``). Two processes that compile
  and cache the same kernel at the same moment can crash numba when one of them loads what
  the other is writing (numba issues 4807 and 10128; a cold cache shared by the workers
  exposes it). A user-set ``NUMBA_CACHE_DIR`` is left alone.

Compiling once in the controller before the workers start would not make the suite faster
on a machine with as many cores as workers: the workers compile their kernels in parallel,
in the time one process needs for all of them (see the note at the end of this file).

The thread count has to be set before numba is imported, and the cache folder before any
kernel module is; this file is loaded before both.
"""

import os

WORKER = os.environ.get("PYTEST_XDIST_WORKER")

if WORKER:
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    if not os.environ.get("NUMBA_CACHE_DIR"):
        from pde_powder import physics  # imports numba, after its thread count is set

        # in the environment too, so the subprocesses of a test use the worker's folder
        os.environ["PDE_POWDER_CACHE"] = os.path.join(physics.cache_base(), f"xdist-{WORKER}")
        physics.configure_numba_cache()

# Why no warm-up in the controller: with w workers on w free cores, worker i runs its tests
# (time T_i) and compiles its kernels S_i (time C(S_i)) while the others do the same, so
# the suite takes about max_i (T_i + C(S_i)) <= max_i T_i + C(S_1 u ... u S_w), and the
# right-hand side is what a serial warm-up costs (one core compiling, w - 1 idle). It saves
# CPU time (each kernel compiled once), which helps only on a machine that has fewer free
# cores than workers.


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
