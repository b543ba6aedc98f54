"""What a sweep evaluates: the driveline simulation, or the Ishigami function.

The Ishigami-Homma function is the standard check of global-sensitivity methods (its
Sobol' indices are known in closed form); running it through the same spec, design,
Dask and Parquet machinery verifies the sweep's sensitivity analysis on any cluster.
The function itself comes from SALib (SALib.test_functions.Ishigami).
"""
from __future__ import annotations

import difflib
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable

from ..durability import DURABILITY_ELEMENTS
from ..history import PEAK_ROWS
from ..params import ParameterError, refuse_scenario_set_override, scenario_run_ignores, to_dict

if TYPE_CHECKING:  # annotations only (spec.py imports this module)
    from ..yaml_lines import YamlFile
    from .spec import ParameterSpec, SweepSpec

SCENARIO_PREFIX = "scenario."  # a swept key naming a scenario field: scenario.clamp_ramp_s


@dataclass(frozen=True)
class Model:
    name: str
    uses_vehicle: bool
    output_names: Callable[[], list[str]]
    check_spec: Callable[["SweepSpec", "YamlFile", dict], None]


FREQUENCY_ELEMENTS = ("driveshaft_lh", "driveshaft_rh")
DURABILITY_FIGURES = ("cycles", "max_range_nm", "det_range_nm")


def driveline_output_names() -> list[str]:
    """Every output a driveline sweep can collect: the numeric leaves of
    ``driveline simulate --json`` (dotted), e.g. peak_torque_nm.driveshaft_lh."""
    names = [f"peak_torque_nm.{r}" for r in PEAK_ROWS] + [f"peak_time_s.{r}" for r in PEAK_ROWS]
    names += ["wheel_speed_final_rad_s.lh", "wheel_speed_final_rad_s.rh", "engine_speed_final_rpm",
              "clutch_lockup_time_s", "clutch_breakaways_after_lockup", "clutch_slip_energy_j"]
    names += [f"ring_frequency_hz.{e}" for e in FREQUENCY_ELEMENTS]
    names += [f"fft_peak_hz.{e}" for e in FREQUENCY_ELEMENTS]
    names += [f"durability.{e}.{k}" for e in DURABILITY_ELEMENTS for k in DURABILITY_FIGURES]
    names += [f"clutch_temperatures_c.{b}.{k}" for b in ("facing", "pressure_plate", "flywheel")
              for k in ("peak_c", "final_c")]  # a thermal clutch's (spec: thermal: true); NaN without one
    return names


# -- the driveline model's spec check: its keys against the vehicle parameter set ------------------
def check_vehicle_keys(spec: "SweepSpec", f: "YamlFile", extra_overrides: dict[str, Any]) -> None:
    """Every swept key exists, is a number (or a choice given as values), and each end of
    its range passes the parameter set's own checks; the base set itself loads."""
    from ..scenario import Scenario
    from ..thermal import THERMAL_REPLACES, THERMAL_REPLACES_WHY, refuse_ignored_by_thermal

    for key, value in extra_overrides.items():
        refuse_scenario_set_override(key, value)
    for key in spec.fixed:
        if scenario_run_ignores(key):
            raise f.error(("set", key), scenario_run_ignores(key))
    try:
        base = spec.base_params(extra_overrides)
    except ParameterError as exc:
        where = ("set",) if spec.fixed else ("params",)
        raise f.error(where, f"base parameter set: {exc}") from None
    refuse_ignored_by_thermal(base, extra_overrides)
    if base.clutch_thermal is not None and THERMAL_REPLACES in spec.fixed:
        raise f.error(("set", THERMAL_REPLACES), THERMAL_REPLACES_WHY)
    try:
        scenario = spec.load_scenario()
    except (ParameterError, TypeError) as exc:
        raise f.error(("scenario_set",) if spec.scenario_set else ("scenario",), str(exc)) from None
    if spec.integrator == "fast":  # a driveline fast cannot run: every row would fail (auto runs RK4 there)
        from ..description import structure
        from ..simulator import fast_refusal_of

        refusal = fast_refusal_of(base, structure(base, scenario.gear))
        if refusal:
            raise f.error(("integrator",), f"{refusal[0]}: use integrator: auto (RK4 for such variants) or rk4")
    flat = _flatten(to_dict(base))
    scen_fields = {k for k, v in vars(scenario).items() if isinstance(v, float)}
    swept = set(spec.input_names)
    for ps in spec.parameters:
        path = ("parameters", ps.key)
        if ps.key.startswith(SCENARIO_PREFIX):
            field_name = ps.key[len(SCENARIO_PREFIX):]
            if field_name not in scen_fields:
                raise f.error(path, f"unknown scenario field (have: {', '.join(sorted(scen_fields))})")
            if ps.is_text:
                raise f.error(path, "wrong type: a scenario field takes numbers")
            for v in _ends(ps):
                try:
                    Scenario(**{**vars(scenario), field_name: float(v)})
                except ParameterError as exc:
                    raise f.error(path, f"value {v:g}: {exc}") from None
            continue
        if scenario_run_ignores(ps.key):
            raise f.error(path, scenario_run_ignores(ps.key))
        if ps.key == THERMAL_REPLACES and base.clutch_thermal is not None:
            raise f.error(path, THERMAL_REPLACES_WHY)
        if ps.key not in flat:
            near = difflib.get_close_matches(ps.key, list(flat) + [SCENARIO_PREFIX + s for s in scen_fields], n=1)
            hint = f" (did you mean {near[0]}?)" if near else " (a dotted key as for --set, or scenario.FIELD)"
            raise f.error(path, f"unknown parameter{hint}")
        current = flat[ps.key]
        if isinstance(current, list):
            raise f.error(path, "wrong type: a list parameter; sweep a scalar parameter")
        if isinstance(current, str) and not ps.is_text:
            raise f.error(path, f"wrong type: a text parameter (now {current!r}); give 'values' with text")
        if not isinstance(current, str) and current is not None and ps.is_text:
            raise f.error(path, f"wrong type: a number parameter (now {current!r}), values are text")
        for v in _ends(ps):
            try:
                base.replace({ps.key: v})
            except ParameterError as exc:
                msg = str(exc)
                # a relation with another swept key is checked per variant, not here
                if any(o in msg for o in swept - {ps.key}):
                    continue
                raise f.error(path, f"value {v!r}: {msg.split(': ', 1)[-1]}") from None


def _ends(ps: "ParameterSpec") -> list:
    if ps.kind == "values":
        return list(ps.values)
    if ps.low is not None:
        return [ps.low, ps.high]
    return [ps.mean]  # an untruncated normal: at least its mean must be valid


def _flatten(d: dict, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


ISHIGAMI_INPUTS = ("x1", "x2", "x3")


def _check_ishigami(spec: "SweepSpec", f: "YamlFile", extra: dict) -> None:
    if extra:
        raise f.error(("model",), "the ishigami model takes no --set overrides")
    names = spec.input_names
    if tuple(sorted(names)) != ISHIGAMI_INPUTS:
        raise f.error(("parameters",), f"the ishigami model takes exactly x1, x2, x3 (got {', '.join(names)})")
    for ps in spec.parameters:
        if ps.is_text:
            raise f.error(("parameters", ps.key), "wrong type: the ishigami inputs are numbers")


def evaluate_ishigami(values: list[dict[str, Any]]) -> list[dict[str, float]]:
    import numpy as np
    from SALib.test_functions import Ishigami

    x = np.array([[v[k] for k in ISHIGAMI_INPUTS] for v in values], dtype=float).reshape(-1, 3)
    return [{"y": float(y)} for y in Ishigami.evaluate(x)]


MODELS = {
    "driveline": Model("driveline", True, driveline_output_names, check_vehicle_keys),
    "ishigami": Model("ishigami", False, lambda: ["y"], _check_ishigami),
}


def get_model(name: Any) -> Model:
    if name not in MODELS:
        raise KeyError(f"unknown model {name!r} (have: {', '.join(MODELS)})")
    return MODELS[name]
