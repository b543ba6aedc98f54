"""Driver inputs: validation, last good value, staleness, and the time-ordered queue
that applies each sample at its stamp (no ROS).

Inputs arrive as ``std_msgs/Float64`` (no header), so a sample is stamped with the
node-clock time at which it was received; the queue applies it to the simulation at
that instant (zero-order hold), the same lock-step rule as ``sim_core.drive``.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

NAMES = ("clutch_pedal", "throttle")


def check_value(value: object) -> tuple[float | None, str | None]:
    """(value, None) for a finite number within 0..1, else (None, reason)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None, "wrong_type"
    v = float(value)
    if math.isnan(v):
        return None, "nan"
    if math.isinf(v):
        return None, "infinite"
    if not 0.0 <= v <= 1.0:
        return None, "out_of_range"
    return v, None


@dataclass
class InputChannel:
    """One input: the last good value, when it came, and what was rejected."""

    name: str
    value: float | None = None  # last good value; None = never received
    stamp_s: float | None = None  # node-clock receive time of the last good value
    received: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    last_rejected: float | None = None

    def offer(self, raw: object, stamp_s: float) -> str | None:
        """Validate a sample; keep it if good. Returns the rejection reason or None."""
        v, reason = check_value(raw)
        if reason is not None:
            self.rejected[reason] = self.rejected.get(reason, 0) + 1
            self.last_rejected = raw if isinstance(raw, float) else None
            return reason
        self.value, self.stamp_s = v, stamp_s
        self.received += 1
        return None

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())

    def age_s(self, now_s: float) -> float | None:
        return None if self.stamp_s is None else max(0.0, now_s - self.stamp_s)

    def stale(self, now_s: float, timeout_s: float) -> bool:
        age = self.age_s(now_s)
        return age is None or age > timeout_s


@dataclass
class InputQueue:
    """Good samples waiting to be applied at their stamps, in arrival order."""

    items: deque = field(default_factory=deque)  # (stamp_s, clutch_pedal | None, throttle | None)

    def push(self, stamp_s: float, clutch_pedal: float | None = None, throttle: float | None = None) -> None:
        # stamps come from one clock and arrive in order; keep them non-decreasing anyway
        if self.items and stamp_s < self.items[-1][0]:
            stamp_s = self.items[-1][0]
        self.items.append((stamp_s, clutch_pedal, throttle))

    @property
    def newest_stamp_s(self) -> float | None:
        return self.items[-1][0] if self.items else None

    def __len__(self) -> int:
        return len(self.items)

    def pop_until(self, t_s: float):
        """Yield (and remove) every sample stamped at or before ``t_s``."""
        while self.items and self.items[0][0] <= t_s:
            yield self.items.popleft()


class Throttle:
    """At most one message per ``period_s`` per key (for rate-limited warnings)."""

    def __init__(self, period_s: float = 1.0) -> None:
        self.period_s = period_s
        self._last: dict[str, float] = {}
        self.suppressed: dict[str, int] = {}

    def ready(self, key: str, now_s: float) -> bool:
        last = self._last.get(key)
        if last is None or now_s - last >= self.period_s:
            self._last[key] = now_s
            return True
        self.suppressed[key] = self.suppressed.get(key, 0) + 1
        return False

    def take_suppressed(self, key: str) -> int:
        return self.suppressed.pop(key, 0)
