"""``pde-powder run SCENE --explain``: what a :class:`~pde_powder.simulation.Simulation`
computes and why, as text (nothing is compiled or run)."""

from __future__ import annotations

import math

import numpy as np

SIDES = ("x_lo", "x_hi", "y_lo", "y_hi", "z_lo", "z_hi")


def stored_times(t_start: float, t_end: float, save_every: float, resumed: bool = False) -> int:
    """Number of states a run stores: every ``save_every`` s on the grid of the whole
    run, and the state at ``t_end`` (a resumed run does not store its first state)."""
    tol = 1e-9 * max(save_every, t_end)
    k_first = (math.floor(t_start / save_every + 1e-9) + 1 if resumed
               else math.ceil(t_start / save_every - 1e-9))
    k_last = math.ceil((t_end - tol) / save_every)  # this one is t_end itself
    return max(0, k_last - k_first + 1)


def step_estimate(sim) -> str:
    """The number of steps, as text: exact for fixed steps. For an adaptive run the error
    control sets the count: the semi-implicit stepper takes at least the steps of the
    largest allowed step (run.dt_max, else the save interval, and the tracker interval);
    the count of the fixed step at the initial explicit limits is given for comparison
    (on fine grids it steps far beyond them, on coarse ones the error control can take
    more). An explicit stepper stays within its stability limit, which bounds its count
    from below."""
    run = sim.scene.run
    span = run.t_end - sim.t_start
    if not run.adaptive:
        return f"{max(1, round(span / sim.dt))} steps"
    n_fixed = max(1, math.ceil(span / sim.dt))
    control = f"adaptive: the error control (run.tolerance = {run.tolerance:g}) sets the count"
    if sim.stepper.name == "semi-implicit":
        dt_cap = run.dt_max if run.dt_max is not None else run.save_every
        n_low = max(1, math.ceil(span / min(dt_cap, sim.tracker_interval())))
        return (f"{control}, at least {n_low} steps; the fixed step at the initial explicit "
                f"limits would take {n_fixed}, which this stepper steps beyond")
    n_stable = max(1, math.ceil(span * run.cfl / sim.dt))  # steps at the limit itself
    return f"{control}, at least about {n_stable} steps (the stability limit bounds each step)"


def explain(sim) -> str:
    """What ``sim`` computes and why: the terms of the compiled rate, the boundary
    operators, the stepper, the trackers and the output."""
    scene, run = sim.scene, sim.scene.run
    terms, why = sim.pde.rate_terms(sim.grid)
    lines = [f"scene {scene.name}: grid {sim.grid.shape}, {sim.grid.num_cells} cells, "
             f"threads {sim.threads}"]
    if scene.model.specialise:
        lines.append(f"rate: specialised variant {terms.key} "
                     f"({'all terms' if terms.is_full() else 'reduced'}; compiled once, "
                     "then loaded from the disk cache)")
    else:
        lines.append("rate: full fused kernel (model.specialise = false)")
    for name, reason in why.items():
        lines.append(f"  {name:13s} {reason}")
    lines.extend(explain_material(sim))
    lines.append("boundary operators:")
    for side in SIDES:
        wall = scene.walls[side]
        detail = ""
        if wall.moving:
            detail = (f": speed {wall.speed:g} m/s along {wall.direction}, "
                      f"{wall.waveform} waveform" + (f", period {wall.period:g} s"
                                                     if wall.period else ""))
        if getattr(wall, "friction_deg", None) is not None:
            detail += (f"{',' if detail else ':'} Coulomb friction phi_w = "
                       f"{wall.friction_deg:g} deg (tan {math.tan(math.radians(wall.friction_deg)):.3g}"
                       "; sticks while the traction needed is at most tan(phi_w) P, else "
                       "slips passing it)")
        skipped = not terms.axes[SIDES.index(side) // 2]
        lines.append(f"  {side:5s} {wall.kind}{detail}"
                     + ("  (not applied: no face loop along this axis)" if skipped else ""))
        if getattr(wall, "stick_layer", None):
            lines.append(f"        stick layer: the first cell layer carries the wall velocity "
                         f"(imposed after every step{_stick_how(sim)}; its eps still moves); "
                         "the wall force includes the force that holds it")
    first = "first step" if run.adaptive else "dt"
    lines.append(f"stepper: {sim.stepper.name}, {first} {sim.dt:.4g} s, t_end {run.t_end:g} s "
                 f"({step_estimate(sim)}), backend {run.backend}")
    if sim.stepper.name == "semi-implicit":
        lines.append("  its explicit part and mass update evaluate the full fused kernel "
                     "(all terms), not the variant above")
    if sim.stepper.name == "runge-kutta":
        from .stepping.compiled_rk import compiled_loop_reason
        lines.append("  time loop: " + compiled_loop_reason(sim.pde, sim.grid, run.adaptive,
                                                             run.backend)[1])
    interval = sim.tracker_interval()
    if scene.diagnostics.trackers:
        lines.append(f"trackers (every {interval:.4g} s and at t_end): "
                     + ", ".join(scene.diagnostics.trackers))
    else:
        lines.append("trackers: none")
    if scene.diagnostics.probes:  # tracker "probes": trilinear, clamped at the walls
        lines.append(f"probes (every {interval:.4g} s, eps and v trilinear from the cell "
                     "centres): " + ", ".join(f"{p.name} at {list(p.at)} m"
                                              for p in scene.diagnostics.probes))
    if getattr(sim, "wall_limit", None):
        lines.append(f"wall-clock limit: {sim.wall_limit:g} s (stops before it, resumable)")
    lines.extend(explain_output(sim))
    return "\n".join(lines)


def explain_material(sim) -> list[str]:
    """Lines of :func:`explain` on the material law (mu-i: its constants, the low-I branch
    and the Newton tangent it gets); none for the other kinds (the rate line names them)."""
    m = sim.scene.material
    if m.kind != "mu-i":
        return []
    from .physics import materials as M  # the packed constants, as the kernels read them

    mat = sim.pde.mat
    lines = [f"material: mu-i, mu(I) = {m.mu_s:g} + ({m.mu_2:g} - {m.mu_s:g}) / (1 + "
             f"{m.i_0:g} / I), I = |gdot| {m.grain_diameter:g} m / sqrt(P / {m.rho_s:g} "
             "kg/m^3); mu = P mu(I)^2 / q, kap = P / q, q = sqrt(mu(I)^2 |gdot|^2 + (div v)^2 "
             f"+ gdot_min^2), gdot_min = {m.gdot_min:.4g} 1/s"
             + (f", mu_cap = {m.mu_cap:g} Pa s" if m.mu_cap else "")]
    from .physics.mu_i import well_posed_range

    i_2 = well_posed_range(m.mu_s, m.mu_2, m.i_0)[1]
    if m.regularisation == "barker-gray":
        lines.append(f"  regularisation barker-gray: below I_1^N = {mat[M.MAT_I_SWITCH]:.4g}, "
                     f"mu(I) = sqrt({mat[M.MAT_ALPHA]:g} / ln({mat[M.MAT_A_REG]:.5g} / I)) "
                     f"(Barker & Gray 2017); plain mu(I) above, ill-posed above I_2^N = "
                     f"{i_2:.4g}")
    else:
        lines.append("  regularisation none: plain mu(I), ill-posed outside "
                     f"{well_posed_range(m.mu_s, m.mu_2, m.i_0)[0]:.4g} < I < {i_2:.4g} "
                     "(Barker et al. 2015)")
    if sim.stepper.name == "semi-implicit" and sim.scene.run.nonlinear == "newton":
        lines.append("  Newton tangent: the frozen-viscosity (Picard) operator, N = 0 "
                     "(the mu'(I) terms of the flow direction are not linearised)")
    return lines


def _stick_how(sim) -> str:
    """How the stepper of ``sim`` treats the stick layers' velocities, for :func:`explain`."""
    if sim.stepper.name == "semi-implicit":
        return "; fixed unknowns (Dirichlet rows) of the implicit solve"
    return "; the rate of their velocity is the wall acceleration"


def explain_output(sim) -> list[str]:
    """Lines of :func:`explain` on what is stored: file, fields, planes, interval."""
    run = sim.scene.run
    if sim.output is None:
        why_none = "diagnostics.fields = []" if not sim.fields else "no output file asked"
        return [f"output: none ({why_none})"]
    n_cells = int(np.prod(sim.grid.shape))
    full = sum(1 if f == "eps" else 3 for f in sim.fields) * n_cells
    n_saves = stored_times(sim.t_start, run.t_end, run.save_every,
                           resumed=sim.resumed_from is not None)
    lines = [f"output: {sim.output}, fields {', '.join(sim.fields)}, every "
             f"{run.save_every:.4g} s and at t_end ({n_saves} stored times)",
             f"  beside it: {sim.output.with_suffix('.xdmf').name} (opens in ParaView) and "
             f"{sim.output.stem}.trackers.csv; the tracker series are also in the file "
             "(group trackers)"]
    if sim.planes is None:
        lines.append(f"  stored: the full 3D fields on the {sim.grid.shape} grid "
                     f"({full} values per stored time; diagnostics.planes stores 2D "
                     "slices only)")
        return lines
    info = sim.planes.info
    size = len(sim.planes.labels) * int(np.prod(sim.planes.grid.shape))
    axes = "-".join(info["plane_grid_axes"])
    lines.append(f"  stored: {len(info['planes'])} plane(s) normal to {info['plane_axis']} "
                 f"(diagnostics.planes), each on the {axes} grid {sim.planes.grid.shape}: "
                 f"{size} values per stored time instead of {full} for the 3D fields")
    for p in info["planes"]:
        asked = f"asked at {p['at_m']:g} m" if p["at_m"] is not None else "asked by index"
        lines.append(f"  plane {p['axis']} index {p['index']}: {p['axis']} = "
                     f"{p['coordinate_m']:.6g} m (cell centre; {asked}), "
                     f"{', '.join(p['labels'])}")
    return lines
