"""DiagnosticArray building for the node (one status per concern).

Every figure goes into ``values`` as a key/value string pair, numbers formatted so a
client can ``float()`` them (NaN is written ``nan``).
"""
from __future__ import annotations

import math
from typing import Mapping

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

OK, WARN, ERROR, STALE = 0, 1, 2, 3  # DiagnosticStatus levels (a byte in the message)
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR", STALE: "STALE"}


def fmt(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else repr(v)  # full precision (epochs are ~1.8e9 s)
    if v is None:
        return ""
    return str(v)


def status(name: str, level: int, message: str, values: Mapping[str, object],
           hardware_id: str = "ros_driveline") -> DiagnosticStatus:
    s = DiagnosticStatus()
    s.level = bytes([level])
    s.name = name
    s.message = message
    s.hardware_id = hardware_id
    s.values = [KeyValue(key=k, value=fmt(v)) for k, v in values.items()]
    return s


def array(stamp, statuses: list[DiagnosticStatus]) -> DiagnosticArray:
    a = DiagnosticArray()
    a.header.stamp = stamp
    a.status = statuses
    return a


def level_of(s: DiagnosticStatus) -> int:
    lv = s.level
    return lv[0] if isinstance(lv, (bytes, bytearray)) else int(lv)


def to_dict(s: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in s.values}
