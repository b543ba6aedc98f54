"""The DBC: cycle times, bus load, CRC definition, every signal round-trips at its limits."""
from __future__ import annotations

import re

import cantools
import pytest

from can_bridge.dbc import DEFAULT_DBC, Database, FrameError, bus_load, crc8_sae_j1850, frame_bits


@pytest.fixture(scope="module")
def db():
    return Database()


def test_every_frame_has_a_cycle_time_and_sender(db):
    raw = cantools.database.load_file(DEFAULT_DBC, strict=True)
    assert len(raw.messages) == len(db.frames) >= 9
    for m in raw.messages:
        assert m.cycle_time and m.cycle_time > 0, m.name
        assert m.senders in (["RIG"], ["SIM"]), m.name
        assert m.dbc.attributes["GenMsgCycleTime"].value == m.cycle_time


def test_required_content(db):
    p = db.frame("VEH_Pedals").message
    names = {s.name for s in p.signals}
    assert {"VEH_ClutchPedal", "VEH_AccelPedal", "VEH_GearSelected", "VEH_BrakeSwitch",
            "VEH_Pedals_CRC", "VEH_Pedals_Counter"} <= names
    for s in ("VEH_ClutchPedal", "VEH_AccelPedal"):
        assert p.get_signal_by_name(s).scale == pytest.approx(0.1)  # 0.1 % resolution
    assert p.get_signal_by_name("VEH_Pedals_Counter").length == 4
    assert p.get_signal_by_name("VEH_Pedals_CRC").length == 8
    sim = {s.name for f in db.sent_by("SIM") for s in f.message.signals}
    for side in ("LH", "RH"):
        for c in ("Fx", "Fy", "Fz", "Mx", "My", "Mz", "WheelSpeed", "WheelAngle"):
            assert f"WFT_{side}_{c}" in sim
    assert {"ENG_Speed", "ENG_Torque"} <= sim


def test_frame_bits_formula():
    # 8-byte standard frame: 111 bits unstuffed, 135 worst case (Davis et al. 2007)
    assert frame_bits(8, stuffing=False) == 111 and frame_bits(8) == 135
    assert frame_bits(0, stuffing=False) == 47 and frame_bits(0) == 55
    assert frame_bits(8, extended=True, stuffing=False) == 131 and frame_bits(8, extended=True) == 160


def test_bus_load_below_half_and_as_stated_in_the_dbc(db):
    rows, worst, nominal = bus_load(db)
    assert db.bitrate == 500_000
    # independent recomputation from the raw DBC
    raw = cantools.database.load_file(DEFAULT_DBC)
    total = sum(1000.0 / m.cycle_time * (47 + 8 * m.length + (34 + 8 * m.length - 1) // 4) for m in raw.messages)
    assert worst == pytest.approx(100 * total / 500_000)
    assert worst < 50.0
    stated = re.search(r"Bus load at 500 kbit/s[^:]*: ([0-9.]+) % worst case.*?([0-9.]+) % without stuff bits",
                       db.comment, re.DOTALL)
    assert stated, "the DBC comment must state the bus load"
    assert float(stated.group(1)) == pytest.approx(worst, abs=0.005)
    assert float(stated.group(2)) == pytest.approx(nominal, abs=0.005)


def test_crc_is_crc8_sae_j1850():
    assert crc8_sae_j1850(b"123456789") == 0x4B  # catalogue check value
    assert crc8_sae_j1850(b"") == 0x00  # init 0xFF, xorout 0xFF


def _limits(sig):
    vals = {sig.minimum, sig.maximum, 0.0 if sig.minimum <= 0 <= sig.maximum else sig.minimum}
    return sorted(vals)


def test_every_signal_round_trips_at_its_limits(db):
    n, tested = 0, set()
    for f in db.frames.values():
        for sig in f.message.signals:
            if sig.name in (f.crc_signal, f.counter_signal):
                continue
            for v in _limits(sig):
                values = {s.name: (s.minimum if s.minimum > 0 else 0.0) for s in f.message.signals}
                values[sig.name] = v
                data, clamped = f.encode(values)
                assert clamped == 0
                assert len(data) == f.message.length
                back = f.check_and_decode(data)
                assert back[sig.name] == pytest.approx(v, abs=abs(sig.scale) / 2 + 1e-9), (f.name, sig.name, v)
                n += 1
                tested.add((f.name, sig.name))
    payload = {(f.name, s.name) for f in db.frames.values() for s in f.message.signals
               if s.name not in (f.crc_signal, f.counter_signal)}
    assert tested == payload and n >= 2 * len(payload)


def test_counter_runs_through_all_values(db):
    f = Database().frame("VEH_Pedals")
    seen = []
    for _ in range(2 * f.counter_modulus):
        data, _ = f.encode({"VEH_ClutchPedal": 50, "VEH_AccelPedal": 50, "VEH_GearSelected": 1})
        seen.append(f.check_and_decode(data)["VEH_Pedals_Counter"])
    assert seen == list(range(16)) * 2


def test_out_of_range_values_are_clamped_on_encode_and_rejected_on_decode(db):
    f = Database().frame("WFT_LH_Moments")
    data, clamped = f.encode({"WFT_LH_My": 1e6, "WFT_LH_Mx": float("nan"), "WFT_LH_Mz": -1e6})
    assert clamped == 3
    v = f.check_and_decode(data)
    assert v["WFT_LH_My"] == 8000 and v["WFT_LH_Mz"] == -8000 and v["WFT_LH_Mx"] == 0
    p = Database().frame("VEH_Pedals")
    m = p.message
    raw = bytearray(m.encode({"VEH_Pedals_CRC": 0, "VEH_Pedals_Counter": 0, "VEH_GearSelected": 1,
                              "VEH_ClutchPedal": 1023, "VEH_BrakeSwitch": 0, "VEH_AccelPedal": 0},
                             scaling=False, strict=False))
    raw[0] = p.crc(bytes(raw))
    with pytest.raises(FrameError) as e:
        p.check_and_decode(bytes(raw))
    assert e.value.kind == "range"


def test_bus_load_command_prints_the_table():
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "can_bridge.dbc"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0
    assert "total" in r.stdout and "43.55%" in r.stdout


def test_crc_table_equals_crccheck():
    import random

    from crccheck.crc import Crc8SaeJ1850

    rnd = random.Random(7)
    for _ in range(3000):
        data = bytes(rnd.getrandbits(8) for _ in range(rnd.randint(0, 12)))
        assert crc8_sae_j1850(data) == Crc8SaeJ1850.calc(data)


def test_fast_codec_gives_cantools_bytes_and_values():
    """The precomputed bit-field codec (every frame of the DBC has one) encodes to the same
    bytes as cantools and decodes to the same values, of the same types, as cantools;
    random values with NaN, inf and out-of-range ones among them (clamping counted alike)."""
    import math
    import random

    db = Database()
    rnd = random.Random(11)
    assert all(f.codec is not None for f in db.frames.values())
    for f in db.frames.values():
        for _ in range(1500):
            vals = {}
            for s in f.message.signals:
                lo = s.minimum if s.minimum is not None else -1e6
                hi = s.maximum if s.maximum is not None else 1e6
                r = rnd.random()
                vals[s.name] = (rnd.choice([math.nan, math.inf, -math.inf, lo - 1.0, hi + 5.0, lo, hi]) if r < 0.15
                                else rnd.uniform(lo, hi))
            c0 = f.tx_counter
            fast = f.encode(vals)
            f.tx_counter = c0
            ref = f.encode_cantools(vals)
            assert fast == ref, (f.name, vals)
            got = f.check_and_decode(fast[0])
            want = f.message.decode(fast[0], decode_choices=False, scaling=True, allow_truncated=False)
            assert got == want and all(type(got[k]) is type(want[k]) for k in want), f.name
        f.tx_counter = 0
