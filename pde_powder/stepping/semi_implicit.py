"""Semi-implicit stepper: implicit viscous stress (Picard on the viscosities), explicit
pressure and advection, as a py-pde solver registered as ``semi-implicit``.

One step from t to t + dt (first order in time, forward-backward in the pressure):

1. velocity: ``eps^n (v* - v^n)/dt = eps^n a_exp(eps^n, v^n) + f_visc(v*; mu, kap)/rho_s``
   where ``a_exp`` is the fused kernel's velocity rate without the viscous stress
   (advection, pressure, gravity) and ``f_visc`` the viscous force with the face
   viscosities frozen at the last Picard iterate and the walls at t + dt; Picard
   iterations repeat the solve with viscosities from the new velocity (Anderson-accelerated)
   until the relative change is below ``picard_tol`` (a Newtonian fluid needs one solve);
2. continuity with the new velocity: ``eps^{n+1} = eps^n - dt div(eps^n v*)`` through the
   kernel's face fluxes, so mass is conserved to round-off and acoustic waves are stable up
   to the acoustic limit (forward-backward), while the viscous limit no longer applies.

The linear systems ``eps x - (dt/rho_s) f_visc(x) = b`` are solved matrix-free with
scipy's GMRES (the discrete operator with averaged cross derivatives is not exactly
symmetric) and a Jacobi preconditioner from the face viscosities. scipy is a well-kept
Krylov implementation; the operator itself is the numba kernel of
:mod:`pde_powder.physics.viscous_ops`.

Step-size control: py-pde steps with the fixed ``run.dt``; a step whose Picard or GMRES
iterations do not converge is redone as two half steps, recursively (``max_halvings``),
and the count is kept in ``info["semi_implicit"]["retries"]``.
"""

from __future__ import annotations

import numpy as np
from pde.solvers.base import ConvergenceError, SolverBase
from scipy.sparse.linalg import LinearOperator, gmres

from ..physics import fv_kernel as K
from ..physics import viscous_ops as V


def _anderson_update(x, g_x, resid, xs, fs, depth):
    """Next Picard iterate with Anderson acceleration (type II) of depth ``depth``.

    Plain Picard x <- G(x) converges slowly where the frictional material is at yield (the
    rate-independent law makes the map nearly neutral there); mixing the last ``depth``
    iterates by least squares on their residuals speeds it up. ``xs`` / ``fs`` hold the
    history and are updated in place.
    """
    if depth <= 0:
        return g_x
    xs.append(x.ravel().copy())
    fs.append(resid.ravel().copy())
    if len(xs) > depth + 1:
        xs.pop(0)
        fs.pop(0)
    if len(xs) < 2:
        return g_x
    dF = np.stack([fs[i + 1] - fs[i] for i in range(len(fs) - 1)], axis=1)
    dX = np.stack([xs[i + 1] - xs[i] for i in range(len(xs) - 1)], axis=1)
    gamma, *_ = np.linalg.lstsq(dF, resid.ravel(), rcond=None)
    return (g_x.ravel() - (dX + dF) @ gamma).reshape(x.shape)


class SemiImplicitSolver(SolverBase):
    """Implicit viscous / explicit pressure-advection stepper (see module docstring).

    Args:
        pde: a :class:`~pde_powder.model.PowderFlowPDE`
        picard_tol: relative change of v (max norm) that ends the Picard iterations
        anderson: depth of the Anderson acceleration of the Picard iterations (0: plain
            Picard)
        picard_max: most Picard iterations per step (more -> ConvergenceError)
        linear_rtol: relative residual of each GMRES solve
        backend: ignored (always the numpy loop around compiled kernels)
    """

    name = "semi-implicit"

    def __init__(self, pde, *, backend: str = "numpy", picard_tol: float = 1e-3,
                 picard_max: int = 30, linear_rtol: float = 1e-8, max_halvings: int = 8,
                 anderson: int = 4, **kwargs):
        super().__init__(pde, backend="numpy")
        self.picard_tol = picard_tol
        self.picard_max = picard_max
        self.linear_rtol = linear_rtol
        self.max_halvings = max_halvings
        self.anderson = anderson

    def _make_single_step_fixed_dt(self, state, dt: float):
        grid = state.grid
        dx, g, mat, kind, par = self.pde.kernel_args(grid)
        mat_exp = mat.copy()
        mat_exp[K.MAT_VISCOUS] = 0.0
        par_h = V.homogeneous_bc_par(par)
        newtonian = mat[K.MAT_KIND] == K.KIND_NEWTONIAN
        shape = grid.shape
        n = 3 * int(np.prod(shape))
        faces = V.face_arrays(shape)
        zeros = np.zeros((3,) + shape)
        stats = {"steps": 0, "picard_last": 0, "picard_max": 0, "picard_total": 0,
                 "gmres_total": 0, "picard_change": 0.0}
        self.info["semi_implicit"] = stats
        picard_tol, picard_max, rtol = self.picard_tol, self.picard_max, self.linear_rtol
        max_halvings = self.max_halvings
        anderson = self.anderson
        stats["retries"] = 0

        def single_step(state_data: np.ndarray, t: float) -> np.ndarray:
            """One step of dt; a step whose Picard or GMRES iterations fail is redone as
            two half steps (recursively, at most ``max_halvings`` times)."""
            advance(state_data, t, dt, 0)
            stats["steps"] += 1
            return state_data

        def advance(state_data, t, h, depth):
            backup = state_data.copy()
            try:
                sub_step(state_data, t, h)
            except ConvergenceError:
                if depth >= max_halvings:
                    raise
                stats["retries"] += 1
                state_data[...] = backup
                advance(state_data, t, h / 2, depth + 1)
                advance(state_data, t + h / 2, h / 2, depth + 1)

        def sub_step(state_data: np.ndarray, t: float, dt: float) -> None:
            scale = dt / mat[K.MAT_RHO_S]
            eps0, v0 = state_data[0], state_data[1:]
            a_exp = K.evolution_rate(state_data, t, dx, g, mat_exp, kind, par)[1:]
            t1 = t + dt
            rhs0 = eps0 * (v0 + dt * a_exp)
            x = v0.copy()  # iterate whose viscosities are used
            trial = np.empty_like(state_data)
            trial[0] = eps0
            change = np.inf
            xs: list[np.ndarray] = []
            fs: list[np.ndarray] = []
            for it in range(1, picard_max + 1):
                trial[1:] = x
                V.face_viscosities(trial, t1, dx, mat, kind, par, *faces)
                b = rhs0 + scale * V.viscous_force(zeros, t1, dx, kind, par, *faces)
                diag = V.jacobi_diagonal(eps0, dx, *faces, scale).ravel()

                def matvec(y):
                    y = y.reshape(x.shape)
                    return (eps0 * y - scale * V.viscous_force(y, t1, dx, kind, par_h, *faces)).ravel()

                count = [0]

                def callback(_):
                    count[0] += 1

                A = LinearOperator((n, n), matvec=matvec, dtype=float)
                M = LinearOperator((n, n), matvec=lambda y: y / diag, dtype=float)
                sol, info = gmres(A, b.ravel(), x0=x.ravel(), rtol=rtol, atol=0.0, restart=60,
                                  maxiter=200, M=M, callback=callback, callback_type="pr_norm")
                if info != 0:
                    raise ConvergenceError(
                        f"semi-implicit: GMRES did not converge at t = {t:.6g} s (info {info}); "
                        "reduce run.dt")
                stats["gmres_total"] += count[0]
                g_x = sol.reshape(x.shape)  # the Picard map G(x)
                resid = g_x - x
                change = float(np.abs(resid).max()) / max(float(np.abs(g_x).max()), 1e-30)
                if newtonian or change < picard_tol:
                    v = g_x
                    break
                x = _anderson_update(x, g_x, resid, xs, fs, anderson)
            else:
                raise ConvergenceError(
                    f"semi-implicit: Picard iterations did not converge at t = {t:.6g} s "
                    f"(relative change {change:.3g} after {picard_max}); reduce run.dt")
            trial[1:] = v
            r_mass = K.evolution_rate(trial, t1, dx, g, mat_exp, kind, par)[0]
            state_data[0] = eps0 + dt * r_mass
            state_data[1:] = v
            stats["picard_last"] = it
            stats["picard_max"] = max(stats["picard_max"], it)
            stats["picard_total"] += it
            stats["picard_change"] = change

        return single_step
