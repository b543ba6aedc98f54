"""CanBridge receive rules, staleness, transmit schedule and signal mapping."""
from __future__ import annotations

import math
import time

import can
import pytest

from can_bridge.bridge import REJECT_KINDS, CanBridge, static_wheel_load_n
from can_bridge.dbc import Database
from .conftest import unique_channel
from .pedalgen import PEDAL_ID, pedal_payload


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def rig():
    ch = unique_channel()
    clock = FakeClock()
    bridge = CanBridge("virtual", ch, input_timeout_s=0.1, clock=clock)
    tx = can.Bus(interface="virtual", channel=ch)
    yield bridge, tx, clock
    tx.shutdown()
    bridge.close()


def send(tx, data, arbitration_id=PEDAL_ID, **kw):
    tx.send(can.Message(arbitration_id=arbitration_id, is_extended_id=kw.pop("is_extended_id", False), data=data, **kw))


def test_good_frames_set_inputs_and_age(rig):
    bridge, tx, clock = rig
    assert bridge.latest_inputs == (None, None) and bridge.input_age_s() is None and bridge.input_stale()
    send(tx, pedal_payload(0, 1000, 555, gear=7, brake=1))
    bridge.poll()
    assert bridge.latest_inputs == pytest.approx((1.0, 0.555))
    assert bridge.gear == 7 and bridge.brake == 1
    assert bridge.input_age_s() == 0.0 and not bridge.input_stale()
    clock.t += 0.05
    assert bridge.input_age_s() == pytest.approx(0.05) and not bridge.status()["input_stale"]
    clock.t += 0.06
    st = bridge.status()
    assert st["input_stale"] and st["input_age_s"] == pytest.approx(0.11)
    assert bridge.latest_inputs == pytest.approx((1.0, 0.555))  # last good value held, flagged stale


@pytest.mark.parametrize("kind, make", [
    ("crc", lambda: dict(data=pedal_payload(1, 10, 10, bad_crc_xor=0x01))),
    ("length", lambda: dict(data=pedal_payload(1, 10, 10)[:7])),
    ("length", lambda: dict(data=pedal_payload(1, 10, 10) + bytes(4), is_fd=True)),
    ("range", lambda: dict(data=pedal_payload(1, 1001, 10))),
    ("range", lambda: dict(data=pedal_payload(1, 10, 1023))),
    ("range", lambda: dict(data=pedal_payload(1, 10, 10, gear=8))),
    ("counter", lambda: dict(data=pedal_payload(0, 10, 10))),  # repeat
    ("counter", lambda: dict(data=pedal_payload(4, 10, 10))),  # jump > E2EMaxDeltaCounter (3)
    ("unknown_id", lambda: dict(data=bytes(8), arbitration_id=0x123)),
    ("unknown_id", lambda: dict(data=pedal_payload(1, 10, 10), is_extended_id=True)),
    ("not_input", lambda: dict(data=bytes(8), arbitration_id=0x300)),
    ("error_frame", lambda: dict(data=bytes(8), arbitration_id=0x0, is_error_frame=True)),
    ("remote_frame", lambda: dict(data=b"", is_remote_frame=True, dlc=8)),
])
def test_each_bad_frame_is_counted_and_changes_nothing(rig, kind, make):
    bridge, tx, clock = rig
    send(tx, pedal_payload(0, 1000, 1000))
    bridge.poll()
    before = bridge.latest_inputs
    clock.t += 0.01
    send(tx, **make())
    bridge.poll()
    st = bridge.status()
    assert st["rejected"][kind] == 1 and st["rejected_total"] == 1, st["rejected"]
    assert bridge.latest_inputs == before and bridge.input_age_s() == pytest.approx(0.01)
    # the counter state is untouched: the next in-sequence frame is accepted
    send(tx, pedal_payload(1, 0, 0))
    bridge.poll()
    assert bridge.latest_inputs == (0.0, 0.0) and bridge.accepted == 2


def test_counter_gaps_lost_frames_and_resync_after_timeout(rig):
    bridge, tx, clock = rig
    for c in (14, 15, 1, 4):  # +1, +2 (one lost), +3 (two lost)
        send(tx, pedal_payload(c, 100, 100))
        clock.t += 0.01
    bridge.poll()
    assert bridge.accepted == 4 and bridge.lost_frames == 3 and bridge.rejected["counter"] == 0
    send(tx, pedal_payload(9, 200, 200))  # jump of 5 while fresh: rejected
    bridge.poll()
    assert bridge.rejected["counter"] == 1 and bridge.latest_inputs == pytest.approx((0.1, 0.1))
    clock.t += 0.2  # stale: the next good frame re-synchronises
    send(tx, pedal_payload(9, 200, 200))
    bridge.poll()
    assert bridge.accepted == 5 and bridge.resyncs == 1 and bridge.latest_inputs == pytest.approx((0.2, 0.2))


def test_late_frame_from_a_queue_is_not_taken_as_fresh():
    ch = unique_channel()
    bridge = CanBridge("virtual", ch, input_timeout_s=0.1)
    tx = can.Bus(interface="virtual", channel=ch, preserve_timestamps=True)
    try:
        tx.send(can.Message(arbitration_id=PEDAL_ID, is_extended_id=False, data=pedal_payload(0, 500, 500),
                            timestamp=time.time() - 1.0))
        bridge.poll()
        assert bridge.rejected["late"] == 1 and bridge.latest_inputs == (None, None)
        tx.send(can.Message(arbitration_id=PEDAL_ID, is_extended_id=False, data=pedal_payload(0, 500, 500),
                            timestamp=time.time()))
        bridge.poll()
        assert bridge.latest_inputs == (0.5, 0.5)
    finally:
        tx.shutdown()
        bridge.close()


def test_flood_is_drained_in_bounded_chunks():
    ch = unique_channel()
    bridge = CanBridge("virtual", ch, max_frames_per_poll=100)
    tx = can.Bus(interface="virtual", channel=ch)
    try:
        for _ in range(250):
            tx.send(can.Message(arbitration_id=0x7FF, is_extended_id=False, data=b"\x00"))
        bridge.poll()
        assert bridge.rx_frames == 100
        bridge.poll(), bridge.poll()
        assert bridge.rx_frames == 250 and bridge.rejected["unknown_id"] == 250
    finally:
        tx.shutdown()
        bridge.close()


class FlakyBus(can.BusABC):
    """A bus whose recv/send raise while ``broken`` (a connection gone away)."""

    instances: list["FlakyBus"] = []
    broken = False
    opens = 0
    refuse = False

    def __init__(self) -> None:
        type(self).opens += 1
        if type(self).refuse:
            raise ConnectionRefusedError("server gone")
        super().__init__(channel="flaky")
        self.sent: list[can.Message] = []
        type(self).instances.append(self)

    def send(self, msg, timeout=None):
        if type(self).broken:
            raise OSError("broken pipe")
        self.sent.append(msg)

    def _recv_internal(self, timeout):
        if type(self).broken:
            raise OSError("connection reset")
        return None, False


def test_bus_gone_and_back_reconnects_with_backoff():
    from sim_core import Simulator, load_params

    FlakyBus.instances, FlakyBus.broken, FlakyBus.opens, FlakyBus.refuse = [], False, 0, False
    bridge = CanBridge("virtual", "unused", bus_factory=FlakyBus)
    out = Simulator(load_params()).output()
    try:
        assert bridge.status()["bus_state"] == "up"
        bridge.publish(out, 0.0)
        assert bridge.tx_frames == len(bridge._tx)
        FlakyBus.broken, FlakyBus.refuse = True, True
        bridge.poll()  # recv raises: bus down, reconnecting in the background
        st = bridge.status()
        assert st["bus_state"] == "down" and st["bus_errors"] == 1 and "connection reset" in st["last_bus_error"]
        bridge.publish(out, 1.0)  # no crash, nothing sent while down
        time.sleep(0.4)  # back-off 0.05, 0.1, 0.2 s: several refused attempts
        assert FlakyBus.opens >= 3 and bridge.status()["bus_state"] == "down"
        FlakyBus.broken, FlakyBus.refuse = False, False
        t_end = time.monotonic() + 5
        while bridge.status()["bus_state"] != "up" and time.monotonic() < t_end:
            time.sleep(0.05)
            bridge.poll()
        st = bridge.status()
        assert st["bus_state"] == "up" and st["reconnects"] == 1
        n = bridge.tx_frames
        bridge.publish(out, 2.0)
        assert bridge.tx_frames > n and FlakyBus.instances[-1].sent
    finally:
        bridge.close()


def test_unknown_interface_is_a_clear_error():
    with pytest.raises(can.CanInterfaceNotImplementedError):
        CanBridge("no-such-interface", "x")
    with pytest.raises(ValueError):
        CanBridge("virtual", "x", input_timeout_s=float("nan"))


def test_publish_follows_the_dbc_cycle_times_and_maps_outputs():
    from sim_core import InitialCondition, Simulator, load_params

    params = load_params()
    ch = unique_channel()
    bridge = CanBridge("virtual", ch, params=params)
    rx = can.Bus(interface="virtual", channel=ch)
    db = Database()
    sim = Simulator(params, InitialCondition(engine_speed_rpm=2000, vehicle_speed_m_s=3.0))
    try:
        sim.set_inputs(clutch_pedal=0.0, throttle=0.3)
        counts: dict[str, int] = {}
        fz = static_wheel_load_n(params)
        assert fz == pytest.approx(0.5 * params.vehicle.mass_kg * 9.80665)

        def near(v, ref, res):
            assert v == pytest.approx(ref, abs=res / 2 + 1e-9)

        for k in range(1000):  # 1 s of 1 ms ticks
            o = sim.advance(0.001)
            bridge.publish(o, k * 0.001)
            while (m := rx.recv(0)) is not None:  # every frame against the outputs it was made from
                f = db.lookup(m.arbitration_id, False)
                counts[f.name] = counts.get(f.name, 0) + 1
                v = f.check_and_decode(bytes(m.data))
                for side, my, fx, w in (("LH", o.driveshaft_torque_lh_nm, o.tyre_force_lh_n, o.wheel_speed_lh_rad_s),
                                        ("RH", o.driveshaft_torque_rh_nm, o.tyre_force_rh_n, o.wheel_speed_rh_rad_s)):
                    if f.name == f"WFT_{side}_Moments":
                        near(v[f"WFT_{side}_My"], my, 0.25)
                        assert v[f"WFT_{side}_Mx"] == 0 and v[f"WFT_{side}_Mz"] == 0
                    elif f.name == f"WFT_{side}_Forces":
                        near(v[f"WFT_{side}_Fx"], fx, 0.5)
                        near(v[f"WFT_{side}_Fz"], fz, 0.5)
                        assert v[f"WFT_{side}_Fy"] == 0
                    elif f.name == f"WFT_{side}_Motion":
                        near(v[f"WFT_{side}_WheelSpeed"], w, 0.01)
                        j = 11 if side == "LH" else 12  # J10L / J10R
                        near(v[f"WFT_{side}_WheelAngle"], math.degrees(o.angle_rad[j]) % 360, 0.01)
                if f.name == "ENG_Status":
                    near(v["ENG_Speed"], o.engine_speed_rpm, 0.25)
                    near(v["ENG_Torque"], o.engine_torque_nm, 0.1)
                elif f.name == "SIM_Status":
                    assert v["SIM_InputStale"] == 1  # no pedal frame ever received
                    assert v["SIM_ClutchStuck"] == int(o.clutch_stuck)
                    near(v["SIM_ClampLoad"], o.clamp_load_n, 0.5)
        for f in db.sent_by("SIM"):
            assert counts[f.name] == round(1000 / f.message.cycle_time), f.name
        assert "VEH_Pedals" not in counts
        assert o.wheel_speed_lh_rad_s > 5 and o.driveshaft_torque_lh_nm > 10  # a moving, driven car
        assert set(bridge.status()["rejected"]) == set(REJECT_KINDS)
    finally:
        rx.shutdown()
        bridge.close()


def test_counter_jump_resynchronises_on_two_consecutive_frames(rig):
    bridge, tx, clock = rig
    send(tx, pedal_payload(0, 100, 100))
    send(tx, pedal_payload(8, 200, 200))  # jump: rejected, becomes the sync candidate
    send(tx, pedal_payload(0, 300, 300))  # repeat of the accepted one: rejected, candidate kept
    send(tx, pedal_payload(9, 400, 400))  # continues the jump: accepted (resync)
    send(tx, pedal_payload(10, 500, 500))
    bridge.poll()
    assert bridge.rejected["counter"] == 2 and bridge.accepted == 3 and bridge.resyncs == 1
    assert bridge.latest_inputs == pytest.approx((0.5, 0.5)) and bridge.lost_frames == 0


class FullBus(FlakyBus):
    """send() raises CanOperationError (transmit buffer full) while ``full``."""

    full = False

    def send(self, msg, timeout=None):
        if type(self).full:
            raise can.CanOperationError("Transmit buffer full")
        self.sent.append(msg)


def test_full_transmit_buffer_drops_frames_but_keeps_the_bus():
    from can_bridge.bridge import TX_FAILS_BEFORE_RECONNECT
    from sim_core import Simulator, load_params

    FlakyBus.instances, FlakyBus.broken, FlakyBus.opens, FlakyBus.refuse = [], False, 0, False
    FullBus.full = True
    bridge = CanBridge("virtual", "unused", bus_factory=FullBus)
    out = Simulator(load_params()).output()
    try:
        n_tx = len(bridge._tx)
        bridge.publish(out, 0.0)  # a few failures in a row: dropped, bus still up
        st = bridge.status()
        assert st["tx_dropped"] == n_tx < TX_FAILS_BEFORE_RECONNECT and st["bus_state"] == "up"
        FullBus.full = False
        bridge.publish(out, 1.0)
        assert bridge.tx_frames == n_tx
        FullBus.full = True  # keeps failing: then the bus counts as gone and is reopened
        for k in range(TX_FAILS_BEFORE_RECONNECT):
            bridge.publish(out, 2.0 + k)
        assert bridge.status()["bus_errors"] == 1
    finally:
        FullBus.full = False
        bridge.close()


def test_remote_fast_tx_writes_what_python_can_remote_reads_and_never_blocks():
    """_RemoteTx frames are parsed by python-can-remote's own reader (its server side);
    with nobody reading, writes stop fitting and report fewer frames sent instead of
    blocking, and exactly the frames reported sent arrive, whole and in order."""
    import socket
    import threading

    pytest.importorskip("can_remote")
    from can_remote.protocol import RemoteProtocolBase
    from can_remote.websocket import WebSocket

    from can_bridge.bridge import _RemoteTx

    a, b = socket.socketpair()
    a.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4096)

    class ClientWs:  # what _RemoteTx uses of the client's can_remote WebSocket
        socket, mask, closed, _send_lock = a, True, False, threading.Lock()

    tx = _RemoteTx(ClientWs)
    expected = []
    for i in range(50000):  # far beyond the socket buffers: must not block
        batch = [(0x300 + k, bytes([i & 0xFF, k, 1, 2, 3, 4, 5, 6])) for k in range(3)]
        n = tx.write([tx.frame(arb, False, data) for arb, data in batch])
        expected += batch[:n]
        if n < len(batch):
            break
    assert n < 3, "the socket never filled up"
    assert tx.write([tx.frame(0x301, False, bytes(8))]) == 0  # still full: dropped, not waited for

    got = []

    def read():
        srv = RemoteProtocolBase(WebSocket("ws://x/", "can.binary+json.v1", sock=b))
        while True:
            try:
                m = srv.recv(5.0)
            except Exception:  # WebsocketClosed at the end of the stream
                return
            if m is None:
                return
            got.append((m.arbitration_id, bytes(m.data), m.is_extended_id))

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    end = time.monotonic() + 10
    while tx.pending and time.monotonic() < end:  # the torn frame's rest goes out first
        tx.write([])
        time.sleep(0.001)
    assert not tx.pending
    a.shutdown(socket.SHUT_WR)
    reader.join(10)
    assert got == [(arb, data, False) for arb, data in expected]
