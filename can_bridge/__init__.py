"""can_bridge: the driveline simulator on a (virtual) vehicle CAN bus.

Pedal frames in, engine / clutch / six-component wheel-force-transducer frames out,
every layout in ``driveline.dbc`` (cantools), python-can for the bus (socketcan on
vcan0, python-can-remote across processes, virtual in one process). See docs/can.md.

    from can_bridge import CanBridge
    bridge = CanBridge("socketcan", "vcan0")
"""
from .bridge import REJECT_KINDS, CanBridge
from .dbc import DEFAULT_DBC, Database, crc8_sae_j1850

__all__ = ["DEFAULT_DBC", "REJECT_KINDS", "CanBridge", "Database", "crc8_sae_j1850"]
