"""The sweep's table: ``sweep.json`` and ``sweep.csv`` (one row per variant) and the plots
of each observable against each varied key.

Both files are written whole to a temporary file and renamed over the old one, after
every finished variant, so a stopped sweep leaves a complete table of what finished.
Non-finite numbers: JSON has none, so both files write ``inf`` / ``-inf`` as strings and
NaN as null (an empty CSV cell).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from pathlib import Path

TABLE_JSON, TABLE_CSV, PLOTS = "sweep.json", "sweep.csv", "plots"
FIXED_COLUMNS = ("name", "status")
TAIL_COLUMNS = ("wall_time_s", "steps", "error")


def json_value(v):
    """``v`` as JSON holds it: inf as ``"inf"``, NaN as None, numpy scalars as Python."""
    if isinstance(v, dict):
        return {k: json_value(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [json_value(x) for x in v]
    if hasattr(v, "item") and not isinstance(v, (str, bytes)):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None if math.isnan(v) else ("inf" if v > 0 else "-inf")
    return v


def number(v) -> float | None:
    """A table value back as a float (``"inf"`` -> inf), None for a missing one."""
    if v is None or v == "":
        return None
    return float(v)


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file renamed over it (fsync'ed)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def read_table(folder: str | Path) -> dict | None:
    """``folder/sweep.json`` (None if absent)."""
    path = Path(folder) / TABLE_JSON
    if not path.is_file():
        return None
    return json.loads(path.read_text(encoding="utf-8"))


def _cell(v) -> str:
    v = json_value(v)
    if v is None:
        return ""
    if isinstance(v, (list, dict)):
        return json.dumps(v)
    if isinstance(v, bool):
        return "true" if v else "false"
    return repr(v) if isinstance(v, float) else str(v)


def csv_text(keys, observables, rows) -> str:
    """The CSV table: name, status, the varied keys, the observables, wall time (s),
    steps, error."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([*FIXED_COLUMNS, *keys, *observables, *TAIL_COLUMNS])
    for r in rows:
        obs = r.get("observables") or {}
        w.writerow([r["name"], r["status"], *(_cell(r["overrides"].get(k)) for k in keys),
                    *(_cell(obs.get(o)) for o in observables),
                    *(_cell(r.get(c)) for c in TAIL_COLUMNS)])
    return buf.getvalue()


def write_table(folder: Path, header: dict, rows: list[dict]) -> None:
    """Write ``sweep.json`` (``header`` and the rows) and ``sweep.csv`` into ``folder``."""
    keys, observables = header["varied_keys"], header["observables"]
    counts = {}
    for r in rows:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    data = {**header, "counts": counts, "variants": rows}
    write_atomic(folder / TABLE_JSON, json.dumps(json_value(data), indent=1) + "\n")
    write_atomic(folder / TABLE_CSV, csv_text(keys, observables, rows))


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def plot_table(folder: Path, keys, observables, rows) -> list[Path]:
    """One PNG per observable in ``folder/plots``: a panel per varied key, the observable
    of the finished variants against the key's value (a line per combination of the other
    keys; values that are not numbers are placed in order, labelled)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    done = [r for r in rows if r["status"] == "done"]
    if not done or not keys:
        return []
    out_dir = Path(folder) / PLOTS
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for obs in observables:
        fig, axes = plt.subplots(1, len(keys), figsize=(4.2 * len(keys), 3.4), squeeze=False)
        for ax, key in zip(axes[0], keys):
            values = [r["overrides"].get(key) for r in done]
            numeric = all(_is_number(v) for v in values)
            labels = []
            for v in values:
                if _cell(v) not in labels:
                    labels.append(_cell(v))
            groups: dict[str, list] = {}
            for r, v in zip(done, values):
                other = ", ".join(f"{k.split('.')[-1]}={_cell(r['overrides'].get(k))}"
                                  for k in keys if k != key)
                y = number(json_value((r.get("observables") or {}).get(obs)))
                x = v if numeric else labels.index(_cell(v))
                groups.setdefault(other, []).append((x, math.nan if y is None else y))
            for other, pts in groups.items():
                pts.sort()
                ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-", label=other or None)
            if numeric and all(v > 0 for v in values) and max(values) > 20 * min(values):
                ax.set_xscale("log")
            if not numeric:
                ax.set_xticks(range(len(labels)))
                ax.set_xticklabels(labels, fontsize=7, rotation=20)
            ax.set_xlabel(key)
            ax.set_ylabel(obs)
            ax.grid(True, alpha=0.3)
            if len(groups) > 1:
                ax.legend(fontsize=6)
        fig.tight_layout()
        safe = "".join(c if c.isalnum() or c in "._-" else "_" for c in obs)
        path = out_dir / f"{safe}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        paths.append(path)
    return paths
