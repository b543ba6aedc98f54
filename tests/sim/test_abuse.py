"""Repeated abuse (issue 23): the exact cool-down, temperatures carried between events."""
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sim_core import load_params, load_scenario
from sim_core.abuse import cool_down, run_repeated
from sim_core.errors import ParameterError
from sim_core.laws import THERMAL_PARAMS, thermal_rates
from sim_core.thermal import with_thermal


def test_cool_down_is_the_network_without_heat(params):
    from sim_core.description import structure

    hot = with_thermal(params)
    values = structure(hot).thermal.values
    start = np.array([180.0, 120.0, 90.0])
    args = [values[k] for k in THERMAL_PARAMS]
    init = np.array([values["facing_initial_c"], values["pressure_plate_initial_c"], values["flywheel_initial_c"]])
    sol = solve_ivp(lambda t, y: thermal_rates(y[0], y[1], y[2], 0.0, *args)[:3], (0.0, 27.0), start - init,
                    rtol=1e-11, atol=1e-11)
    np.testing.assert_allclose(cool_down(values, start, 27.0), init + sol.y[:, -1], rtol=1e-8)
    assert cool_down(values, start, 1e6) == pytest.approx([hot.clutch_thermal.ambient_c] * 3)  # all the way down, in the end


def test_events_carry_the_clutch_temperatures(params):
    sc = load_scenario("snap_start").replace(duration_s=1.0, record_interval_s=1e-3)
    res = run_repeated(params, sc, events=3, interval_s=20.0)
    e = res.events
    assert [x.index for x in e] == [1, 2, 3] and e[2].start_s == 40.0
    assert e[0].start_c == (40.0, 40.0, 40.0)
    for a, b in zip(e, e[1:]):  # each start: the previous end, cooled for 19 s
        assert b.start_c[1] < a.end_c[1] and b.start_c[1] > a.start_c[1]  # cooled, but not back down
        assert b.peak_c[0] > a.peak_c[0]
        assert b.slip_energy_j == pytest.approx(a.slip_energy_j, rel=0.02)
    with pytest.raises(ParameterError, match="at least the event's duration"):
        run_repeated(params, sc, events=2, interval_s=0.5)


def test_repeated_abuse_as_a_duty_cycle_event(tmp_path, params):
    from sim_core.durability import evaluate_duty_cycle, load_duty_cycle
    from sim_core.yaml_lines import InputFileError

    text = """name: t
events:
  - label: single
    scenario: snap_start
    scenario_set: {duration_s: 1.0, record_interval_s: 0.001}
    count: 10
  - label: twice
    scenario: snap_start
    scenario_set: {duration_s: 1.0, record_interval_s: 0.001}
    repeat: {events: 2, interval_s: 30}
    count: 10
elements: [driveshaft_lh]
"""
    path = tmp_path / "duty.yaml"
    path.write_text(text)
    res = evaluate_duty_cycle(load_duty_cycle(path), params)
    single, twice = res.events
    assert twice.event.repeat == 2
    # the clutch stays below its fade temperature: each run of the pair counts as the single one
    assert twice.per_event["driveshaft_lh"].damage_sum == pytest.approx(2 * single.per_event["driveshaft_lh"].damage_sum,
                                                                          rel=1e-6)
    path.write_text(text.replace("events: 2,", "events: 0,"))
    with pytest.raises(InputFileError, match="duty.yaml:10: events.1.repeat.events: a whole number"):
        load_duty_cycle(path)


def test_set_reaches_the_thermal_clutch_the_command_adds(capsys):
    """``--set clutch_thermal.KEY`` where the command runs a thermal clutch the parameter file
    does not have (abuse always, simulate --thermal): it was refused as 'no section'."""
    import argparse
    import json

    from sim_core.cli import main as driveline
    from sim_core.cli_common import params_from_args

    def ns(*sets):
        return argparse.Namespace(params=None, set=list(sets))

    got = params_from_args(ns("clutch_thermal.facing_initial_c=300", "clutch.max_clamp_load_n=5000"), thermal=True)
    assert got.clutch_thermal.facing_initial_c == 300.0 and got.clutch.max_clamp_load_n == 5000.0
    assert params_from_args(ns()).clutch_thermal is None  # no thermal clutch unless the run asks for one
    with pytest.raises(ParameterError, match="no section 'clutch_thermal'"):
        params_from_args(ns("clutch_thermal.facing_initial_c=300"))
    with pytest.raises(ParameterError, match=r"--set clutch_thermal.nope=1: unknown key"):
        params_from_args(ns("clutch_thermal.nope=1"), thermal=True)
    with pytest.raises(ParameterError, match=r"--set clutch_thermal.facing_initial_c=-500: must be within"):
        params_from_args(ns("clutch_thermal.facing_initial_c=-500"), thermal=True)
    # mu_k of a thermal clutch is its table's: a --set of clutch.mu_kinetic would change nothing
    # (a user test: two values, bit-identical results, no word), so it is refused
    with pytest.raises(ParameterError, match=r"--set clutch.mu_kinetic=0.2: has no effect with a thermal clutch"):
        params_from_args(ns("clutch.mu_kinetic=0.2"), thermal=True)
    assert params_from_args(ns("clutch.mu_kinetic=0.2")).clutch.mu_kinetic == 0.2  # the plain clutch takes it
    assert driveline(["simulate", "--thermal", "--set", "clutch.mu_kinetic=0.2"]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        "driveline simulate: error: --set clutch.mu_kinetic=0.2: has no effect with a thermal clutch: its mu_k comes "
        "from clutch_thermal.mu_kinetic_points at the facing temperature; change clutch_thermal.* instead (or run "
        "without the thermal clutch)"]

    assert driveline(["abuse", "--events", "1", "--event-duration", "0.3", "--json",
                      "--set", "clutch_thermal.facing_initial_c=300"]) == 0
    event = json.loads(capsys.readouterr().out)["events"][0]
    assert event["temperature_start_c"] == {"facing": 300.0, "pressure_plate": 40.0, "flywheel": 40.0}
    assert event["mu_kinetic_start"] < 0.27  # the hot facing's mu_k (the table falls above 200 C)


def test_a_sequence_has_a_bound_and_says_so():
    """100 000 events ran silently for hours (probe of issue 23, F6): one line up front."""
    from sim_core.abuse import MAX_EVENTS
    from sim_core.cli import main as driveline

    assert driveline(["abuse", "--events", str(MAX_EVENTS + 1)]) == 2
    with pytest.raises(ParameterError, match=f"at most {MAX_EVENTS}"):
        run_repeated(with_thermal(load_params()), load_scenario("snap_start"), events=100_000)
