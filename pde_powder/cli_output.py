"""The output commands of ``pde-powder`` and the live options of ``run``.

    pde-powder trackers FILE.h5 [--plot OUT.png] [--csv OUT.csv]
                                  print the stored tracker series as CSV (or plot them)
    pde-powder info FILE.h5       scene, grid, stored times, how the run ended, segments,
                                  wall time, solver counts, versions
    pde-powder export FILE.h5 --xdmf [--csv]
                                  write the ParaView sidecar FILE.xdmf (and the tracker
                                  CSV) for a file written without them
    pde-powder movie FILE.h5 --field vx --plane z=2.92cm [--fps N] --out m.mp4 | m.gif
    pde-powder run SCENE ... [--live [NAMES]] [--live-plot FILE.png] [--wall-limit 2h]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

def add_run_options(r) -> None:
    """The ``--live``, ``--live-plot`` and ``--wall-limit`` options of ``run``."""
    r.add_argument("--live", nargs="?", const="all", default=None, metavar="NAMES",
                   help="print a line per tracker interval: t, dt, the trackers' values "
                        "(comma-separated names, e.g. max_speed,mass_drift,probes; default: "
                        "all but instability_guard and solver_stats) and the solver counts")
    r.add_argument("--live-plot", default=None, metavar="FILE.png",
                   help="keep a PNG of the tracker series up to date while the run goes")
    r.add_argument("--wall-limit", default=None, metavar="DURATION",
                   help='stop cleanly before this much wall time ("2h", "90m", "3600s" or '
                        "seconds; default run.wall_limit), keeping the output resumable; "
                        "exit code 4")


def live_options(args, scene) -> dict:
    """Simulation keyword arguments of the ``run`` options (SceneError for bad values,
    before anything is compiled)."""
    from .scene import SceneError
    from .scene.validate_output import parse_duration

    out = {}
    live = getattr(args, "live", None)
    if live is not None:
        names = [n.strip() for n in live.split(",") if n.strip()]
        if not names:
            raise SceneError("--live: give tracker names separated by commas, or none")
        known = list(scene.diagnostics.trackers) + (["probes"] if scene.diagnostics.probes
                                                     else [])
        missing = [n for n in names if n not in known and names != ["all"]]
        if missing:
            raise SceneError(f"--live: {', '.join(missing)} is not among the run's trackers; "
                             f"choose from {', '.join(known)} (diagnostics.trackers, "
                             "diagnostics.probes) or give none")
        out["live"] = "all" if names == ["all"] else names
    if getattr(args, "live_plot", None):
        path = Path(args.live_plot)
        if not path.parent.exists():
            raise SceneError(f"--live-plot: folder {str(path.parent)!r} does not exist")
        out["live_plot"] = path
    if getattr(args, "wall_limit", None) is not None:
        out["wall_limit"] = parse_duration("--wall-limit", _number_or_text(args.wall_limit))
    return out


def _number_or_text(text: str):
    try:
        return float(text)
    except ValueError:
        return text


def _check_file(path) -> Path:
    from .scene import SceneError

    path = Path(path)
    if not path.is_file():
        raise SceneError(f"{path}: no such output file")
    return path


def _cmd_trackers(args) -> int:
    from .io.tracker_records import csv_text, read_tracker_records
    from .scene import SceneError

    path = _check_file(args.file)
    series = read_tracker_records(path)
    if not series:
        raise SceneError(f"{path}: holds no tracker records")
    if args.plot:
        from .viz.tracker_plot import plot_series

        plot_series({n: (s.times, [dict(zip(s.columns, row)) for row in
                                   zip(*s.columns.values())] if s.columns else [])
                     for n, s in series.items()}, args.plot, title=str(path))
        print(args.plot)
    text = csv_text(series)
    if args.csv:
        Path(args.csv).write_text(text, encoding="utf-8")
        print(args.csv)
    elif not args.plot:
        sys.stdout.write(text)
    return 0


def info_text(path) -> str:
    """What ``pde-powder info`` prints about the output file ``path``."""
    import h5py

    from .io.tracker_records import GROUP

    with h5py.File(path, "r") as f:
        attrs = {}
        for key, value in f.attrs.items():
            try:
                attrs[key] = json.loads(value)
            except (TypeError, ValueError):
                attrs[key] = value
        times = f["times"][:min(f["times"].shape[0], f["data"].shape[0])]
        shape = f["data"].shape
        trackers = sorted(f[GROUP]) if GROUP in f else []
    scene = attrs.get("scene_toml", "")
    name = next((line.split("=", 1)[1].strip().strip('"') for line in scene.splitlines()
                 if line.startswith("name")), "?")
    cells = next((line.split("=", 1)[1].strip() for line in scene.splitlines()
                  if line.startswith("cells")), "?")
    lines = [f"file: {path}",
             f"scene: {name}, grid.cells = {cells}, layout {attrs.get('layout', 'state')}, "
             f"fields {', '.join(attrs.get('fields', []))}, data {tuple(shape)}"]
    if len(times):
        lines.append(f"stored times: {len(times)}, first {times[0]:.6g} s, last "
                     f"{times[-1]:.6g} s")
    else:
        lines.append("stored times: none")
    if "stop_reason" in attrs:
        lines.append(f"ended: {attrs['stop_reason']} (successful: "
                     f"{str(attrs.get('successful')).lower()}, t_final {attrs.get('t_final')} s)")
    else:
        lines.append("ended: not marked (the run is still going, or was killed)")
    for k, seg in enumerate(attrs.get("segments", [])):
        counts = ", ".join(f"{key} {seg[key]}" for key in ("steps", "rejected", "picard_total",
                                                         "gmres_total") if key in seg)
        lines.append(f"segment {k}: t {seg.get('t_start')} -> {seg.get('t_end')} s, stored "
                     f"to {seg.get('t_stored')} s, wall {seg.get('wall_time_s', 0):.1f} s"
                     + (f", {counts}" if counts else ""))
    if "wall_time_s" in attrs:
        total = sum(s.get("wall_time_s", 0) for s in attrs.get("segments", []))
        lines.append(f"wall time: {total:.1f} s over all segments "
                     f"(last {attrs['wall_time_s']:.1f} s)")
    if attrs.get("counts"):
        lines.append("solver counts: " + ", ".join(f"{k} {v}" for k, v in attrs["counts"].items()))
    if "stepper" in attrs:
        lines.append(f"stepper: {attrs['stepper']}, initial dt {attrs.get('dt')} s")
    if trackers:
        lines.append("tracker records: " + ", ".join(trackers))
    lines.append("versions: " + ", ".join(f"{k} {v}" for k, v in attrs.get("versions", {}).items()))
    lines.append(f"created: {attrs.get('created', '?')}")
    return "\n".join(lines) + "\n"


def _cmd_info(args) -> int:
    sys.stdout.write(info_text(_check_file(args.file)))
    return 0


def _cmd_export(args) -> int:
    from .io.tracker_records import read_tracker_records, write_csv
    from .io.xdmf import export_xdmf
    from .scene import SceneError

    path = _check_file(args.file)
    if not (args.xdmf or args.csv):
        raise SceneError("export: choose what to write: --xdmf and/or --csv")
    if args.xdmf:
        print(export_xdmf(path))
    if args.csv:
        if not read_tracker_records(path):
            raise SceneError(f"{path}: holds no tracker records")
        print(write_csv(path))
    return 0


def _cmd_movie(args) -> int:
    from .viz.movie import make_movie

    path = _check_file(args.file)
    out = make_movie(path, args.out, field=args.field, plane=args.plane, fps=args.fps)
    print(out)
    return 0


def add_output_commands(sub) -> None:
    """The ``trackers``, ``info``, ``export`` and ``movie`` subcommands."""
    t = sub.add_parser("trackers", help="print or plot the tracker series stored in a file")
    t.add_argument("file", help="HDF5 file written by 'pde-powder run'")
    t.add_argument("--plot", metavar="OUT.png", help="plot the series into a PNG")
    t.add_argument("--csv", metavar="OUT.csv", help="write the CSV to a file, not stdout")
    t.set_defaults(func=_cmd_trackers)

    i = sub.add_parser("info", help="what an output file holds and how its run ended")
    i.add_argument("file", help="HDF5 file written by 'pde-powder run'")
    i.set_defaults(func=_cmd_info)

    e = sub.add_parser("export", help="write a file's ParaView sidecar (.xdmf) or tracker CSV")
    e.add_argument("file", help="HDF5 file written by 'pde-powder run'")
    e.add_argument("--xdmf", action="store_true", help="write FILE.xdmf (adds the views)")
    e.add_argument("--csv", action="store_true", help="write FILE.trackers.csv")
    e.set_defaults(func=_cmd_export)

    m = sub.add_parser("movie", help="a movie of a field on a plane over the stored states")
    m.add_argument("file", help="HDF5 file written by 'pde-powder run' (states or planes)")
    m.add_argument("--field", default="vx", choices=("eps", "vx", "vy", "vz", "speed"),
                   help="eps, a velocity component or |v| (default vx)")
    m.add_argument("--plane", required=True, metavar="AXIS=VALUE",
                   help="the cell layer containing AXIS=VALUE, e.g. z=2.92cm, y=0.1m, x=3mm "
                        "(a number alone is in m)")
    m.add_argument("--fps", type=float, default=10.0, help="frames per second (default 10)")
    m.add_argument("--out", required=True, help="the movie: .mp4 (ffmpeg of imageio-ffmpeg) "
                   "or .gif")
    m.set_defaults(func=_cmd_movie)
