"""Test-side pedal frame builder, written from the rules stated in the DBC comment
(CRC-8/SAE-J1850 over id low byte, id high byte, payload without the CRC byte),
independent of can_bridge's own encoder."""
from __future__ import annotations

import cantools
from crccheck.crc import Crc8SaeJ1850

from can_bridge.dbc import DEFAULT_DBC

DB = cantools.database.load_file(DEFAULT_DBC)
PEDALS = DB.get_message_by_name("VEH_Pedals")
PEDAL_ID = PEDALS.frame_id


def reserved_mask() -> bytes:
    used = bytearray(PEDALS.length)
    for s in PEDALS.signals:
        for b in range(s.start, s.start + s.length):  # Intel byte order: bit numbers ascend
            used[b // 8] |= 1 << (b % 8)
    return bytes(0xFF ^ u for u in used)


RESERVED = reserved_mask()


def crc(frame_id: int, payload: bytes, crc_byte: int = 0) -> int:
    covered = payload[:crc_byte] + payload[crc_byte + 1:]
    return Crc8SaeJ1850.calc(bytes([frame_id & 0xFF, frame_id >> 8]) + covered)


def pedal_payload(counter: int, clutch_raw: int, accel_raw: int, gear: int = 1, brake: int = 0,
                  junk: bytes | None = None, bad_crc_xor: int = 0) -> bytes:
    data = bytearray(PEDALS.encode({"VEH_Pedals_CRC": 0, "VEH_Pedals_Counter": counter % 16,
                                    "VEH_GearSelected": gear, "VEH_ClutchPedal": clutch_raw,
                                    "VEH_BrakeSwitch": brake, "VEH_AccelPedal": accel_raw},
                                   scaling=False, strict=False))
    if junk is not None:
        for i in range(len(data)):
            data[i] |= junk[i] & RESERVED[i]
    data[0] = crc(PEDAL_ID, bytes(data)) ^ bad_crc_xor
    return bytes(data)
