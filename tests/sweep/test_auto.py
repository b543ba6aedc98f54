"""`integrator: auto` (sim_core/sweep/auto.py) and outputs without a recorded time series:
fast where its accuracy gate holds, RK4 where fast gives up or the clutch re-slips, the
integrator named in every row; the shipped example's results within fast's accuracy."""
import math
from pathlib import Path

import pytest

from sim_core import load_params, load_scenario, simulate
from sim_core.simulator import SimulationDiverged
from sim_core.sweep import load_spec
from sim_core.sweep.auto import FAST_OUTPUTS, outside_gate
from sim_core.sweep.design import build_design
from sim_core.sweep.evaluate import Case, Chunk, Job, collect_outputs, evaluate_chunk, run_variants, simulate_case
from sim_core.sweep.models import driveline_output_names

ROOT = Path(__file__).resolve().parents[2]
SERIES = ("ring_frequency_hz", "fft_peak_hz", "durability")
END_OUTPUTS = [o for o in driveline_output_names() if not o.startswith(SERIES)]
OUTS = ["peak_torque_nm.driveshaft_lh", "clutch_lockup_time_s", "clutch_slip_energy_j",
        "durability.driveshaft_lh.det_range_nm"]
# the fast integrator's stated accuracy (docs/performance.md, the gate of tests/sim)
REL_TOL, TIME_TOL_S = 0.005, 2e-3


def _same(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


@pytest.mark.parametrize("integrator", ["fast", "rk4"])
def test_outputs_without_a_time_series_are_the_same_without_recording(integrator):
    """Peaks, lock-up, re-slips and end values from the two-row run equal those of the fully
    recorded one, bit for bit (a re-slipping case too)."""
    p = load_params()
    sc = load_scenario("snap_start").replace(duration_s=1.0)
    for q in (p, p.replace({"clutch.slip_torque_law": "capacity", "clutch.max_clamp_load_n": 8000})):
        full = simulate_case(Case(0, q, sc), integrator, record=True)
        bare = simulate_case(Case(0, q, sc), integrator, record=False)
        assert bare.data.shape[0] == 2 < full.data.shape[0]
        a, b = collect_outputs(full, END_OUTPUTS), collect_outputs(bare, END_OUTPUTS)
        assert all(_same(a[k], b[k]) for k in END_OUTPUTS), {k: (a[k], b[k]) for k in END_OUTPUTS if not _same(a[k], b[k])}


def test_a_clutch_body_peak_temperature_is_the_recorded_peak_not_the_end_value():
    """peak_c is read off the recorded series (with only the two end rows it came out as the
    larger of the start and end values: 101.1 against 102.8 C in a 2 s snap-start)."""
    from sim_core.thermal import temperatures, with_thermal

    q = with_thermal(load_params(), facing_initial_c=100.0)
    sc = load_scenario("snap_start").replace(duration_s=0.8, record_interval_s=1e-3)
    want = temperatures(simulate(sc, q))["facing"]
    assert want["peak_c"] > want["final_c"]  # the facing cools after lock-up: the case that tells
    (row,) = run_variants([Case(0, q, sc)], ["clutch_temperatures_c.facing.peak_c",
                                             "clutch_temperatures_c.facing.final_c"], "rk4")
    assert row["clutch_temperatures_c.facing.peak_c"] == want["peak_c"]
    assert row["clutch_temperatures_c.facing.final_c"] == want["final_c"]


def test_auto_runs_rk4_where_fast_gives_up_or_the_clutch_re_slips():
    p = load_params()
    sc = load_scenario("snap_start").replace(duration_s=1.2)
    cases = [Case(0, p, sc),
             Case(1, p.replace({"clutch.slip_torque_law": "capacity", "clutch.max_clamp_load_n": 8000}), sc),
             Case(2, p.replace({"clutch.slip_torque_law": "capacity", "clutch.max_clamp_load_n": 10000,
                                "clutch.mu_kinetic_gradient_s_per_m": -0.005}), sc),
             Case(3, p.replace({"left.halfshaft_stiffness_nm_per_rad": 1e12}), sc)]  # RK4 diverges too
    expected = {}
    for c in cases:  # what fast does on its own, independently of the sweep code
        try:
            expected[c.index] = "rk4" if simulate(c.scenario, c.params, integrator="fast").breakaways else "fast"
        except SimulationDiverged:
            expected[c.index] = "rk4 (gave up)"
    assert set(expected.values()) == {"fast", "rk4", "rk4 (gave up)"}, expected  # every branch exercised
    auto = run_variants(cases, OUTS, "auto")
    fast, rk4 = run_variants(cases, OUTS, "fast"), run_variants(cases, OUTS, "rk4")
    for row, f, r in zip(auto, fast, rk4):
        want = expected[row["variant"]]
        assert row["integrator"] == want.split()[0]
        same_as = f if want == "fast" else r
        assert all(_same(row[o], same_as[o]) for o in OUTS) and row["error"] == same_as["error"]
        if want == "fast":
            assert row["integrator_note"] is None
        elif want == "rk4":
            assert row["integrator_note"].startswith("stick-slip: fast saw ")
        else:
            assert "fast integrator" in row["integrator_note"] and "t = " in row["integrator_note"]
    assert auto[3]["error"].startswith("SimulationDiverged: simulation diverged")  # RK4's own message


def test_auto_runs_rk4_for_an_output_outside_the_fast_gate():
    assert outside_gate(OUTS) == []
    assert outside_gate(["peak_torque_nm.gear_mesh", "durability.driveshaft_lh.cycles", "peak_torque_nm.tyre_lh"]) == [
        "peak_torque_nm.gear_mesh", "durability.driveshaft_lh.cycles"]
    sc = load_scenario("snap_start").replace(duration_s=0.3)
    (row,) = run_variants([Case(0, load_params(), sc)], ["peak_torque_nm.clutch_damper"], "auto")
    assert row["integrator"] == "rk4" and "peak_torque_nm.clutch_damper" in row["integrator_note"]


@pytest.mark.parametrize("scenario,ramp_s", [("snap_start_reverse", None), ("snap_start", 0.2)])
def test_gated_outputs_agree_with_rk4(scenario, ramp_s):
    """Two of the cases FAST_OUTPUTS was measured on (all 13 gate cases: sim_core/sweep/auto.py):
    every output auto takes from fast is within the gate's tolerances of 10 us RK4."""
    sc = load_scenario(scenario)
    if ramp_s:
        sc = sc.replace(clamp_ramp_s=ramp_s)
    names = sorted(FAST_OUTPUTS)
    f = collect_outputs(simulate(sc, integrator="fast"), names)
    r = collect_outputs(simulate(sc), names)
    off = []
    for n in names:
        if n.startswith("peak_time_s") or n == "clutch_lockup_time_s":
            ok = abs(f[n] - r[n]) <= TIME_TOL_S
        else:
            ok = _same(f[n], r[n]) or abs(f[n] - r[n]) <= REL_TOL * abs(r[n])
        if not ok:
            off.append(f"{n}: fast {f[n]:.6g}, rk4 {r[n]:.6g}")
    assert not off, off


def test_shipped_example_with_auto_is_rk4_within_the_fast_accuracy():
    """examples/sweep_clutch_spread.yaml (integrator: auto) against the same variants with
    RK4, on a Sobol' design of N = 4 (24 of its variants' kind, the full 2 s)."""
    spec = load_spec(ROOT / "examples" / "sweep_clutch_spread.yaml")
    assert spec.integrator == "auto"
    small = type(spec.design)(**{**vars(spec.design), "samples": 4})
    spec = type(spec)(**{**vars(spec), "design": small})
    design = build_design(spec)
    variants = tuple((i, design.row(i)) for i in range(design.size))
    base = dict(model="driveline", outputs=spec.outputs, base_params=spec.base_params(), scenario=spec.load_scenario())
    auto = evaluate_chunk(Chunk(Job(integrator="auto", **base), variants))
    ref = evaluate_chunk(Chunk(Job(integrator="rk4", **base), variants))
    assert len(auto) == design.size == 24 and all(r["error"] is None for r in auto + ref)
    assert {r["integrator"] for r in auto} == {"fast"} and {r["integrator"] for r in ref} == {"rk4"}
    for a, r in zip(auto, ref):
        for o in spec.outputs:
            tol = TIME_TOL_S if o == "clutch_lockup_time_s" else REL_TOL * abs(r[o])
            assert abs(a[o] - r[o]) <= tol, (a["variant"], o, a[o], r[o])


def test_study_auto_names_the_integrator_of_each_row():
    """`driveline study --integrator auto`: fast rows where the gate holds, RK4 where the clutch
    re-slips (the capacity law at 8 kN), each row and the table say which."""
    from sim_core.studies import run_study, table_text

    p = load_params()
    fast = run_study("ramp", p, jobs=1, progress=False, integrator="auto")
    assert [r.integrator for r in fast.results] == ["fast"] * 3
    slip = run_study("ramp", p.replace({"clutch.slip_torque_law": "capacity", "clutch.max_clamp_load_n": 8000}),
                     jobs=1, progress=False, integrator="auto")
    ref = run_study("ramp", p.replace({"clutch.slip_torque_law": "capacity", "clutch.max_clamp_load_n": 8000}),
                    jobs=1, progress=False)
    assert [r.integrator for r in slip.results] == ["rk4"] * 3
    assert [r.peak_nm for r in slip.results] == [r.peak_nm for r in ref.results]
    assert "integrator auto: 0 rows fast (0.5 ms), 3 rk4" in table_text(slip)
    assert {row["integrator"] for row in fast.as_dict()["rows"]} == {"fast"}


def test_fast_chunks_hold_about_half_a_second_of_a_worker_cpu():
    """auto/fast tasks: TASK_S of the warm-up variant's CPU seconds (its wall time, stretched by
    other jobs on a shared core, made tasks 2-3 x too small), within a quarter of each worker's
    share and FAST_CHUNK_CAP; rk4 keeps whole lock-step blocks."""
    import dataclasses

    from sim_core.sweep.evaluate import warm_up
    from sim_core.sweep.run import FAST_CHUNK_CAP, TASK_S, auto_chunk_size
    from sim_core.vector import NV

    spec = load_spec(ROOT / "examples" / "sweep_clutch_spread.yaml")
    assert spec.integrator == "auto"
    report = warm_up(Job(spec.model, spec.outputs, spec.integrator, spec.base_params(), spec.load_scenario()))
    assert 0 < report["variant_cpu_s"] < 1.0 and report["variant_s"] > 0
    assert auto_chunk_size(spec, 10_240, 2, 0.0125) == round(TASK_S / 0.0125)
    assert auto_chunk_size(spec, 10_240, 2, 1e-4) == FAST_CHUNK_CAP
    assert auto_chunk_size(spec, 100, 2, 1e-4) == 13  # four tasks per worker at least
    assert auto_chunk_size(dataclasses.replace(spec, integrator="rk4"), 10_240, 2, 0.0125) == NV


def test_auto_runs_a_driveline_fast_refuses_under_rk4_and_says_why():
    """An absorber on J1 (the engine's inertia): the fast integrator refuses the driveline at
    its start, so auto runs the variant under RK4 with that reason, the same numbers as RK4
    (found by a user test: every variant failed with NaN outputs)."""
    from sim_core.params import from_dict, to_dict

    p = load_params()
    m = from_dict({**to_dict(p), "absorbers": {"dmf": {  # tests/sim/test_absorbers.py's flywheel absorber
        "kind": "tuned", "at": "J1", "inertia_kg_m2": 0.02, "stiffness_nm_per_rad": 711.0,
        "damping_nm_s_per_rad": 0.75}}}, source="test absorbers")
    case = Case(0, m, load_scenario("snap_start").replace(duration_s=0.05))
    auto, = run_variants([case], OUTS, "auto")
    rk4, = run_variants([case], OUTS, "rk4")
    assert auto["integrator"] == "rk4" and "no coupling on the engine's inertia J1" in auto["integrator_note"]
    assert not auto.get("error") and all(_same(auto[k], rk4[k]) for k in OUTS), (auto, rk4)
    fast, = run_variants([case], OUTS, "fast")
    assert fast["integrator"] == "fast" and "use --integrator rk4" in fast["error"]
    assert all(math.isnan(fast[k]) for k in OUTS)


def test_auto_runs_rk4_where_the_fft_window_runs_past_the_end_of_the_run():
    """fft_peak_hz reads 1.5 s after the peak (at ~0.12 s): a 1.2 s run cuts that window, where
    fast's and RK4's readings part (a user test: 1.4 % apart), so auto runs RK4 there; a 2 s
    run holds the whole window and stays fast."""
    outs = ["peak_torque_nm.driveshaft_lh", "fft_peak_hz.driveshaft_lh"]
    p = load_params()
    cut, whole = (Case(i, p, load_scenario("snap_start").replace(duration_s=d)) for i, d in ((0, 1.2), (1, 2.0)))
    rows = run_variants([cut, whole], outs, "auto")
    assert rows[0]["integrator"] == "rk4" and "fft_peak_hz.driveshaft_lh: its 1.5 s window" in rows[0]["integrator_note"]
    assert rows[1]["integrator"] == "fast" and not rows[1].get("integrator_note")
    rk4 = run_variants([cut], outs, "rk4")[0]
    assert rows[0]["fft_peak_hz.driveshaft_lh"] == rk4["fft_peak_hz.driveshaft_lh"]
