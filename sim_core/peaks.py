"""Peaks of a sampled trace with a least prominence: ``scipy.signal.find_peaks(x,
prominence=p)[0]``, the same indices (a test holds them equal on random and flat-topped
traces).

Why not scipy.signal itself: importing it pulls in scipy.stats and costs 0.8-1 s on this
machine, while every `driveline simulate` reads ring frequencies off its traces and a
user should wait no more than 2 s for the first result (bench/bench_sim.py cold_start_s).
"""
from __future__ import annotations

import numpy as np


def local_maxima(x: np.ndarray) -> np.ndarray:
    """Indices of the local maxima of ``x``, the middle one (rounded down) of a flat top,
    never the first or last sample: scipy.signal's ``_local_maxima_1d``."""
    x = np.asarray(x, dtype=float)
    if x.size < 3:
        return np.zeros(0, dtype=np.intp)
    # runs of equal samples: a flat top is a run higher than the samples on both its sides
    starts = np.flatnonzero(np.r_[True, x[1:] != x[:-1]])
    ends = np.r_[starts[1:], x.size] - 1
    vals = x[starts]
    inner = np.arange(1, starts.size - 1)
    top = inner[(vals[inner] > vals[inner - 1]) & (vals[inner] > vals[inner + 1])]
    return ((starts[top] + ends[top]) // 2).astype(np.intp)


def prominences(x: np.ndarray, peaks: np.ndarray) -> np.ndarray:
    """Topographic prominence of each peak: its height over the higher of the lowest
    samples on its two sides, each side reaching to the first sample higher than the peak
    or to the end of the trace (scipy.signal.peak_prominences with no window)."""
    x = np.asarray(x, dtype=float)
    out = np.empty(len(peaks))
    for k, p in enumerate(peaks):
        h = x[p]
        higher_left = np.flatnonzero(x[:p] > h)
        lo = higher_left[-1] + 1 if higher_left.size else 0
        higher_right = np.flatnonzero(x[p + 1:] > h)
        hi = p + 1 + higher_right[0] if higher_right.size else x.size
        out[k] = h - max(float(x[lo:p + 1].min()), float(x[p:hi].min()))
    return out


def find_peaks(x: np.ndarray, prominence: float) -> np.ndarray:
    """Indices of the local maxima of ``x`` whose prominence is at least ``prominence``."""
    peaks = local_maxima(x)
    if peaks.size == 0:
        return peaks
    return peaks[prominences(x, peaks) >= prominence]
