"""Fixtures of the sweep tests: small specs and a hand-started Dask cluster on 127.0.0.1.

Every process a fixture starts runs in its own session and is stopped by its PID (its
process group) when the fixture ends, also when a test fails."""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

BIN = Path(sys.executable).parent
ROOT = Path(__file__).resolve().parents[2]

# 16 short variants: 4 kinetic-friction values x 4 release ramps, 0.3 s each (the peak is at 0.13 s)
SPEC16 = """\
name: grid16
scenario: snap_start
scenario_set:
  duration_s: 0.3
design:
  method: grid
parameters:
  clutch.mu_kinetic:
    range: [0.25, 0.30]
    points: 4
  scenario.clamp_ramp_s:
    values: [0.05, 0.1, 0.15, 0.2]
outputs:
  - peak_torque_nm.driveshaft_lh
  - peak_time_s.driveshaft_rh
  - clutch_slip_energy_j
  - durability.driveshaft_lh.det_range_nm
"""


def write_spec(tmp_path: Path, text: str, name: str = "spec.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Proc:
    """A process started by a test: own session, output in a log file, stopped by PID."""

    def __init__(self, argv: list[str], log: Path, **kw) -> None:
        self.log = log
        self._fh = open(log, "wb")
        self.p = subprocess.Popen(argv, stdout=self._fh, stderr=subprocess.STDOUT, start_new_session=True,
                                  cwd=ROOT, **kw)
        self.pid = self.p.pid

    def kill(self, sig: int = signal.SIGKILL) -> None:
        try:
            os.killpg(self.pid, sig)
        except ProcessLookupError:
            pass

    def stop(self, timeout: float = 10.0) -> None:
        if self.p.poll() is None:
            self.kill(signal.SIGTERM)
            try:
                self.p.wait(timeout)
            except subprocess.TimeoutExpired:
                self.kill(signal.SIGKILL)
                self.p.wait(5)
        self.kill(signal.SIGKILL)  # anything left in its group
        self._fh.close()

    def text(self) -> str:
        return self.log.read_text(errors="replace")


def listening_addresses(pid: int) -> set[str]:
    import psutil

    out = set()
    procs = [psutil.Process(pid)]
    procs += procs[0].children(recursive=True)
    for pr in procs:
        try:
            for c in pr.net_connections(kind="inet"):
                if c.status == psutil.CONN_LISTEN:
                    out.add(c.laddr.ip)
        except psutil.NoSuchProcess:
            pass
    return out


class Cluster:
    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.port = free_port()
        self.address = f"tcp://127.0.0.1:{self.port}"
        self.procs: list[Proc] = []
        self.scheduler = self._start(["scheduler", "--host", "127.0.0.1", "--port", str(self.port),
                                      "--dashboard-address", "127.0.0.1:0"], "scheduler.log")
        self._wait_port()
        self.workers = [self.add_worker(f"worker{i}") for i in range(2)]
        self.wait_workers(2)

    def _start(self, args: list[str], log: str) -> Proc:
        p = Proc([str(BIN / "dask")] + args, self.tmp / log)
        self.procs.append(p)
        return p

    def add_worker(self, name: str) -> Proc:
        # no nanny: a killed worker stays dead (the test of worker loss needs that)
        return self._start(["worker", self.address, "--host", "127.0.0.1", "--nthreads", "1", "--no-nanny",
                            "--dashboard-address", "127.0.0.1:0", "--name", name], f"{name}.log")

    def _wait_port(self, timeout: float = 30.0) -> None:
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            try:
                socket.create_connection(("127.0.0.1", self.port), timeout=1).close()
                return
            except OSError:
                time.sleep(0.2)
        raise RuntimeError(f"dask scheduler did not start:\n{self.procs[0].text()}")

    def wait_workers(self, n: int, timeout: float = 60.0) -> None:
        from distributed import Client

        with Client(self.address, timeout=10) as c:
            c.wait_for_workers(n, timeout=timeout)

    def stop(self) -> None:
        for p in reversed(self.procs):
            p.stop()


@pytest.fixture(scope="session")
def dask_cluster(tmp_path_factory):
    """`dask scheduler` and two `dask worker` processes on 127.0.0.1, for the session."""
    c = Cluster(tmp_path_factory.mktemp("dask"))
    try:
        yield c
    finally:
        c.stop()


@pytest.fixture(scope="session")
def local16(tmp_path_factory):
    """The 16-variant grid run once on the embedded local cluster (2 workers)."""
    import json

    from sim_core.cli import main

    d = tmp_path_factory.mktemp("local16")
    spec = write_spec(d, SPEC16)
    out = d / "out"
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["sweep", str(spec), "--out", str(out), "--workers", "2", "--json"])
    assert rc == 0
    return spec, out, json.loads(buf.getvalue())
