"""The thermal clutch: the reference clutch's thermal network (``sim_core/data/
clutch_thermal.yaml``) and what a run tells of it (temperatures, the heat's balance).

The network itself is one element of the description (``description.thermal_elements``,
the law :func:`sim_core.laws.thermal_rates`, mu_k by :func:`sim_core.laws.interp2`),
integrated with the driveline by RK4 and the fast integrator alike; a parameter set
without a ``clutch_thermal`` section has no such element, and its results are the
study's, bit for bit.
"""
from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np

from .layout import THERMAL_CHANNELS
from .params import ParameterError, VehicleModel, from_dict, to_dict

SECTION_FILE = "clutch_thermal.yaml"
BODIES = ("facing", "pressure_plate", "flywheel")


def reference_section() -> dict:
    """The reference clutch's ``clutch_thermal`` section, as the file has it."""
    from .userfiles import load_yaml

    path = Path(str(resources.files("sim_core") / "data" / SECTION_FILE))
    return load_yaml(path.read_text(), str(path))["clutch_thermal"]


# a thermal clutch's mu_k is its table at the facing's temperature (codegen's thermal_mu): an
# override of clutch.mu_kinetic would change nothing, silently, so it is refused (sweeps, --set)
THERMAL_REPLACES = "clutch.mu_kinetic"
THERMAL_REPLACES_WHY = ("has no effect with a thermal clutch: its mu_k comes from clutch_thermal.mu_kinetic_points "
                        "at the facing temperature; change clutch_thermal.* instead (or run without the thermal clutch)")


def refuse_ignored_by_thermal(params: VehicleModel, overrides) -> None:
    """A --set the thermal clutch ignores: one clear error instead of an unchanged result."""
    if params.clutch_thermal is not None and THERMAL_REPLACES in overrides:
        raise ParameterError(f"--set {THERMAL_REPLACES}={overrides[THERMAL_REPLACES]}: {THERMAL_REPLACES_WHY}",
                             key=THERMAL_REPLACES, why=THERMAL_REPLACES_WHY)


def with_thermal(params: VehicleModel, **changes: float) -> VehicleModel:
    """The parameter set with a thermal clutch: its own section if it has one, else the
    reference clutch's; ``changes``: keys of the section to set (``facing_initial_c=150``)."""
    raw = to_dict(params)
    section = dict(raw.get("clutch_thermal") or reference_section())
    for k, v in changes.items():
        if k not in section:
            from .errors import ParameterError

            raise ParameterError(f"clutch_thermal has no key {k!r}")
        section[k] = v
    raw["clutch_thermal"] = section
    return from_dict(raw, source=params.source)


def soaked(params: VehicleModel, temperature_c: float) -> VehicleModel:
    """The thermal clutch with every body starting at one temperature (soaked)."""
    return with_thermal(params, **{f"{b}_initial_c": temperature_c for b in BODIES})


def temperatures(h) -> dict | None:
    """Start, peak and final temperature of each body [C] of a run with a thermal clutch."""
    if h.driveline.thermal is None:
        return None
    out = {}
    for body, ch in zip(BODIES, THERMAL_CHANNELS):
        y = h.channel(ch)
        out[body] = {"start_c": float(y[0]), "peak_c": float(np.max(y)), "final_c": float(y[-1])}
    return out


def heat_balance(h) -> dict | None:
    """The slip energy against the heat stored in the three bodies and given to ambient [J]."""
    th = h.driveline.thermal
    if th is None:
        return None
    v = th.values
    caps = (v["facing_j_per_k"], v["pressure_plate_j_per_k"], v["flywheel_j_per_k"])
    stored = sum(c * float(h.channel(ch)[-1] - h.channel(ch)[0]) for c, ch in zip(caps, THERMAL_CHANNELS))
    amb = float(h.channel("energy_clutch_ambient_j")[-1] - h.channel("energy_clutch_ambient_j")[0])
    slip = float(h.channel("energy_clutch_slip_j")[-1] - h.channel("energy_clutch_slip_j")[0])
    return {"slip_energy_j": slip, "heat_stored_j": stored, "heat_to_ambient_j": amb,
            "residual_j": slip - stored - amb}


def temperatures_text(h) -> str:
    t = temperatures(h)
    hb = heat_balance(h)
    lines = ["clutch temperatures [C] (start / peak / end):"]
    lines += [f"  {b:<15} {v['start_c']:7.1f} {v['peak_c']:7.1f} {v['final_c']:7.1f}" for b, v in t.items()]
    lines.append(f"heat: {hb['slip_energy_j'] / 1e3:.2f} kJ of slip = {hb['heat_stored_j'] / 1e3:.2f} kJ stored "
                 f"+ {hb['heat_to_ambient_j'] / 1e3:.3f} kJ to ambient (residual {hb['residual_j']:.2g} J)")
    return "\n".join(lines)
