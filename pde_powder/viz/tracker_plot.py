"""Plots of tracker series: the live plot of a run and ``pde-powder trackers --plot``."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def plot_series(series: dict, out: str | Path, title: str = "") -> bool:
    """Draw one panel per tracker of ``series`` (name -> (times in s, values); the values
    as trackers record them, flattened into columns by
    :func:`pde_powder.io.tracker_records.flatten`) into the PNG ``out``. Trackers without a
    numeric column are left out. Returns False when nothing was drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pde_powder.io.tracker_records import SCALAR, flatten

    panels = []
    for name, (times, values) in series.items():
        rows = [flatten(v) for v in values]
        cols = list(dict.fromkeys(c for r in rows for c in r))
        if not cols or not len(times):
            continue
        panels.append((name, np.asarray(times, dtype=float),
                       {c: np.array([r.get(c, np.nan) for r in rows]) for c in cols}))
    if not panels:
        return False
    fig, axes = plt.subplots(len(panels), 1, figsize=(7, 2.2 * len(panels) + 0.6),
                             sharex=True, squeeze=False)
    for ax, (name, t, cols) in zip(axes[:, 0], panels):
        for col, y in list(cols.items())[:12]:  # a legend of more lines is unreadable
            ax.plot(t, y, ".-", ms=3, label=name if col == SCALAR else col)
        ax.set_ylabel(name)
        finite = np.concatenate([y[np.isfinite(y)] for y in cols.values()])
        if finite.size and finite.min() > 0 and finite.max() > 1e3 * finite.min():
            ax.set_yscale("log")  # e.g. stable_dt: limits decades apart
        if len(cols) > 1:
            ax.legend(fontsize=6, ncol=3)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("t (s)")
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return True
