"""Exact and reference solutions used for verification (spec section 5).

numpy/scipy only (no numba, no py-pde), written independently of the kernels in
:mod:`pde_powder.physics.rheology` so that they can check them. SI units.

Plates sign conventions (mind them):

- spec 5.5 (:func:`plates_step_response`, :func:`plates_square_wave`,
  :func:`plates_periodic`): the wall at y = 0 moves at ``-U s(t)``, the wall at
  y = h at ``+U s(t)``;
- the device (:func:`plates_device`, spec 4): the wall at y = 0 moves at
  ``+v0 s(t)``, the wall at y = L at ``-v0 s(t)``, i.e. the negative of the above.

``s(t)`` is the square wave of the design notes: +1 for ``0 <= t mod T < T/2``,
else -1, switching at ``t_j = j T / 2``.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import integrate, optimize

_CHUNK = 2048  # series terms evaluated at once


# ---------------------------------------------------------------------------
# Newtonian plates (spec 5.5) and Stokes' second problem (spec 5.6)
# ---------------------------------------------------------------------------


def plates_step_response(y, t, h, U, nu, tol=1e-14):
    """Velocity S(y, t) (m/s) between plates started impulsively from rest (spec 5.5).

    ``S = U (2y/h - 1) + sum_{m even} (4U/(m pi)) sin(m pi y/h) exp(-nu m^2 pi^2 t/h^2)``.

    Args:
        y: positions in [0, h] (m)
        t (float): time since the start (s), >= 0
        h (float): gap (m); U (float): wall speed (m/s), y=0 at -U, y=h at +U
        nu (float): kinematic viscosity (m^2/s)
        tol (float): the series stops once the first dropped exp factor is < tol
            (at least 50 terms)

    Returns:
        array like ``y``; at ``t == 0`` the initial state (0 inside, -U / +U on the walls).
    """
    y = np.asarray(y, dtype=float)
    if t < 0:
        raise ValueError("t must be >= 0")
    if t == 0:
        return np.where(y <= 0.0, -U, np.where(y >= h, U, 0.0))
    # m^2 pi^2 nu t / h^2 > -ln(tol)  ->  m > m_tol
    m_tol = math.sqrt(-math.log(tol) * h * h / (nu * math.pi**2 * t))
    n_terms = max(50, int(m_tol / 2) + 2)
    out = U * (2.0 * y / h - 1.0)
    yy = y[..., None]
    for start in range(1, n_terms + 1, _CHUNK):
        m = 2.0 * np.arange(start, min(start + _CHUNK, n_terms + 1))
        amp = 4.0 * U / (m * math.pi) * np.exp(-nu * (m * math.pi / h) ** 2 * t)
        out = out + np.sum(amp * np.sin(m * math.pi * yy / h), axis=-1)
    return out


def plates_square_wave(y, t, h, U, nu, period):
    """Square-wave response from rest (m/s), spec 5.5 convention (y=0 wall at -U s(t)).

    ``u = S(y, t) + sum_{j >= 1, t_j < t} (-1)^j 2 S(y, t - t_j)``, ``t_j = j period/2``,
    with S from :func:`plates_step_response`. Arguments as there; ``period`` in s.
    """
    u = plates_step_response(y, t, h, U, nu)
    j = 1
    while j * period / 2.0 < t:
        tau = t - j * period / 2.0
        # a switch within round-off of t has not diffused yet: use S(y, 0) (the
        # series would need ~1/sqrt(tau) terms)
        tau = 0.0 if tau <= 1e-9 * period else tau
        u = u + (-1) ** j * 2.0 * plates_step_response(y, tau, h, U, nu)
        j += 1
    return u


def _sinh_ratio(a, b):
    """``sinh(a)/sinh(b)`` for complex a, b with Re >= 0, without overflow."""
    return np.exp(a - b) * np.expm1(-2.0 * a) / np.expm1(-2.0 * b)


def plates_periodic(y, t, h, U, nu, period, nmax=None):
    """Time-periodic state of the square-wave-driven plates (m/s), spec 5.5 convention.

    ``u = sum_{n odd} (4U/(n pi)) Im{[sinh(k_n y) - sinh(k_n (h-y))]/sinh(k_n h) e^{i n w t}}``,
    ``k_n = (1+i) sqrt(n w/(2 nu))``, ``w = 2 pi/period``. Sinh ratios are evaluated
    as exponentials (no overflow). On the walls (y = 0, h) the exact wall values
    ``-/+ U s(t)`` are returned. Inside, the series is cut per point where the
    term ``(4U/(n pi)) exp(-Re(k_n) d)`` (d = distance to the nearer wall) falls
    below 1e-16 U, but never beyond the n where ``4U/(n pi) < 1e-6 U``
    (n ~ 1.3e6; slow near the walls), or at ``nmax`` if given.

    Args:
        y: positions in [0, h] (m); t (float): time (s); h: gap (m); U: speed (m/s)
        nu: kinematic viscosity (m^2/s); period: square-wave period (s)
        nmax (int, optional): largest harmonic used at every point
    """
    y = np.asarray(y, dtype=float)
    w = 2.0 * math.pi / period
    tm = math.fmod(t, period)  # exactly periodic: keep the phases n w t small
    if tm < 0:
        tm += period
    s = 1.0 if tm < period / 2.0 else -1.0
    out = np.where(y <= 0.0, -U * s, np.where(y >= h, U * s, 0.0))
    inside = (y > 0.0) & (y < h)
    yi = y[inside]
    if yi.size == 0:
        return out
    if nmax is None:
        d = np.minimum(yi, h - yi)
        n_amp = 4.0 / (math.pi * 1e-6)
        n_need = np.minimum(n_amp, 2.0 * nu * (37.0 / d) ** 2 / w)  # exp(-37) ~ 1e-16
        n_need = np.maximum(n_need, 101.0)
    else:
        n_need = np.full(yi.shape, float(nmax))
    acc = np.zeros(yi.shape)
    n_top = int(n_need.max())
    for n0 in range(1, n_top + 1, 2 * _CHUNK):
        act = n_need >= n0
        n = np.arange(n0, min(n0 + 2 * _CHUNK, n_top + 1), 2, dtype=float)
        k = (1.0 + 1.0j) * np.sqrt(n * w / (2.0 * nu))
        ya = yi[act][:, None]
        ratio = _sinh_ratio(k * ya, k * h) - _sinh_ratio(k * (h - ya), k * h)
        phase = np.exp(1j * n * w * tm)
        terms = (4.0 * U / (n * math.pi)) * np.imag(ratio * phase)
        terms = np.where(n[None, :] <= n_need[act][:, None], terms, 0.0)
        acc[act] += terms.sum(axis=-1)
    out[inside] = acc
    return out


def plates_device(y, t, L, v0, nu, period):
    """Plates in the DEVICE convention (m/s): y=0 wall at ``+v0 s(t)``, y=L at ``-v0 s(t)``.

    The device (spec 4) has the opposite sign to spec 5.5, so this is exactly
    ``-plates_square_wave(y, t, L, v0, nu, period)`` (response from rest).
    """
    return -plates_square_wave(y, t, L, v0, nu, period)


def stokes_depth(nu, period):
    """Penetration depth ``sqrt(2 nu / w)`` (m) of Stokes' second problem, ``w = 2 pi/period``."""
    return math.sqrt(2.0 * nu * period / (2.0 * math.pi))


def stokes_second_problem(y, t, U, nu, period):
    """Stokes' second problem (spec 5.6): ``U exp(-y/d) cos(w t - y/d)`` (m/s).

    Wall at y = 0 moves at ``U cos(w t)``, fluid fills y > 0; ``w = 2 pi/period``,
    ``d = stokes_depth(nu, period)``.
    """
    y = np.asarray(y, dtype=float)
    d = stokes_depth(nu, period)
    w = 2.0 * math.pi / period
    return U * np.exp(-y / d) * np.cos(w * t - y / d)


# ---------------------------------------------------------------------------
# hydrostatic column (spec 5.1)
# ---------------------------------------------------------------------------


def _log1p_minus_quadratic(x):
    """``ln(1+x) - x + x^2/2`` without cancellation (x >= 0)."""
    if x < 0.5:
        k = np.arange(3, 64)
        return float(np.sum((-1.0) ** (k + 1) * x**k / k))
    return math.log1p(x) - x + 0.5 * x * x


def _closed_form_depth(s, Fr, a, b, rho_s, g):
    """Depth (m) at which ``(P/Fr)^(1/3) = s`` for eta = p = 3 (spec 5.1).

    The spec's linear and quadratic terms cancel against the log expansion; this
    is the same expression with that cancellation done analytically.
    """
    c = a * a * (b - a) / b**4
    return 3.0 * Fr / (rho_s * g) * (s**3 / (3.0 * b) + c * _log1p_minus_quadratic(b * s / a))


def hydrostatic_powder_closed_form(depth, Fr, eps_min, eps_max, rho_s, g):
    """Hydrostatic column for eta = p = 3 without the delta floor (spec 5.1).

    The delta floor only matters where ``eps > eps_max - delta``, i.e. far deeper
    than any column of the device; it is ignored here.

    Args:
        depth: depth below the free surface (m), >= 0
        Fr (Pa), eps_min, eps_max (-), rho_s (kg/m^3), g (m/s^2, positive)

    Returns:
        (eps, P): volume fraction (-) and pressure (Pa), shaped like ``depth``;
        ``eps = (a + b s)/(1 + s)``, ``P = Fr s^3`` with s found by brentq.
    """
    depth = np.asarray(depth, dtype=float)
    a, b = eps_min, eps_max
    s = np.zeros(depth.shape)
    for idx, dep in np.ndenumerate(depth):
        if dep < 0:
            raise ValueError("depth must be >= 0")
        if dep == 0:
            continue
        # rho g a <= dP/ddepth <= rho g b brackets P, hence s
        lo = (rho_s * g * a * dep / Fr) ** (1.0 / 3.0) * 0.999
        hi = (rho_s * g * b * dep / Fr) ** (1.0 / 3.0) * 1.001
        s[idx] = optimize.brentq(
            lambda x: _closed_form_depth(x, Fr, a, b, rho_s, g) - dep,
            lo, hi, xtol=1e-300, rtol=1e-15, maxiter=200,
        )
    eps = (a + b * s) / (1.0 + s)
    P = Fr * s**3
    return eps[()], P[()]


def hydrostatic_eps_quadrature(depth, pressure_func, eps_min, eps_max, rho_s, g,
                               dpressure_func=None):
    """Hydrostatic volume fraction (-) for any increasing pressure law P(eps).

    ``depth(eps) = int_{eps_min}^{eps} P'(e) / (rho_s g e) de`` (from
    ``dP/ddepth = rho_s g eps``), inverted per point with brentq. Without
    ``dpressure_func`` the integral is taken by parts, which needs no derivative:
    ``rho_s g depth = P(eps)/eps - P(eps_min)/eps_min + int P(e)/e^2 de``.

    Args:
        depth: depth below the free surface (m), >= 0
        pressure_func: callable float -> float, P(eps) in Pa
        eps_min, eps_max: surface volume fraction and the bound eps must stay under
        rho_s (kg/m^3), g (m/s^2)
        dpressure_func: optional callable, dP/deps (Pa)

    Raises:
        ValueError: if a depth needs ``eps >= eps_max``.
    """
    depth = np.asarray(depth, dtype=float)
    a = eps_min
    P_a = float(pressure_func(a))

    def depth_of(e, target):
        if e <= a:
            return 0.0
        # absolute tolerance relative to the target depth: no roundoff fights near a
        quad_kw = dict(epsabs=1e-13 * rho_s * g * target, epsrel=1e-12, limit=200)
        if dpressure_func is not None:
            val = integrate.quad(lambda x: float(dpressure_func(x)) / x, a, e, **quad_kw)[0]
        else:
            val = (float(pressure_func(e)) / e - P_a / a
                   + integrate.quad(lambda x: float(pressure_func(x)) / x**2, a, e, **quad_kw)[0])
        return val / (rho_s * g)

    out = np.full(depth.shape, float(a))
    for idx, dep in np.ndenumerate(depth):
        if dep < 0:
            raise ValueError("depth must be >= 0")
        if dep == 0:
            continue
        for k in range(1, 13):
            hi = eps_max - (eps_max - a) * 10.0**-k
            if depth_of(hi, dep) >= dep:
                break
        else:
            raise ValueError(f"depth {dep} m needs eps >= eps_max = {eps_max}")
        out[idx] = optimize.brentq(lambda e: depth_of(e, dep) - dep, a, hi,
                                   xtol=1e-15, rtol=1e-15, maxiter=200)
    return out[()]


def column_bottom_pressure(eps_profile, dz, rho_s, g):
    """Pressure (Pa) at the bottom of a resting column: g times mass per area.

    ``g rho_s sum(eps) dz`` for cell-centred volume fractions ``eps_profile`` (-)
    on cells of height ``dz`` (m); rho_s in kg/m^3, g in m/s^2.
    """
    return float(g * rho_s * np.sum(eps_profile) * dz)


# ---------------------------------------------------------------------------
# homogeneous flows (spec 5.2 - 5.4, 5.7)
# ---------------------------------------------------------------------------


def simple_shear_stress(P, phi_deg):
    """Steady simple shear (spec 5.2): ``(|T_xy|, T_normal) = (P sin(phi), P)`` (Pa)."""
    return P * math.sin(math.radians(phi_deg)), P


def uniaxial_compaction_stress(P, phi_deg):
    """Uniaxial compaction ``D = diag(0, 0, d)``, d > 0 (spec 5.3): ``(T_zz, T_xx)`` (Pa).

    ``r = sqrt(1 + 4/3 sin^2 phi)``, ``T_zz = P (1 + r)``,
    ``T_xx = T_yy = P [1 + (1 - 2/3 sin^2 phi)/r]``, independent of d.
    """
    s2 = math.sin(math.radians(phi_deg)) ** 2
    r = math.sqrt(1.0 + 4.0 / 3.0 * s2)
    return P * (1.0 + r), P * (1.0 + (1.0 - 2.0 / 3.0 * s2) / r)


def repose_acceleration(theta_deg, phi_deg, g):
    """Downslope acceleration (m/s^2) of an infinite layer on a slope (spec 5.4).

    ``g (sin theta - cos theta sin phi)`` if ``tan theta > sin phi``, else 0.
    """
    th = math.radians(theta_deg)
    sp = math.sin(math.radians(phi_deg))
    if math.tan(th) > sp:
        return g * (math.sin(th) - math.cos(th) * sp)
    return 0.0


def friction_column_velocity(t, V, phi_w_deg, phi_deg, g):
    """Mass-mean velocity (m/s) of a powder column on a floor moving at V (m/s) from rest,
    with Coulomb wall friction phi_w (spec 7.1): ``min(a t, V)`` with ``a = g tan(phi_w)``
    while ``tan(phi_w) < sin(phi)``, else ``a = g sin(phi)`` (the material yields)."""
    tan_w = math.tan(math.radians(phi_w_deg))
    a = g * min(tan_w, math.sin(math.radians(phi_deg)))
    return np.minimum(a * np.asarray(t, dtype=float), V)


def critical_repose_angle_deg(phi_deg):
    """Slope angle (deg) where the layer starts to flow: ``atan(sin phi)`` (26.57 at 30)."""
    return math.degrees(math.atan(math.sin(math.radians(phi_deg))))


def acoustic_speed(eps0, rho_s, Fr, eps_min, eps_max, eta, p, delta):
    """Small-amplitude sound speed ``sqrt(P'(eps0)/rho_s)`` (m/s) in uniform powder (spec 5.7).

    P as in spec 2 (floor ``delta`` on ``eps_max - eps``); 0 for ``eps0 <= eps_min``.
    """
    x = eps0 - eps_min
    if x <= 0:
        return 0.0
    y = eps_max - eps0
    if y <= delta:
        dP = Fr * eta * x ** (eta - 1) / delta**p
    else:  # d/de [x^eta y^-p] = x^(eta-1) y^-(p+1) (eta y + p x)
        dP = Fr * x ** (eta - 1) * (eta * y + p * x) / y ** (p + 1)
    return math.sqrt(dP / rho_s)
