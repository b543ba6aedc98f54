"""Suite-wide settings: the order in which files reach the workers of a parallel run.

./test.sh runs the suite on two pytest-xdist workers, one file per work unit (``--dist
loadfile``: a file's module fixtures and the kernels it compiles stay in one process). The
workers take files in collection order, so a slow file collected last would leave one
worker running alone at the end; the files measured slowest (``./test.sh --durations=0``
on an empty kernel cache) go first. A file missing from the list only runs later: the
order changes no result, and a run without workers (``-n 0``) keeps pytest's own order.
"""
from __future__ import annotations

import os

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
