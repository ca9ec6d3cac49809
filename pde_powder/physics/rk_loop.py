"""Compiled time loop of the classical Runge-Kutta method (RK4) around the fused rate.

:func:`rk4_advance` takes ``steps`` fixed steps of size ``dt`` in one compiled call, with
exactly the arithmetic of py-pde's ``RungeKuttaSolver`` fixed step (same stage order, same
operation order, so the two agree to the last bit): per step

    k1 = dt f(s, t), k2 = dt f(s + k1/2, t + dt/2), k3 = dt f(s + k2/2, t + dt/2),
    k4 = dt f(s + k3, t + dt), s <- s + (((k1 + 2 k2) + 2 k3) + k4) / 6.

Between two tracker times py-pde would call the rate from Python 4 times a step and copy
a FieldCollection each time; this loop calls it from compiled code with two work arrays,
which is what makes the time loop cost the kernel's time and not more.

The loop is part of every scene-specialised rate variant (:mod:`.rate_variants` appends
the text below the ``rate`` markers to the variant's source, so the loop calls the
variant's own ``evolution_rate`` and is cached on disk with it). Imported as it is, the
module's loop runs the full fused kernel (:func:`pde_powder.physics.fv_kernel.evolution_rate`);
its numpy twin is py-pde's own RK4 step with :func:`.fv_kernel.evolution_rate_np`, which the
tests compare it with.
"""

from __future__ import annotations

import numba
import numpy as np

# >>> rate (the variants use their own evolution_rate: this block is left out there)
from pde_powder.physics.fv_reduced import evolution_rate
# <<< rate


@numba.njit(cache=True)
def _stage(out, s, k, scale, dt):
    """out = s + scale * (dt * k) elementwise on flat views; returns dt * k in ``k``."""
    for i in range(s.size):
        ki = dt * k[i]
        k[i] = ki
        out[i] = s[i] + scale * ki


@numba.njit(cache=True)
def _accumulate(acc, k, weight, first):
    """acc = k (first) or acc + weight * k, elementwise on flat views."""
    for i in range(acc.size):
        acc[i] = k[i] if first else acc[i] + weight * k[i]


@numba.njit(cache=True)
def _finish(s, acc):
    """s = s + acc / 6 elementwise on flat views."""
    for i in range(s.size):
        s[i] = s[i] + acc[i] / 6.0


@numba.njit(cache=True)
def rk4_advance(state, t0, dt, steps, dx, gravity, mat, bc_kind, bc_par):
    """Advance ``state`` (4, nx, ny, nz; eps and v in m/s) in place by ``steps`` RK4 steps
    of ``dt`` (s) from ``t0`` (s); the other arguments are the rate's (:mod:`.fv_reduced`).

    Step n starts at ``t0 + n dt``, as in py-pde's fixed stepper. Returns 0 on a healthy
    run, else the count of steps taken up to and including the first whose new state holds
    a non-finite value (the loop stops there, leaving that state in ``state`` for the
    caller's guard).
    """
    s = state.copy()  # contiguous (py-pde may hand over a strided view); written back at the end
    flat = s.reshape(-1)
    stage = np.empty_like(s)
    stage_flat = stage.reshape(-1)
    acc = np.empty_like(flat)
    bad = 0
    for n in range(steps):
        t = t0 + n * dt
        k = evolution_rate(s, t, dx, gravity, mat, bc_kind, bc_par).reshape(-1)
        _stage(stage_flat, flat, k, 0.5, dt)
        _accumulate(acc, k, 1.0, True)
        k = evolution_rate(stage, t + 0.5 * dt, dx, gravity, mat, bc_kind, bc_par).reshape(-1)
        _stage(stage_flat, flat, k, 0.5, dt)
        _accumulate(acc, k, 2.0, False)
        k = evolution_rate(stage, t + 0.5 * dt, dx, gravity, mat, bc_kind, bc_par).reshape(-1)
        _stage(stage_flat, flat, k, 1.0, dt)
        _accumulate(acc, k, 2.0, False)
        k = evolution_rate(stage, t + dt, dx, gravity, mat, bc_kind, bc_par).reshape(-1)
        for i in range(k.size):
            k[i] = dt * k[i]
        _accumulate(acc, k, 1.0, False)
        _finish(flat, acc)
        if not np.all(np.isfinite(flat)):
            bad = n + 1
            break
    state[...] = s
    return bad


__all__ = ["rk4_advance"]
