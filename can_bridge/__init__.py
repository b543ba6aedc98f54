"""can_bridge: the driveline simulator on a (virtual) vehicle CAN bus.

Pedal frames in, engine / clutch / six-component wheel-force-transducer frames out,
every layout in ``driveline.dbc`` (cantools), python-can for the bus (socketcan on
vcan0, python-can-remote across processes, virtual in one process). See docs/can.md.

    from can_bridge import CanBridge
    bridge = CanBridge("socketcan", "vcan0")
"""
__all__ = ["DEFAULT_DBC", "REJECT_KINDS", "CanBridge", "Database", "crc8_sae_j1850"]
_WHERE = {"REJECT_KINDS": "bridge", "CanBridge": "bridge", "DEFAULT_DBC": "dbc", "Database": "dbc",
          "crc8_sae_j1850": "dbc"}


def __getattr__(name: str):
    """Lazy: `driveline`'s command registration imports can_bridge.cli, which must not pay
    for python-can and cantools before a CAN command runs (the CLI's cold start)."""
    if name in _WHERE:
        from importlib import import_module

        return getattr(import_module(f".{_WHERE[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
