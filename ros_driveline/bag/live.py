"""The ROS side of the bags (rclpy): ``bag record`` and ``bag replay --live``.

Only this module imports rclpy. DDS discovery stays on this machine: unless a Fast DDS
profile is configured (FASTRTPS_DEFAULT_PROFILES_FILE), ROS_AUTOMATIC_DISCOVERY_RANGE
defaults to LOCALHOST here before rclpy starts.

Messages are taken raw (CDR bytes, ``raw=True`` subscriptions) and written to the bag
unchanged; rosbags decodes the same bytes (the CDR of rclpy and rosbags match).
"""
from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from . import topics as T
from .compare import Comparison, compare
from .errors import BagError
from .io import BagWriter, Channel, Recording, read_bag, stamp_ns, typestore, zoh_inputs

NODE_NAME = "driveline_node"
# the node must react to each input change within this (DDS + its executor); larger = FAIL
RESPONSE_DELAY_MAX_S = 0.1
RESPONSE_SEARCH_S = 0.2


class LiveError(BagError):
    """No node answering, a ROS problem, or a live run that produced no usable data."""


def _localhost_only() -> None:
    if not os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE"):
        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


def _msg_classes() -> dict[str, Any]:
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    return {T.FLOAT64: Float64, T.WRENCH_STAMPED: WrenchStamped, T.JOINT_STATE: JointState,
            T.DIAGNOSTIC_ARRAY: DiagnosticArray}


class _Ros:
    """One rclpy context + node + executor thread, torn down by close()."""

    def __init__(self, name: str, namespace: str = "") -> None:
        _localhost_only()
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.rclpy = rclpy
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        from rclpy.node import Node

        self.node = Node(name, namespace=namespace.strip("/") or "", context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    def start(self) -> None:
        def spin():
            try:
                while self.ctx.ok() and not self._stop.is_set():
                    self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - context shut down under us
                pass

        self._thread = threading.Thread(target=spin, name="bag-ros", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """The reverse of the set-up, as rclpy's examples: the spinning thread, the executor (its
        wait may hold every entity's handle), the node (and so the DDS participant), the context."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            if self._thread.is_alive():  # never destroy under a spinning thread: wake it the hard way
                self.ctx.try_shutdown()
                self._thread.join(timeout=2.0)
        try:
            self.executor.shutdown(timeout_sec=0.5)
            self.node.destroy_node()
        except Exception:  # noqa: BLE001
            pass
        try:
            self.ctx.try_shutdown()
        except Exception:  # noqa: BLE001
            pass

    def _wait(self, fut, timeout_s: float) -> None:
        if self._thread is None:  # nobody spins: do it here
            self.executor.spin_until_future_complete(fut, timeout_sec=timeout_s)
            return
        end = time.monotonic() + timeout_s
        while not fut.done() and time.monotonic() < end:
            time.sleep(0.002)

    def call_reset(self, timeout_s: float = 3.0, node_name: str = NODE_NAME) -> tuple[bool, str]:
        from std_srvs.srv import Trigger

        cli = self.node.create_client(Trigger, f"{node_name}/reset")
        try:
            if not cli.wait_for_service(timeout_sec=timeout_s):
                return False, f"service {self.node.get_namespace().rstrip('/')}/{node_name}/reset not available"
            fut = cli.call_async(Trigger.Request())
            self._wait(fut, timeout_s)
            if not fut.done():
                return False, "reset service did not answer"
            r = fut.result()
            return bool(r.success), str(r.message)
        finally:
            self.node.destroy_client(cli)

    def get_node_parameters(self, names: list[str], timeout_s: float = 2.0,
                            node_name: str = NODE_NAME) -> dict[str, Any] | None:
        from rcl_interfaces.srv import GetParameters

        cli = self.node.create_client(GetParameters, f"{node_name}/get_parameters")
        try:
            if not cli.wait_for_service(timeout_sec=timeout_s):
                return None
            fut = cli.call_async(GetParameters.Request(names=names))
            self._wait(fut, timeout_s)
            if not fut.done():
                return None
            out = {}
            for n, v in zip(names, fut.result().values):
                # ParameterValue: type 1 bool, 2 int, 3 double, 4 string
                out[n] = {1: v.bool_value, 2: v.integer_value, 3: v.double_value, 4: v.string_value}.get(v.type)
            return out
        finally:
            self.node.destroy_client(cli)


def _output_qos():
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    # best effort accepts the node's sensor-data publishers; a deep queue so a busy
    # Python thread does not lose samples
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=500, reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)


def _reliable_qos(depth: int = 100):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


@dataclass
class _Sink:
    """Collects raw messages per topic: (receive time ns, CDR bytes)."""

    rows: dict[str, list[tuple[int, bytes]]] = field(default_factory=dict)
    on_message: Callable[[str, int, bytes], None] | None = None
    lock: threading.Lock = field(default_factory=threading.Lock)

    def cb(self, name: str):
        def f(data: bytes) -> None:
            t = time.time_ns()
            with self.lock:
                self.rows.setdefault(name, []).append((t, bytes(data)))
                if self.on_message is not None:
                    self.on_message(name, t, bytes(data))
        return f

    def count(self, name: str) -> int:
        with self.lock:
            return len(self.rows.get(name, []))


def _subscribe(ros: _Ros, sink: _Sink, names: list[str]) -> None:
    cls = _msg_classes()
    for name in names:
        typ = T.ALL_TOPICS[name]
        qos = _reliable_qos(10) if name == T.DIAGNOSTICS else _output_qos()
        topic = "/" + name if name == T.DIAGNOSTICS else name  # the node publishes on the absolute /diagnostics
        ros.node.create_subscription(cls[typ], topic, sink.cb(name), qos, raw=True)


def _refuse_mixed_sources(ros: "_Ros", names: list[str]) -> None:
    from ..single_source import extra_publishers, refusal

    problems = extra_publishers(ros.node, names)
    if problems:
        raise LiveError(refusal(problems))


def _wait_for_outputs(sink: _Sink, timeout_s: float, what: str, ros: "_Ros | None" = None,
                      namespace: str = "") -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if sink.count(T.WHEEL_LEFT) > 0:
            return
        time.sleep(0.02)
    if ros is not None:  # a managed node that is not active says so (ros_driveline/managed.py)
        from ..managed import not_active_hint

        hint = not_active_hint(ros.node, namespace, ros._wait)
        if hint:
            raise LiveError(f"no messages on {what} within {timeout_s:g} s:{hint}")
    raise LiveError(f"no messages on {what} within {timeout_s:g} s: is driveline_node running in this "
                    f"ROS_DOMAIN_ID ({os.environ.get('ROS_DOMAIN_ID', '0')}) and namespace, discovery on "
                    f"localhost (ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE')})?")


# -- bag record -----------------------------------------------------------------------------------
@dataclass
class RecordResult:
    path: Path
    counts: dict[str, int]
    duration_s: float
    reset: tuple[bool, str] | None
    node_parameters: dict | None

    def as_dict(self) -> dict:
        return {"path": str(self.path), "counts": self.counts, "duration_s": self.duration_s,
                "reset": self.reset, "node_parameters": self.node_parameters}


def record(out: str | Path, *, duration_s: float | None = None, namespace: str = "", reset: bool = False,
           wait_s: float = 10.0, update: bool = False, stop: threading.Event | None = None,
           on_ready: Callable[[], None] | None = None, inputs: bool = True) -> RecordResult:
    """Subscribe to the node's topics and write every message to a bag (what
    ``ros2 bag record`` of these topics gives, plus the metadata note).

    Log time = receive time (wall clock, ns); outputs keep the node's header stamps.
    Stops after ``duration_s`` (counted from the first output), at ``stop``, or Ctrl-C.
    """
    from sim_core import STEP_S, load_params

    from .simrun import build_metadata, params_source_label

    out = Path(out)
    stop = stop or threading.Event()
    ros = _Ros("driveline_bag_recorder", namespace)
    writer = None
    try:
        sink = _Sink()
        names = [*(T.INPUT_TOPICS if inputs else ()), *T.OUTPUT_TOPICS, T.DIAGNOSTICS]
        _subscribe(ros, sink, names)
        ros.start()
        _wait_for_outputs(sink, wait_s, f"/{T.absolute(T.WHEEL_LEFT, namespace).lstrip('/')}", ros, namespace)
        watched = [n for n in names if n != T.DIAGNOSTICS]
        _refuse_mixed_sources(ros, watched)
        node_params = ros.get_node_parameters(["vehicle_params_file", "initial_engine_speed_rpm",
                                               "launch_speed_rpm", "pacing", "publish_rate_hz"])
        # the node's epoch after a reset is its first tick after the request: take the
        # request time as t = 0 (at most one tick early)
        t_origin = time.time_ns()
        reset_result = ros.call_reset() if reset else None
        if reset and not reset_result[0]:
            raise LiveError(f"--reset: {reset_result[1]}")
        pfile = (node_params or {}).get("vehicle_params_file") or None
        try:
            params = load_params(pfile)
        except Exception:  # noqa: BLE001 - the node's file may live elsewhere
            params = load_params()
        idle = float(params.engine.idle_speed_rpm)
        init_rpm = (node_params or {}).get("initial_engine_speed_rpm") or idle
        launch = (node_params or {}).get("launch_speed_rpm", 2400.0)
        meta = build_metadata(
            source="record", params=params, base_source=params_source_label(params), overrides={},
            scenario=None, initial={"engine_speed_rpm": float(init_rpm), "gear": "first",
                                     "clutch_pedal": 1.0, "throttle": 0.0},
            governor_speed_rpm=float(launch) if launch else None, time_origin_ns=t_origin, step_s=STEP_S,
            extra={"node_parameters": node_params, "reset_at_start": reset_result,
                   "note": "log time = receive time; outputs at the node's header stamps (sim epoch + "
                           "simulated time); replay --check assumes the node was at its initial condition "
                           "at time_origin_ns (use --reset)"})
        writer = BagWriter(out, meta, overwrite=update, topics=names)
        writer.open()
        # drop what arrived before the origin, then stream to the bag
        with sink.lock:
            sink.rows.clear()
            sink.on_message = lambda name, t, data: writer.write_raw(name, t, data)
        if on_ready is not None:
            on_ready()
        t0 = time.monotonic()
        next_check = t0 + 0.5
        try:
            while not stop.is_set():
                now = time.monotonic()
                if duration_s is not None and now - t0 >= duration_s:
                    break
                if now >= next_check:  # a second simulator can appear (or be discovered) later
                    _refuse_mixed_sources(ros, watched)
                    next_check = now + 0.5
                time.sleep(0.02)
        except KeyboardInterrupt:
            pass
        _refuse_mixed_sources(ros, watched)
        with sink.lock:
            sink.on_message = None
            counts = {n: len(sink.rows.get(n, [])) for n in names}
        writer.close()
        writer = None
        return RecordResult(out, counts, time.monotonic() - t0, reset_result, node_params)
    finally:
        if writer is not None:
            writer.abort()
        ros.close()


# -- bag replay --live --------------------------------------------------------------------------
@dataclass
class LiveResult:
    path: Path
    comparison: Comparison
    published: int
    received: dict[str, int]
    window_s: float
    late_publishes: int
    max_publish_lateness_ms: float
    reset: tuple[bool, str] | None
    wall_s: float
    live: Recording = field(repr=False, default=None)
    recorded: Recording = field(repr=False, default=None)
    t0_ns: int = 0
    notes: list[str] = field(default_factory=list)
    response_delays_s: list[float] = field(default_factory=list)

    @property
    def delays_ok(self) -> bool:
        return all(d <= RESPONSE_DELAY_MAX_S for d in self.response_delays_s)

    @property
    def ok(self) -> bool:
        return self.comparison.ok and self.delays_ok

    def as_dict(self) -> dict:
        d = self.comparison.as_dict()
        d.update({"bag": str(self.path), "published": self.published, "received": self.received,
                  "window_s": self.window_s, "late_publishes": self.late_publishes,
                  "max_publish_lateness_ms": self.max_publish_lateness_ms, "reset": self.reset,
                  "wall_s": self.wall_s, "notes": self.notes, "response_delays_s": self.response_delays_s,
                  "response_delay_max_s": RESPONSE_DELAY_MAX_S, "ok": self.ok})
        return d


def node_params_check(ros: "_Ros", rec: Recording) -> tuple[bool | None, str]:
    """Does the running node simulate the bag's parameter set? (None = cannot tell)"""
    from sim_core import load_params

    from .simrun import params_sha256

    want = ((rec.metadata or {}).get("params") or {}).get("sha256")
    if not want:
        return None, "the bag has no metadata note: cannot tell whether the node runs the same parameter set"
    got = ros.get_node_parameters(["vehicle_params_file"])
    if got is None:
        return None, "the node's parameters are not readable: cannot tell whether it runs the bag's parameter set"
    f = got.get("vehicle_params_file") or None
    try:
        sha = params_sha256(load_params(f))
    except Exception as exc:  # noqa: BLE001 - a file only the node can see
        return None, f"cannot load the node's vehicle_params_file {f!r} here ({exc}): parameter set not compared"
    if sha != want:
        return False, (f"the node runs parameter set {sha[:12]} ({f or 'built-in reference vehicle'}), the bag was "
                       f"made with {want[:12]}: start the node with the bag's set (driveline bag params BAG "
                       f"--out FILE; driveline_node --ros-args -p vehicle_params_file:=FILE) or pass --force")
    return True, f"the node runs the bag's parameter set ({sha[:12]})"


def live_replay(bag: str | Path, *, namespace: str = "", reset: bool = True, wait_s: float = 10.0,
                lead_s: float = 0.02, tail_s: float = 0.2, out: str | Path | None = None,
                update: bool = False, force: bool = False) -> LiveResult:
    """Publish the bag's recorded inputs in real time to a running node, record its
    answers and compare them with the recorded outputs (LIVE tolerances).

    The answers are recorded by a child process (``bag record``), so this process
    does nothing but publish on time (one Python thread receiving 3 kHz of outputs
    while publishing 2 kHz of inputs made the publishing late by up to tens of ms).
    Live outputs are put on the recorded time axis by their header stamps: the node
    stamps each output with sim epoch + simulated time on its clock (wall), so
    ``stamp - t0`` (t0 = wall time the first input was published) is the time since the
    manoeuvre started. With ``reset`` the recorder calls the node's ~/reset service
    first so it starts from its initial condition, as the recording did.
    """
    import subprocess
    import sys
    import tempfile

    rec = read_bag(bag, namespace="")
    rec.require([*T.INPUT_TOPICS, *T.OUTPUT_TOPICS])
    origin = rec.origin_ns
    t_in, pedal, thr = zoh_inputs(rec)
    rel_in = (t_in - origin) * 1e-9
    end_rel = (max(int(c.t_ns[-1]) for c in rec.channels.values()) - origin) * 1e-9
    if out is not None and Path(out).exists() and not update:
        from .errors import BagExistsError

        raise BagExistsError(f"{out}: exists already")
    wall0 = time.monotonic()
    tmp = Path(tempfile.mkdtemp(prefix="driveline_live_"))
    live_bag = tmp / "live"
    ready = tmp / "ready"
    record_s = lead_s + end_rel + tail_s + 1.0
    _localhost_only()
    cmd = [sys.executable, "-m", "ros_driveline.bag", "record", str(live_bag), "--namespace", namespace,
           "--wait", str(wait_s), "--duration", str(record_s), "--ready-file", str(ready), "--outputs-only"]
    # the recorder runs this very code (also from a source tree) and yields the CPU to
    # the node and to this publisher (2-core machines)
    src_root = str(Path(__file__).resolve().parents[2])
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(x for x in (src_root, os.environ.get("PYTHONPATH")) if x))
    child = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                             preexec_fn=lambda: os.nice(5))
    ros = None
    notes: list[str] = []
    try:
        ros = _Ros("driveline_bag_player", namespace)
        cls = _msg_classes()
        pubs = {n: ros.node.create_publisher(cls[T.FLOAT64], n, _reliable_qos(100)) for n in T.INPUT_TOPICS}
        end = time.monotonic() + wait_s + 10.0
        while not ready.exists():
            if child.poll() is not None:
                _, err = child.communicate()
                raise LiveError(f"recorder failed: {err.strip().splitlines()[-1] if err.strip() else child.returncode}")
            if time.monotonic() > end:
                raise LiveError("recorder did not get ready")
            time.sleep(0.01)
        while any(p.get_subscription_count() < 1 for p in pubs.values()):
            if time.monotonic() > end:
                raise LiveError("the node does not subscribe to clutch_pedal / throttle in this namespace")
            time.sleep(0.01)
        same, why = node_params_check(ros, rec)
        if same is False and not force:
            raise LiveError(why)
        notes.append(why)
        # reset here, right before the first input, so the node starts from its initial
        # condition as the recording did (the recorder is already listening)
        reset_ns = time.time_ns()
        reset_result = None
        if reset:
            reset_result = ros.call_reset()
            if not reset_result[0]:
                raise LiveError(f"node reset failed: {reset_result[1]} (--no-reset replays from its current state)")
        msg = cls[T.FLOAT64]()
        # t0: wall time of the first input, on the clock the node stamps with
        start_mono = time.monotonic() + lead_s
        t0_ns = time.time_ns() + int(lead_s * 1e9)
        late, max_late = 0, 0.0
        changes = np.flatnonzero((np.diff(pedal, prepend=np.nan) != 0) | (np.diff(thr, prepend=np.nan) != 0))
        change_late = []
        sent_ns = np.zeros(len(rel_in), dtype=np.int64)
        for k in range(len(rel_in)):
            due = start_mono + rel_in[k]
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
                delay = due - time.monotonic()
            lateness = max(0.0, -delay) * 1e3
            max_late = max(max_late, lateness)
            if lateness > 1.0:
                late += 1
            sent_ns[k] = time.time_ns()
            for name, v in ((T.CLUTCH_PEDAL, pedal[k]), (T.THROTTLE, thr[k])):
                msg.data = float(v)
                pubs[name].publish(msg)
            if k in changes:
                change_late.append(lateness)
        try:
            _, err = child.communicate(timeout=record_s + wait_s + 15.0)
        except subprocess.TimeoutExpired:
            child.kill()
            child.communicate()
            raise LiveError("recorder did not finish") from None
        if child.returncode != 0:
            raise LiveError(f"recorder failed: {err.strip().splitlines()[-1] if err.strip() else child.returncode}")
    finally:
        if child.poll() is None:
            child.terminate()
            try:
                child.wait(timeout=5)
            except subprocess.TimeoutExpired:
                child.kill()
        if ros is not None:
            ros.close()
    wall_s = time.monotonic() - wall0

    live = read_bag(live_bag)
    if not live.channels:
        raise LiveError("the node sent no outputs during the live replay")
    epoch_ns = reset_ns if reset else t0_ns
    pos_key = f"{T.JOINT_STATES}.position.J1"
    if reset and pos_key in live.channels:
        # the node's new epoch: its first output after the reset (angles back at 0); what
        # it published before that belongs to the previous run
        pc = live.channels[pos_key]
        jumps = np.flatnonzero(np.diff(pc.values) < -1.0)
        jumps = jumps[pc.t_ns[jumps + 1] <= t0_ns]
        if len(jumps):
            epoch_ns = int(pc.t_ns[jumps[-1] + 1])
    for name, c in list(live.channels.items()):
        keep = c.t_ns >= epoch_ns
        live.channels[name] = Channel(c.t_ns[keep], c.values[keep])
    if change_late:
        notes.append(f"publisher lateness at the {len(change_late)} input changes: max {max(change_late):.2f} ms "
                     f"(the live time axis is re-aligned at each change)")
    # the stamps are on the node's clock: check that it is the wall clock we scheduled on
    first = live.stamps[T.WHEEL_LEFT][0]
    first_recv = live.log_times[T.WHEEL_LEFT][0]
    use_stamps = abs(first - first_recv) < 1e9
    if not use_stamps:
        notes.append("node stamps are not on the wall clock: using receive times instead")
    # Put the live samples on the recorded time axis, inside the recorded window. The
    # inputs are held between samples, so only their changes matter: when the OS ran
    # this publisher late at a change (a loaded 2-core machine: up to ~0.1 s seen), the
    # node answered that much later. The axis is re-aligned at every change by its
    # measured lateness, so the comparison judges the node, not the publisher's luck.
    ch_sched = rel_in[changes]
    ch_delay = (sent_ns[changes] - t0_ns) * 1e-9 - ch_sched
    ch_sent = ch_sched + ch_delay

    def realign(name: str, shifts: np.ndarray | None = None) -> np.ndarray:
        ch = live.channels[name]
        topic = name.rsplit(".", 2)[0]
        t_live = ch.t_ns if use_stamps else live.log_times.get(topic, ch.t_ns)
        rel = (t_live - t0_ns) * 1e-9
        seg = np.searchsorted(ch_sent, rel, side="right") - 1
        rel = rel - np.where(seg >= 0, ch_delay[np.clip(seg, 0, None)], 0.0)
        if shifts is not None:  # the node's own response delay after each change
            seg = np.searchsorted(ch_sched + shifts, rel, side="right") - 1
            rel = rel - np.where(seg >= 0, shifts[np.clip(seg, 0, None)], 0.0)
        return rel

    # Then the node's own response delay at each change (DDS delivery + its executor, a
    # few ms normally, tens of ms when the machine is loaded): the shift that best
    # overlays the live response on the recorded one in the window after the change.
    # It is reported and gated on its own (RESPONSE_DELAY_MAX_S); the traces are then
    # compared after it is taken out.
    shifts = _response_delays(rec, live, realign, ch_sched, float(end_rel), origin)
    live_vals, live_times = {}, {}
    for name, ch in live.channels.items():
        if name not in rec.channels:
            continue
        rel = realign(name, shifts)
        rt = rec.channels[name]
        lo, hi = (rt.t_ns[0] - origin) * 1e-9, (rt.t_ns[-1] - origin) * 1e-9
        sel = (rel >= lo) & (rel <= hi)
        vals = ch.values[sel]
        if ".position." in name and len(vals):
            # angles count from the node's reset, a few ms before the first input: compare
            # the angle turned since then (remove the offset at the first sample)
            vals = vals - (vals[0] - np.interp(rel[sel][0], (rt.t_ns - origin) * 1e-9, rt.values))
        live_vals[name] = vals
        live_times[name] = rel[sel]
    if not live_vals or min(len(v) for v in live_vals.values()) < 10:
        raise LiveError("too few live outputs inside the recorded time window to compare")
    # the verified reference bag sets the allowances, not the node under test
    cmp = compare({k: rec.channels[k] for k in live_vals}, live_vals, "live", replay_times=live_times,
                  origin_ns=origin, trusted="recorded")
    received = {n: live.topics.get(n, ("", 0))[1] for n in (*T.OUTPUT_TOPICS, T.DIAGNOSTICS)}
    res = LiveResult(Path(str(bag)), cmp, len(rel_in) * 2, received, float(end_rel), late, max_late,
                     reset_result, wall_s, live, rec, t0_ns, notes, [float(d) for d in shifts])
    if out is not None:
        _save_live_bag(live_bag, Path(out), rec, t0_ns, (sent_ns, pedal, thr), epoch_ns)
    import shutil

    shutil.rmtree(tmp, ignore_errors=True)
    return res


def _response_delays(rec: Recording, live: Recording, realign, ch_sched: np.ndarray, end_rel: float,
                     origin: int, step_s: float = 0.00025) -> np.ndarray:
    """Per input change: the delay d in [-2 ms, RESPONSE_SEARCH_S] minimising the
    normalised squared difference live(t) - recorded(t - d) over the window after the
    change (hub torque LH and engine speed, each scaled by its recorded range)."""
    names = [n for n in (f"{T.WHEEL_LEFT}.torque.y", f"{T.JOINT_STATES}.velocity.J1")
             if n in live.channels and n in rec.channels]
    grid = np.arange(-0.002, RESPONSE_SEARCH_S + step_s / 2, step_s)
    out = np.zeros(len(ch_sched))
    data = []
    for n in names:
        rt = rec.channels[n]
        tr = (rt.t_ns - origin) * 1e-9
        rng = float(np.ptp(rt.values)) or 1.0
        data.append((tr, rt.values, realign(n), live.channels[n].values, rng))
    for j, tc in enumerate(ch_sched):
        t_end = min(ch_sched[j + 1] if j + 1 < len(ch_sched) else end_rel, tc + 0.5)
        cost = np.zeros(len(grid))
        for tr, yr, tl, yl, rng in data:
            sel = (tl >= tc) & (tl <= t_end)
            if sel.sum() < 5:
                continue
            t, y = tl[sel], yl[sel]
            ref = np.interp(t[None, :] - grid[:, None], tr, yr)
            cost += np.mean((y[None, :] - ref) ** 2, axis=1) / rng**2
        out[j] = grid[int(np.argmin(cost))] if np.any(cost) else 0.0
    return out


def _save_live_bag(src: Path, dst: Path, rec: Recording, t0_ns: int, sent, origin_ns: int) -> None:
    """Keep the live recording, its note saying what it replayed and when t = 0 was.

    Inputs are stored at the times they were published (the recorder's receive times
    can lag by tens of ms on a loaded machine; DDS itself adds ~0.3 ms); outputs as
    the recorder received them, with the node's stamps."""
    import copy

    live = read_bag(src)
    meta = copy.deepcopy(rec.metadata) if rec.metadata else {}
    meta.update({"format": meta.get("format", "ros_driveline.bag/1"), "source": "live-replay",
                 "live_replay_of": str(rec.path), "node_parameters": (live.metadata or {}).get("node_parameters")})
    # t = 0 is the node's epoch after the reset (its first output then), so --check of
    # this bag replays the short idle lead-in too
    meta.setdefault("sim", {})["time_origin_ns"] = int(origin_ns)
    meta["live_replay_t0_ns"] = int(t0_ns)
    from rosbags.rosbag2 import Reader

    sent_ns, pedal, thr = sent
    ts = typestore()
    rows = [(int(t), T.CLUTCH_PEDAL, ts.serialize_cdr(ts.types[T.FLOAT64](data=float(p)), T.FLOAT64))
            for t, p in zip(sent_ns, pedal)]
    rows += [(int(t), T.THROTTLE, ts.serialize_cdr(ts.types[T.FLOAT64](data=float(v)), T.FLOAT64))
             for t, v in zip(sent_ns, thr)]
    with Reader(src) as r:
        for conn, t, raw in r.messages():
            name = T.relative(conn.topic)
            if name in (T.METADATA, *T.INPUT_TOPICS):
                continue
            if name in T.OUTPUT_TOPICS and stamp_ns(ts.deserialize_cdr(raw, conn.msgtype).header.stamp) < origin_ns:
                continue  # published before the node's reset: the previous run
            rows.append((int(t), name, bytes(raw)))
    rows.sort(key=lambda x: x[0])
    with BagWriter(dst, meta, overwrite=True, topics=[*T.INPUT_TOPICS, *T.OUTPUT_TOPICS, T.DIAGNOSTICS]) as w:
        for t, name, raw in rows:
            w.write_raw(name, t, raw)


def live_report(res: LiveResult, verbose: bool = False) -> str:
    from .compare import report_text

    lines = [f"live replay of {res.path} through the running node "
             f"({'reset first' if res.reset else 'no reset'}): published {res.published} input messages "
             f"over {res.window_s:.3f} s, {res.late_publishes} more than 1 ms late (max "
             f"{res.max_publish_lateness_ms:.1f} ms)",
             "received: " + ", ".join(f"{k} {v}" for k, v in res.received.items())]
    lines += [f"note: {n}" for n in res.notes]
    if res.response_delays_s:
        lines.append("node response delay at the input changes: "
                     + ", ".join(f"{d * 1e3:+.2f} ms" for d in res.response_delays_s)
                     + f" (limit {RESPONSE_DELAY_MAX_S * 1e3:.0f} ms: {'ok' if res.delays_ok else 'FAIL'}; "
                       "taken out before the traces are compared)")
    lines.append("tolerances: live (docs/bags.md)\n")
    lines.append(report_text(res.comparison, verbose))
    lines.append(f"\nwall time {res.wall_s:.1f} s")
    lines.append("PASS" if res.ok else "FAIL: " + "; ".join(
        ([f"{len(res.comparison.failed)} channels out of the live tolerance"] if not res.comparison.ok else [])
        + ([f"node response delay above {RESPONSE_DELAY_MAX_S * 1e3:.0f} ms"] if not res.delays_ok else [])))
    return "\n".join(lines)


def live_plot(res: LiveResult, out_dir: str | Path) -> Path:
    """Overlay of live vs recorded hub torques and speeds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    rec, live = res.recorded, res.live
    o = rec.origin_ns
    fig, axes = plt.subplots(2, 1, figsize=(11, 7), sharex=True)
    for ax, names in ((axes[0], [f"{T.WHEEL_LEFT}.torque.y", f"{T.WHEEL_RIGHT}.torque.y"]),
                      (axes[1], [f"{T.JOINT_STATES}.velocity.J1", f"{T.JOINT_STATES}.velocity.J10L"])):
        for n in names:
            if n in rec.channels:
                ax.plot((rec.channels[n].t_ns - o) * 1e-9, rec.channels[n].values, lw=1.6, alpha=0.6,
                        label=f"{n} recorded")
            if n in live.channels:
                ax.plot((live.channels[n].t_ns - res.t0_ns) * 1e-9, live.channels[n].values, lw=0.8, ls="--",
                        label=f"{n} live")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("hub torque, N m")
    axes[1].set_ylabel("speed, rad/s")
    axes[1].set_xlabel("time since the first input, s")
    fig.suptitle(f"{res.path.name}: live node vs recorded ({'PASS' if res.ok else 'FAIL'})")
    fig.tight_layout()
    f = d / f"{res.path.name.removesuffix('.mcap')}_live_overlay.png"
    fig.savefig(f, dpi=110)
    plt.close(fig)
    return f


__all__ = ["LiveError", "record", "live_replay", "live_report", "live_plot", "node_params_check"]
