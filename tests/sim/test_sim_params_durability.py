"""The durability section of the parameter set: post-processing only, optional in files."""
import pytest
import yaml

from sim_core import ParameterError, load_params, reference_vehicle_path
from sim_core.params import dynamics_dict, from_dict, to_dict


def test_reference_durability_section(params):
    assert params.durability.wohler_exponent == 8.0
    assert params.durability.reference_cycles == 1_000_000


def test_a_file_without_the_section_gets_the_reference_values(tmp_path, params):
    raw = yaml.safe_load(reference_vehicle_path().read_text())
    del raw["durability"]
    raw["vehicle"]["mass_kg"] = 1500
    p = tmp_path / "old.yaml"
    p.write_text(yaml.safe_dump(raw))
    m = load_params(p, {"durability.wohler_exponent": 5.0})
    assert m.vehicle.mass_kg == 1500 and m.durability.wohler_exponent == 5.0
    assert m.durability.reference_cycles == params.durability.reference_cycles
    d = to_dict(params)
    del d["durability"]
    assert from_dict(d) == params  # e.g. a parameter set recorded in an older bag


def test_a_present_section_is_checked_like_any_other(tmp_path):
    raw = yaml.safe_load(reference_vehicle_path().read_text())
    del raw["durability"]["reference_cycles"]
    p = tmp_path / "partial.yaml"
    p.write_text(yaml.safe_dump(raw))
    with pytest.raises(ParameterError, match="missing key durability.reference_cycles"):
        load_params(p)
    with pytest.raises(ParameterError, match=r"--set durability.wohler_exponent=0: must be > 0"):
        load_params(None, {"durability.wohler_exponent": 0})


def test_durability_does_not_belong_to_the_dynamics(params):
    other = params.replace({"durability.wohler_exponent": 5.0})
    assert other != params and dynamics_dict(other) == dynamics_dict(params)
    assert "durability" not in dynamics_dict(params) and set(to_dict(params)) - set(dynamics_dict(params)) == {"durability"}
