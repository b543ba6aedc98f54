"""The ROS node with input_source:=can: pedal frames from CAN drive it; its wheel
torques come back as WFT frames on CAN and on the ROS topics."""
from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from can_bridge.dbc import Database
from can_bridge.rig import Listener, open_bus, snap_start
from .conftest import REPO, RemoteServer, batch_peaks

rclpy = pytest.importorskip("rclpy")
NODE_EXE = str(Path(sys.executable).parent / "driveline_node")
TOL = 0.05
pytestmark = pytest.mark.ros


def claim_domain():
    for d in range(40, 70):  # the CAN issue's ROS_DOMAIN_ID range
        f = open(f"/tmp/can_bridge_test_domain_{d}.lock", "w")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return d, f
        except OSError:
            f.close()
    pytest.skip("no free ROS_DOMAIN_ID in 40-69")


@pytest.fixture
def ros_env():
    domain, lock = claim_domain()
    env = dict(os.environ)
    for k in ("ROS_STATIC_PEERS", "FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE",
              "ROS_LOCALHOST_ONLY", "RMW_IMPLEMENTATION"):
        env.pop(k, None)
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1",
               PYTHONPATH=os.pathsep.join([str(REPO), *filter(None, [env.get("PYTHONPATH")])]))
    saved = dict(os.environ)
    os.environ.update(env)
    yield env
    os.environ.clear()
    os.environ.update(saved)
    lock.close()


class WheelTorques:
    """rclpy subscriber of wheel_torque/left|right in this process (own context). Like
    `driveline rig listen`, it takes the messages itself from a deep best-effort queue
    (the executor is not woken per message): a sensor-data client (depth 5, a callback
    per message) dropped the peak's samples under load (ROS -20..-30 %, CAN exact)."""

    def __init__(self) -> None:
        from geometry_msgs.msg import WrenchStamped
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions

        from ros_driveline.worker import TakenByTick

        self.context = Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(f"can_test_{os.getpid()}", context=self.context)
        self.ex = SingleThreadedExecutor(context=self.context)
        self.ex.add_node(self.node)
        self.peak = {"lh": 0.0, "rh": 0.0}
        self.n = 0
        qos = QoSProfile(depth=4000, reliability=ReliabilityPolicy.BEST_EFFORT)
        group = TakenByTick()
        self.subs = [(self.node.create_subscription(WrenchStamped, topic, lambda m: None, qos,
                                                    callback_group=group), side)
                     for side, topic in (("lh", "wheel_torque/left"), ("rh", "wheel_torque/right"))]
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._spin, daemon=True)
        self._t.start()

    def _take(self) -> None:
        for sub, side in self.subs:
            with sub.handle:
                while (got := sub.handle.take_message(sub.msg_type, sub.raw)) is not None:
                    self.n += 1
                    v = got[0].wrench.torque.y
                    if abs(v) > abs(self.peak[side]):
                        self.peak[side] = v

    def _spin(self) -> None:
        while not self._stop.is_set():
            self.ex.spin_once(timeout_sec=0.005)  # discovery, graph
            self._take()

    def close(self) -> None:
        self._stop.set()
        self._t.join(5)
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def test_node_input_source_can(ros_env):
    # the installed console script; the module itself while the venv is being reinstalled
    exe = [NODE_EXE] if Path(NODE_EXE).exists() else [sys.executable, "-m", "ros_driveline.node"]
    srv = RemoteServer().start()
    try:
        node = subprocess.Popen([*exe, "--ros-args", "-p", "input_source:=can", "-p", "realtime_priority:=50",  # a HIL rig's setting
                                 "-p", "can_interface:=remote",
                                 "-p", f"can_channel:={srv.url}"], env=ros_env, cwd=REPO, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True, start_new_session=True)
    except BaseException:
        srv.stop()
        raise
    lines: list[str] = []
    threading.Thread(target=lambda: [lines.append(x) for x in node.stdout], daemon=True).start()
    ros = None
    bus = None
    try:
        t_end = time.monotonic() + 40
        while not any("driveline_node ready" in x for x in lines):
            assert node.poll() is None and time.monotonic() < t_end, "".join(lines)
            time.sleep(0.05)
        ros = WheelTorques()
        db = Database()
        bus = open_bus("remote", srv.url)
        listener = Listener(bus, db).start()
        t_end = time.monotonic() + 10
        while listener.good == 0 and time.monotonic() < t_end:
            time.sleep(0.02)
        assert listener.good > 0, "the node sends no WFT frames:\n" + "".join(lines)
        time.sleep(0.5)
        sent = snap_start(bus, db, hold_s=2.0, after_s=1.0)
        time.sleep(0.3)
        listener.stop()
    finally:
        if bus is not None:
            bus.shutdown()
        if ros is not None:
            ros.close()
        if node.poll() is None:
            os.killpg(node.pid, signal.SIGINT)
            try:
                node.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(node.pid, signal.SIGKILL)
                node.wait(5)
                subprocess.run([str(Path(sys.executable).parent / "fastdds"), "shm", "clean"], env=ros_env,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=30)
        srv.stop()
    # batch reference: the rig's history behind 1 s of the initial inputs (the peak
    # does not depend on how long the node idled before: checked in sim_core terms by
    # the same replay with any lead-in >= 0 s)
    t0 = sent["t_monotonic"][0] - 1.0
    t = [0.0] + [x - t0 for x in sent["t_monotonic"]]
    ref = batch_peaks(t, [1.0] + sent["clutch_pedal"], [0.0] + sent["throttle"], until_s=t[-1] + 0.2)
    peaks = listener.peaks(sent["release_monotonic"])
    report = []
    for side in ("lh", "rh"):
        can_pk = peaks[side]["peak_torque_nm"]
        e_can = (can_pk - ref[side]) / ref[side]
        e_ros = (ros.peak[side] - ref[side]) / ref[side]
        report.append(f"node {side}: WFT/CAN {can_pk:.1f}, ROS {ros.peak[side]:.1f}, batch {ref[side]:.1f} N m "
                      f"({100 * e_can:+.2f} % / {100 * e_ros:+.2f} %)")
        assert abs(e_can) < TOL, report[-1]
        assert abs(e_ros) < TOL, report[-1]
    print("\n" + "\n".join(report))
    assert ros.n > 200  # best-effort sensor-data QoS: a loaded machine drops some
