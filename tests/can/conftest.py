"""Shared helpers of the CAN tests: bus names, a python-can-remote server on
127.0.0.1, vcan0 detection, the end-to-end snap-start harness."""
from __future__ import annotations

import itertools
import os
import socket
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
# in-process tests import the checkout even when the venv's editable install of the
# project is missing (the subprocess tests still need `pip install -e .`)
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))
PY = sys.executable
# this port range; the workers of a parallel run (./test.sh) take every n-th port
# each, so that two never probe the same free port at once and both start a server on it
_WORKERS = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
_WORKER = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0")[2:])
PORTS = range(54700 + _WORKER, 54800, _WORKERS)
_port_iter = itertools.cycle(PORTS)


def unique_channel(prefix: str = "t") -> str:
    return f"{prefix}-{uuid.uuid4().hex[:10]}"


def have_vcan0() -> bool:
    if not hasattr(socket, "AF_CAN"):
        return False
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError:
        return False
    try:
        s.bind(("vcan0",))
        return True
    except OSError:
        return False
    finally:
        s.close()


def free_port() -> int:
    for _ in range(len(PORTS)):
        port = next(_port_iter)
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", port))
                return port
            except OSError:
                continue
    raise RuntimeError("no free port in 54700-54799")


def until(cond, timeout: float, step: float = 0.02) -> bool:
    """Wait until cond() holds (True) or the timeout passes (False): a hang guard, not a
    timing goal, so the timeout is generous (timing goals are benchmarks, bench/)."""
    t_end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > t_end:
            return False
        time.sleep(step)
    return True


def wait_port(port: int, timeout: float = 60.0) -> None:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise TimeoutError(f"nothing listening on 127.0.0.1:{port}")


class RemoteServer:
    """``python -m can_remote -i virtual -c vbus0 -H 127.0.0.1 -p PORT`` as a child."""

    def __init__(self, port: int | None = None) -> None:
        self.port = port or free_port()
        self.proc: subprocess.Popen | None = None

    @property
    def url(self) -> str:
        return f"ws://127.0.0.1:{self.port}/"

    def start(self) -> "RemoteServer":
        self.proc = subprocess.Popen([PY, "-m", "can_remote", "-i", "virtual", "-c", "vbus0", "-H", "127.0.0.1",
                                      "-p", str(self.port)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        wait_port(self.port)
        return self

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.proc = None


@pytest.fixture
def remote_server():
    srv = RemoteServer().start()
    yield srv
    srv.stop()


def batch_peaks(t, pedal, thr, until_s, params=None) -> dict:
    """sim_core.replay of an input history: peak LH/RH half-shaft torques."""
    from sim_core import InitialCondition, InputHistory, load_params, replay

    h = replay(InputHistory(np.asarray(t, float), np.asarray(pedal, float), np.asarray(thr, float)),
               params or load_params(), initial=InitialCondition(engine_speed_rpm=800.0),
               governor_speed_rpm=2400.0, until_s=until_s)
    return {s: h.peak(f"driveshaft_{s}").torque_nm for s in ("lh", "rh")}


def history_from_sent(sent: dict, start_monotonic: float):
    """The rig's sent pedal history on the simulator's time axis, behind the
    simulator's initial inputs (pedal down, throttle 0) from t = 0."""
    t = [0.0] + [x - start_monotonic for x in sent["t_monotonic"]]
    return t, [1.0] + sent["clutch_pedal"], [0.0] + sent["throttle"]


def run_inprocess_e2e(interface: str, channel: str, *, hold_s=2.0, after_s=1.0, sender=None):
    """rig -> CanBridge -> RealTimeSim -> WFT frames -> Listener, all in this process.
    ``sender(bus, db)`` replaces the rig's snap_start (e.g. a log replay); it returns
    the sent history dict."""
    from can_bridge.bridge import CanBridge
    from can_bridge.dbc import Database
    from can_bridge.rig import Listener, open_bus, snap_start
    from can_bridge.runner import RealTimeSim

    bridge = CanBridge(interface, channel)
    rt = RealTimeSim(bridge, status_out=None)
    th = threading.Thread(target=rt.run, daemon=True)
    db = Database()
    bus = open_bus(interface, channel)
    listener = Listener(bus, db)
    try:
        th.start()
        listener.start()
        time.sleep(0.2)
        if sender is None:
            sent = snap_start(bus, db, hold_s=hold_s, after_s=after_s)
        else:
            sent = sender(bus, db)
        # stop only once the simulator has taken every frame sent (a loaded machine
        # leaves some queued for a while; a fixed sleep lost a few: 268 of 300)
        until(lambda: bridge.status()["rx_frames"] >= sent["frames_sent"], 30)
        time.sleep(0.05)
    finally:
        rt.stop()
        th.join(10)
        listener.stop()
        bus.shutdown()
        bridge.close()
    return rt, listener, sent


def assert_only_timing_rejections(st: dict) -> None:
    """Good frames from a good rig: no rejection at all, except that on a heavily
    loaded machine a frame delayed beyond the input timeout is (rightly) rejected as
    ``late`` and the counter jump it leaves behind as ``counter`` (<= 10 %)."""
    rej = {k: v for k, v in st["rejected"].items() if v}
    assert set(rej) <= {"late", "counter"}, st
    assert st["accepted"] >= 0.9 * st["rx_frames"], st
    if rej:
        print(f"\n(loaded machine: timing rejections {rej})")
