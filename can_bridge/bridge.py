"""CanBridge: pedals in from the vehicle CAN, simulator outputs out as engine, clutch
and wheel-force-transducer frames. Used by ``driveline can-sim`` and by the ROS node
with ``input_source:=can``.

    bridge = CanBridge("virtual", "vbus0")       # or "remote", "ws://127.0.0.1:54701/"
    ...                                           # or "socketcan", "vcan0"
    bridge.poll()                                 # every tick: drain, validate
    pedal, throttle = bridge.latest_inputs        # last good values (None = never)
    stale = bridge.input_age_s() is None or bridge.input_age_s() > timeout
    bridge.publish(outputs, now_s)                # frames due by their DBC cycle times
    bridge.status()                               # counters per rejection kind, bus state
    bridge.close()

Rules for a received frame, checked in this order, each failure counted under its
kind in ``status()["rejected"]`` and the frame dropped (it changes no state):
``error_frame``, ``remote_frame``, ``unknown_id`` (not in the DBC), ``not_input``
(a DBC frame the rig does not send, e.g. another simulator's), ``length`` (DLC or
CAN FD differs from the DBC), ``crc``, ``range`` (a physical value outside the DBC
limits), ``late`` (its receive time stamp is older than the input timeout, e.g. it
sat in a queue), ``counter`` (not +1..+E2EMaxDeltaCounter mod 16 after the last
accepted frame: a repeat or a jump; +2..+max counts ``lost_frames``).
Re-synchronisation: after the input timeout without a good frame the next good
frame is accepted whatever its counter; after a jump, the second of two consecutive
frames (+1 after the jumped one) is accepted (``counter_resyncs``). Bus errors (recv/send raising, the connection or interface gone) shut
the bus down and reconnect in a background thread with exponential back-off.
"""
from __future__ import annotations

import errno
import logging
import math
import random
import socket
import struct
import threading
import time
from typing import TYPE_CHECKING, Any, Callable

import can

from .dbc import RIG_NODE, SIM_NODE, Database, E2EFrame, FrameError

if TYPE_CHECKING:
    from sim_core import Outputs, VehicleModel

log = logging.getLogger("can_bridge")

REJECT_KINDS = ("error_frame", "remote_frame", "unknown_id", "not_input", "length", "crc",
                "range", "late", "counter", "malformed")
PEDAL_FRAME = "VEH_Pedals"
PEDAL_SIGNALS = ("VEH_ClutchPedal", "VEH_AccelPedal", "VEH_GearSelected", "VEH_BrakeSwitch")
INTERFACES = ("virtual", "remote", "socketcan")
# after a counter jump, this many consecutive (+1) frames re-synchronise (AUTOSAR E2E's SyncCounter idea)
COUNTER_SYNC_FRAMES = 2
# consecutive can.CanOperationError on send (e.g. buffer full) before the bus counts as gone
TX_FAILS_BEFORE_RECONNECT = 50
# receive time stamps this far off the wall clock are from another clock domain: unusable
_TS_PLAUSIBLE_S = 3600.0


def _j10(side: str) -> int:
    from sim_core import INERTIAS

    return INERTIAS.index("J10L" if side == "LH" else "J10R")


_J10: tuple[int, int] | None = None  # (LH, RH): looked up once, output_signals runs every 2 ms


def output_signals(out: "Outputs", fz_n: float, input_stale: bool, diverged: bool) -> dict[str, float]:
    """Physical value of every simulator-sent DBC signal (see the DBC comments for the
    sign conventions: REP-103 vehicle axes for both wheels)."""
    global _J10
    if _J10 is None:
        _J10 = (_j10("LH"), _j10("RH"))
    jl, jr = _J10
    v = {
        "ENG_Speed": out.engine_speed_rpm,
        "ENG_Torque": out.engine_torque_nm,
        "ENG_ThrottleEffective": 100.0 * out.throttle_effective,
        "SIM_ClutchStuck": 1.0 if out.clutch_stuck else 0.0,
        "SIM_InputStale": 1.0 if input_stale else 0.0,
        "SIM_Diverged": 1.0 if (diverged or out.diverged) else 0.0,
        "SIM_ClutchTorque": out.clutch_torque_nm,
        "SIM_ClutchSlip": out.clutch_slip_rad_s,
        "SIM_ClampLoad": out.clamp_load_n,
    }
    for side, my, fx, w, j in (("LH", out.driveshaft_torque_lh_nm, out.tyre_force_lh_n, out.wheel_speed_lh_rad_s, jl),
                               ("RH", out.driveshaft_torque_rh_nm, out.tyre_force_rh_n, out.wheel_speed_rh_rad_s, jr)):
        v[f"WFT_{side}_Mx"] = 0.0
        v[f"WFT_{side}_My"] = my
        v[f"WFT_{side}_Mz"] = 0.0
        v[f"WFT_{side}_Fx"] = fx
        v[f"WFT_{side}_Fy"] = 0.0
        v[f"WFT_{side}_Fz"] = fz_n
        v[f"WFT_{side}_WheelSpeed"] = w
        ang = out.angle_rad[j]
        v[f"WFT_{side}_WheelAngle"] = math.degrees(ang) % 360.0 if math.isfinite(ang) else 0.0
    return v


def static_wheel_load_n(params: "VehicleModel") -> float:
    """Fz per driven wheel: the model's per-side load 0.5 * m * g, times cos(grade)."""
    from sim_core.plant import G_M_S2

    v = params.vehicle
    return 0.5 * v.mass_kg * G_M_S2 * math.cos(math.radians(v.grade_deg))


class _RemoteTx:
    """Frames to a python-can-remote server written straight onto its WebSocket: one
    non-blocking write per batch (all frames due in a tick) instead of, per frame, a
    ``can.Message``, the library's byte-by-byte masking loop and a blocking ``sendall``.

    The bytes are the library's own binary protocol (``can.binary+json.v1``: type 1,
    ``>dIBB`` timestamp, id, DLC, flags, data), framed and masked as a WebSocket client
    must. Non-blocking: when the server does not keep up, the socket buffer fills and
    the frames are dropped (counted, like a full CAN transmit buffer), never waited for;
    the rest of a partial write goes out first at the next batch. ``for_bus`` returns
    None when the bus is not such a connection (then python-can sends frame by frame)."""

    _HDR = struct.Struct(">dIBB")

    def __init__(self, ws) -> None:
        self.ws = ws
        self.sock = ws.socket
        self.pending = b""
        self._rand = random.Random()

    @classmethod
    def for_bus(cls, bus) -> "_RemoteTx | None":
        proto = getattr(bus, "remote_protocol", None)
        ws = getattr(proto, "_ws", None)
        if (ws is None or not getattr(proto, "_use_binary", False) or not getattr(ws, "mask", False)
                or not hasattr(ws, "_send_lock") or getattr(ws, "socket", None) is None):
            return None
        return cls(ws)

    def frame(self, arbitration_id: int, extended: bool, data: bytes) -> bytes:
        payload = b"\x01" + self._HDR.pack(0.0, arbitration_id, len(data), 1 if extended else 0) + data
        n = len(payload)  # <= 1 + 14 + 8: one-byte WebSocket length
        key = self._rand.getrandbits(32)
        k = key.to_bytes(4, "big") * ((n + 3) // 4)
        masked = (int.from_bytes(payload, "big") ^ int.from_bytes(k[:n], "big")).to_bytes(n, "big")
        return bytes((0x82, 0x80 | n)) + key.to_bytes(4, "big") + masked

    def write(self, frames: list[bytes]) -> int:
        """Write what fits without blocking; the number of ``frames`` that went (or are
        partly written and complete at the next write); raises OSError if the link is gone."""
        with self.ws._send_lock:
            if self.ws.closed:
                raise ConnectionError("websocket closed")
            if self.pending:
                self.pending = self.pending[self._send(self.pending):]
                if self.pending:
                    return 0
            buf = b"".join(frames)
            sent = self._send(buf)
            if sent == len(buf):
                return len(frames)
            # frames wholly or partly written count as sent (the rest follows), later ones dropped
            done, pos = 0, 0
            for f in frames:
                if pos >= sent:
                    break
                pos += len(f)
                done += 1
            self.pending = buf[sent:pos]
            return done

    def _send(self, buf: bytes) -> int:
        try:
            return self.sock.send(buf, socket.MSG_DONTWAIT)
        except (BlockingIOError, InterruptedError):
            return 0
        except OSError as exc:
            if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.ENOBUFS):
                return 0
            raise


class _Link:
    """One python-can bus with reconnect-in-background and exponential back-off."""

    def __init__(self, interface: str, channel: str, backoff_s: tuple[float, float] = (0.05, 2.0),
                 bus_factory: Callable[[], can.BusABC] | None = None) -> None:
        self.interface, self.channel = interface, channel
        self.bus: can.BusABC | None = None
        self.state = "down"
        self.last_error: str | None = None
        self.bus_errors = 0
        self.reconnects = 0
        self.connects = 0
        self._backoff_min, self._backoff_max = backoff_s
        self._backoff = self._backoff_min
        self._lock = threading.Lock()
        self._pending: can.BusABC | None = None
        self._thread: threading.Thread | None = None
        self._closed = False
        self._factory = bus_factory or self._open
        self._was_up = False
        self._tx_fail_streak = 0
        self._fast: _RemoteTx | None = None  # set for python-can-remote connections

    def _open(self) -> can.BusABC:
        kw: dict[str, Any] = {}
        if self.interface == "virtual":
            kw["receive_own_messages"] = False
        return can.Bus(interface=self.interface, channel=self.channel, **kw)

    def connect_now(self) -> None:
        """First connection, in the caller's thread; a failure leaves it reconnecting."""
        try:
            bus = self._factory()
        except can.CanInterfaceNotImplementedError:
            raise  # misconfiguration (unknown interface): not something a retry fixes
        except Exception as exc:
            self._fail(exc, during="connect")
            return
        self._install(bus)

    def _install(self, bus: can.BusABC) -> None:
        self.bus = bus
        self._fast = _RemoteTx.for_bus(bus) if self.interface == "remote" else None
        self.state = "up"
        self.connects += 1
        if self._was_up:
            self.reconnects += 1
        self._was_up = True
        self._backoff = self._backoff_min
        log.info("CAN %s %s up", self.interface, self.channel)

    def _fail(self, exc: BaseException, during: str) -> None:
        self.bus_errors += 1
        self.last_error = f"{during}: {type(exc).__name__}: {exc}"
        self._fast = None
        if self.bus is not None:
            bus, self.bus = self.bus, None
            try:
                bus.shutdown()
            except Exception:
                pass
        if self.state == "up":
            log.warning("CAN %s %s down (%s); reconnecting", self.interface, self.channel, self.last_error)
        self.state = "down"
        self._start_reconnect()

    def _start_reconnect(self) -> None:
        if self._closed or (self._thread is not None and self._thread.is_alive()):
            return
        self._thread = threading.Thread(target=self._reconnect_loop, name="can-reconnect", daemon=True)
        self._thread.start()

    def _reconnect_loop(self) -> None:
        while not self._closed:
            time.sleep(self._backoff)
            self._backoff = min(self._backoff * 2.0, self._backoff_max)
            try:
                bus = self._factory()
            except Exception as exc:
                self.last_error = f"reconnect: {type(exc).__name__}: {exc}"
                continue
            with self._lock:
                if self._closed:
                    try:
                        bus.shutdown()
                    except Exception:
                        pass
                else:
                    self._pending = bus
            return

    def check_pending(self) -> bool:
        """Swap in a bus the reconnect thread opened; True if one was installed."""
        if self._pending is None:
            return False
        with self._lock:
            bus, self._pending = self._pending, None
        if bus is None:
            return False
        self._install(bus)
        return True

    def recv(self) -> can.Message | None:
        if self.bus is None:
            return None
        fast = self._fast
        if fast is not None and fast.pending:
            # the library may answer from recv (a PONG, an error reply): never while one of
            # our frames is torn on the stream; finish it first or leave receiving for later
            try:
                fast.write([])
            except Exception as exc:
                self._fail(exc, during="send")
                return None
            if fast.pending:
                return None
        try:
            return self.bus.recv(timeout=0.0)
        except Exception as exc:  # the connection / interface went away
            self._fail(exc, during="recv")
            return None

    def send(self, msg: can.Message) -> bool:
        if self.bus is None:
            return False
        try:
            self.bus.send(msg, timeout=0.0)
            self._tx_fail_streak = 0
            return True
        except can.CanOperationError as exc:
            # transmit buffer full (ENOBUFS), no ACK yet, ...: drop this frame and keep
            # the bus, unless sending keeps failing (interface down): then reconnect
            self._tx_fail_streak += 1
            self.last_error = f"send: {exc}"
            if self._tx_fail_streak >= TX_FAILS_BEFORE_RECONNECT:
                self._tx_fail_streak = 0
                self._fail(exc, during="send")
            return False
        except Exception as exc:  # connection gone (remote), socket closed, ...
            self._fail(exc, during="send")
            return False

    def send_batch(self, frames: list[tuple[int, bool, bytes]]) -> int:
        """Send (id, extended, data) frames; the number that went. Through ``_RemoteTx``
        for python-can-remote (one non-blocking write), else one ``send`` per frame."""
        if self.bus is None:
            return 0
        fast = self._fast
        if fast is None:
            n = 0
            for arb, ext, data in frames:
                if self.send(can.Message(arbitration_id=arb, is_extended_id=ext, data=data, is_fd=False)):
                    n += 1
                elif self.bus is None:
                    break
            return n
        try:
            n = fast.write([fast.frame(arb, ext, data) for arb, ext, data in frames])
        except Exception as exc:  # connection gone
            self._fail(exc, during="send")
            return 0
        if n < len(frames):  # the server does not keep up: a full transmit buffer
            self._tx_fail_streak += 1
            self.last_error = "send: transmit buffer full (frames dropped)"
            if self._tx_fail_streak >= 20 * TX_FAILS_BEFORE_RECONNECT:  # ~1 s of batches at 1 kHz
                self._tx_fail_streak = 0
                self._fail(can.CanOperationError("transmit buffer full for too long"), during="send")
        else:
            self._tx_fail_streak = 0
        return n

    def controller_state(self) -> str | None:
        try:
            return self.bus.state.name.lower() if self.bus is not None else None
        except Exception:
            return None

    def close(self) -> None:
        with self._lock:
            self._closed = True
            pending, self._pending = self._pending, None
        for bus in (self.bus, pending):
            if bus is not None:
                try:
                    bus.shutdown()
                except Exception:
                    pass
        self.bus = None
        self.state = "closed"


class CanBridge:
    """Vehicle CAN <-> simulator adapter (see the module docstring for the rules)."""

    def __init__(self, interface: str, channel: str, *, dbc: str | None = None, input_timeout_s: float = 0.1,
                 params: "VehicleModel | None" = None, max_frames_per_poll: int = 10_000,
                 bus_factory: Callable[[], can.BusABC] | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not (isinstance(input_timeout_s, (int, float)) and input_timeout_s > 0 and math.isfinite(input_timeout_s)):
            raise ValueError(f"input_timeout_s must be a finite number > 0, got {input_timeout_s!r}")
        self.interface, self.channel = str(interface), str(channel)
        self.input_timeout_s = float(input_timeout_s)
        self.db = Database(dbc)
        self.max_frames_per_poll = int(max_frames_per_poll)
        self._clock = clock
        try:
            self._pedal = self.db.frame(PEDAL_FRAME)
        except KeyError:
            raise ValueError(f"{self.db.path}: no {PEDAL_FRAME} frame") from None
        names = {s.name for s in self._pedal.message.signals}
        missing = [s for s in PEDAL_SIGNALS if s not in names]
        if missing:
            raise ValueError(f"{self.db.path}: {PEDAL_FRAME} lacks {missing}")
        self._inputs = {id(f) for f in self.db.sent_by(RIG_NODE)}
        self._tx = sorted(self.db.sent_by(SIM_NODE), key=lambda f: f.frame_id)
        if params is None:
            from sim_core import load_params

            params = load_params()
        self.params = params
        self._fz = static_wheel_load_n(params)
        self._check_output_mapping()
        self.diverged = False  # set by the runner after a restart from a divergence
        # receive state
        self._clutch: float | None = None
        self._throttle: float | None = None
        self.gear: int | None = None
        self.brake: int | None = None
        self._t_good: float | None = None
        self._last_counter: int | None = None
        self._sync_candidate: int | None = None
        self._sync_run = 0
        self.rejected = dict.fromkeys(REJECT_KINDS, 0)
        self.rx_frames = 0
        self.accepted = 0
        self.lost_frames = 0
        self.resyncs = 0
        self.last_reject: str | None = None
        # transmit state
        self._next_due: dict[str, float] = {}
        self.tx_frames = 0
        self.tx_dropped = 0
        self.tx_clamped = 0
        self.tx_late = 0
        self._link = _Link(self.interface, self.channel, bus_factory=bus_factory)
        self._link.connect_now()

    def _check_output_mapping(self) -> None:
        dummy = _dummy_outputs()
        have = output_signals(dummy, 0.0, False, False)
        for f in self._tx:
            for s in f.message.signals:
                if s.name not in (f.crc_signal, f.counter_signal) and s.name not in have:
                    raise ValueError(f"{self.db.path}: simulator frame {f.name} has signal {s.name} "
                                     f"that can_bridge does not know how to fill")

    # -- receive -------------------------------------------------------------------------
    @property
    def latest_inputs(self) -> tuple[float | None, float | None]:
        """Last good (clutch_pedal, throttle), 0..1 each; None = never received."""
        return self._clutch, self._throttle

    def input_age_s(self) -> float | None:
        """Seconds since the last good pedal frame (monotonic clock); None = never."""
        return None if self._t_good is None else self._clock() - self._t_good

    def input_stale(self) -> bool:
        age = self.input_age_s()
        return age is None or age > self.input_timeout_s

    def poll(self) -> None:
        """Drain received frames without blocking; validate; update inputs and counters."""
        if self._link.check_pending():
            self._last_counter = None  # a new connection re-synchronises the counter
        for _ in range(self.max_frames_per_poll):
            msg = self._link.recv()
            if msg is None:
                return
            self.handle(msg)

    def _reject(self, kind: str, detail: str) -> None:
        self.rejected[kind] += 1
        self.last_reject = f"{kind}: {detail}"

    def handle(self, msg: can.Message) -> bool:
        """Check one received frame; True if it was accepted as a new pedal input."""
        self.rx_frames += 1
        try:
            if msg.is_error_frame:
                self._reject("error_frame", f"error frame id 0x{msg.arbitration_id:X}")
                return False
            if msg.is_remote_frame:
                self._reject("remote_frame", f"remote frame id 0x{msg.arbitration_id:X}")
                return False
            f = self.db.lookup(msg.arbitration_id, msg.is_extended_id)
            if f is None:
                self._reject("unknown_id", f"id 0x{msg.arbitration_id:X}{' (29-bit)' if msg.is_extended_id else ''}")
                return False
            if id(f) not in self._inputs:
                self._reject("not_input", f"{f.name} is sent by {','.join(f.message.senders)}")
                return False
            data = bytes(msg.data)
            if msg.is_fd:
                self._reject("length", f"{f.name} as CAN FD frame ({len(data)} bytes)")
                return False
            values = f.check_and_decode(data)
            ts = msg.timestamp
            if ts:
                age = time.time() - ts
                if self.input_timeout_s < age < _TS_PLAUSIBLE_S:
                    self._reject("late", f"{f.name} received {age:.3f} s ago")
                    return False
            counter = int(values[f.counter_signal]) if f.counter_signal else None
            if counter is not None:
                if self._last_counter is None or self.input_stale():
                    if self._last_counter is not None:
                        self.resyncs += 1
                else:
                    d = f.counter_delta(counter, self._last_counter)
                    if d == 0:
                        self._reject("counter", f"{f.name} counter {counter} repeated")
                        return False
                    if d > f.max_delta:
                        # a jump: accept the new sequence once COUNTER_SYNC_FRAMES
                        # consecutive frames follow each other (+1) after it
                        if self._sync_candidate is not None and f.counter_delta(counter, self._sync_candidate) == 1:
                            self._sync_run += 1
                        else:
                            self._sync_run = 1
                        self._sync_candidate = counter
                        if self._sync_run < COUNTER_SYNC_FRAMES:
                            self._reject("counter", f"{f.name} counter {counter} after {self._last_counter}")
                            return False
                        self.resyncs += 1
                    else:
                        self.lost_frames += d - 1
            return self._accept(f, values, counter)
        except FrameError as exc:
            self._reject(exc.kind, exc.detail)
            return False
        except Exception as exc:  # never let a frame take the bridge down
            self._reject("malformed", f"{type(exc).__name__}: {exc}")
            return False

    def _accept(self, f: E2EFrame, values: dict[str, float], counter: int | None) -> bool:
        self._last_counter = counter
        self._sync_candidate, self._sync_run = None, 0
        self._clutch = min(max(values["VEH_ClutchPedal"] / 100.0, 0.0), 1.0)
        self._throttle = min(max(values["VEH_AccelPedal"] / 100.0, 0.0), 1.0)
        self.gear = int(values["VEH_GearSelected"])
        self.brake = int(values["VEH_BrakeSwitch"])
        self._t_good = self._clock()
        self.accepted += 1
        return True

    # -- transmit ------------------------------------------------------------------------
    def publish(self, out: "Outputs", now_s: float) -> None:
        """Send every simulator frame that is due at ``now_s`` (any monotonic seconds)
        by its GenMsgCycleTime; frames missed during a stall are not burst out."""
        self._link.check_pending()
        if self._link.bus is None:
            return
        values: dict[str, float] | None = None
        batch = []
        for f in self._tx:
            cycle = f.cycle_time_s or 0.1
            due = self._next_due.get(f.name)
            if due is None:
                due = now_s
            if now_s < due - min(0.0005, 0.25 * cycle):
                continue
            if values is None:
                values = output_signals(out, self._fz, self.input_stale(), self.diverged)
            data, clamped = f.encode(values)
            self.tx_clamped += clamped
            batch.append((f.frame_id, f.message.is_extended_frame, data))
            nxt = due + cycle
            if nxt <= now_s:
                self.tx_late += 1
                nxt = now_s + cycle
            self._next_due[f.name] = nxt
        if batch:
            sent = self._link.send_batch(batch)  # all frames due now in one write where possible
            self.tx_frames += sent
            self.tx_dropped += len(batch) - sent

    # -- health --------------------------------------------------------------------------
    def status(self) -> dict:
        """Counters and bus state (plain JSON types)."""
        age = self.input_age_s()
        return {
            "interface": self.interface,
            "channel": self.channel,
            "bus_state": self._link.state,  # up | down | closed
            "controller_state": self._link.controller_state(),  # python-can BusState, if known
            "bus_errors": self._link.bus_errors,
            "reconnects": self._link.reconnects,
            "last_bus_error": self._link.last_error,
            "rx_frames": self.rx_frames,
            "accepted": self.accepted,
            "rejected": dict(self.rejected),
            "rejected_total": sum(self.rejected.values()),
            "last_reject": self.last_reject,
            "lost_frames": self.lost_frames,
            "counter_resyncs": self.resyncs,
            "input_age_s": age,
            "input_stale": age is None or age > self.input_timeout_s,
            "input_timeout_s": self.input_timeout_s,
            "clutch_pedal": self._clutch,
            "throttle": self._throttle,
            "gear_selected": self.gear,
            "brake_switch": self.brake,
            "tx_frames": self.tx_frames,
            "tx_dropped": self.tx_dropped,
            "tx_clamped_values": self.tx_clamped,
            "tx_late": self.tx_late,
        }

    def close(self) -> None:
        self._link.close()

    def __enter__(self) -> "CanBridge":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _dummy_outputs() -> "Outputs":
    from sim_core import INERTIAS, Outputs
    from sim_core.layout import N_ELEM

    n = len(INERTIAS)
    return Outputs(time_s=0.0, angle_rad=(0.0,) * n, speed_rad_s=(0.0,) * n, net_torque_nm=(0.0,) * n,
                   element_torque_nm=(0.0,) * N_ELEM, driveshaft_torque_lh_nm=0.0, driveshaft_torque_rh_nm=0.0,
                   tyre_force_lh_n=0.0, tyre_force_rh_n=0.0, wheel_speed_lh_rad_s=0.0, wheel_speed_rh_rad_s=0.0,
                   engine_speed_rpm=0.0, engine_torque_nm=0.0, throttle_effective=0.0, clutch_torque_nm=0.0,
                   clutch_slip_rad_s=0.0, clutch_stuck=False, clamp_load_n=0.0, diverged=False)
