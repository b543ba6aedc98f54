"""``driveline_node``: sim_core live as a managed (lifecycle) ROS 2 node (rclpy).

Subscribes ``clutch_pedal`` and ``throttle`` (std_msgs/Float64, 0..1), advances the
driveline simulation by exactly the clock time elapsed at every tick (or, in
``lockstep`` pacing, only up to the newest input's stamp), and publishes
``wheel_torque/left|right`` (geometry_msgs/WrenchStamped, every tick), ``joint_states``
(sensor_msgs/JointState, at its own lower rate) and ``/diagnostics`` (1 Hz). See docs/ros.md.

Lifecycle: ``configure`` validates the parameters and builds the simulator and the
topics (a failure stays unconfigured, the reason on /rosout and diagnostics);
``activate`` starts the ticks and the outputs; ``deactivate`` stops them and holds the
state; ``cleanup`` / ``shutdown`` release everything. ``autostart`` (default true) runs
configure and activate at start. A divergence of the simulation takes the error
transition (errorprocessing, then unconfigured).

This module is the wiring: parameters (``parameters``), the simulation and its inputs
(``live_sim``), pacing (``pacing``), scheduling (``scheduling``), diagnostics
(``diagnostics``), one-source checks (``single_source``), wire formats (``wire``).

Threads: one worker thread (the pacing thread) does all the work: the ticks (paced by
the wall clock, or by the /clock messages with ``use_sim_time``), and between ticks the
executor (parameters, ~/reset, lifecycle services), the diagnostics and the garbage
collector; the main thread only waits for the end.
"""
from __future__ import annotations

import math
import os
import sys
import threading
import time
from typing import Any

import rclpy
from rclpy.exceptions import NameValidationException, ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.qos_overriding_options import QoSOverridingOptions
from rclpy.signals import SignalHandlerOptions
from rcl_interfaces.msg import SetParametersResult

from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from sim_core.stoprequest import StopRequest

from . import diagnostics as D
from . import parameters as P
from . import scheduling
from .gcctl import GcControl
from .inputs import NAMES, Throttle
from .live_sim import LiveSimulation
from .single_source import node_duplicates, startup_refusal
from .startup import Signals, params_file_error, unknown_parameters
from .ticktrace import from_env as _trace_from_env
from .wire import WrenchStampedWire, float64_data
from .worker import ClockWaiter, TakenByTick, Worker, take_all

OK = TransitionCallbackReturn.SUCCESS
FAILURE = TransitionCallbackReturn.FAILURE
ERROR = TransitionCallbackReturn.ERROR
FRAME_LEFT, FRAME_RIGHT = "wheel_front_left", "wheel_front_right"
OWN_TOPICS = ("wheel_torque/left", "wheel_torque/right")  # only this node publishes these
DIAG_TOPIC = "/diagnostics"  # absolute: the aggregator and rqt_robot_monitor read /diagnostics
DISCOVERY_S = 3.0  # look for a duplicate until this long after creation (usually seen in < 1 s) ...
DISCOVERY_QUIET_S = 1.5  # ... and past it while the graph still fills in, until quiet this long ...
DISCOVERY_MAX_S = 15.0  # ... but never longer than this after creation (single_source.startup_refusal)
WARN_PERIOD_S = 1.0
SWITCH_INTERVAL_S = 0.02  # sys.setswitchinterval: see main()

# Outputs: reliable (REP-2003: drivers publish reliable; a subscriber that wants sensor-data
# QoS still matches), keep last 10; users override with qos_overrides.<topic>.publisher.*.
def output_qos() -> QoSProfile:
    """A new profile per publisher: rclpy writes the qos_overrides into the one it is given."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
# Inputs: best effort matches reliable and best-effort publishers. The tick takes the samples
# itself once per period; under a flood the middleware keeps the newest INPUT_DEPTH.
INPUT_DEPTH = 20
INPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=INPUT_DEPTH,
                       reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)
# /clock: best effort as rclpy's time source; deep enough for a burst of 50 ms of 1 kHz steps
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50, reliability=ReliabilityPolicy.BEST_EFFORT)
DIAG_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)

HELP = """usage: driveline_node [-h] [--ros-args ...]

The driveline simulation as a managed (lifecycle) ROS 2 node (package ros_driveline).
Parameters (--ros-args -p name:=value or --params-file FILE):
{params}
Topics (relative; a namespace or remap applies): in clutch_pedal, throttle
(std_msgs/Float64); out wheel_torque/left, wheel_torque/right (WrenchStamped, every
tick, reliable), joint_states (JointState at joint_states_rate_hz; effort = net torque
J*alpha of each inertia), /diagnostics (DiagnosticArray, 1 Hz). Services: ~/reset
(std_srvs/Trigger), the lifecycle services (~/change_state, ~/get_state, ...).
See docs/ros.md.
"""


def stamp_msg(t_s: float) -> TimeMsg:
    ns = int(round(t_s * 1e9))
    return TimeMsg(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


class StartupRefused(RuntimeError):
    """The node must not run (another node of the same name is already running)."""


class StartupError(RuntimeError):
    """The node cannot run with the values it was started with (exit status 2, one line)."""


class DrivelineNode(LifecycleNode):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("driveline_node", **kwargs)
        self._t_created = time.monotonic()
        self.use_sim_time = bool(self.get_parameter("use_sim_time").value)
        values, errors, notes = P.declare(self, self._idle_speed_default())
        for note in notes:
            self.get_logger().warning(note)
        self._decl_errors = {e.split(":", 1)[0].split()[-1]: e for e in errors}  # name -> error, until set right
        unknown = unknown_parameters(self._parameter_overrides, P.SPECS)
        if unknown:
            self.get_logger().warning(
                f"ignoring unknown parameter(s) {', '.join(unknown)} (not parameters of driveline_node; "
                f"known: {', '.join(P.SPECS)}; see driveline_node --help)")
        self.start_error = self._start_problems()  # only a restart sets these right: main() exits 2
        self.autostart = bool(values["autostart"])
        self._joint_rate_hz = float(values["joint_states_rate_hz"])
        self._next_joints_s = 0.0  # simulated time of the next joint_states message
        self.cfg: P.NodeConfig | None = None
        self.live: LiveSimulation | None = None
        self.fault: str | None = None  # why the node is not running (configure failure, error transition)
        self.duplicate: str | None = None
        self.divergences = 0
        self._ran = (0, 0.0, 0, 0)  # ticks, simulated s, overruns, late ticks of released runs
        self.published = 0
        self._w_published = 0
        self.sched: dict[str, str] = {}
        self._sched_logged: int | None = None
        self.gcctl = GcControl()
        self._warn = Throttle(WARN_PERIOD_S)
        self._trace = None
        self._failing = False  # on_deactivate answers ERROR: the error transition
        self.worker: Worker | None = None  # the pacing thread (worker.py), made by start()
        # finalized, or asked to stop: the process ends. Set from the signal handler while the
        # main thread waits on it: no lock (a threading.Event can deadlock there: sim_core.stoprequest)
        self._finished = StopRequest(slice_s=0.05)
        self._pubs: list = []
        self._input_subs: list = []
        self._clock_sub = None
        self._main_tid = threading.get_native_id()
        self.pub_diag = self.create_publisher(DiagnosticArray, DIAG_TOPIC, DIAG_QOS)  # also while unconfigured
        self.srv_reset = self.create_service(Trigger, "~/reset", self._on_reset)
        self.add_pre_set_parameters_callback(P.pre_set)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        # rclpy answers a transition that is invalid in this state (by id) with an RCLError
        # inside the service callback: no answer, the caller waits for ever. Screen it first.
        self._lifecycle_change_state = self._service_change_state.callback
        self._service_change_state.callback = self._on_change_state

    def _start_problems(self) -> str | None:
        """A start parameter (read-only) or a QoS override for the node's own topics that has a
        value that no parameter change can set right; warns about overrides that would be ignored."""
        errors = [f"{e} (fixed at start)" for n, e in self._decl_errors.items()
                  if n in P.SPECS and P.SPECS[n].kind == P.AT_START]
        qos_errors, qos_warnings = self._qos_problems(self.get_parameter("joint_states_topic").value)
        for w in qos_warnings:
            self.get_logger().warning(w)
        if qos_errors:
            errors.append("; ".join(qos_errors) + f" ({P.QOS_FIXED})")
        return "; ".join(errors) or None

    def _qos_problems(self, joint_states_topic: str) -> tuple[list[str], list[str]]:
        outputs = [self.resolve_topic_name(t) for t in OWN_TOPICS]
        try:
            outputs.append(self.resolve_topic_name(joint_states_topic))
        except Exception:  # an invalid name: configure says so
            pass
        inputs = [self.resolve_topic_name(t) for t in NAMES]
        return P.qos_override_problems({n: p.value for n, p in self._parameter_overrides.items()}, outputs, inputs)

    @property
    def state_label(self) -> str:
        return self._state_machine.current_state[1]

    # -- parameters ------------------------------------------------------------------------
    def _idle_speed_default(self) -> float:
        """engine.idle_speed_rpm of the vehicle file named by the override (or built-in)."""
        from sim_core import load_params

        ov = self._parameter_overrides.get("vehicle_params_file")
        path = ov.value if ov is not None and isinstance(ov.value, str) else ""
        try:
            return float(load_params(path or None).engine.idle_speed_rpm)
        except Exception:  # reported properly at configure
            return 800.0

    def _on_set_parameters(self, params) -> SetParametersResult:
        state = self.state_label
        for prm in params:
            if prm.name == "use_sim_time" and bool(prm.value) != self.use_sim_time:
                return SetParametersResult(successful=False, reason=(
                    "use_sim_time is fixed at start: switching would jump simulated time; restart the node "
                    f"with -p use_sim_time:={str(not self.use_sim_time).lower()}"))
            spec = P.SPECS.get(prm.name)
            if spec is None:
                continue
            if spec.kind == P.AT_CONFIGURE and state != "unconfigured":
                return SetParametersResult(successful=False, reason=(
                    f"{prm.name} is applied at configure and the node is {state}: deactivate and clean up "
                    "(ros2 lifecycle set <node> cleanup), set it, then configure"))
            bad = P.check(prm.name, prm.value)
            if bad:
                return SetParametersResult(successful=False, reason=bad)
        for prm in params:
            self._decl_errors.pop(prm.name, None)
            if prm.name == "joint_states_rate_hz":
                self._joint_rate_hz = float(prm.value)
                self._next_joints_s = 0.0
        return SetParametersResult(successful=True)

    # -- lifecycle ---------------------------------------------------------------------------
    def _on_change_state(self, request, response):
        """~/change_state: an invalid transition is refused with a line naming the valid ones."""
        state = self.state_label
        valid = {label: tid for tid, label, *_ in self._state_machine.available_transitions}
        tid, label = request.transition.id, request.transition.label
        possible = label in valid if label else tid in valid.values()
        if not possible:
            self.get_logger().warning(
                f"~/change_state: transition {label or tid!r} is not possible from {state} (possible: "
                f"{', '.join(f'{n} [{i}]' for n, i in valid.items()) or 'none'})")
            response.success = False
            return response
        try:
            return self._lifecycle_change_state(request, response)
        except Exception as exc:  # never leave the caller without an answer
            self.get_logger().error(f"~/change_state {label or tid!r} from {state} failed: {exc!r}")
            response.success = False
            return response

    def _fail(self, reason: str) -> TransitionCallbackReturn:
        self.fault = reason
        self.get_logger().error(f"configure failed: {reason}")
        self._release()
        return FAILURE

    def on_configure(self, state) -> TransitionCallbackReturn:
        try:
            values = {n: self.get_parameter(n).value for n in P.SPECS}
            cfg, errors = P.config(values)
            errors = list(self._decl_errors.values()) + errors
            if not errors:  # joint_states_topic may have been set to a topic with a bad override
                errors = [f"{e} ({P.QOS_FIXED})" for e in self._qos_problems(cfg.joint_states_topic)[0]]
            if errors:
                return self._fail("configuration error: " + "; ".join(errors))
            try:
                sim = self._build_simulator(cfg)
            except Exception as exc:  # ParameterError, OSError, ValueError: one line naming it
                return self._fail(str(exc))
            bridge = None
            if cfg.input_source == "can":
                try:
                    from can_bridge.bridge import CanBridge

                    bridge = CanBridge(cfg.can_interface, cfg.can_channel, dbc=cfg.can_dbc or None,
                                       input_timeout_s=self.get_parameter("input_timeout_s").value,
                                       params=sim.params)  # Fz from this vehicle
                except Exception as exc:
                    return self._fail(f"cannot open CAN {cfg.can_interface}:{cfg.can_channel}: {exc!r}")
            self.cfg = cfg
            self.live = LiveSimulation(sim, period_s=cfg.period_s, lockstep=cfg.pacing == "lockstep",
                                       bridge=bridge, warn=self._warn_throttled)
            try:
                self._make_io(cfg)
            except Exception as exc:  # a bad QoS override or topic name
                return self._fail(f"cannot create the topics: {exc}")
            self._trace = _trace_from_env(cfg.period_s)  # DRIVELINE_TICK_TRACE=FILE (ticktrace.py)
            self.fault = None
            self.get_logger().info(f"configured: {self._settings()}")
            return OK
        except Exception as exc:  # a bug: the error transition, never a traceback
            self.fault = f"configure raised {exc!r}"
            self.get_logger().error(self.fault)
            return ERROR

    def on_activate(self, state) -> TransitionCallbackReturn:
        try:
            self.live.resume()
            self.gcctl.start()  # a full collection, freeze what is alive, collect only between ticks
            ret = super().on_activate(state)  # enables the lifecycle publishers
            clock = ClockWaiter(self.context, self._clock_sub) if self._clock_sub is not None else None
            self.worker.start_ticking(self.cfg.period_s, clock)
        except Exception as exc:  # a bug: the error transition, never a traceback
            self.fault = f"activate raised {exc!r}"
            self.get_logger().error(self.fault)
            return ERROR
        self.get_logger().info(f"driveline_node ready (active): {self._settings()}")
        return ret

    def on_deactivate(self, state) -> TransitionCallbackReturn:
        self.worker.stop_ticking()
        if self._failing:
            return ERROR  # the error transition (see _error_transition)
        if self.live is not None:
            self.live.stats.pause()
        scheduling.restore([self.worker.native_id] if self.worker.native_id else [])
        self.get_logger().info("deactivated: outputs stopped, simulation state held")
        return super().on_deactivate(state)

    def on_cleanup(self, state) -> TransitionCallbackReturn:
        self._release()
        self.get_logger().info("cleaned up: unconfigured")
        return OK

    def on_shutdown(self, state) -> TransitionCallbackReturn:
        # finalized: the process ends once the worker is out of the executor (it still sends
        # this request's answer); main() then releases everything (close) and destroys the node
        self.worker.stop_ticking()
        self.worker.stop.set()
        self.get_logger().info("shut down (finalized)")
        return OK

    def on_error(self, state) -> TransitionCallbackReturn:
        self.get_logger().error(f"error processing: {self.fault}; releasing, back to unconfigured")
        self._release()
        return OK

    def _error_transition(self, reason: str) -> None:
        """From active, through errorprocessing to unconfigured (what a HIL integrator's
        lifecycle manager watches for on ~/transition_event)."""
        self.fault = reason
        self._failing = True
        try:
            self.trigger_deactivate()
        finally:
            self._failing = False

    def _release(self) -> None:
        if self.worker is not None:
            self.worker.stop_ticking()
        for pub in self._pubs:
            self.destroy_lifecycle_publisher(pub)
        for _name, sub in self._input_subs:
            self.destroy_subscription(sub)
        if self._clock_sub is not None:
            self.destroy_subscription(self._clock_sub)
        self._pubs, self._input_subs, self._clock_sub = [], [], None
        if self.live is not None and self.live.bridge is not None:
            try:
                self.live.bridge.close()
            except Exception as exc:
                self.get_logger().warning(f"CAN bridge close failed: {exc!r}")
        self._write_trace()
        if self.live is not None:  # for the summary at exit
            st = self.live.stats
            self._ran = (self._ran[0] + st.ticks, self.live.sim.time_s, self._ran[2] + st.overruns,
                         self._ran[3] + st.late_ticks)
        self.live = None
        self.cfg = None

    # -- set-up --------------------------------------------------------------------------
    def _build_simulator(self, cfg: P.NodeConfig):
        from sim_core import InitialCondition, ParameterError, Simulator, load_params

        try:
            params = load_params(cfg.vehicle_params_file or None)
        except (ParameterError, OSError, ValueError) as exc:
            raise RuntimeError(f"vehicle_params_file: {exc}") from None
        launch = cfg.launch_speed_rpm
        try:
            return Simulator(params, InitialCondition(engine_speed_rpm=cfg.initial_engine_speed_rpm),
                             governor_speed_rpm=launch if launch > 0 else None)
        except (ValueError, ParameterError) as exc:
            raise RuntimeError(f"simulator: {exc}") from None

    def _make_io(self, cfg: P.NodeConfig) -> None:
        from sim_core import INERTIAS

        qos = QoSOverridingOptions.with_default_policies()
        self.pub_left = self.create_lifecycle_publisher(WrenchStamped, OWN_TOPICS[0], output_qos(),
                                                        qos_overriding_options=qos)
        self._pubs.append(self.pub_left)
        self.pub_right = self.create_lifecycle_publisher(WrenchStamped, OWN_TOPICS[1], output_qos(),
                                                         qos_overriding_options=qos)
        self._pubs.append(self.pub_right)
        self.pub_joints = self.create_lifecycle_publisher(JointState, cfg.joint_states_topic, output_qos(),
                                                          qos_overriding_options=qos)
        self._pubs.append(self.pub_joints)
        group = TakenByTick()  # the executor never runs these callbacks: the tick takes the messages
        if cfg.input_source == "ros":  # with input_source=can the topics are not read
            self._input_subs = [(name, self.create_subscription(Float64, name, lambda m: None, INPUT_QOS,
                                                                callback_group=group)) for name in NAMES]
        if self.use_sim_time:  # the worker waits for /clock itself (rclpy's time source follows it too)
            self._clock_sub = self.create_subscription(ClockMsg, "/clock", lambda m: None, CLOCK_QOS,
                                                       callback_group=group, raw=True)
        self._wire_left = WrenchStampedWire(cfg.frame_prefix + FRAME_LEFT)  # serialised by hand (wire.py)
        self._wire_right = WrenchStampedWire(cfg.frame_prefix + FRAME_RIGHT)
        self._msg_joints = JointState()
        self._msg_joints.name = list(INERTIAS)
        self._next_joints_s = 0.0

    def _settings(self) -> str:
        c = self.cfg
        return (f"pacing={c.pacing} rate={c.publish_rate_hz:g} Hz joint_states={self._joint_rate_hz:g} Hz "
                f"on {self.resolve_topic_name(c.joint_states_topic)} input_source={c.input_source} "
                f"launch_speed={c.launch_speed_rpm:g} r/min initial_engine_speed={c.initial_engine_speed_rpm:g} r/min "
                f"frame_prefix={c.frame_prefix!r} use_sim_time={self.use_sim_time}")

    def _apply_scheduling(self) -> None:
        """In the worker thread, when it starts ticking (scheduling.py)."""
        prio = self.cfg.realtime_priority
        self.sched, line = scheduling.apply(prio, threading.get_native_id(), self._main_tid)
        if self._sched_logged != prio:  # the choice, once (again only if it changes)
            self._sched_logged = prio
            (self.get_logger().warning if "not applied" in line else self.get_logger().info)(line)

    # -- starting and stopping ------------------------------------------------------------
    def start(self, executor) -> None:
        """autostart (configure, then activate), refuse a duplicate, start the worker."""
        self.worker = Worker(executor, tick=self._tick, between=self.gcctl.between_ticks,
                             diagnostics=self._publish_diagnostics, prepare=self._apply_scheduling,
                             warn=self._warn_throttled, is_ok=self.context.ok)
        if self.autostart:
            self.trigger_configure()
        mine = 1 if self._pubs else 0
        own = [self.resolve_topic_name(t) for t in OWN_TOPICS]
        # at least a second of looking after configure: the simulator's build (kernel compile)
        # can outlast the discovery window on a fresh machine
        refusal = startup_refusal(self, own, max(self._t_created + DISCOVERY_S, time.monotonic() + 1.0), mine,
                                  quiet_s=DISCOVERY_QUIET_S, cap_monotonic=self._t_created + DISCOVERY_MAX_S)
        if refusal:
            raise StartupRefused(refusal)
        if self._finished.is_set():  # a signal during the start-up
            return
        if self.autostart and self.state_label == "inactive":
            self.trigger_activate()
        if self.state_label == "unconfigured":
            if self.fault:  # never a "ready" line after a rejected setting
                self.get_logger().error(f"driveline_node NOT running (unconfigured, diagnostics ERROR): {self.fault}")
            else:
                self.get_logger().info("driveline_node unconfigured (autostart false): waiting for "
                                       "configure and activate (ros2 lifecycle set /driveline_node configure)")
        if not self.gcctl.controlled:
            self.gcctl.start()
        self.worker.start()

    def request_stop(self) -> None:
        self._finished.set()

    def wait_stopped(self, poll_s: float = 0.5) -> None:
        """The main thread: sleep (no Python) until finalized, a signal, or the worker's end."""
        while not self._finished.wait(poll_s):
            if self.worker is not None and not self.worker.alive():
                self._finished.set()

    def summary(self) -> str:
        ticks, sim_s, over, late = self._ran
        if self.live is not None:
            st = self.live.stats
            ticks, sim_s, over, late = ticks + st.ticks, self.live.sim.time_s, over + st.overruns, late + st.late_ticks
        return f"{ticks} ticks, simulated {sim_s:.3f} s, {over} overruns, {late} late ticks"

    def close(self, executor=None) -> bool:
        """Stop the worker, shut the executor down, release; False if the worker did not stop
        (then the node must not be destroyed under it: the process exits without that).

        The executor goes first, as in rclpy's examples: after serving a callback its wait
        generator stays suspended inside ``with`` every entity's handle (the context's too),
        and rclpy defers destroying a handle in use. Without ``executor.shutdown()`` the node
        was never destroyed, its DDS participant lived on to the C++ static destructors of
        exit(), which ran while rmw's graph-listener thread still used it: SIGABRT
        (malloc_consolidate) or SIGSEGV in about 1 exit in 30 under load."""
        self._finished.set()
        if self.worker is not None:
            self.worker.join(10.0)
            if self.worker.alive():
                return False
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        self._release()
        self.gcctl.stop()
        return True

    def destroy_node(self) -> None:
        """rclpy's LifecycleNode.destroy_node (Jazzy 7.1) leaves its state machine, which holds
        the rcl node: the node, and the process's DDS participant, then lived until exit."""
        super().destroy_node()
        self._state_machine.destroy_when_not_in_use()

    def _write_trace(self) -> None:
        if self._trace is not None:
            try:
                self._trace.write()
            except OSError as exc:
                self.get_logger().warning(f"tick trace not written: {exc!r}")
            self._trace = None

    # -- the tick ------------------------------------------------------------------------------
    def now_s(self) -> float:
        if not self.use_sim_time:  # the node clock is the system clock: skip rclpy's Time objects
            return time.time_ns() * 1e-9
        w = self.worker
        return (w.clock_now_s if w is not None else None) or self.get_clock().now().nanoseconds * 1e-9

    def _tick(self, now: float) -> None:
        live, tr = self.live, self._trace
        if tr is not None:
            tr.reset_marks()
            tr.begin()
        start = time.perf_counter()
        if now <= 0.0:  # use_sim_time and no /clock yet
            return
        if live.bridge is not None:
            live.poll_can(now)
        else:
            self._drain_inputs(now)
        if tr is not None:
            tr.mark(1)
        advanced = live.advance(now)
        if live.error is not None:
            self._enter_error(live)
            return
        if tr is not None:
            tr.mark(2)
        if advanced is not None:
            self._publish_outputs(live)
            if tr is not None:
                tr.mark(3)
            live.publish_can(now)
            if tr is not None:
                tr.mark(4)
        end = time.perf_counter()
        live.stats.tick(start, end, advanced or 0.0)
        if tr is not None and advanced is not None:
            tr.end(int(start * 1e9), int(end * 1e9))

    def _enter_error(self, live: LiveSimulation) -> None:
        self.divergences += 1
        reason = (f"{live.error} at simulated time {live.sim.time_s:.6f} s: error transition to unconfigured "
                  "(configure and activate to restart; with autostart ~/reset does both)")
        self.get_logger().error(reason)
        if live.bridge is not None:  # the bus sees the divergence before the frames stop
            try:
                live.bridge.diverged = True
                live.bridge.publish(live.out, self.now_s())
            except Exception:
                pass
        self._error_transition(reason)

    def _input_stamp(self, info: dict | None, now: float) -> float:
        """The middleware's reception time (system clock = the node clock without use_sim_time)."""
        if info is not None and not self.use_sim_time:
            rt = info.get("received_timestamp", 0) * 1e-9
            if 0.0 < now - rt < 5.0:
                return rt
        return now

    def _drain_inputs(self, now: float) -> None:
        live = self.live
        for name, sub in self._input_subs:
            for data, info in take_all(sub, 2 * INPUT_DEPTH):  # bounded: a publisher may refill meanwhile
                try:
                    value = float64_data(data)
                except ValueError:
                    value = None  # rejected as wrong_type
                live.offer(name, value, self._input_stamp(info, now))
        live.end_offers()

    def _publish_outputs(self, live: LiveSimulation) -> None:
        t, fx_l, fx_r, my_l, my_r = live.hub_values()
        self.pub_left.publish(self._wire_left.pack(t, fx_l, my_l))
        self.pub_right.publish(self._wire_right.pack(t, fx_r, my_r))
        rate = self._joint_rate_hz
        time_s = t - live.epoch_s
        if rate > 0 and time_s >= self._next_joints_s:
            o = live.out
            jp = 1.0 / rate  # on the simulated-time grid k / rate, so the messages are evenly spaced
            self._next_joints_s = (math.floor(o.time_s / jp + 1e-9) + 1) * jp
            j = self._msg_joints
            j.header.stamp.sec, j.header.stamp.nanosec = divmod(int(round(t * 1e9)), 1_000_000_000)
            j.position = o.angle_rad
            j.velocity = o.speed_rad_s
            j.effort = o.net_torque_nm  # net torque J * alpha on each inertia (docs/ros.md)
            self.pub_joints.publish(j)
        self.published += 1
        self._w_published += 1

    def _warn_throttled(self, key: str, text: str) -> None:
        if self._warn.ready(key, time.monotonic()):
            n = self._warn.take_suppressed(key)
            self.get_logger().warning(text + (f" [{n} similar suppressed]" if n else ""))

    # -- ~/reset -----------------------------------------------------------------------------
    def _on_reset(self, request, response):
        state = self.state_label
        if state in ("active", "inactive"):
            self.live.reset()
            self._next_joints_s = 0.0
            response.success, response.message = True, "simulation reset to the initial condition"
        elif state == "unconfigured" and self.autostart:
            self.trigger_configure()
            if self.state_label == "inactive":
                self.trigger_activate()
            response.success = self.state_label == "active"
            response.message = ("configured and activated from the initial condition" if response.success
                                else f"cannot restart: {self.fault}")
        else:
            response.success = False
            response.message = (f"the node is {state} (managed: autostart is false): configure and activate it "
                                "through its lifecycle services")
        (self.get_logger().info if response.success else self.get_logger().warning)(f"~/reset: {response.message}")
        return response

    # -- diagnostics ------------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        try:
            own = [self.resolve_topic_name(t) for t in OWN_TOPICS]
            found = node_duplicates(self, own, 1 if self._pubs else 0)
            was, self.duplicate = self.duplicate, ("; ".join(found) or None)
            if self.duplicate and self.duplicate != was:
                self.get_logger().error(f"{self.duplicate}: another node runs under this name or publishes this "
                                        "node's own outputs; clients now mix two sources")
            live = self.live
            w = live.stats.window(time.perf_counter()) if live is not None else {}
            span = w.get("window_s", 0.0)
            out_rate = self._w_published / span if span > 0 else 0.0
            self._w_published = 0
            now = self.now_s()
            stamp = self.get_clock().now().to_msg()
            self.pub_diag.publish(D.array(stamp, D.node_statuses(self, w, out_rate, now)))
        except Exception as exc:  # diagnostics must never take the node down
            self._warn_throttled("diag", f"diagnostics failed: {exc!r}")


def _first_line(exc: BaseException) -> str:
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    return lines[0] if lines else type(exc).__name__


def _wants_help(argv: list[str]) -> bool:
    head = argv[1:argv.index("--ros-args")] if "--ros-args" in argv else argv[1:]
    return any(a in ("-h", "--help") for a in head)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv if argv is None else argv)
    if _wants_help(argv):
        print(HELP.format(params="\n".join(P.help_lines())))
        return 0
    bad = params_file_error(argv)
    if bad:
        print(f"driveline_node: error: {bad}", file=sys.stderr)
        return 2
    # A long switch interval: the worker holds the GIL for a whole tick (< 1 ms) and releases
    # it when it sleeps; no other thread of the node runs Python meanwhile.
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    signals = Signals()
    try:
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # RCLError: bad --ros-args; its first line says what
        print(f"driveline_node: error: {_first_line(exc)}", file=sys.stderr)
        return 2
    node = executor = None
    code = 0
    try:
        try:
            node = DrivelineNode()
        except (ParameterException, NameValidationException) as exc:  # e.g. use_sim_time:=maybe
            raise StartupError(_first_line(exc)) from None
        if node.start_error:
            raise StartupError(node.start_error)
        signals.on_stop = node.request_stop
        if signals.count:
            raise KeyboardInterrupt
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        node.start(executor)
        if signals.count:
            node.request_stop()
        node.wait_stopped()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except StartupRefused as exc:
        print(f"driveline_node: error: {exc}", file=sys.stderr, flush=True)
        code = 1
    except StartupError as exc:
        print(f"driveline_node: error: {exc}", file=sys.stderr, flush=True)
        code = 2
    except Exception as exc:  # pragma: no cover - last resort, never a bare traceback
        print(f"driveline_node: fatal: {exc!r}", file=sys.stderr)
        code = 1
    finally:
        if node is not None:
            try:
                stopped = node.close(executor)
                if node.worker is not None:  # it started
                    print(f"driveline_node: shut down after {node.summary()}", file=sys.stderr, flush=True)
                if not stopped:  # destroying the node under a running thread would crash the process
                    print("driveline_node: the pacing thread did not stop within 10 s; exiting without "
                          "cleaning up", file=sys.stderr, flush=True)
                    signals.ignore()
                    os._exit(code)
                node.destroy_node()
            except Exception as exc:  # shutting down anyway: report, do not traceback
                print(f"driveline_node: during shutdown: {exc!r}", file=sys.stderr, flush=True)
        try:
            rclpy.try_shutdown()
        except Exception as exc:
            print(f"driveline_node: during shutdown: {exc!r}", file=sys.stderr, flush=True)
        signals.ignore()
        left = scheduling.participant_threads()
        if left:  # something still holds the node: exit() then destroys its participant under rmw's
            # own threads, which crashed the process (see DrivelineNode.close): say so, it is a bug
            print(f"driveline_node: warning: the DDS participant outlived the node ({len(left)} middleware "
                  f"threads: {', '.join(sorted(set(left.values())))})", file=sys.stderr, flush=True)
    return code


if __name__ == "__main__":
    sys.exit(main())
