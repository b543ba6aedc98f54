"""A sweep's run records, of the coupling torques, only those its outputs read
(Simulator(record_channels="series", record_torques=...)): the fast integrator then
evaluates just those couplings' laws at a record instead of the whole right-hand side.
Every recorded value must be the very one a full series recording holds."""
import math

import numpy as np
import pytest

from sim_core import load_params, load_scenario
from sim_core.batch import simulator_for
from sim_core.inputs import drive
from sim_core.params import from_dict, to_dict
from sim_core.simulator import check_step_s
from sim_core.sweep.evaluate import Case, collect_outputs, run_variants, series_torques, simulate_case

ABSORBERS = {  # the topology of tests/sim/test_absorbers.py (its kernels compile once a suite)
    "absorber": {"kind": "tuned", "at": "J3", "inertia_kg_m2": 0.005, "stiffness_nm_per_rad": 5.0,
                 "damping_nm_s_per_rad": 0.02},
    "nes": {"kind": "nes_cubic", "at": "J7", "inertia_kg_m2": 0.2, "cubic_stiffness_nm_per_rad3": 2.0e4,
            "damping_nm_s_per_rad": 0.5},
}


def _run(sc, p, integrator, torques):
    sim = simulator_for(sc, p, step_s=check_step_s(None, integrator), integrator=integrator,
                        record_channels="series", record_torques=torques)
    drive(sim, sc.inputs(), sc.duration_s, output=False)
    return sim


def _models():
    from sim_core.thermal import with_thermal

    p = load_params()
    return {"reference": p, "thermal": with_thermal(p, facing_initial_c=100.0),
            "absorbers": from_dict({**to_dict(p), "absorbers": ABSORBERS}, source="test absorbers")}


@pytest.mark.parametrize("integrator, duration_s", [("fast", 1.0), ("rk4", 0.3)])
def test_recording_some_torques_keeps_every_other_series_value_and_refuses_the_rest(integrator, duration_s):
    sc = load_scenario("snap_start").replace(duration_s=duration_s)
    for name, p in _models().items():
        if integrator == "rk4" and name != "reference":
            continue  # RK4 picks its rows from the series recording: one topology shows it
        full = _run(sc, p, integrator, None).history()
        lay = full.layout
        for torques in (("driveshaft_lh",), ("tyre_rh", "clutch_damper"), ()):
            sim = _run(sc, p, integrator, torques)
            h = sim.history()
            dropped = {f"torque_{c}_nm" for c in lay.coupling_names if c not in torques}
            assert h.channels == tuple(c for c in lay.series_channels if c not in dropped), (name, torques)
            assert h.data.shape == (full.data.shape[0], len(h.channels))
            for c in h.channels:
                assert np.array_equal(h.channel(c), full.channel(c)), (name, torques, c)
            for c in dropped:
                with pytest.raises(KeyError, match=c):
                    h.channel(c)
            assert h.peak_table() == full.peak_table() and h.lockup_time_s == full.lockup_time_s
            if integrator == "fast" and torques == ("driveshaft_lh",):
                # the other laws were not evaluated after t = 0: their columns of the buffer are NaN
                raw = sim._series[1:sim._used, len(h.channels):]
                assert raw.shape[1] == len(dropped) and np.isnan(raw).all(), name


def test_the_sweep_records_the_torques_its_outputs_read_with_the_same_outputs():
    outputs = ["peak_torque_nm.driveshaft_lh", "clutch_lockup_time_s", "clutch_slip_energy_j",
               "durability.driveshaft_lh.det_range_nm", "durability.driveshaft_lh.cycles",
               "ring_frequency_hz.driveshaft_rh", "fft_peak_hz.driveshaft_rh", "wheel_speed_final_rad_s.lh"]
    assert series_torques(outputs) == ("driveshaft_lh", "driveshaft_rh")
    assert series_torques(["peak_torque_nm.driveshaft_lh", "clutch_temperatures_c.facing.peak_c"]) == ()
    sc = load_scenario("snap_start").replace(duration_s=1.5)
    p = load_params()
    case = Case(0, p, sc)
    h = simulate_case(case, "fast", True, series_torques(outputs))
    assert "torque_driveshaft_lh_nm" in h.channels and "torque_gear_mesh_nm" not in h.channels
    want = collect_outputs(simulate_case(case, "fast", True), outputs)
    got = collect_outputs(h, outputs)
    assert got == want
    row = run_variants([case], outputs, "fast")[0]
    assert all(row[k] == want[k] or (math.isnan(row[k]) and math.isnan(want[k])) for k in outputs)


def test_record_torques_refuses_what_it_cannot_record_by_name():
    sc = load_scenario("snap_start").replace(duration_s=0.01)
    p = load_params()
    with pytest.raises(ValueError, match="no coupling 'halfshaft_lh'.*driveshaft_lh"):
        simulator_for(sc, p, integrator="fast", record_channels="series", record_torques=["halfshaft_lh"])
    with pytest.raises(ValueError, match="needs record_channels='series'"):
        simulator_for(sc, p, integrator="fast", record_torques=["driveshaft_lh"])
    with pytest.raises(ValueError, match="list of coupling names"):
        simulator_for(sc, p, integrator="fast", record_channels="series", record_torques="driveshaft_lh")
