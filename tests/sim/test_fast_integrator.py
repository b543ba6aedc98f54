"""The fast integrator (sim_core.implicit) against the 10 us RK4 reference and against
physics: closed forms, the discrete energy balance, an independent linear solve."""
import math

import numpy as np
import pytest

from sim_core import InitialCondition, Simulator, load_scenario, simulate
from sim_core import implicit as I
from sim_core.plant import RPM
from sim_core.studies import STUDIES, get_study

from .test_sim_physics import reflected_inertia_at_plate, rigid_two_inertia

PEAK_TOL = 0.005  # the accuracy gate: peak LH/RH torque within 0.5 % of RK4 at 10 us
PEAK_TIME_TOL_S = 1e-3
LOCKUP_TOL_S = 2e-3
ENERGY_TOL = 1e-4  # energy-balance residual, relative to the engine work


def gate_cases(params):
    cases = [(name, params, load_scenario(name)) for name in ("snap_start", "snap_start_reverse", "rolling_back_drop")]
    for study in STUDIES:
        for v in get_study(study, params).variants:
            if not v.nominal:
                p = params.replace(v.overrides) if v.overrides else params
                cases.append((f"{study}: {v.label}", p, load_scenario("snap_start").replace(**v.scenario)))
    return cases


def _crest_ok(ref, fast, side):
    """Peak time within 1 ms, or the fast peak on the reference's own crest: the reference
    torque at the fast run's peak time within the peak tolerance of the reference peak.
    (A crest flat to 0.01 % over milliseconds, or with two near-equal maxima, leaves the
    time of its maximum undefined to better than that; both cases occur below.)"""
    a, b = fast.peak(side), ref.peak(side)
    if abs(a.time_s - b.time_s) <= PEAK_TIME_TOL_S:
        return True
    at = np.interp(a.time_s, ref.t, ref.torque(side))
    return abs(at / b.torque_nm - 1.0) <= PEAK_TOL


@pytest.mark.slow
def test_accuracy_gate_every_scenario_and_study_variant(params):
    failures, within_1ms, n = [], 0, 0
    for name, p, sc in gate_cases(params):
        ref = simulate(sc.replace(record_interval_s=1e-4), p)
        fast = simulate(sc, p, integrator="fast")
        assert fast.integrator == "fast" and fast.summary()["integrator"] == "fast"
        for side in ("driveshaft_lh", "driveshaft_rh"):
            a, b = fast.peak(side), ref.peak(side)
            n += 1
            within_1ms += abs(a.time_s - b.time_s) <= PEAK_TIME_TOL_S
            if abs(a.torque_nm / b.torque_nm - 1.0) > PEAK_TOL:
                failures.append(f"{name} {side}: peak {a.torque_nm:.1f} vs {b.torque_nm:.1f}")
            if not _crest_ok(ref, fast, side):
                failures.append(f"{name} {side}: peak time {a.time_s:.4f} vs {b.time_s:.4f}")
        if (ref.lockup_time_s is None) != (fast.lockup_time_s is None) or (
                ref.lockup_time_s is not None and abs(fast.lockup_time_s - ref.lockup_time_s) > LOCKUP_TOL_S):
            failures.append(f"{name}: lock-up {fast.lockup_time_s} vs {ref.lockup_time_s}")
        if fast.breakaways != ref.breakaways:
            failures.append(f"{name}: re-slips {fast.breakaways} vs {ref.breakaways}")
        e = fast.energy_balance()
        if abs(e["relative_residual"]) > ENERGY_TOL:
            failures.append(f"{name}: energy residual {e['relative_residual']:.2e}")
    assert not failures, failures
    assert within_1ms >= 0.75 * n  # most peak times agree to the millisecond outright


def test_energy_balance_closes_to_round_off(params, nominal):
    """Work and losses are booked with the very forces of each step: the discrete balance
    holds to the Newton tolerance, far inside the gate (RK4 at 10 us: ~1e-7)."""
    fast = simulate(load_scenario("snap_start"), params, integrator="fast")
    e = fast.energy_balance()
    assert e["engine_work_j"] == pytest.approx(nominal.energy_balance()["engine_work_j"], rel=0.002)
    assert abs(e["relative_residual"]) < 1e-8
    assert e["damping_loss_j"] > 0 and e["clutch_slip_loss_j"] > 0


@pytest.mark.parametrize("law", ["engine_limited", "capacity"])
def test_two_inertia_engagement_closed_form(params, law):
    """Rigid driveline, constant engine torque and full capacity from t = 0: lock-up when
    the plate reaches the flywheel, under each clutch law."""
    Te, Tc = 100.0, 200.0
    m = rigid_two_inertia(params, Te, Tc, law=law)
    w0 = 2000 * RPM
    sim = Simulator(m, InitialCondition(engine_speed_rpm=2000, clutch_pedal=0.0, throttle=1.0),
                    record_interval_s=5e-4, integrator="fast")
    sim.advance_to(2.0)
    h = sim.history()
    J1, Jd = m.engine.inertia_kg_m2, reflected_inertia_at_plate(m)
    if law == "capacity":
        t_lock = w0 / (Tc / Jd - (Te - Tc) / J1)
    else:  # the clutch passes on the engine torque: the flywheel holds, the plate catches up
        t_lock = w0 * Jd / Te
    assert h.lockup_time_s == pytest.approx(t_lock, rel=0.01)
    assert h.breakaways == 0


def test_single_lash_zone_elastic_impact_conserves_energy(params):
    """Two bodies meet across a dead band with an undamped contact spring: free flight,
    contact, rebound. The discrete-gradient spring gives the elastic exchange of
    momentum of the closed form even when a step straddles the contact edges."""
    from .test_sim_physics import rigid_two_inertia as rigid
    from sim_core.layout import INERTIAS
    from sim_core.linear import inertias

    m = rigid(params).replace({
        "left.spline_half_backlash_deg": 0.5, "damping.driveline_ratio": 0.0, "damping.tyre_ratio": 0.0,
        "damping.element_min_ratio": 0.0, "left.spline_stiffness_nm_per_rad": 500.0,
    })
    sim = Simulator(m, InitialCondition(engine_speed_rpm=0.0, clutch_pedal=1.0), record_interval_s=2e-4,
                    step_s=2e-4, integrator="fast")
    v0 = 2.0
    branch = [INERTIAS.index(n) for n in ("J8L", "J9L", "J10L")]
    for i in branch:
        sim._x[sim.layout.n_dof + i] = -v0
    J = inertias(m)
    Jb = J[branch].sum()
    Ja = (J[1] + J[2]) * m.overall_first_ratio**2 + (J[3] + J[4] + J[5]) * m.final_drive.ratio**2 + J[6] \
        + J[[INERTIAS.index(n) for n in ("J8R", "J9R", "J10R")]].sum()
    k, b = 500.0, math.radians(0.5)
    jr = Ja * Jb / (Ja + Jb)
    t_end = b / v0 + math.pi / math.sqrt(k / jr) + 0.002
    sim.advance_to(t_end)
    h = sim.history()
    v_after = -v0 * (Jb - Ja) / (Ja + Jb)
    assert h.speed("J10L")[-1] == pytest.approx(v_after, abs=0.02 * v0)
    assert abs(h.peak("spline_lh").torque_nm) == pytest.approx(v0 * math.sqrt(k * jr), rel=0.02)
    # the energy balance closes to the Newton tolerance: at most E_TOL of work per sub-step
    assert abs(h.energy_balance()["residual_j"]) < sim.work["substeps"] * I.E_TOL


def test_discrete_gradient_forces_do_exactly_the_spring_work(params):
    """F(d0, d1) * (d1 - d0) = V(d1) - V(d0) for dead bands and the damper stages, across
    every piece boundary (the property that makes a contact unable to create energy)."""
    from sim_core import laws
    from sim_core.batch import simulator_for
    from sim_core.layout import table_offsets

    sim = simulator_for(load_scenario("snap_start"), params)
    p = sim._p
    damper = sim.description.element("clutch_damper")
    o, n = table_offsets(sim.layout, p)["clutch_damper.table"]
    k_stop = damper.values["stop_stiffness_nm_per_rad"]
    rng = np.random.default_rng(7)
    k, bl = 1.5e5, 0.0026
    for _ in range(300):
        d0, d1 = rng.uniform(-3 * bl, 3 * bl, 2)
        f, _ = laws.lash_secant(d0, d1, k, bl)
        assert f * (d1 - d0) == pytest.approx(laws.lash_energy(d1, k, bl) - laws.lash_energy(d0, k, bl), abs=1e-12)
        a0, a1 = rng.uniform(-0.25, 0.25, 2)  # across the coast and drive stages and the stops
        pre = laws.table_start(a0, 0.0, p, o, n, k_stop)
        f = laws.table_force(a0, a1, pre, 0.0, p, o, n, k_stop)[0]
        energy = damper.coupling_law.energy
        assert f * (a1 - a0) == pytest.approx(energy(a1, damper.values) - energy(a0, damper.values),
                                              rel=1e-5, abs=1e-6)


def test_tree_elimination_equals_a_dense_solve(params):
    """The O(n) leaf-to-root elimination against numpy's dense solver on the same matrix."""
    from sim_core.codegen import tree
    from sim_core.layout import ELEMENTS, N_DOF, N_ELEM
    from sim_core.plant import describe

    order, parent, via, root = tree(describe(params))
    rng = np.random.default_rng(3)
    diag0 = rng.uniform(1.0, 10.0, N_DOF)
    kap = rng.uniform(0.1, 5.0, N_ELEM)
    ratio = np.ones(N_ELEM)
    ratio[1], ratio[4] = 3.58, 4.06
    A = np.diag(diag0)
    for e, el in enumerate(ELEMENTS):
        A[el.a, el.a] += kap[e]
        A[el.b, el.b] += kap[e] * ratio[e] ** 2
        A[el.a, el.b] -= kap[e] * ratio[e]
        A[el.b, el.a] -= kap[e] * ratio[e]
    rhs = rng.normal(size=N_DOF)
    x_dense = np.linalg.solve(A[1:, 1:], rhs[1:])  # J1 is off the tree (slipping clutch)
    diag = np.diag(A).copy()
    off = -kap * ratio
    r = rhs.copy()
    for n in range(len(order)):
        i, q, e = order[n], parent[n], via[n]
        g = off[e] / diag[i]
        diag[q] -= g * off[e]
        r[q] -= g * r[i]
    x = np.empty(N_DOF)
    x[root] = r[root] / diag[root]
    for n in range(len(order) - 1, -1, -1):
        i = order[n]
        x[i] = (r[i] - off[via[n]] * x[parent[n]]) / diag[i]
    np.testing.assert_allclose(x[1:], x_dense, rtol=1e-12)


def test_chunked_fast_stepping_equals_one_call(params):
    """The error control carries over between calls: 1 ms chunks (as a live loop) give the
    same run as one call, so the integrator can sit behind the stepping API."""
    from sim_core.batch import simulator_for

    sc = load_scenario("snap_start").replace(duration_s=0.4, record_interval_s=5e-4)
    a = simulate(sc, params, integrator="fast")
    sim = simulator_for(sc, params, integrator="fast")
    sim.set_inputs(clutch_pedal=0.0)
    for _ in range(400):
        sim.advance(0.001)
    b = sim.history()
    np.testing.assert_array_equal(a.data, b.data)
    assert sim.work["substeps"] >= 800  # at least one sub-step per 0.5 ms macro step


def test_filters_equal_scipy_signal():
    """sim_core.filters (kept off scipy.signal for the cold start) against scipy itself."""
    from scipy.signal import butter, filtfilt

    from sim_core.filters import butter2_lowpass, filtfilt2

    rng = np.random.default_rng(5)
    x = np.cumsum(rng.normal(size=4000))
    for wn in (0.004, 0.05, 0.3, 0.9):
        b, a = butter(2, wn)
        b2, a2 = butter2_lowpass(wn)
        np.testing.assert_allclose(b2, b, rtol=1e-12)
        np.testing.assert_allclose(a2, a, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(filtfilt2(b2, a2, x), filtfilt(b, a, x), rtol=1e-9, atol=1e-9)


def test_lock_step_batch_equals_single_runs(params):
    """sim_core.vector: variants of different parameters and scenarios in one call, each
    equal to its single run (the same arithmetic, operation for operation): two blocks,
    the second one padded, with a variant that diverges among them, and the variants the
    blocks do not take (tyre-road slip, a full-load curve longer than its slot) run alone."""
    from sim_core.simulator import SimulationDiverged
    from sim_core.vector import MAX_FL_POINTS, NV, simulate_many

    from .test_sim_tyre import on_road

    base = load_scenario("snap_start").replace(duration_s=0.3, record_interval_s=1e-3)
    cases = [(base, params), (base.replace(clamp_ramp_s=0.05), params),
             (base, params.replace({"clutch.slip_torque_law": "capacity", "clutch.mu_kinetic": 0.25})),
             (base.replace(gear="reverse"), params.replace({"right.halfshaft_stiffness_nm_per_rad": 9000.0})),
             (base.replace(throttle=0.4, engine_speed_rpm=1800.0), params.replace({"damper.stop_stiffness_nm_per_rad": 9e4})),
             # stiff enough that RK4 at 10 us blows up: frozen in the block, reported like the single run
             (base, params.replace({"gearbox.mesh_stiffness_nm_per_rad": 5e8})),
             # diverges, and on a grade would diverge again from the lane's reset state: the first time counts
             (base, params.replace({"left.spline_stiffness_nm_per_rad": 2e10, "vehicle.grade_deg": 10.0})),
             (base, None),  # the reference vehicle, as simulate() takes it
             (base, on_road(params)),
             (base, params.replace({"engine.full_load_speed_rpm": list(np.linspace(0, 6500, MAX_FL_POINTS + 2)),
                                    "engine.full_load_torque_nm": [0.0] + [200.0] * (MAX_FL_POINTS + 1)}))]
    cases += [(base, params.replace({"clutch.mu_kinetic": 0.24 + 0.004 * i})) for i in range(NV + 2 - len(cases))]
    many = simulate_many([c[0] for c in cases], [c[1] for c in cases])
    assert len(many) == len(cases) > NV
    for i, ((sc, p), hb) in enumerate(zip(cases, many)):
        try:
            h1 = simulate(sc, p)
        except SimulationDiverged as exc:
            assert isinstance(hb, SimulationDiverged), f"case {i}"
            assert str(hb) == str(exc), f"case {i}"
            continue
        assert not isinstance(hb, Exception), f"case {i}: {hb}"
        np.testing.assert_allclose(hb.data, h1.data, rtol=1e-9, atol=1e-12, err_msg=f"case {i}")
        np.testing.assert_allclose(hb.peaks, h1.peaks, rtol=1e-9, atol=1e-12, err_msg=f"case {i}")
        assert hb.lockup_time_s == h1.lockup_time_s and hb.breakaways == h1.breakaways, f"case {i}"
    assert sum(isinstance(h, SimulationDiverged) for h in many) == 2
    assert many[0].data.base is None  # each history its own array, not a view of the block's
    with pytest.raises(ValueError, match="differ in duration"):
        simulate_many([base, base.replace(duration_s=0.2)], [params, params])


def test_steps_outside_an_integrators_range_are_refused(params, capsys):
    """A step the integrator is not made for is one clear line, before anything runs."""
    from sim_core.cli import main

    for argv in (["--integrator", "fast", "--step", "10"], ["--step", "1e-9"], ["--integrator", "fast", "--step", "0"],
                 ["--duration", "0.0004", "--integrator", "fast"]):
        assert main(["simulate", *argv]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "error" in err, err
    # auto's fast runs keep their grid: its --step is the RK4 runs' step, and the line says so
    assert main(["study", "impact-speed", "--integrator", "auto", "--step", "1e-3"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--integrator auto: the step of the RK4 runs" in err, err
    for bad in (0, float("nan"), "0.001", True, 1e-6):
        with pytest.raises(ValueError, match="step"):
            Simulator(params, integrator="fast", step_s=bad)
