"""A long run in pieces: the paper box run one piece at a time, each continuing the last.

What it shows
    How a run too long for one sitting is done: ``paper-box`` (uncapped powder,
    adaptive semi-implicit stepper) to ``--t-end`` in pieces of ``--piece``
    seconds of simulated time. The first piece starts from the hydrostatic
    state and writes ``long-run.h5``. Every later piece is
    ``Simulation(scene, "long-run.h5", resume=True)``: it starts from the last
    stored state and appends to the same file. After each piece the script
    prints the piece's simulated span and wall time, and the file's
    ``segments`` (one entry per piece, with its solver counts). A piece stopped
    with Ctrl-C closes the file with ``stop_reason`` "interrupted"; rerunning
    the script continues from the last stored state. The same works from the
    command line: ``pde-powder run paper-box --out long-run.h5 --resume``.

How to run
    python examples/long_run_in_pieces.py --cells 5 40 9         # a quick look: 2T in 4 pieces
    python examples/long_run_in_pieces.py                        # the scene's 2 mm grid
    python examples/long_run_in_pieces.py --cells 28 224 51      # the paper's 1 mm grid (hours)
    python examples/long_run_in_pieces.py --t-end 7.04 --piece 1.76   # four periods

How long it takes
    ``--cells 5 40 9`` (two periods in pieces of T/2): 10.3 s of solver time
    in the four pieces, against 12.4 s for the unbroken run (on the 2-core VM
    of the benchmarks, one thread, the numba kernels cached).
    Each piece restarts the adaptive step small, which costs a few extra
    steps. The 2 mm grid: about the unbroken run's 7.6 minutes on the 2-core
    machine (``docs/benchmarks.md``, "Fine grid"; not timed in pieces).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from pde_powder.io import read_output
from pde_powder.scene import load_scene
from pde_powder.scene import override_strings as as_overrides
from pde_powder.simulation import Simulation

SCENE = "paper-box"
T = 1.76  #: wall period (s)


def setup(overrides: dict[str, object] | None = None, output="long-run.h5",
          resume: bool = False) -> Simulation:
    """The ``paper-box`` simulation of one piece.

    Args:
        overrides: dotted scene keys -> Python values; ``run.t_end`` is the piece's end (s)
        output: the HDF5 file all pieces share
        resume: continue the run stored in ``output`` (every piece but the first)
    """
    scene = load_scene(SCENE, as_overrides(overrides))
    return Simulation(scene, output, progress=False, resume=resume)


def run_in_pieces(t_end: float, piece: float, overrides=None, output="long-run.h5",
                  log=print) -> list[dict]:
    """Run to ``t_end`` (s) in pieces of ``piece`` (s), resuming the file ``output`` if it
    already holds part of the run; returns the file's ``segments``."""
    output = Path(output)
    t = 0.0
    if output.exists():
        storage = read_output(output)
        t = float(storage.times[len(storage) - 1]) if len(storage) else 0.0
        storage.close()
    while t < t_end * (1 - 1e-12):
        t_next = min(t_end, t + piece)
        sim = setup({**(overrides or {}), "run.t_end": t_next}, output, resume=t > 0)
        start = time.perf_counter()
        sim.run()
        log(f"piece {sim.t_start:.4g} -> {t_next:.4g} s: {time.perf_counter() - start:.1f} s wall")
        t = t_next
    storage = read_output(output)
    segments = list(storage.info["segments"])
    storage.close()
    return segments


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cells", type=int, nargs=3, default=None, help="grid (default: scene's)")
    parser.add_argument("--t-end", type=float, default=2 * T, help="end time (s), default 2T")
    parser.add_argument("--piece", type=float, default=T / 2, help="piece length (s), default T/2")
    parser.add_argument("--out", default="long-run.h5", help="the shared output file")
    args = parser.parse_args(argv)
    overrides = {"grid.cells": args.cells} if args.cells else {}
    segments = run_in_pieces(args.t_end, args.piece, overrides, args.out)
    total = sum(s["wall_time_s"] for s in segments)
    print(f"{args.out}: {len(segments)} segments, {total:.1f} s wall in all")
    for s in segments:
        counts = ", ".join(f"{k} {s[k]}" for k in ("steps", "picard_total", "gmres_total") if k in s)
        print(f"  {s['t_start']:.4g} -> {s['t_end']:.4g} s: {s['wall_time_s']:.1f} s ({counts})")


if __name__ == "__main__":
    main()
