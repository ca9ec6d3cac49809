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
    "euler": 400,  # measured 298
    "runge-kutta": 600,  # measured 443
    "adams-bashforth": 500,  # measured 378
    "semi-implicit": 1_350,  # measured 1021 (GMRES's Krylov vectors dominate)
}
"""dict: run.stepper -> peak resident memory per grid cell (bytes) of a run, with a
margin of about 1.3 over the measured value. Measured with ``python -m
pde_powder.preflight``: in one process per stepper, a warm-up run on 8^3 cells
(compiles), then the peak resident memory (VmHWM, reset before) of a few steps of
``glycerin-box`` on 60^3 cells minus the resident memory before them, per cell; the
semi-implicit stepper adaptive, with GMRES and the default preconditioner."""

BASE_BYTES = 400 * 2**20
"""int: memory (bytes) of the interpreter, py-pde, numba and the compiled kernels that a
run takes whatever its grid (measured as above: 250-370 MiB before the measured run)"""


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
    folder must exist and take a new file, and the file, when it exists, be writable."""
    path = Path(path)
    if path.is_dir():
        raise SceneError(f"--out {path}: is a folder, not a file")
    if path.exists() and not os.access(path, os.W_OK):
        raise SceneError(f"--out {path}: the file cannot be written (no permission)")
    if append:
        return
    folder = path.parent
    if not folder.exists():
        raise SceneError(f"--out {path}: the folder {folder} does not exist (make it first)")
    if not folder.is_dir():
        raise SceneError(f"--out {path}: {folder} is not a folder")
    # /proc, /sys and read-only mounts pass os.access: create a file there to know
    probe = folder / f".{path.name}.probe-{os.getpid()}"
    try:
        with open(probe, "wb"):
            pass
    except OSError as err:
        raise SceneError(f"--out {path}: cannot write in {folder} ({err.strerror})") from None
    probe.unlink(missing_ok=True)


def check_overwrite(path: str | Path) -> None:
    """Refuse to replace an existing output file (SceneError naming the file and the
    flags that allow it)."""
    path = Path(path)
    if path.exists():
        raise SceneError(
            f"--out {path}: the file exists; pass --overwrite to replace it or --resume to "
            "continue the run it holds (Simulation(..., overwrite=True) / resume=True)")


def _rss_kib(field: str) -> int:
    """VmRSS or VmHWM (peak) of this process in KiB, from /proc/self/status."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    raise OSError(f"{field} not in /proc/self/status")


def _measure(stepper: str, n: int = 60) -> None:  # pragma: no cover - see BYTES_PER_CELL
    import warnings

    from .diagnostics import SimulationUnstable
    from .scene import load_scene
    from .simulation import Simulation

    def run(cells):
        extra = [f"grid.cells=[{cells},{cells},{cells}]", "run.t_end=1e-4",
                 "run.save_every=1e-4", f'run.stepper="{stepper}"',
                 "diagnostics.progress=false"]
        if stepper != "semi-implicit":
            extra += ["run.adaptive=false", "run.dt=2e-5"]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sim = Simulation(load_scene("glycerin-box", extra), None)
            try:
                sim.run()
            except SimulationUnstable:  # the arrays were allocated all the same
                pass

    run(8)  # compiles (a peak of its own): not counted
    base = _rss_kib("VmRSS")
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")  # resets VmHWM to the current RSS (Linux >= 4.0)
    run(n)
    peak = _rss_kib("VmHWM")
    print(f"{stepper}: {(peak - base) * 1024 / n**3:.0f} bytes per cell "
          f"({n}^3 cells; {base / 1024:.0f} MiB before the run)")


if __name__ == "__main__":  # pragma: no cover
    import subprocess
    import sys

    if len(sys.argv) > 1:
        _measure(sys.argv[1])
    else:
        for name in BYTES_PER_CELL:  # one process each: ru_maxrss is a peak
            subprocess.run([sys.executable, "-m", "pde_powder.preflight", name], check=False)
