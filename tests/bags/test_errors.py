"""Bad bags give a specific exception from the library and exit 2 from the CLI, with
a message naming the bag and the problem."""
from __future__ import annotations

import shutil

import pytest
from .bag_helpers import copy_bag

from ros_driveline.bag import (BagCorruptError, BagMetadataError, BagNotFoundError, BagTopicMissingError,
                               BagTypeError, BagWriter, check_bag, read_bag)
from ros_driveline.bag import topics as T
from ros_driveline.bag.cli import main
from ros_driveline.bag.io import typestore


def _mcap(bag):
    (f,) = bag.glob("*.mcap")
    return f


@pytest.mark.parametrize("keep", [0.5, 0.97, 0.05])
def test_truncated_bag(short_bag, tmp_path, capsys, keep):
    b = copy_bag(short_bag, tmp_path / "trunc")
    f = _mcap(b)
    data = f.read_bytes()
    f.write_bytes(data[: int(len(data) * keep)])
    with pytest.raises(BagCorruptError, match="corrupted") as ei:
        read_bag(b)
    assert str(b) in str(ei.value)
    assert main(["replay", str(b), "--check"]) == 2
    err = capsys.readouterr().err
    assert "error:" in err and str(b) in err and "Traceback" not in err


def test_corrupted_chunk(short_bag, tmp_path, capsys):
    b = copy_bag(short_bag, tmp_path / "flip")
    f = _mcap(b)
    data = bytearray(f.read_bytes())
    mid = len(data) // 3
    data[mid:mid + 64] = bytes(64)  # zero a stretch inside a compressed chunk
    f.write_bytes(bytes(data))
    with pytest.raises(BagCorruptError):
        read_bag(b)
    assert main(["info", str(b)]) == 2
    assert "corrupt" in capsys.readouterr().err


def _write(path, topics_types: dict, n=20, meta=None):
    """A small bag with chosen topics and types (all samples 0 .. n ms)."""
    ts = typestore()
    with BagWriter(path, meta, topics=[]) as w:
        for name, typ in topics_types.items():
            w._conn(name, typ)
        for k in range(n):
            t = k * 1_000_000
            for name, typ in topics_types.items():
                if typ == T.FLOAT64:
                    w.write_msg(name, t, ts.types[T.FLOAT64](data=1.0))
                elif typ == "std_msgs/msg/Float32":
                    w.write_raw(name, t, ts.serialize_cdr(ts.types[typ](data=1.0), typ), typ)
                elif name in (T.WHEEL_LEFT, T.WHEEL_RIGHT):
                    w.write_wheel(name.rsplit("/", 1)[1], t, 0.0, 0.0)
                elif name == T.JOINT_STATES:
                    from sim_core import INERTIAS

                    w.write_joint_state(t, list(INERTIAS), [0.0] * 13, [0.0] * 13, [0.0] * 13)
    return path


ALL = {T.CLUTCH_PEDAL: T.FLOAT64, T.THROTTLE: T.FLOAT64, T.WHEEL_LEFT: T.WRENCH_STAMPED,
       T.WHEEL_RIGHT: T.WRENCH_STAMPED, T.JOINT_STATES: T.JOINT_STATE}


def test_missing_topic(tmp_path, capsys):
    b = _write(tmp_path / "nojoints", {k: v for k, v in ALL.items() if k != T.JOINT_STATES})
    read_bag(b)  # reading is fine ...
    with pytest.raises(BagTopicMissingError, match="joint_states"):
        check_bag(b)  # ... replay --check needs every output
    assert main(["replay", str(b), "--check"]) == 2
    assert "no messages on topic 'joint_states'" in capsys.readouterr().err


def test_unexpected_message_type(tmp_path, capsys):
    b = _write(tmp_path / "f32", {**ALL, T.THROTTLE: "std_msgs/msg/Float32"})
    with pytest.raises(BagTypeError, match="'/throttle' has message type 'std_msgs/msg/Float32', expected "
                                           "'std_msgs/msg/Float64'"):
        read_bag(b)
    assert main(["info", str(b)]) == 2
    assert "std_msgs/msg/Float32" in capsys.readouterr().err


def test_not_a_bag(tmp_path, capsys):
    with pytest.raises(BagNotFoundError, match="no such bag"):
        read_bag(tmp_path / "nothing")
    (tmp_path / "emptydir").mkdir()
    with pytest.raises(BagNotFoundError, match="no metadata.yaml"):
        read_bag(tmp_path / "emptydir")
    (tmp_path / "x.txt").write_text("hello")
    with pytest.raises(BagNotFoundError, match="not an .mcap"):
        read_bag(tmp_path / "x.txt")
    (tmp_path / "junk.mcap").write_bytes(b"\x89MCAP0\r\n" + bytes(100))
    with pytest.raises(BagCorruptError):
        read_bag(tmp_path / "junk.mcap")
    assert main(["info", str(tmp_path / "nothing")]) == 2
    assert "no such bag" in capsys.readouterr().err


def test_missing_mcap_file_of_a_bag_directory(short_bag, tmp_path):
    b = copy_bag(short_bag, tmp_path / "nofile")
    _mcap(b).unlink()
    with pytest.raises(BagCorruptError, match=str(b)):
        read_bag(b)


def test_malformed_metadata_note(tmp_path):
    b = _write(tmp_path / "badmeta", ALL)
    shutil.rmtree(b)
    ts = typestore()
    with BagWriter(b, None, topics=[]) as w:
        w.write_msg(T.METADATA, 0, ts.types[T.STRING](data="{not json"))
        w.write_input(T.CLUTCH_PEDAL, 0, 1.0)
    with pytest.raises(BagMetadataError, match="not valid JSON"):
        read_bag(b)


def test_input_out_of_range(tmp_path, capsys):
    b = _write(tmp_path / "range", ALL)
    shutil.rmtree(b)
    with BagWriter(b, None, topics=[]) as w:
        w.write_input(T.CLUTCH_PEDAL, 0, 1.0)
        w.write_input(T.THROTTLE, 0, 1.0)
        w.write_input(T.CLUTCH_PEDAL, 1_000_000, 1.5)
        w.write_wheel("left", 2_000_000, 0, 0)
        w.write_wheel("right", 2_000_000, 0, 0)
        from sim_core import INERTIAS

        w.write_joint_state(2_000_000, list(INERTIAS), [0.0] * 13, [0.0] * 13, [0.0] * 13)
    assert main(["replay", str(b), "--check"]) == 2
    assert "clutch_pedal = 1.5" in capsys.readouterr().err


def test_foreign_joint_names(tmp_path):
    b = tmp_path / "joints"
    with BagWriter(b, None) as w:
        w.write_input(T.CLUTCH_PEDAL, 0, 1.0)
        w.write_input(T.THROTTLE, 0, 1.0)
        w.write_wheel("left", 0, 0, 0)
        w.write_wheel("right", 0, 0, 0)
        w.write_joint_state(0, ["a", "b"], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0])
    with pytest.raises(BagTypeError, match="differ from sim_core.INERTIAS"):
        check_bag(b)
