"""``driveline_node``: sim_core live as a ROS 2 node (rclpy).

Subscribes ``clutch_pedal`` and ``throttle`` (std_msgs/Float64, 0..1), advances the
driveline simulation by exactly the clock time elapsed at every tick (or, in
``lockstep`` pacing, only up to the newest input's stamp), and publishes
``wheel_torque/left|right`` (geometry_msgs/WrenchStamped, every tick), ``joint_states``
(sensor_msgs/JointState, at its own lower rate) and ``/diagnostics``
(diagnostic_msgs/DiagnosticArray, ~1 Hz).
See docs/ros.md.

Time base: simulated time 0 is the clock instant ``sim_epoch_s`` (the first tick in
realtime pacing, the first input in lockstep); every output is stamped
``sim_epoch_s + simulated time`` (the instant the sample describes), and the epoch is
reported in diagnostics so a client can put recorded inputs on the simulated time axis.
"""
from __future__ import annotations

import ctypes
import math
import os
import sys
import threading
import time
from typing import Any

import rclpy
from rclpy.callback_groups import CallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import (InvalidParameterTypeException, InvalidParameterValueException,
                              ParameterException)
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data)
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult

from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from . import diagnostics as D
from .inputs import InputChannel, InputQueue, Throttle
from .pacing import TickStats
from .startup import params_file_error, unknown_parameters
from .ticktrace import from_env as _trace_from_env
from .gcctl import GcControl
from .wire import WrenchStampedWire, float64_data

PACING_MODES = ("realtime", "lockstep")
INPUT_SOURCES = ("ros", "can")
FRAME_LEFT, FRAME_RIGHT = "wheel_front_left", "wheel_front_right"
DIAG_PERIOD_S = 1.0
DISCOVERY_S = 3.0  # look for a duplicate until this long after creation (usually seen in < 1 s; 1.5 s once missed it)
WARN_PERIOD_S = 1.0
REFUSAL_SETTLE_S = 0.5  # after a first duplicate is seen, look this much longer for the others
SWITCH_INTERVAL_S = 0.02  # sys.setswitchinterval: see main()
EXECUTOR_PERIOD_S = 0.05  # the pacing thread serves the executor (services) this often, between ticks
EXECUTOR_MIN_SLACK_S = 0.0005  # ... when at least this much time is left before the next tick

DIAG_TOPIC = "/diagnostics"  # absolute: the aggregator and rqt_robot_monitor read /diagnostics
# Input QoS: best effort matches both reliable and best-effort publishers. The tick takes
# the samples itself once per period, so the queue need only hold one period's worth
# of a fast publisher (10 kHz); under a flood the middleware keeps the newest INPUT_DEPTH
# and the tick's work stays bounded.
INPUT_DEPTH = 20
INPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=INPUT_DEPTH,
                       reliability=ReliabilityPolicy.BEST_EFFORT,
                       durability=DurabilityPolicy.VOLATILE)
OUTPUT_QOS = qos_profile_sensor_data  # best effort, keep last 5, volatile
DIAG_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)

HELP = """usage: driveline_node [-h] [--ros-args ...]

The driveline simulation as a ROS 2 node (package ros_driveline). Parameters
(set with --ros-args -p name:=value or --params-file FILE):
{params}
Topics (relative; a namespace or remap applies): in clutch_pedal, throttle
(std_msgs/Float64); out wheel_torque/left, wheel_torque/right (WrenchStamped, every
tick), joint_states (JointState at joint_states_rate_hz; effort = net torque J*alpha of
each inertia), /diagnostics (DiagnosticArray, ~1 Hz). Service ~/reset (std_srvs/Trigger)
leaves the error state after a divergence. See docs/ros.md.
"""


def _range(lo: float, hi: float) -> list[FloatingPointRange]:
    return [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]


# name -> (default, description, floating range or None, read_only, constraints)
# initial_engine_speed_rpm's default is the vehicle's idle speed (filled in at start-up).
PARAMETERS: dict[str, tuple[Any, str, tuple[float, float] | None, bool, str]] = {
    "vehicle_params_file": ("", "vehicle parameter file (YAML/TOML); '' = built-in reference vehicle",
                            None, True, "path to a readable file or ''"),
    "initial_engine_speed_rpm": (None, "engine speed at start and after ~/reset, r/min "
                                 "(default: engine.idle_speed_rpm of the vehicle file)",
                                 (0.0, 10000.0), True, ""),
    "launch_speed_rpm": (2400.0, "engine-management launch limiter set-point, r/min; 0 = off "
                         "(rev limit only)", (0.0, 10000.0), True, "0 or the limiter speed"),
    "publish_rate_hz": (1000.0, "tick and output rate, Hz (each tick advances the simulation "
                        "by the elapsed clock time)", (1.0, 5000.0), True, ""),
    "joint_states_rate_hz": (100.0, "joint_states rate, Hz (a state/visualisation topic; at most "
                             "the tick rate); 0 = off", (0.0, 5000.0), False, ""),
    "pacing": ("realtime", "realtime: advance by the elapsed clock (wall, or /clock with "
               "use_sim_time); lockstep: advance only to the newest input's receive stamp",
               None, True, "one of: realtime, lockstep"),
    "input_timeout_s": (0.1, "an input older than this is reported stale in diagnostics, s",
                        (0.001, 3600.0), False, ""),
    "realtime_priority": (50, "SCHED_FIFO priority 1..99 of the wall-clock pacing thread; the main "
                           "thread runs at P-1 and the DDS receive threads at P-2 (needs "
                           "CAP_SYS_NICE or an rtprio limit; falls back to normal scheduling with a "
                           "warning); 0 = normal scheduling", None, True, "0..99"),
    "input_source": ("ros", "where driver inputs come from: ros (topics) or can (can_bridge)",
                     None, True, "one of: ros, can"),
    "can_interface": ("virtual", "python-can interface for input_source=can", None, True, ""),
    "can_channel": ("vcan0", "python-can channel for input_source=can", None, True, ""),
    "can_dbc": ("", "DBC file for input_source=can; '' = the packaged DBC", None, True, ""),
}


def stamp_msg(t_s: float) -> TimeMsg:
    ns = int(round(t_s * 1e9))
    return TimeMsg(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _set_stamp(stamp: TimeMsg, t_s: float) -> None:
    """stamp_msg into an existing message (no allocation per tick)."""
    ns = int(round(t_s * 1e9))
    stamp.sec, stamp.nanosec = divmod(ns, 1_000_000_000)


class TakenByTick(CallbackGroup):
    """Callback group the executor never waits on: the tick takes these messages itself.

    Without it every input sample wakes the executor thread, which then contends with
    the pacing thread for the GIL; under a 10 kHz flood that alone starved the ticks.
    """

    def can_execute(self, entity) -> bool:
        return False

    def beginning_execution(self, entity) -> bool:
        return False

    def ending_execution(self, entity) -> None:
        pass


class StartupRefused(RuntimeError):
    """The node must not run (e.g. another node of the same name is already running)."""


def _fine_timer_slack() -> None:
    """Ask Linux for 1 us timer slack on this thread (default 50 us) for punctual wake-ups."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(29, 1000, 0, 0, 0)  # PR_SET_TIMERSLACK, ns
    except (OSError, AttributeError):
        pass


class DrivelineNode(Node):
    """The live driveline simulation.

    Threads: with the wall clock, a pacing thread does all the work (ticks, inputs,
    outputs, diagnostics, and between ticks the executor: parameter and ~/reset requests,
    see serve_executor_here); the main thread only waits for the shutdown. With
    use_sim_time, timers in the executor (spun by the main thread) do it all.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("driveline_node", **kwargs)
        self._t_created = time.monotonic()
        self.config_errors: list[str] = []
        self.error: str | None = None  # error state (config, CAN, divergence); None = running
        self.sim = None
        self.bridge = None
        self._warn = Throttle(WARN_PERIOD_S)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._lock = threading.RLock()  # the simulation, the input queue and the statistics
        self._stop = threading.Event()
        self.use_sim_time = bool(self.get_parameter("use_sim_time").value)

        self._declare_parameters()
        self.period_s = 1.0 / self.p["publish_rate_hz"]
        self.stats = TickStats(self.period_s)
        self._trace = _trace_from_env(self.period_s)  # DRIVELINE_TICK_TRACE=FILE (ticktrace.py)
        self._executor = None  # set by serve_executor_here: the pacing thread serves it
        self.gcctl = GcControl()
        self.helper_sched: dict[str, str] = {}  # thread -> scheduling applied (see _helper_threads_rt)
        self.inputs = {"clutch_pedal": InputChannel("clutch_pedal"), "throttle": InputChannel("throttle")}
        self.queue = InputQueue()
        self.coalesced = dict.fromkeys(self.inputs, 0)  # good samples superseded within one tick
        self._next_joints_s = 0.0  # simulated time of the next joint_states message
        self.duplicate: str | None = None  # another publisher on our outputs (see _check_duplicates)
        self.epoch_s: float | None = None
        self.last_clock_s: float | None = None
        self.clock_jumps_back = 0
        self.tick_clock_s: float | None = None  # node-clock time of the last tick
        self.published = 0
        self._w_published = 0
        self.divergences = 0
        self.bridge_errors = 0
        self.reordered_inputs = 0
        self.out = None
        self._rec_prev = None  # see _tick

        self._build_simulator()
        self._make_io()
        self._refuse_duplicate_name()
        if self.p["input_source"] == "can" and not self.config_errors:
            self._open_can()
        if self.config_errors and self.error is None:
            self.error = "configuration error: " + "; ".join(self.config_errors)
        if self.error:
            self.get_logger().error(self.error + " (staying alive in the error state; see diagnostics)")

        self.add_on_set_parameters_callback(self._on_set_parameters)
        # Ticks: with the wall clock, a dedicated pacing thread sleeps to absolute
        # deadlines (an rclpy timer in the executor costs more CPU than the physics and
        # skips late ticks); with use_sim_time, a timer on the node clock follows /clock.
        # Either way each tick advances by the clock time elapsed (see _tick).
        self.timer = None
        self._thread = None
        if self.use_sim_time:
            self.timer = self.create_timer(self.period_s, self._tick_guarded)
        else:
            self._thread = threading.Thread(target=self._pace_loop, name="driveline-pacing", daemon=True)
        # Diagnostics on the steady clock, so they keep coming without /clock. With the pacing
        # thread they are built there, between ticks: Python in the executor thread would
        # hold the GIL the ticks need (and, preempted, keep a real-time thread waiting).
        self.diag_timer = None
        if self._thread is None:
            self.diag_timer = self.create_timer(DIAG_PERIOD_S, self._publish_diagnostics, clock=self._steady)
        settings = (f"pacing={self.p['pacing']} rate={self.p['publish_rate_hz']:g} Hz "
                    f"joint_states={self.p['joint_states_rate_hz']:g} Hz "
                    f"input_source={self.p['input_source']} launch_speed={self.p['launch_speed_rpm']:g} r/min "
                    f"initial_engine_speed={self.p['initial_engine_speed_rpm']:g} r/min "
                    f"use_sim_time={self.use_sim_time}")
        if self.error:  # never a "ready" line after a rejected setting
            self.get_logger().error(f"driveline_node NOT running (error state, diagnostics ERROR): {settings}")
        else:
            self.get_logger().info(f"driveline_node ready: {settings}")
        # start-up is done: freeze its heap, and with the pacing thread collect only between
        # ticks (gcctl.py: a full collection of this heap takes ~30 ms, in whichever thread)
        self.gcctl.start(controlled=self._thread is not None)
        if self._thread is not None:
            self._helper_threads_rt()
            self._thread.start()

    # -- parameters --------------------------------------------------------------------
    def _declare_parameters(self) -> None:
        self.p: dict[str, Any] = {}
        for name, (default, desc, rng, ro, constraints) in PARAMETERS.items():
            if name == "initial_engine_speed_rpm":
                default = self._idle_speed_default()
            d = ParameterDescriptor(name=name, description=desc, read_only=ro,
                                    additional_constraints=constraints)
            if rng is not None:
                d.floating_point_range = _range(*rng)
            if name == "realtime_priority":
                d.integer_range = [IntegerRange(from_value=0, to_value=99, step=1)]
            try:
                value = self.declare_parameter(name, default, d).value
            except (InvalidParameterValueException, InvalidParameterTypeException, ParameterException) as exc:
                value = self._declare_coerced(name, default, d, exc)
            self.p[name] = value
        unknown = unknown_parameters(self._parameter_overrides, PARAMETERS)
        if unknown:
            self.get_logger().warning(
                f"ignoring unknown parameter(s) {', '.join(unknown)} (not parameters of driveline_node; "
                f"known: {', '.join(PARAMETERS)}; see driveline_node --help)")
        if self.p["pacing"] not in PACING_MODES:
            self.config_errors.append(f"parameter pacing must be one of {PACING_MODES}, got {self.p['pacing']!r}")
        if self.p["input_source"] not in INPUT_SOURCES:
            self.config_errors.append(
                f"parameter input_source must be one of {INPUT_SOURCES}, got {self.p['input_source']!r}")

    def _declare_coerced(self, name: str, default: Any, d: ParameterDescriptor, exc: Exception) -> Any:
        """An integer given for a double (``:=500``) is taken as that double, and said so;
        anything else rejected is a configuration error (the node does not tick)."""
        ov = self._parameter_overrides.get(name)
        if (isinstance(default, float) and ov is not None and ov.type_ == Parameter.Type.INTEGER):
            try:
                value = self.declare_parameter(name, float(ov.value), d, ignore_override=True).value
            except (InvalidParameterValueException, ParameterException) as exc2:
                exc = exc2
            else:
                self.get_logger().warning(f"parameter {name} given as the integer {ov.value}; using {value!r}")
                return value
        self.config_errors.append(f"parameter {name}: {exc}")
        return self.declare_parameter(name, default, d, ignore_override=True).value

    def _idle_speed_default(self) -> float:
        """engine.idle_speed_rpm of the vehicle file named by the override (or built-in)."""
        from sim_core import load_params

        path = ""
        ov = self._parameter_overrides.get("vehicle_params_file")
        if ov is not None and isinstance(ov.value, str):
            path = ov.value
        try:
            return float(load_params(path or None).engine.idle_speed_rpm)
        except Exception:  # reported properly when the simulator is built
            return 800.0

    def _on_set_parameters(self, params) -> SetParametersResult:
        for prm in params:
            if prm.name == "use_sim_time" and bool(prm.value) != self.use_sim_time:
                # runs before rclpy's own time-source callback, so a refusal changes nothing
                return SetParametersResult(successful=False, reason=(
                    "use_sim_time is fixed at start: the wall clock is paced by a thread and /clock by a "
                    "timer, and switching would jump simulated time; restart the node with "
                    f"-p use_sim_time:={str(not self.use_sim_time).lower()}"))
        for prm in params:
            if prm.name == "input_timeout_s":
                self.p["input_timeout_s"] = float(prm.value)
            elif prm.name == "joint_states_rate_hz":
                self.p["joint_states_rate_hz"] = float(prm.value)
                self._next_joints_s = 0.0
        return SetParametersResult(successful=True)

    # -- set-up --------------------------------------------------------------------------
    def _build_simulator(self) -> None:
        from sim_core import InitialCondition, ParameterError, Simulator, load_params

        if self.config_errors:
            return
        try:
            params = load_params(self.p["vehicle_params_file"] or None)
        except (ParameterError, OSError, ValueError) as exc:
            self.config_errors.append(f"vehicle_params_file: {exc}")
            return
        launch = self.p["launch_speed_rpm"]
        try:
            self.sim = Simulator(params, InitialCondition(engine_speed_rpm=self.p["initial_engine_speed_rpm"]),
                                 governor_speed_rpm=launch if launch > 0 else None)
        except (ValueError, ParameterError) as exc:
            self.config_errors.append(f"simulator: {exc}")
            return
        self.out = self.sim.output()

    def _make_io(self) -> None:
        from sim_core import INERTIAS

        self.pub_left = self.create_publisher(WrenchStamped, "wheel_torque/left", OUTPUT_QOS)
        self.pub_right = self.create_publisher(WrenchStamped, "wheel_torque/right", OUTPUT_QOS)
        self.pub_joints = self.create_publisher(JointState, "joint_states", OUTPUT_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, DIAG_TOPIC, DIAG_QOS)
        self._input_subs = []
        if self.p["input_source"] == "ros":  # with input_source=can the topics are not read
            group = TakenByTick()  # the executor never runs these callbacks: _drain_inputs takes
            self._input_subs = [(name, self.create_subscription(Float64, name, lambda m: None, INPUT_QOS,
                                                                callback_group=group))
                                for name in self.inputs]
        self.srv_reset = self.create_service(Trigger, "~/reset", self._on_reset)
        self._wire_left = WrenchStampedWire(FRAME_LEFT)  # serialised by hand: half the publish cost
        self._wire_right = WrenchStampedWire(FRAME_RIGHT)
        self._msg_joints = JointState()
        self._msg_joints.name = list(INERTIAS)
        self._output_topics = [self.resolve_topic_name(p.topic_name)
                               for p in (self.pub_left, self.pub_right, self.pub_joints)]

    def _open_can(self) -> None:
        try:
            from can_bridge.bridge import CanBridge
        except Exception as exc:  # the CAN helper's module is missing or broken
            self.error = f"input_source=can but can_bridge.bridge is unavailable: {exc!r}"
            return
        try:
            self.bridge = CanBridge(self.p["can_interface"], self.p["can_channel"],
                                    dbc=self.p["can_dbc"] or None,
                                    input_timeout_s=self.p["input_timeout_s"],
                                    params=self.sim.params if self.sim is not None else None)  # Fz from this vehicle
        except Exception as exc:
            self.error = (f"cannot open CAN {self.p['can_interface']}:{self.p['can_channel']}: {exc!r}")
            self.bridge = None

    # -- clocks ----------------------------------------------------------------------------
    def now_s(self) -> float:
        if not self.use_sim_time:  # the node clock is the system clock: skip rclpy's Time objects
            return time.time_ns() * 1e-9
        return self.get_clock().now().nanoseconds * 1e-9

    # -- inputs ----------------------------------------------------------------------------
    # The tick takes the pending samples itself (_drain_inputs; the executor never wakes
    # for them), stamped with the middleware's reception time (system clock) - or, with
    # use_sim_time, the node clock when taken. Every sample is validated and counted;
    # per tick only the newest good one of each input is applied (at its stamp): a
    # faster publisher is coalesced, the superseded samples counted as `coalesced`.
    def _input_stamp(self, info: dict | None, now: float) -> float:
        if info is not None and not self.use_sim_time:
            rt = info.get("received_timestamp", 0) * 1e-9
            if 0.0 < now - rt < 5.0:
                return rt
        return now

    def _drain_inputs(self, now: float) -> None:
        newest = []
        for name, sub in self._input_subs:
            good = None
            for _ in range(2 * INPUT_DEPTH):  # bounded: a publisher may refill while we take
                try:
                    with sub.handle:
                        taken = sub.handle.take_message(sub.msg_type, True)  # raw: see wire.py
                except Exception:  # destroyed at shutdown
                    return
                if taken is None:
                    break
                data, info = taken
                try:
                    value = float64_data(data)
                except ValueError:
                    value = None  # rejected as wrong_type
                stamp = self._input_stamp(info, now)
                if self._accept_input(name, value, stamp):
                    if good is not None:
                        self.coalesced[name] += 1
                    good = stamp
            if good is not None:
                newest.append((good, name))
        for stamp, name in sorted(newest):
            self._queue_input(name, stamp)

    def _accept_input(self, name: str, value: object, stamp: float) -> bool:
        """Validate one sample into its channel; True if it is the channel's new good value."""
        ch = self.inputs[name]
        if ch.stamp_s is not None and stamp < ch.stamp_s:
            # older than a sample already applied: applying it now would put an old
            # value back (e.g. the pedal down again after the release)
            self.reordered_inputs += 1
            return False
        reason = ch.offer(value, stamp)
        if reason is not None:
            kept = "no good value received yet" if ch.value is None else f"keeping the last good value {ch.value!r}"
            self._warn_throttled(f"input:{name}",
                                 f"rejected {name} = {value!r} ({reason}); {kept} "
                                 f"({ch.rejected_total} rejected so far)")
            return False
        return True

    def _queue_input(self, name: str, stamp: float) -> None:
        ch = self.inputs[name]
        if self.p["pacing"] == "lockstep" and self.epoch_s is None and stamp > 0:
            self.epoch_s = stamp
        if name == "clutch_pedal":
            self.queue.push(stamp, clutch_pedal=ch.value)
        else:
            self.queue.push(stamp, throttle=ch.value)

    def _warn_throttled(self, key: str, text: str) -> None:
        if self._warn.ready(key, time.monotonic()):
            n = self._warn.take_suppressed(key)
            self.get_logger().warning(text + (f" [{n} similar suppressed]" if n else ""))

    def _poll_can(self, now: float) -> None:
        try:
            self.bridge.poll()
            pedal, thr = self.bridge.latest_inputs
            age = self.bridge.input_age_s()
        except Exception as exc:
            self.bridge_errors += 1
            self._warn_throttled("can", f"CAN bridge poll failed: {exc!r}")
            return
        stamp = now - age if age is not None else now
        for name, v in (("clutch_pedal", pedal), ("throttle", thr)):
            ch = self.inputs[name]
            if v is None or v == ch.value:
                continue
            if ch.offer(v, stamp) is None:
                if self.p["pacing"] == "lockstep" and self.epoch_s is None:
                    self.epoch_s = stamp
                self.queue.push(stamp, **{name: ch.value})
        if age is not None:  # the bridge's age is authoritative for staleness
            for ch in self.inputs.values():
                if ch.stamp_s is not None:
                    ch.stamp_s = max(ch.stamp_s, now - age)

    # -- the tick ----------------------------------------------------------------------------
    def _helper_threads_rt(self) -> None:
        """With the pacing thread at SCHED_FIFO P: the main thread (this one) at P-1 and
        the middleware's receive threads (Fast DDS ``dds.shm.*`` / ``dds.udp.*``) at P-2.

        The main thread runs a few lines of Python every 5 s (wait_stopped); preempted by
        the machine's other load while it holds the GIL, a thread keeps a tick waiting for
        milliseconds (priority inversion). The receive threads stamp and queue the inputs;
        at normal scheduling a busy machine delays them by a CFS time slice. Both only
        wake for work, so they cost no CPU at a real-time priority; where SCHED_FIFO is
        not permitted nothing changes."""
        prio = int(self.p["realtime_priority"])
        if prio <= 2:
            return
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio - 1))
            self.helper_sched["main_thread"] = f"SCHED_FIFO {prio - 1}"
        except (OSError, AttributeError):
            return  # not permitted: _pace_loop says so for the pacing thread
        try:
            tids = os.listdir("/proc/self/task")
        except OSError:
            return
        n = 0
        for tid in tids:
            try:
                with open(f"/proc/self/task/{tid}/comm") as f:
                    comm = f.read().strip()
                if comm.startswith(("dds.shm.", "dds.udp.")):
                    os.sched_setscheduler(int(tid), os.SCHED_FIFO, os.sched_param(prio - 2))
                    n += 1
            except (OSError, ValueError):
                continue
        self.helper_sched["dds_receive_threads"] = f"{n} at SCHED_FIFO {prio - 2}"

    def _pace_loop(self) -> None:
        """Wall-clock pacing thread: tick at absolute deadlines k * period."""
        period = self.period_s
        prio = int(self.p["realtime_priority"])
        if prio > 0:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))  # this thread only
                self.get_logger().info(f"pacing thread runs SCHED_FIFO priority {prio}")
            except (OSError, AttributeError) as exc:
                self.get_logger().warning(
                    f"realtime_priority {prio} not applied ({getattr(exc, 'strerror', None) or exc}: needs "
                    "CAP_SYS_NICE or an rtprio limit, e.g. `ulimit -r 50`); pacing thread at normal scheduling")
        _fine_timer_slack()
        next_t = time.monotonic() + period
        next_diag = next_t + DIAG_PERIOD_S
        next_exec = next_t
        while not self._stop.is_set():
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            if self._stop.is_set():
                break
            self._tick_guarded()
            if next_t >= next_diag:
                next_diag = max(next_diag, next_t) + DIAG_PERIOD_S
                if self._trace is not None:
                    self._trace._gc_tick.clear()
                    t0 = time.perf_counter_ns()
                    self._publish_diagnostics()
                    self._trace.note("diagnostics", t0, time.perf_counter_ns())
                else:
                    self._publish_diagnostics()
            next_t += period
            behind = time.monotonic() - next_t
            if behind > period:  # missed whole periods: the next tick catches them up
                next_t += period * int(behind / period)
            # the cyclic collector only here, between ticks, when it fits before the next one
            self.gcctl.between_ticks(-behind)
            if self._executor is not None and next_t >= next_exec:
                slack = next_t - time.monotonic()
                if slack >= EXECUTOR_MIN_SLACK_S or next_t >= next_exec + 1.0:  # at least 1/s even when busy
                    next_exec = next_t + EXECUTOR_PERIOD_S
                    self._serve_executor()

    def serve_executor_here(self, executor) -> bool:
        """With the wall clock: let the pacing thread serve ``executor`` (parameter and
        ~/reset requests) between ticks, so that no other thread of the node runs Python.

        The executor's own Python per wake-up (its wait set, ~0.3 ms here) ran in the
        main thread once a second; whenever the tick let the GIL go (a socket call of the
        CAN bridge, a publish), that thread took it and the tick waited for it (seen as
        overruns with a voluntary context switch). Returns False without the pacing
        thread (use_sim_time: the executor runs the ticks; the caller spins it)."""
        if self._thread is None:
            return False
        self._executor = executor
        return True

    def _serve_executor(self) -> None:
        try:
            if not rclpy.ok():
                self._stop.set()
                return
            self._executor.spin_once(timeout_sec=0.0)
        except ExternalShutdownException:
            self._stop.set()
        except Exception as exc:  # a failing callback must not stop the ticks
            if not rclpy.ok():  # shut down between ok() and the wait ("context is not valid")
                self._stop.set()
                return
            self._warn_throttled("executor", f"executor failed: {exc!r}")

    def wait_stopped(self) -> None:
        """The main thread with the pacing thread serving the executor: sleep (no Python)
        until the pacing thread stops (shutdown seen, or a signal raises here)."""
        while not self._stop.wait(5.0):
            if not self._thread.is_alive() or not rclpy.ok():
                self._stop.set()

    def _tick_guarded(self) -> None:
        try:
            with self._lock:
                self._tick()
        except Exception as exc:  # never let the pacing thread or the executor die
            if not rclpy.ok():
                self._stop.set()
                return
            self._warn_throttled("tick", f"tick failed: {exc!r}")

    def _tick(self) -> None:
        tr = self._trace
        if tr is not None:
            tr.reset_marks()
            tr.begin()
        start = time.perf_counter()
        if self.error is not None or self.sim is None:
            if self.bridge is not None and self.out is not None and self.error.startswith("simulation"):
                self._can_report_divergence()
            return
        now = self.now_s()
        if now <= 0.0:  # use_sim_time and no /clock yet
            return
        if self.bridge is not None:
            self._poll_can(now)
        self._drain_inputs(now)
        if tr is not None:
            tr.mark(1)
        if self.p["pacing"] == "realtime":
            if self.epoch_s is None:
                self.epoch_s = now
            target = now - self.epoch_s
        else:
            newest = self.queue.newest_stamp_s
            if self.epoch_s is None or newest is None:
                self.stats.tick(start, time.perf_counter(), 0.0)
                return
            target = newest - self.epoch_s
        if self.last_clock_s is not None and now < self.last_clock_s:
            self.clock_jumps_back += 1
            self._warn_throttled("clock", f"clock jumped back by {self.last_clock_s - now:.6f} s; "
                                 "holding the simulation until it catches up")
        self.last_clock_s = now
        self.tick_clock_s = now
        t_before = self.sim.time_s
        if self._out_stale:  # the last tick's record: self.out after a divergence, as before
            self._rec_prev = self.sim.copy_record(self._rec_prev)
        try:
            for stamp, pedal, thr in self.queue.pop_until(self.epoch_s + target):
                t_in = stamp - self.epoch_s
                if t_in > self.sim.time_s:
                    self.sim.advance_to(t_in)
                self.sim.set_inputs(clutch_pedal=pedal, throttle=thr)
            if target > self.sim.time_s:
                self.sim.advance_to(target, output=False)  # self.out built when read
                self._out_stale = True
            elif self.p["pacing"] == "lockstep" and self.sim.time_s <= t_before:
                self.stats.tick(start, time.perf_counter(), 0.0)
                return
        except Exception as exc:  # SimulationDiverged, or anything else from the physics
            if self._out_stale:
                self.out = self.sim.output(self._rec_prev)
            self._enter_divergence(exc)
            return
        if tr is not None:
            tr.mark(2)
        self._publish_outputs()
        if tr is not None:
            tr.mark(3)
        if self.bridge is not None:
            try:
                self.bridge.publish(self.out, now)
            except Exception as exc:
                self.bridge_errors += 1
                self._warn_throttled("can-pub", f"CAN bridge publish failed: {exc!r}")
        if tr is not None:
            tr.mark(4)
        end = time.perf_counter()
        self.stats.tick(start, end, self.sim.time_s - t_before)
        if tr is not None:
            tr.end(int(start * 1e9), int(end * 1e9))

    def _can_report_divergence(self) -> None:
        """Keep the CAN outputs coming with the diverged flag set (the bus sees the error)."""
        try:
            self.bridge.diverged = True
            self.bridge.poll()
            self.bridge.publish(self.out, self.now_s())
        except Exception as exc:
            self.bridge_errors += 1
            self._warn_throttled("can-pub", f"CAN bridge publish failed: {exc!r}")

    def _enter_divergence(self, exc: Exception) -> None:
        self.divergences += 1
        self.error = f"simulation diverged: {exc} (call ~/reset to restart)"
        self.get_logger().error(self.error)

    @property
    def out(self):
        """The simulator's output record of the last tick (``Outputs``), built when first
        read: the wheel torques need five of its numbers (``Simulator.hub_values``), the
        whole record only joint_states, the CAN frames and the diagnostics."""
        if self._out_stale:
            self._out = self.sim.output()
            self._out_stale = False
        return self._out

    @out.setter
    def out(self, value) -> None:
        self._out = value
        self._out_stale = False

    def _publish_outputs(self) -> None:
        if self._out_stale:
            time_s, fx_l, fx_r, my_l, my_r = self.sim.hub_values()
        else:
            o = self._out
            time_s, fx_l, fx_r = o.time_s, o.tyre_force_lh_n, o.tyre_force_rh_n
            my_l, my_r = o.driveshaft_torque_lh_nm, o.driveshaft_torque_rh_nm
        t = self.epoch_s + time_s
        self.pub_left.publish(self._wire_left.pack(t, fx_l, my_l))
        self.pub_right.publish(self._wire_right.pack(t, fx_r, my_r))
        rate = self.p["joint_states_rate_hz"]
        if rate > 0 and time_s >= self._next_joints_s:
            o = self.out
            # on the simulated-time grid k / rate, so the messages are evenly spaced
            jp = 1.0 / rate
            self._next_joints_s = (math.floor(o.time_s / jp + 1e-9) + 1) * jp
            j = self._msg_joints
            _set_stamp(j.header.stamp, t)
            j.position = o.angle_rad
            j.velocity = o.speed_rad_s
            j.effort = o.net_torque_nm  # net torque J * alpha on each inertia (docs/ros.md)
            self.pub_joints.publish(j)
        self.published += 1
        self._w_published += 1

    # -- reset service ------------------------------------------------------------------
    def _on_reset(self, request, response):
        with self._lock:
            return self._reset(response)

    def _reset(self, response):
        if self.sim is None or self.config_errors or (self.error and not self.error.startswith("simulation")):
            response.success = False
            response.message = f"cannot reset: {self.error}"
            return response
        self.sim.reset()
        self.out = self.sim.output()
        self._next_joints_s = 0.0
        self.queue.items.clear()
        self.epoch_s = None
        self.last_clock_s = None
        self.tick_clock_s = None
        self.error = None
        if self.bridge is not None:
            self.bridge.diverged = False
        response.success = True
        response.message = "simulation reset to the initial condition"
        self.get_logger().info(response.message)
        return response

    # -- another node with our name -----------------------------------------------------------
    def _duplicates(self) -> list[str]:
        """What else runs as this node: nodes of the same name, other publishers on our outputs."""
        me = (self.get_name(), self.get_namespace())
        found = []
        n = sum(1 for x in self.get_node_names_and_namespaces() if x == me)
        if n > 1:
            found.append(f"{n} nodes named {self.get_fully_qualified_name()}")
        for t in self._output_topics:
            c = self.count_publishers(t)
            if c > 1:
                found.append(f"{c} publishers on {t}")
        return found

    @staticmethod
    def _refusal(found: list[str]) -> StartupRefused:
        return StartupRefused(
            f"{'; '.join(found)} in ROS_DOMAIN_ID {os.environ.get('ROS_DOMAIN_ID', '0')}: another "
            "driveline_node (or another source of its topics) is already running; refusing to run a "
            "second one (stop it, or start this one in another namespace: --ros-args -r __ns:=/NS)")

    def _refuse_duplicate_name(self) -> None:
        """Refuse to start next to a running node of the same fully-qualified name, or
        another publisher of our outputs: every client would mix two simulations. The
        graph may take longer than this to show the others: _check_duplicates goes on."""
        # at least a second of looking after the simulator is built: on a fresh machine that
        # build (kernel compile, modes) can outlast the discovery window (seen on a clean clone)
        end = max(self._t_created + DISCOVERY_S, time.monotonic() + 1.0)
        while True:
            found = self._duplicates()
            if found:
                # the graph fills in pieces (a publisher is often seen before its node's
                # name): look a little longer so the refusal names everything there is
                settle = time.monotonic() + REFUSAL_SETTLE_S
                while len(found) < 1 + len(self._output_topics) and time.monotonic() < settle:
                    time.sleep(0.05)
                    found = self._duplicates() or found
                raise self._refusal(found)
            if time.monotonic() >= end:
                return
            time.sleep(0.05)

    def _check_duplicates(self) -> None:
        """1 Hz while running: a newcomer refuses at its start, but one that started at the
        same instant, or a bag player on our topics, is an ERROR on diagnostics."""
        found = self._duplicates()
        was, self.duplicate = self.duplicate, ("; ".join(found) or None)
        if self.duplicate and self.duplicate != was:
            self.get_logger().error(f"{self.duplicate}: another node runs under this name or publishes on this "
                                    "node's output topics; clients now mix two sources")

    # -- diagnostics ------------------------------------------------------------------------
    def diagnostics_values(self) -> list:
        now_steady = time.perf_counter()
        with self._lock:
            w = self.stats.window(now_steady)
        span = w["window_s"]
        out_rate = self._w_published / span if span > 0 else 0.0
        self._w_published = 0
        now = self.now_s()
        fq = self.get_fully_qualified_name()
        sim_t = self.sim.time_s if self.sim is not None else math.nan
        if self.epoch_s is None:
            drift_ms = math.nan
        elif self.p["pacing"] == "realtime" and self.tick_clock_s is not None:
            drift_ms = ((self.tick_clock_s - self.epoch_s) - sim_t) * 1e3
        else:
            drift_ms = ((now - self.epoch_s) - sim_t) * 1e3
        statuses = []

        # pacing
        lvl, msg = D.OK, "running"
        if self.error:
            lvl, msg = D.ERROR, self.error
        elif self.epoch_s is None:
            lvl, msg = D.WARN, ("waiting for the first input (lockstep)" if self.p["pacing"] == "lockstep"
                                else "waiting for the clock")
        elif self.duplicate:
            lvl, msg = D.ERROR, f"duplicate: {self.duplicate}"
        elif w["overruns_window"] > 0:
            lvl, msg = D.WARN, f"{int(w['overruns_window'])} overrun(s) in the last window"
        statuses.append(D.status(f"{fq}: pacing", lvl, msg, {
            "state": "error" if self.error else "running",
            "pacing": self.p["pacing"],
            "use_sim_time": self.use_sim_time,
            "publish_rate_hz": self.p["publish_rate_hz"],
            "achieved_rate_hz": out_rate,
            "tick_rate_hz": w["tick_rate_hz"],
            "jitter_p50_ms": w["jitter_p50_ms"],
            "jitter_p99_ms": w["jitter_p99_ms"],
            "jitter_max_ms": w["jitter_max_ms"],
            "compute_p99_ms": w["compute_p99_ms"],
            "compute_max_ms": w["compute_max_ms"],
            "overruns": self.stats.overruns,
            "overruns_window": int(w["overruns_window"]),
            "late_ticks": self.stats.late_ticks,
            "caught_up_s": self.stats.caught_up_s,
            "ticks": self.stats.ticks,
            "published": self.published,
            "real_time_factor": w["real_time_factor"],
            "sim_time_s": sim_t,
            "clock_time_s": now,
            "sim_epoch_s": self.epoch_s if self.epoch_s is not None else math.nan,
            # realtime: clock time elapsed since the epoch at the last tick minus simulated
            # time (under one 10 us step); lockstep: how far the simulation lags the clock
            "drift_ms": drift_ms,
            "clock_jumps_back": self.clock_jumps_back,
            "duplicate": self.duplicate or "",
            "joint_states_rate_hz": self.p["joint_states_rate_hz"],
            **self.gcctl.status(),
            **{f"sched_{k}": v for k, v in self.helper_sched.items()},
        }))

        # inputs
        timeout = self.p["input_timeout_s"]
        stale = [n for n, ch in self.inputs.items() if ch.stale(now, timeout)]
        rejected = {f"rejected_{n}_{k}": c for n, ch in self.inputs.items() for k, c in ch.rejected.items()}
        total_rej = sum(ch.rejected_total for ch in self.inputs.values())
        lvl, msg = D.OK, "inputs fresh"
        if self.error and self.error.startswith(("configuration", "input_source", "cannot open")):
            lvl, msg = D.ERROR, self.error
        elif stale:
            lvl, msg = D.WARN, "stale: " + ", ".join(stale)
        if lvl == D.OK and total_rej:
            msg = f"inputs fresh; {total_rej} rejected so far"
        vals: dict[str, object] = {"input_source": self.p["input_source"], "input_timeout_s": timeout,
                                   "stale": ",".join(stale), "rejected_total": total_rej}
        for n, ch in self.inputs.items():
            age = ch.age_s(now)
            vals[n] = ch.value if ch.value is not None else math.nan
            vals[f"{n}_age_s"] = age if age is not None else math.nan
            vals[f"{n}_received"] = ch.received
            vals[f"{n}_stale"] = n in stale
            vals[f"{n}_rejected"] = ch.rejected_total
        vals.update(rejected)
        vals["queued"] = len(self.queue)
        vals["reordered_dropped"] = self.reordered_inputs
        for n, c in self.coalesced.items():  # samples superseded by a newer one within a tick
            vals[f"coalesced_{n}"] = c
        vals["coalesced_total"] = sum(self.coalesced.values())
        if self.bridge is not None:
            vals["can_bridge_errors"] = self.bridge_errors
            try:
                for k, v in (self.bridge.status() or {}).items():
                    vals[f"can_{k}"] = v
            except Exception as exc:
                vals["can_status_error"] = repr(exc)
        statuses.append(D.status(f"{fq}: inputs", lvl, msg, vals))

        # simulation
        o = self.out
        lvl, msg = D.OK, "simulating"
        if self.sim is None:
            lvl, msg = D.ERROR, self.error or "no simulator"
        elif self.error and self.error.startswith("simulation"):
            lvl, msg = D.ERROR, self.error
        svals: dict[str, object] = {"diverged": bool(self.sim.diverged) if self.sim else False,
                                    "divergences": self.divergences}
        if o is not None:
            svals.update({
                "engine_speed_rpm": o.engine_speed_rpm,
                "engine_torque_nm": o.engine_torque_nm,
                "throttle_effective": o.throttle_effective,
                "clutch_state": "locked" if o.clutch_stuck else ("open" if o.clamp_load_n <= 0 else "slipping"),
                "clutch_torque_nm": o.clutch_torque_nm,
                "clutch_slip_rad_s": o.clutch_slip_rad_s,
                "clamp_load_n": o.clamp_load_n,
                "wheel_torque_left_nm": o.driveshaft_torque_lh_nm,
                "wheel_torque_right_nm": o.driveshaft_torque_rh_nm,
                "launch_speed_rpm": self.p["launch_speed_rpm"],
            })
            if msg == "simulating":
                msg = f"clutch {svals['clutch_state']}, engine {o.engine_speed_rpm:.0f} r/min"
        statuses.append(D.status(f"{fq}: simulation", lvl, msg, svals))
        return statuses

    def _publish_diagnostics(self) -> None:
        try:
            with self._lock:
                self._check_duplicates()
                statuses = self.diagnostics_values()
            self.pub_diag.publish(D.array(self.get_clock().now().to_msg(), statuses))
        except Exception as exc:  # diagnostics must never take the node down
            self._warn_throttled("diag", f"diagnostics failed: {exc!r}")

    # -- shutdown ------------------------------------------------------------------------------
    def close(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        self.gcctl.stop()
        if self._trace is not None:
            try:
                self._trace.write()
            except OSError as exc:
                self.get_logger().warning(f"tick trace not written: {exc!r}")
        if self.bridge is not None:
            try:
                self.bridge.close()
            except Exception as exc:
                self.get_logger().warning(f"CAN bridge close failed: {exc!r}")
            self.bridge = None


def _first_line(exc: BaseException) -> str:
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    return lines[0] if lines else type(exc).__name__


def _wants_help(argv: list[str]) -> bool:
    head = argv[1:argv.index("--ros-args")] if "--ros-args" in argv else argv[1:]
    return any(a in ("-h", "--help") for a in head)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv if argv is None else argv)
    if _wants_help(argv):
        lines = []
        for name, (default, desc, rng, ro, _c) in PARAMETERS.items():
            d = "idle of the vehicle" if default is None else repr(default)
            r = f" [{rng[0]:g}..{rng[1]:g}]" if rng else ""
            lines.append(f"  {name} (default {d}{r}{', read-only' if ro else ''}): {desc}")
        print(HELP.format(params="\n".join(lines)))
        return 0
    bad = params_file_error(argv)
    if bad:
        print(f"driveline_node: error: {bad}", file=sys.stderr)
        return 2
    # A long switch interval: the pacing thread holds the GIL for a whole tick (< 1 ms) and
    # releases it when it sleeps, so the executor thread never needs a forced switch; a short
    # one (it was 0.5 ms) let the executor's Python take the GIL away in the middle of a tick.
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    try:
        rclpy.init(args=argv)  # installs SIGINT and SIGTERM handlers: both shut down cleanly
    except Exception as exc:  # RCLError: bad --ros-args; its first line says what
        print(f"driveline_node: error: {_first_line(exc)}", file=sys.stderr)
        return 2
    node = None
    code = 0
    try:
        node = DrivelineNode()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        if node.serve_executor_here(executor):
            # the wall clock: the pacing thread serves the executor between ticks, so this
            # thread runs no Python while the node runs (it held the GIL the ticks need)
            node.wait_stopped()
        else:
            # not rclpy.spin: with nothing in the executor waking it regularly, a shutdown
            # wake-up that rclpy missed (1 SIGTERM in ~20 here) left it waiting for ever
            while rclpy.ok():
                executor.spin_once(timeout_sec=1.0)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except StartupRefused as exc:
        print(f"driveline_node: error: {exc}", file=sys.stderr, flush=True)
        code = 1
    except Exception as exc:  # pragma: no cover - last resort, never a bare traceback
        if rclpy.ok():
            print(f"driveline_node: fatal: {exc!r}", file=sys.stderr)
            code = 1
        # else: a signal shut the context down between rclpy.ok() and spin_once (its wait set
        # then fails with "context is not valid"): that is the clean stop that was asked for
    finally:
        if node is not None:
            try:
                node.close()
                s = node.stats
                print(f"driveline_node: shut down after {s.ticks} ticks, simulated "
                      f"{(node.sim.time_s if node.sim else 0.0):.3f} s, {s.overruns} overruns, "
                      f"{s.late_ticks} late ticks", file=sys.stderr, flush=True)
                node.destroy_node()
            except Exception as exc:  # shutting down anyway: report, do not traceback
                print(f"driveline_node: during shutdown: {exc!r}", file=sys.stderr, flush=True)
        try:
            rclpy.try_shutdown()
        except Exception as exc:
            print(f"driveline_node: during shutdown: {exc!r}", file=sys.stderr, flush=True)
    return code


if __name__ == "__main__":
    sys.exit(main())
