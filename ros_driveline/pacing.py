"""Real-time tick bookkeeping: jitter, overruns, late ticks, achieved rates (no ROS).

The node paces the simulation by elapsed clock time (never by counting ticks), so
these figures describe how regularly the work happened, not how far simulated time
went: that is always exactly the clock time elapsed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field


def percentile(values: list[float], q: float) -> float:
    """Nearest-rank percentile (q in 0..100) of a non-empty list; NaN if empty."""
    if not values:
        return math.nan
    s = sorted(values)
    k = min(len(s) - 1, max(0, int(math.ceil(q / 100.0 * len(s))) - 1))
    return s[k]


@dataclass
class TickStats:
    """Counts over the whole run and statistics over the current diagnostics window.

    ``tick(start_wall, end_wall, sim_advanced_s)`` is called once per timer tick with
    steady-clock wall times (seconds); ``window()`` returns the window's figures and
    starts a new window.
    """

    period_s: float
    ticks: int = 0
    overruns: int = 0  # ticks whose compute time exceeded the period
    late_ticks: int = 0  # ticks that came more than one period late (caught up)
    caught_up_s: float = 0.0  # clock time caught up by late ticks beyond one period
    max_compute_s: float = 0.0
    _last_start: float | None = None
    _w_start: float | None = None
    _w_ticks: int = 0
    _w_overruns: int = 0
    _w_sim_s: float = 0.0
    _w_jitter: list[float] = field(default_factory=list)
    _w_compute: list[float] = field(default_factory=list)

    def tick(self, start: float, end: float, sim_advanced_s: float) -> None:
        if self._w_start is None:
            self._w_start = start
        if self._last_start is not None:
            interval = start - self._last_start
            self._w_jitter.append(abs(interval - self.period_s))
            if interval > 2.0 * self.period_s:
                self.late_ticks += 1
                self.caught_up_s += interval - self.period_s
        self._last_start = start
        compute = end - start
        self._w_compute.append(compute)
        self.max_compute_s = max(self.max_compute_s, compute)
        if compute > self.period_s:
            self.overruns += 1
            self._w_overruns += 1
        self.ticks += 1
        self._w_ticks += 1
        self._w_sim_s += sim_advanced_s

    def window(self, now: float) -> dict[str, float]:
        """Figures of the window that ends at steady-clock time ``now``; resets the window."""
        span = (now - self._w_start) if self._w_start is not None else 0.0
        j = self._w_jitter
        out = {
            "window_s": span,
            "tick_rate_hz": self._w_ticks / span if span > 0 else 0.0,
            "jitter_p50_ms": percentile(j, 50) * 1e3,
            "jitter_p99_ms": percentile(j, 99) * 1e3,
            "jitter_max_ms": (max(j) * 1e3) if j else math.nan,
            "compute_p99_ms": percentile(self._w_compute, 99) * 1e3,
            "compute_max_ms": (max(self._w_compute) * 1e3) if self._w_compute else math.nan,
            "overruns_window": float(self._w_overruns),
            "real_time_factor": self._w_sim_s / span if span > 0 else 0.0,
        }
        self._w_start = now
        self._w_ticks = 0
        self._w_overruns = 0
        self._w_sim_s = 0.0
        self._w_jitter = []
        self._w_compute = []
        return out
