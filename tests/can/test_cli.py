"""Command-line front ends: clean errors, no tracebacks."""
from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

from .conftest import PY, REPO, free_port

DRIVELINE = str(Path(PY).parent / "driveline")


def run(*args, timeout=60):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.run([*args], capture_output=True, text=True, timeout=timeout, cwd=REPO, env=env)


LOG = [PY, "-m", "can_bridge.log"]


def test_driveline_entry_points_are_registered():
    """`driveline can-sim` / `driveline can-log` (needs `pip install -e .`)."""
    assert Path(DRIVELINE).exists(), ("the venv has no `driveline` script: run `.venv/bin/pip install --no-deps -e .` "
                                      "(a concurrent `pip install --prefix` of this project uninstalls it)")
    r = run(DRIVELINE, "can-sim", "--help")
    assert r.returncode == 0 and "--interface" in r.stdout and "--launch-speed" in r.stdout, r.stderr
    r = run(DRIVELINE, "can-log", "--help")
    assert r.returncode == 0 and "record" in r.stdout and "replay" in r.stdout, r.stderr


def test_can_log_info_of_the_shipped_log():
    r = run(*LOG, "info", "--json", "bags/snap_start_pedals.log")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["frames"] == 700 and d["frames_per_id"] == {"0x100": 700}


def test_no_server_is_a_clear_error_not_a_traceback():
    url = f"ws://127.0.0.1:{free_port()}/"  # nothing listens there
    for args in ([PY, "-m", "can_bridge.rig", "listen", "--interface", "remote", "--channel", url, "--duration", "1"],
                 [PY, "-m", "can_bridge.rig", "snap-start", "--interface", "remote", "--channel", url],
                 [*LOG, "replay", "--interface", "remote", "--channel", url, "bags/snap_start_pedals.log"]):
        r = run(*args)
        assert r.returncode == 2, (args, r.stdout, r.stderr)
        assert "Traceback" not in r.stderr and "cannot open remote" in r.stderr and "python-can-remote" in r.stderr


def test_bad_log_file_and_suffix():
    r = run(*LOG, "info", "no/such/file.log")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    r = run(*LOG, "record", "--interface", "virtual", "--channel", "x", "--out", "x.csv", "--duration", "0.1")
    assert r.returncode == 2 and "unsupported log format" in r.stderr


def test_bus_load_json():
    r = run(PY, "-m", "can_bridge.dbc", "--json")
    d = json.loads(r.stdout)
    assert d["bitrate"] == 500_000 and d["load_worst_pct"] < 50 and len(d["frames"]) == 9
