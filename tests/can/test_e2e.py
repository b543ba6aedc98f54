"""End to end: rig -> CanBridge -> simulator (real time) -> WFT frames -> listener;
peaks against sim_core.replay of the same input history."""
from __future__ import annotations

import pytest

from can_bridge.log import read_log, replay
from .conftest import REPO, assert_only_timing_rejections, batch_peaks, have_vcan0, history_from_sent, run_inprocess_e2e, unique_channel

TOL = 0.05  # issue 4: within 5 % of the batch simulation


def check_peaks(rt, listener, sent, label):
    start = rt.stats.start_monotonic
    end = rt.sim.time_s
    ref = batch_peaks(*history_from_sent(sent, start), until_s=end)
    applied = rt.stats.applied_inputs
    ref_applied = batch_peaks([0.0] + [a[0] for a in applied], [1.0] + [a[1] for a in applied],
                              [0.0] + [a[2] for a in applied], until_s=end)
    peaks = listener.peaks(sent["release_monotonic"] or start)
    lines = []
    for s in ("lh", "rh"):
        got = peaks[s]["peak_torque_nm"]
        assert got is not None and peaks[s]["samples"] > 100
        err = (got - ref[s]) / ref[s]
        err_applied = (got - ref_applied[s]) / ref_applied[s]
        lines.append(f"{label} {s}: CAN {got:.1f} N m, batch of rig history {ref[s]:.1f} ({100 * err:+.2f} %), "
                     f"batch of applied history {ref_applied[s]:.1f} ({100 * err_applied:+.2f} %)")
        assert abs(err) < TOL, lines[-1]
        assert abs(err_applied) < TOL, lines[-1]
    print("\n" + "\n".join(lines))
    assert listener.bad == {k: 0 for k in listener.bad}, listener.bad
    st = rt.bridge.status()
    assert st["rx_frames"] == sent["frames_sent"]
    assert_only_timing_rejections(st)
    return peaks, ref


@pytest.mark.parametrize("interface", [
    "virtual",
    pytest.param("socketcan", marks=[pytest.mark.vcan,
                                     pytest.mark.skipif(not have_vcan0(), reason="no SocketCAN vcan0 on this machine")]),
])
def test_snap_start_end_to_end(interface):
    channel = unique_channel() if interface == "virtual" else "vcan0"
    rt, listener, sent = run_inprocess_e2e(interface, channel, hold_s=2.0, after_s=1.0)
    assert sent["frames_sent"] == 300 and rt.stats.applied_inputs
    check_peaks(rt, listener, sent, interface)


def test_replaying_the_shipped_log_drives_the_simulator_to_the_same_peaks():
    log = str(REPO / "bags" / "snap_start_pedals.log")
    msgs = read_log(log)
    t0 = msgs[0].timestamp
    msgs = [m for m in msgs if m.timestamp - t0 < 3.0]  # hold (2 s) + the first second after release

    def sender(bus, db):
        import time

        out = {"t_monotonic": [], "clutch_pedal": [], "throttle": []}
        f = db.frame("VEH_Pedals")

        def on_sent(m, t):
            v = f.check_and_decode(bytes(m.data))
            out["t_monotonic"].append(t)
            out["clutch_pedal"].append(v["VEH_ClutchPedal"] / 100)
            out["throttle"].append(v["VEH_AccelPedal"] / 100)

        n = replay(bus, msgs, on_sent=on_sent)
        first_up = next(i for i, p in enumerate(out["clutch_pedal"]) if p < 0.5)
        out.update(frames_sent=n, release_monotonic=out["t_monotonic"][first_up], start_monotonic=time.monotonic())
        return out

    rt, listener, sent = run_inprocess_e2e("virtual", unique_channel(), sender=sender)
    assert sent["frames_sent"] == len(msgs) == 300
    peaks, ref = check_peaks(rt, listener, sent, "log replay")
    # and the same as the nominal manoeuvre sent by the rig itself
    rt2, listener2, sent2 = run_inprocess_e2e("virtual", unique_channel(), hold_s=2.0, after_s=1.0)
    peaks2 = listener2.peaks(sent2["release_monotonic"])
    for s in ("lh", "rh"):
        assert peaks[s]["peak_torque_nm"] == pytest.approx(peaks2[s]["peak_torque_nm"], rel=TOL)
