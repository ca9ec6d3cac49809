"""The wall study's markdown table and figures, from its records (``benchmarks.wall_study``)."""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np

from pde_powder.viz.deadzone import dead_zone
from pde_powder.viz.figures import _pyplot, fig_dead_zone, fig_speed_yz, fig_vx_plane
from pde_powder.viz.rundata import load_run, select_time

from . import wall_study as ws

COLUMNS = ("variant", "grid", "status", "run time (s)", "F / F_lim", "penetration y_lo / y_hi "
           "at H/4, H/2, 3H/4 (cm)", "bulk \\|v\\| mean / max (% v0)",
           "h(x) at 1 % v0 (cm): mean [min, max], triangle planes",
           "h(x) at 5 % v0 (cm): mean [min, max], triangle planes", "eps min - max",
           "command")


def _num(x, fmt="{:.3g}") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-" if x is None or math.isnan(x) else "inf"
    return fmt.format(x)


def _pen(rec) -> str:
    p = rec["penetration_cm"]
    return " / ".join(", ".join(v if isinstance(v, str) else _num(v, "{:.2g}")
                                for v in p[side].values())
                      for side in ("y_lo", "y_hi") if side in p)


def _dz(d) -> str:
    surf = sum(d["reaches_surface"])
    extra = f"; {surf} reach the surface" if surf else ""
    return (f"{d['mean_cm']:.2f} [{d['min_cm']:.2f}, {d['max_cm']:.2f}], "
            f"{d['triangle_planes']}/{d['planes']}{extra}")


def _force(wf) -> str:
    s = _num(wf.get("ratio"))
    if "wall_ratio" in wf:
        s += f" (wall {_num(wf['wall_ratio'])})"
    return s


def row(rec: dict) -> list[str]:
    """The table's cells of one record."""
    head = [rec["variant"], rec["grid"], rec["status"]]
    cmd = f"`{rec['command']}`"
    if rec["status"] != "ok":
        reason = rec.get("reason", "").replace("|", "\\|")
        return head + [_num(rec.get("wall_time_s"), "{:.0f}"), reason] + [""] * 5 + [cmd]
    b = rec["bulk_speed_over_v0"]
    return head + [f"{rec['wall_time_s']:.0f}", _force(rec["wall_force"]), _pen(rec),
                   f"{_num(100 * b['mean'], '{:.2g}')} / {_num(100 * b['max'], '{:.2g}')}",
                   _dz(rec["dead_zone"]["1%"]), _dz(rec["dead_zone"]["5%"]),
                   f"{rec['eps']['min']:.3f} - {rec['eps']['max']:.3f}", cmd]


def table(records: list[dict], grids=(ws.DEFAULT_GRID,)) -> str:
    """Markdown table: one row per record; a variant without a record on a grid of ``grids``
    gets a placeholder row with the command that makes it."""
    have = {(r["variant"], r["grid"]) for r in records}
    rows = [row(r) for r in records]
    for name in ws.VARIANTS:
        for g in grids:
            if (name, g) not in have:
                rows.append([name, g, "no record yet", "", "", "", "", "", "", "",
                             f"`{ws.command(name, g)}`"])
    order = {n: i for i, n in enumerate(ws.VARIANTS)}
    rows.sort(key=lambda r: (order.get(r[0], 99), list(ws.GRIDS).index(r[1])
                             if r[1] in ws.GRIDS else 99))
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def _png(fig) -> np.ndarray:
    plt = _pyplot()
    buf = io.BytesIO()
    try:
        fig.savefig(buf, format="png", dpi=100)
    finally:
        plt.close(fig)
    buf.seek(0)
    return plt.imread(buf)


def variant_figure(path, out_png: Path, title: str) -> Path:
    """Figs. 3 (v_x on z = 2.92 cm), 9 (|v| on YZ planes) and 12 (h(x) at 5 % and 1 % of
    v0) of the output file ``path`` in one image (Fig. 3 across the top, Figs. 9 and 12
    side by side below); Figs. 3 and 9 at the stored time nearest the middle of the last
    stroke (t_end - T/4)."""
    plt = _pyplot()
    run = load_run(path)
    i = select_time(run, float(run.times[-1]) - 0.25 * (run.period or 0.0))
    dz5, dz1 = (dead_zone(run, f) for f in (0.05, 0.01))
    f12 = fig_dead_zone(dz5)
    ax = f12.axes[0]
    ax.plot(100 * dz1.x, 100 * dz1.height, "s--", label="|v| < 1 % v0")
    ax.lines[0].set_label("|v| < 5 % v0")
    ax.legend(fontsize="small")
    ax.set_ylim(0.0, 100 * run.size[2] * 1.05)
    f3, f9, f12 = _png(fig_vx_plane(run, i)), _png(fig_speed_yz(run, i)), _png(f12)
    # Fig. 3 is long and flat (L / W = 8): across the top; Figs. 9 and 12 side by side below
    h_px, w_px = f9.shape[0] + f3.shape[0] * (f9.shape[1] + f12.shape[1]) / f3.shape[1], \
        f9.shape[1] + f12.shape[1] * f9.shape[0] / f12.shape[0]
    fig = plt.figure(figsize=(w_px / 100, h_px / 100 + 0.4))
    grid = fig.add_gridspec(2, 2, height_ratios=[h_px - f9.shape[0], f9.shape[0]],
                            width_ratios=[f9.shape[1], w_px - f9.shape[1]])
    panels = ((grid[0, :], f3), (grid[1, 0], f9), (grid[1, 1], f12))
    for spec, im in panels:
        a = fig.add_subplot(spec)
        a.imshow(im)
        a.axis("off")
    fig.suptitle(title)
    fig.tight_layout()
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
    return out_png


def figures(records: list[dict], out_dir) -> list[Path]:
    """:func:`variant_figure` for every ``ok`` record whose output file is present."""
    out = []
    for rec in records:
        path = Path(rec.get("output", ""))
        if rec["status"] == "ok" and path.is_file():
            out.append(variant_figure(path, Path(out_dir) / f"{rec['variant']}-{rec['grid']}.png",
                                      f"{rec['variant']} ({rec['grid']}): {rec['note']}"))
    return out
