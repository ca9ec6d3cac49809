"""Well-posedness checks of spec section 6 on the periodic shear box of
``benchmarks/wellposedness.py`` (uncapped powder, eps0 = 0.58, shear rate 1/s).

What is checked, and why these checks are cheap and robust:

1. Physical versus numerical growth in time-stepping runs (n = 6, 4e-4 s, RK4): the
   growth rate of the high-wavenumber perturbation does not change when dt is halved
   (0.5 -> 0.25 of the viscous limit). Tolerance 2 % of |sigma| (+ 1 /s): RK4's error in
   a rate sigma is O((lambda dt)^4) for the resolved modes, and the two runs start from
   the same seeded noise, so any change beyond round-off would be a dt-dependent
   (numerical) growth. Far beyond the limit (4x, past RK4's real-axis bound for the
   stiffest mode of this grid, which the spectrum gives) the same run must blow up or grow
   jump orders of magnitude (x100 is used; measured x2500) instead: that growth is
   numerical.
2. Grid dependence from the semi-discrete spectrum (frozen base, no dt at all): the
   largest growth rate of interior modes in isochoric shear rises with resolution
   (n = 12 -> 24) -- the ill-posedness of spec section 6 -- and at n = 24 it is ordered
   dilating > isochoric > compacting, the spec's expectation (dilating grows fastest,
   compacting least). The test does not assert the spec's x1.6-1.8 / x2 ratios: at
   affordable n the measured ratios are not yet asymptotic (see docs/benchmarks.md).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from benchmarks import wellposedness as WP

N_RUN = 6
T_END = 4e-4


@pytest.fixture(scope="module")
def runs():
    return {f: WP.measure(N_RUN, 0.0, f, T_END) for f in (0.5, 0.25)}


def test_growth_rate_is_dt_independent(runs):
    s1, s2 = runs[0.5]["sigma"], runs[0.25]["sigma"]
    assert math.isfinite(s1) and math.isfinite(s2)
    assert abs(s1 - s2) <= 0.02 * max(abs(s1), abs(s2)) + 1.0, (s1, s2)


@pytest.fixture(scope="module")
def spectrum6():
    return WP.spectrum(N_RUN, 0.0)


def test_far_beyond_the_limit_growth_is_numerical(runs, spectrum6):
    lam_min = min(float(v[0].real.min()) for v in spectrum6.values())
    lim = WP.viscous_limit(N_RUN, 0.0)
    # RK4 is unstable on the negative real axis beyond |z| = 2.785
    frac = 1.5 * 2.785 / (abs(lam_min) * lim)
    r = WP.measure(N_RUN, 0.0, frac, T_END)
    assert runs[0.5]["base_drift"] == 0.0     # the isochoric base is an exact steady state
    # numerical growth: blow-up (guard), or a jump of the perturbation by orders of
    # magnitude within a few steps (|R(lambda dt)| > 1 per step on the stiff modes), which
    # the frictional viscosity mu ~ 1/q then saturates into a finite, wrong state (so the
    # late-time slope alone would not show it; measured: x6.6 stable, x1.6e4 at 3x)
    amp_ok = runs[0.5]["amplification"]
    assert (not r["finite"]) or r["amplification"] > 100 * amp_ok, (r["amplification"], amp_ok)


def test_spectrum_grid_dependence_and_ordering():
    iso = {n: WP.spectral_summary(WP.spectrum(n, 0.0), n)["sigma_max_interior"]
           for n in (12, 24)}
    dil = WP.spectral_summary(WP.spectrum(24, +WP.DIV_RATE), 24)["sigma_max_interior"]
    comp = WP.spectral_summary(WP.spectrum(24, -WP.DIV_RATE), 24)["sigma_max_interior"]
    assert iso[12] > 0 and iso[24] > 1.5 * iso[12], iso
    assert dil > iso[24] > comp, (dil, iso[24], comp)


def test_spectrum_neutral_modes_of_conservation(spectrum6, linear_k0):
    """The neutral modes are the ones the balance laws and the scheme imply, no more.

    Conserved: the total mass only (impermeable walls); x- and y-momentum are not, the
    walls exert forces. In the linearisation this gives, in the x-uniform (k = 0) block,
    the left null vector "sum of eps" (d/dt of the total mass is zero for every
    perturbation) and one zero eigenvalue; its right null vector is the neighbouring
    steady state "same shear flow, other uniform eps" (uniform P and a linear v_x give
    no force). At the x-Nyquist wavenumber k = n/2 the face pressure and face eps (the
    means of two cells, docs/theory.md) do not see an eps checkerboard along x: one more
    zero eigenvalue. Every other mode of every block is away from zero.
    """
    n = N_RUN
    scale = max(float(np.max(np.abs(lam))) for lam, _ in spectrum6.values())
    zeros = {k: int(np.sum(np.abs(lam) < 1e-9 * scale)) for k, (lam, _) in spectrum6.items()}
    assert zeros == {k: int(k in (0, n // 2)) for k in range(n // 2 + 1)}, zeros
    # the k = 0 block built independently: x-uniform perturbations of the numpy twin
    B, nyquist = linear_k0
    lam_ref = np.sort_complex(spectrum6[0][0])
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(B)), lam_ref,
                               atol=1e-8 * scale)
    assert np.max(np.abs(B[:n].sum(axis=0))) <= 1e-12 * scale      # mass: left null vector
    assert np.max(np.abs(B[:, :n].sum(axis=1))) <= 1e-9 * scale     # uniform eps: right one
    assert nyquist <= 1e-9 * scale


@pytest.fixture(scope="module")
def linear_k0():
    """(k = 0 block of the Jacobian about the isochoric base on n = 6, unknowns eps,
    v_x / U, v_y / U per row of cells; largest |rate| per unit amplitude of an eps
    checkerboard along x), by central differences of ``evolution_rate_np``."""
    import warnings

    from pde_powder.physics import fv_kernel as K
    from pde_powder.simulation import Simulation
    n, h = N_RUN, 1e-6
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = Simulation(WP.make_scene(n, T_END), progress=False)
    WP.base_state(sim, 0.0)
    u0 = sim.state0.data.copy()
    args = sim.pde.kernel_args(sim.grid)
    unit = np.array([1.0, WP.U, WP.U])
    B = np.empty((3 * n, 3 * n))
    for f in range(3):
        for j in range(n):
            diff = []
            for sign in (1.0, -1.0):
                d = u0.copy()
                d[f, :, j, 0] += sign * h * unit[f]
                diff.append(K.evolution_rate_np(d, 0.0, *args)[:3, 0, :, 0] / unit[:, None])
            B[:, f * n + j] = ((diff[0] - diff[1]) / (2 * h)).ravel()
    base = K.evolution_rate_np(u0, 0.0, *args)
    d = u0.copy()
    d[0] += h * (-1.0) ** np.arange(n)[:, None, None]
    nyquist = float(np.max(np.abs(K.evolution_rate_np(d, 0.0, *args)[:3] - base[:3]))) / h
    return B, nyquist
