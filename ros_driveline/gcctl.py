"""Python's cyclic garbage collector under the node's control (no ROS).

Left alone, the collector runs whenever a thread's allocations cross a threshold, in
whichever thread that happens to be, and holds the GIL for the whole collection; a full
(generation 2) collection of the node's heap (rclpy, numpy, numba, cantools: ~0.5 M
objects) measured 28-36 ms here. In the pacing thread that is an overrun; in the
executor thread it keeps the GIL from the tick.

``GcControl.start()`` (once start-up is done): a full collection, then ``gc.freeze()``
moves every object alive at that point into the permanent generation (never scanned
again), and automatic collection is switched off. From then on the pacing thread calls
``between_ticks(slack_s)`` after each tick: it collects by the same rule as CPython's
automatic collector (generation 0 past its threshold, generation 1 after 10 of those,
generation 2 after 10 of those), but only when the time left before the next deadline
is larger than ``min_slack_s``, so a collection never runs inside a tick or makes the
next one late; a backlog past ``force_factor`` x the threshold is collected anyway, so
garbage cycles cannot pile up. Without the pacing thread (``use_sim_time``: the ticks
run in the executor), the heap is frozen but the automatic collector stays on.
"""
from __future__ import annotations

import gc
import time


class GcControl:
    def __init__(self, min_slack_s: float = 0.0004, force_factor: int = 20) -> None:
        self.min_slack_s = min_slack_s
        self.force_factor = force_factor
        self.threshold = gc.get_threshold()
        self.frozen = 0
        self.controlled = False
        self.collections = [0, 0, 0]
        self.collected = 0
        self.total_s = 0.0
        self.max_s = 0.0
        self.forced = 0

    def start(self, controlled: bool = True) -> None:
        """Freeze the start-up heap; ``controlled``: switch automatic collection off."""
        gc.collect()
        gc.freeze()
        self.frozen = gc.get_freeze_count()
        if controlled:
            gc.disable()
            self.controlled = True

    def due(self) -> int:
        """The generation CPython's rule would collect now, or -1."""
        c0, c1, c2 = gc.get_count()
        t0, t1, t2 = self.threshold
        if c0 < t0:
            return -1
        if c1 + 1 >= t1:
            return 2 if c2 + 1 >= t2 else 1
        return 0

    def between_ticks(self, slack_s: float) -> float:
        """Collect what is due if there is time before the next deadline; seconds spent."""
        if not self.controlled:
            return 0.0
        gen = self.due()
        if gen < 0:
            return 0.0
        if slack_s < self.min_slack_s:
            if gc.get_count()[0] < self.force_factor * self.threshold[0]:
                return 0.0
            self.forced += 1
        t = time.perf_counter()
        self.collected += gc.collect(gen)
        dt = time.perf_counter() - t
        self.collections[gen] += 1
        self.total_s += dt
        self.max_s = max(self.max_s, dt)
        return dt

    def stop(self) -> None:
        """Back to CPython's automatic collection (at shutdown)."""
        if self.controlled:
            gc.enable()
            self.controlled = False

    def status(self) -> dict[str, object]:
        return {"gc_mode": "frozen, collected between ticks" if self.controlled else
                ("frozen, automatic" if self.frozen else "automatic"),
                "gc_frozen_objects": self.frozen,
                "gc_collections_gen0": self.collections[0], "gc_collections_gen1": self.collections[1],
                "gc_collections_gen2": self.collections[2], "gc_collected_objects": self.collected,
                "gc_forced": self.forced,
                "gc_max_ms": self.max_s * 1e3, "gc_total_ms": self.total_s * 1e3}
