"""What every benchmark does at its end: time, load, table, JSON and plot."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

from .stepper_comparison import _json_safe


def finish(name: str, results: dict, out_dir, plot, table=None, *, t0: float | None = None,
           load0=None) -> dict:
    """Record ``total_s`` (from ``t0``, perf_counter s) and the load averages (from
    ``load0``) when given, print ``table(results)``, write ``NAME.json`` and draw
    ``plot(results, NAME.png)`` in ``out_dir``; returns ``results``."""
    out_dir = Path(out_dir)
    if t0 is not None:
        results["total_s"] = time.perf_counter() - t0
    if load0 is not None:
        # the machine may be shared: record its load at the start and the end
        results["load_avg_start"], results["load_avg_end"] = load0, list(os.getloadavg())
    if table is not None:
        table(results)
    json_path = out_dir / f"{name}.json"
    json_path.write_text(json.dumps(_json_safe(results), indent=2), encoding="utf-8")
    png = out_dir / f"{name}.png"
    plot(results, png)
    print(f"wrote {json_path} and {png} ({results.get('total_s', float('nan')):.1f} s)")
    return results
