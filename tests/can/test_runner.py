"""The real-time loop of can-sim: pacing by elapsed time, catch-up, divergence restart."""
from __future__ import annotations

import io
import time

import can

from can_bridge.bridge import CanBridge
from can_bridge.runner import RealTimeSim
from .conftest import unique_channel
from .pedalgen import PEDAL_ID, pedal_payload


def test_paced_by_elapsed_time_with_status_lines_and_inputs_from_can():
    ch = unique_channel()
    bridge = CanBridge("virtual", ch)
    tx = can.Bus(interface="virtual", channel=ch)
    status = io.StringIO()
    rt = RealTimeSim(bridge, status_out=status, status_interval_s=0.2)
    try:
        tx.send(can.Message(arbitration_id=PEDAL_ID, is_extended_id=False, data=pedal_payload(0, 1000, 500)))
        t0 = time.monotonic()
        rt.run(duration_s=0.6)
        wall = time.monotonic() - t0
    finally:
        tx.shutdown()
        bridge.close()
    # simulated time follows the clock: the last advance is to the last tick before 0.6 s
    assert 0.5 < rt.sim.time_s < 0.6 <= wall  # (a loaded machine may make the last tick late)
    assert rt.sim.inputs == (1.0, 0.5) and rt.stats.applied_inputs[0][1:] == (1.0, 0.5)
    lines = [x for x in status.getvalue().splitlines() if x.startswith("can-sim t=")]
    assert len(lines) >= 2 and "pedal 1.000 thr 0.500" in lines[0]
    assert rt.summary()["bridge"]["tx_frames"] > 300


def test_divergence_restarts_the_simulator_and_is_flagged():
    from sim_core import SimulationDiverged

    ch = unique_channel()
    bridge = CanBridge("virtual", ch)
    rt = RealTimeSim(bridge, status_out=None)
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
