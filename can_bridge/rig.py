"""The test-rig side of the vehicle CAN: send the snap-start manoeuvre as pedal frames,
listen to the wheel-force-transducer frames and print the LH/RH peak table.

``driveline rig snap-start|listen --via can --interface I --channel C`` (the ROS
helper's command) dispatches here; the same works without it as
``python -m can_bridge.rig snap-start|listen --interface I --channel C``.
"""
from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import threading
import time
from dataclasses import dataclass, field

import can

from sim_core.stoprequest import StopRequest

from .bus import BusOpenError, open_bus
from .dbc import SIM_NODE, Database, FrameError

SIDES = ("LH", "RH")


@dataclass
class Channel:
    """Samples of one decoded signal: receive time (monotonic) and value."""

    t: list[float] = field(default_factory=list)
    v: list[float] = field(default_factory=list)

    def peak(self, t_ref: float = 0.0) -> dict:
        if not self.v:
            return {"value": None, "time_s": None, "samples": 0}
        i = max(range(len(self.v)), key=lambda k: abs(self.v[k]))
        return {"value": self.v[i], "time_s": self.t[i] - t_ref, "samples": len(self.v)}


class Listener:
    """Receives simulator frames in a thread, checks their CRC/counter, keeps samples."""

    WATCH = {f"WFT_{s}_{c}": (s, c) for s in SIDES for c in ("My", "Fx", "Fz", "WheelSpeed")}

    def __init__(self, bus: can.BusABC, db: Database, recorder: can.Listener | None = None) -> None:
        self.bus, self.db, self.recorder = bus, db, recorder
        self.channels: dict[str, Channel] = {name: Channel() for name in self.WATCH}
        self.channels["ENG_Speed"] = Channel()
        self.pedal = Channel()  # clutch pedal 0..1 of pedal frames seen on the bus (another rig)
        self.throttle = Channel()
        self.release_monotonic: float | None = None
        self._pedal_frame = db.frame("VEH_Pedals")
        self.frames = 0
        self.good = 0
        self.bad: dict[str, int] = {"crc": 0, "length": 0, "range": 0, "counter": 0, "other": 0}
        self.lost = 0
        self._last_ctr: dict[int, int] = {}
        self._sim_ids = {f.frame_id for f in db.sent_by(SIM_NODE)}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: str | None = None
        self._rec_lock = threading.Lock()

    def start(self) -> "Listener":
        self._thread = threading.Thread(target=self._run, name="wft-listener", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5)

    def record(self, msg: can.Message) -> None:
        if self.recorder is not None:
            from .log import loggable

            with self._rec_lock:
                self.recorder.on_message_received(loggable(msg))

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.bus.recv(timeout=0.05)
            except Exception as exc:  # bus gone: report, keep what we have
                self.error = f"{type(exc).__name__}: {exc}"
                return
            if msg is None:
                continue
            self.handle(msg, time.monotonic())

    def handle(self, msg: can.Message, t: float) -> None:
        self.frames += 1
        self.record(msg)
        if msg.arbitration_id == self._pedal_frame.frame_id and not (msg.is_error_frame or msg.is_remote_frame):
            try:
                v = self._pedal_frame.check_and_decode(bytes(msg.data))
            except FrameError:
                return
            p = v["VEH_ClutchPedal"] / 100.0
            if self.release_monotonic is None and p < 0.5 and self.pedal.v and self.pedal.v[-1] >= 0.5:
                self.release_monotonic = t
            self.pedal.t.append(t)
            self.pedal.v.append(p)
            self.throttle.t.append(t)
            self.throttle.v.append(v["VEH_AccelPedal"] / 100.0)
            return
        if msg.is_error_frame or msg.is_remote_frame or msg.arbitration_id not in self._sim_ids:
            self.bad["other"] += 1
            return
        f = self.db.lookup(msg.arbitration_id, msg.is_extended_id)
        try:
            values = f.check_and_decode(bytes(msg.data))
        except FrameError as exc:
            self.bad[exc.kind if exc.kind in self.bad else "other"] += 1
            return
        if f.counter_signal:
            ctr = int(values[f.counter_signal])
            last = self._last_ctr.get(f.frame_id)
            if last is not None:
                d = f.counter_delta(ctr, last)
                if d == 0:
                    self.bad["counter"] += 1
                    return
                self.lost += d - 1
            self._last_ctr[f.frame_id] = ctr
        self.good += 1
        for name, v in values.items():
            ch = self.channels.get(name)
            if ch is not None:
                ch.t.append(t)
                ch.v.append(float(v))

    def peaks(self, t_ref: float = 0.0) -> dict:
        out = {}
        for s in SIDES:
            my = self.channels[f"WFT_{s}_My"].peak(t_ref)
            fx = self.channels[f"WFT_{s}_Fx"].peak(t_ref)
            out[s.lower()] = {"peak_torque_nm": my["value"], "peak_time_s": my["time_s"], "samples": my["samples"],
                              "peak_tyre_force_n": fx["value"]}
        return out

    def value_at(self, name: str, t: float) -> float | None:
        ch = self.channels[name]
        best = None
        for ti, vi in zip(ch.t, ch.v):
            if ti <= t:
                best = vi
            else:
                break
        return best

    def summary(self) -> dict:
        return {"frames": self.frames, "good": self.good, "bad": dict(self.bad), "lost_frames": self.lost,
                "pedal_frames": len(self.pedal.v), "error": self.error}

    def write_csv(self, out_dir: str, t_ref: float) -> list[str]:
        """wheel_torque.csv (time_s, lh_nm, rh_nm: the format ``driveline validate`` reads)
        and inputs.csv (time_s, clutch_pedal, throttle) on one receive-time axis."""
        import csv
        from pathlib import Path

        d = Path(out_dir)
        d.mkdir(parents=True, exist_ok=True)
        lh, rh = self.channels["WFT_LH_My"], self.channels["WFT_RH_My"]
        files = []
        with open(d / "wheel_torque.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["time_s", "lh_nm", "rh_nm"])
            import bisect

            for t, v in zip(lh.t, lh.v):  # RH: latest RH frame at each LH frame (same 2 ms cycle)
                j = bisect.bisect_right(rh.t, t + 0.001) - 1
                if j >= 0:
                    w.writerow([f"{t - t_ref:.6f}", v, rh.v[j]])
        files.append(str(d / "wheel_torque.csv"))
        with open(d / "inputs.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["time_s", "clutch_pedal", "throttle"])
            for t, p, thr in zip(self.pedal.t, self.pedal.v, self.throttle.v):
                w.writerow([f"{t - t_ref:.6f}", p, thr])
        files.append(str(d / "inputs.csv"))
        return files


def peak_table_text(peaks: dict, title: str) -> str:
    lines = [title, f"{'wheel':<6} {'peak My [N m]':>14} {'at [s]':>8} {'peak Fx [N]':>12} {'frames':>7}"]
    for s in SIDES:
        p = peaks[s.lower()]
        if p["peak_torque_nm"] is None:
            lines.append(f"{s:<6} {'(no frames)':>14}")
            continue
        lines.append(f"{s:<6} {p['peak_torque_nm']:>14.1f} {p['peak_time_s']:>8.3f} {p['peak_tyre_force_n']:>12.0f} "
                     f"{p['samples']:>7}")
    return "\n".join(lines)


def snap_start(bus: can.BusABC, db: Database, *, hold_s: float = 2.0, after_s: float = 5.0, throttle_pct: float = 100.0,
               gear: int = 1, stop: threading.Event | None = None, on_sent=None) -> dict:
    """Send the manoeuvre: clutch pedal 100 % + accelerator for hold_s, then pedal 0 %
    (released) for after_s, one pedal frame per DBC cycle. Returns the sent history
    (monotonic send times) and the release time."""
    f = db.frame("VEH_Pedals")
    cycle = f.cycle_time_s or 0.01
    n_hold = int(round(hold_s / cycle))
    n_total = n_hold + int(round(after_s / cycle))
    t0 = time.monotonic()
    sent_t, sent_pedal, sent_thr = [], [], []
    errors = 0
    for k in range(n_total):
        if stop is not None and stop.is_set():
            break
        target = t0 + k * cycle
        delay = target - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        pedal = 100.0 if k < n_hold else 0.0
        data, _ = f.encode({"VEH_ClutchPedal": pedal, "VEH_AccelPedal": throttle_pct, "VEH_GearSelected": gear,
                            "VEH_BrakeSwitch": 0})
        msg = can.Message(arbitration_id=f.frame_id, is_extended_id=False, data=data, timestamp=time.time())
        t = time.monotonic()
        try:
            bus.send(msg)
        except Exception:
            errors += 1
            continue
        sent_t.append(t)
        sent_pedal.append(pedal / 100.0)
        sent_thr.append(throttle_pct / 100.0)
        if on_sent is not None:
            on_sent(msg)
    release = sent_t[n_hold] if len(sent_t) > n_hold else None
    return {"t_monotonic": sent_t, "clutch_pedal": sent_pedal, "throttle": sent_thr, "release_monotonic": release,
            "start_monotonic": t0, "send_errors": errors, "frames_sent": len(sent_t)}


def _recorder(path: str | None) -> can.Listener | None:
    return can.Logger(path) if path else None


def _g(args: argparse.Namespace, name: str, default):
    v = getattr(args, name, None)
    return default if v is None else v


def _stop_on_signals() -> tuple[StopRequest, dict]:
    """A stop request set by SIGINT/SIGTERM (main thread only) and the handlers it replaced
    (not a threading.Event: a handler must not take a lock, see sim_core.stoprequest)."""
    stop = StopRequest()
    if threading.current_thread() is not threading.main_thread():
        return stop, {}
    return stop, {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}


def run_snap_start(args: argparse.Namespace) -> int:
    """``rig snap-start --via can``: args needs interface, channel, json; optional dbc,
    hold, after, throttle, record (sent pedal frames -> .log/.asc/.blf), listen."""
    db = Database(_g(args, "dbc", None))
    try:
        bus = open_bus(args.interface, args.channel)
    except BusOpenError as exc:
        print(f"rig snap-start: error: {exc}", file=sys.stderr)
        return 2
    stop, old = _stop_on_signals()
    rec = _recorder(_g(args, "record", None))
    listener = Listener(bus, db).start() if _g(args, "listen", True) else None
    try:  # one clean-up for every way out
        if listener is not None:  # wait for the simulator's frames before the manoeuvre
            wait_s = float(_g(args, "wait", 15.0))
            t_end = time.monotonic() + wait_s
            while listener.good == 0 and time.monotonic() < t_end and not stop.is_set() and listener.error is None:
                time.sleep(0.02)
            if listener.good == 0:
                print(f"rig snap-start: error: no simulator frames on {args.interface} {args.channel} within "
                      f"{wait_s:g} s - is driveline can-sim (or the node with input_source:=can) "
                      f"running on this bus?", file=sys.stderr)
                return 1
        sent = snap_start(bus, db, hold_s=float(_g(args, "hold", 2.0)), after_s=float(_g(args, "after", 5.0)),
                          throttle_pct=100.0 * float(_g(args, "throttle", 1.0)), stop=stop,
                          on_sent=rec.on_message_received if rec else None)
        time.sleep(0.05)
    finally:
        if listener is not None:
            listener.stop()
        if rec is not None:
            rec.stop()
        for s, h in old.items():
            signal.signal(s, h)
        bus.shutdown()
    rel = sent["release_monotonic"] or sent["start_monotonic"]
    result = {"via": "can", "interface": args.interface, "channel": args.channel,
              "frames_sent": sent["frames_sent"], "send_errors": sent["send_errors"],
              "interrupted": stop.is_set(), "record": _g(args, "record", None)}
    if listener is not None:
        result["peaks"] = listener.peaks(rel)
        result["engine_speed_at_release_rpm"] = listener.value_at("ENG_Speed", rel)
        result["listener"] = listener.summary()
    if getattr(args, "json", False):
        print(json.dumps(result, indent=2))
    else:
        print(f"snap-start over CAN ({args.interface} {args.channel}): {sent['frames_sent']} pedal frames sent"
              f"{', interrupted' if stop.is_set() else ''}")
        if listener is not None:
            es = result["engine_speed_at_release_rpm"]
            print(f"engine speed at release: {'-' if es is None else f'{es:.0f} r/min'}; transducer frames "
                  f"{listener.good} good, bad {listener.bad}, lost {listener.lost}")
            print(peak_table_text(result["peaks"], "peak wheel torques (WFT My), time after pedal release"))
    if listener is not None and not any(p["samples"] for p in result["peaks"].values()):
        print("rig: no transducer frames received - is the simulator running on this bus?", file=sys.stderr)
        return 1
    return 0 if not stop.is_set() else 130


def run_listen(args: argparse.Namespace) -> int:
    """``rig listen --via can``: decode WFT frames until --duration or Ctrl-C, print the
    peak table; optional record FILE saves every received frame (.log/.asc/.blf)."""
    db = Database(_g(args, "dbc", None))
    try:
        bus = open_bus(args.interface, args.channel)
    except BusOpenError as exc:
        print(f"rig listen: error: {exc}", file=sys.stderr)
        return 2
    rec = _recorder(_g(args, "record", None))
    listener = Listener(bus, db, recorder=rec)
    stop, old = _stop_on_signals()
    t0 = time.monotonic()
    listener.start()
    duration = _g(args, "duration", None)
    after_release = float(_g(args, "after_release", 0.0))
    t_end = t0 + float(duration) if duration else math.inf
    try:
        while not stop.is_set():
            now = time.monotonic()
            rel = listener.release_monotonic
            if now >= t_end or (after_release > 0 and rel is not None and now >= rel + after_release):
                break
            stop.wait(0.05)
    finally:
        listener.stop()
        if rec is not None:
            rec.stop()
        for s, h in old.items():
            signal.signal(s, h)
        bus.shutdown()
    t_ref = listener.release_monotonic or t0
    result = {"via": "can", "interface": args.interface, "channel": args.channel,
              "duration_s": time.monotonic() - t0, "peaks": listener.peaks(t_ref),
              "time_reference": "pedal release" if listener.release_monotonic else "listen start",
              "listener": listener.summary(), "record": _g(args, "record", None)}
    if _g(args, "out", None):
        result["files"] = listener.write_csv(args.out, t_ref)
    if getattr(args, "json", False):
        print(json.dumps(result, indent=2))
    else:
        print(f"listened {result['duration_s']:.1f} s on {args.interface} {args.channel}: "
              f"{listener.good} good transducer frames, bad {listener.bad}, lost {listener.lost}")
        print(peak_table_text(result["peaks"], f"peak wheel torques (WFT My), time after {result['time_reference']}"))
        for f in result.get("files", []):
            print(f"wrote {f}")
    return 0


def add_rig_options(p: argparse.ArgumentParser, listen: bool) -> None:
    from .cli import add_bus_options

    add_bus_options(p)
    p.add_argument("--via", default="can", choices=["can"], help=argparse.SUPPRESS)
    p.add_argument("--json", action="store_true")
    p.add_argument("--record", metavar="FILE",
                   help=("save every received frame" if listen else "save the sent pedal frames")
                   + " (.log candump, .asc Vector, .blf)")
    p.add_argument("--wait", type=float, default=15.0, metavar="S",
                   help="snap-start: wait this long for the simulator's frames (default: %(default)s)")
    if listen:
        p.add_argument("--duration", type=float, default=60.0, metavar="S", help="stop after S seconds (default: %(default)s)")
        p.add_argument("--after-release", type=float, default=5.0, metavar="S",
                       help="stop S s after a pedal release is seen on the bus; 0 = only --duration (default: %(default)s)")
        p.add_argument("--out", metavar="DIR", help="write wheel_torque.csv and inputs.csv here")
    else:
        p.add_argument("--hold", type=float, default=2.0, metavar="S", help="pedal down, throttle on (default: %(default)s)")
        p.add_argument("--after", type=float, default=5.0, metavar="S", help="after the release (default: %(default)s)")
        p.add_argument("--throttle", type=float, default=1.0, help="accelerator 0..1 (default: %(default)s)")
        p.add_argument("--no-listen", dest="listen", action="store_false", help="only send, no peak table")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m can_bridge.rig", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    add_rig_options(sub.add_parser("snap-start", help="send the snap-start manoeuvre, print the peak table"), False)
    add_rig_options(sub.add_parser("listen", help="decode transducer frames, print the peak table"), True)
    args = p.parse_args(argv)
    if args.command == "snap-start":
        if not 0.0 <= args.throttle <= 1.0 or not math.isfinite(args.throttle):
            p.error("--throttle must be within 0..1")
        return run_snap_start(args)
    return run_listen(args)


if __name__ == "__main__":
    sys.exit(main())
