"""Per-call cost of the semi-implicit stepper's hot kernels, the parts of one GMRES iteration.

``python -m benchmarks kernels [--tiny]``

On ``paper-box`` at 1 mm (28 x 224 x 51, 319 872 cells; ``KERNELS_CELLS`` overrides the
grid), with the scene's initial eps and a smooth shear velocity of the wall speed's size,
the face viscosities and flow directions that velocity gives, and a step of
``DT_S``, each kernel is timed per call as :func:`benchmarks.throughput.side_by_side` does
(one untimed call, whose excess over the median is ``compile_s``, then ``REPEATS``
alternating batches of about ``BATCH_S`` s; the median batch gives s/call):

* ``face_viscosities``: the face viscosities (mu, kap) of a state, once per Picard
  iteration; ``face_tangents``: the same with the flow directions, once per Newton iteration;
* ``implicit_operator``: ``eps v - (dt/rho_s) f(v)`` with frozen viscosities (a Picard
  matvec); ``tangent_operator``: its Newton linearisation (a Newton matvec);
* ``grad_div``: the implicit-pressure term subtracted in every matvec;
* ``sgs``: the default preconditioner (one block symmetric Gauss-Seidel sweep);
* ``basis_dots``, ``subtract_projection``, ``add_combination``: the Gram-Schmidt and
  update sweeps of our GMRES at depth ``M`` (the mean depth of a restart-20 cycle is
  about 10), against their numpy twins (``*_numpy``) and against the memory bandwidth
  of a STREAM-like copy measured in the same run (``bound_fraction``: the bytes a sweep
  must move, (M + 1) vectors for the dots, M + 2 for the other two, over its time, as a
  fraction of that bandwidth).

``anderson_update``: Anderson's update of a Picard iterate (depth 4, once per Picard
iteration), with ``tall_lstsq_s`` the time of the tall least-squares solve it replaced.

``per_gmres_iteration_s`` adds up one Picard (implicit operator) and one Newton (tangent)
iteration from these parts: matvec, grad-div, SGS, dots and projection; compare it with the
wall time per GMRES iteration of a run (docs/benchmarks.md, "Fine grid").

``KERNELS_BASELINE=REV`` (a git revision) also times the same kernels as they were at REV,
side by side in the same batches: their modules are taken with ``git show REV:path``
into a temporary folder and imported under other names (uncached, so their first call
compiles). ``baseline`` then holds per kernel the time at REV, the speed-up and the largest
difference of the outputs (0 when only the speed changed).

Writes ``kernels.json`` and ``kernels.png`` (ms per call, with the baseline if any).
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numba
import numpy as np

from pde_powder.physics import pressure_ops as P
from pde_powder.physics import viscous_ops as V
from pde_powder.scene import load_scene
from pde_powder.scene.builtins import V0
from pde_powder.simulation import Simulation
from pde_powder.stepping import gauss_seidel as G
from pde_powder.stepping import krylov as K
from pde_powder.stepping.preconditioners import SGSPreconditioner

from ._common import finish
from .stepper_comparison import machine_info
from .throughput import bandwidth, side_by_side

FULL_CELLS, TINY_CELLS = [28, 224, 51], [3, 16, 5]
REPEATS, REPEATS_TINY = 7, 2
BATCH_S, BATCH_S_TINY = 0.3, 0.01
DT_S = 1e-3  #: step (s) in the operators' scale dt / rho_s and in the grad-div weight
M = 10  #: Gram-Schmidt depth
#: module -> path of the kernels a baseline revision supplies
BASELINE_MODULES = {"viscous_ops": "pde_powder/physics/viscous_ops.py",
                    "pressure_ops": "pde_powder/physics/pressure_ops.py",
                    "gauss_seidel": "pde_powder/stepping/gauss_seidel.py",
                    "krylov": "pde_powder/stepping/krylov.py"}


def load_baseline(rev: str) -> dict:
    """The kernel modules as they were at git revision ``rev`` (module name -> module).
    Their relative imports are made absolute (the helpers they import from the package
    are the working tree's) and their numba cache is off."""
    folder = Path(tempfile.mkdtemp(prefix="kernels_baseline_"))
    mods = {}
    for name, path in BASELINE_MODULES.items():
        src = subprocess.run(["git", "show", f"{rev}:{path}"], capture_output=True, text=True,
                             check=True).stdout
        package = ".".join(path.split("/")[:-1])
        parent = package.rsplit(".", 1)[0]
        src = re.sub(r"^from \.\.(\w)", rf"from {parent}.\1", src, flags=re.M)
        src = re.sub(r"^from \.(\w)", rf"from {package}.\1", src, flags=re.M)
        src = src.replace("cache=True", "cache=False")
        file = folder / f"baseline_{name}.py"
        file.write_text(src, encoding="utf-8")
        spec = importlib.util.spec_from_file_location(f"_kernels_baseline_{name}", file)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = mod  # numba resolves globals through the module
        spec.loader.exec_module(mod)
        mods[name] = mod
    return mods


def make_case(cells) -> dict:
    """Arrays of one semi-implicit matvec on ``paper-box`` with ``cells``."""
    sim = Simulation(load_scene("paper-box", [f"grid.cells=[{','.join(map(str, cells))}]"]),
                     progress=False)
    grid, pde = sim.grid, sim.pde
    dx, _, mat, kind, par = pde.kernel_args(grid)
    shape = grid.shape
    state = sim.state0.data.copy()
    x, _, z = (np.asarray(c) for c in np.meshgrid(*grid.axes_coords, indexing="ij"))
    lx, lz = grid.cuboid.size[0], grid.cuboid.size[2]
    # a shear layer across x that fades with depth: viscosities vary as in the device
    state[2] = V0 * np.cos(np.pi * x / lx) * (0.5 + 0.5 * z / lz)
    state[1] = 0.05 * V0 * np.sin(2 * np.pi * x / lx)
    faces, tangents = V.face_arrays(shape), V.tangent_arrays(shape)
    V.face_tangents(state, 0.0, dx, mat, kind, par, *faces, *tangents)
    eps = np.ascontiguousarray(state[0])
    scale = DT_S / pde.material.rho_s
    ops = P.PressureOperators(shape, dx, kind)
    gd = ops.grad_div(eps, pde.pressure_stiffness(eps), DT_S * scale)
    sgs = SGSPreconditioner(shape, dx, kind)
    sgs.update(eps, faces, scale, [-b for b in gd.diagonal_blocks()])
    rng = np.random.default_rng(7)
    n = 3 * eps.size
    return {"cells": list(cells), "shape": shape, "dx": dx, "kind": kind, "mat": mat,
            "par": par, "state": state, "par_h": V.homogeneous_bc_par(par), "faces": faces, "tangents": tangents,
            "eps": eps, "scale": scale, "grad_div": gd, "sgs": sgs,
            "y": rng.standard_normal((3,) + shape), "basis": rng.standard_normal((21, n)),
            "w": rng.standard_normal(n), "h": 1e-3 * rng.standard_normal(M),
            "x": np.zeros(n)}


def kernel_calls(c: dict, mods: dict) -> dict:
    """name -> (call, output array) for the kernels of ``mods`` (the working tree's or a baseline's
    viscous_ops, pressure_ops, gauss_seidel and krylov)."""
    Vm, Pm, Gm, Km = (mods[k] for k in ("viscous_ops", "pressure_ops", "gauss_seidel", "krylov"))
    shape, y = c["shape"], c["y"]
    work = Vm.force_buffers(shape)[:4]
    outs = {k: np.empty((3,) + shape) for k in ("implicit", "tangent", "sgs")}
    gd_out, q = np.zeros((3,) + shape), np.empty(shape)
    sgs, gd = c["sgs"], c["grad_div"]
    snap = np.empty((3,) + shape)
    coef = np.empty(M)
    w_sub, x_add = c["w"].copy(), c["x"].copy()
    common = (c["eps"], c["scale"], 0.0, c["dx"], c["kind"], c["par_h"], *c["faces"])
    # the face arrays of each call are views into one buffer, so one array holds the output
    n_faces = sum(a.size for a in V.face_arrays(shape))
    n_tangents = sum(a.size for a in V.tangent_arrays(shape))
    visc_buf, tang_buf = np.empty(n_faces), np.empty(n_faces + n_tangents)
    visc_views = _views(visc_buf, V.face_arrays(shape))
    tang_views = _views(tang_buf, V.face_arrays(shape) + V.tangent_arrays(shape))
    state_args = (c["state"], 0.0, c["dx"], c["mat"], c["kind"], c["par"])
    return {
        "face_viscosities": (lambda: Vm.face_viscosities(*state_args, *visc_views), visc_buf),
        "face_tangents": (lambda: Vm.face_tangents(*state_args, *tang_views), tang_buf),
        "implicit_operator": (lambda: Vm.implicit_operator_into(y, *common, *work,
                                                                outs["implicit"]),
                              outs["implicit"]),
        "tangent_operator": (lambda: Vm.tangent_operator_into(y, *common, *c["tangents"], *work,
                                                              outs["tangent"]),
                             outs["tangent"]),
        "grad_div": (lambda: Pm.grad_div_apply(y, gd.eps, gd.k, gd.ops.dx, gd.ops.periodic, q,
                                               gd_out, False), gd_out),
        "sgs": (lambda: Gm.block_sgs(y, sgs.inv_diag, *sgs.weights, sgs.periodic,
                                     min(sgs.blocks, shape[1]), outs["sgs"], snap),
                outs["sgs"]),
        "basis_dots": (lambda: Km.basis_dots(c["basis"], M, c["w"], coef), coef),
        "subtract_projection": (lambda: Km.subtract_projection(c["basis"], M, c["h"], w_sub),
                                None),
        "add_combination": (lambda: Km.add_combination(c["basis"], M, c["h"], x_add), None),
    }


def _views(buf: np.ndarray, like) -> list[np.ndarray]:
    """Contiguous views into ``buf``, one per array of ``like`` with its shape."""
    out, start = [], 0
    for a in like:
        out.append(buf[start:start + a.size].reshape(a.shape))
        start += a.size
    return out


def twin_calls(c: dict) -> dict:
    """The numpy twins of the Krylov sweeps, as ``*_numpy``."""
    coef = np.empty(M)
    w_sub, x_add = c["w"].copy(), c["x"].copy()
    return {"basis_dots_numpy": lambda: K.basis_dots_numpy(c["basis"], M, c["w"], coef),
            "subtract_projection_numpy": lambda: K.subtract_projection_numpy(c["basis"], M,
                                                                             c["h"], w_sub),
            "add_combination_numpy": lambda: K.add_combination_numpy(c["basis"], M, c["h"],
                                                                     x_add)}


def anderson_calls(c: dict) -> dict:
    """Anderson's update at depth 4 on a full history (the normal equations it uses), and the
    tall least squares beside it (np.linalg.lstsq on the n x k difference matrix)."""
    from pde_powder.stepping.semi_implicit import _anderson_update

    rng = np.random.default_rng(5)
    n = c["w"].size
    xs, fs = [rng.standard_normal(n) for _ in range(5)], [rng.standard_normal(n) for _ in range(5)]
    x, resid = rng.standard_normal(n), rng.standard_normal(n)

    def tall():
        dF = np.stack([b - a for a, b in zip(fs[:-1], fs[1:])], axis=1)
        dX = np.stack([b - a for a, b in zip(xs[:-1], xs[1:])], axis=1)
        gamma = np.linalg.lstsq(dF, resid, rcond=None)[0]
        return x + resid - (dX + dF) @ gamma

    return {"anderson_update": lambda: _anderson_update(x, x + resid, resid, xs[:4], fs[:4], 4),
            "anderson_update_tall_lstsq": tall}


def twin_agreement(c: dict) -> dict:
    """Relative max difference of each numba Krylov sweep from its numpy twin."""
    basis, w, h = c["basis"], c["w"], c["h"]
    out = {}
    a, b = np.empty(M), np.empty(M)
    K.basis_dots(basis, M, w, a)
    K.basis_dots_numpy(basis, M, w, b)
    out["basis_dots"] = float(np.abs(a - b).max() / np.abs(b).max())
    w1, w2 = w.copy(), w.copy()
    n1, n2 = K.subtract_projection(basis, M, h, w1), K.subtract_projection_numpy(basis, M, h, w2)
    out["subtract_projection"] = float(max(np.abs(w1 - w2).max() / np.abs(w2).max(),
                                           abs(n1 - n2) / n2))
    x1, x2 = w.copy(), w.copy()
    K.add_combination(basis, M, h, x1)
    K.add_combination_numpy(basis, M, h, x2)
    out["add_combination"] = float(np.abs(x1 - x2).max() / np.abs(x2).max())
    return out


def print_table(results: dict) -> None:
    base = results.get("baseline")
    head = f"{'kernel':<22} {'ms/call':>9} {'compile_s':>9}"
    if base:
        head += f" {'ms @' + base['rev']:>14} {'speed-up':>9} {'max diff':>9}"
    print(head)
    print("-" * len(head))
    for name, r in results["kernels"].items():
        line = f"{name:<22} {1e3 * r['s']:9.3f} {r['compile_s']:9.2f}"
        if base and name in base["kernels"]:
            b = base["kernels"][name]
            diff = "-" if b["max_abs_diff"] is None else f"{b['max_abs_diff']:.2g}"
            line += f" {1e3 * b['s']:14.3f} {b['speedup']:9.2f} {diff:>9}"
        print(line)
    it = results["per_gmres_iteration_s"]
    print(f"one GMRES iteration from these parts: Picard {1e3 * it['picard']:.1f} ms, "
          f"Newton {1e3 * it['newton']:.1f} ms ({results['threads']} threads)")


def plot(results: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(results["kernels"])
    base = results.get("baseline")
    pos = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(8, 4))
    width = 0.4 if base else 0.7
    ax.bar(pos, [1e3 * results["kernels"][k]["s"] for k in names], width, label="this code")
    if base:
        # Anderson's "before" is the tall least squares timed beside it
        before = [base["kernels"][k]["s"] if k in base["kernels"]
                  else results["kernels"][k].get("tall_lstsq_s", np.nan) for k in names]
        ax.bar(pos + width, [1e3 * b for b in before], width, label=f"at {base['rev']}")
    ax.set_xticks(pos + (width / 2 if base else 0), names, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("ms per call")
    ax.set_title(f"semi-implicit kernels on {results['cells']} cells, {results['threads']} "
                 "threads" + (" [tiny]" if results["tiny"] else ""))
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def run(tiny: bool = False, out_dir="benchmarks/results", *, cells=None, baseline=None) -> dict:
    """Time the kernels; returns the dict written to ``kernels.json``. ``cells`` and
    ``baseline`` (a git revision) default to ``KERNELS_CELLS`` / ``KERNELS_BASELINE``."""
    t0, load0 = time.perf_counter(), list(os.getloadavg())
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    if cells is None:
        env = os.environ.get("KERNELS_CELLS")
        cells = json.loads(env) if env else (TINY_CELLS if tiny else FULL_CELLS)
    baseline = baseline or os.environ.get("KERNELS_BASELINE") or None
    repeats, batch_s = (REPEATS_TINY, BATCH_S_TINY) if tiny else (REPEATS, BATCH_S)
    case = make_case(cells)
    current = {"viscous_ops": V, "pressure_ops": P, "gauss_seidel": G, "krylov": K}
    calls = kernel_calls(case, current)
    fns = {name: fn for name, (fn, _) in calls.items()}
    fns.update(twin_calls(case))
    fns.update(anderson_calls(case))
    base_calls = {}
    if baseline:
        base_calls = kernel_calls(case, load_baseline(baseline))
        fns.update({f"{name}@base": fn for name, (fn, _) in base_calls.items()})
    timed = side_by_side(fns, repeats, batch_s)
    n = case["basis"].shape[1]
    bw = bandwidth(8 * n, repeats)
    moved = {"basis_dots": (M + 1) * 8 * n, "subtract_projection": (M + 2) * 8 * n,
             "add_combination": (M + 2) * 8 * n}
    kernels = {}
    for name in calls:
        r = {k: timed[name][k] for k in ("s", "compile_s", "samples")}
        if name in moved:
            r["bound_fraction"] = moved[name] / r["s"] / bw["bound_Bps"]
            r["numpy_twin_s"] = timed[f"{name}_numpy"]["s"]
            r["speedup_vs_numpy"] = r["numpy_twin_s"] / r["s"]
        kernels[name] = r
    kernels["anderson_update"] = {k: timed["anderson_update"][k]
                                  for k in ("s", "compile_s", "samples")}
    kernels["anderson_update"]["tall_lstsq_s"] = timed["anderson_update_tall_lstsq"]["s"]
    parts = ("grad_div", "sgs", "basis_dots", "subtract_projection")
    rest = sum(kernels[k]["s"] for k in parts)
    results = {"benchmark": "kernels", "tiny": bool(tiny), "cells": list(cells),
               "n_cells": int(np.prod(cells)), "threads": numba.get_num_threads(),
               "gram_schmidt_depth": M, "dt_s": DT_S, "machine": machine_info(),
               "bandwidth": bw, "kernels": kernels, "twin_agreement": twin_agreement(case),
               "per_gmres_iteration_s": {
                   "picard": kernels["implicit_operator"]["s"] + rest,
                   "newton": kernels["tangent_operator"]["s"] + rest}}
    if baseline:
        rows = {}
        for name, (fn, out) in base_calls.items():
            diff = None
            if out is not None:
                fn()
                calls[name][0]()
                diff = float(np.abs(out - calls[name][1]).max())
            rows[name] = {"s": timed[f"{name}@base"]["s"],
                          "speedup": timed[f"{name}@base"]["s"] / kernels[name]["s"],
                          "max_abs_diff": diff}
        results["baseline"] = {"rev": baseline, "kernels": rows}
    return finish("kernels", results, out_dir, plot, print_table, t0=t0, load0=load0)
