"""Interoperability with the independent mcap + mcap-ros2-support libraries, both ways."""
from __future__ import annotations

import json

import numpy as np

from ros_driveline.bag import check_bag, read_bag
from ros_driveline.bag import topics as T
from ros_driveline.bag.cli import main
from ros_driveline.bag.io import typestore


def _mcap_file(bag):
    (f,) = bag.glob("*.mcap")
    return f


def test_bag_reads_with_mcap_ros2(short_bag):
    from mcap.reader import make_reader
    from mcap_ros2.reader import read_ros2_messages

    f = _mcap_file(short_bag)
    with f.open("rb") as fh:
        summary = make_reader(fh).get_summary()
    assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
    assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
    ours = read_bag(short_bag)
    got: dict[str, list] = {}
    for m in read_ros2_messages(str(f)):
        got.setdefault(m.channel.topic, []).append((m.log_time_ns, m.ros_msg))
    assert {t.lstrip("/") for t in got} == set(ours.topics)
    for name in T.INPUT_TOPICS:
        rows = got["/" + name]
        assert np.array_equal([t for t, _ in rows], ours.inputs[name].t_ns)
        assert np.array_equal([m.data for _, m in rows], ours.inputs[name].values)
    for name, side in ((T.WHEEL_LEFT, "left"), (T.WHEEL_RIGHT, "right")):
        rows = got["/" + name]
        assert {m.header.frame_id for _, m in rows} == {f"wheel_front_{side}"}
        assert np.array_equal([m.wrench.torque.y for _, m in rows], ours.channels[f"{name}.torque.y"].values)
        assert np.array_equal([m.wrench.force.x for _, m in rows], ours.channels[f"{name}.force.x"].values)
        assert np.array_equal([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in rows],
                              ours.channels[f"{name}.torque.y"].t_ns)
    js = got["/" + T.JOINT_STATES]
    assert list(js[0][1].name) == ours.joint_names
    for fld in ("position", "velocity", "effort"):
        arr = np.array([list(getattr(m, fld)) for _, m in js])
        for j, jn in enumerate(ours.joint_names):
            assert np.array_equal(arr[:, j], ours.channels[f"{T.JOINT_STATES}.{fld}.{jn}"].values)
    (meta,) = got["/" + T.METADATA]
    assert json.loads(meta[1].data) == ours.metadata


def write_with_mcap_ros2(src, dst, *, with_metadata=True, prefix="/"):
    """Re-write every message of a bag with mcap_ros2's writer (a bare .mcap file)."""
    from mcap_ros2.writer import Writer
    from rosbags.rosbag2 import Reader

    ts = typestore()
    schemas = {}
    with open(dst, "wb") as fh, Reader(src) as r:
        w = Writer(fh)
        for conn, t, raw in r.messages():
            name = conn.topic.lstrip("/")
            if name == T.METADATA and not with_metadata:
                continue
            if conn.msgtype not in schemas:
                schemas[conn.msgtype] = w.register_msgdef(conn.msgtype, ts.generate_msgdef(conn.msgtype, ros_version=2)[0])
            msg = _to_dict(ts.deserialize_cdr(raw, conn.msgtype))
            w.write_message(prefix + name, schemas[conn.msgtype], msg, log_time=t, publish_time=t)
        w.finish()
    return dst


def _to_dict(obj):
    import dataclasses

    if dataclasses.is_dataclass(obj):
        return {f.name: _to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj) if f.name != "__msgtype__"}
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, list):
        return [_to_dict(v) for v in obj]
    return obj


def test_mcap_ros2_written_bag_replays_here(short_bag, tmp_path, capsys):
    f = write_with_mcap_ros2(short_bag, tmp_path / "from_mcap_ros2.mcap")
    rec = read_bag(f)
    ours = read_bag(short_bag)
    assert rec.metadata == ours.metadata
    for k in ours.channels:
        assert np.array_equal(rec.channels[k].values, ours.channels[k].values), k
    res = check_bag(f)
    assert res.ok and all(r.max_abs_error == 0.0 for r in res.comparison.results)
    assert main(["replay", str(f), "--check"]) == 0
    assert main(["info", str(f)]) == 0
    assert "/wheel_torque/left" in capsys.readouterr().out


def test_mcap_ros2_bag_without_note_and_relative_topics(short_bag, tmp_path):
    """No metadata note (what a foreign tool writes): replay assumes the reference
    vehicle and the live snap-start convention, and says so."""
    f = write_with_mcap_ros2(short_bag, tmp_path / "bare.mcap", with_metadata=False, prefix="")
    res = check_bag(f)
    assert any("no metadata note" in n for n in res.setup.notes)
    assert res.ok, [r.failures for r in res.comparison.failed]


def test_namespaced_topics(short_bag, tmp_path):
    f = write_with_mcap_ros2(short_bag, tmp_path / "ns.mcap", prefix="/car1/")
    assert check_bag(f, namespace="car1").ok
