"""Scenarios as data: a manoeuvre is a small record (or a YAML file), not a code branch."""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

from .layout import GEARS
from .params import ParameterError
from .userfiles import short

SCENARIO_DIR = "scenarios"


@dataclass(frozen=True)
class Scenario:
    """A clutch-drop manoeuvre.

    The engine is held at ``engine_speed_rpm`` by the speed governor (driver + engine
    management launch limiter) with ``throttle`` pressed; at ``pedal_release_s`` the
    foot leaves the pedal and the clamp load rises linearly from 0 to its maximum in
    ``clamp_ramp_s``.
    """

    name: str
    description: str = ""
    duration_s: float = 5.0
    gear: str = "first"
    engine_speed_rpm: float = 2400.0
    vehicle_speed_m_s: float = 0.0  # initial; negative = rolling backwards
    throttle: float = 1.0
    pedal_release_s: float = 0.0
    clamp_ramp_s: float = 0.1
    record_interval_s: float = 1e-4

    def __post_init__(self) -> None:
        where = f"scenario {self.name!r}"
        if self.gear not in GEARS:
            raise ParameterError(f"{where}: gear must be one of {GEARS}, got {self.gear!r}")
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and not math.isfinite(v):
                raise ParameterError(f"{where}: {f.name} must be finite, got {v!r}")
        for name in ("duration_s", "clamp_ramp_s", "record_interval_s", "engine_speed_rpm"):
            if not getattr(self, name) > 0:
                raise ParameterError(f"{where}: {name} must be > 0, got {getattr(self, name)!r}")
        if self.pedal_release_s < 0:
            raise ParameterError(f"{where}: pedal_release_s must be >= 0")
        if not 0.0 <= self.throttle <= 1.0:
            raise ParameterError(f"{where}: throttle must be within 0..1")

    def replace(self, **changes: Any) -> "Scenario":
        return dataclasses.replace(self, **changes)


def from_mapping(raw: Mapping[str, Any], source: str) -> Scenario:
    if not isinstance(raw, Mapping):
        raise ParameterError(f"{source}: a scenario must be a mapping")
    known = {f.name: f for f in dataclasses.fields(Scenario)}
    for key in raw:
        if key not in known:
            raise ParameterError(f"{source}: unknown scenario key {short(key)}")
    if "name" not in raw:
        raise ParameterError(f"{source}: missing scenario key 'name'")
    values = {}
    for key, value in raw.items():
        if key in ("name", "description", "gear"):
            if not isinstance(value, str):
                raise ParameterError(f"{source}: scenario key {key!r} must be text")
            values[key] = value
        else:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParameterError(f"{source}: scenario key {short(key)} must be a number, got {short(value)}")
            values[key] = float(value)
    return Scenario(**values)


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A built-in scenario by name (``snap_start``) or a YAML file."""
    p = Path(name_or_path)
    if not p.suffix:
        builtin = resources.files("sim_core") / "data" / SCENARIO_DIR / f"{name_or_path}.yaml"
        if not builtin.is_file():
            raise ParameterError(f"no built-in scenario {str(name_or_path)!r}; have: {', '.join(builtin_scenarios())}")
        p = Path(str(builtin))
    from .userfiles import load_yaml, read_text

    raw = load_yaml(read_text(p, "scenario file"), str(p))
    return from_mapping(raw, str(p))


def builtin_scenarios() -> list[str]:
    folder = resources.files("sim_core") / "data" / SCENARIO_DIR
    return sorted(Path(str(f)).stem for f in folder.iterdir() if str(f).endswith(".yaml"))
