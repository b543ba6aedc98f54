"""The one filter the histories need: a 2nd-order Butterworth low-pass, run forward and
backward (zero phase), equal to ``scipy.signal.butter(2, wn)`` + ``filtfilt`` (a test
holds them to 1e-12).

Why not scipy.signal itself: importing it (it pulls in scipy.stats) costs ~0.45 s, a
quarter of the 2 s a user should wait for the first result of `driveline simulate`.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit


def butter2_lowpass(wn: float) -> tuple[np.ndarray, np.ndarray]:
    """(b, a) of the digital Butterworth low-pass of order 2, cutoff ``wn`` (1 = Nyquist):
    the analog prototype prewarped and mapped by the bilinear transform, as scipy does."""
    if not 0.0 < wn < 1.0:
        raise ValueError(f"cutoff must be within (0, 1) of Nyquist, got {wn!r}")
    k = math.tan(math.pi * wn / 2.0)
    norm = 1.0 / (1.0 + math.sqrt(2.0) * k + k * k)
    b0 = k * k * norm
    return (np.array([b0, 2.0 * b0, b0]),
            np.array([1.0, 2.0 * (k * k - 1.0) * norm, (1.0 - math.sqrt(2.0) * k + k * k) * norm]))


@njit(cache=True)
def _lfilter2(b, a, x, z0, z1):
    """Direct form II transposed, order 2, initial state (z0, z1)."""
    y = np.empty_like(x)
    for n in range(x.size):
        xn = x[n]
        yn = b[0] * xn + z0
        z0 = b[1] * xn - a[1] * yn + z1
        z1 = b[2] * xn - a[2] * yn
        y[n] = yn
    return y


def filtfilt2(b: np.ndarray, a: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Zero-phase filtering as scipy.signal.filtfilt with its defaults (odd extension by
    3 * 3 samples, the steady-state initial conditions of lfilter_zi)."""
    x = np.asarray(x, dtype=float)
    pad = 9
    if x.size <= pad:
        raise ValueError(f"filtfilt2 needs more than {pad} samples, got {x.size}")
    ext = np.concatenate((2 * x[0] - x[pad:0:-1], x, 2 * x[-1] - x[-2:-pad - 2:-1]))
    # lfilter_zi: the state the filter holds for a constant input of 1
    m = np.array([[1.0 + a[1], -1.0], [a[2], 1.0]])
    zi = np.linalg.solve(m, np.array([b[1] - a[1] * b[0], b[2] - a[2] * b[0]]))
    y = _lfilter2(b, a, ext, zi[0] * ext[0], zi[1] * ext[0])
    y = _lfilter2(b, a, y[::-1].copy(), zi[0] * y[-1], zi[1] * y[-1])
    return y[::-1][pad:-pad].copy()


def low_pass(t: np.ndarray, y: np.ndarray, cutoff_hz: float) -> np.ndarray:
    """y, sampled at (uniform) times t, low-passed at cutoff_hz with zero phase."""
    dt = float(np.median(np.diff(t)))
    b, a = butter2_lowpass(min(cutoff_hz * 2 * dt, 0.99))
    return filtfilt2(b, a, y)
