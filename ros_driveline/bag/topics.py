"""The node's topics and message types (shared/spec/interfaces.md), as bags hold them.

Topic names in bags are absolute (``/clutch_pedal``); matching strips the leading
slash, and an optional namespace prefix, so a bag recorded under ``/car1`` still
reads with ``namespace="car1"``.
"""
from __future__ import annotations

FLOAT64 = "std_msgs/msg/Float64"
STRING = "std_msgs/msg/String"
WRENCH_STAMPED = "geometry_msgs/msg/WrenchStamped"
JOINT_STATE = "sensor_msgs/msg/JointState"
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"

CLUTCH_PEDAL = "clutch_pedal"
THROTTLE = "throttle"
WHEEL_LEFT = "wheel_torque/left"
WHEEL_RIGHT = "wheel_torque/right"
JOINT_STATES = "joint_states"
DIAGNOSTICS = "diagnostics"
METADATA = "driveline/metadata"

INPUT_TOPICS = {CLUTCH_PEDAL: FLOAT64, THROTTLE: FLOAT64}
OUTPUT_TOPICS = {WHEEL_LEFT: WRENCH_STAMPED, WHEEL_RIGHT: WRENCH_STAMPED, JOINT_STATES: JOINT_STATE}
OPTIONAL_TOPICS = {DIAGNOSTICS: DIAGNOSTIC_ARRAY, METADATA: STRING}
ALL_TOPICS = {**INPUT_TOPICS, **OUTPUT_TOPICS, **OPTIONAL_TOPICS}

FRAME_LEFT = "wheel_front_left"
FRAME_RIGHT = "wheel_front_right"


def relative(topic: str, namespace: str = "") -> str | None:
    """'/ns/wheel_torque/left' -> 'wheel_torque/left' (None if outside the namespace)."""
    name = topic.lstrip("/")
    ns = namespace.strip("/")
    if ns:
        if not name.startswith(ns + "/"):
            return None
        name = name[len(ns) + 1:]
    return name


def absolute(name: str, namespace: str = "") -> str:
    ns = namespace.strip("/")
    return "/" + (f"{ns}/" if ns else "") + name
