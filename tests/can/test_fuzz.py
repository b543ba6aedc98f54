"""Fuzz: >= 100 000 random frames through the virtual bus into one CanBridge; zero
crashes and every rejection counted under exactly the kind it was built to fail."""
from __future__ import annotations

import time
from collections import Counter

import can
import numpy as np
import pytest

from can_bridge.bridge import REJECT_KINDS, CanBridge
from .conftest import unique_channel
from .pedalgen import DB, PEDAL_ID, pedal_payload

N_FRAMES = 100_000
KINDS = ("accepted", "crc", "counter", "range", "length", "unknown_id", "not_input", "error_frame",
         "remote_frame", "late", "resync")
WEIGHTS = (0.29, 0.12, 0.10, 0.08, 0.10, 0.12, 0.06, 0.04, 0.04, 0.04, 0.01)


def test_fuzz_100k_frames_exact_rejection_counts():
    rng = np.random.default_rng(20261212)
    ch = unique_channel("fuzz")
    # the bridge's clock stands still: no input ever goes stale, so counter
    # re-synchronisation cannot blur the counts; "late" comes from receive stamps
    bridge = CanBridge("virtual", ch, input_timeout_s=0.1, clock=lambda: 0.0, max_frames_per_poll=1_000_000)
    tx = can.Bus(interface="virtual", channel=ch, preserve_timestamps=True)
    known_ids = {m.frame_id for m in DB.messages}
    sim_ids = [m.frame_id for m in DB.messages if "SIM" in m.senders]
    unknown_pool = np.array([i for i in range(0x800) if i not in known_ids])
    max_delta = bridge.db.frame("VEH_Pedals").max_delta
    bad_deltas = [0] + list(range(max_delta + 1, 16))
    expected = Counter()
    last_counter = None
    cand = None  # counter of the last jumped frame since the last accepted one (bridge's sync candidate)
    lost = 0
    resyncs = 0
    last_values = None
    kinds = rng.choice(len(KINDS), size=N_FRAMES, p=WEIGHTS)
    kinds[0] = 0  # the first frame is good, so a counter reference exists
    t_start = time.monotonic()
    batch = []

    def junk():
        return rng.integers(0, 256, 8, dtype=np.uint8).tobytes()

    def good_counter():
        return 0 if last_counter is None else (last_counter + 1) % 16

    for k in kinds:
        kind = KINDS[k]
        ts = 0.0  # 0 = no receive stamp
        ext = err = rtr = fd = False
        fid = PEDAL_ID
        dlc = None
        if kind == "accepted":
            d = int(rng.choice([1, 1, 1, 1, 2, 3])) if last_counter is not None else 1
            c = 0 if last_counter is None else (last_counter + d) % 16
            if last_counter is not None:
                lost += d - 1
            vals = (int(rng.integers(0, 1001)), int(rng.integers(0, 1001)), int(rng.integers(0, 8)), int(rng.integers(0, 2)))
            data = pedal_payload(c, *vals, junk=junk())
            last_counter, last_values, cand = c, vals, None
        elif kind == "resync":  # a jump, then the next counter value: the second is accepted
            while True:
                a = (last_counter + int(rng.integers(max_delta + 1, 15))) % 16
                if cand is None or a != (cand + 1) % 16:
                    break
            batch.append(can.Message(arbitration_id=PEDAL_ID, is_extended_id=False, timestamp=0.0,
                                     data=pedal_payload(a, 7, 7, junk=junk())))
            expected["counter"] += 1
            vals = (int(rng.integers(0, 1001)), int(rng.integers(0, 1001)), int(rng.integers(0, 8)), int(rng.integers(0, 2)))
            data = pedal_payload((a + 1) % 16, *vals, junk=junk())
            last_counter, last_values, cand = (a + 1) % 16, vals, None
            expected["accepted"] += 1
            resyncs += 1
            kind = None
        elif kind == "crc":
            data = pedal_payload(good_counter(), int(rng.integers(0, 1001)), int(rng.integers(0, 1001)),
                                 junk=junk(), bad_crc_xor=int(rng.integers(1, 256)))
        elif kind == "counter":  # a repeat or a jump that does not continue the previous jump
            while True:
                d = int(rng.choice(bad_deltas))
                c = (last_counter + d) % 16
                if d == 0 or cand is None or c != (cand + 1) % 16:
                    break
            if d != 0:
                cand = c
            data = pedal_payload(c, int(rng.integers(0, 1001)), int(rng.integers(0, 1001)), junk=junk())
        elif kind == "range":
            which = int(rng.integers(0, 3))
            clutch = int(rng.integers(1001, 1024)) if which == 0 else int(rng.integers(0, 1001))
            accel = int(rng.integers(1001, 1024)) if which == 1 else int(rng.integers(0, 1001))
            gear = int(rng.integers(8, 16)) if which == 2 else 1
            data = pedal_payload(good_counter(), clutch, accel, gear=gear, junk=junk())
        elif kind == "length":
            if rng.random() < 0.8:
                data = rng.integers(0, 256, int(rng.integers(0, 8)), dtype=np.uint8).tobytes()
            else:
                fd = True
                data = rng.integers(0, 256, int(rng.choice([8, 12, 16, 20, 24, 32, 48, 64])), dtype=np.uint8).tobytes()
        elif kind == "unknown_id":
            if rng.random() < 0.7:
                fid = int(rng.choice(unknown_pool))
            else:
                ext, fid = True, int(rng.integers(0, 1 << 29))  # 29-bit ids are never in this DBC
            data = rng.integers(0, 256, int(rng.integers(0, 9)), dtype=np.uint8).tobytes()
        elif kind == "not_input":
            fid = int(rng.choice(sim_ids))
            data = rng.integers(0, 256, int(rng.integers(0, 9)), dtype=np.uint8).tobytes()
        elif kind == "error_frame":
            err, fid = True, int(rng.integers(0, 0x800))
            data = rng.integers(0, 256, 8, dtype=np.uint8).tobytes()
        elif kind == "remote_frame":
            rtr, fid = True, int(rng.choice([PEDAL_ID, *sim_ids, int(rng.integers(0, 0x800))]))
            data, dlc = b"", int(rng.integers(0, 9))
        elif kind == "late":  # a good, in-sequence frame that sat in a queue for 1..100 s
            data = pedal_payload(good_counter(), int(rng.integers(0, 1001)), int(rng.integers(0, 1001)), junk=junk())
            ts = time.time() - float(rng.uniform(1.0, 100.0))
        if kind is not None:
            expected[kind] += 1
        batch.append(can.Message(arbitration_id=fid, is_extended_id=ext, is_error_frame=err, is_remote_frame=rtr,
                                 is_fd=fd, data=data, dlc=dlc, timestamp=ts, check=False))
        if len(batch) >= 2000:
            for m in batch:
                tx.send(m)
            bridge.poll()
            batch.clear()
    for m in batch:
        tx.send(m)
    bridge.poll()
    elapsed = time.monotonic() - t_start
    st = bridge.status()
    tx.shutdown()
    bridge.close()

    print(f"\nfuzz: {N_FRAMES} frames in {elapsed:.1f} s; expected {dict(expected)}; bridge {st['rejected']}, "
          f"accepted {st['accepted']}, lost {st['lost_frames']}, resyncs {st['counter_resyncs']}")
    assert st["rx_frames"] == N_FRAMES + resyncs
    assert st["counter_resyncs"] == resyncs > 100
    assert st["accepted"] == expected["accepted"]
    for kind in REJECT_KINDS:
        assert st["rejected"][kind] == expected.get(kind, 0), kind
    assert st["rejected"]["malformed"] == 0
    assert st["lost_frames"] == lost
    clutch, accel, gear, brake = last_values
    assert bridge.latest_inputs == pytest.approx((clutch / 1000, accel / 1000), abs=1e-12)
    assert (st["gear_selected"], st["brake_switch"]) == (gear, brake)
    assert st["bus_state"] == "closed" or st["bus_state"] == "up"
