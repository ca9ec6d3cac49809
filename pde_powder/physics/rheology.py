"""Pointwise constitutive kernels of the frictional powder and the Newtonian fluid.

Every ``numba`` kernel works on scalars (floats) and is compiled with
``inline="always"`` so that a fused finite-volume kernel can inline it; each has a
vectorised numpy twin with the suffix ``_np`` that is written independently (it
does not call the compiled kernel), so the two can check each other.

Choices fixed by the model spec (``shared/spec/model.md`` section 2), which differ
from a literal reading of the paper:

- Viscosities carry ``sin^2(phi)``: ``mu = P sin^2(phi) / q``, ``kap = P / q``
  (associated flow), with ``q = sqrt(4 sin^2(phi) J2 + (div v)^2 + gdot_min^2)``.
- The invariant is ``J2 = 1/2 devD:devD`` (MFiX ``I2_devD_s``), not ``devD:devD``;
  this gives ``|T_xy| = P sin(phi)`` in steady simple shear (``devD:devD`` would
  give ``P sin(phi)/sqrt(2)``).
- ``P = 0`` below ``eps_min`` (the printed formula with odd ``eta`` would go
  negative), and the denominator is floored at ``delta`` so ``P`` stays finite near
  random close packing: ``P = Fr max(eps - eps_min, 0)^eta / max(eps_max - eps, delta)^p``.
  Keeping ``eps < eps_max`` is the caller's job.
- Sign convention: compression positive, ``T = -sigma``, ``D = -sym(grad v)``,
  ``T = P I + 2 mu D - lam (div v) I`` with ``lam = kap - 2/3 mu``.

Division guard: ``q`` is floored at ``Q_FLOOR`` (1e-12 1/s), so the viscosities stay
finite (and the fluxes free of 0 * inf) where ``q`` vanishes, which only a kernel called
with ``gdot_min == 0`` at rest can reach (a scene requires ``gdot_min > 0``); there
``mu = P sin^2(phi) / Q_FLOOR`` unless ``mu_cap`` caps it. ``delta == 0`` with
``eps >= eps_max`` is not guarded.
"""

from __future__ import annotations

import math

import numba
import numpy as np

Q_FLOOR = 1e-12
"""float: floor (1/s) of the strain-rate norm q in the viscosities (module docstring)"""

# ---------------------------------------------------------------------------
# pressure laws
# ---------------------------------------------------------------------------


@numba.njit(inline="always", cache=True)
def pressure(eps, Fr, eps_min, eps_max, eta, p, delta):
    """Frictional pressure ``Fr max(eps-eps_min,0)^eta / max(eps_max-eps, delta)^p``.

    Args:
        eps (float): solid volume fraction (-)
        Fr (float): pressure scale (Pa)
        eps_min, eps_max (float): volume fractions where P starts / diverges (-)
        eta, p (float): exponents (-)
        delta (float): floor of ``eps_max - eps`` (-)

    Returns:
        float: pressure P (Pa), 0 for ``eps <= eps_min``
    """
    x = eps - eps_min
    if x <= 0.0:
        return 0.0
    den = eps_max - eps
    if den < delta:
        den = delta
    return Fr * x**eta / den**p


def pressure_np(eps, Fr, eps_min, eps_max, eta, p, delta):
    """Numpy twin of :func:`pressure` (elementwise; eps -, Fr Pa; returns Pa)."""
    eps = np.asarray(eps, dtype=float)
    num = np.power(np.maximum(eps - eps_min, 0.0), eta)
    den = np.power(np.maximum(eps_max - eps, delta), p)
    return Fr * num / den


@numba.njit(inline="always", cache=True)
def dpressure_deps(eps, Fr, eps_min, eps_max, eta, p, delta):
    """Derivative dP/deps of :func:`pressure` (Pa per unit volume fraction).

    Piecewise: 0 for ``eps <= eps_min``; on the delta floor
    (``eps_max - eps <= delta``) only the numerator varies,
    ``Fr eta x^(eta-1) / delta^p``; otherwise
    ``Fr x^(eta-1) [eta / y^p + p x / y^(p+1)]`` with ``x = eps - eps_min``,
    ``y = eps_max - eps``. Arguments as in :func:`pressure`.
    """
    x = eps - eps_min
    if x <= 0.0:
        return 0.0
    y = eps_max - eps
    if y <= delta:
        return Fr * eta * x ** (eta - 1.0) / delta**p
    return Fr * x ** (eta - 1.0) * (eta / y**p + p * x / y ** (p + 1.0))


def dpressure_deps_np(eps, Fr, eps_min, eps_max, eta, p, delta):
    """Numpy twin of :func:`dpressure_deps` (elementwise; returns Pa)."""
    eps = np.asarray(eps, dtype=float)
    x = eps - eps_min
    y = eps_max - eps
    above = x > 0.0
    xs = np.where(above, x, 1.0)  # safe base for negative powers
    on_floor = y <= delta
    ys = np.where(on_floor, delta, y)
    d_num = Fr * eta * np.power(xs, eta - 1.0)
    num = Fr * np.power(xs, eta)
    with np.errstate(divide="ignore", invalid="ignore"):
        # d/deps [num / y^p] = d_num / y^p + p num / y^(p+1)   (y = eps_max - eps)
        free = d_num / np.power(ys, p) + p * num / np.power(ys, p + 1.0)
        floor = d_num / np.power(delta, p)
    return np.where(above, np.where(on_floor, floor, free), 0.0)


@numba.njit(inline="always", cache=True)
def sound_speed_powder(eps, rho_s, Fr, eps_min, eps_max, eta, p, delta):
    """Acoustic speed ``sqrt(dP/deps / rho_s)`` of the frictional powder (m/s), spec 5.7.

    Args:
        rho_s (float): solid density (kg/m^3); other arguments as in :func:`pressure`.
    """
    return math.sqrt(dpressure_deps(eps, Fr, eps_min, eps_max, eta, p, delta) / rho_s)


def sound_speed_powder_np(eps, rho_s, Fr, eps_min, eps_max, eta, p, delta):
    """Numpy twin of :func:`sound_speed_powder` (m/s)."""
    return np.sqrt(dpressure_deps_np(eps, Fr, eps_min, eps_max, eta, p, delta) / rho_s)


@numba.njit(inline="always", cache=True)
def pressure_newtonian(eps, rho_s, c, eps0):
    """Weakly compressible barotropic pressure ``rho_s c^2 (eps/eps0 - 1)`` (Pa).

    Args:
        eps (float): volume fraction (-)
        rho_s (float): material density (kg/m^3)
        c (float): artificial sound speed (m/s)
        eps0 (float): reference volume fraction where P = 0 (-)
    """
    return rho_s * c * c * (eps / eps0 - 1.0)


def pressure_newtonian_np(eps, rho_s, c, eps0):
    """Numpy twin of :func:`pressure_newtonian` (Pa)."""
    return rho_s * c**2 * (np.asarray(eps, dtype=float) / eps0 - 1.0)


# ---------------------------------------------------------------------------
# invariants and viscosities
# ---------------------------------------------------------------------------


@numba.njit(inline="always", cache=True)
def j2_invariant(d11, d22, d33, d12, d23, d13):
    """``J2 = 1/2 devD:devD`` of a symmetric strain rate D (1/s^2).

    ``[(d11-d22)^2 + (d22-d33)^2 + (d33-d11)^2]/6 + d12^2 + d23^2 + d13^2``,
    components in 1/s. Even in D, so the sign convention of D does not matter.
    """
    a = d11 - d22
    b = d22 - d33
    c = d33 - d11
    return (a * a + b * b + c * c) / 6.0 + d12 * d12 + d23 * d23 + d13 * d13


def j2_invariant_np(d11, d22, d33, d12, d23, d13):
    """Numpy twin of :func:`j2_invariant` (1/s^2)."""
    dev = np.stack(np.broadcast_arrays(d11, d22, d33)).astype(float)
    dev = dev - dev.mean(axis=0)
    # 1/2 devD:devD = 1/2 sum dev_ii^2 + off-diagonal squares
    return 0.5 * np.sum(dev**2, axis=0) + np.square(d12) + np.square(d23) + np.square(d13)


@numba.njit(inline="always", cache=True)
def frictional_viscosities(P, J2, divv, sin_phi, gdot_min, mu_cap):
    """Shear and bulk viscosities ``(mu, kap)`` of the frictional powder (Pa s).

    ``q = sqrt(4 sin^2(phi) J2 + divv^2 + gdot_min^2)`` (1/s), ``mu = P sin^2(phi)/q``,
    ``kap = P/q``. If ``mu_cap > 0`` and ``mu > mu_cap`` both are scaled by
    ``mu_cap/mu`` (so ``kap/mu = 1/sin^2(phi)`` is kept); ``mu_cap <= 0``: no cap.

    Args:
        P (float): pressure (Pa)
        J2 (float): second invariant of the deviatoric strain rate (1/s^2)
        divv (float): velocity divergence (1/s)
        sin_phi (float): sine of the internal friction angle (-)
        gdot_min (float): strain-rate regularisation (1/s)
        mu_cap (float): cap on mu (Pa s); <= 0 disables it
    """
    s2 = sin_phi * sin_phi
    q = math.sqrt(4.0 * s2 * J2 + divv * divv + gdot_min * gdot_min)
    if q < Q_FLOOR:  # at rest with gdot_min == 0 (direct calls only)
        q = Q_FLOOR
    mu = P * s2 / q
    kap = P / q
    if mu_cap > 0.0 and mu > mu_cap:
        kap = kap * (mu_cap / mu)
        mu = mu_cap
    return mu, kap


def frictional_viscosities_np(P, J2, divv, sin_phi, gdot_min, mu_cap):
    """Numpy twin of :func:`frictional_viscosities`; returns arrays ``(mu, kap)`` (Pa s)."""
    P = np.asarray(P, dtype=float)
    s2 = sin_phi**2
    q = np.sqrt(4.0 * s2 * np.asarray(J2, dtype=float) + np.square(divv) + gdot_min**2)
    q = np.maximum(q, Q_FLOOR)
    mu = P * s2 / q
    kap = P / q
    if mu_cap is not None and np.any(np.asarray(mu_cap) > 0.0):
        capped = (np.asarray(mu_cap) > 0.0) & (mu > mu_cap)
        with np.errstate(divide="ignore", invalid="ignore"):  # mu = 0 where not capped
            kap = np.where(capped, kap * (mu_cap / mu), kap)
        mu = np.where(capped, mu_cap, mu)
    return mu, kap


# ---------------------------------------------------------------------------
# stress tensors and step limits (numpy only)
# ---------------------------------------------------------------------------


def stress_tensor_np(P, mu, kap, grad_v):
    """Stress ``T = P I + 2 mu D - lam (div v) I`` (Pa), compression positive.

    Args:
        P, mu, kap: pressure (Pa), shear and bulk viscosity (Pa s), shape ``S``
        grad_v: velocity gradient, ``grad_v[..., i, j] = d v_i / d x_j`` (1/s),
            shape ``S + (3, 3)``

    Returns:
        array of shape ``S + (3, 3)``: T with ``D = -1/2 (grad v + grad v^T)``
        and ``lam = kap - 2/3 mu``.
    """
    grad_v = np.asarray(grad_v, dtype=float)
    D = -0.5 * (grad_v + np.swapaxes(grad_v, -1, -2))
    divv = np.trace(grad_v, axis1=-2, axis2=-1)
    P, mu, kap = (np.asarray(a, dtype=float)[..., None, None] for a in (P, mu, kap))
    lam = kap - 2.0 / 3.0 * mu
    eye = np.eye(3)
    return P * eye + 2.0 * mu * D - lam * divv[..., None, None] * eye


def _cap(material):
    cap = getattr(material, "mu_cap", None)
    return 0.0 if cap is None else float(cap)


def powder_stress_np(eps, grad_v, material):
    """Frictional powder stress T (Pa) from volume fraction and velocity gradient.

    Args:
        eps: volume fraction (-), shape ``S``
        grad_v: ``grad_v[..., i, j] = d v_i / d x_j`` (1/s), shape ``S + (3, 3)``
        material: object with attributes ``rho_s`` (kg/m^3), ``phi_deg`` (deg),
            ``eps_min``, ``eps_max``, ``Fr`` (Pa), ``eta``, ``p``, ``delta``,
            ``gdot_min`` (1/s), ``mu_cap`` (Pa s or None = no cap)

    Returns:
        array ``S + (3, 3)``: ``T = P I + 2 mu D - lam (div v) I``
    """
    m = material
    grad_v = np.asarray(grad_v, dtype=float)
    P = pressure_np(eps, m.Fr, m.eps_min, m.eps_max, m.eta, m.p, m.delta)
    D = -0.5 * (grad_v + np.swapaxes(grad_v, -1, -2))
    J2 = j2_invariant_np(D[..., 0, 0], D[..., 1, 1], D[..., 2, 2],
                         D[..., 0, 1], D[..., 1, 2], D[..., 0, 2])
    divv = np.trace(grad_v, axis1=-2, axis2=-1)
    sin_phi = math.sin(math.radians(m.phi_deg))
    mu, kap = frictional_viscosities_np(P, J2, divv, sin_phi, m.gdot_min, _cap(m))
    return stress_tensor_np(P, mu, kap, grad_v)


def viscous_dt_limit_powder_np(eps, J2, divv, material, dx_inv2_sum):
    """Explicit viscous time-step bound ``rho_s eps / (2 (kap + 4/3 mu) dx_inv2_sum)`` (s).

    Args:
        eps: volume fraction (-)
        J2: deviatoric strain-rate invariant (1/s^2)
        divv: velocity divergence (1/s)
        material: as in :func:`powder_stress_np`
        dx_inv2_sum (float): sum over the active axes of ``1/dx^2`` (1/m^2)

    Returns:
        array: bound in s; ``inf`` where the viscosities vanish (P = 0).
    """
    m = material
    eps = np.asarray(eps, dtype=float)
    P = pressure_np(eps, m.Fr, m.eps_min, m.eps_max, m.eta, m.p, m.delta)
    sin_phi = math.sin(math.radians(m.phi_deg))
    mu, kap = frictional_viscosities_np(P, J2, divv, sin_phi, m.gdot_min, _cap(m))
    nu_sum = kap + 4.0 / 3.0 * mu
    with np.errstate(divide="ignore"):
        return np.where(nu_sum > 0.0, m.rho_s * eps / (2.0 * nu_sum * dx_inv2_sum), np.inf)
