"""Every registered stepper runs; unstable runs stop cleanly with the output kept."""

import math

import numpy as np
import pde
import pytest

from pde_powder.diagnostics import SimulationUnstable
from pde_powder.scene import load_scene
from pde_powder.simulation import Simulation
from pde_powder.stepping import STEPPERS

SMALL = ["grid.cells=[4,12,6]", "run.t_end=0.22"]


@pytest.mark.parametrize("name", sorted(STEPPERS))
def test_every_stepper_runs_the_glycerin_box(name):
    sim = Simulation(load_scene("glycerin-box", SMALL + [f"run.stepper=\"{name}\""]),
                     progress=False)
    res = sim.run()
    assert np.all(np.isfinite(res.state.data))
    assert 0.0 < np.abs(res.state.data[1:]).max() < 0.13 * 1.01
    assert abs(res.trackers["mass_drift"].values[-1]) < 1e-12


@pytest.mark.parametrize("name", sorted(n for n, s in STEPPERS.items() if s.adaptive))
def test_adaptive_steppers_run(name):
    sim = Simulation(load_scene("glycerin-box", SMALL + [f"run.stepper=\"{name}\"",
                                                         "run.adaptive=true",
                                                         "run.tolerance=1e-4"]), progress=False)
    res = sim.run()
    assert np.all(np.isfinite(res.state.data))
    assert abs(res.trackers["mass_drift"].values[-1]) < 1e-12


def _rk4_stability_extents():
    """(negative real axis, imaginary axis) extents of classical RK4's stability region,
    |R(z)| <= 1 with R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24 (2.785 and 2 sqrt(2))."""
    from scipy.optimize import brentq

    def gain(z):
        return abs(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24) - 1

    return -brentq(lambda x: gain(x), -3.0, -2.5), brentq(lambda y: gain(1j * y), 2.5, 3.0)


def test_automatic_step_respects_the_limits():
    """The automatic RK4 step of the small glycerin box against the explicit limits
    written out here from the scene's numbers (spec sections 3 and 4): at rest with the
    walls' speed v0 as |v|, acoustic dt = 1 / (c sqrt(sum 1/dx_a^2) + v0 sum 1/dx_a) with
    c^2 = P'/rho_s = c_s^2/eps0 (the 3D form of dx / (|v| + c)), viscous (forward Euler on
    the momentum diffusion, normal-stress coefficient 4/3 mu) dt = rho / (2 (4/3) mu
    sum 1/dx_a^2), advective dt = 1 / (v0 sum 1/dx_a); RK4's stability extents from its
    polynomial. The step is cfl times the tightest of them, shortened to the largest step
    that divides save_every."""
    sim = Simulation(load_scene("glycerin-box", SMALL), progress=False)
    run, m = sim.scene.run, sim.scene.material
    assert (run.stepper, m.kind, run.dt) == ("runge-kutta", "newtonian", None)
    v0 = 0.13  # the device's wall speed (spec section 4)
    dx = np.array(sim.scene.box.size) / np.array([4, 12, 6])
    s1, s2 = float(np.sum(1 / dx)), float(np.sum(1 / dx**2))
    c = m.sound_speed / math.sqrt(m.eps0)
    rho = m.rho_s * 1.0  # uniform eps = 1 at the start
    acoustic = 1 / (c * math.sqrt(s2) + v0 * s1)
    viscous = rho / (2 * (4 / 3) * m.mu * s2)
    advective = 1 / (v0 * s1)
    assert sim.limits["acoustic"] == pytest.approx(acoustic, rel=1e-12)
    assert sim.limits["viscous"] == pytest.approx(viscous, rel=1e-12)
    assert sim.limits["advective"] == pytest.approx(advective, rel=1e-12)
    real, imag = _rk4_stability_extents()
    assert real == pytest.approx(2.7853, abs=1e-4) and imag == pytest.approx(2 * math.sqrt(2))
    # viscous: its limit is the forward-Euler bound, whose real extent is 2
    bound = run.cfl * min(viscous * real / 2, acoustic * imag, advective)
    assert sim.dt <= bound * (1 + 1e-12)
    n = run.save_every / sim.dt
    assert abs(n - round(n)) < 1e-9  # stored times fall on steps
    assert run.save_every / (round(n) - 1) > bound  # n is the fewest whole steps


def test_unstable_run_stops_with_message_and_readable_output(tmp_path):
    out = tmp_path / "blowup.h5"
    scene = load_scene("glycerin-box", SMALL + ["run.dt=0.02", "run.t_end=2.0",
                                                "run.stepper=\"euler\""])
    with pytest.raises(SimulationUnstable, match="unstable at t =") as info:
        Simulation(scene, out, progress=False).run()
    assert "run.dt" in str(info.value) and str(out) in str(info.value)
    st = pde.FileStorage(str(out), write_mode="read_only")
    assert len(st) >= 1
    assert st.info["successful"] is False
    assert "unstable" in st.info["stop_reason"]
    for i in range(len(st)):  # nothing non-finite was written unannounced
        assert np.all(np.isfinite(st[i].data))
    assert st.times[-1] < 2.0


def test_layering_physics_imports_no_io_or_pde():
    import subprocess
    import sys

    code = ("import sys, pde_powder.physics.fv_kernel, pde_powder.physics.reference;"
            "bad = [m for m in ('pde', 'h5py', 'matplotlib') if m in sys.modules];"
            "print(','.join(bad))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.strip() == ""


def test_py_pde_numba_backend_uses_our_compiled_rate():
    """run.backend = "numba" goes through PowderFlowPDE.make_evolution_rate (py-pde jit
    stepper) and gives the same states as the Python loop around the same kernel.

    With the Euler stepper: py-pde compiles its whole stepper around the rate on every run
    (closures cannot be cached), and its Runge-Kutta stepper, with four calls of the rate,
    took 5-9 times as long to compile on the 2-core VM (about 400 s against 43 s under
    load); what is checked here is the rate that py-pde calls, which is the same for every
    stepper."""
    over = ["grid.cells=[1,32,1]", "run.t_end=0.11", 'run.stepper="euler"']
    a = Simulation(load_scene("plates", over + ["run.backend=\"numba\""]), progress=False).run()
    b = Simulation(load_scene("plates", over + ["run.backend=\"numpy\""]), progress=False).run()
    assert a.info["solver"]["backend"]["name"] == "numba"
    assert b.info["solver"]["backend"]["name"] == "numpy"
    np.testing.assert_allclose(a.state.data, b.state.data, rtol=0, atol=1e-14)
    assert np.abs(a.state.data[1]).max() > 0.05


@pytest.mark.parametrize("name", sorted(STEPPERS))
def test_every_stepper_runs_the_powder_box(name):
    over = ["grid.cells=[3,8,4]", "run.t_end=0.004", "run.save_every=0.002",
            "material={kind=\"powder\",mu_cap=100.0}", "run.adaptive=false",
            f"run.stepper=\"{name}\""]
    sim = Simulation(load_scene("paper-box", over), progress=False)
    res = sim.run()
    eps = res.state.data[0]
    assert np.all(np.isfinite(res.state.data))
    assert eps.min() > 0.45 and eps.max() < 0.64
    assert abs(res.trackers["mass_drift"].values[-1]) < 1e-12
    assert np.abs(res.state.data[1]).max() > 0  # the walls set the powder in motion
