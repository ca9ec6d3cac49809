"""Checks of a run that need no compile: memory, the output path, an existing output.

Each raises :class:`~pde_powder.scene.SceneError` with a message that names the input
to change (the CLI prints it and exits 2), before any array of the grid is allocated.

Run ``python -m pde_powder.preflight`` to measure the bytes per cell of each stepper
again (see :data:`BYTES_PER_CELL`).
"""

from __future__ import annotations

import os
from pathlib import Path

from .scene import SceneError

BYTES_PER_CELL = {
    "euler": 3_400,
    "runge-kutta": 4_600,
    "adams-bashforth": 3_700,
    "semi-implicit": 9_500,
}
"""dict: run.stepper -> peak resident memory per grid cell (bytes) of a run, with a
margin of about 1.3 over the measured value. Measured with ``python -m
pde_powder.preflight`` (peak ``ru_maxrss`` of a 40 x 40 x 40 grid minus that of a
10 x 10 x 10 grid of ``paper-box``, a few steps, in one process per stepper; the
semi-implicit stepper adaptive, with GMRES and the default preconditioner)."""

BASE_BYTES = 400 * 2**20
"""int: memory (bytes) of the interpreter, py-pde, numba and the compiled kernels that a
run takes whatever its grid (measured as above: about 330 MiB on the small grid)"""


def available_memory() -> int | None:
    """Bytes of memory a new run can use: ``MemAvailable`` of /proc/meminfo, else the
    physical memory (os.sysconf); None when neither is known."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def estimate_bytes(n_cells: int, stepper: str) -> int:
    """Peak memory (bytes) of a run of ``n_cells`` cells with ``stepper``."""
    per_cell = BYTES_PER_CELL.get(stepper, max(BYTES_PER_CELL.values()))
    return BASE_BYTES + per_cell * int(n_cells)


def _gib(n: float) -> str:
    return f"{n / 2**30:.3g} GiB"


def check_memory(cells, stepper: str, available: int | None = None) -> None:
    """Refuse a grid whose run would not fit in memory (SceneError naming grid.cells,
    the estimate and the available memory)."""
    n = 1
    for c in cells:
        n *= int(c)
    need = estimate_bytes(n, stepper)
    have = available_memory() if available is None else available
    if have is not None and need > have:
        raise SceneError(
            f"grid.cells = {list(cells)} ({n:.4g} cells) needs about {_gib(need)} of memory "
            f"with run.stepper = {stepper!r} ({BYTES_PER_CELL.get(stepper, 0)} bytes per "
            f"cell), more than the {_gib(have)} available: use fewer cells")


def check_output_path(path: str | Path, *, append: bool = False) -> None:
    """Refuse an output file that cannot be written (SceneError naming --out): its
    folder must exist (or be creatable) and be writable, and the file itself, when it
    exists, writable."""
    path = Path(path)
    if path.is_dir():
        raise SceneError(f"--out {path}: is a folder, not a file")
    if append:
        if path.exists() and not os.access(path, os.W_OK):
            raise SceneError(f"--out {path}: the file cannot be written (no permission)")
        return
    folder = path.parent
    existing = folder
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise SceneError(f"--out {path}: {existing} is not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise SceneError(f"--out {path}: the folder {existing} cannot be written")
    if existing != folder:  # the missing folders are made by open_output: try it now
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise SceneError(f"--out {path}: its folder cannot be made ({err.strerror})") from None
    if path.exists() and not os.access(path, os.W_OK):
        raise SceneError(f"--out {path}: the file cannot be written (no permission)")
    # /proc, /sys and read-only mounts pass os.access: try to create a file there
    probe = folder / f".{path.name}.pde-powder-probe-{os.getpid()}"
    try:
        with open(probe, "wb"):
            pass
    except OSError as err:
        raise SceneError(f"--out {path}: cannot write in {folder} ({err.strerror})") from None
    else:
        probe.unlink(missing_ok=True)


def check_overwrite(path: str | Path) -> None:
    """Refuse to replace an existing output file (SceneError naming the file and the
    flags that allow it)."""
    path = Path(path)
    if path.exists():
        raise SceneError(
            f"--out {path}: the file exists; pass --overwrite to replace it or --resume to "
            "continue the run it holds (Simulation(..., overwrite=True) / resume=True)")


def _measure(stepper: str) -> None:  # pragma: no cover - run by hand, see BYTES_PER_CELL
    import resource

    from .diagnostics import SimulationUnstable
    from .scene import load_scene
    from .simulation import Simulation

    peaks = []
    for n in (10, 40):
        extra = [f"grid.cells=[{n},{n},{n}]", "run.t_end=1e-4", "run.save_every=1e-4",
                 f'run.stepper="{stepper}"', "diagnostics.progress=false"]
        if stepper != "semi-implicit":
            extra += ["run.adaptive=false", "run.dt=2e-5"]
        try:
            Simulation(load_scene("paper-box", extra), None).run()
        except SimulationUnstable:  # the memory was allocated all the same
            pass
        peaks.append(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024)
    per_cell = (peaks[1] - peaks[0]) / (40**3 - 10**3)
    print(f"{stepper}: {per_cell:.0f} bytes per cell, {peaks[0] / 2**20:.0f} MiB at 10^3 cells")


if __name__ == "__main__":  # pragma: no cover
    import subprocess
    import sys

    if len(sys.argv) > 1:
        _measure(sys.argv[1])
    else:
        for name in BYTES_PER_CELL:  # one process each: ru_maxrss is a peak
            subprocess.run([sys.executable, "-m", "pde_powder.preflight", name], check=False)
