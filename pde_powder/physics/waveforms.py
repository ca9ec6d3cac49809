"""Wall waveforms s(t): dimensionless time signals that multiply a wall speed.

The codes below are what the compiled kernels receive; the names are what a scene
file uses. Definitions (t, period and phase in s):

- ``constant``: s = 1
- ``square``:   s = +1 for 0 < (t - phase) mod period < period/2, -1 for
  period/2 < (t - phase) mod period < period, and 0 (the mean of the two
  limits) within 1e-9 periods of a switch

At t = 0 (the start of a run) no step ends, so the value just after applies.
- ``sine``:     s = sin(2 pi (t - phase) / period)
- ``cosine``:   s = cos(2 pi (t - phase) / period)

Why the mean at a switch: fixed steps land on the switches (the save interval
is a whole number of steps and divides T/2). A Runge-Kutta step that ends on a
switch evaluates its last stage there, and the next step its first stage. With
either one-sided value one of the two steps sees the wrong wall for one stage,
an O(1) error in the wall cell that stays in the solution; with the mean the
two errors cancel to leading order (measured on ``plates``: the error after a
switch drops from about 25e-5 v0 to the level before it).

One rule, two backends: the scalar rule :func:`waveform_value` is plain Python on
``math``, compiled by numba where a kernel inlines it (the ghost fill, py-pde's compiled
boundary operators); :func:`waveform_value_np` is its vectorised numpy twin, written
independently so that the tests can compare the two, and the one that code outside the
kernels (the scene, the BC classes, plots) calls for arrays of times. Importing this
module compiles nothing: numba compiles at the first compiled call.
"""

from __future__ import annotations

import math

import numba
import numpy as np

SWITCH_TOL = 1e-9
"""float: distance to a square-wave switch (in periods) treated as 'at the switch'"""

WAVEFORM_CODES = {"constant": 0, "square": 1, "sine": 2, "cosine": 3}
"""dict: scene name of a waveform -> integer code used inside compiled kernels"""


@numba.njit(inline="always", cache=True)
def _signal(code, t, period, phase):
    """s(t) without the start-up rule."""
    if code == 0:
        return 1.0
    tau = t - phase
    if code == 1:
        frac = tau / period - math.floor(tau / period)
        if min(frac, abs(frac - 0.5), 1.0 - frac) < SWITCH_TOL:
            return 0.0
        return 1.0 if frac < 0.5 else -1.0
    if code == 2:
        return math.sin(2.0 * math.pi * tau / period)
    return math.cos(2.0 * math.pi * tau / period)


@numba.njit(inline="always", cache=True)
def waveform_value(code, t, period, phase):
    """Return s(t) (dimensionless) for the waveform ``code`` (see WAVEFORM_CODES).

    Args:
        code (int): waveform code
        t (float): time in s
        period (float): period in s (ignored for ``constant``)
        phase (float): time shift in s
    """
    if abs(t) < SWITCH_TOL * period:  # no step ends at t = 0: the value just after
        return _signal(code, 4.0 * SWITCH_TOL * period, period, phase)
    return _signal(code, t, period, phase)


def waveform_value_np(code: int, t, period: float, phase: float):
    """Numpy twin of :func:`waveform_value`; ``t`` may be an array (s)."""
    t = np.asarray(t, dtype=float)
    start = np.abs(t) < SWITCH_TOL * period  # no step ends at t = 0
    if np.any(start):
        s0 = waveform_value_np(code, 4.0 * SWITCH_TOL * period, period, phase)
        return np.where(start, s0, waveform_value_np(code, np.where(start, 1.0, t), period, phase))
    tau = t - phase
    if code == 0:
        return np.ones_like(tau)
    if code == 1:
        frac = np.mod(tau, period) / period
        at_switch = np.minimum(np.minimum(frac, np.abs(frac - 0.5)), 1.0 - frac) < SWITCH_TOL
        return np.where(at_switch, 0.0, np.where(frac < 0.5, 1.0, -1.0))
    if code == 2:
        return np.sin(2 * np.pi * tau / period)
    if code == 3:
        return np.cos(2 * np.pi * tau / period)
    raise ValueError(f"unknown waveform code {code}; known: {WAVEFORM_CODES}")


@numba.njit(inline="always", cache=True)
def waveform_after(code, t, period, phase):
    """s just after ``t`` (dimensionless): :func:`waveform_value`, except at a square-wave
    switch, where it is the value of the half period that starts there (what a stick
    layer carries into the next step; at t = 0 the two agree)."""
    s = waveform_value(code, t, period, phase)
    if code == 1 and s == 0.0:
        return _signal(code, t + 4.0 * SWITCH_TOL * period, period, phase)
    return s


def waveform_after_np(code: int, t, period: float, phase: float):
    """Numpy twin of :func:`waveform_after`; ``t`` may be an array (s)."""
    s = waveform_value_np(code, t, period, phase)
    if code != 1:
        return s
    return np.where(s == 0.0, waveform_value_np(code, np.asarray(t) + 4.0 * SWITCH_TOL * period,
                                                period, phase), s)


@numba.njit(inline="always", cache=True)
def waveform_rate(code, t, period, phase):
    """ds/dt (1/s) of the waveform ``code`` at ``t`` (s): 0 for constant and square (the
    jumps of a square wave are instants, applied by the caller at a switch),
    (2 pi/period) cos and -(2 pi/period) sin for sine and cosine."""
    if code == 2:
        return 2.0 * math.pi / period * math.cos(2.0 * math.pi * (t - phase) / period)
    if code == 3:
        return -2.0 * math.pi / period * math.sin(2.0 * math.pi * (t - phase) / period)
    return 0.0


def waveform_rate_np(code: int, t, period: float, phase: float):
    """Numpy twin of :func:`waveform_rate`; ``t`` may be an array (s)."""
    t = np.asarray(t, dtype=float)
    w = 2 * np.pi / period
    if code == 2:
        return w * np.cos(w * (t - phase))
    if code == 3:
        return -w * np.sin(w * (t - phase))
    if code in (0, 1):
        return np.zeros_like(t)
    raise ValueError(f"unknown waveform code {code}; known: {WAVEFORM_CODES}")
