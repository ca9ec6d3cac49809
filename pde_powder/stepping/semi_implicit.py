"""Semi-implicit stepper: implicit viscous stress (Picard on the viscosities), explicit or
implicit (linearised, theta scheme) pressure, explicit advection, as a py-pde solver
registered as ``semi-implicit``.

One step from t to t + dt (first order in time):

1. velocity: ``eps^n (v* - v^n)/dt = eps^n a_exp(eps^n, v^n) + f_visc(v*; mu, kap)/rho_s``
   where ``a_exp`` is the fused kernel's velocity rate without the viscous stress
   (advection, pressure, gravity) and ``f_visc`` the viscous force with the face
   viscosities frozen at the last Picard iterate and the walls at mid-step; Picard
   iterations repeat the solve with viscosities from the new velocity (Anderson-accelerated)
   until the relative change is below ``picard_tol`` (a Newtonian fluid needs one solve).
   With ``implicit_pressure`` the momentum also sees ``theta P' (eps^{n+1} - eps^n)``
   through the grad-div operator of :mod:`pde_powder.physics.pressure_ops`;
2. continuity: ``eps^{n+1} = eps^n - dt div(eps^n v)`` through the kernel's face fluxes
   with ``v = v*`` (explicit pressure: forward-backward, stable to the acoustic limit) or
   ``v = (1 - theta) v^n + theta v*`` (implicit pressure, no acoustic limit), so mass is
   conserved to round-off and the viscous limit no longer applies.

The linear systems ``eps x - (dt/rho_s) f_visc(x) [- grad-div] = b`` are solved
matrix-free by restarted GMRES (the discrete operator with averaged cross derivatives is
not symmetric) with an SGS, Jacobi or AMG preconditioner (:mod:`.preconditioners`); the operator
is one numba pass of :mod:`pde_powder.physics.viscous_ops` plus the fused grad-div kernel.
The GMRES is :func:`.krylov.gmres`: scipy's algorithm and stopping rule with threaded,
fused Gram-Schmidt, faster than scipy's on the 1 mm grid for the same iterations
(``python -m benchmarks linear_solver``; ``krylov="scipy"`` selects scipy's).

Step-size control: with ``adaptive`` the controller of :meth:`SemiImplicitSolver.
step_size_control` (error estimate, target Courant number, Picard effort; a failed solve is
a rejected step; steps land on tracker times and wall switches and restart small after a
switch). Fixed steps: a step whose Picard or GMRES iterations do not converge is redone as
two half steps, recursively (``max_halvings``), counted in
``info["semi_implicit"]["retries"]``.
"""

from __future__ import annotations

import math

import numpy as np
from pde.solvers.base import ConvergenceError, SolverBase
from scipy.sparse.linalg import LinearOperator, gmres

from ..physics import fv_kernel as K
from ..physics import viscous_ops as V
from ..physics.pressure_ops import PressureOperators
from . import krylov
from .preconditioners import make_preconditioner

#: rejected adaptive steps in a row that end a run (ConvergenceError) instead of looping
MAX_REJECTIONS_IN_A_ROW = 60


#: cut-off of the Anderson least squares on the Gram matrix's singular values (relative)
ANDERSON_RCOND = 1e-14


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
    k, n = len(xs) - 1, xs[0].size
    dF, dX = np.empty((k, n)), np.empty((k, n))  # rows: contiguous for BLAS
    for i in range(k):
        np.subtract(fs[i + 1], fs[i], out=dF[i])
        np.subtract(xs[i + 1], xs[i], out=dX[i])
    # least squares min |dF^T gamma - r| by its k x k normal equations: the tall SVD
    # solve (np.linalg.lstsq on the n x k matrix) with its copies was 3x dearer and about
    # 10 % of a Picard phase on the 1 mm grid (session 9). The normal equations square
    # the condition number, so directions whose singular value is below 1e-7 of the
    # largest (1e-14 on the squares, near the rounding of the Gram matrix) are dropped.
    gamma = np.linalg.lstsq(dF @ dF.T, dF @ resid.ravel(), rcond=ANDERSON_RCOND)[0]
    out = g_x.ravel() - dF.T @ gamma
    out -= dX.T @ gamma
    return out.reshape(x.shape)


def is_interrupt(exc: BaseException) -> bool:
    """Whether ``exc`` is Ctrl-C: a KeyboardInterrupt, or the SystemError a numba call
    raises when the interrupt arrives inside it."""
    return isinstance(exc, KeyboardInterrupt) or (
        isinstance(exc, SystemError)
        and isinstance(exc.__cause__ or exc.__context__, KeyboardInterrupt))


class SemiImplicitSolver(SolverBase):
    """Implicit viscous stress, explicit or implicit pressure, explicit advection (see the
    module docstring).

    Args:
        pde: a :class:`~pde_powder.model.PowderFlowPDE`
        picard_tol: relative change of v (max norm) that ends the Picard iterations
        anderson: depth of the Anderson acceleration of the Picard iterations (0: plain
            Picard)
        picard_max: most Picard iterations per step (more -> ConvergenceError)
        linear_rtol: relative residual of each GMRES solve
        implicit_pressure, pressure_theta: the theta scheme of the acoustic pair (module
            docstring of :mod:`pde_powder.physics.pressure_ops`, ``docs/theory.md``)
        preconditioner: registered name (:data:`~.preconditioners.PRECONDITIONERS`)
        rebuild_iters, reuse_steps: an AMG setup is redone when a solve needed more than
            ``rebuild_iters`` GMRES iterations, or at the first Picard iteration of a step
            once it is ``reuse_steps`` steps old
        gmres_restart: GMRES restart length (10: on the paper box's 2 mm grid fewer
            iterations and cheaper orthogonalisation than 20; measured in docs/benchmarks.md)
        extrapolate: adaptive mode starts each step's Picard iterations from
            ``v^n + dt (dv/dt)_last`` (the last accepted step's rate) instead of v^n: the
            first viscosities are closer to the converged ones (about 15 % fewer Picard
            iterations on the paper box); the converged step does not depend on it
        krylov: ``"numba"`` (:func:`.krylov.gmres`: scipy's algorithm and stopping rule
            with threaded, fused Gram-Schmidt) or ``"scipy"``
            (:func:`scipy.sparse.linalg.gmres`)
        nonlinear: ``"picard"`` (frozen viscosities, Anderson-accelerated) or ``"newton"``:
            one Picard iteration, then Newton steps with the exact tangent of the frictional
            law (:func:`~pde_powder.physics.viscous_ops.tangent_operator_into`). Where the law is
            rate-independent Picard contracts slowly (a handful of wall cells held the 1 mm
            paper box at 10-20 iterations a step), Newton does not. A Newton step whose
            change grows, or whose GMRES solve needs more than ``newton_gmres`` times the
            last Picard solve's iterations (at least ``newton_gmres_min``; the solve is then
            dropped), is
            followed by a Picard iteration; after two such failures the step ends with
            Picard (from its best iterate when the last failure was a growing change). Both
            stop on the same change criterion, so they solve the same step to
            ``picard_tol``. ``"auto"``: Newton, but a step (or failed attempt) with a
            dropped Newton solve, or one that gave Newton up on growing changes, makes the
            next k attempts Picard only (k = 1, 2, 4, ... up
            to :attr:`AUTO_WAIT_MAX` while the drops go on; back to 1 after a Newton step
            without one): after an impulsive wall start Newton's linear systems are hard and
            Picard is faster, in developed flow Newton is
        adaptive, tolerance, cfl, v_ref, dt_max, dt_min, breakpoints: the step-size
            control (:meth:`step_size_control`); ``breakpoints`` are (phase, interval) in s
            of the wall switches, where steps restart from the first step ``dt``
        dt_resume: adaptive mode's first step (s) when it differs from the first step after
            a wall switch: a run resumed between switches goes on with the step its last
            piece proposed (``None``: the ``dt`` the run starts with)
        backend: ignored (always the numpy loop around compiled kernels)
    """

    name = "semi-implicit"
    #: values of ``nonlinear`` (the scene's run.nonlinear; a test keeps the two equal)
    NONLINEAR = ("auto", "newton", "picard")
    #: most steps ``auto`` waits with Picard after a dropped Newton solve
    AUTO_WAIT_MAX = 64

    def __init__(self, pde, *, backend: str = "numpy", picard_tol: float = 1e-3,
                 picard_max: int = 30, linear_rtol: float = 1e-8, max_halvings: int = 4,
                 anderson: int = 4, implicit_pressure: bool = False,
                 pressure_theta: float = 0.5, preconditioner: str = "amg", rebuild_iters: int = 25,
                 reuse_steps: int = 5, gmres_restart: int = 10,
                 extrapolate: bool = True, krylov: str = "numba",
                 nonlinear: str = "picard", newton_gmres: int = 10, newton_gmres_min: int = 100,
                 adaptive: bool = False, tolerance: float = 1e-3, cfl: float = 0.5,
                 v_ref: float = 0.0, dt_max: float = math.inf, dt_min: float = 1e-9,
                 breakpoints: tuple = (), dt_resume: float | None = None, **kwargs):
        super().__init__(pde, backend="numpy")
        self.dt_resume = dt_resume
        self.adaptive = adaptive
        self.tolerance = tolerance
        self.cfl = cfl
        self.v_ref = v_ref
        self.dt_max = dt_max
        self.dt_min = dt_min
        self.breakpoints = tuple(breakpoints)
        self.implicit_pressure = implicit_pressure
        self.pressure_theta = pressure_theta
        self.preconditioner = preconditioner
        self.rebuild_iters = rebuild_iters
        self.reuse_steps = reuse_steps
        self.gmres_restart = gmres_restart
        self.extrapolate = extrapolate
        if krylov not in ("numba", "scipy"):
            raise ValueError(f"krylov: {krylov!r} is not 'numba' or 'scipy'")
        self.krylov = krylov
        if nonlinear not in self.NONLINEAR:
            raise ValueError(f"nonlinear: {nonlinear!r} is not one of {self.NONLINEAR}")
        self.nonlinear = nonlinear
        self.newton_gmres = int(newton_gmres)
        self.newton_gmres_min = int(newton_gmres_min)
        self.picard_tol = picard_tol
        self.picard_max = picard_max
        self.linear_rtol = linear_rtol
        self.max_halvings = max_halvings
        self.anderson = anderson

    def _make_single_step_fixed_dt(self, state, dt: float):
        advance = self._make_advance(state)
        stats = self.info["semi_implicit"]

        def single_step(state_data: np.ndarray, t: float) -> np.ndarray:
            """One step of dt; a step whose Picard or GMRES iterations fail is redone as
            two half steps (recursively, at most ``max_halvings`` times)."""
            advance(state_data, t, dt, 0)
            stats["steps"] += 1
            return state_data

        return single_step

    def _make_advance(self, state):
        """``advance(state_data, t, h, depth)``: one step of h in place, halved on failure."""
        grid = state.grid
        dx, g, mat, kind, par = self.pde.kernel_args(grid)
        mat_exp = mat.copy()
        mat_exp[K.MAT_VISCOUS] = 0.0
        par_h = V.homogeneous_bc_par(par)
        newtonian = mat[K.MAT_KIND] == K.KIND_NEWTONIAN
        shape = grid.shape
        n = 3 * int(np.prod(shape))
        faces = V.face_arrays(shape)
        work = V.force_buffers(shape)  # reused by every Krylov iteration
        zeros = np.zeros((3,) + shape)
        trial = np.empty((4,) + shape)  # (eps^n, velocity iterate), reused by every step
        stats = {"steps": 0, "picard_last": 0, "picard_max": 0, "picard_total": 0,
                 "gmres_total": 0, "picard_change": 0.0}
        self.info["semi_implicit"] = stats
        picard_tol, picard_max = self.picard_tol, self.picard_max
        # inexact Picard: a linear solve need not be more accurate than a tenth of the
        # Picard tolerance (the Newtonian case solves once, to linear_rtol)
        rtol = self.linear_rtol if newtonian else max(self.linear_rtol, 0.1 * picard_tol)
        max_halvings = self.max_halvings
        anderson = self.anderson
        implicit_pressure = self.implicit_pressure
        precond = make_preconditioner(self.preconditioner, shape, dx, kind)
        pops = PressureOperators(shape, dx, kind) if implicit_pressure else None
        rebuild_iters = self.rebuild_iters
        reuse_steps = self.reuse_steps
        restart = self.gmres_restart
        own_krylov = self.krylov == "numba"
        krylov_basis = np.empty((min(restart, n) + 1, n)) if own_krylov else None
        newton = self.nonlinear in ("newton", "auto") and not newtonian
        auto = self.nonlinear == "auto" and newton
        # auto's back-off: Picard-only attempts still to wait, the wait after the next drop,
        # and whether the last attempt tried Newton with the drop count before it
        backoff = {"wait": 0, "next": 1, "tried": False, "dropped": 0}
        auto_wait_max = self.AUTO_WAIT_MAX
        newton_gmres, newton_gmres_min = self.newton_gmres, self.newton_gmres_min
        tangents = V.tangent_arrays(shape) if newton else None
        stats["newton_steps"] = 0
        stats["newton_dropped"] = 0  # Newton solves cut off at their GMRES budget
        stats["newton_stalled"] = 0  # Newton steps whose change grew
        stats["newton_given_up"] = 0  # attempts that went on with Picard after two failures
        stats["newton_waited"] = 0  # attempts auto made Picard-only after a drop

        def failures() -> int:
            # what makes auto wait: dropped solves, and attempts where Newton stalled out
            # (at a wall switch the tangent of the nonsmooth law can mislead step after step
            # while each solve converges: the 1 mm box spent 810 s on 0.00085 s that way)
            return stats["newton_dropped"] + stats["newton_given_up"]

        def newton_this_attempt() -> bool:
            """auto: judge the last attempt that tried Newton, then decide for this one."""
            if not auto:
                return newton
            if backoff["tried"]:
                if failures() > backoff["dropped"]:
                    backoff["wait"] = backoff["next"]
                    backoff["next"] = min(2 * backoff["next"], auto_wait_max)
                else:
                    backoff["next"] = 1
            backoff["tried"] = backoff["wait"] == 0
            backoff["dropped"] = failures()
            if not backoff["tried"]:
                backoff["wait"] -= 1
                stats["newton_waited"] += 1
            return backoff["tried"]
        age = [0]  # sub-steps since the last preconditioner setup
        stats["retries"] = 0
        stats["precond_setups"] = 0
        stats["picard_failed"] = 0
        stats["picard_unconverged"] = 0  # steps accepted at the last halving above picard_tol
        stats["picard_worst_change"] = 0.0
        # (t, h, Picard iterations (negative: failed), GMRES iterations) of every attempt
        stats["history"] = []

        def advance(state_data, t, h, depth):
            backup = state_data.copy()
            try:
                # at the last halving a Picard iteration that still misses picard_tol is
                # accepted (as PIMPLE's fixed outer iterations are) if it is not diverging;
                # the count is reported
                sub_step(state_data, t, h, depth >= max_halvings)
            except ConvergenceError:
                if depth >= max_halvings:
                    raise
                stats["retries"] += 1
                state_data[...] = backup
                advance(state_data, t, h / 2, depth + 1)
                advance(state_data, t + h / 2, h / 2, depth + 1)

        def sub_step(state_data: np.ndarray, t: float, dt: float, last_resort: bool,
                     rate_guess: np.ndarray | None = None) -> None:
            age[0] += 1
            scale = dt / mat[K.MAT_RHO_S]
            eps0, v0 = state_data[0], state_data[1:]
            a_exp = K.evolution_rate(state_data, t, dx, g, mat_exp, kind, par)[1:]
            # walls at the middle of the step: a square wave is constant over a step that
            # ends on a switch (steps land on switches), while the end point would see the
            # switch's mean value; for smooth waveforms the choice is within O(dt)
            t1 = t + 0.5 * dt
            rhs0 = eps0 * (v0 + dt * a_exp)
            # first iterate (whose viscosities are used): v^n, or extrapolated with the last
            # step's velocity rate when the adaptive controller has one (fewer Picard
            # iterations; the converged result does not depend on it)
            x = v0.copy() if rate_guess is None else v0 + dt * rate_guess
            trial[0] = eps0
            change = np.inf
            last_count = 0
            gmres_start = stats["gmres_total"]
            best = [np.inf, None]  # smallest Picard change seen and its iterate
            grad_div, extra = None, None
            if implicit_pressure:
                # theta scheme on the acoustic pair: continuity moves eps with
                # v^theta = (1-theta) v^n + theta v^{n+1}, the momentum sees
                # P^n + theta P'(eps^{n+1} - eps^n) = P^n - theta dt P' D(v^theta), linearised
                # through the kernel's own divergence D
                theta = self.pressure_theta
                stiff = self.pde.pressure_stiffness(eps0)
                grad_div = pops.grad_div(eps0, stiff, theta * theta * dt * scale)
                extra = [-b for b in grad_div.diagonal_blocks()]
                if theta < 1.0:  # the explicit part, theta (1 - theta) (dt^2/rho_s) G(P' D v^n)
                    lagged = grad_div.apply(v0.ravel()).reshape(v0.shape)
                    rhs0 = rhs0 + ((1.0 - theta) / theta) * lagged
            xs: list[np.ndarray] = []
            fs: list[np.ndarray] = []
            prev_change = np.inf
            # Newton from the second iteration; after two dropped solves Picard for the rest
            newton_step = newton_this_attempt()
            newton_fails = 0
            picard_next = False  # after a Newton step that failed or grew the change
            picard_count = 20  # GMRES iterations of the last Picard solve
            for it in range(1, picard_max + 1):
                use_newton = newton_step and it > 1 and newton_fails < 2 and not picard_next
                trial[1:] = x
                if use_newton:
                    V.face_tangents(trial, t1, dx, mat, kind, par, *faces, *tangents)
                else:
                    V.face_viscosities(trial, t1, dx, mat, kind, par, *faces)
                # the walls' part of the viscous force (v = 0 inside), into the reused
                # work arrays: fresh ones were paged in on every Picard iteration
                b = rhs0 + scale * V.viscous_force_into(zeros, t1, dx, kind, par, *faces,
                                                        *work)
                # Jacobi and SGS are set up for every Picard iterate (cheap); AMG's setup is reused
                # across iterates and steps until a solve needs more than rebuild_iters
                # iterations or it is reuse_steps steps old: a stale hierarchy is still a
                # good preconditioner while the viscosities change slowly
                if (precond.rebuild_every_iterate or last_count > rebuild_iters or not precond.setups
                        or (it == 1 and age[0] >= reuse_steps)):
                    precond.update(eps0, faces, scale, extra)
                    age[0] = 0

                def matvec(y, tangent=False):
                    y3 = y.reshape(x.shape)
                    if tangent:
                        out = V.tangent_operator_into(y3, eps0, scale, t1, dx, kind, par_h,
                                                      *faces, *tangents, *work[:4],
                                                      np.empty_like(y3))
                    else:
                        out = V.implicit_operator_into(y3, eps0, scale, t1, dx, kind, par_h,
                                                       *faces, *work[:4], np.empty_like(y3))
                    if grad_div is not None:
                        grad_div.subtract_from(y, out)
                    return out.ravel()

                count = [0]

                def callback(_):
                    count[0] += 1

                if use_newton:
                    # J d = -F(x), F(x) = A(mu(x)) x - b(mu(x)); the correction is solved to
                    # the same absolute residual as a Picard solve (rtol |b|), so it is
                    # no less accurate and needs fewer iterations as F shrinks
                    r = matvec(x.ravel()) - b.ravel()
                    r_norm = float(np.linalg.norm(r))
                    eta = min(0.5, rtol * float(np.linalg.norm(b)) / max(r_norm, 1e-300))
                    eta = max(eta, rtol)
                    budget = max(newton_gmres_min, newton_gmres * picard_count)
                    sol, info = krylov.gmres(lambda y: matvec(y, True), precond.apply, -r,
                                             np.zeros(n), rtol=eta, restart=restart,
                                             maxiter=-(-budget // restart), callback=callback,
                                             work=krylov_basis)
                    stats["newton_steps"] += 1
                    if info != 0:  # too hard a system here: a Picard iteration instead
                        stats["gmres_total"] += count[0]
                        newton_fails += 1
                        stats["newton_dropped"] += 1
                        picard_next = True
                        continue
                    sol = x.ravel() + sol
                elif own_krylov:
                    sol, info = krylov.gmres(matvec, precond.apply, b.ravel(), x.ravel(),
                                             rtol=rtol, restart=restart, maxiter=200,
                                             callback=callback, work=krylov_basis)
                else:
                    A = LinearOperator((n, n), matvec=matvec, dtype=float)
                    sol, info = gmres(A, b.ravel(), x0=x.ravel(), rtol=rtol, atol=0.0,
                                      restart=restart, maxiter=200, M=precond.operator(),
                                      callback=callback, callback_type="pr_norm")
                iterations = count[0]
                last_count = iterations
                if not use_newton:
                    picard_count = iterations
                if info != 0:
                    raise ConvergenceError(
                        f"semi-implicit: GMRES did not converge at t = {t:.6g} s (info {info}); "
                        "reduce run.dt")
                stats["gmres_total"] += iterations
                g_x = sol.reshape(x.shape)  # the Picard map G(x)
                resid = g_x - x
                change = float(np.abs(resid).max()) / max(float(np.abs(g_x).max()), 1e-30)
                if newtonian or change < picard_tol:
                    v = g_x
                    break
                if change < best[0]:
                    best[0], best[1] = change, g_x
                if use_newton:
                    picard_next = change > prev_change
                    x = g_x
                    if picard_next:
                        stats["newton_stalled"] += 1
                        newton_fails += 1
                        if newton_fails == 2:  # Picard for the rest, from the best iterate
                            stats["newton_given_up"] += 1
                            x = best[1]
                    xs.clear()  # the Picard history does not describe Newton iterates
                    fs.clear()
                else:
                    picard_next = False
                    x = _anderson_update(x, g_x, resid, xs, fs, anderson)
                prev_change = change
            else:
                stats["picard_failed"] += picard_max
                stats["history"].append((t, dt, -picard_max, stats["gmres_total"] - gmres_start))
                if last_resort and best[0] < 1.0:
                    stats["picard_unconverged"] += 1
                    stats["picard_worst_change"] = max(stats["picard_worst_change"], best[0])
                    v, change = best[1], best[0]
                    finish(state_data, eps0, v, t, dt, picard_max, change, gmres_start)
                    return
                raise ConvergenceError(
                    f"semi-implicit: Picard iterations did not converge at t = {t:.6g} s "
                    f"(relative change {change:.3g} after {picard_max}); reduce run.dt")
            finish(state_data, eps0, v, t, dt, it, change, gmres_start)

        def finish(state_data, eps0, v, t, dt, it, change, gmres_start):
            """Continuity with the new velocity, and the step's statistics."""
            t1 = t + 0.5 * dt
            trial[0] = eps0
            if implicit_pressure:
                trial[1:] = (1.0 - self.pressure_theta) * state_data[1:] + self.pressure_theta * v
            else:  # forward-backward: continuity with the new velocity
                trial[1:] = v
            r_mass = K.evolution_rate(trial, t1, dx, g, mat_exp, kind, par)[0]
            state_data[0] = eps0 + dt * r_mass
            state_data[1:] = v
            stats["picard_last"] = it
            stats["picard_max"] = max(stats["picard_max"], it)
            stats["picard_total"] += it
            stats["picard_change"] = change
            stats["precond_setups"] = precond.setups
            if it > 0 and change < picard_tol or newtonian:
                stats["history"].append((t, dt, it, stats["gmres_total"] - gmres_start))

        advance.sub_step = sub_step
        return advance

    # ------------------------------------------------------------------
    def _make_inner_stepper(self, state):
        """Fixed steps (py-pde's loop) or, with ``adaptive``, our step-size controller."""
        if not self.adaptive:
            return super()._make_inner_stepper(state)
        advance = self._make_advance(state)
        post_step_hook = self._make_post_step_hook(state)
        stats = self.info["semi_implicit"]
        stats.update(rejected=0, dt_min_used=math.inf, dt_max_used=0.0)
        self.info["dt_adaptive"] = True
        dx = np.asarray(state.grid.discretization, dtype=float)
        active = np.array([n > 1 for n in state.grid.shape])
        inv_dx = np.where(active, 1.0 / dx, 0.0)
        mat = self.pde.mat
        eps_max = mat[K.MAT_EPS_MAX] if mat[K.MAT_KIND] == K.KIND_POWDER else math.inf
        restart_dt = float(self.info["dt"])  # the first step (Simulation keeps it small)
        # a run resumed between wall switches goes on with the step its last piece proposed
        # (the error history is not kept: the first step's rate is not extrapolated)
        ctl = {"dt": float(self.dt_resume or restart_dt), "rate_prev": None}
        tol, cfl, dt_max, dt_min = self.tolerance, self.cfl, self.dt_max, self.dt_min
        breakpoints = self.breakpoints

        def next_break(t, t_end):
            t_b = t_end
            for phase, interval in breakpoints:
                k = math.floor((t - phase) / interval + 1e-9) + 1
                t_b = min(t_b, phase + k * interval)
            return t_b

        def on_break(t):
            """Whether t is a wall switch (also when it coincides with a tracker time: the
            switches of the paper box fall on its stored states)."""
            tol_t = 1e-12 * max(1.0, abs(t))
            for phase, interval in breakpoints:
                k = round((t - phase) / interval)
                if t > tol_t and abs(t - (phase + k * interval)) < tol_t:
                    return True
            return False

        def adaptive_stepper(state_data: np.ndarray, t_start: float, t_end: float) -> float:
            """Advance from t_start to exactly t_end with controlled steps (see
            :meth:`step_size_control`). On Ctrl-C the last accepted state and its time go
            to ``info["interrupted_at"]`` (the run stores them) before the interrupt
            goes on."""
            t = t_start
            in_a_row = 0
            stepping = False  # state_data is in the middle of a step from backup
            try:
                while t < t_end - 1e-12 * max(1.0, abs(t_end)):
                    t_b = next_break(t, t_end)
                    h = min(ctl["dt"], dt_max, t_b - t)
                    if 0.0 < t_b - (t + h) < 0.2 * h:
                        # no sliver before a breakpoint: two equal steps, each shorter than
                        # the proposal (stretching this one to the breakpoint would retry a
                        # step the control just rejected, forever)
                        h = 0.5 * (t_b - t)
                    backup = state_data.copy()
                    stepping = True
                    try:
                        # a failed Picard or GMRES solve is a rejected step here (shrunk by
                        # the controller), not a recursive halving: that would redo up to
                        # 2^4 sub-steps of failing iterations right after a wall switch
                        advance.sub_step(state_data, t, h, False,
                                         ctl["rate_prev"] if self.extrapolate else None)
                        accept, h_new, err = self.step_size_control(backup, state_data, h, ctl,
                                                                    inv_dx, eps_max)
                    except ConvergenceError:
                        stats["retries"] += 1
                        accept, h_new, err = False, 0.25 * h, math.inf
                    if not accept:
                        stats["rejected"] += 1
                        in_a_row += 1
                        state_data[...] = backup
                        stepping = False
                        if in_a_row > MAX_REJECTIONS_IN_A_ROW:
                            raise ConvergenceError(
                                f"semi-implicit: {in_a_row} steps in a row rejected at "
                                f"t = {t:.6g} s (last step {h:.3g} s, error estimate "
                                f"{err:.3g}); the step control is stuck")
                        if h_new < dt_min:
                            raise ConvergenceError(
                                f"semi-implicit: step {h_new:.3g} s below run.dt_min at "
                                f"t = {t:.6g} s (error estimate {err:.3g}); the flow changes "
                                "faster than the controller can follow")
                        ctl["dt"] = h_new
                        continue
                    # one statement: CPython checks for signals only at calls and jumps,
                    # so an interrupt sees either the old time and the backup or both new
                    t, stepping = t + h, False
                    in_a_row = 0
                    stats["steps"] += 1
                    stats["dt_min_used"] = min(stats["dt_min_used"], h)
                    stats["dt_max_used"] = max(stats["dt_max_used"], h)
                    stats["dt_last"] = h
                    ctl["dt"] = max(h_new, dt_min)
                    if on_break(t):
                        ctl["rate_prev"] = None  # the walls jump here: no history across it
                        # and they start impulsively, as at t = 0: restart from the first step
                        ctl["dt"] = min(ctl["dt"], restart_dt)
                    state_data, self.info["post_step_data"] = post_step_hook(
                        state_data, t, self.info["post_step_data"])
                    self.info["steps"] += 1
            except (KeyboardInterrupt, SystemError) as exc:
                if not is_interrupt(exc):
                    raise
                if stepping:
                    state_data[...] = backup
                self.info["interrupted_at"] = {"t": t, "data": state_data.copy()}
                stats["dt_next"] = ctl["dt"]
                raise
            # info["dt"] keeps the first step: py-pde derives its tracker tolerance (half of
            # it) from this value, and our steps land exactly on the tracker times
            stats["dt_next"] = ctl["dt"]
            return t

        return adaptive_stepper

    def step_size_control(self, old, new, h, ctl, inv_dx, eps_max):
        """Accept or reject the step old -> new of h (s) and propose the next step (s).

        - error: the local error of the first-order step, estimated from the change of
          the velocity rate between this and the previous step,
          ``h/2 max|(v^{n+1}-v^n)/h - (v^n-v^{n-1})/h_prev|``, relative to the wall speed
          ``v_ref``; without a previous step (start, after a wall switch) the whole change
          ``max|v^{n+1}-v^n|/2`` counts, so steps start small after every switch;
          accepted if it is below ``tolerance``; next step ``h * 0.9 sqrt(tol / err)``
          (within 0.2..2 h);
        - target Courant number: ``h <= cfl / max sum_a |v_a| / dx_a`` of the new state;
        - eps must stay in (0, eps_max) and change by at most 0.02 per step (the
          linearised implicit pressure is accurate only for small changes);
        - Picard effort: more than half of ``picard_max`` iterations shrinks the next step.
        """
        stats = self.info["semi_implicit"]
        v_ref = self.v_ref if self.v_ref > 0 else max(float(np.abs(new[1:]).max()), 1e-12)
        rate = (new[1:] - old[1:]) / h
        if ctl["rate_prev"] is None:
            err = 0.5 * h * float(np.abs(rate).max()) / v_ref
        else:
            err = 0.5 * h * float(np.abs(rate - ctl["rate_prev"]).max()) / v_ref
        d_eps = float(np.abs(new[0] - old[0]).max())
        bad_eps = not (np.all(new[0] > 0) and np.all(new[0] < eps_max)) or d_eps > 0.02
        factor = 2.0 if err == 0 else min(2.0, max(0.2, 0.9 * math.sqrt(self.tolerance / err)))
        if stats["picard_last"] > self.picard_max // 2:
            factor = min(factor, 0.7)
        adv_rate = sum(np.abs(new[1 + a]) * inv_dx[a] for a in range(3))
        adv = float(np.max(adv_rate))
        h_cfl = self.cfl / adv if adv > 0 else math.inf
        if not self.implicit_pressure:
            # forward-backward pressure: stable up to twice the acoustic limit
            c = np.sqrt(np.maximum(self.pde.pressure_stiffness(new[0]), 0.0) / self.pde.mat[K.MAT_RHO_S])
            ac = float(np.max(c * math.sqrt(float(np.sum(inv_dx**2))) + adv_rate))
            if ac > 0:
                h_cfl = min(h_cfl, 2.0 * self.cfl / ac)
        if bad_eps or err > self.tolerance or h > 1.5 * h_cfl:
            return False, min(h * min(factor, 0.5 if bad_eps else 1.0), h_cfl), err
        ctl["rate_prev"] = rate
        return True, min(h * factor, h_cfl), err
