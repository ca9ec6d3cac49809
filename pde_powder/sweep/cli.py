"""``pde-powder sweep``: the command-line form of :class:`~pde_powder.sweep.Sweep`."""

from __future__ import annotations

import argparse
import tomllib
from pathlib import Path

USAGE = """\
pde-powder sweep SCENE --vary KEY=V1,V2,... [--vary ...] [--zip] --out DIR
                 [--set KEY=VALUE ...] [--observable NAME ...] [--window S]
                 [--jobs N] [--dask ADDRESS | --dask local] [--retry-failed] [--quiet]

SCENE is a built-in scene, a scene TOML file, or a sweep file (TOML with the base scene,
[vary] and observables; --vary, --zip and --observable then add to or replace its own).
The variants are every combination of the --vary lists (--zip: paired element by element).
Values are parsed as --set values are, split at top-level commas: quote them for the
shell, e.g. --vary 'grid.cells=[3,12,4],[5,20,7]'. DIR gets one HDF5 file per variant,
sweep.json, sweep.csv, sweep.toml and plots/. A rerun skips the finished variants and
continues unfinished ones; --retry-failed also reruns the failed ones."""


def add_parser(sub) -> None:
    """Add the ``sweep`` subcommand to the subparsers ``sub`` of ``pde-powder``."""
    s = sub.add_parser("sweep", help="run a parameter sweep of a scene (local pool or dask)",
                       description=USAGE,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    s.add_argument("scene", help="built-in scene, scene TOML file or sweep file")
    s.add_argument("--vary", action="append", default=[], metavar="KEY=V1,V2,...",
                   help="a varied key and its values (repeatable)")
    s.add_argument("--zip", action="store_true", help="pair the --vary lists instead of "
                   "taking every combination")
    s.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="fixed override of the base scene (repeatable)")
    s.add_argument("--observable", action="append", default=None, metavar="NAME",
                   help="observable to measure (repeatable; e.g. centre_eps, "
                        "dead_zone_height:0.05, tracker:max_speed:last)")
    s.add_argument("--window", type=float, default=None,
                   help="averaging window of the observables, s (default: the wall period)")
    s.add_argument("--out", required=True, help="output folder")
    s.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    s.add_argument("--dask", default=None, metavar="ADDRESS",
                   help="run on a dask.distributed scheduler at ADDRESS, or 'local' for a "
                        "LocalCluster of --jobs workers")
    s.add_argument("--retry-failed", action="store_true", help="rerun failed variants")
    s.add_argument("--quiet", action="store_true", help="no progress line")
    s.set_defaults(func=cmd_sweep)


def _is_sweep_file(path: str) -> bool:
    p = Path(path)
    if not p.is_file():
        return False
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError:
        return False
    return "vary" in data or "variants" in data or isinstance(data.get("scene"), (str, dict))


def cmd_sweep(args) -> int:
    """Run ``pde-powder sweep``; exit 0 when every variant finished, 1 when some failed
    (they are in the table with their errors)."""
    from ..scene import SceneError
    from .driver import Sweep
    from .spec import parse_vary, read_sweep_file

    if args.jobs < 1:
        raise SceneError(f"--jobs {args.jobs}: must be at least 1")
    vary = parse_vary(args.vary)
    if _is_sweep_file(args.scene):
        kw = read_sweep_file(args.scene)
        if args.set:
            from .spec import base_scene
            kw["scene"] = base_scene(kw["scene"], args.set)
        if vary:
            kw["vary"], kw["variants"] = {**kw["vary"], **vary}, None
        kw["zip"] = kw["zip"] or args.zip
    else:
        kw = {"scene": args.scene, "set": args.set, "vary": vary, "zip": args.zip}
    if args.observable:
        kw["observables"] = args.observable
    if args.window is not None:
        kw["window"] = args.window
    sweep = Sweep(**kw)
    result = sweep.run(args.out, jobs=args.jobs, dask=args.dask,
                       retry_failed=args.retry_failed, progress=not args.quiet)
    done = sum(r["status"] == "done" for r in result.rows)
    print(f"{args.out}: {done} of {len(result.rows)} variants done ({len(result.ran)} run, "
          f"{len(result.skipped)} skipped as finished); table {Path(args.out) / 'sweep.csv'}")
    for r in result.failed:
        print(f"  {r['name']}: {r['status']}: {r.get('error')}")
    return 0 if not result.failed else 1
