"""Benchmarks of pde_powder (run one with ``python -m benchmarks NAME``)."""

import os

# numba's OpenMP threading layer otherwise spins its workers between parallel regions;
# on a loaded machine that stalled every region by milliseconds (measured: 2 threads
# 50-500x slower than 1 on small grids). It only takes effect if set before numba's
# first parallel launch in this process; benchmarks record the value they ran with.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
