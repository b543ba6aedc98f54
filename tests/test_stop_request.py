"""Stop requests that signal handlers set must not deadlock the thread that waits on them.

A signal handler runs on the main thread between two bytecodes; if that thread is inside
``threading.Event.wait`` holding the event's lock, ``Event.set()`` in the handler waits on
its own thread for ever (``can-sim --serve`` hung so after Ctrl-C in CI). The harness here
runs ``set()`` at each traced line inside ``wait()``, on the waiting thread, which is where
a handler can run: an Event deadlocks at several of them, a StopRequest at none.
"""
from __future__ import annotations

import signal
import sys
import threading
import time

import pytest

from sim_core.stoprequest import StopRequest


def _deadlocks_inside_wait(make, lines: int = 40) -> int | None:
    """The first traced line k at which ``set()`` run inside ``wait()`` never returns."""
    for k in range(1, lines):
        obj, seen = make(), [0]

        def tracer(frame, event, arg, obj=obj, seen=seen, k=k):
            if event == "line":
                seen[0] += 1
                if seen[0] == k:
                    obj.set()  # what a handler does, on the waiting thread
            return tracer

        def body(obj=obj, tracer=tracer):
            sys.settrace(tracer)
            try:
                obj.wait(0.001)
            finally:
                sys.settrace(None)

        t = threading.Thread(target=body, daemon=True)  # a deadlocked one stays behind, harmless
        t.start()
        t.join(2.0)
        if t.is_alive():
            return k
        if seen[0] < k:
            break  # wait() ran fewer lines than k: every point inside it was tried
        elif not obj.is_set():
            raise AssertionError(f"set() at traced line {k} was lost")
    return None


def test_the_harness_finds_the_event_deadlock():
    if _deadlocks_inside_wait(threading.Event) is None:
        pytest.skip("this Python's threading.Event no longer deadlocks on a set() inside its wait()")


def test_stop_request_never_deadlocks_on_a_set_inside_its_wait():
    assert _deadlocks_inside_wait(StopRequest) is None


def _restoring_handlers(factory):
    def make():
        old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            out = factory()
        finally:
            for s, h in old.items():
                signal.signal(s, h)
        return out[0] if isinstance(out, tuple) else out
    return make


def test_every_signal_fed_stop_is_one_that_cannot_deadlock():
    """The objects the commands' handlers actually set (can-sim's loop, rig listen/snap-start
    over CAN and over ROS)."""
    from can_bridge import rig as can_rig
    from can_bridge.bridge import CanBridge
    from can_bridge.runner import RealTimeSim
    from ros_driveline import rig as ros_rig

    bridge = CanBridge("virtual", "test-stop-request")
    try:
        rt = RealTimeSim(bridge, status_out=None)
        makers = {"can-sim loop": lambda: type(rt.stop_request)(),  # a fresh one of the loop's kind
                  "rig --via can": _restoring_handlers(can_rig._stop_on_signals),
                  "rig --via ros": _restoring_handlers(ros_rig._stop_on_signals)}
        for what, make in makers.items():
            assert _deadlocks_inside_wait(make) is None, what
    finally:
        bridge.close()


def test_wait_times_out_and_sees_a_set_from_another_thread():
    stop = StopRequest(slice_s=0.005)
    t0 = time.monotonic()
    assert stop.wait(0.03) is False
    assert 0.03 <= time.monotonic() - t0 < 1.0
    threading.Timer(0.05, stop.set).start()
    t0 = time.monotonic()
    assert stop.wait(5.0) is True
    assert time.monotonic() - t0 < 1.0
    assert stop.wait(0) is True and stop.wait() is True
    with pytest.raises(ValueError, match="slice_s"):
        StopRequest(slice_s=0)
