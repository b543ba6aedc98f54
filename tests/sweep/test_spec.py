"""Sweep specs: a bad spec fails with one line naming the file and the line to fix."""
from __future__ import annotations

import pytest

from sim_core.cli import main
from sim_core.params import builtin_params_path
from sim_core.sweep import SpecError, load_spec

from .conftest import write_spec

GOOD = """\
name: checks
scenario: snap_start
scenario_set:
  duration_s: 0.3
design:
  method: monte_carlo
  samples: 8
parameters:
  clutch.mu_kinetic:
    range: [0.25, 0.30]
  vehicle.mass_kg:
    distribution: normal
    mean: 1400
    std: 50
outputs:
  - peak_torque_nm.driveshaft_lh
"""


def test_the_good_spec_loads(tmp_path):
    s = load_spec(write_spec(tmp_path, GOOD))
    assert s.input_names == ("clutch.mu_kinetic", "vehicle.mass_kg")
    assert s.parameters[0].line == 9 and s.parameters[1].kind == "normal"
    assert s.integrator == "rk4" and s.design.seed == 1 and s.scenario_set == {"duration_s": 0.3}


@pytest.mark.parametrize("old, new, line, words", [
    # unknown keys
    ("clutch.mu_kinetic:", "clutch.mu_kinetk:", 9, "unknown parameter (did you mean clutch.mu_kinetic?)"),
    ("clutch.mu_kinetic:", "scenario.clamp_ramp:", 9, "unknown scenario field"),
    ("outputs:", "outptus: []\noutputs:", 15, "unknown key"),
    ("    std: 50", "    std: 50\n    sigma: 3", 15, "unknown key"),
    ("peak_torque_nm.driveshaft_lh", "peak_torque_nm.driveshaft_lx", 16, "did you mean peak_torque_nm.driveshaft_lh"),
    ("monte_carlo", "latin_square", 6, "unknown design"),
    # empty ranges and lists
    ("[0.25, 0.30]", "[0.30, 0.30]", 10, "empty range"),
    ("[0.25, 0.30]", "[0.30, 0.25]", 10, "empty range"),
    ("range: [0.25, 0.30]", "values: []", 10, "empty list of values"),
    ("parameters:\n  clutch.mu_kinetic:\n    range: [0.25, 0.30]\n  vehicle.mass_kg:\n    distribution: normal\n"
     "    mean: 1400\n    std: 50\n", "parameters: {}\n", 8, "no parameters"),
    # wrong types
    ("[0.25, 0.30]", "[low, 0.30]", 10, "expected a number"),
    ("[0.25, 0.30]", "0.25", 10, "expected [low, high]"),
    ("samples: 8", "samples: many", 7, "expected a whole number"),
    ("samples: 8", "samples: 8.5", 7, "expected a whole number"),
    ("vehicle.mass_kg:", "engine.full_load_torque_nm:", 11, "wrong type: a list parameter"),
    ("clutch.mu_kinetic:", "clutch.slip_torque_law:", 9, "wrong type: a text parameter"),
    ("    mean: 1400", "    mean: heavy", 13, "expected a number"),
    ("design:\n  method: monte_carlo\n  samples: 8\n", "design: sobol\n", 5, "expected a mapping"),
    # values the parameter set refuses, and design rules
    ("    mean: 1400", "    mean: -1400", 11, "must be > 0"),
    ("[0.25, 0.30]", "[0.25, 0.40]", 9, "must be >= clutch.mu_kinetic"),
    ("name: checks", "name: checks\nintegrator: euler", 2, "integrator 'euler' is not available"),
    ("monte_carlo\n  samples: 8", "sobol\n  samples: 10", 7, "power of 2"),
    ("monte_carlo", "morris", 11, "bounded inputs"),
    ("monte_carlo\n  samples: 8", "grid", 8, "needs 'points'"),  # the spec is one line shorter
    ("    std: 50", "    std: 0", 14, "must be > 0"),
    ("[0.25, 0.30]", "[0.25, 0.30", 11, "not valid YAML"),
    # an input the model ignores: a thermal clutch takes mu_k from its table (a user test: every
    # variant gave the same outputs, so a Sobol' index of 0 for friction)
    ("name: checks", "name: checks\nthermal: true", 10, "has no effect with a thermal clutch"),
    # a base set the fast integrator cannot run at all: refused before anything runs (a user
    # test: every row failed, exit 0)
    ("name: checks", f"name: checks\nintegrator: fast\nparams: {builtin_params_path('measured_car')}", 2,
     "no tyre-road slip model (the parameter set has a tyre_road section): use integrator: auto"),
])
def test_bad_spec_names_file_and_line(tmp_path, capsys, old, new, line, words):
    assert old in GOOD
    p = write_spec(tmp_path, GOOD.replace(old, new, 1))
    with pytest.raises(SpecError) as exc:
        load_spec(p)
    msg = str(exc.value)
    assert msg.startswith(f"{p}:{line}:") and words in msg, msg
    # the command line says the same in one line, no traceback, exit status 2
    assert main(["sweep", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.strip().splitlines() == [f"driveline sweep: error: {msg}"]
    assert not (tmp_path / "o").exists()


def test_missing_and_unreadable_specs(tmp_path, capsys):
    assert main(["sweep", str(tmp_path / "none.yaml")]) == 2
    assert "cannot read sweep spec" in capsys.readouterr().err
    p = write_spec(tmp_path, GOOD.replace("outputs:\n  - peak_torque_nm.driveshaft_lh\n", ""))
    with pytest.raises(SpecError, match=r":1: missing key 'outputs'"):
        load_spec(p)


def test_cli_set_reaches_the_base_and_is_checked(tmp_path, capsys):
    p = write_spec(tmp_path, GOOD)
    s = load_spec(p, extra_overrides={"clutch.mu_static": 0.35})
    assert s.base_params({"clutch.mu_static": 0.35}).clutch.mu_static == 0.35
    assert main(["sweep", str(p), "--set", "clutch.mu_static=-1", "--out", str(tmp_path / "o")]) == 2
    assert "clutch.mu_static" in capsys.readouterr().err


def test_an_existing_output_directory_is_never_overwritten(tmp_path, capsys):
    p = write_spec(tmp_path, GOOD)
    out = tmp_path / "o"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    assert main(["sweep", str(p), "--out", str(out)]) == 2
    assert "not empty" in capsys.readouterr().err and (out / "notes.txt").read_text() == "mine"


def test_the_shipped_examples_load():
    from pathlib import Path

    from sim_core.durability import load_duty_cycle
    from sim_core.sweep.design import build_design

    root = Path(__file__).resolve().parents[2] / "examples"
    s = load_spec(root / "sweep_clutch_spread.yaml")
    assert s.design.method == "sobol" and build_design(s).size == 64 * (4 + 2)
    assert "scenario.clamp_ramp_s" in s.input_names and s.load_scenario().duration_s == 2.0
    d = load_duty_cycle(root / "duty_cycle_240000km.yaml")
    assert d.life_km == 240000 and [e.count for e in d.events] == [240, 2400, 240000]
