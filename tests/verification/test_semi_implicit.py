"""The semi-implicit stepper: exact Newtonian solutions at steps above the explicit viscous
limit (first order in time, as claimed), and the powder cases at 100x and more."""

import math

import numpy as np
import pde
import pytest

from pde_powder.physics.reference import plates_device, stokes_depth
from pde_powder.physics.rheology import pressure_np
from pde_powder.scene import load_scene
from pde_powder.simulation import Simulation
from pde_powder.stepping.preconditioners import PRECONDITIONERS

T = 1.76
V0 = 0.13
SEMI = 'run.stepper="semi-implicit"'
FIXED = "run.adaptive=false"
COLUMN = [FIXED, "box.size=[0.01,0.01,0.0508]", "walls.x_lo={kind=\"periodic\"}",
          "walls.x_hi={kind=\"periodic\"}", "walls.y_lo={kind=\"periodic\"}",
          "walls.y_hi={kind=\"periodic\"}"]
TRACKERS = 'diagnostics.trackers=["mass_drift","max_speed","wall_force","instability_guard"]'


def _plates_run(dt):
    """(error / v0 against the exact solution over the stored times except the switch
    instants, those stored v_x profiles, dt / explicit viscous limit)."""
    scene = load_scene("plates", ["grid.cells=[1,112,1]", SEMI, f"run.dt={dt!r}"])
    sim = Simulation(scene, progress=False)
    storage = pde.MemoryStorage()
    res = sim.run([storage.tracker(scene.run.save_every)])
    h = scene.box.size[1]
    nu = scene.material.mu / scene.material.rho_s
    y = sim.grid.axes_coords[1]
    err, profiles = 0.0, []
    for t, field in storage.items():
        k = t / (T / 2)
        if abs(k - round(k)) > 1e-6:  # skip the switch instants
            u = field.data[1, 0, :, 0]
            profiles.append(u.copy())
            err = max(err, float(np.abs(u - plates_device(y, t, h, V0, nu, T)).max()))
    assert abs(res.trackers["mass_drift"].values[-1]) < 1e-12
    return err / V0, np.array(profiles), dt / sim.limits["viscous"]


def test_plates_first_order_in_time_beyond_the_explicit_limit():
    """Order in time from successive step halvings on the same grid (the differences of the
    solutions cancel the dt-independent spatial error), and the error against the exact
    solution extrapolated to dt -> 0 is the grid's spatial error, not more: RK4 at
    0.3 dx^2/nu on the same 112 cells is 0.205 % of v0 off (``_plates_errors(112)`` of
    test_newtonian.py, measured), the extrapolation here 0.202 % (measured), asserted
    below 0.21 %."""
    runs = [_plates_run(T / 2 / n) for n in (80, 160, 320)]
    errors = [e for e, _, _ in runs]
    assert runs[0][2] > 8 and runs[-1][2] > 2  # far above the explicit viscous step
    d1 = np.abs(runs[0][1] - runs[1][1]).max()
    d2 = np.abs(runs[1][1] - runs[2][1]).max()
    order = math.log2(d1 / d2)
    assert 0.9 < order < 1.1, (errors, order)
    assert errors[0] > errors[1] > errors[2]
    extrapolated = errors[2] - (errors[1] - errors[2]) / (2**order - 1)
    assert extrapolated < 0.0021, (errors, extrapolated)


def test_stokes_amplitude_and_phase_at_five_times_the_explicit_step():
    scene = load_scene("stokes", [SEMI, f"run.dt={T / 160!r}"])
    sim = Simulation(scene, progress=False)
    assert sim.dt > 5 * sim.limits["viscous"]
    storage = pde.MemoryStorage()
    sim.run([storage.tracker(scene.run.save_every)])
    nu = scene.material.mu / scene.material.rho_s
    d, w = stokes_depth(nu, T), 2 * math.pi / T
    y = sim.grid.axes_coords[1]
    ts = np.array(storage.times)
    sel = ts >= scene.run.t_end - T + 1e-9
    u = np.array([storage[i].data[1, 0, :, 0] for i in range(len(ts))])[sel]
    c = 2 * np.mean(u * np.cos(w * ts[sel])[:, None], axis=0)
    s = 2 * np.mean(u * np.sin(w * ts[sel])[:, None], axis=0)
    near = y < 3 * d
    np.testing.assert_allclose(np.hypot(c, s)[near], V0 * np.exp(-y[near] / d), atol=0.02 * V0)
    np.testing.assert_allclose(np.arctan2(s, c)[near], y[near] / d, atol=0.05)


@pytest.mark.parametrize("pressure", ["explicit", "implicit"])
def test_uncapped_hydrostatic_column_stays_at_rest_at_1000x_the_explicit_step(pressure):
    """At rest within 1e-4 v0, mass to round-off, floor force = weight + lid load to 1e-4:
    the Picard iterations stop at a relative change of 1e-3 with linear solves to 1e-4
    (inexact Picard), which leaves a creep whose stresses are ~1e-5 of the weight."""
    balance_tol = 1e-4
    scene = load_scene("paper-box", COLUMN + [
        "grid.cells=[1,1,10]", "material={kind=\"powder\"}", "run.t_end=0.2",
        "run.save_every=0.05", SEMI, "run.dt=1e-4", TRACKERS, f"run.pressure=\"{pressure}\""])
    sim = Simulation(scene, progress=False)
    assert sim.dt > 1000 * sim.limits["viscous"]
    res = sim.run()
    assert max(res.trackers["max_speed"].values) < 1e-4 * V0
    assert abs(res.trackers["mass_drift"].values[-1]) < 1e-12
    wf = res.trackers["wall_force"].values[-1]
    weight = 9.81 * sim.pde.mass(res.state)
    assert abs((-wf["z_lo"][2] - wf["z_hi"][2]) / weight - 1) < balance_tol


def _tiny_box_fixed_steps(nonlinear, **solver_options):
    scene = load_scene("paper-box", ["grid.cells=[3,16,5]", "run.t_end=0.01",
                                     "run.save_every=0.01", FIXED, "run.dt=1e-3",
                                     f"run.nonlinear=\"{nonlinear}\"",
                                     'diagnostics.trackers=["mass_drift"]'])
    res = Simulation(scene, progress=False).run(solver_options=solver_options)
    return res.state.data.copy(), res.info["solver"]["semi_implicit"]


def test_auto_is_newton_while_no_newton_solve_is_dropped():
    s_a, st_a = _tiny_box_fixed_steps("auto")
    s_n, st_n = _tiny_box_fixed_steps("newton")
    assert st_n["newton_dropped"] == 0 and st_n["newton_steps"] > 0
    assert st_a["newton_waited"] == 0
    assert (st_a["newton_steps"], st_a["picard_total"]) == (st_n["newton_steps"],
                                                            st_n["picard_total"])
    np.testing.assert_array_equal(s_a, s_n)


def test_auto_backs_off_to_picard_while_newton_solves_are_dropped():
    """A Newton GMRES budget of one restart cycle drops every Newton solve: auto then waits
    1, 2, 4, ... attempts with Picard alone, so of n attempts (steps and failed tries) at
    most log2(n) + 1 try Newton. A dropped solve leaves the iterate and the Anderson
    history as they are, so auto's steps are Picard's own iterations: the same states to
    round-off (measured: identical)."""
    budget = {"newton_gmres": 0, "newton_gmres_min": 1}
    s_p, st_p = _tiny_box_fixed_steps("picard")
    s_a, st_a = _tiny_box_fixed_steps("auto", **budget)
    s_n, st_n = _tiny_box_fixed_steps("newton", **budget)
    assert st_n["newton_dropped"] >= 10  # every step of plain Newton drops solves
    attempts = len(st_a["history"])
    tried = attempts - st_a["newton_waited"]
    assert st_a["steps"] == 10 and st_a["newton_dropped"] >= tried
    assert 2 <= tried <= math.log2(attempts) + 1, (tried, attempts)
    assert st_a["newton_dropped"] < st_n["newton_dropped"]
    np.testing.assert_allclose(s_a, s_p, rtol=0, atol=1e-12 * float(np.abs(s_p).max()))


def test_newton_that_stalls_is_given_up_for_picard_and_auto_backs_off(monkeypatch):
    """A tangent operator scaled by 0.3 makes every Newton correction 3.3x too long, so its
    change grows (as the true tangent of the nonsmooth law can at a wall switch) while every
    solve converges: Newton is given up for Picard after two such steps, from the best
    iterate, the steps still end at picard_tol, and auto waits with Picard as it does after
    dropped solves.

    Ending at picard_tol (1e-3) bounds each step's last change, not its distance from the
    step's fixed point, which is the change / (1 - contraction) and Picard contracts slowly
    where the material is at yield: after the ten steps Picard's state is 4.3e-3 of max |v|
    from the converged steps (picard_tol 1e-9), and Newton's and auto's are 4.3e-3 and
    4.4e-3 from Picard's (measured), within the 6e-3 asserted."""
    from pde_powder.physics import viscous_ops

    true_tangent = viscous_ops.tangent_operator_into

    def misleading(*args):
        return 0.3 * true_tangent(*args)

    s_p, _ = _tiny_box_fixed_steps("picard")
    monkeypatch.setattr(viscous_ops, "tangent_operator_into", misleading)
    s_n, st_n = _tiny_box_fixed_steps("newton")
    s_a, st_a = _tiny_box_fixed_steps("auto")
    assert st_n["newton_dropped"] == 0 and st_n["newton_stalled"] >= 2 * st_n["newton_given_up"]
    assert st_n["newton_given_up"] >= 5 and st_n["steps"] == 10
    assert st_a["newton_given_up"] >= 1 and st_a["newton_waited"] >= 1
    assert st_a["newton_given_up"] < st_n["newton_given_up"]
    scale = float(np.abs(s_p[1:]).max())
    for s in (s_n, s_a):
        assert float(np.abs(s[1:] - s_p[1:]).max()) < 6e-3 * scale


@pytest.mark.parametrize("precond,nonlinear",
                         [(p, "newton") for p in sorted(PRECONDITIONERS)] + [("sgs", "picard")])
def test_uncapped_powder_shear_transmits_p_sin_phi_at_1000x_the_explicit_step(precond,
                                                                              nonlinear):
    """Powder between walls sliding at +-U (uniform eps, no gravity): the wall shear stress
    is P sin(phi), independent of the rate (spec 5.2), reached with dt >> explicit limit,
    with every registered preconditioner and both nonlinear solvers."""
    scene = load_scene("plates", [
        "material={kind=\"powder\"}", "initial.kind=\"uniform\"", "initial.eps=0.58",
        "grid.cells=[1,16,1]", "walls.y_lo={kind=\"moving\",speed=0.05,waveform=\"constant\"}",
        "walls.y_hi={kind=\"moving\",speed=-0.05,waveform=\"constant\"}", SEMI,
        "run.t_end=0.03", "run.save_every=0.01", "run.dt=1e-4", TRACKERS,
        f"run.preconditioner=\"{precond}\"", f"run.nonlinear=\"{nonlinear}\""])
    sim = Simulation(scene, progress=False)
    assert sim.dt > 1000 * sim.limits["viscous"]
    res = sim.run()
    m = scene.material
    P = pressure_np(0.58, m.Fr, m.eps_min, m.eps_max, m.eta, m.p, m.delta)
    W, _, H = scene.box.size
    wf = res.trackers["wall_force"].values[-1]
    for side in ("y_lo", "y_hi"):
        np.testing.assert_allclose(abs(wf[side][0]) / (W * H), P * math.sin(math.radians(m.phi_deg)),
                                   rtol=1e-3)
    assert abs(res.trackers["mass_drift"].values[-1]) < 1e-12


def test_implicit_pressure_settles_the_uncapped_column_at_five_times_the_acoustic_step():
    """Started uniform at eps = 0.55 (viscosity cap 100 Pa s: uncapped, the dead material's
    bulk viscosity P / gdot_min ~ 1e5 Pa s makes it compact far more slowly than any
    pressure treatment), the column compacts to the
    lidded hydrostatic profile of spec 5.1 (the same reference as the explicit test in
    test_powder.py) with steps over 5x the acoustic limit and over 100x the viscous one, which the
    linearised implicit pressure allows; mass to round-off, floor carries the weight."""
    from scipy import optimize

    from pde_powder.physics.reference import hydrostatic_powder_closed_form

    scene = load_scene("paper-box", COLUMN + [
        "grid.cells=[1,1,10]", "material={kind=\"powder\",mu_cap=100.0}", "initial.kind=\"uniform\"",
        "initial.eps=0.55", "run.t_end=0.8", "run.save_every=0.2", SEMI, "run.dt=0.01",
        "run.pressure=\"implicit\"",
        TRACKERS])
    sim = Simulation(scene, progress=False)
    assert sim.dt > 5 * sim.limits["acoustic"] and sim.dt > 100 * sim.limits["viscous"]
    res = sim.run()
    assert abs(res.trackers["mass_drift"].values[-1]) < 1e-12
    m = scene.material
    H = scene.box.size[2]
    z = sim.grid.axes_coords[2]

    def profile(d0):
        return hydrostatic_powder_closed_form(H - z + d0, m.Fr, m.eps_min, m.eps_max, m.rho_s,
                                              9.81)[0]

    d0 = optimize.brentq(lambda d: profile(d).mean() - 0.55, 0.0, 0.05)
    eps_ref = profile(d0)
    err0 = np.abs(sim.state0.data[0, 0, 0, :] - eps_ref).max()
    err = np.abs(res.state.data[0, 0, 0, :] - eps_ref).max()
    assert err < 0.15 * err0 and err < 2e-3, (err, err0)
    wf = res.trackers["wall_force"].values[-1]
    weight = 9.81 * sim.pde.mass(res.state)
    assert abs((-wf["z_lo"][2] - wf["z_hi"][2]) / weight - 1) < 1e-2


def test_implicit_pressure_is_stable_where_explicit_pressure_is_not():
    """Glycerin in the device (weakly compressible, c = 2.6 m/s) at 4x the acoustic limit:
    the explicit-pressure step (forward-backward, stable up to the acoustic limit) blows up
    or stops, the implicit one stays bounded by the wall speed and conserves mass."""
    from pde.solvers.base import ConvergenceError

    from pde_powder.diagnostics import SimulationUnstable

    base = ["grid.cells=[3,12,5]", SEMI, "run.t_end=0.22", "run.save_every=0.055"]
    probe = Simulation(load_scene("glycerin-box", base), progress=False)
    dt = 4 * probe.limits["acoustic"]
    dt = 0.055 / math.ceil(0.055 / dt)  # whole steps per save interval
    assert dt > 3 * probe.limits["acoustic"]
    res = Simulation(load_scene("glycerin-box", base + [f"run.dt={dt!r}",
                                                        "run.pressure=\"implicit\""]),
                     progress=False).run()
    assert float(np.abs(res.state.data[1:]).max()) < 1.01 * V0
    assert abs(res.trackers["mass_drift"].values[-1]) < 1e-12
    explicit = Simulation(load_scene("glycerin-box", base + [f"run.dt={dt!r}",
                                                             "run.pressure=\"explicit\""]),
                          progress=False)
    try:
        out = explicit.run()
    except (SimulationUnstable, ConvergenceError):
        return
    assert float(np.abs(out.state.data[1:]).max()) > 2 * V0 or not np.all(np.isfinite(out.state.data))


def test_adaptive_steps_land_on_the_stored_times_and_tighter_tolerance_is_more_accurate():
    """plates with the adaptive semi-implicit stepper: states are stored exactly at the
    multiples of save_every (the steps land on tracker times and wall switches), the error
    against the exact solution (stored times except the switch instants, minus nothing)
    falls when run.tolerance falls, and the steps vary (small after switches)."""
    h_box = None
    errors, spans = [], []
    for tol in (1e-2, 1e-3):
        # implicit pressure: exact here (1D shear, div v = 0) and no acoustic cap on the step
        scene = load_scene("plates", ["grid.cells=[1,112,1]", SEMI, "run.adaptive=true",
                                      "run.pressure=\"implicit\"",
                                      f"run.tolerance={tol!r}", f"run.t_end={T!r}"])
        sim = Simulation(scene, progress=False)
        storage = pde.MemoryStorage()
        res = sim.run([storage.tracker(scene.run.save_every)])
        times = np.array(storage.times)
        np.testing.assert_allclose(times, scene.run.save_every * np.arange(len(times)),
                                   rtol=0, atol=1e-12)
        h_box = scene.box.size[1]
        nu = scene.material.mu / scene.material.rho_s
        y = sim.grid.axes_coords[1]
        err = max(float(np.abs(f.data[1, 0, :, 0] - plates_device(y, t, h_box, V0, nu, T)).max())
                  for t, f in storage.items() if abs(t / (T / 2) - round(t / (T / 2))) > 1e-6)
        errors.append(err / V0)
        st = res.info["solver"]["semi_implicit"]
        spans.append(st["dt_max_used"] / st["dt_min_used"])
    assert errors[1] < 0.7 * errors[0], errors
    assert min(spans) > 3, spans


@pytest.mark.parametrize("theta", [0.5, 0.75, 1.0])
def test_implicit_pressure_acoustic_mode_follows_the_theta_method(theta):
    """A standing acoustic wave in a periodic glycerin column at 3x the acoustic limit.

    For eps = 1 + A cos(k z), v_z = B sin(k z) the kernel's divergence and pressure gradient
    act on the mode with sigma = sin(k dz) / dz, so the linearised semi-discrete system is
    A' = -sigma B, B' = (P'/rho_s) sigma A: an oscillator of frequency
    omega_h = c sigma (c^2 = P'/rho_s for eps = 1). The implicit pressure is the theta
    method on it, so the state after N steps is M^N (A, B) with
    M = (I - theta dt L)^{-1} (I + (1 - theta) dt L) -- derived here, not taken from the code:
    theta = 1/2 keeps the amplitude, theta = 1 damps it by (1 + (omega_h dt)^2)^(-N/2).
    Tiny amplitude and viscosity make the nonlinear and viscous terms negligible."""
    n, amp = 32, 1e-6
    per = [f'walls.{s}={{kind="periodic"}}' for s in ("x_lo", "x_hi", "y_lo", "y_hi", "z_lo", "z_hi")]
    scene = load_scene("glycerin-box", per + [
        "grid.cells=[1,1,32]", "material.mu=1e-6", "run.t_end=0.06", "run.save_every=0.06",
        SEMI, FIXED, 'run.pressure="implicit"', f"run.pressure_theta={theta}", "run.dt=1e-4",
        'diagnostics.trackers=["mass_drift"]'])
    probe = Simulation(scene, progress=False)
    steps = math.ceil(0.06 / (3 * probe.limits["acoustic"]))
    dt = 0.06 / steps
    sim = Simulation(load_scene("glycerin-box", per + [
        "grid.cells=[1,1,32]", "material.mu=1e-6", "run.t_end=0.06", "run.save_every=0.06",
        SEMI, FIXED, 'run.pressure="implicit"', f"run.pressure_theta={theta}", f"run.dt={dt!r}",
        'diagnostics.trackers=["mass_drift"]']), progress=False)
    assert sim.dt > 2.5 * sim.limits["acoustic"]
    z = sim.grid.axes_coords[2]
    dz = sim.grid.discretization[2]
    k = 2 * math.pi / scene.box.size[2]
    sim.state0.data[0] = 1.0 + amp * np.cos(k * z)[None, None, :]
    res = sim.run()
    m = scene.material
    c2 = m.sound_speed**2 / m.eps0  # P'/rho_s
    sigma = math.sin(k * dz) / dz
    L = np.array([[0.0, -sigma], [c2 * sigma, 0.0]])
    M = np.linalg.solve(np.eye(2) - theta * dt * L, np.eye(2) + (1 - theta) * dt * L)
    a_pred, b_pred = np.linalg.matrix_power(M, steps) @ np.array([amp, 0.0])
    eps = res.state.data[0, 0, 0, :]
    vz = res.state.data[3, 0, 0, :]
    # project the final state on the mode
    a_num = 2 * np.mean((eps - 1.0) * np.cos(k * z))
    b_num = 2 * np.mean(vz * np.sin(k * z))
    c = math.sqrt(c2)
    size = math.hypot(a_pred, b_pred / c)  # energy-norm amplitude of the predicted mode
    assert math.hypot(a_num - a_pred, (b_num - b_pred) / c) < 1e-3 * size, (a_num, a_pred, b_num, b_pred)
    if theta == 0.5:
        assert abs(size / amp - 1) < 1e-9  # neutral
    else:
        assert size / amp < 0.5  # damped
    assert abs(res.trackers["mass_drift"].values[-1]) < 1e-12


def test_adaptive_step_that_would_leave_a_sliver_is_split_not_retried():
    """A rejected step whose shorter proposal would leave a sliver before the next tracker
    time is not stretched back to the rejected length (that retries it forever: the capped
    tiny paper box stalls at t = 0.055 s); the remainder is split into two equal steps, and
    the run ends at t_end with every stored time reached."""
    scene = load_scene("paper-box", ["grid.cells=[2,8,3]", f"run.t_end={T / 16!r}",
                                     f"run.save_every={T / 128!r}", "material.mu_cap=100.0",
                                     'diagnostics.trackers=["mass_drift","instability_guard"]'])
    sim = Simulation(scene, progress=False)
    storage = pde.MemoryStorage()
    res = sim.run([storage.tracker(scene.run.save_every)])
    st = res.info["solver"]["semi_implicit"]
    np.testing.assert_allclose(storage.times, scene.run.save_every * np.arange(9), atol=1e-12)
    assert 1 <= st["rejected"] < st["steps"]  # the control did reject steps, but not in a loop
    assert abs(res.trackers["mass_drift"].values[-1]) < 1e-12


def _tiny_paper_box(extra=()):
    scene = load_scene("paper-box", ["grid.cells=[3,16,5]", f"run.t_end={T / 2 + T / 16!r}",
                                     f"run.save_every={T / 16!r}",
                                     'diagnostics.trackers=["mass_drift","instability_guard"]',
                                     *extra])
    return Simulation(scene, progress=False)


def test_adaptive_step_restarts_at_a_wall_switch_that_falls_on_a_stored_time():
    """The walls reverse at T/2, which is also a stored time (T/16 divides it). The restart
    from the first step after a switch applies there too: attempts after the switch with the
    long steps of the calm phase fail Picard several times (about 18 000 wasted GMRES
    iterations per switch on the 2 mm grid). Every attempt at t = T/2 starts at most at the
    run's first step."""
    sim = _tiny_paper_box()
    res = sim.run()
    st = res.info["solver"]["semi_implicit"]
    hist = st["history"]
    first = hist[0][1]
    at_switch = [h for t, h, *_ in hist if abs(t - T / 2) < 1e-12]
    assert at_switch, "no attempt started at the switch"
    assert max(at_switch) <= first * (1 + 1e-12), (first, at_switch)
    calm = [h for t, h, *_ in hist if T / 4 < t < T / 2 - 1e-9]
    assert max(calm) > 100 * first  # the calm phase did take long steps before the switch
    assert abs(res.trackers["mass_drift"].values[-1]) < 1e-12


def test_extrapolated_first_picard_iterate_changes_cost_not_result():
    """The adaptive stepper starts each step's Picard iterations from v^n + dt (dv/dt of the
    last step) instead of v^n. The converged step solves the same equations, so the state
    after the wall switch agrees with the plain start, while fewer Picard iterations are
    needed. The two runs take different steps (the Picard effort enters the control), so
    they agree to the step control's accuracy, not to round-off: measured 2.9e-5 of the
    wall speed in v (the largest speed is 4.9e-3 of it) and 8.4e-6 in eps, asserted below
    1e-4 and 3e-5."""
    runs = {}
    for flag in (True, False):
        sim = _tiny_paper_box()
        res = sim.run(solver_options={"extrapolate": flag})
        runs[flag] = (res.state.data.copy(), res.info["solver"]["semi_implicit"]["picard_total"])
    (s1, p1), (s0, p0) = runs[True], runs[False]
    dv = float(np.abs(s1[1:] - s0[1:]).max())
    assert dv < 1e-4 * V0, dv
    assert float(np.abs(s1[0] - s0[0]).max()) < 3e-5
    assert p1 < p0, (p1, p0)


def test_newton_and_picard_converge_to_the_same_steps_newton_in_fewer_iterations():
    """Both nonlinear solvers iterate to the same fixed point of each step's equations:
    with a tight picard_tol (1e-8) ten fixed steps of the paper box after the impulsive
    start (walls sliding, 3 x 16 x 5 cells, dt 1000x the explicit viscous limit) agree to
    1e-6 of the wall speed; Newton needs well under half of Picard's iterations."""
    runs = {}
    for nonlinear in ("picard", "newton"):
        scene = load_scene("paper-box", ["grid.cells=[3,16,5]", "run.t_end=0.01",
                                         "run.save_every=0.01", FIXED, "run.dt=1e-3",
                                         "run.picard_tol=1e-8", "run.picard_max=400",
                                         f"run.nonlinear=\"{nonlinear}\"",
                                         'diagnostics.trackers=["mass_drift"]'])
        sim = Simulation(scene, progress=False)
        assert sim.dt > 1000 * sim.limits["viscous"]
        res = sim.run()
        st = res.info["solver"]["semi_implicit"]
        assert st["retries"] == 0 and st["accepted_unconverged"] == 0
        runs[nonlinear] = (res.state.data.copy(), st["picard_total"], st["newton_steps"])
    (s_p, it_p, n_p), (s_n, it_n, n_n) = runs["picard"], runs["newton"]
    assert n_p == 0 and n_n > 0
    assert float(np.abs(s_n[1:] - s_p[1:]).max()) < 1e-6 * V0
    assert float(np.abs(s_n[0] - s_p[0]).max()) < 1e-9
    assert it_n < 0.5 * it_p, (it_n, it_p)
