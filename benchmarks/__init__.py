"""Benchmarks of pde_powder (run one with ``python -m benchmarks NAME``)."""

import os

# BLAS threads (scipy's GMRES, numpy's dot products) and numba's OpenMP workers would share
# the cores: on the 2-core machine the 2 mm paper box ran 6x slower with both threaded
# (Simulation.run limits BLAS to one thread itself; this covers the kernels the benchmarks
# call directly). Only effective before numpy is first imported; benchmarks record it.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")
