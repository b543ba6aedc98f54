"""``driveline rig``: drive a running node through a snap-start and record its answer.

    driveline rig listen [--json] [--out DIR]        # terminal 1: record, print the peak table
    driveline rig snap-start --via ros               # terminal 2: pedal down, 2 s, release, 5 s

``--via can --interface I --channel C`` hands both commands to the CAN bridge
(``can_bridge.rig``). With ``--via ros`` (default) they talk to ``driveline_node`` over
its topics (relative names under ``--namespace``). ``listen --out DIR`` writes
``wheel_torque.csv`` (time_s, lh_nm, rh_nm; the format ``driveline validate`` reads) and
``inputs.csv`` (time_s, clutch_pedal, throttle: every input sample seen, zero-order
hold), both on the node's simulated time axis, so the recorded input history can be
replayed in batch with ``sim_core.replay``.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from sim_core.cli import CommandError, to_jsonable

DEFAULT_HOLD_S = 2.0
DEFAULT_AFTER_S = 5.0
EPOCH_TOL_S = 0.002  # an input this early before the node's time 0 counts as received at 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("rig", help="drive a running driveline_node (ROS) or CAN simulator: snap-start, listen")
    rsub = p.add_subparsers(dest="rig_command", metavar="ACTION")
    rsub.required = True

    def common(q: argparse.ArgumentParser) -> None:
        q.add_argument("--via", choices=("ros", "can"), default="ros", help="talk over ROS topics (default) or CAN")
        q.add_argument("--namespace", default="", help="ROS namespace of the node's topics (--via ros)")
        q.add_argument("--interface", default="virtual", help="python-can interface (--via can)")
        q.add_argument("--channel", default="vcan0", help="python-can channel (--via can)")
        q.add_argument("--wait", type=float, default=15.0, metavar="S",
                       help="how long to wait for the other side to appear (default 15 s)")
        q.add_argument("--dbc", metavar="FILE", help="DBC file (--via can; default: the packaged DBC)")
        q.add_argument("--record", metavar="FILE", help="save CAN frames to .log/.asc/.blf (--via can)")

    q = rsub.add_parser("snap-start", help="publish the snap-start manoeuvre: pedal down + throttle, hold, release")
    common(q)
    q.add_argument("--hold", type=float, default=DEFAULT_HOLD_S, metavar="S",
                   help="seconds with the pedal down and the throttle open before the release (default 2)")
    q.add_argument("--after", type=float, default=DEFAULT_AFTER_S, metavar="S",
                   help="seconds to keep sending after the release (default 5)")
    q.add_argument("--throttle", type=float, default=1.0, help="throttle 0..1 (the node's launch limiter holds 2400 r/min)")
    q.add_argument("--rate", type=float, default=100.0, metavar="HZ", help="input publish rate (default 100 Hz)")
    q.add_argument("--no-reset", dest="reset", action="store_false",
                   help="keep the node's state (--via ros resets it through its ~/reset service first, by default: "
                        "a car still rolling from an earlier run gives other peaks)")
    q.set_defaults(func=cmd_snap_start)

    q = rsub.add_parser("listen", help="record the wheel torques and print the LH/RH peak table")
    common(q)
    q.add_argument("--duration", type=float, default=60.0, metavar="S", help="stop after S seconds at most (default 60)")
    q.add_argument("--after-release", type=float, default=5.0, metavar="S",
                   help="stop S seconds after the clutch pedal is seen released (default 5; 0 = only --duration/Ctrl-C)")
    q.add_argument("--out", metavar="DIR", help="write wheel_torque.csv and inputs.csv here")
    q.add_argument("--json", action="store_true", help="print the result as JSON")
    q.set_defaults(func=cmd_listen)


# -- dispatch -----------------------------------------------------------------------------
def _can_rig():
    try:
        from can_bridge import rig as can_rig
    except Exception as exc:
        raise CommandError(f"--via can needs can_bridge.rig (the CAN bridge), which is unavailable: {exc}") from None
    return can_rig


def cmd_snap_start(args: argparse.Namespace) -> int:
    if args.via == "can":
        if args.reset:
            print("snap-start: --via can does not reset the simulator (the vehicle CAN has no reset frame): "
                  "restart it, or call a driveline_node's ~/reset over ROS", file=sys.stderr)
        return int(_can_rig().run_snap_start(args) or 0)
    for name in ("hold", "after", "rate"):
        v = getattr(args, name)
        if not (math.isfinite(v) and v > 0):
            raise CommandError(f"--{name} must be > 0")
    if not (math.isfinite(args.throttle) and 0.0 <= args.throttle <= 1.0):
        raise CommandError("--throttle must be within 0..1")
    return _ros_snap_start(args)


def cmd_listen(args: argparse.Namespace) -> int:
    if args.via == "can":
        return int(_can_rig().run_listen(args) or 0)
    if not (math.isfinite(args.duration) and args.duration > 0):
        raise CommandError("--duration must be > 0")
    return _ros_listen(args)


# -- ROS helpers ------------------------------------------------------------------------------
def _topic(ns: str, name: str) -> str:
    ns = ns.strip("/")
    return f"/{ns}/{name}" if ns else name


class _Ros:
    """rclpy in its own context; Ctrl-C stays a KeyboardInterrupt for this command."""

    def __init__(self, name: str) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        self.rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while True:
            left = end - time.monotonic()
            if left <= 0:
                return
            self.executor.spin_once(timeout_sec=min(left, 0.05))

    def close(self) -> None:
        try:
            self.executor.shutdown(timeout_sec=1.0)
            self.node.destroy_node()
        finally:
            self.rclpy.try_shutdown(context=self.context)


def _take_all(sub, handle) -> None:
    """Hand every message waiting on sub, with its message info, to handle(msg, info)."""
    with sub.handle:
        while (got := sub.handle.take_message(sub.msg_type, sub.raw)) is not None:
            handle(*got)


def _stop_on_signals():
    """An event that SIGINT and SIGTERM set: a loop that checks it ends between two calls into
    rclpy (a KeyboardInterrupt raised inside one came out as pybind11's RuntimeError)."""
    import threading

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: stop.set())
    return stop


def _sigterm_as_interrupt() -> None:
    def handler(signum, frame):
        raise KeyboardInterrupt
    signal.signal(signal.SIGTERM, handler)


# -- snap-start over ROS ------------------------------------------------------------------------
def _node_fq(namespace: str) -> str:
    return "/" + "/".join(x for x in (namespace.strip("/"), "driveline_node") if x)


def graph_matched(node, pubs: list, node_fq: str) -> bool:
    """Each publisher has matched the node's subscription on its topic and every other
    subscription the graph shows there (a `listen` started earlier sees the first sample too)."""
    for pub in pubs:
        infos = node.get_subscriptions_info_by_topic(pub.topic_name)
        if not any(f"{i.node_namespace.rstrip('/')}/{i.node_name}" == node_fq for i in infos):
            return False
        if pub.get_subscription_count() < len(infos):
            return False
    return True


class InputsSeen:
    """The node's own word that it receives our samples: its 1 Hz ``<node>: inputs`` status
    gives the age of the last good sample of each input. The only proof that the node's
    subscriptions have matched our publishers (the other half of discovery, which our
    side of the graph cannot show)."""

    def __init__(self, node_fq: str, names: tuple[str, ...]) -> None:
        self.status = f"{node_fq}: inputs"
        self.names = names
        self.since: float | None = None  # monotonic time from which samples count
        self.confirmed = False

    def on_diag(self, msg) -> None:
        if self.since is None:
            return
        now = time.monotonic()
        for st in msg.status:
            if st.name != self.status:
                continue
            values = {kv.key: kv.value for kv in st.values}
            try:
                ages = [float(values[f"{n}_age_s"]) for n in self.names]
            except (KeyError, ValueError):
                continue
            if all(math.isfinite(a) and now - a >= self.since for a in ages):
                self.confirmed = True


def _ros_snap_start(args: argparse.Namespace) -> int:
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import Float64

    _sigterm_as_interrupt()
    ros = _Ros("driveline_rig_snap_start")
    node_fq = _node_fq(args.namespace)
    try:
        names = ("clutch_pedal", "throttle")
        topics = [_topic(args.namespace, n) for n in names]
        pub_pedal, pub_thr = pubs = [ros.node.create_publisher(Float64, t, 10) for t in topics]
        seen = InputsSeen(node_fq, names)
        ros.node.create_subscription(DiagnosticArray, "/diagnostics", seen.on_diag, 10)
        deadline = time.monotonic() + args.wait
        while not graph_matched(ros.node, pubs, node_fq):
            if time.monotonic() > deadline:
                from .managed import not_active_hint, spin_wait

                hint = not_active_hint(ros.node, args.namespace, spin_wait(ros.executor))  # managed, not active
                if hint:
                    raise CommandError(f"{hint.strip()}; it takes no inputs until then (nothing was driven)")
                raise CommandError(f"no subscriber on {topics[0]} and {topics[1]} within {args.wait:g} s: "
                                   "is driveline_node running with the same ROS_DOMAIN_ID "
                                   "(and ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST)?")
            ros.spin_for(0.05)
        period = 1.0 / args.rate

        def send(pedal: float) -> None:
            pub_pedal.publish(Float64(data=pedal))
            pub_thr.publish(Float64(data=args.throttle))

        # the manoeuvre's first sample until the node says it receives them: until then a
        # sample may be lost on the node's side of discovery (measured: issue 20 item 4)
        seen.since = time.monotonic()
        while not seen.confirmed:
            if time.monotonic() > max(deadline, seen.since + 3.0):
                raise CommandError(f"{node_fq} does not report our samples on {topics[0]} and {topics[1]} (its "
                                   "diagnostics' inputs status) in time: is it running (active)?")
            send(1.0)
            ros.spin_for(period)
        if args.reset:
            print(f"snap-start: {_reset(ros, node_fq, args.wait)} ({node_fq}/reset; --no-reset keeps its state)",
                  flush=True)
        else:
            print(f"snap-start: --no-reset: {node_fq} keeps its state (a car still rolling from an earlier run "
                  "gives other peaks)", flush=True)
        print(f"snap-start: pedal down, throttle {args.throttle:g} for {args.hold:g} s ...", flush=True)
        t0 = time.monotonic()

        def stream(pedal: float, until: float) -> None:
            k = 0
            start = time.monotonic()
            while True:
                now = time.monotonic()
                if now - t0 >= until:
                    return
                send(pedal)
                k += 1
                delay = start + k * period - time.monotonic()
                if delay > 0:
                    time.sleep(delay)

        stream(1.0, args.hold)
        print(f"snap-start: pedal released; holding for {args.after:g} s ...", flush=True)
        stream(0.0, args.hold + args.after)
        print("snap-start: done", flush=True)
        return 0
    except KeyboardInterrupt:
        print("snap-start: interrupted", file=sys.stderr)
        return 130
    finally:
        ros.close()


def _reset(ros: _Ros, node_fq: str, wait_s: float) -> str:
    """Call the node's ~/reset (std_srvs/Trigger); its answer, or a CommandError."""
    from std_srvs.srv import Trigger

    cli = ros.node.create_client(Trigger, f"{node_fq}/reset")
    if not cli.wait_for_service(timeout_sec=wait_s):
        raise CommandError(f"{node_fq}/reset is not offered within {wait_s:g} s (--no-reset drives the node "
                           "as it is)")
    future = cli.call_async(Trigger.Request())
    ros.executor.spin_until_future_complete(future, timeout_sec=wait_s)
    if not future.done():
        raise CommandError(f"{node_fq}/reset did not answer within {wait_s:g} s")
    answer = future.result()
    if not answer.success:
        raise CommandError(f"{node_fq}/reset refused: {answer.message}")
    return f"node reset: {answer.message}"


# -- listen over ROS ---------------------------------------------------------------------------
class SeqGaps:
    """Samples of one topic lost on the way to us, from the publishers' sequence numbers
    (1, 2, ... per publisher; a number not above the last one is a new publisher)."""

    def __init__(self) -> None:
        self.last: int | None = None
        self.events: list[tuple[float, int]] = []  # (clock s of the sample after the gap, samples lost)

    def see(self, seq: int, t: float, count_first: bool) -> None:
        """count_first: a new publisher's first sample numbered n > 1 means n - 1 lost (our
        subscription matched it late); not for a publisher that ran before we started."""
        if seq <= 0:
            return  # no sequence numbers from this middleware
        new = self.last is None or seq <= self.last
        lost = (seq - 1 if count_first else 0) if new else seq - self.last - 1
        if lost > 0:
            self.events.append((t, lost))
        self.last = seq

    def lost_since(self, t0: float | None) -> int:
        return sum(n for t, n in self.events if t0 is None or t >= t0 - EPOCH_TOL_S)


@dataclass
class Recording:
    """What ``listen`` saw: torques by sample stamp, inputs by receive time (clock s)."""

    torque: dict = field(default_factory=dict)  # stamp_ns -> [lh, rh]
    inputs: list = field(default_factory=list)  # (clock_s, "pedal" | "throttle", value) as received
    epoch_s: float | None = None
    release_clock_s: float | None = None
    torque_gaps: tuple = field(default_factory=lambda: (SeqGaps(), SeqGaps()))
    input_gaps: dict = field(default_factory=lambda: {"pedal": SeqGaps(), "throttle": SeqGaps()})

    def lost(self) -> dict:
        """Samples lost on the way to us since the node's time 0: {'inputs': n, 'torque': n}."""
        return {"inputs": sum(g.lost_since(self.epoch_s) for g in self.input_gaps.values()),
                "torque": sum(g.lost_since(self.epoch_s) for g in self.torque_gaps)}

    def rows(self) -> list[tuple[float, float, float]]:
        """(simulated time s, lh, rh) where both sides arrived, in time order; samples
        before the node's simulated time 0 (a run before its last ~/reset) are left out."""
        base = self.epoch_s or 0.0
        out = []
        for ns in sorted(self.torque):
            lh, rh = self.torque[ns]
            if lh is not None and rh is not None and (self.epoch_s is None or ns * 1e-9 >= base):
                out.append((ns * 1e-9 - base, lh, rh))
        return out

    def input_rows(self) -> list[tuple[float, float, float]]:
        """(simulated time s, clutch_pedal, throttle); as rows(), from the node's time 0 (an
        input received within EPOCH_TOL_S before it is applied at the first tick: time 0)."""
        held = {"pedal": 1.0, "throttle": 0.0}  # until the first sample of each: pedal down, throttle closed
        rows = []
        for t, name, value in sorted(self.inputs, key=lambda e: e[0]):  # two topics: merge by time
            held[name] = value
            if self.epoch_s is None:
                rows.append((t, held["pedal"], held["throttle"]))
            elif t >= self.epoch_s - EPOCH_TOL_S:
                rows.append((max(t - self.epoch_s, 0.0), held["pedal"], held["throttle"]))
        return rows

    def before_epoch(self) -> int:
        """How many samples rows() and input_rows() leave out."""
        if self.epoch_s is None:
            return 0
        return (sum(1 for ns in self.torque if ns * 1e-9 < self.epoch_s)
                + sum(1 for t, _, _ in self.inputs if t < self.epoch_s - EPOCH_TOL_S))


def peak_of(rows: list[tuple[float, float, float]], col: int) -> tuple[float, float]:
    """(signed value of largest magnitude, its time) of column col (1 = LH, 2 = RH)."""
    best = max(rows, key=lambda r: abs(r[col]))
    return best[col], best[0]


def summarise(rec: Recording) -> dict:
    rows = rec.rows()
    result: dict = {"samples": len(rows), "sim_epoch_s": rec.epoch_s, "inputs": len(rec.input_rows()),
                    "before_epoch": rec.before_epoch(), "lost": rec.lost()}
    release = None if rec.release_clock_s is None else rec.release_clock_s - (rec.epoch_s or 0.0)
    result["release_time_s"] = release
    if len(rows) >= 2:
        span = rows[-1][0] - rows[0][0]
        result["rate_hz"] = (len(rows) - 1) / span if span > 0 else None
        result["start_s"], result["end_s"] = rows[0][0], rows[-1][0]
    peaks = {}
    if rows:
        for side, col in (("lh", 1), ("rh", 2)):
            v, t = peak_of(rows, col)
            peaks[side] = {"torque_nm": v, "time_s": t,
                           "after_release_s": (t - release) if release is not None else None}
    result["peaks"] = peaks
    return result


def peak_table_text(result: dict) -> str:
    lines = [f"{'wheel':<6} {'peak torque N m':>16} {'at t s':>9} {'after release s':>16}"]
    for side, label in (("lh", "LH"), ("rh", "RH")):
        pk = result["peaks"].get(side)
        if pk is None:
            lines.append(f"{label:<6} {'-':>16}")
            continue
        ar = pk["after_release_s"]
        lines.append(f"{label:<6} {pk['torque_nm']:>16.1f} {pk['time_s']:>9.4f} "
                     f"{(f'{ar:.4f}' if ar is not None else '-'):>16}")
    rate = result.get("rate_hz")
    lines.append(f"{result['samples']} samples" + (f" at {rate:.0f} Hz" if rate else "")
                 + (f", pedal released at t = {result['release_time_s']:.4f} s" if result["release_time_s"] is not None
                    else ", no pedal release seen"))
    return "\n".join(lines)


def write_csvs(rec: Recording, out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    p1, p2 = out / "wheel_torque.csv", out / "inputs.csv"
    with open(p1, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time_s", "lh_nm", "rh_nm"])
        for t, lh, rh in rec.rows():
            w.writerow([f"{t:.6f}", f"{lh:.6g}", f"{rh:.6g}"])
    with open(p2, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time_s", "clutch_pedal", "throttle"])
        for t, p, th in rec.input_rows():
            w.writerow([f"{t:.6f}", f"{p:.9g}", f"{th:.9g}"])
    return [p1, p2]


def read_inputs_csv(path: str | Path):
    """inputs.csv -> sim_core.InputHistory (for a batch replay of what was recorded)."""
    import numpy as np

    from sim_core import InputHistory

    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    if data.size == 0:
        return InputHistory(np.empty(0), np.empty(0), np.empty(0))
    return InputHistory(data[:, 0], data[:, 1], data[:, 2])


def _ros_listen(args: argparse.Namespace) -> int:
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import WrenchStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64

    stop = _stop_on_signals()
    ros = _Ros("driveline_rig_listen")
    rec = Recording()
    state = {"pedal": 1.0, "throttle": 0.0, "released_at": None}
    clock = ros.node.get_clock()

    def now_s() -> float:
        return clock.now().nanoseconds * 1e-9

    def on_torque(side: int):
        gaps = rec.torque_gaps[side]

        def cb(m: WrenchStamped, info: dict) -> None:
            ns = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
            gaps.see(info.get("publication_sequence_number", 0), ns * 1e-9, count_first=False)
            slot = rec.torque.setdefault(ns, [None, None])
            slot[side] = m.wrench.torque.y
        return cb

    def on_input(name: str):
        gaps = rec.input_gaps[name]

        def cb(m: Float64, info: dict) -> None:
            v = m.data
            if not (math.isfinite(v) and 0.0 <= v <= 1.0):
                return  # the node rejects it too
            # the middleware's reception time, as the node stamps its inputs: the callback
            # runs late when this process is behind (measured: up to 0.13 s, issue 20 item 4)
            t = info.get("received_timestamp", 0) * 1e-9 or now_s()
            gaps.see(info.get("publication_sequence_number", 0), t, count_first=True)
            prev_pedal = state["pedal"]
            state[name] = v
            rec.inputs.append((t, name, v))
            if name == "pedal" and prev_pedal >= 0.5 > v and rec.release_clock_s is None:
                rec.release_clock_s = t
                state["released_at"] = time.monotonic()
        return cb

    node_fq = _node_fq(args.namespace)

    def on_diag(m: DiagnosticArray) -> None:
        for s in m.status:  # /diagnostics carries every node's statuses: take this node's
            if s.name == f"{node_fq}: pacing":
                for kv in s.values:
                    if kv.key == "sim_epoch_s" and kv.value not in ("", "nan"):
                        rec.epoch_s = float(kv.value)
                if rec.release_clock_s is not None and rec.release_clock_s < (rec.epoch_s or 0.0) - EPOCH_TOL_S:
                    rec.release_clock_s = state["released_at"] = None  # a run before the node's reset

    ns = args.namespace
    n = ros.node
    # Best effort (matches reliable and best-effort publishers) with room for a second or
    # two of backlog, and taken by the loop below rather than run by the executor (one
    # executor wake-up per message, 2000 a second): with the sensor-data depth of 5 and the
    # executor a busy listener received 470-800 of the node's ~990 wheel torques a second
    # (issue 20 item 4).
    from .worker import TakenByTick  # a callback group the executor never waits on

    taken = TakenByTick()
    torque_qos = QoSProfile(depth=2000, reliability=ReliabilityPolicy.BEST_EFFORT)
    input_qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.BEST_EFFORT)
    subs = []
    for msg_type, topic, handle, qos in (
            (WrenchStamped, "wheel_torque/left", on_torque(0), torque_qos),
            (WrenchStamped, "wheel_torque/right", on_torque(1), torque_qos),
            (Float64, "clutch_pedal", on_input("pedal"), input_qos),
            (Float64, "throttle", on_input("throttle"), input_qos)):
        subs.append((n.create_subscription(msg_type, _topic(ns, topic), handle, qos, callback_group=taken), handle))
    n.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
    print(f"listen: recording {_topic(ns, 'wheel_torque/left')} and .../right "
          f"(stops {args.after_release:g} s after the pedal release, at most {args.duration:g} s; Ctrl-C stops)",
          file=sys.stderr, flush=True)
    from .single_source import extra_publishers, refusal

    watched = [_topic(ns, t) for t in ("wheel_torque/left", "wheel_torque/right", "clutch_pedal", "throttle")]
    start = time.monotonic()
    next_check = start + 0.5
    try:
        while not stop.is_set():
            now = time.monotonic()
            if now - start >= args.duration:
                break
            if rec.torque and now >= next_check:  # the node is up and discovered: is it alone?
                problems = extra_publishers(n, watched)
                if problems:
                    raise CommandError(refusal(problems))
                next_check = now + 0.5
            rel = state["released_at"]
            if args.after_release > 0 and rel is not None and now - rel >= args.after_release:
                break
            if not rec.torque and now - start > args.wait:
                from .managed import not_active_hint, spin_wait

                hint = not_active_hint(n, ns, spin_wait(ros.executor))  # a managed node, not active
                raise CommandError(f"no wheel torque received on {_topic(ns, 'wheel_torque/left')} within "
                                   f"{args.wait:g} s:" + (hint or " is driveline_node running with the same "
                                                                  "ROS_DOMAIN_ID?"))
            ros.executor.spin_once(timeout_sec=0.005)  # diagnostics, graph
            for sub, handle in subs:
                _take_all(sub, handle)
        # the epoch comes with diagnostics (~1 Hz): wait a little if it has not come yet
        t_end = time.monotonic() + 2.5
        while rec.epoch_s is None and time.monotonic() < t_end and not stop.is_set():
            ros.executor.spin_once(timeout_sec=0.05)
    finally:
        ros.close()
    interrupted = stop.is_set()
    if rec.epoch_s is None:
        print("listen: warning: no diagnostics from the node, times are clock times, not simulated times",
              file=sys.stderr)
    elif rec.before_epoch():
        print(f"listen: {rec.before_epoch()} samples from before the node's simulated time 0 (a run before its "
              "~/reset) left out", file=sys.stderr)
    lost = rec.lost()
    if lost["inputs"]:
        print(f"listen: warning: {lost['inputs']} input samples published were not received (the publisher "
              "started before this listener's subscription matched it, or they were dropped): inputs.csv is "
              "incomplete and a replay of it is not the live run", file=sys.stderr)
    if lost["torque"]:
        print(f"listen: warning: {lost['torque']} wheel-torque messages were not received (this listener fell "
              "behind): the peak may be missed", file=sys.stderr)
    result = summarise(rec)
    result["interrupted"] = interrupted
    if args.out:
        result["files"] = [str(p) for p in write_csvs(rec, Path(args.out))]
    if args.json:
        print(json.dumps(to_jsonable(result), indent=2))
    else:
        print(peak_table_text(result))
        for f in result.get("files", []):
            print(f"wrote {f}")
    return 0 if result["samples"] else 1


def main(argv: list[str] | None = None) -> int:
    """``python -m ros_driveline.rig snap-start|listen ...``: the same as ``driveline rig ...``."""
    parser = argparse.ArgumentParser(prog="driveline")
    register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["rig"] + list(sys.argv[1:] if argv is None else argv))
    try:
        return int(args.func(args) or 0)
    except CommandError as exc:
        print(f"driveline rig: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
