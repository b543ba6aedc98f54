"""The embedded cluster's shutdown says nothing on the user's terminal; a worker's error while
it is in use is still shown.

Reproduced, not waited for: a worker's heartbeat made to fail (as against a scheduler that has
already closed) from the moment its close begins, its close slowed by 1 s (a loaded machine), at a
heartbeat every 50 ms; the worker processes write to the driver's stderr."""
from __future__ import annotations

import subprocess
import sys

from .conftest import ROOT

DRIVER = r'''
import asyncio, sys, time
from sim_core.sweep.run import dask_client


def arm(dask_worker, when):
    """The worker's heartbeat fails from now on (when == "now") or once its close begins."""
    state = {"fail": when == "now"}
    real = dask_worker.scheduler

    class Scheduler:  # the worker's rpc to the scheduler, with a heartbeat that cannot get through
        def __getattr__(self, name):
            if name == "heartbeat_worker" and state["fail"]:
                async def refused(**kw):
                    raise OSError("connection refused (test: the scheduler closed first)")
                return refused
            return getattr(real, name)

    dask_worker.scheduler = Scheduler()
    dask_worker.periodic_callbacks["heartbeat"].callback_time = 50
    close = dask_worker.close

    async def slow_close(*a, **kw):
        state["fail"] = True
        await asyncio.sleep(1.0)
        return await close(*a, **kw)

    dask_worker.close = slow_close


with dask_client(None, 1) as client:
    client.run(arm, when=sys.argv[1])
    time.sleep(1.5)  # a heartbeat or two (every 0.5 s until the 50 ms take over)
print("done", flush=True)
'''


def _drive(when: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", DRIVER, when], cwd=ROOT, capture_output=True, text=True, timeout=120)


def test_a_failing_worker_heartbeat_during_shutdown_is_not_shown():
    r = _drive("at-close")
    assert r.returncode == 0 and "done" in r.stdout, r.stderr[-3000:]
    assert "Traceback" not in r.stderr and "heartbeat" not in r.stderr, r.stderr[-3000:]


def test_a_failing_worker_heartbeat_while_in_use_is_shown():
    r = _drive("now")
    assert r.returncode == 0 and "done" in r.stdout, r.stderr[-3000:]
    assert "Failed to communicate with scheduler during heartbeat" in r.stderr, r.stderr[-3000:]
    assert "connection refused (test: the scheduler closed first)" in r.stderr
