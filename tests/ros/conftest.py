"""Fixtures for the ROS node tests: a private ROS domain, processes that are always
killed, and an rclpy client in the test process.

DDS stays on this machine: every process gets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
and the test run's own ROS_DOMAIN_ID (from the ROS-node range 10-39, claimed with a
file lock so that parallel runs never share one).
"""
from __future__ import annotations

import fcntl
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:  # import the working tree even while the editable install is redone
    sys.path.insert(0, str(REPO))
VENV_BIN = Path(sys.executable).parent
PY = sys.executable
NODE_EXE = str(VENV_BIN / "driveline_node")
DRIVELINE = str(VENV_BIN / "driveline")


def rig_cmd() -> list[str]:
    """`driveline rig`; the module while the editable install is being redone by someone."""
    return [DRIVELINE, "rig"] if Path(DRIVELINE).exists() else [PY, "-m", "ros_driveline.rig"]
DOMAIN_RANGE = range(10, 40)

rclpy = pytest.importorskip("rclpy")


def _claim_domain():
    for d in DOMAIN_RANGE:
        f = open(f"/tmp/ros_driveline_test_domain_{d}.lock", "w")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        return d, f
    pytest.skip("no free ROS_DOMAIN_ID in 10-39 (other test runs hold them all)")


@pytest.fixture(scope="session")
def ros_env():
    """Environment of every ROS process of this test run (also applied to os.environ)."""
    domain, lock = _claim_domain()
    env = dict(os.environ)
    for k in ("ROS_STATIC_PEERS", "FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE",
              "ROS_LOCALHOST_ONLY", "RMW_IMPLEMENTATION"):
        env.pop(k, None)
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1", RCUTILS_COLORIZED_OUTPUT="0")
    saved = dict(os.environ)
    os.environ.clear()
    os.environ.update(env)
    yield env
    os.environ.clear()
    os.environ.update(saved)
    lock.close()


class Proc:
    """A child process whose stdout/stderr lines are collected by reader threads."""

    def __init__(self, args: list[str], env: dict, cwd: str | None = None) -> None:
        self.args = args
        self.p = subprocess.Popen(args, env=env, cwd=cwd or str(REPO), stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True, start_new_session=True)
        self.out: list[str] = []
        self.err: list[str] = []
        self._threads = [threading.Thread(target=self._read, args=(self.p.stdout, self.out), daemon=True),
                         threading.Thread(target=self._read, args=(self.p.stderr, self.err), daemon=True)]
        for t in self._threads:
            t.start()

    @staticmethod
    def _read(stream, sink: list[str]) -> None:
        for line in stream:
            sink.append(line)

    @property
    def pid(self) -> int:
        return self.p.pid

    @property
    def stdout(self) -> str:
        return "".join(self.out)

    @property
    def stderr(self) -> str:
        return "".join(self.err)

    def wait_for(self, text: str, timeout: float = 30.0) -> None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if text in self.stdout or text in self.stderr:
                return
            if self.p.poll() is not None:
                time.sleep(0.2)
                raise AssertionError(f"{self.args[0]} exited ({self.p.returncode}) before printing {text!r}:\n"
                                     f"{self.stdout}\n{self.stderr}")
            time.sleep(0.05)
        raise AssertionError(f"{self.args[0]} did not print {text!r} within {timeout} s:\n{self.stdout}\n{self.stderr}")

    def wait(self, timeout: float) -> int:
        rc = self.p.wait(timeout=timeout)
        for t in self._threads:
            t.join(timeout=2.0)
        return rc

    def exit_code(self, timeout: float) -> int:
        """wait(), but a process still running after ``timeout`` fails with its output."""
        try:
            return self.wait(timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"{self.args} still running after {timeout} s:\n{self.stdout}\n{self.stderr}") from None

    def alive(self) -> bool:
        return self.p.poll() is None


@pytest.fixture
def procs(ros_env):
    """Start processes with ``procs.start(args)``; all are stopped at teardown, even on failure
    (SIGINT, then SIGKILL to the process group after 5 s, then ``fastdds shm clean``)."""
    started: list[Proc] = []

    class Starter:
        env = ros_env

        def start(self, args: list[str], env: dict | None = None, cwd: str | None = None) -> Proc:
            pr = Proc([str(a) for a in args], env or ros_env, cwd)
            started.append(pr)
            return pr

    yield Starter()
    hard = False
    for pr in started:
        if pr.alive():
            try:
                os.killpg(pr.pid, signal.SIGINT)
            except ProcessLookupError:
                pass
    for pr in started:
        try:
            pr.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            hard = True
            try:
                os.killpg(pr.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            pr.p.wait(timeout=5.0)
    if hard:
        subprocess.run([str(VENV_BIN / "fastdds"), "shm", "clean"], env=ros_env,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=30)


@pytest.fixture
def start_node(procs):
    """start_node(*ros_args, params={...}) -> Proc, returned once the node says it is ready."""

    def start(*ros_args: str, params: dict | None = None, exe: str = NODE_EXE, ready: bool = True,
              env: dict | None = None, cwd: str | None = None) -> Proc:
        head = [exe]
        if exe == NODE_EXE and not Path(exe).exists():  # console script mid-reinstall: the module
            head = [PY, "-m", "ros_driveline.node"]
        args = head + ["--ros-args", "--log-level", "driveline_node:=info"]
        for k, v in (params or {}).items():
            args += ["-p", f"{k}:={v}"]
        args += list(ros_args)
        pr = procs.start(args, env=env, cwd=cwd)
        if ready:
            pr.wait_for("driveline_node ready", timeout=40.0)
        return pr

    return start


class Client:
    """An rclpy node in the test process (own context, no signal handlers)."""

    def __init__(self) -> None:
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        self.context = Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(f"test_client_{os.getpid()}", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.diags: list = []
        self._diag_sub = None

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.02, max(0.0, end - time.monotonic())))

    def spin_until(self, pred, timeout: float, what: str = "condition") -> None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if pred():
                return
            self.executor.spin_once(timeout_sec=0.02)
        if not pred():
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")

    def watch_diagnostics(self, topic: str = "diagnostics") -> None:
        from diagnostic_msgs.msg import DiagnosticArray

        self._diag_sub = self.node.create_subscription(DiagnosticArray, topic, self.diags.append, 10)

    def latest_status(self, suffix: str) -> tuple[int, str, dict]:
        """(level, message, values) of the newest status whose name ends with suffix."""
        from ros_driveline.diagnostics import level_of, to_dict

        for arr in reversed(self.diags):
            for s in arr.status:
                if s.name.endswith(suffix):
                    return level_of(s), s.message, to_dict(s)
        raise AssertionError(f"no diagnostics status *{suffix} received")

    def wait_diagnostics(self, n: int = 1, timeout: float = 10.0) -> None:
        start = len(self.diags)
        self.spin_until(lambda: len(self.diags) >= start + n, timeout, f"{n} diagnostics message(s)")

    def call(self, srv_type, name: str, request, timeout: float = 15.0):
        """A service call answered within ``timeout`` (generous: the machine may be loaded)."""
        cli = self.node.create_client(srv_type, name)
        try:
            assert cli.wait_for_service(timeout_sec=timeout), f"service {name} not available"
            fut = cli.call_async(request)
            self.spin_until(fut.done, timeout, f"the answer of {name}")
            return fut.result()
        finally:
            self.node.destroy_client(cli)

    def lifecycle_state(self, node: str = "/driveline_node") -> str:
        from lifecycle_msgs.srv import GetState

        return self.call(GetState, f"{node}/get_state", GetState.Request()).current_state.label

    def change_state(self, label: str, node: str = "/driveline_node") -> bool:
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState

        req = ChangeState.Request(transition=Transition(label=label))
        return bool(self.call(ChangeState, f"{node}/change_state", req).success)

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def client(ros_env):
    c = Client()
    yield c
    c.close()


def fnum(v: str) -> float:
    return float(v) if v not in ("", None) else math.nan
