"""GMRES preconditioners side by side on frozen linear systems of the paper box.

``python -u -m benchmarks preconditioners [--tiny] [--capture] [--refine] [--repeats N]``

The systems are those of :mod:`.precond_systems`: ``--capture`` first runs the 2 mm
``paper-box`` to just past its first wall switch (about 3-6 minutes on the 2-core machine)
and stores the systems of the first and third Picard iterate of the steps at the
impulsive start, mid-stroke (T/4) and just after the switch (T/2) in
``/tmp/precond-systems`` (``PRECOND_SYSTEMS`` overrides); without it the stored ones are
used. ``--refine`` adds 1 mm systems (28 x 224 x 51 cells): the mid-stroke and
after-switch start states interpolated, with the viscosities of that state.
Tiny (the CI test): captures on 4 x 16 x 6 cells for its first steps, 1 repeat.

For every system and preconditioner, in one process: setup time, GMRES iterations to the
stepper's tolerance (``rtol`` of the step's Picard solves, restart 10, the stepper's
:func:`~pde_powder.stepping.krylov.gmres`), solve time, time per iteration, their sum (the
cost of a Picard iteration's linear algebra when the setup is redone every iterate), the
relative difference of the solution from SGS's and its true residual; medians over the
repeats (the preconditioners take turns within each repeat), with ``os.getloadavg()``
before each solve (the machine is shared, so the iteration counts are the load-independent
figure). ``--only sgs,gmg-z`` and ``--match 0.4400`` select preconditioners and systems. Preconditioners:

- ``sgs``: the stepper's block symmetric Gauss-Seidel;
- ``gmg-z``, ``gmg-zy``, ``gmg-z-V10``: :mod:`pde_powder.stepping.multigrid` with z-line,
  z- and y-line smoothing, and z-lines without post-smoothing;
- ``amg``: the stepper's Ruge-Stueben AMG per component on the compact operator;
- ``sa-rbm``: pyamg smoothed aggregation on the full assembled vector operator (viscous
  part probed column by column, grad-div blocks, stick rows) with the six rigid-body
  modes as near-null space (node-major BSR 3x3 blocks), one V-cycle per application
  (on the first iterate's 2 mm systems only: its setup takes about 25 s there).

Writes ``preconditioners.json`` and ``preconditioners.png``.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numba
import numpy as np
import scipy.sparse as sp

from pde_powder.stepping import krylov
from pde_powder.stepping.preconditioners import PRECONDITIONERS, GMGPreconditioner

from . import precond_systems as PS
from ._common import finish
from .stepper_comparison import machine_info

TINY_GRID = [4, 16, 6]


class _GMG(GMGPreconditioner):
    def __init__(self, shape, dx, bc_kind, axes="z", post=True, coarsest=None):
        super().__init__(shape, dx, bc_kind)
        self.axes, self.post = axes, post
        if coarsest is not None:
            self.coarsest = coarsest


def assemble_operator(system) -> sp.csr_matrix:
    """The system's full operator (3n x 3n, component-major) from its matvec: the viscous
    part probed with 27 colours per component (its stencil reaches one cell along each
    axis), minus the grad-div blocks, with the stick rows."""
    step, shape = system.step, tuple(system.grid)
    n = int(np.prod(shape))
    t1 = system.t + 0.5 * system.dt
    visc = step._operator(system.eps0, system.scale, t1, None)
    idx = np.indices(shape).reshape(3, -1)
    colour = (idx[0] % 3) * 9 + (idx[1] % 3) * 3 + idx[2] % 3
    rows, cols, vals = [], [], []
    offsets = np.array([(a, b, c) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1)])
    for comp in range(3):
        for col in range(27):
            cells = np.flatnonzero(colour == col)
            e = np.zeros(3 * n)
            e[comp * n + cells] = 1.0
            y = visc(e).reshape(3, n)
            for off in offsets:
                nb = idx[:, cells] + off[:, None]
                ok = np.all((nb >= 0) & (nb < np.array(shape)[:, None]), axis=0)
                # periodic axes wrap
                nb = np.mod(nb, np.array(shape)[:, None])
                p = np.ravel_multi_index(tuple(nb), shape)
                for rc in range(3):
                    v = y[rc, p]
                    keep = (v != 0.0) & (ok | _periodic_ok(step, off))
                    rows.append(rc * n + p[keep])
                    cols.append(comp * n + cells[keep])
                    vals.append(v[keep])
    A = sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(3 * n, 3 * n)).tocsr()
    A.sum_duplicates()
    if system.step.pops is not None:
        gd = _grad_div_matrix(system)
        A = (A - gd).tocsr()
    layers = system.layers
    if layers.arrays is not None:
        A = A.tolil()
        A[layers.idx, :] = 0.0
        A[layers.idx, layers.idx] = layers.d
        A = A.tocsr()
    return A


def _periodic_ok(step, off) -> bool:
    from pde_powder.physics.wall_rules import BC_PERIODIC
    return all(o == 0 or step.kind[2 * a] == BC_PERIODIC for a, o in enumerate(off))


def _grad_div_matrix(system) -> sp.csr_matrix:
    step = system.step
    stiff = step.pde.pressure_stiffness(system.eps0)
    theta = step.opts.pressure_theta
    gd = step.pops.grad_div(system.eps0, stiff, theta * theta * system.dt * system.scale)
    kd = sp.diags(gd.k.ravel())
    return sp.vstack([sp.hstack([step.pops.G[a] @ kd @ gd.D[b] for b in range(3)])
                      for a in range(3)]).tocsr()


def rigid_body_modes(shape, dx) -> np.ndarray:
    """(3n, 6) node-major: 3 translations and 3 rotations about the box centre (m)."""
    centres = [(np.arange(m) + 0.5 - m / 2) * d for m, d in zip(shape, dx)]
    X, Y, Z = (a.ravel() for a in np.meshgrid(*centres, indexing="ij"))
    n = X.size
    B = np.zeros((n, 3, 6))
    for c in range(3):
        B[:, c, c] = 1.0
    B[:, 0, 3], B[:, 1, 3] = -Y, X
    B[:, 1, 4], B[:, 2, 4] = -Z, Y
    B[:, 0, 5], B[:, 2, 5] = Z, -X
    return B.reshape(3 * n, 6)


class SARigidBody:
    """pyamg smoothed aggregation on the assembled vector operator (module docstring)."""

    name = "sa-rbm"

    def __init__(self, system):
        self.system = system
        self.setups = 0

    def update(self, *_args) -> None:
        import pyamg

        system = self.system
        A = assemble_operator(system)
        n = A.shape[0] // 3
        self.perm = np.arange(3 * n).reshape(3, n).T.ravel()  # node-major -> comp-major
        A_node = A[self.perm][:, self.perm].tobsr(blocksize=(3, 3))
        B = rigid_body_modes(tuple(system.grid), system.step.dx)
        self.ml = pyamg.smoothed_aggregation_solver(A_node, B=B, strength="symmetric",
                                                    max_coarse=300)
        self.M = self.ml.aspreconditioner(cycle="V")
        self.setups += 1

    def apply(self, r):
        out = np.empty_like(r)
        out[self.perm] = self.M.matvec(np.ascontiguousarray(r[self.perm]))
        return out


def variants(tiny: bool):
    """(name, factory(system)) of the preconditioners compared."""
    coarsest = 16 if tiny else None

    def std(name):
        return lambda s: PRECONDITIONERS[name](tuple(s.grid), s.step.dx, s.step.kind)

    def gmg(axes, post=True):
        return lambda s: _GMG(tuple(s.grid), s.step.dx, s.step.kind, axes, post, coarsest)

    return [("sgs", std("sgs")), ("gmg-z", gmg("z")), ("gmg-zy", gmg("zy")),
            ("gmg-z-V10", gmg("z", False)), ("amg", std("amg")), ("sa-rbm", SARigidBody)]


def _sa_rbm_here(system, tiny: bool) -> bool:
    """sa-rbm's setup (probing and pyamg) takes about 25 s on the 2 mm grid: measured on
    the first Picard iterate of the 2 mm systems only (every system in tiny mode)."""
    return tiny or (system.grid == PS.GRID_2MM and system.name.endswith("it1"))


def _solve_once(system, pc):
    """(setup s, solve s, GMRES iterations, solution, info) of one Picard iteration."""
    t0 = time.perf_counter()
    pc.update(system.eps0, system.faces, system.scale, system.extra)
    setup = time.perf_counter() - t0
    psolve = system.layers.preconditioner(pc.apply)
    count = [0]

    def callback(_):
        count[0] += 1

    t0 = time.perf_counter()
    x, info = krylov.gmres(system.matvec, psolve, system.b, system.x0, rtol=system.rtol,
                           restart=system.restart, maxiter=200, callback=callback)
    return setup, time.perf_counter() - t0, count[0], x, info


def measure(system, makes: dict, repeats: int) -> dict:
    """Setup and solve of each preconditioner of ``makes`` (name -> factory) on one system:
    the preconditioners take turns within each repeat (so that a change of the machine's
    load hits them alike), after one untimed warm-up round (the first call loads the
    compiled kernels); medians over ``repeats``. {name: row}."""
    pcs = {name: make(system) for name, make in makes.items()}
    samples = {name: [] for name in pcs}
    for _ in range(repeats + 1):
        for name, pc in pcs.items():
            la = os.getloadavg()[0]
            samples[name].append(_solve_once(system, pc) + (la,))
    rows = {}
    for name, runs in samples.items():
        runs = runs[1:]
        x, info = runs[-1][3], runs[-1][4]
        res = np.linalg.norm(system.b - system.matvec(x)) / np.linalg.norm(system.b)
        setup = float(np.median([r[0] for r in runs]))
        solve = float(np.median([r[1] for r in runs]))
        its = int(np.median([r[2] for r in runs]))
        rows[name] = {"setup_s": setup, "solve_s": solve, "iterations": its, "info": int(info),
                      "ms_per_iteration": 1e3 * solve / max(its, 1),
                      "per_picard_s": setup + solve, "residual": float(res), "x": x,
                      "load_1min": [r[5] for r in runs]}
    return rows


def run(tiny: bool = False, out_dir="benchmarks/results", *, capture=False, refine=False,
        repeats=3, only=None, match="") -> dict:
    """Capture (optionally) and compare; returns the dict written to the JSON. ``only``:
    the preconditioners to compare (default all); ``match``: only the systems whose name
    contains it."""
    t0, load0 = time.perf_counter(), list(os.getloadavg())
    if tiny:
        folder = Path(out_dir) / "precond-systems-tiny"
        paths = PS.capture(TINY_GRID, times=(1e-4,), iterates=(1, 2), out=folder)
        systems = [PS.System(p) for p in paths]
        repeats = 1
    else:
        if capture or not PS.captured():
            PS.capture()
        paths = [p for p in PS.captured() if match in p.stem]
        systems = [PS.System(p) for p in paths]
        if refine:
            for p in paths:
                if p.stem.endswith("it1") and "t0.0001" not in p.stem:
                    systems.append(PS.System(data=PS.refine(p)))
    rows = []
    for system in systems:
        makes = {name: make for name, make in variants(tiny)
                 if (only is None or name in only)
                 and (name != "sa-rbm" or _sa_rbm_here(system, tiny))}
        measured = measure(system, makes, repeats)
        ref = next(iter(measured.values()))["x"]
        for name, row in measured.items():
            x = row.pop("x")
            row.update(system=system.name, grid=system.grid, preconditioner=name,
                       dx_rel_sgs=float(np.abs(x - ref).max() / max(np.abs(ref).max(), 1e-300)))
            rows.append(row)
            print(f"  {system.name:32s} {name:8s} {row['iterations']:4d} its  setup "
                  f"{1e3 * row['setup_s']:8.1f} ms  solve {1e3 * row['solve_s']:8.1f} ms "
                  f"({row['ms_per_iteration']:6.2f} ms/it)  per Picard "
                  f"{1e3 * row['per_picard_s']:8.1f} ms  res {row['residual']:.1e}  "
                  f"dx {row['dx_rel_sgs']:.1e}  load {row['load_1min'][0]:.2f}", flush=True)
    os.makedirs(out_dir, exist_ok=True)
    out = {"benchmark": "preconditioners", "tiny": bool(tiny), "machine": machine_info(),
           "repeats": repeats, "numba_threads": numba.get_num_threads(), "rows": rows}
    return finish("preconditioners", out, out_dir, plot, t0=t0, load0=load0)


def plot(out: dict, path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = out["rows"]
    names = list(dict.fromkeys(r["preconditioner"] for r in rows))
    systems = list(dict.fromkeys(r["system"] for r in rows))
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.5))
    width = 0.8 / max(len(names), 1)
    for k, name in enumerate(names):
        its = [next((r["iterations"] for r in rows if r["system"] == s
                     and r["preconditioner"] == name), 0) for s in systems]
        cost = [next((1e3 * r["per_picard_s"] for r in rows if r["system"] == s
                      and r["preconditioner"] == name), 0) for s in systems]
        pos = np.arange(len(systems)) + k * width
        axes[0].bar(pos, its, width, label=name)
        axes[1].bar(pos, cost, width, label=name)
    for ax, label in zip(axes, ("GMRES iterations", "setup + solve (ms)")):
        ax.set_xticks(np.arange(len(systems)) + 0.4, systems, rotation=30, fontsize=6,
                      ha="right")
        ax.set_ylabel(label)
        ax.set_yscale("log")
    axes[0].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv, tiny: bool = False, out_dir="benchmarks/results") -> int:
    """Command line (module docstring)."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks preconditioners")
    parser.add_argument("--capture", action="store_true", help="capture the systems first")
    parser.add_argument("--refine", action="store_true", help="add 1 mm systems")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--only", help="comma-separated preconditioners (default: all)")
    parser.add_argument("--match", default="", help="only the systems whose name has this")
    args = parser.parse_args(argv)
    only = None if args.only is None else set(args.only.split(","))
    run(tiny, out_dir, capture=args.capture, refine=args.refine, repeats=args.repeats,
        only=only, match=args.match)
    return 0
