"""Test-session settings.

Under pytest-xdist (``-n auto``, the README's test command) each worker process runs numba on
one thread unless ``NUMBA_NUM_THREADS`` says otherwise: the workers already share the
machine's cores, and OpenMP threads of several processes on the same cores wait on each other.
It has to be set before numba is imported, which this file is loaded before.
"""

import os

if os.environ.get("PYTEST_XDIST_WORKER"):
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
