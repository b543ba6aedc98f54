"""`bag record` and `rig listen` refuse to record when a topic has two publishers
(two simulators would be mixed in one recording; issue 9, item 14). Two stand-in
publishers in this process; DDS on localhost in a claimed domain (bags range 70-99)."""
from __future__ import annotations

import os
import subprocess
import sys
import threading
import time

import pytest

pytest.importorskip("rclpy")

from .bag_helpers import REPO  # noqa: E402
from .test_live import _claim_domains  # noqa: E402

pytestmark = [pytest.mark.ros]


@pytest.fixture(scope="module")
def two_publishers():
    (domain, lock), = _claim_domains(1)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    for k in ("FASTRTPS_DEFAULT_PROFILES_FILE", "ROS_STATIC_PEERS", "ROS_LOCALHOST_ONLY"):
        env.pop(k, None)
    saved = dict(os.environ)
    os.environ.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import JointState

    from sim_core import INERTIAS

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    nodes, pubs = [], []
    for k in range(2):  # two "simulators" with the same name: what a second driveline_node looks like
        n = rclpy.create_node("driveline_node", context=ctx)
        nodes.append(n)
        pubs.append((n.create_publisher(WrenchStamped, "wheel_torque/left", qos_profile_sensor_data),
                     n.create_publisher(WrenchStamped, "wheel_torque/right", qos_profile_sensor_data),
                     n.create_publisher(JointState, "joint_states", qos_profile_sensor_data)))
    stop = threading.Event()

    def run():
        js = JointState(name=list(INERTIAS), position=[0.0] * 13, velocity=[0.0] * 13, effort=[0.0] * 13)
        while not stop.is_set():
            for left, right, joints in pubs:
                left.publish(WrenchStamped())
                right.publish(WrenchStamped())
                joints.publish(js)
            time.sleep(0.01)

    ex = SingleThreadedExecutor(context=ctx)
    for n in nodes:
        ex.add_node(n)
    th = threading.Thread(target=run, daemon=True)
    th.start()
    try:
        yield env
    finally:
        stop.set()
        th.join(2)
        ex.shutdown()
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)
        os.environ.clear()
        os.environ.update(saved)
        lock.close()


def _run(args, env, timeout=60) -> subprocess.CompletedProcess:
    exe = os.path.join(os.path.dirname(sys.executable), "driveline")
    return subprocess.run([exe, *args], env=env, capture_output=True, text=True, timeout=timeout, cwd=REPO)


def test_bag_record_refuses_two_publishers(two_publishers, tmp_path):
    out = tmp_path / "mixed"
    r = _run(["bag", "record", str(out), "--duration", "3", "--wait", "15", "--outputs-only"], two_publishers)
    assert r.returncode == 2, r.stderr
    assert "more than one publisher per topic" in r.stderr and "2 publishers" in r.stderr
    assert "Traceback" not in r.stderr
    assert not out.exists()  # nothing half-written left behind


def test_rig_listen_refuses_two_publishers(two_publishers):
    r = _run(["rig", "listen", "--duration", "5", "--wait", "15"], two_publishers)
    assert r.returncode == 2, r.stderr
    assert "more than one publisher per topic" in r.stderr and "/wheel_torque/left has 2 publishers" in r.stderr
