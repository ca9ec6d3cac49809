"""Frozen linear systems of the paper box's semi-implicit steps, captured from a run and
rebuilt for ``python -m benchmarks preconditioners``.

``python -m benchmarks preconditioners --capture [--tiny]`` runs ``paper-box`` (2 mm, the
scene's defaults) to just past its first wall switch and writes, for the steps starting at
or after each of :data:`CAPTURE_TIMES`, the GMRES systems of their first
:data:`ITERATES` Picard iterates to ``SYSTEMS_DIR/<grid>-t<time>-it<k>.npz``: the state at
the step's start, t and the step (s), the frozen face arrays (mu, kap, r), the right-hand
side and the first guess. :func:`refine` makes a 1 mm system from a 2 mm one (the state
interpolated onto 28 x 224 x 51 cells, the viscosities of that state).
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict
from pathlib import Path

import numpy as np

from pde_powder.physics import fv_kernel as K
from pde_powder.physics import viscous_ops as V
from pde_powder.scene.builtins import T
from pde_powder.simulation import Simulation
from pde_powder.stepping import krylov
from pde_powder.stepping import nonlinear as NL
from pde_powder.stepping.options import NonlinearOptions

from .fine_grid import _scene

SYSTEMS_DIR = Path(os.environ.get("PRECOND_SYSTEMS", "/tmp/precond-systems"))
#: impulsive start (third step), mid-stroke, just after the first wall switch (s)
CAPTURE_TIMES = (1e-4, T / 4, T / 2)
ITERATES = (1, 3)
GRID_2MM, GRID_1MM = [14, 112, 26], [28, 224, 51]


def _tag(grid) -> str:
    return "x".join(str(n) for n in grid)


def capture(grid=None, times=CAPTURE_TIMES, iterates=ITERATES, out=SYSTEMS_DIR) -> list[Path]:
    """Run ``paper-box`` on ``grid`` to past the last of ``times`` and save the systems
    (module docstring); returns the files written."""
    grid = list(GRID_2MM if grid is None else grid)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    pending = sorted(times)
    written: list[Path] = []
    ctx: dict = {}
    solve0, gmres0 = NL.ViscousStep.solve, krylov.gmres

    def solve(self, state_data, t, dt, last_resort, rate_guess=None):
        ctx.update(step=self, state=state_data.copy(), t=t, dt=dt, it=0,
                   on=bool(pending) and t >= pending[0])
        try:
            return solve0(self, state_data, t, dt, last_resort, rate_guess)
        finally:
            if ctx["on"] and ctx["it"] >= max(iterates):
                pending.pop(0)
            ctx["on"] = False

    def gmres(matvec, psolve, b, x0, **kw):
        if ctx.get("on"):
            ctx["it"] += 1
            if ctx["it"] in iterates:
                step = ctx["step"]
                path = out / f"{_tag(grid)}-t{ctx['t']:.4f}-it{ctx['it']}.npz"
                np.savez(path, state=ctx["state"], t=ctx["t"], dt=ctx["dt"], b=b, x0=x0,
                         vx=step.faces[0], vy=step.faces[1], vz=step.faces[2],
                         grid=np.array(grid), options=json.dumps(asdict(step.opts)))
                written.append(path)
                print(f"  captured {path.name} (dt {ctx['dt']:.3g} s)", flush=True)
        return gmres0(matvec, psolve, b, x0, **kw)

    NL.ViscousStep.solve, krylov.gmres = solve, gmres
    try:
        t_end = max(times) + 0.02
        Simulation(_scene(grid, t_end), progress=False).run()
    finally:
        NL.ViscousStep.solve, krylov.gmres = solve0, gmres0
    return written


class System:
    """A captured system rebuilt: ``matvec``, ``b``, ``x0``, ``rtol``, and what a
    preconditioner's ``update`` takes (``eps0``, ``faces``, ``scale``, ``extra``),
    with ``layers`` (the stick rows) and ``step`` (the :class:`ViscousStep`)."""

    def __init__(self, path=None, *, data=None):
        d = dict(np.load(path)) if data is None else data
        self.name = Path(path).stem if path is not None else d.get("name", "system")
        self.grid = [int(n) for n in d["grid"]]
        opts = json.loads(str(d["options"]))
        opts = NonlinearOptions(**{k: v for k, v in opts.items() if k in
                                   NonlinearOptions.__dataclass_fields__})
        sim = Simulation(_scene(self.grid, T / 16), progress=False)
        self.step_grid = sim.grid
        self.step = step = NL.ViscousStep(sim.pde, sim.grid, opts, {})
        self.state, self.t, self.dt = d["state"], float(d["t"]), float(d["dt"])
        self.scale = self.dt / step.mat[K.MAT_RHO_S]
        self.eps0 = self.state[0]
        t1 = self.t + 0.5 * self.dt
        rhs0, grad_div, self.extra = step._explicit_part(self.state, self.t, self.dt, self.scale)
        x0 = d.get("x0")
        if x0 is None:  # a refined state: the first Picard iterate from v^n
            x0 = self.state[1:].copy()
            trial = np.concatenate([self.eps0[None], x0])
            V.face_viscosities(trial, t1, step.dx, step.mat, step.kind, step.par, *step.faces)
        else:
            for face, name in zip(step.faces, ("vx", "vy", "vz")):
                face[...] = d[name]
        self.faces = step.faces
        b = rhs0 + self.scale * V.viscous_force_into(step.zeros, t1, step.dx, step.kind,
                                                     step.par, *step.faces, *step.work)
        self.layers = step.layers.at(self.eps0, t1)
        self.layers.fix_rhs(b)
        self.b = b.ravel()
        self.b_mismatch = (float(np.abs(self.b - d["b"]).max() / np.abs(d["b"]).max())
                           if "b" in d else 0.0)
        self.x0 = np.asarray(x0, dtype=float).ravel()
        self.matvec = self.layers.operator(step._operator(self.eps0, self.scale, t1, grad_div))
        self.rtol = step.rtol
        self.restart = opts.gmres_restart


def refine(path, grid=GRID_1MM) -> dict:
    """The data of a :class:`System` on ``grid`` from the 2 mm system in ``path``: its
    start state interpolated (trilinear, cell centres) and no face arrays (the System
    computes them from that state)."""
    from scipy.ndimage import zoom

    d = dict(np.load(path))
    state = d["state"]
    factors = [1.0] + [g / n for g, n in zip(grid, state.shape[1:])]
    fine = zoom(state, factors, order=1, mode="nearest", grid_mode=True)
    return {"state": fine, "t": d["t"], "dt": d["dt"], "grid": np.array(grid),
            "options": d["options"], "name": f"{_tag(grid)}-t{float(d['t']):.4f}-refined"}


def captured(grid=None, out=SYSTEMS_DIR) -> list[Path]:
    """The captured files of ``grid`` (default 2 mm) in ``out``, by time and iterate."""
    return sorted(Path(out).glob(f"{_tag(GRID_2MM if grid is None else grid)}-t*.npz"))
