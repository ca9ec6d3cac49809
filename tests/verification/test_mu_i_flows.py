"""Steady flow of the mu(I) material down an incline against the closed-form Bagnold profile
(spec section 8), its order in the grid, and the layer below atan(mu_s) coming to rest.

Set-up: a layer H = 1 cm deep, x and y periodic with one cell each, no-slip floor, free
surface on top, gravity tilted by theta (g = 9.81 m/s^2), glass-bead mu(I) with a grain
diameter of 2 mm (large, so that the layer reaches steady state in about a second: the time
to steady state scales as H^2 gdot / (P I mu'(I)) ~ 1 / d), semi-implicit stepper at a
fixed step of 2 ms.

Closed form from the run's own eps(z): P(z) / rho_s = g cos(theta) int_z^H eps (eps
piecewise constant per cell), mu = tan(theta), so I = I_0 (tan(theta) - mu_s) / (mu_2 -
tan(theta)) everywhere, gdot(z) = I sqrt(P(z) / rho_s) / d, and v_x(z) = int_0^z gdot,
integrated exactly cell by cell.

The layer starts at rest from the scheme's hydrostatic equilibrium with zero surface
pressure: with the face pressure the mean of the two cell pressures (docs/theory.md) and the
zero-gradient eps ghost at the free surface, the balance of the face pressures is met by cell
pressures in steps of two cells, P_{k-1} = 2 (P_N + sum_{j >= k} W_j) - P_k (W_j the weight of
cell j per unit area), with the top cell at P_N = P(eps_N). The continuous hydrostatic
profile starts with P_N at about half a cell's weight and creeps towards such a state over
seconds through the bulk viscosity (measured: the surface speed still drifting by 1 % per
0.2 s after 2 s); a surface pressure P_N changes the stress ratio near the floor by
O(P_N / weight) and I by about 8 times that (dI/I = 17 dmu at theta = 25 deg).
"""

import math

import numpy as np
import pde
import pytest
from scipy.optimize import brentq

from pde_powder.physics.rheology import pressure_np
from pde_powder.scene import load_scene
from pde_powder.simulation import Simulation

G, H, D, RHO = 9.81, 0.01, 2e-3, 1400.0
MU_S, MU_2, I_0 = 0.38, 0.64, 0.279
DT = 2e-3


def _scene(nz, theta, t_end, regularisation="barker-gray"):
    th = math.radians(theta)
    ov = [f"box.size=[0.01,0.01,{H}]", f"grid.cells=[1,1,{nz}]",
          *(f'walls.{s}={{kind="periodic"}}' for s in ("x_lo", "x_hi", "y_lo", "y_hi")),
          f"gravity=[{G * math.sin(th)!r},0.0,{-G * math.cos(th)!r}]",
          f'material={{kind="mu-i",grain_diameter={D},regularisation="{regularisation}"}}',
          'diagnostics.trackers=["mass_drift"]', f"run.t_end={t_end}",
          f"run.save_every={t_end / 10}", "run.adaptive=false", f"run.dt={DT}"]
    return load_scene("paper-box", ov)


def discrete_hydrostatic_eps(m, nz, g_normal):
    """eps per cell (bottom to top) of the scheme's equilibrium with P_N = 0 (docstring)."""
    def eps_of(P):
        if P <= 0.0:
            return m.eps_min
        return brentq(lambda e: pressure_np(e, m.Fr, m.eps_min, m.eps_max, m.eta, m.p,
                                            m.delta) - P, m.eps_min, m.eps_max - 1e-12,
                      xtol=1e-15)
    dz = H / nz
    P = np.zeros(nz)
    eps = np.zeros(nz)
    eps[-1] = eps_of(0.0)
    load = 0.0  # P_N + weight above the face below cell k (per unit area, Pa)
    for k in range(nz - 1, 0, -1):
        load += RHO * g_normal * eps[k] * dz
        P[k - 1] = 2.0 * load - P[k]
        eps[k - 1] = eps_of(P[k - 1])
    return eps


def bagnold(eps, theta):
    """Closed-form v_x at the cell centres (m/s) and at the surface from eps(z)."""
    t = math.tan(math.radians(theta))
    inertial = I_0 * (t - MU_S) / (MU_2 - t)
    n = len(eps)
    dz = H / n
    gc = G * math.cos(math.radians(theta))
    above = np.concatenate([np.cumsum(eps[::-1])[::-1][1:], [0.0]]) * dz

    def integral(k, z1, z2):  # int sqrt(P / rho_s) dz over [z1, z2] in cell k, P linear
        a, b = gc * (above[k] + eps[k] * (k + 1) * dz), gc * eps[k]
        return 2.0 / (3.0 * b) * (max(a - b * z1, 0.0) ** 1.5 - max(a - b * z2, 0.0) ** 1.5)

    v, acc = np.zeros(n), 0.0
    for k in range(n):
        v[k] = acc + integral(k, k * dz, (k + 0.5) * dz)
        acc += integral(k, k * dz, (k + 1) * dz)
    return inertial / D * v, inertial / D * acc


def _run(nz, theta, t_end, regularisation="barker-gray", v_start=0.0):
    scene = _scene(nz, theta, t_end, regularisation)
    sim = Simulation(scene, progress=False)
    m = scene.material
    sim.state0.data[0, 0, 0, :] = discrete_hydrostatic_eps(
        m, nz, G * math.cos(math.radians(theta)))
    sim.state0.data[1] = v_start
    storage = pde.MemoryStorage()
    res = sim.run([storage.tracker(t_end / 10)])
    return np.array(storage.times), np.array([s.data for s in storage]), res


THETA = 25.0  # tan = 0.466: between mu_s = 0.38 and mu_2 = 0.64
GRIDS = (8, 16, 32)
T_STEADY = 2.4


@pytest.fixture(scope="module")
def incline():
    out = {}
    for nz in GRIDS:
        t, data, res = _run(nz, THETA, T_STEADY)
        ref, v_surf = bagnold(data[-1, 0, 0, 0], THETA)
        vx = data[-1, 1, 0, 0]
        out[nz] = {"error": float(np.max(np.abs(vx - ref)) / v_surf), "v_surf": v_surf,
                   "drift": float(np.max(np.abs(vx - data[-2, 1, 0, 0])) / v_surf),
                   "mass": res.trackers["mass_drift"].values[-1], "vz": np.abs(data[-1, 3]).max()}
    return out


def test_incline_matches_bagnold_within_2_percent(incline):
    """Finest grid (nz = 32): max |v_x - v_Bagnold| within 2 % of the closed-form surface
    speed (about 0.1 m/s), at a steady state (change over the last 0.24 s below 0.2 %),
    v_z ~ 0, mass to round-off."""
    r = incline[GRIDS[-1]]
    print({nz: {k: round(float(v), 6) for k, v in r_.items()} for nz, r_ in incline.items()})
    assert r["error"] < 0.02, r
    assert r["drift"] < 2e-3, r
    assert r["vz"] < 1e-3 * r["v_surf"]
    assert all(abs(x["mass"]) < 1e-12 for x in incline.values())


def test_incline_order_in_the_grid(incline):
    """The error falls with the grid at an observed order of at least 1.3 per doubling
    (midpoint quadrature of gdot ~ sqrt(P), whose sqrt(H - z) at the surface limits the
    order to 1.5 there and 2 elsewhere)."""
    e = [incline[n]["error"] for n in GRIDS]
    orders = [math.log2(e[i] / e[i + 1]) for i in range(len(e) - 1)]
    print("errors", e, "orders", orders)
    assert all(o > 1.3 for o in orders), (e, orders)


@pytest.mark.parametrize("regularisation", ["barker-gray", "none"])
def test_below_the_static_friction_the_layer_comes_to_rest(regularisation):
    """theta = 15 deg (tan 0.27 < mu_s = 0.38), started at v_x = 5 cm/s: within 0.1 s max |v|
    falls below 2e-3 of the start and then stays (no acceleration). What remains is the
    creep that the gdot_min floor allows: with tau = P mu^2 gdot / sqrt(mu^2 gdot^2 +
    gdot_min^2) = tan(theta) P the shear rate is uniform, gdot_c = (gdot_min / mu) r /
    sqrt(1 - r^2) with r = tan(theta) / mu; plain mu(I) (mu = mu_s at I ~ 0): the top cell
    moves at gdot_c (H - dz/2), checked to 1 %. The regularised branch has mu < mu_s at
    these I (about 0.33), so its floor creep is somewhat faster (bounded by mu = 0.3 here);
    its own creep, I = A_- exp(-alpha / tan^2(theta)) ~ 1e-8, is far smaller."""
    nz, theta = 16, 15.0
    t, data, _ = _run(nz, theta, 1.0, regularisation, v_start=0.05)
    vmax = np.abs(data[:, 1:]).max(axis=(1, 2, 3, 4))
    assert np.all(vmax[1:] < 2e-3 * 0.05), vmax
    assert np.all(np.diff(vmax[1:]) <= 1e-9), vmax
    gmin = _scene(nz, theta, 1.0).material.gdot_min
    tan = math.tan(math.radians(theta))

    def creep(mu):
        r = tan / mu
        return gmin / mu * r / math.sqrt(1.0 - r * r) * (H - 0.5 * H / nz)

    if regularisation == "none":
        assert data[-1, 1, 0, 0, -1] == pytest.approx(creep(MU_S), rel=0.01)
    else:
        assert creep(MU_S) < vmax[-1] < creep(0.3), (vmax[-1], creep(MU_S), creep(0.3))


def test_regularisation_lowers_the_shear_band_growth():
    """Well-posedness benchmark's isochoric shear box (I = 3.8e-4, below I_1^N): on 12 x 12
    cells the regularised mu-i has no growing mode while plain mu(I) and the powder have;
    on 24 x 24 the regularised growth is below half of plain mu(I)'s, which is below the
    powder's (docs/benchmarks.md gives the rates up to 96 cells)."""
    from benchmarks import wellposedness as WP

    def sigma(name, n):
        return WP.spectral_summary(WP.spectrum(n, 0.0, material=WP.MATERIALS[name]),
                                   n)["sigma_max_interior"]

    assert sigma("mu-i barker-gray", 12) < 1e-6 < sigma("mu-i none", 12) < sigma("powder", 12)
    bg, none, powder = (sigma(m, 24) for m in ("mu-i barker-gray", "mu-i none", "powder"))
    assert 0.0 < bg < 0.5 * none < none < powder, (bg, none, powder)
