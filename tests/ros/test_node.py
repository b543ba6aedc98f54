"""driveline_node as a separate process, driven from the test process or the rig CLI."""
from __future__ import annotations

import json
import math
import os
import signal
import sys
import time

import numpy as np
import pytest
import yaml

from .conftest import fnum, rig_cmd

pytestmark = pytest.mark.ros

from geometry_msgs.msg import WrenchStamped  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402

OK, WARN, ERROR = 0, 1, 2


def test_snap_start_over_topics_matches_batch_replay(start_node, procs, tmp_path):
    """The manoeuvre from `driveline rig snap-start`, recorded by `driveline rig listen`:
    live peak LH/RH torques within 5 % of the batch simulation of the recorded inputs."""
    from sim_core import InitialCondition, load_params, replay

    from ros_driveline.rig import read_inputs_csv

    node = start_node()
    listen = procs.start(rig_cmd() + ["listen", "--json", "--out", tmp_path, "--after-release", "1.5",
                          "--duration", "40"])
    listen.wait_for("listen: recording", timeout=30)
    time.sleep(1.0)  # the listener's subscriptions match before the manoeuvre starts
    rig = procs.start(rig_cmd() + ["snap-start", "--hold", "2.0", "--after", "1.6"])
    assert rig.wait(timeout=40) == 0, rig.stderr
    assert listen.wait(timeout=30) == 0, listen.stderr
    assert node.alive()
    live = json.loads(listen.stdout)
    assert live["sim_epoch_s"] is not None, "listen got no diagnostics (no simulated time axis)"
    assert live["release_time_s"] is not None and live["release_time_s"] > 1.5
    assert live["samples"] > 1000

    inputs = read_inputs_csv(tmp_path / "inputs.csv")
    torque = np.loadtxt(tmp_path / "wheel_torque.csv", delimiter=",", skiprows=1)
    assert inputs.time_s[0] >= 0.0 and np.all(np.diff(torque[:, 0]) > 0)
    batch = replay(inputs, load_params(), initial=InitialCondition(engine_speed_rpm=800.0),
                   governor_speed_rpm=2400.0, until_s=float(torque[-1, 0]), record_interval_s=1e-3)
    for side, element in (("lh", "driveshaft_lh"), ("rh", "driveshaft_rh")):
        want = batch.peak(element)
        got = live["peaks"][side]
        assert abs(got["torque_nm"] - want.torque_nm) <= 0.05 * abs(want.torque_nm), (side, got, want)
        assert abs(got["time_s"] - want.time_s) < 0.02, (side, got, want)
        # the peak is the snap-start shock, shortly after the release, not noise before it
        assert 0.0 < got["after_release_s"] < 0.5
        assert abs(want.torque_nm) > 500.0


def test_diagnostics_sane_and_staleness(start_node, client):
    node = start_node()
    client.watch_diagnostics()
    client.wait_diagnostics(3, timeout=15)
    lvl, msg, d = client.latest_status(": pacing")
    assert d["state"] == "running" and d["pacing"] == "realtime" and d["use_sim_time"] == "false"
    assert 200.0 < fnum(d["achieved_rate_hz"]) <= 1005.0  # 1 kHz nominal; a loaded 2-core box drops ticks
    assert 0.9 < fnum(d["real_time_factor"]) < 1.1
    assert abs(fnum(d["drift_ms"])) < 0.011  # under one 10 us step after a tick
    for k in ("jitter_p50_ms", "jitter_p99_ms", "jitter_max_ms"):
        assert math.isfinite(fnum(d[k])) and fnum(d[k]) >= 0.0
    assert fnum(d["jitter_p50_ms"]) <= fnum(d["jitter_p99_ms"]) <= fnum(d["jitter_max_ms"])
    assert int(d["overruns"]) >= 0 and int(d["ticks"]) > 1000
    # the start-up heap is frozen and the cyclic collector runs only between ticks (gcctl.py)
    assert d["gc_mode"] == "frozen, collected between ticks" and int(d["gc_frozen_objects"]) > 10000
    assert int(d["gc_forced"]) >= 0 and fnum(d["gc_max_ms"]) >= 0.0
    # normal scheduling by default (issue #19 item 8), said once
    assert d["sched_pacing_thread"] == "normal" and "sched_main_thread" not in d
    assert d["lifecycle_state"] == "active"
    assert node.stderr.count("scheduling: normal (realtime_priority 0") == 1
    sim_t, clock, epoch = fnum(d["sim_time_s"]), fnum(d["clock_time_s"]), fnum(d["sim_epoch_s"])
    assert sim_t > 1.0 and abs((clock - epoch) - sim_t) < 0.1
    # no inputs yet: both stale, WARN
    lvl, msg, d = client.latest_status(": inputs")
    assert lvl == WARN and "stale" in msg and d["stale"] == "clutch_pedal,throttle"
    lvl, msg, d = client.latest_status(": simulation")
    assert lvl == OK and abs(fnum(d["engine_speed_rpm"]) - 800.0) < 20.0 and d["clutch_state"] == "open"

    # a driver streaming inputs at 50 Hz: fresh; then silence: stale again after the timeout
    pub_p = client.node.create_publisher(Float64, "clutch_pedal", 10)
    pub_t = client.node.create_publisher(Float64, "throttle", 10)
    client.spin_until(lambda: pub_p.get_subscription_count() > 0 and pub_t.get_subscription_count() > 0, 10,
                      "node subscriptions")
    end = time.monotonic() + 2.5
    while time.monotonic() < end:
        pub_p.publish(Float64(data=1.0))
        pub_t.publish(Float64(data=0.3))
        client.spin(0.02)
    lvl, msg, d = client.latest_status(": inputs")
    assert lvl == OK and d["stale"] == "", (msg, d)
    assert fnum(d["throttle"]) == pytest.approx(0.3) and fnum(d["clutch_pedal_age_s"]) < 0.1
    client.wait_diagnostics(2, timeout=5)
    lvl, msg, d = client.latest_status(": inputs")
    assert lvl == WARN and d["stale"] == "clutch_pedal,throttle"
    assert fnum(d["throttle"]) == pytest.approx(0.3)  # last good value kept
    assert node.alive()


WRONG_TYPE_PUBLISHER = """
import time, rclpy
from std_msgs.msg import String
rclpy.init()
n = rclpy.create_node("wrong_type_publisher")
p = n.create_publisher(String, "clutch_pedal", 10)
end = time.monotonic() + 3.0
while time.monotonic() < end:
    p.publish(String(data="garbage"))
    rclpy.spin_once(n, timeout_sec=0.01)
print("wrong-type publisher done", flush=True)
"""


def test_bad_inputs_rejected_without_crash(start_node, client, procs):
    node = start_node()
    # a publisher of the wrong type on clutch_pedal (another process: DDS never matches it)
    wrong = procs.start([sys.executable, "-c", WRONG_TYPE_PUBLISHER])
    client.watch_diagnostics()
    # one reliable and one best-effort publisher: the node accepts both
    pub_p = client.node.create_publisher(Float64, "clutch_pedal", 10)
    pub_t = client.node.create_publisher(Float64, "throttle",
                                         QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
    client.spin_until(lambda: pub_p.get_subscription_count() > 0 and pub_t.get_subscription_count() > 0, 10,
                      "node subscriptions")
    client.spin(0.3)
    pub_t.publish(Float64(data=math.nan))  # before any good value
    client.spin(0.2)
    for _ in range(5):
        pub_p.publish(Float64(data=0.8))
        pub_t.publish(Float64(data=0.25))
        client.spin(0.02)
    bad = [math.nan, math.inf, -math.inf, 1.5, -0.2]
    for _ in range(40):  # 200 bad samples per topic in ~1 s: warnings must be throttled
        for v in bad:
            pub_p.publish(Float64(data=v))
            pub_t.publish(Float64(data=v))
        client.spin(0.02)
    client.wait_diagnostics(2, timeout=5)
    assert wrong.wait(timeout=20) == 0, wrong.stderr
    assert node.alive()
    lvl, msg, d = client.latest_status(": inputs")
    for name in ("clutch_pedal", "throttle"):
        assert int(d[f"rejected_{name}_nan"]) >= 30
        assert int(d[f"rejected_{name}_infinite"]) >= 60
        assert int(d[f"rejected_{name}_out_of_range"]) >= 60
    assert fnum(d["clutch_pedal"]) == pytest.approx(0.8) and fnum(d["throttle"]) == pytest.approx(0.25)
    lvl, msg, sim = client.latest_status(": simulation")
    assert lvl == OK and sim["diverged"] == "false"
    warnings = [ln for ln in node.stderr.splitlines() if "rejected clutch_pedal" in ln]
    assert 1 <= len(warnings) <= 4, warnings  # ~1 per second, not 200
    assert "rejected throttle = nan (nan); no good value received yet" in node.stderr
    assert "value None" not in node.stderr
    assert "Traceback" not in node.stderr


def test_namespace_and_remap(start_node, client):
    node = start_node("-r", "__ns:=/rig7", "-r", "wheel_torque/left:=lh_hub")
    got: list[WrenchStamped] = []
    client.node.create_subscription(WrenchStamped, "/rig7/lh_hub", got.append, qos_profile_sensor_data)
    client.spin_until(lambda: len(got) >= 5, 10, "messages on /rig7/lh_hub")
    names = dict(client.node.get_topic_names_and_types())
    for t in ("/rig7/lh_hub", "/rig7/wheel_torque/right", "/rig7/joint_states", "/diagnostics",
              "/rig7/clutch_pedal", "/rig7/throttle"):
        assert t in names, (t, sorted(names))
    assert "/rig7/wheel_torque/left" not in names and "/wheel_torque/right" not in names
    # diagnostics go to the absolute /diagnostics (what the aggregator reads), named by the node
    assert "/rig7/diagnostics" not in names
    client.watch_diagnostics("/diagnostics")
    client.wait_diagnostics(1, timeout=10)
    assert client.latest_status("/rig7/driveline_node: pacing")[2]["state"] == "running"
    assert got[-1].header.frame_id == "wheel_front_left"
    assert node.alive()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_clean_shutdown_on_signal(start_node, sig):
    node = start_node()
    time.sleep(1.0)
    os.kill(node.pid, sig)
    assert node.wait(timeout=10) == 0, node.stdout + node.stderr
    assert "shut down after" in node.stderr
    assert "Traceback" not in node.stderr and "Traceback" not in node.stdout
    # the node took its DDS participant with it (else exit()'s destructors did, under rmw's
    # threads: the SIGABRT/SIGSEGV at exit, 1 in ~30 under load; deterministic check here)
    assert "participant outlived" not in node.stderr, node.stderr


def test_divergence_is_an_error_state_not_a_crash(start_node, client, tmp_path):
    from sim_core import reference_vehicle_path

    raw = yaml.safe_load(reference_vehicle_path().read_text())
    raw["gearbox"]["output_shaft_stiffness_nm_per_rad"] = 1e12  # RK4 at 10 us is unstable with this
    bad = tmp_path / "unstable.yaml"
    bad.write_text(yaml.safe_dump(raw))
    node = start_node(params={"vehicle_params_file": str(bad)})
    from lifecycle_msgs.msg import TransitionEvent

    events: list = []
    client.node.create_subscription(TransitionEvent, "/driveline_node/transition_event", events.append, 10)
    client.watch_diagnostics()
    pub_p = client.node.create_publisher(Float64, "clutch_pedal", 10)
    pub_t = client.node.create_publisher(Float64, "throttle", 10)
    client.spin_until(lambda: pub_p.get_subscription_count() > 0 and pub_t.get_subscription_count() > 0, 10,
                      "node subscription")
    client.spin(0.3)
    # release with the throttle open: the study's clutch law passes the engine torque on,
    # the driveline is excited and blows up (a closed throttle would transmit ~0 N m)
    pub_t.publish(Float64(data=1.0))
    pub_p.publish(Float64(data=0.0))

    def diverged():
        try:
            lvl, msg, d = client.latest_status(": simulation")
        except AssertionError:
            return False
        return lvl == ERROR and "diverged" in msg

    client.spin_until(diverged, 10, "the simulation status to report the divergence")
    lvl, msg, d = client.latest_status(": pacing")
    assert lvl == ERROR and d["state"] == "error" and d["lifecycle_state"] == "unconfigured"
    assert node.alive()
    # the lifecycle's error transition: active -> deactivating -> errorprocessing -> unconfigured
    goals = [e.goal_state.label for e in events]
    assert goals[-2:] == ["errorprocessing", "unconfigured"], goals
    assert client.lifecycle_state() == "unconfigured"

    from std_srvs.srv import Trigger

    res = client.call(Trigger, "/driveline_node/reset", Trigger.Request())  # autostart: configure + activate
    assert res.success, res.message
    assert client.lifecycle_state() == "active"
    n = len(client.diags)
    client.spin_until(lambda: len(client.diags) > n, 5, "diagnostics after the reset")
    lvl, msg, d = client.latest_status(": pacing")
    assert d["state"] == "running"
    assert "Traceback" not in node.stderr


def test_bad_parameters_stay_unconfigured_until_set_right(start_node, client):
    """A rejected value: configure fails, the node stays unconfigured (the reason on /rosout
    and diagnostics, no output topic advertised); set right, it configures and runs."""
    from rcl_interfaces.msg import Log

    from rclpy.qos import DurabilityPolicy

    rosout: list = []  # /rosout is transient local: the history, whenever the two match
    client.node.create_subscription(Log, "/rosout", rosout.append,
                                    QoSProfile(depth=200, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    node = start_node(params={"pacing": "warp", "publish_rate_hz": "0.0"}, ready=False)
    node.wait_for("driveline_node NOT running", timeout=40)
    client.watch_diagnostics()
    client.wait_diagnostics(1, timeout=10)
    lvl, msg, d = client.latest_status(": pacing")
    assert lvl == ERROR and "pacing" in msg and "publish_rate_hz" in msg
    assert "configuration error" in node.stderr
    assert "driveline_node ready" not in node.stderr  # no misleading "ready" after a rejected value
    assert client.lifecycle_state() == "unconfigured" and d["lifecycle_state"] == "unconfigured"
    names = dict(client.node.get_topic_names_and_types())
    assert not any(t.startswith(("/wheel_torque", "/joint_states")) for t in names), sorted(names)
    client.spin_until(lambda: any("configure failed" in m.msg and "warp" in m.msg for m in rosout), 10,
                      "the reason on /rosout")
    assert not client.change_state("activate")  # not from unconfigured
    res = _set_param(client, "pacing", "lockstep-typo")
    assert not res.successful and "pacing must be one of" in res.reason
    assert _set_param(client, "pacing", "realtime").successful  # settable while unconfigured
    assert _set_param(client, "publish_rate_hz", 1000.0).successful
    assert client.change_state("configure") and client.change_state("activate")
    assert client.lifecycle_state() == "active"
    got: list = []
    client.node.create_subscription(WrenchStamped, "wheel_torque/left", got.append, 10)
    client.spin_until(lambda: len(got) >= 50, 15, "outputs after configure + activate")
    assert node.alive() and "Traceback" not in node.stderr


def test_integer_for_double_is_used_and_said(start_node):
    node = start_node(params={"publish_rate_hz": "500", "input_timeout_s": "1", "realtime_priority": "0"})
    assert "publish_rate_hz given as the integer 500; using 500.0" in node.stderr
    assert "rate=500 Hz" in node.stderr and "configuration error" not in node.stderr


def test_unknown_parameter_is_warned_about(start_node, tmp_path):
    pfile = tmp_path / "p.yaml"
    pfile.write_text("/**:\n  ros__parameters:\n    publish_rate_hz: 1000.0\n    input_timeout: 0.5\n")
    node = start_node("--params-file", str(pfile), params={"lanch_speed_rpm": "2000.0"})
    assert "ignoring unknown parameter(s) input_timeout, lanch_speed_rpm" in node.stderr, node.stderr


@pytest.mark.parametrize("content,expect", [
    (None, "no such file"),
    ("/**:\n  ros__parameters:\n    publish_rate_hz: [1000.0\n", "not valid YAML"),
    ("/**:\n  ros__parameters: 5\n", "is not a mapping"),
    ("just a string\n", "expected a mapping"),
])
def test_bad_params_file_is_one_line_and_exit_2(procs, tmp_path, content, expect):
    pfile = tmp_path / "params.yaml"
    if content is not None:
        pfile.write_text(content)
    from .conftest import NODE_EXE

    node = procs.start([NODE_EXE, "--ros-args", "--params-file", str(pfile)])
    assert node.wait(timeout=60) == 2
    err = node.stderr.strip().splitlines()
    assert len(err) == 1 and expect in err[0] and str(pfile) in err[0], node.stderr
    assert "Traceback" not in node.stderr and "RCLError" not in node.stderr


@pytest.mark.parametrize("arg,expect", [
    ("autostart:=7", "parameter autostart: "),
    ("use_sim_time:=maybe", "parameter 'use_sim_time'"),
    ("qos_overrides./wheel_torque/left.publisher.reliability:=bogus",
     "qos_overrides./wheel_torque/left.publisher.reliability = 'bogus': reliability must be one of"),
    ("qos_overrides./joint_states.publisher.depth:=0", "qos_overrides./joint_states.publisher.depth = 0: the depth"),
])
def test_a_value_only_a_restart_sets_right_is_one_line_and_exit_2(procs, arg, expect):
    """A start parameter or a QoS override is read-only in the running node: a bad value would
    leave it unconfigured for good (or, for a zero depth, quietly take the system default)."""
    from .conftest import NODE_EXE

    node = procs.start([NODE_EXE, "--ros-args", "-p", arg])
    assert node.wait(timeout=60) == 2, node.stderr
    err = node.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("driveline_node: error: ") and expect in err[0], node.stderr
    assert "Traceback" not in node.stderr and "configure failed" not in node.stderr


def test_can_source_unavailable_is_error_state(start_node, client):
    # an interface python-can does not know: the CAN bridge cannot open it
    node = start_node(params={"input_source": "can", "can_interface": "no_such_can_interface"}, ready=False)
    node.wait_for("driveline_node NOT running", timeout=40)
    client.watch_diagnostics()
    client.wait_diagnostics(1, timeout=10)
    lvl, msg, d = client.latest_status(": inputs")
    assert lvl == ERROR and ("can_bridge" in msg or "cannot open CAN" in msg), msg
    assert node.alive()


def test_lockstep_advances_only_to_newest_input(start_node, client):
    start_node(params={"pacing": "lockstep"})
    client.watch_diagnostics()
    client.wait_diagnostics(1, timeout=10)
    lvl, msg, d = client.latest_status(": pacing")
    assert "waiting for the first input" in msg and fnum(d["sim_time_s"]) == 0.0
    pub = client.node.create_publisher(Float64, "throttle", 10)
    client.spin_until(lambda: pub.get_subscription_count() > 0, 10, "node subscription")
    client.spin(0.3)
    first = time.monotonic()
    for _ in range(60):  # ~1.2 s of inputs at 50 Hz
        last = time.monotonic()
        pub.publish(Float64(data=0.2))
        client.spin(0.02)
    client.wait_diagnostics(1, timeout=5)
    _, _, d1 = client.latest_status(": pacing")
    t1 = fnum(d1["sim_time_s"])
    # simulated time 0 = the first input's stamp, and it stops at the newest one
    assert abs(t1 - (last - first)) < 0.05, (t1, last - first)
    client.wait_diagnostics(2, timeout=5)  # no inputs for ~2 s: simulated time stands still
    _, _, d2 = client.latest_status(": pacing")
    assert fnum(d2["sim_time_s"]) == t1
    assert fnum(d2["drift_ms"]) > 1000.0  # lags the clock by the silence


def test_use_sim_time_follows_clock_topic(start_node, client):
    from rosgraph_msgs.msg import Clock as ClockMsg

    from ros_driveline.node import stamp_msg

    pub = client.node.create_publisher(ClockMsg, "/clock", 10)
    start_node(params={"use_sim_time": "true"})
    client.watch_diagnostics()
    got: list = []
    client.node.create_subscription(WrenchStamped, "wheel_torque/left", got.append, 100)
    client.spin_until(lambda: pub.get_subscription_count() > 0, 10, "node /clock subscription")
    t_ns = 100_000_000_000

    def clock_steps(steps: int, wall_s: float) -> float:  # 2 ms /clock steps; the last value, s
        nonlocal t_ns
        for _ in range(steps):
            t_ns += 2_000_000
            pub.publish(ClockMsg(clock=stamp_msg(t_ns * 1e-9)))
            client.spin(wall_s / steps)
        return t_ns * 1e-9

    # no timing asserted (issue #20 item 5): wait until the node has seen the last /clock value
    def caught_up(t):
        def seen():
            try:
                return fnum(client.latest_status(": pacing")[2]["clock_time_s"]) == pytest.approx(t, abs=1e-9)
            except AssertionError:
                return False
        client.spin_until(seen, 20, "the node's clock to reach the last /clock value")

    t = clock_steps(500, 2.0)  # /clock at about half real time
    caught_up(t)
    _, _, d = client.latest_status(": pacing")
    assert d["use_sim_time"] == "true"
    epoch, sim_t = fnum(d["sim_epoch_s"]), fnum(d["sim_time_s"])
    assert 100.0 < epoch < t  # a /clock value, not the wall clock (~1.8e9 s)
    assert sim_t == pytest.approx(t - epoch, abs=1e-5)  # simulated time is the clock's, to one step
    assert sim_t <= t - 100.0 <= 1.01  # the publisher's 2 s of wall time gave at most 1 s of clock
    stamps = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in got]
    assert stamps and all(abs(s * 500.0 - round(s * 500.0)) < 0.0051 for s in stamps)  # /clock's grid, 10 us
    client.wait_diagnostics(2, timeout=10)  # /clock stopped: simulated time stops
    _, _, d2 = client.latest_status(": pacing")
    assert fnum(d2["sim_time_s"]) == sim_t
    # deactivated while /clock goes on, then activated: the paused clock time is not simulated
    # (the /clock messages queued meanwhile give no burst of ticks through the pause)
    assert client.change_state("deactivate")
    t_paused = clock_steps(150, 0.4)
    assert client.change_state("activate")
    t_end = clock_steps(50, 0.2)
    caught_up(t_end)
    sim_end = fnum(client.latest_status(": pacing")[2]["sim_time_s"])
    # one period on from the held state at the newest paused value, then the clock (a lost last
    # sample of the best-effort /clock shifts it by one 2 ms step)
    assert sim_end == pytest.approx(sim_t + 0.001 + (t_end - t_paused), abs=0.0025), (sim_end, sim_t)


def test_rig_without_node_fails_clearly(procs):
    rig = procs.start(rig_cmd() + ["snap-start", "--via", "ros", "--wait", "1"])
    assert rig.wait(timeout=30) == 2
    assert "no subscriber" in rig.stderr and "Traceback" not in rig.stderr


def test_launch_limiter_off_and_initial_engine_speed(start_node, client):
    """launch_speed_rpm:=0 -> no 2400 r/min limiter; initial_engine_speed_rpm sets the start."""
    from sim_core import InitialCondition, Simulator, load_params

    # what the batch simulator says after 1 s of full throttle, pedal down, from 1500 r/min
    ref = Simulator(load_params(), InitialCondition(engine_speed_rpm=1500.0), governor_speed_rpm=None)
    ref.set_inputs(clutch_pedal=1.0, throttle=1.0)
    assert ref.advance(1.0).engine_speed_rpm > 3000.0
    node = start_node(params={"launch_speed_rpm": "0.0", "initial_engine_speed_rpm": "1500.0"})
    assert "initial_engine_speed=1500" in node.stderr and "launch_speed=0" in node.stderr
    client.watch_diagnostics()
    pub_p = client.node.create_publisher(Float64, "clutch_pedal", 10)
    pub_t = client.node.create_publisher(Float64, "throttle", 10)
    client.spin_until(lambda: pub_t.get_subscription_count() > 0, 10, "node subscription")
    end = time.monotonic() + 2.0
    while time.monotonic() < end:
        pub_p.publish(Float64(data=1.0))
        pub_t.publish(Float64(data=1.0))
        client.spin(0.02)
    client.wait_diagnostics(1, timeout=5)
    _, _, d = client.latest_status(": simulation")
    assert fnum(d["engine_speed_rpm"]) > 3000.0, d  # far past the 2400 r/min a limiter would hold
    assert fnum(d["launch_speed_rpm"]) == 0.0


def test_parameters_have_descriptors_and_read_only(start_node, client):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import DescribeParameters, SetParameters

    start_node()

    def call(srv_type, name, req):
        cli = client.node.create_client(srv_type, name)
        assert cli.wait_for_service(timeout_sec=10.0), name
        fut = cli.call_async(req)
        client.spin_until(fut.done, 10, name)
        return fut.result()

    names = ["publish_rate_hz", "input_timeout_s", "pacing", "launch_speed_rpm", "initial_engine_speed_rpm",
             "input_source", "can_interface", "can_channel", "can_dbc", "vehicle_params_file", "realtime_priority",
             "autostart", "frame_prefix", "joint_states_topic", "joint_states_rate_hz"]
    res = call(DescribeParameters, "/driveline_node/describe_parameters", DescribeParameters.Request(names=names))
    desc = {d.name: d for d in res.descriptors}
    assert set(desc) == set(names)
    for d in desc.values():
        assert d.description, d.name
    rate = desc["publish_rate_hz"]
    assert "applied at configure" in rate.description and rate.floating_point_range[0].from_value == 1.0
    assert rate.floating_point_range[0].to_value == 5000.0
    assert desc["autostart"].read_only and "live" in desc["input_timeout_s"].description
    assert desc["realtime_priority"].integer_range[0].to_value == 99

    def set_double(name, v):
        p = Parameter(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=v))
        return call(SetParameters, "/driveline_node/set_parameters", SetParameters.Request(parameters=[p])).results[0]

    res = set_double("publish_rate_hz", 10.0)
    assert not res.successful and "applied at configure" in res.reason  # active: cleanup first
    assert not set_double("input_timeout_s", -1.0).successful  # out of range
    assert set_double("input_timeout_s", 5.0).successful  # live
    client.watch_diagnostics()
    client.wait_diagnostics(1, timeout=5)
    _, _, d = client.latest_status(": inputs")
    assert fnum(d["input_timeout_s"]) == 5.0


def test_second_node_of_the_same_name_refuses_to_start(start_node, procs, client):
    first = start_node()
    from .conftest import NODE_EXE

    second = procs.start([NODE_EXE, "--ros-args", "-p", "publish_rate_hz:=1000.0"])
    assert second.exit_code(timeout=60) == 1, second.stderr
    assert "2 nodes named /driveline_node" in second.stderr and "refusing to run" in second.stderr
    assert sum("refusing to run" in ln for ln in second.stderr.splitlines()) == 1, second.stderr
    assert "driveline_node ready" not in second.stderr and "Traceback" not in second.stderr
    assert first.alive()
    # another name in the same namespace would still publish on the same topics: refused too
    renamed = procs.start([NODE_EXE, "--ros-args", "-r", "__node:=driveline_node_b"])
    assert renamed.exit_code(timeout=60) == 1 and "2 publishers on /wheel_torque/left" in renamed.stderr, \
        renamed.stderr
    # in another namespace it runs beside the first one
    third = start_node("-r", "__ns:=/rig2")
    assert third.alive() and first.alive()


def test_second_publisher_on_an_output_topic_is_an_error_on_diagnostics(start_node, client):
    start_node()
    client.watch_diagnostics()
    client.wait_diagnostics(1, timeout=10)
    assert client.latest_status(": pacing")[0] != ERROR
    intruder = client.node.create_publisher(WrenchStamped, "wheel_torque/left", qos_profile_sensor_data)

    def flagged():
        try:
            lvl, msg, d = client.latest_status(": pacing")
        except AssertionError:
            return False
        return lvl == ERROR and "2 publishers on /wheel_torque/left" in d["duplicate"]

    client.spin_until(flagged, 15, "the pacing status to report the second publisher")
    client.node.destroy_publisher(intruder)
    client.spin_until(lambda: client.latest_status(": pacing")[2]["duplicate"] == "", 15,
                      "the duplicate to clear")


def _set_param(client, name, value):
    from rcl_interfaces.msg import Parameter as P, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    if isinstance(value, bool):
        pv = ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value)
    elif isinstance(value, str):
        pv = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
    elif isinstance(value, int):
        pv = ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value)
    else:
        pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=float(value))
    cli = client.node.create_client(SetParameters, "/driveline_node/set_parameters")
    assert cli.wait_for_service(timeout_sec=10.0)
    fut = cli.call_async(SetParameters.Request(parameters=[P(name=name, value=pv)]))
    client.spin_until(fut.done, 10, "set_parameters")
    return fut.result().results[0]


def test_use_sim_time_cannot_be_switched_while_running(start_node, client):
    node = start_node()
    res = _set_param(client, "use_sim_time", True)
    assert not res.successful and "fixed at start" in res.reason and "use_sim_time:=true" in res.reason
    got: list = []
    client.node.create_subscription(WrenchStamped, "wheel_torque/left", got.append, qos_profile_sensor_data)
    client.spin_until(lambda: len(got) >= 200, 10, "outputs still flowing after the refused switch")
    client.watch_diagnostics()
    client.wait_diagnostics(1, timeout=5)
    _, _, d = client.latest_status(": pacing")
    assert d["use_sim_time"] == "false" and abs(fnum(d["drift_ms"])) < 0.011
    assert node.alive()


def test_joint_states_at_its_own_rate(start_node, client):
    from sensor_msgs.msg import JointState

    start_node()
    torque: list = []
    joints: list = []
    client.node.create_subscription(WrenchStamped, "wheel_torque/left", torque.append, qos_profile_sensor_data)
    client.node.create_subscription(JointState, "joint_states", joints.append, qos_profile_sensor_data)
    client.spin_until(lambda: len(joints) >= 60, 15, "60 joint_states messages")

    def stamps(msgs):
        return np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in msgs])

    # joint_states on the 10 ms grid of simulated time (100 Hz default), wheel torques every tick
    dj = np.diff(stamps(joints)[5:])
    assert abs(np.median(dj) - 0.010) < 0.0015, np.median(dj)
    assert abs(np.median(np.diff(stamps(torque)[5:])) - 0.001) < 0.0002
    assert set(joints[-1].name) >= {"J1", "J9L", "J9R"} and len(joints[-1].effort) == 13
    # live parameter: off
    assert _set_param(client, "joint_states_rate_hz", 0.0).successful
    client.spin(0.3)
    n = len(joints)
    client.spin(0.5)
    assert len(joints) == n


FLOOD = """
import math, random, sys, time, rclpy
from std_msgs.msg import Float64
rclpy.init()
n = rclpy.create_node("input_flood")
pubs = [n.create_publisher(Float64, t, 10) for t in ("clutch_pedal", "throttle")]
time.sleep(1.0)
rnd = random.Random(3); bad = [math.nan, math.inf, -math.inf, 2.0]
m = Float64(); sent = 0; t0 = time.monotonic()
while time.monotonic() - t0 < float(sys.argv[1]):
    for _ in range(20):
        for p in pubs:
            m.data = rnd.choice(bad) if rnd.random() < 0.3 else rnd.random()
            p.publish(m)
        sent += 1
print(f"flood sent {sent} per topic in {time.monotonic() - t0:.2f} s", flush=True)
"""


def test_input_flood_keeps_the_output_rate(start_node, client, procs):
    """Both inputs flooded as fast as one Python process can (NaN, inf, out of range among
    the values): the ticks keep their rate, excess samples are coalesced and counted."""
    import re

    # as a rig runs it (SCHED_FIFO where permitted): the rate is then not the machine's other
    # load's to break; the timing figures themselves are bench_node.py --input-rate's
    node = start_node(params={"realtime_priority": "50"})
    client.watch_diagnostics()
    client.wait_diagnostics(1, timeout=10)
    flood = procs.start([sys.executable, "-c", FLOOD, "6"])
    start = time.monotonic()
    i0 = i1 = None
    while flood.alive() and time.monotonic() - start < 40:
        client.spin(0.05)
        if i0 is None and time.monotonic() - start > 2.5:  # 1 s set-up + 1.5 s of flood
            i0 = len(client.diags)
    i1 = len(client.diags)  # windows that ended while the flood went on
    assert flood.wait(timeout=10) == 0, flood.stderr
    sent, secs = map(float, re.search(r"flood sent (\d+) per topic in ([\d.]+) s", flood.stdout).groups())
    assert sent / secs > 2000.0, flood.stdout  # a real flood: > 2 kHz per topic
    rates = []
    for arr in client.diags[i0:i1]:
        for st in arr.status:
            if st.name.endswith(": pacing"):
                rates.append(fnum({kv.key: kv.value for kv in st.values}["tick_rate_hz"]))
    # before the inputs were taken by the tick: 38-93 Hz under a 10 kHz flood
    assert len(rates) >= 3 and min(rates) > 300.0, rates
    client.wait_diagnostics(1, timeout=5)
    lvl, msg, d = client.latest_status(": inputs")
    assert int(d["coalesced_total"]) > 1000, d
    assert int(d["rejected_clutch_pedal_nan"]) > 100 and int(d["rejected_throttle_infinite"]) > 100
    assert node.alive() and "Traceback" not in node.stderr


def test_lifecycle_transitions_through_the_services(start_node, client, procs):
    """autostart:=false: every transition through ~/change_state, the state through ~/get_state;
    deactivate holds the simulation, activate goes on from there; shutdown ends the process."""
    from sensor_msgs.msg import JointState

    # a writer history of 1000: the client gets every message, the first one after activation too
    node = start_node("-p", "qos_overrides./wheel_torque/left.publisher.depth:=1000",
                      params={"autostart": "false", "realtime_priority": "50"}, ready=False)
    node.wait_for("waiting for configure and activate", timeout=40)
    assert client.lifecycle_state() == "unconfigured"
    names = dict(client.node.get_topic_names_and_types())
    assert "/wheel_torque/left" not in names and "/joint_states" not in names  # nothing advertised yet
    # a transition this state has not, asked by id as a supervisor does: refused, and answered
    # (rclpy's own service raised inside the callback: no answer, the caller waited for ever)
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState

    for tid in (Transition.TRANSITION_ACTIVATE, 99):
        req = ChangeState.Request(transition=Transition(id=tid))
        assert not client.call(ChangeState, "/driveline_node/change_state", req).success
    assert not client.change_state("bogus")
    assert client.lifecycle_state() == "unconfigured"
    # the node logs the refusal before it answers, but this process reads its stderr in another
    # thread: wait for the line (on a loaded machine the answers overtook the reader, clone3 run)
    node.wait_for("transition 3 is not possible from unconfigured (possible: configure [1], shutdown [5])",
                  timeout=10)
    client.watch_diagnostics()
    got: list = []
    client.node.create_subscription(WrenchStamped, "wheel_torque/left", got.append, 1000)
    joints: list = []
    client.node.create_subscription(JointState, "joint_states", joints.append, 10)

    assert client.change_state("configure") and client.lifecycle_state() == "inactive"
    # the rig tools say why a managed node publishes nothing
    listen = procs.start(rig_cmd() + ["listen", "--wait", "3", "--duration", "30"])
    assert listen.wait(timeout=40) == 2, listen.stderr
    assert "/driveline_node is on the graph but inactive" in listen.stderr and "Traceback" not in listen.stderr
    assert got == []  # configured, not active: no outputs
    assert client.change_state("activate") and client.lifecycle_state() == "active"
    client.spin_until(lambda: len(got) >= 100 and len(joints) >= 5, 15, "outputs once active")
    assert client.change_state("deactivate") and client.lifecycle_state() == "inactive"
    t_deactivated = time.time()  # the outputs are stamped with this clock (the system clock)
    client.wait_diagnostics(2, timeout=10)
    _, msg, d = client.latest_status(": pacing")
    assert d["lifecycle_state"] == "inactive" and "activate to run" in msg
    held = fnum(d["sim_time_s"])
    client.wait_diagnostics(1, timeout=10)
    assert fnum(client.latest_status(": pacing")[2]["sim_time_s"]) == held  # state held while inactive
    t_activate = time.time()
    assert client.change_state("activate")

    def stamp(m):
        return m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec

    client.spin_until(lambda: sum(stamp(m) > t_activate for m in got) >= 100, 15, "outputs after re-activation")
    # (by stamps: a loaded client may still be taking messages published before the deactivation)
    assert not [stamp(m) for m in got if t_deactivated < stamp(m) < t_activate]  # no outputs while inactive
    # simulated time goes on from where it was held: the first tick after the activation is one
    # period on (neither the pause nor the activation's own time is simulated), stamped by the clock
    t_first = min(stamp(m) for m in got if stamp(m) > t_activate)
    client.wait_diagnostics(1, timeout=10)
    _, _, d = client.latest_status(": pacing")
    assert t_first - fnum(d["sim_epoch_s"]) == pytest.approx(held + 0.001, abs=1.5e-5), (t_first, d, held)
    assert fnum(d["sim_time_s"]) > held
    # realtime_priority:=50 (this machine permits SCHED_FIFO to root) applied, the choice logged once
    log = [ln for ln in node.stderr.splitlines() if "scheduling:" in ln]
    assert len(log) == 1, log
    assert d["sched_pacing_thread"] in ("SCHED_FIFO 50", ) or "refused" in d["sched_pacing_thread"]
    assert client.change_state("deactivate") and client.change_state("cleanup")
    assert client.lifecycle_state() == "unconfigured"
    client.spin(0.5)
    assert "/wheel_torque/left" not in {t for t, _ in client.node.get_topic_names_and_types()
                                        if client.node.count_publishers(t) > 0}
    assert client.change_state("shutdown")
    assert node.wait(timeout=20) == 0, node.stderr
    assert "Traceback" not in node.stderr
    assert "participant outlived" not in node.stderr, node.stderr  # see test_clean_shutdown_on_signal


def test_outputs_reliable_with_qos_overrides(start_node, client):
    """A subscriber written the usual way (depth 10, reliable) and a sensor-data one both
    receive; qos_overrides.<topic>.publisher.reliability turns one output best effort."""
    from rclpy.qos import QoSProfile

    node = start_node("-p", "qos_overrides./wheel_torque/right.publisher.reliability:=best_effort",
                      "-p", "qos_overrides./wheel_torque/left.publisher.durability:=transient_local")
    # a policy the outputs do not take is said, not ignored without a word
    assert ("qos_overrides./wheel_torque/left.publisher.durability not applied: the outputs take "
            "qos_overrides./wheel_torque/left.publisher.<history|reliability|depth>") in node.stderr
    usual, sensor, usual_r, sensor_r = [], [], [], []
    client.node.create_subscription(WrenchStamped, "wheel_torque/left", usual.append, 10)
    client.node.create_subscription(WrenchStamped, "wheel_torque/left", sensor.append, qos_profile_sensor_data)
    client.node.create_subscription(WrenchStamped, "wheel_torque/right", usual_r.append, QoSProfile(depth=10))
    client.node.create_subscription(WrenchStamped, "wheel_torque/right", sensor_r.append, qos_profile_sensor_data)
    client.spin_until(lambda: len(usual) >= 50 and len(sensor) >= 50 and len(sensor_r) >= 50, 15,
                      "wheel torques on default-QoS and sensor-data subscriptions")
    assert usual_r == []  # a reliable subscription does not match the overridden best-effort publisher
    info = {t: client.node.get_publishers_info_by_topic(t)[0].qos_profile.reliability
            for t in ("/wheel_torque/left", "/wheel_torque/right", "/joint_states")}
    assert info == {"/wheel_torque/left": ReliabilityPolicy.RELIABLE,
                    "/wheel_torque/right": ReliabilityPolicy.BEST_EFFORT,
                    "/joint_states": ReliabilityPolicy.RELIABLE}


JOINT_STATE_PUBLISHER = """
import time, rclpy
from sensor_msgs.msg import JointState
rclpy.init()
n = rclpy.create_node("joint_state_publisher")
p = n.create_publisher(JointState, "joint_states", 10)
print("joint_state_publisher up", flush=True)
while True:
    p.publish(JointState(name=["steering"], position=[0.0]))
    rclpy.spin_once(n, timeout_sec=0.05)
"""


def test_shared_joint_states_frame_prefix_and_integer_parameter(start_node, client, procs):
    """Another /joint_states publisher (joint_state_publisher, ros2_control) does not stop the
    node nor make its diagnostics ERROR; frame_prefix and joint_states_topic apply; an
    integer for joint_states_rate_hz through the parameter service is taken as the double."""
    from sensor_msgs.msg import JointState

    other = procs.start([sys.executable, "-c", JOINT_STATE_PUBLISHER])
    other.wait_for("joint_state_publisher up", timeout=30)
    node = start_node(params={"frame_prefix": "rig1/"})
    client.watch_diagnostics()
    got: list = []
    client.node.create_subscription(WrenchStamped, "wheel_torque/right", got.append, 10)
    joints: list = []
    client.node.create_subscription(JointState, "joint_states", joints.append, 50)
    client.spin_until(lambda: len(got) > 5 and any(m.name and m.name[0] == "J1" for m in joints), 15,
                      "outputs beside the other joint_states publisher")
    assert got[-1].header.frame_id == "rig1/wheel_front_right"
    client.wait_diagnostics(2, timeout=10)
    lvl, msg, d = client.latest_status(": pacing")
    assert lvl != ERROR and d["duplicate"] == "", (msg, d)
    assert client.node.count_publishers("/joint_states") == 2
    res = _set_param(client, "joint_states_rate_hz", 50)  # an INTEGER, as `ros2 param set ... 50` sends
    assert res.successful, res.reason
    client.wait_diagnostics(2, timeout=10)
    assert fnum(client.latest_status(": pacing")[2]["joint_states_rate_hz"]) == 50.0
    assert node.alive() and "Traceback" not in node.stderr


def test_joint_states_topic_parameter(start_node, client):
    from sensor_msgs.msg import JointState

    start_node(params={"joint_states_topic": "rig_joints"})
    joints: list = []
    client.node.create_subscription(JointState, "rig_joints", joints.append, 10)
    client.spin_until(lambda: len(joints) >= 3, 15, "joint_states on rig_joints")
    assert "/joint_states" not in dict(client.node.get_topic_names_and_types())


def test_repeated_sigint_during_shutdown_is_clean(start_node):
    """Ctrl-C pressed again while the node shuts down (issue #21 item 13): exit 0, one summary,
    no KeyboardInterrupt traceback."""
    node = start_node()
    time.sleep(0.5)
    os.kill(node.pid, signal.SIGINT)
    for _ in range(15):  # more SIGINTs all through the shutdown (on main one in ~8 gave a traceback)
        time.sleep(0.015)
        try:
            os.kill(node.pid, signal.SIGINT)
        except ProcessLookupError:
            break
    assert node.wait(timeout=15) == 0, node.stderr
    assert "Traceback" not in node.stderr and "KeyboardInterrupt" not in node.stderr
    assert node.stderr.count("shut down after") == 1
