"""driveline bag info / export / make through the command line."""
from __future__ import annotations

import csv
import json
import os
import subprocess
import sys

import numpy as np
from .bag_helpers import SHORT

from ros_driveline.bag import read_bag
from ros_driveline.bag import topics as T
from ros_driveline.bag.cli import main


def test_info_text_and_json(short_bag, capsys):
    assert main(["info", str(short_bag)]) == 0
    out = capsys.readouterr().out
    for topic in ("/clutch_pedal", "/throttle", "/wheel_torque/left", "/wheel_torque/right", "/joint_states",
                  "/driveline/metadata"):
        assert topic in out
    assert "compression zstd" in out and SHORT.name in out and "sha256" in out
    assert main(["info", str(short_bag), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    n = int(round(SHORT.duration_s * 1000))
    assert d["topics"]["joint_states"]["messages"] == n + 1
    assert abs(d["topics"]["wheel_torque/left"]["rate_hz"] - 1000.0) < 1e-6
    rec = read_bag(short_bag)
    y = rec.channels[f"{T.WHEEL_LEFT}.torque.y"].values
    assert d["peaks"]["wheel_torque/left.torque.y"]["value"] == float(y[np.argmax(np.abs(y))])
    assert d["chunks"]["compression"] == ["zstd"] and d["chunks"]["compressed_bytes"] < d["chunks"]["uncompressed_bytes"]


def test_export_csv_and_png(short_bag, tmp_path, capsys):
    assert main(["export", str(short_bag), "--out", str(tmp_path)]) == 0
    rec = read_bag(short_bag)
    with (tmp_path / "short_snap_outputs.csv").open() as fh:
        rows = list(csv.reader(fh))
    header, body = rows[0], rows[1:]
    assert header[0] == "time_s" and len(header) == 1 + 43
    assert len(body) == len(rec.channels[f"{T.WHEEL_LEFT}.torque.y"].values)
    col = header.index(f"{T.WHEEL_RIGHT}.torque.y")
    assert np.array_equal([float(r[col]) for r in body], rec.channels[f"{T.WHEEL_RIGHT}.torque.y"].values)
    with (tmp_path / "short_snap_inputs.csv").open() as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["time_s", "clutch_pedal", "throttle"] and len(rows) - 1 == int(round(SHORT.duration_s * 1000))
    for png in ("short_snap_overview.png", "short_snap_joint_states.png"):
        assert (tmp_path / png).stat().st_size > 10_000


def test_make_json_reports_size_and_timing(tmp_path, capsys):
    out = tmp_path / "m"
    assert main(["make", "custom_ramp", "--clamp-ramp", "0.2", "--release-at", "0.6", "--hold", "0.4",
                 "--out", str(out), "--json"]) == 0
    (d,) = json.loads(capsys.readouterr().out)
    assert d["size_bytes"] == sum(f.stat().st_size for f in out.iterdir())
    assert d["messages"] == 2 * 1000 + 3 * 1001 + 1
    assert read_bag(out).metadata["scenario"]["clamp_ramp_s"] == 0.2
    assert main(["make", "x", "--clamp-ramp", "-1", "--out", str(tmp_path / "neg")]) == 2
    assert "--clamp-ramp must be > 0" in capsys.readouterr().err


def test_driveline_entry_point_and_module(short_bag):
    """`driveline bag ...` (the sim_core CLI with the plug-in) and `python -m ros_driveline.bag`."""
    from importlib.metadata import entry_points

    eps = {e.name: e.value for e in entry_points(group="driveline.commands")}
    assert eps.get("bag") == "ros_driveline.bag.cli:register"
    env = dict(os.environ)
    r = subprocess.run([sys.executable, "-m", "ros_driveline.bag", "replay", str(short_bag), "--check", "--json"],
                       capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["ok"] is True
    r = subprocess.run([sys.executable, "-c", "import sys; from sim_core.cli import main; sys.exit(main())",
                        "bag", "info", str(short_bag / "nope")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "no such bag" in r.stderr
