"""The nonlinear solve of one semi-implicit step: Picard iterations on the face viscosities
(Anderson-accelerated), Newton steps with the exact tangent of the frictional law, and
``auto``'s back-off between the two, each iteration one matrix-free GMRES solve.

The equations of a step are in the module docstring of :mod:`.semi_implicit`.
:class:`ViscousStep` solves them for one step of h from t; the step control
(:mod:`.step_control`) decides what a failed solve means (halving or a rejected step).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from pde.solvers.base import ConvergenceError
from scipy.sparse.linalg import LinearOperator, gmres

from ..physics import fv_kernel as K
from ..physics import viscous_ops as V
from ..physics.pressure_ops import PressureOperators
from . import krylov
from .options import NonlinearOptions
from .preconditioners import make_preconditioner
from .stick_rows import StickRows

#: most attempts ``auto`` waits with Picard after a dropped Newton solve
AUTO_WAIT_MAX = 64
#: cut-off of the Anderson least squares on the Gram matrix's singular values (relative)
ANDERSON_RCOND = 1e-14
#: a step at the last halving whose smallest Picard change stays below this is accepted
#: with a warning (:class:`UnconvergedStepWarning`); at or above it the iterates do not
#: approach a solution and the step fails
LAST_RESORT_CHANGE = 1.0


class UnconvergedStepWarning(RuntimeWarning):
    """A fixed step was accepted at the last halving with a Picard change above
    ``picard_tol`` (issued once per run; ``info["semi_implicit"]["accepted_unconverged"]``
    counts them all)."""


def anderson_update(x, g_x, resid, xs, fs, depth):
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
    # solve (np.linalg.lstsq on the n x k matrix) with its copies is 3x dearer, about
    # 10 % of a Picard phase on the 1 mm grid. The normal equations square the condition
    # number, so directions whose singular value is below 1e-7 of the largest (1e-14 on
    # the squares, near the rounding of the Gram matrix) are dropped.
    gamma = np.linalg.lstsq(dF @ dF.T, dF @ resid.ravel(), rcond=ANDERSON_RCOND)[0]
    out = g_x.ravel() - dF.T @ gamma
    out -= dX.T @ gamma
    return out.reshape(x.shape)


class AutoBackoff:
    """Which attempts try Newton: all of them for ``"newton"``; for ``"auto"``, an attempt
    with a dropped Newton solve, or one that gave Newton up on growing changes, makes the
    next k attempts Picard only (k = 1, 2, 4, ... up to :data:`AUTO_WAIT_MAX` while the
    failures go on; back to 1 after a Newton attempt without one). After an impulsive wall
    start Newton's linear systems are hard and Picard is faster; in developed flow Newton
    is. ``stats`` is the stepper's statistics dict (its Newton counters are read)."""

    def __init__(self, stats: dict, newton: bool, auto: bool):
        self.stats, self.newton, self.auto = stats, newton, auto
        self.wait = 0  # Picard-only attempts still to wait
        self.next = 1  # the wait after the next failure
        self.tried = False  # whether the last attempt tried Newton
        self.failures_before = 0  # the failure count before that attempt

    def failures(self) -> int:
        """Dropped solves plus attempts where Newton stalled out (at a wall switch the
        tangent of the nonsmooth law can mislead step after step while each solve
        converges: the 1 mm box spent 810 s on 0.00085 s that way)."""
        return self.stats["newton_dropped"] + self.stats["newton_given_up"]

    def newton_this_attempt(self) -> bool:
        """Judge the last attempt that tried Newton, then decide for this one."""
        if not self.auto:
            return self.newton
        if self.tried:
            if self.failures() > self.failures_before:
                self.wait = self.next
                self.next = min(2 * self.next, AUTO_WAIT_MAX)
            else:
                self.next = 1
        self.tried = self.wait == 0
        self.failures_before = self.failures()
        if not self.tried:
            self.wait -= 1
            self.stats["newton_waited"] += 1
        return self.tried


class ViscousStep:
    """The nonlinear system of one step on ``grid`` and its solution in place.

    The buffers (faces, work arrays, Krylov basis, preconditioner) are made once and reused
    by every step. ``stats`` (``info["semi_implicit"]``) gets the counters; its keys are
    listed in :class:`~.semi_implicit.SemiImplicitSolver`.
    """

    def __init__(self, pde, grid, opts: NonlinearOptions, stats: dict):
        self.pde, self.opts, self.stats = pde, opts, stats
        self.dx, self.g, self.mat, self.kind, self.par = pde.kernel_args(grid)
        self.mat_exp = self.mat.copy()
        self.mat_exp[K.MAT_VISCOUS] = 0.0  # the explicit rate without the viscous stress
        self.par_h = V.homogeneous_bc_par(self.par)
        self.newtonian = self.mat[K.MAT_KIND] == K.KIND_NEWTONIAN
        shape = grid.shape
        self.n = 3 * int(np.prod(shape))
        self.faces = V.face_arrays(shape)
        self.work = V.force_buffers(shape)  # reused by every Krylov iteration
        self.zeros = np.zeros((3,) + shape)
        self.trial = np.empty((4,) + shape)  # (eps^n, velocity iterate)
        # inexact Picard: a linear solve need not be more accurate than a tenth of the
        # Picard tolerance (the Newtonian case solves once, to linear_rtol)
        self.rtol = (opts.linear_rtol if self.newtonian
                     else max(opts.linear_rtol, 0.1 * opts.picard_tol))
        self.precond = make_preconditioner(opts.preconditioner, shape, self.dx, self.kind)
        self.pops = PressureOperators(shape, self.dx, self.kind) if opts.implicit_pressure else None
        restart = opts.gmres_restart
        self.krylov_basis = (np.empty((min(restart, self.n) + 1, self.n))
                             if opts.krylov == "numba" else None)
        newton = opts.nonlinear in ("newton", "auto") and not self.newtonian
        self.tangents = V.tangent_arrays(shape) if newton else None
        self.backoff = AutoBackoff(stats, newton, newton and opts.nonlinear == "auto")
        self.age = 0  # sub-steps since the last preconditioner setup
        self.warned = False
        self.layers = StickRows(pde, grid)
        stats.update(
            steps=0, picard_last=0, picard_max=0, picard_total=0, gmres_total=0,
            picard_change=0.0, newton_steps=0,
            newton_dropped=0,  # Newton solves cut off at their GMRES budget
            newton_stalled=0,  # Newton steps whose change grew
            newton_given_up=0,  # attempts that went on with Picard after two failures
            newton_waited=0,  # attempts auto made Picard-only after a failure
            retries=0, precond_setups=0, picard_failed=0,
            accepted_unconverged=0,  # steps accepted at the last halving above picard_tol
            accepted_worst_change=0.0,  # the largest change of such a step
            # (t, h, iterations (negative: failed), GMRES iterations) of every attempt
            history=[])

    def _explicit_part(self, state_data, t, dt, scale):
        """(right-hand side, grad-div operator or None, its diagonal blocks or None)."""
        eps0, v0 = state_data[0], state_data[1:]
        a_exp = K.evolution_rate(state_data, t, self.dx, self.g, self.mat_exp, self.kind,
                                 self.par)[1:]
        rhs0 = eps0 * (v0 + dt * a_exp)
        if not self.opts.implicit_pressure:
            return rhs0, None, None
        # theta scheme on the acoustic pair: continuity moves eps with
        # v^theta = (1-theta) v^n + theta v^{n+1}, the momentum sees
        # P^n + theta P'(eps^{n+1} - eps^n) = P^n - theta dt P' D(v^theta), linearised
        # through the kernel's own divergence D
        theta = self.opts.pressure_theta
        stiff = self.pde.pressure_stiffness(eps0)
        grad_div = self.pops.grad_div(eps0, stiff, theta * theta * dt * scale)
        extra = [-b for b in grad_div.diagonal_blocks()]
        if theta < 1.0:  # the explicit part, theta (1 - theta) (dt^2/rho_s) G(P' D v^n)
            lagged = grad_div.apply(v0.ravel()).reshape(v0.shape)
            rhs0 = rhs0 + ((1.0 - theta) / theta) * lagged
        return rhs0, grad_div, extra

    def solve(self, state_data: np.ndarray, t: float, dt: float, last_resort: bool,
              rate_guess: np.ndarray | None = None) -> None:
        """One step of ``dt`` (s) from ``t`` in place; ConvergenceError when it fails.

        ``last_resort`` (the last halving of a fixed step): an attempt that ends at
        ``picard_max`` with a smallest change below :data:`LAST_RESORT_CHANGE` is accepted
        with that iterate, counted in ``accepted_unconverged`` and announced by one
        :class:`UnconvergedStepWarning` per run. ``rate_guess``: the first iterate is
        ``v^n + dt rate_guess`` (fewer iterations; the converged step does not depend on it).
        """
        opts, stats, trial, faces, precond = self.opts, self.stats, self.trial, self.faces, self.precond
        dx, kind, par, n = self.dx, self.kind, self.par, self.n
        self.age += 1
        scale = dt / self.mat[K.MAT_RHO_S]
        eps0, v0 = state_data[0], state_data[1:]
        # walls at the middle of the step: a square wave is constant over a step that
        # ends on a switch (steps land on switches), while the end point would see the
        # switch's mean value; for smooth waveforms the choice is within O(dt)
        t1 = t + 0.5 * dt
        rhs0, grad_div, extra = self._explicit_part(state_data, t, dt, scale)
        x = v0.copy() if rate_guess is None else v0 + dt * rate_guess
        layers = self.layers.at(eps0, t1)
        layers.fix(x)
        trial[0] = eps0
        change = np.inf
        last_count = 0
        gmres_start = stats["gmres_total"]
        best = [np.inf, None]  # smallest change seen and its iterate
        xs: list[np.ndarray] = []
        fs: list[np.ndarray] = []
        prev_change = np.inf
        # Newton from the second iteration; after two failures Picard for the rest
        newton_step = self.backoff.newton_this_attempt()
        newton_fails = 0
        picard_next = False  # after a Newton step that failed or grew the change
        picard_count = 20  # GMRES iterations of the last Picard solve
        for it in range(1, opts.picard_max + 1):
            use_newton = newton_step and it > 1 and newton_fails < 2 and not picard_next
            trial[1:] = x
            if use_newton:
                V.face_tangents(trial, t1, dx, self.mat, kind, par, *faces, *self.tangents)
            else:
                V.face_viscosities(trial, t1, dx, self.mat, kind, par, *faces)
            # the walls' part of the viscous force (v = 0 inside), into the reused work
            # arrays: fresh ones would be paged in on every iteration
            b = rhs0 + scale * V.viscous_force_into(self.zeros, t1, dx, kind, par, *faces,
                                                    *self.work)
            layers.fix_rhs(b)
            # Jacobi and SGS are set up for every iterate (cheap); AMG's setup is reused
            # across iterates and steps until a solve needs more than rebuild_iters
            # iterations or it is reuse_steps steps old: a stale hierarchy is still a
            # good preconditioner while the viscosities change slowly
            if (precond.rebuild_every_iterate or last_count > opts.rebuild_iters
                    or not precond.setups or (it == 1 and self.age >= opts.reuse_steps)):
                precond.update(eps0, faces, scale, extra)
                self.age = 0
            matvec = layers.operator(self._operator(eps0, scale, t1, grad_div))
            psolve = layers.preconditioner(precond.apply)
            count = [0]

            def callback(_):
                count[0] += 1

            if use_newton:
                sol, info = self._newton_solve(matvec, psolve, x, b, picard_count, callback)
                stats["newton_steps"] += 1
                if info != 0:  # too hard a system here: a Picard iteration instead
                    stats["gmres_total"] += count[0]
                    newton_fails += 1
                    stats["newton_dropped"] += 1
                    picard_next = True
                    continue
                sol = x.ravel() + sol
            elif opts.krylov == "numba":
                sol, info = krylov.gmres(matvec, psolve, b.ravel(), x.ravel(),
                                         rtol=self.rtol, restart=opts.gmres_restart,
                                         maxiter=200, callback=callback, work=self.krylov_basis)
            else:
                A = LinearOperator((n, n), matvec=matvec, dtype=float)
                sol, info = gmres(A, b.ravel(), x0=x.ravel(), rtol=self.rtol, atol=0.0,
                                  restart=opts.gmres_restart, maxiter=200,
                                  M=LinearOperator((n, n), matvec=psolve, dtype=float),
                                  callback=callback, callback_type="pr_norm")
            last_count = count[0]
            if not use_newton:
                picard_count = last_count
            if info != 0:
                raise ConvergenceError(
                    f"semi-implicit: GMRES did not converge at t = {t:.6g} s (info {info}); "
                    "reduce run.dt")
            stats["gmres_total"] += last_count
            g_x = sol.reshape(x.shape)  # the Picard map G(x)
            layers.fix(g_x)  # exact, not to the GMRES tolerance
            resid = g_x - x
            change = float(np.abs(resid).max()) / max(float(np.abs(g_x).max()), 1e-30)
            if not math.isfinite(change):
                # NaN compares False with every tolerance: end the attempt here
                stats["history"].append((t, dt, -it, stats["gmres_total"] - gmres_start))
                raise ConvergenceError(
                    f"semi-implicit: non-finite velocity iterate at t = {t:.6g} s "
                    f"(step {dt:.3g} s); reduce run.dt")
            if self.newtonian or change < opts.picard_tol:
                self._finish(state_data, eps0, g_x, t, dt, it, change, gmres_start)
                return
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
                x = anderson_update(x, g_x, resid, xs, fs, opts.anderson)
            prev_change = change
        stats["picard_failed"] += opts.picard_max
        stats["history"].append((t, dt, -opts.picard_max, stats["gmres_total"] - gmres_start))
        if last_resort and best[0] < LAST_RESORT_CHANGE:
            self._accept_unconverged(t, dt, best[0])
            self._finish(state_data, eps0, best[1], t, dt, opts.picard_max, best[0], gmres_start)
            return
        raise ConvergenceError(
            f"semi-implicit: the nonlinear iterations did not converge at t = {t:.6g} s "
            f"(step {dt:.3g} s, relative change {change:.3g} after run.picard_max = "
            f"{opts.picard_max}, run.picard_tol = {opts.picard_tol:.3g}); reduce run.dt or "
            "raise run.picard_max")

    def _accept_unconverged(self, t, dt, change):
        """Count (and once per run announce) a last-halving step accepted above
        picard_tol."""
        stats = self.stats
        stats["accepted_unconverged"] += 1
        stats["accepted_worst_change"] = max(stats["accepted_worst_change"], change)
        if not self.warned:
            self.warned = True
            warnings.warn(
                f"semi-implicit: a step of {dt:.3g} s at t = {t:.6g} s is accepted with the "
                f"nonlinear iterations unconverged (relative change {change:.3g} > "
                f"run.picard_tol = {self.opts.picard_tol:.3g} after run.picard_max = "
                f"{self.opts.picard_max}, at the last halving); the run goes on and counts "
                "such steps in its summary (accepted_unconverged). Reduce run.dt or raise "
                "run.picard_max for a converged run", UnconvergedStepWarning, stacklevel=2)

    def _operator(self, eps0, scale, t1, grad_div):
        """``matvec(y, tangent=False)``: the step's linear operator (Picard's, or Newton's
        tangent) on a flat velocity ``y``."""
        dx, kind, par_h, faces, work = self.dx, self.kind, self.par_h, self.faces, self.work
        tangents = self.tangents

        def matvec(y, tangent=False):
            y3 = y.reshape((3,) + eps0.shape)
            if tangent:
                out = V.tangent_operator_into(y3, eps0, scale, t1, dx, kind, par_h, *faces,
                                              *tangents, *work[:4], np.empty_like(y3))
            else:
                out = V.implicit_operator_into(y3, eps0, scale, t1, dx, kind, par_h, *faces,
                                               *work[:4], np.empty_like(y3))
            if grad_div is not None:
                grad_div.subtract_from(y, out)
            return out.ravel()

        return matvec

    def _newton_solve(self, matvec, psolve, x, b, picard_count, callback):
        """The Newton correction d of ``J d = -F(x)``, ``F(x) = A(mu(x)) x - b(mu(x))``,
        within its GMRES budget: (d, info)."""
        opts, rtol = self.opts, self.rtol
        # solved to the same absolute residual as a Picard solve (rtol |b|), so it is no
        # less accurate and needs fewer iterations as F shrinks
        r = matvec(x.ravel()) - b.ravel()
        r_norm = float(np.linalg.norm(r))
        eta = min(0.5, rtol * float(np.linalg.norm(b)) / max(r_norm, 1e-300))
        eta = max(eta, rtol)
        budget = max(opts.newton_gmres_min, opts.newton_gmres * picard_count)
        return krylov.gmres(lambda y: matvec(y, True), psolve, -r, np.zeros(self.n),
                            rtol=eta, restart=opts.gmres_restart,
                            maxiter=-(-budget // opts.gmres_restart), callback=callback,
                            work=self.krylov_basis)

    def _finish(self, state_data, eps0, v, t, dt, it, change, gmres_start):
        """Continuity with the new velocity, and the step's statistics."""
        opts, stats, trial = self.opts, self.stats, self.trial
        t1 = t + 0.5 * dt
        trial[0] = eps0
        if opts.implicit_pressure:
            theta = opts.pressure_theta
            trial[1:] = (1.0 - theta) * state_data[1:] + theta * v
        else:  # forward-backward: continuity with the new velocity
            trial[1:] = v
        r_mass = K.evolution_rate(trial, t1, self.dx, self.g, self.mat_exp, self.kind,
                                  self.par)[0]
        state_data[0] = eps0 + dt * r_mass
        # the layers carry w at mid-step (in v); the post-step hook, called once the step
        # is accepted, moves them to the walls just after its end, so that a square-wave
        # switch there is no jump inside the step for the error estimate to see
        state_data[1:] = v
        stats["picard_last"] = it
        stats["picard_max"] = max(stats["picard_max"], it)
        stats["picard_total"] += it
        stats["picard_change"] = change
        stats["precond_setups"] = self.precond.setups
        if it > 0 and change < opts.picard_tol or self.newtonian:
            stats["history"].append((t, dt, it, stats["gmres_total"] - gmres_start))
