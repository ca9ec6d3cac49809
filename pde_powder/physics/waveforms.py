"""Wall waveforms s(t): dimensionless time signals that multiply a wall speed.

The codes below are what the compiled kernels receive; the names are what a scene
file uses. Definitions (t, period and phase in s):

- ``constant``: s = 1
- ``square``:   s = +1 for 0 <= (t - phase) mod period < period/2, else -1
- ``sine``:     s = sin(2 pi (t - phase) / period)
- ``cosine``:   s = cos(2 pi (t - phase) / period)

At a switching time of the square wave the new value applies, so a step that
starts exactly on a switch sees the new wall speed.
"""

from __future__ import annotations

import math

import numba
import numpy as np

WAVEFORM_CODES = {"constant": 0, "square": 1, "sine": 2, "cosine": 3}
"""dict: scene name of a waveform -> integer code used inside compiled kernels"""


@numba.njit(inline="always", cache=True)
def waveform_value(code, t, period, phase):
    """Return s(t) (dimensionless) for the waveform ``code`` (see WAVEFORM_CODES).

    Args:
        code (int): waveform code
        t (float): time in s
        period (float): period in s (ignored for ``constant``)
        phase (float): time shift in s
    """
    if code == 0:
        return 1.0
    tau = t - phase
    if code == 1:
        frac = tau / period - math.floor(tau / period)
        return 1.0 if frac < 0.5 else -1.0
    if code == 2:
        return math.sin(2.0 * math.pi * tau / period)
    return math.cos(2.0 * math.pi * tau / period)


def waveform_value_np(code: int, t, period: float, phase: float):
    """Numpy twin of :func:`waveform_value`; ``t`` may be an array (s)."""
    tau = np.asarray(t, dtype=float) - phase
    if code == 0:
        return np.ones_like(tau)
    if code == 1:
        frac = np.mod(tau, period) / period
        return np.where(frac < 0.5, 1.0, -1.0)
    if code == 2:
        return np.sin(2 * np.pi * tau / period)
    if code == 3:
        return np.cos(2 * np.pi * tau / period)
    raise ValueError(f"unknown waveform code {code}; known: {WAVEFORM_CODES}")
