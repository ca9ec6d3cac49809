"""Test-session settings.

Under pytest-xdist (``-n auto``, the README's test command) each worker process:

- runs numba on one thread unless ``NUMBA_NUM_THREADS`` says otherwise: the workers already
  share the machine's cores, and OpenMP threads of several processes on the same cores wait
  on each other;
- keeps its own numba cache folder (``<cache>/xdist-<worker>``). Two processes that compile
  and cache the same kernels at the same moment can crash numba when one of them loads what
  the other is writing (numba issues 4807 and 10128; it crashed a CI worker in
  tests/unit/test_preconditioners.py on a cold cache). A user-set ``NUMBA_CACHE_DIR`` is
  left alone.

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
