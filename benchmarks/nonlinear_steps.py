"""Single semi-implicit steps of the paper box, solved every way: nonlinear method x first
guess x Picard tolerance x preconditioner, side by side on the captured steps.

``python -u -m benchmarks nonlinear_steps [--tiny]``

The steps are those of :mod:`.precond_systems` (``python -m benchmarks preconditioners
--capture`` stores them): the 2 mm steps at the impulsive start, mid-stroke (T/4) and
just after the first wall switch (T/2), and with ``--refine`` the 1 mm mid-stroke one.
Each is solved from its stored start state by :class:`~pde_powder.stepping.nonlinear.
ViscousStep` with

- ``nonlinear``: ``picard`` or ``newton`` (``auto`` is ``newton`` on a step without a
  failure before it);
- the first guess: ``previous`` (v^n) or ``extrapolated`` (v^n + dt times the previous
  step's rate, recovered from the stored first iterate);
- ``picard_tol``: 1e-3 (the default), 3e-3, 1e-2;
- the preconditioner: ``sgs``, ``gmg``.

Reported per solve: nonlinear and GMRES iterations, wall time, and the step's error
against a reference solve (Picard, ``picard_tol`` 1e-7): max |v - v_ref| relative to
max |v_ref - v^n| (the step's change) and to max |v_ref|. Writes ``nonlinear_steps.json``.
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from pde.solvers.base import ConvergenceError

from pde_powder.stepping.nonlinear import ViscousStep

from . import precond_systems as PS
from ._common import finish

METHODS = ("picard", "newton")
GUESSES = ("previous", "extrapolated")
TOLERANCES = (1e-3, 3e-3, 1e-2)
PRECONDITIONERS = ("sgs", "gmg")


def _solve(system, guess, **opts) -> dict:
    step = ViscousStep(system.step.pde, system.step_grid, replace(system.step.opts, **opts),
                       {})
    data = system.state.copy()
    t0 = time.perf_counter()
    try:
        step.solve(data, system.t, system.dt, False, guess)
        ok = True
    except ConvergenceError:
        ok = False
    return {"wall_s": time.perf_counter() - t0, "ok": ok,
            "iterations": step.stats["picard_total"] if ok else -1,
            "gmres": step.stats["gmres_total"], "state": data}


def run(tiny: bool = False, out_dir="benchmarks/results", refine=False) -> dict:
    """Solve every captured step every way; returns the dict written to the JSON."""
    t0, load0 = time.perf_counter(), list(os.getloadavg())
    if tiny:
        folder = Path(out_dir) / "precond-systems-tiny"
        paths = PS.capture([4, 16, 6], times=(1e-4,), iterates=(1,), out=folder)
    else:
        paths = [p for p in PS.captured() if p.stem.endswith("it1")]
    systems = [PS.System(p) for p in paths]
    if refine and not tiny:
        systems += [PS.System(data=PS.refine(p)) for p in paths if "0.4400" in p.stem]
    rows = []
    for system in systems:
        v0 = system.state[1:]
        x0 = system.x0.reshape(v0.shape)
        rate = (x0 - v0) / system.dt  # the stored first iterate is v^n + dt rate_prev
        guesses = {"previous": None, "extrapolated": rate if np.abs(rate).max() > 0 else None}
        ref = _solve(system, guesses["extrapolated"], picard_tol=1e-7, picard_max=200,
                     nonlinear="picard", preconditioner="sgs")["state"]
        change = max(float(np.abs(ref[1:] - v0).max()), 1e-300)
        vmax = max(float(np.abs(ref[1:]).max()), 1e-300)
        for pc in PRECONDITIONERS:
            for method in METHODS:
                for guess in GUESSES:
                    for tol in TOLERANCES:
                        load = os.getloadavg()[0]
                        r = _solve(system, guesses[guess], picard_tol=tol, nonlinear=method,
                                   preconditioner=pc)
                        err = float(np.abs(r.pop("state")[1:] - ref[1:]).max())
                        r.update(system=system.name, preconditioner=pc, nonlinear=method,
                                 guess=guess, picard_tol=tol, err_over_change=err / change,
                                 err_over_vmax=err / vmax, load=load)
                        rows.append(r)
                        print(f"  {system.name:28s} {pc:4s} {method:6s} {guess:12s} tol {tol:.0e}: "
                              f"{r['iterations']:3d} it, {r['gmres']:5d} GMRES, "
                              f"{r['wall_s']:6.2f} s, err {r['err_over_change']:.1e} of the "
                              f"change, {r['err_over_vmax']:.1e} of max|v| (load {load:.1f})",
                              flush=True)
    out = {"benchmark": "nonlinear_steps", "tiny": bool(tiny), "rows": rows}
    os.makedirs(out_dir, exist_ok=True)
    return finish("nonlinear_steps", out, out_dir, plot, t0=t0, load0=load0)


def plot(out: dict, path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in out["rows"] if r["picard_tol"] == TOLERANCES[0]]
    labels = [f"{r['system'][-14:]}\n{r['preconditioner']} {r['nonlinear']} {r['guess'][:4]}"
              for r in rows]
    fig, ax = plt.subplots(figsize=(max(6, 0.35 * len(rows)), 3.5))
    ax.bar(range(len(rows)), [r["gmres"] for r in rows])
    ax.set_xticks(range(len(rows)), labels, rotation=90, fontsize=5)
    ax.set_ylabel(f"GMRES iterations of the step (picard_tol {TOLERANCES[0]:g})")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv, tiny: bool = False, out_dir="benchmarks/results") -> int:
    """Command line (module docstring)."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks nonlinear_steps")
    parser.add_argument("--refine", action="store_true", help="add the 1 mm step")
    args = parser.parse_args(argv)
    run(tiny, out_dir, refine=args.refine)
    return 0
