"""Command line: ``pde-powder scene | run | checkpoint | plot | sweep``.

    pde-powder scene NAME [--set KEY=VALUE ...]  print a built-in scene as TOML
    pde-powder scene --list                      list the built-in scenes
    pde-powder run SCENE [--set KEY=VALUE ...] [--out FILE.h5 | --no-out] [--quiet]
                         [--overwrite | --resume]
                                                 run; an existing FILE.h5 is refused
                                                 unless --overwrite (replace it) or
                                                 --resume (continue the run it holds)
    pde-powder run SCENE --explain               print terms, operators, trackers, what is
                                                 stored; no run
    pde-powder checkpoint FILE.h5 CKPT.h5        keep only the last state (to continue
                                                 with run --out CKPT.h5 --resume)
    pde-powder plot FILE.h5 [--time T] [--out DIR] [--threshold F]
    pde-powder sweep SCENE --vary KEY=V1,V2 ... --out DIR [--jobs N] [--dask ADDRESS]
                                                 a parameter sweep (pde-powder sweep -h);
                                                 exit 1 when a variant failed
    pde-powder trackers | info | export | movie FILE.h5 ...
                                                 tracker series, what a file holds, the
                                                 ParaView sidecar, a movie of a plane
                                                 (pde_powder/cli_output.py)

Exit codes: 0 done, 2 bad input (named in the message), 3 unstable run (output kept),
4 stopped at the wall-clock limit (run.wall_limit, --wall-limit; output kept and
resumable), 130 stopped by Ctrl-C or SIGTERM (output kept; the message gives the command
that continues it). Quote --set values for your shell, e.g. --set 'grid.cells=[6,40,9]'.
"""

from __future__ import annotations

import argparse
import json
import logging
import shlex
import sys
from pathlib import Path


def _cmd_scene(args) -> int:
    from .scene import builtin_scene, builtin_scene_names, load_scene, scene_to_toml

    if args.list or not args.name:
        for name in builtin_scene_names():
            print(f"{name:14s} {builtin_scene(name).description.splitlines()[0]}")
        return 0
    print(scene_to_toml(load_scene(args.name, args.set)), end="")
    return 0


def _cmd_run(args) -> int:
    from .scene import SceneError, load_scene

    scene = load_scene(args.scene, args.set)  # validates before anything compiles
    from .cli_output import live_options
    from .simulation import RunInterrupted, Simulation

    out = None if args.no_out else (args.out if args.out is not None else f"{scene.name}.h5")
    if args.resume and out is None:
        raise SceneError("--resume: needs the output file to continue (drop --no-out)")
    if args.resume and args.overwrite:
        raise SceneError("--resume and --overwrite: choose one (continue the file or "
                         "replace it)")
    sim = Simulation(scene, out, progress=False if args.quiet else None, resume=args.resume,
                     overwrite=args.overwrite or args.explain,  # --explain writes nothing
                     **live_options(args, scene))
    out = sim.output  # None as well when diagnostics.fields = []
    if args.explain:
        print(sim.explain())
        return 0
    if not args.quiet:
        lim = ", ".join(f"{k} {v:.3g} s" for k, v in sim.limits.items())
        print(f"scene {scene.name}: grid {sim.grid.shape}, stepper {sim.stepper.name}, "
              f"dt {sim.dt:.4g} s (limits: {lim})", file=sys.stderr)
    try:
        result = sim.run()
    except RunInterrupted as err:
        if err.output is None:
            raise
        what = "run interrupted" if type(err) is RunInterrupted else str(err).split(";")[0]
        raise type(err)(f"{what}; output so far kept in {err.output}. "
                        f"Continue it with --resume:\n  {resume_command(args, err.output)}",
                        err.output) from None
    summary = {
        "scene": scene.name,
        "output": str(out) if out is not None else None,
        "grid": list(sim.grid.shape),
        "dt_s": result.dt,
        "wall_time_s": round(result.wall_time, 3),
        "t_start_s": sim.t_start,
        "t_final_s": result.info.get("controller", {}).get("t_final"),
        **result.info.get("counts", {}),
    }
    for name, tr in result.trackers.items():
        if tr.values:
            last = tr.values[-1]
            summary[name] = last.tolist() if hasattr(last, "tolist") else last
    print(json.dumps(summary, indent=1, default=str))
    return 0


def resume_command(args, out) -> str:
    """The shell command that continues the run of ``args`` from its output ``out``."""
    words = ["pde-powder", "run", args.scene]
    for item in args.set:
        words += ["--set", item]
    words += ["--out", str(out), "--resume"]
    if args.quiet:
        words.append("--quiet")
    return shlex.join(words)


def _cmd_plot(args) -> int:
    from .io import OutputLayoutError
    from .viz import make_all_figures

    out_dir = Path(args.out) if args.out else Path(args.file).with_suffix("")
    try:
        paths = make_all_figures(args.file, out_dir, time=args.time, threshold=args.threshold)
    except OutputLayoutError as err:
        print(f"pde-powder: error: {err}", file=sys.stderr)
        return 2
    for p in paths:
        print(p)
    return 0


def _cmd_checkpoint(args) -> int:
    from .io import OutputLayoutError, write_checkpoint
    from .scene import SceneError

    try:
        t = write_checkpoint(args.file, args.out)
    except OutputLayoutError as err:
        raise SceneError(f"checkpoint: {err}") from err
    print(f"{args.out}: the state at t = {t:.6g} s of {args.file}, to continue with "
          f"'pde-powder run SCENE --out {args.out} --resume'")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``pde-powder``."""
    p = argparse.ArgumentParser(prog="pde-powder", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("scene", help="print a built-in scene as TOML (or --list them)")
    s.add_argument("name", nargs="?", help="built-in scene name or TOML file")
    s.add_argument("--list", action="store_true", help="list the built-in scenes")
    s.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="dotted-key override, e.g. grid.cells=[14,112,26]")
    s.set_defaults(func=_cmd_scene)

    r = sub.add_parser("run", help="run a scene file or built-in scene")
    r.add_argument("scene", help="built-in scene name or TOML file")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="dotted-key override (repeatable), e.g. run.t_end=0.5")
    r.add_argument("--out", help="HDF5 output file (default: SCENE_NAME.h5); an existing "
                   "file is refused unless --overwrite or --resume is given")
    r.add_argument("--no-out", action="store_true",
                   help="write no output file (trackers still run)")
    r.add_argument("--explain", action="store_true",
                   help="print which terms, boundary operators, trackers and output (fields, "
                        "planes, interval) the scene uses and why, then exit without running")
    r.add_argument("--resume", action="store_true",
                   help="continue the run stored in the output file from its last state to "
                        "run.t_end (raise it with --set run.t_end=...), appending to the file")
    r.add_argument("--overwrite", action="store_true",
                   help="replace an existing output file")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    from .cli_output import add_output_commands, add_run_options

    add_run_options(r)
    r.set_defaults(func=_cmd_run)

    c = sub.add_parser("checkpoint", help="copy a run's output file keeping only its last "
                       "state (small, to keep and to continue with run --resume)")
    c.add_argument("file", help="HDF5 file written by 'pde-powder run' (full states)")
    c.add_argument("out", help="the checkpoint file to write")
    c.set_defaults(func=_cmd_checkpoint)

    q = sub.add_parser("plot", help="draw the paper's figures from a stored run")
    q.add_argument("file", help="HDF5 file written by 'pde-powder run'")
    q.add_argument("--time", type=float, default=None, help="time (s) to plot (default: last)")
    q.add_argument("--out", help="output folder (default: next to FILE)")
    q.add_argument("--threshold", type=float, default=0.05,
                   help="dead zone: |v| below this fraction of v0 over the last period")
    q.set_defaults(func=_cmd_plot)

    from .sweep.cli import add_parser as add_sweep_parser  # pde-powder sweep
    add_sweep_parser(sub)
    add_output_commands(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code (2 for bad input, 3 for an unstable run, 130 for
    a run stopped by Ctrl-C, its output kept)."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    from .diagnostics.trackers import SimulationUnstable
    from .scene import SceneError

    try:
        return args.func(args)
    except SceneError as err:
        print(f"pde-powder: error: {err}", file=sys.stderr)
        return 2
    except SimulationUnstable as err:
        print(f"pde-powder: {err}", file=sys.stderr)
        return 3
    except KeyboardInterrupt as err:
        print(f"pde-powder: {err or 'interrupted'}", file=sys.stderr)
        return getattr(err, "exit_code", 130)  # 4: the wall-clock limit (WallLimitReached)


if __name__ == "__main__":
    sys.exit(main())
