"""Benchmarks of pde_powder (run one with ``python -m benchmarks NAME``)."""
