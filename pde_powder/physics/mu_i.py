"""The compressible mu(I) law (material kind ``mu-i``): friction coefficient, its
Barker & Gray partial regularisation, and the viscosities, with numpy twins.

The law (``shared/spec/model.md`` section 8): the pressure is the powder's P(eps); the
strain-rate norm is ``|gdot| = sqrt(2 D':D') = 2 sqrt(J2)`` with ``J2 = 1/2 D':D'`` of
:func:`.rheology.j2_invariant` (so simple shear ``v_x = gdot z`` has ``|gdot| = gdot``);
the inertial number is ``I = |gdot| d / sqrt(P / rho_s)`` and

    mu(I) = mu_s + (mu_2 - mu_s) / (1 + I_0 / I)                (GDR MiDi 2004, Jop et al. 2006)

Partial regularisation (Barker & Gray 2017, JFM 828, 5-32): plain mu(I) is ill-posed where
the coefficient of their eq. (3.9),

    C(I) = 4 nu^2 - 4 nu + mu^2 (1 - nu / 2)^2,      nu = I mu'(I) / mu(I),

is positive (well-posed where C < 0; Barker, Schaeffer, Bohorquez & Gray 2015, JFM 779).
C(0) = mu_s^2 > 0: the low-I range ``I < I_1^N`` (I_1^N the smallest root of C) is
ill-posed, as is a high-I range ``I > I_2^N``. Below I_1^N the law is replaced by

    mu(I) = sqrt(alpha / ln(A_- / I)),   A_- = I_1^N exp(alpha / mu(I_1^N)^2)   (their eq. 6.4)

(A_- makes mu continuous at I_1^N), with ``alpha = 1.9`` (their choice; also the
``alphaReg`` default of the OpenFOAM-muI module ``muIreg`` of A. Jarosch, which computes
I_1^N by the same root of eq. 3.9). On that branch ``nu = mu^2 / (2 alpha)`` and
``C = nu [4 nu - 4 + 2 alpha (1 - nu / 2)^2]``, negative for small nu exactly when
``alpha < 2``: the branch is well-posed, and mu -> 0 as I -> 0 (slow creep instead of a
yield stress). Their high-I term ``mu_inf I^2`` (zero here) is left out: the high-I range
(I_2^N = 0.86 for the glass-bead defaults, I_1^N = 0.0191) is far above the inertial
numbers of dense flow.

Viscosities (plastic-potential form of the powder law, section 2 of the spec, with mu(I) in
place of sin(phi)): ``q = sqrt(mu(I)^2 |gdot|^2 + (div v)^2 + gdot_min^2)`` (1/s),

    mu = P mu(I)^2 / q,   kap = P / q        (Pa s)

so in isochoric shear (div v = 0, gdot_min << |gdot|) ``mu = mu(I) P / |gdot|`` and simple
shear gives ``|T_xz| = mu(I) P`` (exactly ``mu(I) P |gdot| / sqrt(|gdot|^2 +
(gdot_min/mu)^2)``). Why this form and not ``mu = mu(I) P / |gdot|`` with a separate bulk
law: it is the powder law with a rate-dependent friction coefficient, so it keeps the
powder's dilatancy direction (associated flow, ``kap / mu = 1 / mu(I)^2``), the same
``gdot_min`` floor and the same ``mu_cap`` (both viscosities scaled by ``mu_cap / mu``
where ``mu > mu_cap``; ``mu_cap <= 0``: no cap), and it equals the powder law exactly when
``mu(I) = sin(phi)``. ``P <= 0`` gives (0, 0). The secant shear viscosity is bounded by
``mu_2 P / |gdot|`` (the regularised branch lies below mu_s), so the powder's step limits
with ``sin(phi) -> mu_2`` bound it. ``q`` is floored at :data:`.rheology.Q_FLOOR`.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .rheology import Q_FLOOR

BARKER_GRAY_ALPHA = 1.9
"""float: alpha of the regularised low-I branch (Barker & Gray 2017); must be < 2"""
REGULARISATIONS = ("barker-gray", "none")
"""tuple: allowed values of the scene key ``material.regularisation``"""


# ---------------------------------------------------------------------------
# well-posedness and the regularisation constants (python, at pack time)
# ---------------------------------------------------------------------------
def plain_friction_np(I, mu_s, mu_2, i_0):
    """Plain mu(I) = mu_s + (mu_2 - mu_s) I / (I + I_0) (elementwise, -)."""
    I = np.asarray(I, dtype=float)
    return mu_s + (mu_2 - mu_s) * I / (I + i_0)


def wellposedness_coefficient_np(I, mu, dmu_dI):
    """C(I) of Barker et al. 2015 / Barker & Gray 2017 eq. (3.9) from mu(I) and mu'(I)
    (elementwise); the equations are well-posed where C < 0."""
    nu = np.asarray(I, dtype=float) * dmu_dI / mu
    return 4.0 * nu**2 - 4.0 * nu + mu**2 * (1.0 - 0.5 * nu) ** 2


def plain_wellposedness_np(I, mu_s, mu_2, i_0):
    """C(I) of the plain law (elementwise), mu'(I) = (mu_2 - mu_s) I_0 / (I + I_0)^2."""
    I = np.asarray(I, dtype=float)
    return wellposedness_coefficient_np(I, plain_friction_np(I, mu_s, mu_2, i_0),
                                        (mu_2 - mu_s) * i_0 / (I + i_0) ** 2)


def _bisect(f, lo, hi, n=200):
    flo = f(lo)
    for _ in range(n):
        mid = 0.5 * (lo + hi)
        if (f(mid) > 0.0) == (flo > 0.0):
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-15 * hi:
            break
    return 0.5 * (lo + hi)


def well_posed_range(mu_s, mu_2, i_0):
    """(I_1^N, I_2^N): the range of I where plain mu(I) is well-posed (C < 0).

    Raises ValueError naming the keys if C >= 0 for every I (mu_2 - mu_s too small for
    the rate dependence to make any range well-posed)."""
    f = lambda x: float(plain_wellposedness_np(x, mu_s, mu_2, i_0))  # noqa: E731
    grid = np.geomspace(1e-10, 1e4, 1401)
    neg = np.nonzero(plain_wellposedness_np(grid, mu_s, mu_2, i_0) < 0.0)[0]
    if neg.size == 0:
        raise ValueError(f"material mu_s = {mu_s:g}, mu_2 = {mu_2:g}, i_0 = {i_0:g}: plain "
                         "mu(I) is ill-posed for every I (Barker & Gray 2017 eq. 3.9), so the "
                         "regularisation has no switch point; use a larger mu_2 - mu_s")
    i1 = _bisect(f, grid[neg[0] - 1], grid[neg[0]])
    i2 = _bisect(f, grid[neg[-1]], grid[neg[-1] + 1]) if neg[-1] + 1 < grid.size else math.inf
    return i1, i2


def regularisation_constants(mu_s, mu_2, i_0, regularisation="barker-gray",
                             alpha=BARKER_GRAY_ALPHA):
    """(I_switch, A_-, alpha) of the low-I branch: I_switch = I_1^N and A_- of eq. (6.4)
    for ``"barker-gray"``; (0, 0, 0) for ``"none"`` (the branch is never taken)."""
    if regularisation == "none":
        return 0.0, 0.0, 0.0
    if regularisation != "barker-gray":
        raise ValueError(f"material.regularisation = {regularisation!r}; allowed: "
                         f"{list(REGULARISATIONS)}")
    i1, _ = well_posed_range(mu_s, mu_2, i_0)
    m1 = float(plain_friction_np(i1, mu_s, mu_2, i_0))
    return i1, i1 * math.exp(alpha / m1**2), alpha


# ---------------------------------------------------------------------------
# numba kernels (inlined into the face loops)
# ---------------------------------------------------------------------------
@numba.njit(inline="always", cache=True)
def friction_coefficient(I, mu_s, mu_2, i_0, i_switch, a_reg, alpha):
    """mu(I) (-): the regularised branch ``sqrt(alpha / ln(a_reg / I))`` below ``i_switch``
    (0 at I = 0; ``i_switch = 0`` turns it off), plain mu(I) from ``i_switch`` on."""
    if I < i_switch:
        if I <= 0.0:
            return 0.0
        return math.sqrt(alpha / math.log(a_reg / I))
    if I <= 0.0:  # the limit mu_s, also for i_0 = 0 (a vector with unset slots)
        return mu_s
    return mu_s + (mu_2 - mu_s) * I / (I + i_0)


@numba.njit(inline="always", cache=True)
def mu_i_viscosities(P, J2, divv, rho_s, d, mu_s, mu_2, i_0, i_switch, a_reg, alpha,
                     gdot_min, mu_cap):
    """(mu, kap) in Pa s of the compressible mu(I) law (module docstring).

    Args:
        P (float): pressure (Pa); J2 (float): 1/2 D':D' (1/s^2); divv (float): div v (1/s)
        rho_s (float): grain density (kg/m^3); d (float): grain diameter (m)
        mu_s, mu_2, i_0 (float): the friction law's constants (-)
        i_switch, a_reg, alpha (float): the low-I branch (:func:`regularisation_constants`)
        gdot_min (float): strain-rate floor (1/s); mu_cap (float): cap (Pa s), <= 0: none
    """
    if P <= 0.0:
        return 0.0, 0.0
    gdot = 2.0 * math.sqrt(J2)
    m = friction_coefficient(gdot * d / math.sqrt(P / rho_s), mu_s, mu_2, i_0, i_switch,
                             a_reg, alpha)
    q = math.sqrt(m * m * gdot * gdot + divv * divv + gdot_min * gdot_min)
    if q < Q_FLOOR:
        q = Q_FLOOR
    mu = P * m * m / q
    kap = P / q
    if mu_cap > 0.0 and mu > mu_cap:
        kap = kap * (mu_cap / mu)
        mu = mu_cap
    return mu, kap


# ---------------------------------------------------------------------------
# numpy twins (written on arrays; they do not call the kernels)
# ---------------------------------------------------------------------------
def friction_coefficient_np(I, mu_s, mu_2, i_0, i_switch, a_reg, alpha):
    """Numpy twin of :func:`friction_coefficient` (elementwise, -)."""
    I = np.asarray(I, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        plain = np.where(I > 0.0, plain_friction_np(I, mu_s, mu_2, i_0), mu_s)
    low = I < i_switch
    if not np.any(low):
        return plain
    safe = np.where(low & (I > 0.0), I, 0.5 * a_reg if a_reg > 0 else 1.0)
    reg = np.where(I > 0.0, np.sqrt(alpha / np.log(a_reg / safe)), 0.0)
    return np.where(low, reg, plain)


def mu_i_viscosities_np(P, J2, divv, rho_s, d, mu_s, mu_2, i_0, i_switch, a_reg, alpha,
                        gdot_min, mu_cap):
    """Numpy twin of :func:`mu_i_viscosities`; arrays ``(mu, kap)`` in Pa s."""
    P = np.asarray(P, dtype=float)
    live = P > 0.0
    gdot = np.sqrt(4.0 * np.asarray(J2, dtype=float))
    I = gdot * d / np.sqrt(np.where(live, P, 1.0) / rho_s)
    m = friction_coefficient_np(I, mu_s, mu_2, i_0, i_switch, a_reg, alpha)
    q = np.maximum(np.sqrt((m * gdot) ** 2 + np.square(divv) + gdot_min**2), Q_FLOOR)
    mu = np.where(live, P * m**2 / q, 0.0)
    kap = np.where(live, P / q, 0.0)
    if mu_cap > 0.0:
        capped = mu > mu_cap
        with np.errstate(divide="ignore", invalid="ignore"):
            kap = np.where(capped, kap * (mu_cap / mu), kap)
        mu = np.where(capped, mu_cap, mu)
    return mu, kap


__all__ = ["BARKER_GRAY_ALPHA", "REGULARISATIONS", "friction_coefficient",
           "friction_coefficient_np", "mu_i_viscosities", "mu_i_viscosities_np",
           "plain_friction_np", "plain_wellposedness_np", "regularisation_constants",
           "well_posed_range", "wellposedness_coefficient_np"]
