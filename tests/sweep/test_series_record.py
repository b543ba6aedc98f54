"""What a sweep does per variant beyond a bare run, made cheaper without changing a result:
recording only the series channels (the generated record() into a narrower buffer), the
parameter set's replace() rebuilding only the sections an override touches, and the last
chunks of a fast sweep made smaller so the workers finish together."""
import gc
import math

import numpy as np
import pytest

from sim_core import load_params, load_scenario
from sim_core.batch import simulator_for
from sim_core.inputs import drive
from sim_core.params import ParameterError, _set_dotted, from_dict, to_dict
from sim_core.simulator import check_step_s
from sim_core.sweep.evaluate import Case, Chunk, Job, collect_outputs, evaluate_chunk, simulate_case
from sim_core.sweep.models import driveline_output_names
from sim_core.sweep.run import chunk_bounds


def _run(sc, p, integrator, channels):
    sim = simulator_for(sc, p, step_s=check_step_s(None, integrator), integrator=integrator,
                        record_channels=channels)
    drive(sim, sc.inputs(), sc.duration_s, output=False)
    return sim.history()


def _same(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


@pytest.mark.parametrize("integrator, duration_s", [("fast", 1.0), ("rk4", 0.4)])
def test_series_recording_holds_the_full_recordings_values_and_gives_every_output(integrator, duration_s):
    from sim_core.thermal import with_thermal

    sc = load_scenario("snap_start").replace(duration_s=duration_s)
    for p in (load_params(), with_thermal(load_params(), facing_initial_c=100.0)):
        full, series = _run(sc, p, integrator, "all"), _run(sc, p, integrator, "series")
        lay = simulator_for(sc, p, integrator=integrator).layout
        assert series.channels == lay.series_channels and series.data.shape == (full.data.shape[0], len(lay.series_channels))
        assert len(lay.series_channels) < lay.n_ch / 2  # the point of it: well under half the columns
        for name in series.channels:
            assert np.array_equal(series.channel(name), full.channel(name)), name
        names = driveline_output_names()
        if p.clutch_thermal is not None:
            names += [f"clutch_temperatures_c.{b}.{f}" for b in ("facing", "flywheel") for f in ("peak_c", "final_c")]
        a, b = collect_outputs(full, names), collect_outputs(series, names)
        assert all(_same(a[k], b[k]) for k in names), {k: (a[k], b[k]) for k in names if not _same(a[k], b[k])}


def test_a_series_history_refuses_what_needs_the_other_channels_by_name():
    sc = load_scenario("snap_start").replace(duration_s=0.2)
    h = _run(sc, load_params(), "fast", "series")
    with pytest.raises(KeyError, match="angle_J1_rad.*series channels"):
        h.channel("angle_J1_rad")
    with pytest.raises(ValueError, match="energy_balance needs every channel"):
        h.energy_balance()
    assert _run(sc, load_params(), "fast", "all").energy_balance()["relative_residual"] < 1e-3
    with pytest.raises(ValueError, match="record_channels must be 'all' or 'series'"):
        simulator_for(sc, load_params(), record_channels="some")


def test_the_sweep_records_series_only_and_its_two_row_runs_too():
    sc = load_scenario("snap_start").replace(duration_s=0.3)
    case = Case(0, load_params(), sc)
    for record in (True, False):
        h = simulate_case(case, "fast", record)
        assert h.channels == h.layout.series_channels


def _full_replace(m, over):
    raw = to_dict(m)
    for k, v in over.items():
        _set_dotted(raw, k, v, m.source)
    return from_dict(raw, source=m.source)


def _outcome(f):
    try:
        return f()
    except ParameterError as exc:
        return f"ParameterError: {exc}"


@pytest.mark.parametrize("over", [
    {"clutch.mu_kinetic": 0.27, "left.halfshaft_stiffness_nm_per_rad": 9000.0, "right.tyre_stiffness_nm_per_rad": 14e3},
    {"clutch.max_clamp_load_n": 5200, "clutch.release.rate_limit_n_per_s": 1e5, "clutch.release.pedal_points": [1.0, 0.5, 0.0]},
    {"clutch.mu_kinetic": 0.9},  # a relation between keys: mu_static below mu_kinetic
    {"clutch.mu_kinetic": -1.0}, {"clutch.nope": 1.0}, {"nosection.x": 1.0}, {"clutch_thermal.facing_j_per_k": 900.0},
    {"left.halfshaft_stiffness_nm_per_rad": "abc"}, {"name": "other"}, {"clutch": {"mu_kinetic": 0.2}},
])
def test_replace_rebuilding_only_the_touched_sections_equals_the_whole_rebuild(over):
    """Same model (every section, the source) or the same error message as taking the whole
    parameter set apart and building it again."""
    base = load_params()
    want, got = _outcome(lambda: _full_replace(base, over)), _outcome(lambda: base.replace(over))
    assert want == got
    if not isinstance(want, str):
        assert to_dict(got) == to_dict(want) and got.source == want.source
        if all("." in k for k in over):  # dotted keys into sections: only those are rebuilt
            untouched = [f for f in ("engine", "gearbox", "vehicle", "durability") if not any(k.startswith(f) for k in over)]
            assert all(getattr(got, f) is getattr(base, f) for f in untouched)  # shared, not copied


def test_replace_of_an_optional_section_present_in_the_set():
    from sim_core.thermal import with_thermal

    p = with_thermal(load_params(), facing_initial_c=100.0)
    over = {"clutch_thermal.facing_heat_capacity_j_per_k": 900.0, "clutch.mu_kinetic": 0.28}
    assert _outcome(lambda: p.replace(over)) == _outcome(lambda: _full_replace(p, over))
    assert p.replace(over).clutch_thermal.facing_heat_capacity_j_per_k == 900.0


@pytest.mark.parametrize("n, cs, taper", [(640, 20, 2), (10_240, 36, 2), (640, 20, 0), (7, 20, 2), (1, 1, 2), (100, 13, 3)])
def test_chunk_bounds_cover_every_variant_once_and_taper_at_the_end(n, cs, taper):
    b = list(chunk_bounds(n, cs, taper))
    assert b[0][0] == 0 and b[-1][1] == n and all(x[1] == y[0] for x, y in zip(b, b[1:]))
    sizes = [e - s for s, e in b]
    assert max(sizes) <= cs and min(sizes[:-1] or [1]) >= (math.ceil(cs / 4) if taper else cs)
    if taper and n >= 4 * cs * taper:
        assert sizes[0] == cs and sizes[-2] < cs  # full chunks first, smaller ones last
    assert sizes == sorted(sizes, reverse=True)


def test_a_chunk_leaves_the_workers_garbage_collector_as_it_found_it():
    sc = load_scenario("snap_start").replace(duration_s=0.2)
    job = Job("driveline", ("peak_torque_nm.driveshaft_lh",), "fast", load_params(), sc)
    chunk = Chunk(job, ((0, {"clutch.mu_kinetic": 0.27}),))
    assert gc.isenabled()
    (row,) = evaluate_chunk(chunk)
    assert gc.isenabled() and row["error"] is None
    gc.disable()
    try:
        evaluate_chunk(chunk)
        assert not gc.isenabled()
    finally:
        gc.enable()


def test_a_series_run_in_several_calls_keeps_one_buffer_and_every_row():
    """The series rows of a run driven in many calls (a growing buffer, no join) are those of
    the full recording, and a history taken half-way stays as it was."""
    sc = load_scenario("snap_start").replace(duration_s=0.3)
    p = load_params()
    sims = [simulator_for(sc, p, integrator="fast", record_channels=c) for c in ("all", "series")]
    early = None
    for k, t in enumerate(np.linspace(0.01, 0.3, 7)):
        for sim in sims:
            if t >= sc.pedal_release_s:
                sim.set_inputs(clutch_pedal=0.0)
            sim.advance_to(float(t))
        if k == 2:
            early = sims[1].history()
            early_copy = early.data.copy()
    full, series = sims[0].history(), sims[1].history()
    assert series.data.shape[0] == full.data.shape[0] > early.data.shape[0]
    for name in series.channels:
        assert np.array_equal(series.channel(name), full.channel(name)), name
    assert np.array_equal(early.data, early_copy)


@pytest.mark.parametrize("integrator", ["fast", "rk4"])
def test_a_series_run_of_many_calls_equals_one_call_and_grows_its_buffer_geometrically(integrator):
    """A run advanced in 200 short calls records the same rows as one call, and its one series
    buffer is grown a handful of times (doubling), not once a call (every row copied again
    each time: quadratic in the run's length)."""
    sc = load_scenario("snap_start").replace(duration_s=0.2)
    p = load_params()

    def sim():
        return simulator_for(sc, p, step_s=check_step_s(None, integrator), integrator=integrator,
                             record_channels="series")

    one = sim()
    one.advance_to(sc.duration_s, output=False)
    many, grows, last = sim(), 0, None
    for i in range(1, 201):
        many.advance_to(sc.duration_s * i / 200, output=False)
        grows += id(many._series) != last  # the old buffer is alive while the new one is made
        last = id(many._series)
    a, b = one.history(), many.history()
    assert a.data.shape == b.data.shape and a.data.shape[0] > 150
    assert np.array_equal(a.data, b.data)
    assert grows <= 12, f"the series buffer was reallocated {grows} times in 200 calls"
