"""The real-time loop of can-sim: pacing by elapsed time, catch-up, divergence restart."""
from __future__ import annotations

import io

import can
import pytest

from can_bridge.bridge import CanBridge
from can_bridge.runner import RealTimeSim
from .conftest import unique_channel
from .pedalgen import PEDAL_ID, pedal_payload


class StepClock:
    """Simulated time for the loop's pacing logic: the clock moves on by a small fixed step
    whenever it is read (the loop's own work) and by the whole delay when the loop sleeps
    (``install`` routes the loop's sleep here). The pacing runs the same on a loaded machine
    as on a quiet one, however many times a tick reads the clock (with the real clock a
    stall of ~0.1 s before the last tick broke a time window; real-time figures are measured
    by bench/bench_node.py)."""

    def __init__(self, step_s: float = 1e-6) -> None:
        self.t, self.step_s = 1000.0, step_s

    def __call__(self) -> float:
        self.t += self.step_s
        return self.t

    def install(self, rt: RealTimeSim) -> RealTimeSim:
        clock, event = self, rt.stop_event

        class SleepsOnClock:  # the loop sleeps with stop_event.wait(timeout)
            def wait(self, timeout: float | None = None) -> bool:
                clock.t += max(0.0, timeout or 0.0)
                return event.is_set()

            def __getattr__(self, name):
                return getattr(event, name)

        rt.stop_event = SleepsOnClock()
        return rt


def test_paced_by_elapsed_time_with_status_lines_and_inputs_from_can():
    ch = unique_channel()
    bridge = CanBridge("virtual", ch)
    tx = can.Bus(interface="virtual", channel=ch)
    status = io.StringIO()
    clock = StepClock()
    rt = clock.install(RealTimeSim(bridge, status_out=status, status_interval_s=0.2, clock=clock))
    try:
        tx.send(can.Message(arbitration_id=PEDAL_ID, is_extended_id=False, data=pedal_payload(0, 1000, 500)))
        rt.run(duration_s=0.6)
    finally:
        tx.shutdown()
        bridge.close()
    # simulated time follows the clock: the last advance is to the last tick before 0.6 s
    assert 0.597 < rt.sim.time_s < 0.6
    assert rt.stats.ticks == pytest.approx(600, abs=3) and rt.stats.overruns == 0
    assert rt.sim.inputs == (1.0, 0.5) and rt.stats.applied_inputs[0][1:] == (1.0, 0.5)
    lines = [x for x in status.getvalue().splitlines() if x.startswith("can-sim t=")]
    assert len(lines) == 2 and "pedal 1.000 thr 0.500" in lines[0]
    assert rt.summary()["bridge"]["tx_frames"] > 300


def test_a_late_tick_is_caught_up_in_tick_sized_chunks():
    """A 50 ms stall: the next tick advances through it 1 ms at a time, sending the frames
    that fell due (counted as a catch-up and an overrun, none skipped)."""
    ch = unique_channel()
    bridge = CanBridge("virtual", ch)
    clock = StepClock()
    rt = clock.install(RealTimeSim(bridge, status_out=None, clock=clock))
    real = rt.sim.advance_to
    calls = {"n": 0}

    def stalling(t):
        calls["n"] += 1
        if calls["n"] == 100:
            clock.t += 0.050
        return real(t)

    rt.sim.advance_to = stalling
    try:
        rt.run(duration_s=0.3)
    finally:
        bridge.close()
    assert rt.stats.overruns == 1 and rt.stats.catchup_ticks == 1
    assert 0.297 < rt.sim.time_s < 0.3 and rt.summary()["bridge"]["tx_late"] == 0


def test_divergence_restarts_the_simulator_and_is_flagged():
    from sim_core import SimulationDiverged

    ch = unique_channel()
    bridge = CanBridge("virtual", ch)
    clock = StepClock()
    rt = clock.install(RealTimeSim(bridge, status_out=None, clock=clock))
    real = rt.sim.advance_to
    calls = {"n": 0}

    def flaky(t):
        calls["n"] += 1
        if calls["n"] == 50:
            raise SimulationDiverged("test")
        return real(t)

    rt.sim.advance_to = flaky
    try:
        rt.run(duration_s=0.3)
    finally:
        bridge.close()
    assert rt.stats.divergences == 1 and bridge.diverged
    assert 0.2 < rt.summary()["sim_time_s"] < 0.3
