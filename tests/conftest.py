"""Suite-wide settings: the order in which files reach the workers of a parallel run, and
the reference kernels compiled once at the start of a whole-suite run.

./test.sh runs the suite on two pytest-xdist workers, one file per work unit (``--dist
loadfile``: a file's module fixtures and the kernels it compiles stay in one process). The
workers take files in collection order, so a slow file collected last would leave one
worker running alone at the end; the files measured slowest (``./test.sh --durations=0``
on an empty kernel cache) go first. A file missing from the list only runs later: the
order changes no result, and a run without workers (``-n 0``) keeps pytest's own order.

A whole-suite run (no paths given; DRIVELINE_TEST_WARMUP=1 forces it, =0 turns it off)
starts tests/kernel_warmup.py once per kind of reference kernel, and each test waits for
them before it starts (the files in RK4_ONLY_FILES only for the RK4 one): see there why.
"""
from __future__ import annotations

import fcntl
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

# slowest first (seconds of one fresh-cache serial run, 2026-12-17, in the comments)
SLOW_FILES_FIRST = (
    "tests/ros/test_node.py",  # ~200: 34 node processes, each ~4.5 s to "ready"
    "tests/sim/test_absorbers.py",  # ~125: three new topologies compiled (RK4, fast, lock-step)
    "tests/sweep/test_sweep_dask.py",  # ~50: Dask clusters, killed workers and drivers
    "tests/sim/test_sim_cli.py",  # ~35
    "tests/ros/test_packaging.py",  # ~35: colcon builds, pip installs
    "tests/bags/test_live.py",  # ~33
    "tests/ros/test_rig.py",  # ~32
    "tests/sim/test_fast_integrator.py",  # ~28: the reference lock-step compile
    "tests/interop/test_fmu.py",  # ~27: the reference fast-kernel compile
    "tests/interop/test_view.py",  # ~24
)


def pytest_collection_modifyitems(session, config, items):
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        return
    rank = {path: i for i, path in enumerate(SLOW_FILES_FIRST)}
    first = len(SLOW_FILES_FIRST)
    # a stable sort: within a file, and among the unlisted files, pytest's order stays
    items.sort(key=lambda item: rank.get(item.nodeid.split("::", 1)[0], first))


# files that need no other reference kernel than RK4 and start once it is compiled, beside
# the other compiles (test_absorbers compiles topologies of its own, 2 min of CPU). Not the
# ROS files: their nodes, started amid three compiles on two cores, missed their discovery
# window (a renamed node ran on instead of refusing: test_second_node_of_the_same_name...)
RK4_ONLY_FILES = ("tests/sim/test_absorbers.py",)
_WARMUP_ENV = "DRIVELINE_TEST_WARMUP_LOCKS"  # "kind=lockfile,..." for the workers
_warmups: list[tuple[str, subprocess.Popen, Path]] = []


def _whole_suite(config) -> bool:
    want = os.environ.get("DRIVELINE_TEST_WARMUP", "")
    if want in ("0", "1"):
        return want == "1"
    if config.option.collectonly:  # nothing runs: nothing to compile
        return False
    return config.args_source == pytest.Config.ArgsSource.TESTPATHS


def pytest_configure(config):
    if hasattr(config, "workerinput") or _WARMUP_ENV in os.environ or not _whole_suite(config):
        return
    from .kernel_warmup import PLAN

    folder = Path(tempfile.mkdtemp(prefix="driveline-warmup-"))
    for kinds in PLAN:  # in order: the first one holds the RK4 lock before the others look at it
        name = ",".join(kinds)
        with open(folder / f"{kinds[0]}.log", "w") as log:
            p = subprocess.Popen([sys.executable, "-m", "tests.kernel_warmup", str(folder), name], cwd=REPO,
                                 stdout=subprocess.PIPE, stderr=log, text=True)
        if p.stdout.readline().strip() != "locked":
            p.wait()
            break  # (then the tests compile what they need themselves, as without a warm-up)
        _warmups.append((name, p, folder / f"{kinds[0]}.log"))
    locks = [f"{k}={folder / k}.lock" for name, _, _ in _warmups for k in name.split(",")]
    os.environ[_WARMUP_ENV] = ",".join(locks)  # the workers start after this hook and inherit it


def pytest_unconfigure(config):
    for kind, p, log in _warmups:
        try:
            rc = p.wait(timeout=1.0)
        except subprocess.TimeoutExpired:  # the run ended first (a selection, -x)
            p.terminate()
            rc = p.wait()
        else:
            text = log.read_text()
            if rc != 0:  # the tests that use this kernel say what is wrong; this says where to look
                print(f"\nkernel warm-up {kind} exited {rc}: {text[-2000:]}", file=sys.stderr)
            elif os.environ.get("DRIVELINE_TEST_WARMUP_TIMES"):
                print(f"\nkernel warm-up {text.strip()}", file=sys.stderr)
        p.stdout.close()
    if _warmups:
        os.environ.pop(_WARMUP_ENV, None)
        shutil.rmtree(_warmups[0][2].parent, ignore_errors=True)


_waited: set[str] = set()
WARMUP_WAIT_S = 1200.0  # a hang guard: past it the test goes on and compiles what it needs itself


def _wait_unlocked(path: str) -> None:
    """Until the warm-up holding the exclusive lock on ``path`` lets go (a shared lock)."""
    end = time.monotonic() + WARMUP_WAIT_S
    try:
        with open(path) as lock:
            while True:
                try:
                    fcntl.flock(lock, fcntl.LOCK_SH | fcntl.LOCK_NB)
                    return
                except BlockingIOError:
                    if time.monotonic() > end:
                        print(f"\nkernel warm-up: {path} still locked after {WARMUP_WAIT_S:.0f} s: going on",
                              file=sys.stderr)
                        return
                    time.sleep(0.2)
    except FileNotFoundError:  # a pytest started by a test of this run, after the run's end
        pass


@pytest.fixture(autouse=True)
def _reference_kernels_compiled(request):
    """Wait (once per process) until the warm-ups of the kernels this file needs are done."""
    spec = os.environ.get(_WARMUP_ENV)
    if spec:
        rk4_only = request.node.nodeid.split("::", 1)[0] in RK4_ONLY_FILES
        for item in spec.split(","):
            kind, path = item.split("=", 1)
            if kind in _waited or (rk4_only and kind != "rk4"):
                continue
            _wait_unlocked(path)
            _waited.add(kind)
    yield
