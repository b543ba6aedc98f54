"""Pure parts of ros_driveline (no processes): validation, queue, tick statistics, CLI dispatch."""
from __future__ import annotations

import ast
import struct
import math
import sys
from pathlib import Path

import pytest

from ros_driveline.inputs import InputChannel, InputQueue, Throttle, check_value
from ros_driveline.pacing import TickStats, percentile

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("raw,reason", [(math.nan, "nan"), (math.inf, "infinite"), (-math.inf, "infinite"),
                                        (1.0000001, "out_of_range"), (-1e-9, "out_of_range"),
                                        ("0.5", "wrong_type"), (None, "wrong_type"), (True, "wrong_type")])
def test_check_value_rejects(raw, reason):
    assert check_value(raw) == (None, reason)


def test_channel_keeps_last_good_and_counts():
    ch = InputChannel("throttle")
    assert ch.stale(10.0, 0.1) and ch.age_s(10.0) is None
    assert ch.offer(0.4, 1.0) is None
    assert ch.offer(math.nan, 1.1) == "nan" and ch.offer(2.0, 1.2) == "out_of_range"
    assert ch.value == 0.4 and ch.stamp_s == 1.0 and ch.rejected_total == 2
    assert not ch.stale(1.05, 0.1) and ch.stale(1.2, 0.1)


def test_queue_pops_in_order_up_to_time():
    q = InputQueue()
    q.push(1.0, clutch_pedal=1.0)
    q.push(2.0, throttle=0.5)
    q.push(1.5, throttle=0.7)  # out-of-order stamp is held at the previous one
    assert q.newest_stamp_s == 2.0
    assert [s for s, *_ in q.pop_until(1.9)] == [1.0]
    assert [s for s, *_ in q.pop_until(5.0)] == [2.0, 2.0] and len(q) == 0


def test_throttle_limits_rate():
    th = Throttle(1.0)
    assert th.ready("a", 0.0) and not th.ready("a", 0.5) and th.ready("b", 0.5)
    assert th.ready("a", 1.0) and th.take_suppressed("a") == 1


def test_tick_stats_counts_overruns_late_ticks_and_jitter():
    st = TickStats(period_s=0.001)
    t = 0.0
    for i in range(100):
        compute = 0.0015 if i == 50 else 0.0001
        st.tick(t, t + compute, 0.001)
        t += 0.001 if i != 70 else 0.005  # one tick 4 ms late
    w = st.window(t)
    assert st.overruns == 1 and st.late_ticks == 1
    assert st.caught_up_s == pytest.approx(0.004)
    assert w["jitter_max_ms"] == pytest.approx(4.0) and w["jitter_p50_ms"] == pytest.approx(0.0, abs=1e-9)
    assert w["real_time_factor"] == pytest.approx(0.1 / 0.104, rel=0.02)
    assert st.window(t + 1.0)["overruns_window"] == 0.0  # a new window


def test_percentile_nearest_rank():
    assert percentile([3.0, 1.0, 2.0, 4.0], 50) == 2.0 and percentile([1.0, 2.0], 99) == 2.0
    assert math.isnan(percentile([], 50))


def rig_main(argv: list[str]) -> int:
    """`driveline rig ...` as sim_core.cli.main runs it (without the installed entry points)."""
    import argparse

    from sim_core.cli import CommandError

    from ros_driveline import rig

    parser = argparse.ArgumentParser(prog="driveline")
    rig.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except CommandError as exc:
        print(f"driveline {args.command}: error: {exc}", file=sys.stderr)
        return 2


def test_rig_is_a_registered_driveline_command():
    from importlib.metadata import entry_points

    eps = {ep.name: ep.value for ep in entry_points(group="driveline.commands")}
    assert eps.get("rig") == "ros_driveline.rig:register"


def test_rig_via_can_without_can_bridge_exits_2(monkeypatch, capsys):
    # import fails, however it is written (the CAN tests may have imported it already)
    monkeypatch.setitem(sys.modules, "can_bridge", None)
    monkeypatch.setitem(sys.modules, "can_bridge.rig", None)
    assert rig_main(["rig", "snap-start", "--via", "can", "--interface", "virtual", "--channel", "x"]) == 2
    assert "can_bridge.rig" in capsys.readouterr().err
    assert rig_main(["rig", "listen", "--via", "can"]) == 2


def test_rig_rejects_bad_arguments(capsys):
    assert rig_main(["rig", "snap-start", "--hold", "-1"]) == 2
    assert rig_main(["rig", "snap-start", "--throttle", "1.5"]) == 2
    assert rig_main(["rig", "listen", "--duration", "0"]) == 2


def test_launch_file_is_standard():
    src = (REPO / "launch" / "driveline.launch.py").read_text()
    tree = ast.parse(src)
    assert any(isinstance(n, ast.FunctionDef) and n.name == "generate_launch_description" for n in tree.body)
    assert "package=\"ros_driveline\"" in src and "executable=\"driveline_node\"" in src
    assert "driveline_params.yaml" in src


def test_params_yaml_matches_declared_parameters():
    import yaml

    from ros_driveline.parameters import SPECS

    data = yaml.safe_load((REPO / "config" / "driveline_params.yaml").read_text())
    params = data["/**"]["ros__parameters"]
    assert set(params) <= set(SPECS)
    assert set(SPECS) - set(params) == {"initial_engine_speed_rpm"}  # every other one, with its default
    for name, value in params.items():
        default = SPECS[name].default
        assert type(value) is type(default), name  # a float stays a float (rclpy types are strict)
        assert value == default, name


def test_package_xml_is_valid_ament_python():
    import warnings

    catkin_pkg = pytest.importorskip("catkin_pkg.package")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # an e-mail catkin_pkg dislikes only warns: make it fail
        pkg = catkin_pkg.parse_package(str(REPO / "package.xml"))
        pkg.validate()
    assert pkg.name == "ros_driveline" and pkg.package_format == 3
    assert pkg.get_build_type() == "ament_python"
    deps = {d.name for d in pkg.exec_depends}
    assert {"rclpy", "std_msgs", "geometry_msgs", "sensor_msgs", "diagnostic_msgs"} <= deps
    import tomllib

    version = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["version"]
    assert pkg.version == version
    assert (REPO / "resource" / "ros_driveline").is_file()
    assert "install_scripts=$base/lib/ros_driveline" in (REPO / "setup.cfg").read_text()


def test_wrench_wire_bytes_decode_as_the_message():
    from geometry_msgs.msg import WrenchStamped
    from rclpy.serialization import deserialize_message, serialize_message

    from ros_driveline.wire import WrenchStampedWire

    for frame in ("wheel_front_left", "wheel_front_right", "a", "abcdefg"):  # every padding length
        t = 1797401218.123456789
        b = WrenchStampedWire(frame).pack(t, -2345.5, 1903.25)
        m = deserialize_message(b, WrenchStamped)
        assert m.header.frame_id == frame and m.header.stamp.sec == 1797401218
        assert abs(m.header.stamp.nanosec - 123456789) <= 200  # float seconds: ~0.2 us at 1.8e9 s
        assert (m.wrench.force.x, m.wrench.torque.y) == (-2345.5, 1903.25)
        assert (m.wrench.force.y, m.wrench.force.z, m.wrench.torque.x, m.wrench.torque.z) == (0.0,) * 4
        assert len(b) == len(serialize_message(m))  # the layout rmw_fastrtps writes


def test_params_file_checks(tmp_path):
    from ros_driveline.startup import params_file_error

    def err(text):
        p = tmp_path / "p.yaml"
        p.write_text(text)
        return params_file_error(["driveline_node", "--ros-args", "--params-file", str(p)])

    assert params_file_error(["x", "--ros-args", "--params-file", str(REPO / "config" / "driveline_params.yaml")]) is None
    assert err("/ns:\n  driveline_node:\n    ros__parameters: {pacing: lockstep}\n") is None  # nested namespace
    assert "no such file" in params_file_error(["x", "--ros-args", "--params-file", str(tmp_path / "nope.yaml")])
    assert err("a:\n  b: [1\n").startswith(f"--params-file {tmp_path / 'p.yaml'}:3: not valid YAML")
    # the guarded loader: an alias bomb, a deep nesting and a key given twice are one line
    bomb = "a: &a [x, x, x, x, x, x, x, x, x, x]\n" + "".join(
        f"{c}: &{c} [{', '.join(['*' + p] * 10)}]\n" for p, c in zip("abcdefgh", "bcdefghi"))
    assert "more than" in err(bomb)
    assert "nested too deeply" in err("a: " + "[" * 5000 + "]" * 5000 + "\n")
    assert "duplicate key '/**'" in err("/**:\n  ros__parameters: {a: 1}\n/**:\n  ros__parameters: {b: 2}\n")
    assert "is not a mapping" in err("/**:\n  ros__parameters: 3\n")
    assert "not a node name" in err("/**: 3\n")
    assert "needs a file name" in params_file_error(["x", "--ros-args", "--params-file"])
    assert params_file_error(["x", "--params-file", "nope"]) is None  # not a ROS argument: rclpy's business


def test_unknown_parameters_lists_only_strangers():
    from ros_driveline.startup import unknown_parameters

    got = unknown_parameters({"pacing": 1, "use_sim_time": 1, "qos_overrides./x.publisher.depth": 1, "pacnig": 1},
                             ["pacing"])
    assert got == ["pacnig"]


def test_taken_by_tick_group_keeps_subscriptions_out_of_the_executor(ros_env):
    """The executor never runs (or waits on) the node's input subscriptions; take works."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions
    from std_msgs.msg import Float64

    from ros_driveline.node import TakenByTick

    ctx = Context()
    rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    try:
        n = rclpy.create_node("taken_by_tick_test", context=ctx)
        called = []
        sub = n.create_subscription(Float64, "tbt", called.append, 10, callback_group=TakenByTick())
        pub = n.create_publisher(Float64, "tbt", 10)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(n)
        for _ in range(20):
            pub.publish(Float64(data=0.5))
            ex.spin_once(timeout_sec=0.02)
        assert called == []
        with sub.handle:
            taken = sub.handle.take_message(sub.msg_type, False)
        assert taken is not None and taken[0].data == 0.5 and "received_timestamp" in taken[1]
        ex.shutdown()
        n.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


def test_urdf_describes_the_wheel_frames():
    import xml.etree.ElementTree as ET

    from sim_core import INERTIAS

    from ros_driveline.node import FRAME_LEFT, FRAME_RIGHT

    root = ET.parse(REPO / "urdf" / "driveline.urdf").getroot()
    links = {e.get("name") for e in root.iter("link")}
    assert {"base_link", FRAME_LEFT, FRAME_RIGHT} <= links
    joints = {e.get("name"): e for e in root.iter("joint")}
    for side, frame in (("L", FRAME_LEFT), ("R", FRAME_RIGHT)):
        j = joints[f"J9{side}"]  # named as the joint_states entry, so robot_state_publisher turns it
        assert f"J9{side}" in INERTIAS and j.get("type") == "continuous"
        assert j.find("parent").get("link") == frame and j.find("axis").get("xyz") == "0 1 0"
        mount = [e for e in joints.values() if e.find("child").get("link") == frame]
        assert len(mount) == 1 and mount[0].get("type") == "fixed"  # the wrench frame does not rotate
    for j in joints.values():
        assert j.find("parent").get("link") in links and j.find("child").get("link") in links


def test_package_xml_names_real_rosdep_keys():
    import catkin_pkg.package

    pkg = catkin_pkg.package.parse_package(str(REPO / "package.xml"))
    deps = {d.name for d in pkg.exec_depends}
    # rosdistro rosdep/python.yaml keys for the PyPI dependencies that have one
    assert {"python3-numba", "python3-can", "python3-cantools-pip", "python3-rosbags-pip", "mcap-ros2-support",
            "python3-numpy", "python3-scipy", "python3-yaml", "python3-matplotlib", "python3-tqdm"} <= deps
    assert "python-can-remote" in (REPO / "package.xml").read_text()  # named as having no key


def test_float64_wire_decoding():
    import math

    from rclpy.serialization import serialize_message
    from std_msgs.msg import Float64

    from ros_driveline.wire import float64_data

    for v in (0.0, 0.5, 1.0, -0.2, math.inf, 1e300):
        assert float64_data(serialize_message(Float64(data=v))) == v
    assert math.isnan(float64_data(serialize_message(Float64(data=math.nan))))
    assert float64_data(b"\x00\x00\x00\x00" + struct.pack(">d", 0.25)) == 0.25  # big-endian CDR
    with pytest.raises(ValueError):
        float64_data(b"\x00\x01\x00\x00\x01")


def test_gc_control_freezes_and_collects_only_between_ticks_with_slack():
    import gc

    from ros_driveline.gcctl import GcControl

    was_enabled = gc.isenabled()
    g = GcControl(min_slack_s=0.0004, force_factor=20)
    try:
        g.start()
        assert not gc.isenabled() and gc.get_freeze_count() > 0 and g.frozen == gc.get_freeze_count()
        assert g.status()["gc_mode"] == "frozen, collected between ticks"

        class Cycle:
            pass

        def garbage(n):
            for _ in range(n):
                a, b = Cycle(), Cycle()
                a.b, b.a = b, a  # reference cycles: only the cyclic collector frees them

        garbage(2000)
        assert g.due() >= 0
        assert g.between_ticks(0.0001) == 0.0 and sum(g.collections) == 0  # no time before the next tick
        g.between_ticks(0.0008)  # time enough: the due generation is collected
        assert sum(g.collections) == 1 and g.collected >= 2 and g.due() == -1
        garbage(25 * g.threshold[0])  # a backlog past force_factor x threshold is collected anyway
        g.between_ticks(0.0)
        assert g.forced == 1 and sum(g.collections) == 2
        st = g.status()
        assert st["gc_collections_gen0"] + st["gc_collections_gen1"] + st["gc_collections_gen2"] == 2
        assert st["gc_max_ms"] >= 0.0 and st["gc_frozen_objects"] > 0
    finally:
        g.stop()
        gc.unfreeze()
        if not was_enabled:
            gc.disable()
    assert gc.isenabled() or not was_enabled


def test_simulator_hub_values_and_saved_record_equal_output():
    from sim_core import InitialCondition, Simulator, load_params

    s = Simulator(load_params(), InitialCondition(engine_speed_rpm=800.0))
    s.set_inputs(clutch_pedal=0.0, throttle=0.5)
    for t in (0.01, 0.2, 0.5):
        assert s.advance_to(t, output=False) is None
        o = s.output()
        assert s.hub_values() == (o.time_s, o.tyre_force_lh_n, o.tyre_force_rh_n,
                                  o.driveshaft_torque_lh_nm, o.driveshaft_torque_rh_nm)
        saved = s.copy_record()
        s.advance_to(t + 0.05)
        assert s.output(saved) == o


def test_parameters_coerce_integers_for_doubles_and_check_choices():
    from rclpy.parameter import Parameter

    from ros_driveline import parameters as P

    assert P.coerced("joint_states_rate_hz", 50) == 50.0 and isinstance(P.coerced("joint_states_rate_hz", 50), float)
    assert P.coerced("realtime_priority", 50.0) == 50 and P.coerced("realtime_priority", 50.5) is None
    assert P.coerced("pacing", 3) is None and P.coerced("autostart", 1) is None
    out = P.pre_set([Parameter("joint_states_rate_hz", value=50), Parameter("pacing", value="lockstep")])
    assert out[0].type_ == Parameter.Type.DOUBLE and out[0].value == 50.0 and out[1].value == "lockstep"
    assert "must be one of" in P.check("pacing", "warp") and P.check("pacing", "lockstep") is None
    values = {n: (800.0 if s.default is None else s.default) for n, s in P.SPECS.items()}
    cfg, errors = P.config(values)
    assert errors == [] and cfg.period_s == 0.001 and cfg.realtime_priority == 0 and cfg.frame_prefix == ""
    cfg, errors = P.config({**values, "input_source": "usb", "joint_states_topic": " "})
    assert cfg is None and len(errors) == 2
    # defaults a desktop user expects: normal scheduling, reliable outputs (node.output_qos), autostart
    assert P.SPECS["realtime_priority"].default == 0 and P.SPECS["autostart"].default is True


def test_deadlines_skip_whole_missed_periods():
    from ros_driveline.pacing import Deadlines

    t = [0.0]
    d = Deadlines(0.001, clock=lambda: t[0], sleep=lambda s: t.__setitem__(0, t[0] + s))
    d.wait()
    assert t[0] == pytest.approx(0.001)
    assert d.advance() == pytest.approx(-0.001)  # on time: a period left
    t[0] = 0.0055  # the tick took 3.5 periods
    behind = d.advance()
    # two deadlines skipped; the next one (0.5 ms ago) is a tick at once that catches up
    assert behind == pytest.approx(0.0025) and d.skipped == 2 and d.next_s == pytest.approx(0.005)
    r = Deadlines(0.001, clock=lambda: t[0], sleep=lambda s: None, rephase=True)  # can-sim's rule
    t[0] = 0.010
    assert r.advance() > 0.001 and r.next_s == pytest.approx(0.010)  # the grid restarts from now
    with pytest.raises(ValueError):
        Deadlines(0.0)


def test_live_simulation_holds_over_a_pause_and_applies_inputs_at_their_stamps():
    from sim_core import Simulator, load_params

    from ros_driveline.live_sim import LiveSimulation

    live = LiveSimulation(Simulator(load_params()), period_s=0.001)
    assert live.advance(100.0) == 0.0 and live.epoch_s == 100.0
    live.offer("throttle", 0.5, 100.0004)
    live.offer("throttle", 0.6, 100.0005)  # newest of the tick wins, the other is coalesced
    live.offer("clutch_pedal", float("nan"), 100.0005)
    live.end_offers()
    assert live.coalesced["throttle"] == 1 and live.inputs["clutch_pedal"].rejected_total == 1
    assert live.advance(100.001) == pytest.approx(0.001, abs=1e-5)
    assert live.sim.inputs[1] == 0.6
    live.offer("throttle", 0.1, 100.0003)  # older than the applied sample: dropped
    assert live.reordered_inputs == 1
    held = live.sim.time_s
    live.offer("throttle", 0.7, 150.0)  # received while paused: acts when the simulation goes on
    live.resume()  # ~100 s paused, and the first tick after it late: neither is simulated
    live.end_offers()
    assert live.advance(200.0123) == pytest.approx(0.001, abs=1e-5)  # one period on from the held state
    assert live.sim.time_s == pytest.approx(held + 0.001, abs=1e-5) and live.sim.inputs[1] == 0.7
    assert live.hub_values()[0] == pytest.approx(200.0123, abs=1e-9)  # stamped with the clock
    assert live.advance(200.0133) == pytest.approx(0.001, abs=1.5e-5)  # then with the clock (one 10 us step)
    live.reset()
    assert live.epoch_s is None and live.sim.time_s == 0.0
    assert live.advance(300.0) == 0.0 and live.epoch_s == 300.0  # after a reset the next tick is time 0


def test_lockstep_holds_over_a_pause():
    """lockstep: the first input after a pause acts at the held simulated time (the pause and
    the inputs' silence are not simulated), as the first input of all defines time 0."""
    from sim_core import Simulator, load_params

    from ros_driveline.live_sim import LiveSimulation

    live = LiveSimulation(Simulator(load_params()), period_s=0.001, lockstep=True)
    for stamp in (50.0, 50.02):
        live.offer("throttle", 0.3, stamp)
        live.end_offers()
        live.advance(stamp)
    assert live.epoch_s == 50.0 and live.sim.time_s == pytest.approx(0.02, abs=1e-5)
    live.resume()
    assert live.advance(80.0) is None  # no input since: nothing to advance to
    live.offer("throttle", 0.4, 90.0)  # 40 s later
    live.end_offers()
    live.advance(90.0)
    assert live.sim.time_s == pytest.approx(0.02, abs=1e-5) and live.epoch_s == pytest.approx(89.98)
    live.offer("throttle", 0.5, 90.01)
    live.end_offers()
    assert live.advance(90.01) == pytest.approx(0.01, abs=1e-5) and live.sim.inputs[1] == 0.5



def test_worker_ticks_every_clock_step_of_a_burst():
    """use_sim_time: /clock values that arrive together (a late publisher catching up) give a
    tick each, at each value; repeats and values inside the current period give none."""
    from ros_driveline.worker import Worker

    ticks: list[float] = []

    class Clock:  # ClockWaiter's interface: the values that came during the wait
        # what /clock queued before the ticks started: only the newest value gives a tick
        batches = [[200_000, 500_000, 700_000], [1_000_000, 2_000_000, 3_000_000], [3_000_000, 3_500_000], [],
                   [4_000_000]]

        def wait(self, timeout_s):
            return self.batches.pop(0) if self.batches else []

    class Executor:
        def spin_once(self, timeout_sec=0.0):
            pass

    w = Worker(Executor(), tick=ticks.append, between=lambda s: None, diagnostics=lambda: None,
               prepare=lambda: None, warn=lambda k, t: None, is_ok=lambda: True)
    w.start_ticking(0.001, Clock())
    for _ in range(5):
        w._sim_clock(0.0)
    assert ticks == pytest.approx([0.0007, 0.001, 0.002, 0.003, 0.004])


def test_qos_override_problems():
    """The node's own topics only; a value rclpy refuses or takes without effect is an error, a
    policy the node does not override a warning; other nodes' overrides are not its business."""
    from ros_driveline.parameters import qos_override_problems

    out, inp = ["/rig1/wheel_torque/left", "/rig1/joint_states"], ["/rig1/throttle"]
    q = "qos_overrides./rig1/wheel_torque/left.publisher."
    errors, warnings = qos_override_problems({
        q + "reliability": "BEST_EFFORT", q + "history": "keep_all", q + "depth": 1,  # fine
        "qos_overrides./rig1/joint_states.publisher.depth": True,  # a bool is no depth
        "qos_overrides./rig1/joint_states.publisher.reliability": "fast",
        q + "durability": "transient_local",  # not overridable: said
        "qos_overrides./rig1/throttle.subscription.depth": 5,  # the inputs' QoS is fixed: said
        "qos_overrides./wheel_torque/left.publisher.reliability": "zzz",  # another namespace's topic
        "publish_rate_hz": 500.0}, out, inp)
    assert len(errors) == 2 and "depth = True" in errors[0] and "reliability = 'fast'" in errors[1], errors
    assert len(warnings) == 2 and "throttle.subscription.depth not applied" in warnings[0]
    assert "durability not applied" in warnings[1]


class _FakeGraph:
    """A node's view of the graph over (fake) time: events[i] = (t, nodes, topics, publishers
    on the own topic) from time t on."""

    def __init__(self, clock, events):
        self.clock, self.events = clock, events

    def _now(self):
        return [e for e in self.events if e[0] <= self.clock.t][-1]

    def get_name(self):
        return "driveline_node"

    def get_namespace(self):
        return "/"

    def get_fully_qualified_name(self):
        return "/driveline_node"

    def get_node_names_and_namespaces(self):
        return [(n, "/") for n in self._now()[1]]

    def get_topic_names_and_types(self):
        return [(t, ["x"]) for t in self._now()[2]]

    def count_publishers(self, topic):
        return self._now()[3]


class _FakeClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t

    def sleep(self, dt):
        self.t += dt


def _refusal(events, **kw):
    from ros_driveline.single_source import startup_refusal

    clock = _FakeClock()
    node = _FakeGraph(clock, events)
    out = startup_refusal(node, ["/wheel_torque/left"], kw.pop("until", 3.0), 1, sleep=clock.sleep, clock=clock,
                          **kw)
    return out, clock.t


ME = ("driveline_node",)


def test_startup_refusal_a_lone_node_starts_after_the_window():
    out, t = _refusal([(0.0, ME, ("/wheel_torque/left",), 1)], quiet_s=1.5, cap_monotonic=15.0)
    assert out is None and 3.0 <= t < 3.2


def test_startup_refusal_waits_while_the_graph_fills_in():
    """A loaded machine: other participants show up at 2.8 s, the duplicate's publisher at 4 s
    (past the 3 s window): still refused, since the graph was still changing."""
    events = [(0.0, ME, ("/wheel_torque/left",), 1), (2.8, ME + ("test_client",), ("/wheel_torque/left", "/rosout"), 1),
              (4.0, ME + ("test_client", "driveline_node_b"), ("/wheel_torque/left", "/rosout"), 2)]
    out, t = _refusal(events, quiet_s=1.5, cap_monotonic=15.0)
    assert out is not None and "2 publishers on /wheel_torque/left" in out and 4.0 <= t < 4.7
    # without the quiet rule (the node before): it ran on beside the other one
    out, t = _refusal(events, quiet_s=0.0)
    assert out is None and t < 3.1


def test_startup_refusal_graph_that_never_settles_is_bounded():
    events = [(i * 0.5, ME + tuple(f"n{j}" for j in range(i)), ("/wheel_torque/left",), 1) for i in range(100)]
    out, t = _refusal(events, quiet_s=1.5, cap_monotonic=15.0)
    assert out is None and 15.0 <= t < 15.2
