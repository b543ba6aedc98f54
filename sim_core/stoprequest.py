"""A stop request that a signal handler may set.

Python runs a signal handler on the main thread between two bytecodes, possibly while
that thread holds a lock, and ``threading.Event.wait`` holds its condition's lock around
its own wake-up. An ``Event.set()`` in the handler then waits for a lock its own thread
holds: the process hangs for good (the signal module's documentation warns that
synchronisation primitives must not be used in handlers; CPython issues 85772, 126434).
It hung ``can-sim --serve`` after Ctrl-C (tests/can/test_remote.py, about one CI run in
a dozen), whose loop waits on the event 1000 times a second.

``StopRequest`` has ``threading.Event``'s ``set`` / ``is_set`` / ``wait`` without a lock:
``set`` stores a flag (one attribute store: atomic under the GIL), ``wait`` sleeps in
short slices (``time.sleep`` resumes after a handler, so a set is seen within a slice).
"""
from __future__ import annotations

import math
import time


class StopRequest:
    def __init__(self, slice_s: float = 0.01) -> None:
        if not (slice_s > 0 and math.isfinite(slice_s)):
            raise ValueError(f"slice_s must be > 0 s, got {slice_s!r}")
        self.slice_s = float(slice_s)
        self._set = False

    def set(self) -> None:
        self._set = True

    def is_set(self) -> bool:
        return self._set

    def wait(self, timeout: float | None = None) -> bool:
        """Until set or ``timeout`` seconds (None: no limit); True if set."""
        end = math.inf if timeout is None else time.monotonic() + max(0.0, timeout)
        while not self._set:
            left = end - time.monotonic()
            if left <= 0:
                break
            time.sleep(min(self.slice_s, left))
        return self._set
