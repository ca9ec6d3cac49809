"""The production step limits (``PowderFlowPDE.stability_limits``, which the Simulation's
step choice reads through ``Simulation.initial_limits`` and the ``stable_dt`` tracker)
against the formulas of the spec (``/work/shared/spec/model.md`` sections 2-4, docs/theory.md
"Time stepping"), evaluated here by hand from the scene's numbers:

- advective ``1 / max sum_a |v_a| / dx_a``;
- acoustic ``1 / max (c sqrt(sum_a 1/dx_a^2) + sum_a |v_a|/dx_a)``, ``c^2 = P'(eps)/rho_s``;
- viscous ``rho / (2 (kap + 4/3 mu) sum_a 1/dx_a^2)``, for the powder
  ``rho dx^2 q / (2 d P (1 + 4/3 sin^2 phi))`` (spec section 4), for the Newtonian fluid
  (no bulk viscosity) ``rho / (2 (4/3) mu_N sum_a 1/dx_a^2)``;

where the sums run over the axes with more than one cell. No step size of the code is
read back: every expected number is computed from the material constants and the state.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pde_powder.scene import load_scene
from pde_powder.simulation import Simulation


def _sim(name, overrides):
    return Simulation(load_scene(name, overrides + ["diagnostics.progress=false"]),
                      progress=False)


# --- Newtonian: glycerin box, uniform eps0, a hand-set velocity field --------------------

@pytest.fixture(scope="module")
def newtonian():
    sim = _sim("glycerin-box", ["grid.cells=[3,8,4]"])
    state = sim.state0.copy()
    x, y, z = (sim.grid.cell_coords[..., a] for a in range(3))
    W, L, H = sim.scene.box.size
    state.data[1] = 0.02 * np.sin(math.pi * y / L)
    state.data[2] = -0.01 * x / W
    state.data[3] = 0.005 * z / H
    return sim, state


def test_newtonian_limits_match_the_spec_formulas(newtonian):
    sim, state = newtonian
    m = sim.scene.material
    dx, dy, dz = (s / n for s, n in zip(sim.scene.box.size, sim.scene.grid.cells))
    inv2 = 1 / dx**2 + 1 / dy**2 + 1 / dz**2
    eps = state.data[0]
    assert np.ptp(eps) == 0.0  # uniform start: rho = rho_s eps everywhere
    # P = rho_s c^2 (eps/eps0 - 1): P' = rho_s c^2 / eps0, so c_wave = c / sqrt(eps0)
    c_wave = m.sound_speed / math.sqrt(m.eps0)
    adv = np.abs(state.data[1]) / dx + np.abs(state.data[2]) / dy + np.abs(state.data[3]) / dz
    rho = m.rho_s * float(eps.min())
    expect = {
        "advective": 1 / adv.max(),
        "acoustic": 1 / np.max(c_wave * math.sqrt(inv2) + adv),
        "viscous": rho / (2 * (4 / 3) * m.mu * inv2),
    }
    got = sim.pde.stability_limits(state)
    for key, value in expect.items():
        assert got[key] == pytest.approx(value, rel=1e-12), key


def test_newtonian_initial_limits_add_the_wall_speed(newtonian):
    """At rest the Simulation adds the fastest wall's speed as |v| along every active axis."""
    sim, _ = newtonian
    m = sim.scene.material
    spacing = [s / n for s, n in zip(sim.scene.box.size, sim.scene.grid.cells)]
    v_ref = max(abs(w.speed) for _, w in sim.scene.walls.items() if w.moving)
    assert v_ref > 0
    rate = sum(v_ref / d for d in spacing)
    inv2 = sum(1 / d**2 for d in spacing)
    lim = sim.initial_limits()
    assert lim["advective"] == pytest.approx(1 / rate, rel=1e-12)
    c_wave = m.sound_speed / math.sqrt(m.eps0)
    assert lim["acoustic"] == pytest.approx(1 / (c_wave * math.sqrt(inv2) + rate), rel=1e-12)


# --- powder: steady simple shear in the periodic shear box --------------------------------

N = 6
BOX = 0.02      # m
U = 0.01        # m/s, walls at +U (y = 0) and -U (y = L): shear rate 2U/L = 1/s
EPS0 = 0.58


@pytest.fixture(scope="module")
def powder():
    h = BOX / N
    sim = _sim("paper-box", [
        f"box.size=[{BOX},{BOX},{h}]", f"grid.cells=[{N},{N},1]", "gravity=[0,0,0]",
        'material={kind="powder"}', f'initial={{kind="uniform",eps={EPS0}}}',
        'walls.x_lo={kind="periodic"}', 'walls.x_hi={kind="periodic"}',
        'walls.z_lo={kind="periodic"}', 'walls.z_hi={kind="periodic"}',
        f'walls.y_lo={{kind="moving",speed={U},direction=[1,0,0],waveform="constant"}}',
        f'walls.y_hi={{kind="moving",speed={-U},direction=[1,0,0],waveform="constant"}}',
        "run.t_end=1e-4", "run.save_every=1e-4"])
    state = sim.state0.copy()
    y = sim.grid.cell_coords[..., 1]
    state.data[1] = U * (1 - 2 * y / BOX)  # matches both walls: uniform shear up to the walls
    state.data[2:] = 0.0
    return sim, state


def _pressure(eps, m):
    """Spec section 2: P = Fr max(eps - eps_min, 0)^eta / max(eps_max - eps, delta)^p (Pa)."""
    return m.Fr * max(eps - m.eps_min, 0.0) ** m.eta / max(m.eps_max - eps, m.delta) ** m.p


def _dpressure(eps, m):
    """dP/deps (Pa) of ``_pressure`` by hand (eps_min < eps < eps_max - delta)."""
    a, b = eps - m.eps_min, m.eps_max - eps
    return m.Fr * (m.eta * a ** (m.eta - 1) / b**m.p + m.p * a**m.eta / b ** (m.p + 1))


def test_powder_limits_match_the_spec_formulas(powder):
    sim, state = powder
    m = sim.scene.material
    assert m.kind == "powder" and m.mu_cap is None
    assert m.eps_min < EPS0 < m.eps_max - m.delta
    h = BOX / N
    d = 2                                    # x and y active; z is one periodic cell
    sin2 = math.sin(math.radians(m.phi_deg)) ** 2
    gdot = 2 * U / BOX
    # D_xy = -1/2 dv_x/dy = gdot/2 is the only strain rate: J2 = gdot^2/4, div v = 0
    q = math.sqrt(4 * sin2 * gdot**2 / 4 + m.gdot_min**2)
    P = _pressure(EPS0, m)
    rho = m.rho_s * EPS0
    viscous = rho * h**2 * q / (2 * d * P * (1 + 4 / 3 * sin2))
    c = math.sqrt(_dpressure(EPS0, m) / m.rho_s)
    vmax = U * (1 - 1 / N)                   # |v_x| at the cell centres next to the walls
    acoustic = 1 / (c * math.sqrt(d) / h + vmax / h)
    got = sim.pde.stability_limits(state)
    assert got["viscous"] == pytest.approx(viscous, rel=1e-9)
    assert got["acoustic"] == pytest.approx(acoustic, rel=1e-9)
    assert got["advective"] == pytest.approx(h / vmax, rel=1e-12)
    # the scale the spec quotes for the device: a viscous step far below the acoustic one
    assert got["viscous"] < 1e-2 * got["acoustic"]


def test_powder_at_rest_takes_gdot_min_in_the_viscous_limit(powder):
    """At rest q = gdot_min (J2 = div v = 0) on every interior face, the largest
    viscosities, and the walls' velocity jump only lowers them at the wall faces."""
    sim, _ = powder
    m = sim.scene.material
    state = sim.state0.copy()
    state.data[1:] = 0.0
    h = BOX / N
    sin2 = math.sin(math.radians(m.phi_deg)) ** 2
    P = _pressure(EPS0, m)
    expect = m.rho_s * EPS0 * h**2 * m.gdot_min / (2 * 2 * P * (1 + 4 / 3 * sin2))
    got = sim.pde.stability_limits(state)
    assert got["viscous"] == pytest.approx(expect, rel=1e-9)
    assert math.isinf(got["advective"])
