"""``python -m benchmarks NAME [--tiny] [--out DIR] [OPTIONS]``: run a named benchmark.

A benchmark module with a ``main(argv, tiny=, out_dir=)`` takes its own OPTIONS (e.g.
``python -m benchmarks wall_study --variant as-written``); the others take none."""

from __future__ import annotations

import argparse
import importlib

BENCHMARKS = ("semi_implicit", "fine_grid", "kernels", "tolerance", "linear_solver", "nonlinear", "stepper_comparison", "throughput", "scaling", "reduced_terms", "stability", "wellposedness", "work_precision", "openfoam_peer", "sensitivity", "storage", "wall_study", "sweep_overhead", "output_records", "roofline", "mu_i_device", "preconditioners", "nonlinear_steps")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__)
    parser.add_argument("name", choices=BENCHMARKS, help="benchmark to run")
    parser.add_argument("--tiny", action="store_true",
                        help="tiny grids, short runs, fewer repeats (a smoke test)")
    parser.add_argument("--out", default="benchmarks/results",
                        help="folder for the JSON and PNG (default: benchmarks/results)")
    args, rest = parser.parse_known_args(argv)
    module = importlib.import_module(f"benchmarks.{args.name}")
    if hasattr(module, "main"):
        return module.main(rest, tiny=args.tiny, out_dir=args.out)
    if rest:
        parser.error(f"unrecognized arguments: {' '.join(rest)}")
    module.run(tiny=args.tiny, out_dir=args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
