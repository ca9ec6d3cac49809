"""Parameter sweeps: a base scene, its variants, one process per variant, one table.

Modules by job: ``spec`` (variants from ``vary`` lists and their names, the sweep file),
``observables`` (the registry of measured numbers), ``measures`` (the measurements the
studies share), ``worker`` (one variant in one process), ``runner`` (the local pool, dask,
the progress line), ``table`` (sweep.json, sweep.csv, plots), ``driver`` (the
:class:`Sweep`), ``cli`` (``pde-powder sweep``). Importing this package imports neither
numba nor py-pde.
"""

from .driver import Sweep, SweepResult, output_complete
from .observables import OBSERVABLES, RunContext, register_observable
from .spec import read_sweep_file

__all__ = ["OBSERVABLES", "RunContext", "Sweep", "SweepResult", "output_complete",
           "read_sweep_file", "register_observable"]
