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


def test_far_beyond_the_limit_growth_is_numerical(runs):
    spec = WP.spectrum(N_RUN, 0.0)
    lam_min = min(float(v[0].real.min()) for v in spec.values())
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


def test_spectrum_neutral_modes_of_conservation():
    """Independent sanity check of the linearisation: mass and x-momentum are conserved
    and the kx = 0 block of the isochoric base has a zero eigenvalue (|Re| round-off)."""
    spec = WP.spectrum(6, 0.0)
    lam0 = spec[0][0]
    assert np.min(np.abs(lam0)) < 1e-6 * np.max(np.abs(lam0))
