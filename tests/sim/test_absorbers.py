"""Palliative absorbers, added through the parameter file alone (issue 17 item 2): an
inertia of their own on a coupling to a host inertia, a new element of the description
that no integrator names. Every integrator must see them: RK4 against the independent
solve_ivp path, the fast integrator against RK4, the lock-step batch against single runs;
the modes get a new mode each, the energy balance their loss.

One driveline for all (each new topology compiles its kernels once): a tuned absorber
(the lash law without lash) on the gearbox input shaft J3, and a nonlinear energy sink
(the cubic law) on the differential J7."""
import math

import numpy as np
import pytest

from sim_core import load_scenario, modes, simulate
from sim_core.params import ParameterError, from_dict, load_params, to_dict
from sim_core.plant import describe

ABSORBERS = {
    # 0.005 kg m^2 on 5 N m/rad: 5.03 Hz, near the 5.24 Hz mode the snap-start rings in
    "absorber": {"kind": "tuned", "at": "J3", "inertia_kg_m2": 0.005, "stiffness_nm_per_rad": 5.0,
                 "damping_nm_s_per_rad": 0.02},
    "nes": {"kind": "nes_cubic", "at": "J7", "inertia_kg_m2": 0.2, "cubic_stiffness_nm_per_rad3": 2.0e4,
            "damping_nm_s_per_rad": 0.5},
}


def with_absorbers(params, absorbers=ABSORBERS):
    return from_dict({**to_dict(params), "absorbers": absorbers}, source="test absorbers")


@pytest.fixture(scope="module")
def fitted(params):
    return with_absorbers(params)


def test_absorbers_are_elements_of_the_description(params, fitted):
    d = describe(fitted)
    base = describe(params)
    assert d.inertia_names == base.inertia_names + ("absorber_inertia", "nes_inertia")
    assert [e.name for e in d.couplings] == [e.name for e in base.couplings] + ["absorber", "nes"]
    tva, nes = d.element("absorber"), d.element("nes")
    assert (tva.law, d.inertia_names[tva.a], tva.b) == ("lash", "J3", 13)
    assert (nes.law, d.inertia_names[nes.a], nes.b) == ("cubic", "J7", 14)
    assert not tva.fitted_damping and tva.own_loss
    # the driveline's own dampers are those it has without them (the synthesis leaves them alone)
    np.testing.assert_array_equal(modes(fitted).element_damping_nm_s_per_rad[:11],
                                  modes(params).element_damping_nm_s_per_rad)
    assert modes(fitted).element_damping_nm_s_per_rad[11:].tolist() == [0.02, 0.5]


def test_the_tuned_absorber_splits_the_mode_it_is_tuned_to(params):
    """A 5.03 Hz absorber on J3 turns the 5.24 Hz mode into two, one below and one above
    (a linear system: its modes against an independent solve of the same matrices)."""
    m = with_absorbers(params, {"absorber": ABSORBERS["absorber"]})
    f0 = modes(params).natural_frequencies_hz
    md = modes(m)
    f = md.natural_frequencies_hz
    assert md.dof_names[-1] == "absorber_inertia" and f.size == f0.size + 1
    below, above = f[(f > 3.0) & (f < 8.0)]
    assert below < 5.03 < 5.24 < above
    lam = np.sort(np.linalg.eigvals(np.linalg.solve(md.mass_matrix, md.stiffness_matrix)).real)
    # the rigid-body mode: 0 Hz to round-off in both
    assert f[0] < 1e-3 and abs(lam[0]) < 1e-6 * lam[1]
    np.testing.assert_allclose(np.sqrt(lam[1:]) / (2 * math.pi), f[1:], rtol=1e-7)


def test_rk4_agrees_with_solve_ivp_with_both_absorbers(fitted):
    from sim_core.reference import solve_reference

    sc = load_scenario("snap_start")
    ref = solve_reference(fitted, sc, 0.25)
    h = simulate(sc.replace(duration_s=0.25), fitted)
    n = min(len(h.t), len(ref.t))
    names = h.layout.coupling_names
    for name in ("driveshaft_lh", "driveshaft_rh", "absorber", "nes"):
        a, b = h.torque(name)[:n], ref.element_torque_nm[:n, names.index(name)]
        # measured: peaks within 1e-4, RMS difference 1-1.4e-4 of the peak
        assert np.abs(a).max() == pytest.approx(np.abs(b).max(), rel=1e-3), name
        assert np.sqrt(np.mean((a - b) ** 2)) < 1e-3 * np.abs(b).max(), name
    for j in (13, 14):  # the absorbers' own speeds, to 0.1 % of their largest (measured: 1.3e-4, 3.5e-4)
        w, w_ref = h.speed(h.layout.inertia_names[j])[:n], ref.speed_rad_s[:n, j]
        np.testing.assert_allclose(w, w_ref, rtol=0, atol=1e-3 * np.abs(w_ref).max())


def test_an_absorber_on_the_flywheel_runs_under_rk4_and_the_fast_integrator_says_why_not(params):
    """J1 (engine + flywheel) takes an absorber too: RK4 against solve_ivp (the clutch's
    Karnopp law sums every other torque on J1, the absorber's among them). The fast
    integrator integrates the engine's inertia on its own and refuses, in one line."""
    from sim_core.reference import solve_reference

    m = with_absorbers(params, {"dmf": {"kind": "tuned", "at": "J1", "inertia_kg_m2": 0.02,
                                        "stiffness_nm_per_rad": 711.0, "damping_nm_s_per_rad": 0.75}})  # 30 Hz
    sc = load_scenario("snap_start")
    ref = solve_reference(m, sc, 0.15)
    h = simulate(sc.replace(duration_s=0.15), m)
    n = min(len(h.t), len(ref.t))
    names = h.layout.coupling_names
    for name in ("driveshaft_lh", "dmf"):
        a, b = h.torque(name)[:n], ref.element_torque_nm[:n, names.index(name)]
        assert np.sqrt(np.mean((a - b) ** 2)) < 1e-3 * np.abs(b).max(), name
    with pytest.raises(ParameterError, match=r"no coupling on the engine's inertia J1 \(here: dmf\): use --integrator rk4"):
        simulate(sc.replace(duration_s=0.01), m, integrator="fast")


@pytest.fixture(scope="module")
def rk4_run(fitted):
    return simulate(load_scenario("snap_start").replace(duration_s=2.0), fitted)


def test_the_energy_balance_books_the_absorbers(rk4_run):
    eb = rk4_run.energy_balance()
    assert eb["absorber_loss_j"] > 0 and eb["nes_loss_j"] > 0
    assert abs(eb["relative_residual"]) < 1e-6
    assert rk4_run.peak("absorber").torque_nm != 0 and "deflection_nes_rad" in rk4_run.channels


def test_fast_agrees_with_rk4_with_both_absorbers(fitted, rk4_run):
    f = simulate(load_scenario("snap_start").replace(duration_s=2.0), fitted, integrator="fast")
    for name in ("driveshaft_lh", "driveshaft_rh"):
        assert f.peak(name).torque_nm == pytest.approx(rk4_run.peak(name).torque_nm, rel=0.005), name
    for name in ("absorber", "nes"):  # the absorbers themselves: their torque peaks within 2 %
        assert f.peak(name).torque_nm == pytest.approx(rk4_run.peak(name).torque_nm, rel=0.02), name
    assert abs(f.energy_balance()["relative_residual"]) < 1e-6
    assert f.energy_balance()["absorber_loss_j"] == pytest.approx(rk4_run.energy_balance()["absorber_loss_j"], rel=0.02)


def test_lock_step_batch_equals_single_runs_with_both_absorbers(fitted):
    from sim_core.vector import simulate_many

    sc = load_scenario("snap_start").replace(duration_s=0.3, record_interval_s=1e-3)
    variants = [fitted, with_absorbers(fitted, {**ABSORBERS, "nes": {**ABSORBERS["nes"], "inertia_kg_m2": 0.1}})]
    for h, m in zip(simulate_many([sc, sc], variants), variants):
        s = simulate(sc, m)
        np.testing.assert_array_equal(h.data, s.data)
        np.testing.assert_array_equal(h.peaks, s.peaks)


@pytest.mark.parametrize("bad, match", [
    ({"kind": "tuned", "at": "J3", "inertia_kg_m2": 0.01, "damping_nm_s_per_rad": 0.1}, "stiffness_nm_per_rad"),
    ({"kind": "tuned", "at": "J11", "inertia_kg_m2": 0.01, "stiffness_nm_per_rad": 5.0,
      "damping_nm_s_per_rad": 0.1}, "no inertia"),
    ({"kind": "nes_lash", "at": "J3", "inertia_kg_m2": 0.01, "stiffness_nm_per_rad": 5.0,
      "damping_nm_s_per_rad": 0.1}, "half_backlash_deg"),
    ({"kind": "tuned", "at": "J3", "inertia_kg_m2": -1.0, "stiffness_nm_per_rad": 5.0,
      "damping_nm_s_per_rad": 0.1}, "must be > 0"),
    ({"kind": "damper", "at": "J3", "inertia_kg_m2": 0.01, "stiffness_nm_per_rad": 5.0,
      "damping_nm_s_per_rad": 0.1}, "must be one of"),
])
def test_a_wrong_absorber_is_one_clear_error(params, bad, match):
    with pytest.raises(ParameterError, match=match) as err:
        with_absorbers(params, {"absorber": bad})
    assert "absorbers.absorber" in str(err.value)


def test_an_absorber_is_one_override_away_and_its_name_cannot_shadow_the_driveline(params, fitted):
    assert fitted.replace({"absorbers.absorber.inertia_kg_m2": 0.01}).absorbers[0].inertia_kg_m2 == 0.01
    # a whole section by one override (--set 'absorbers={...}'): a lash-type energy sink
    sink = {"kind": "nes_lash", "at": "J7", "inertia_kg_m2": 0.1, "stiffness_nm_per_rad": 1000.0,
            "half_backlash_deg": 2.0, "damping_nm_s_per_rad": 0.5}
    e = describe(params.replace({"absorbers": {"sink": sink}})).element("sink")
    assert (e.law, e.a, e.b, e.values["half_backlash_rad"]) == ("lash", 6, 13, pytest.approx(math.radians(2.0)))
    with pytest.raises(ParameterError, match="taken by the driveline"):
        describe(with_absorbers(params, {"synchro": ABSORBERS["absorber"]}))
    # no absorbers: the parameter set's fingerprint as before the section existed
    assert "absorbers" not in to_dict(load_params())


# -- driveline study absorber ------------------------------------------------------------------
def test_study_absorber_sizes_by_den_hartog_and_matches_its_sinks(params):
    from sim_core import absorber_study as A

    f_mode, m_eff, own = A.target_mode(params)
    assert f_mode == pytest.approx(5.24, abs=0.01)
    d = A.tuned("J7", 0.1, f_mode, m_eff["J7"])
    assert d.inertia_kg_m2 == pytest.approx(0.1 * m_eff["J7"])
    assert d.frequency_hz == pytest.approx(f_mode / 1.1)
    w = 2 * math.pi * d.frequency_hz
    assert d.damping_nm_s_per_rad / (2 * d.inertia_kg_m2 * w) == pytest.approx(math.sqrt(0.3 / (8 * 1.1 ** 3)))
    sink = A.nes_like(d, 0.2)  # the cubic spring's secant stiffness at the stroke is the tuned one's
    assert sink.cubic_stiffness_nm_per_rad3 * 0.2 ** 2 == pytest.approx(d.stiffness_nm_per_rad)
    rigid = next(x for x in A.designs(params) if x.kind == "rigid" and x.at == "J9L")
    m = params.replace(rigid.variant(params).overrides)
    assert m.left.hub_inertia_kg_m2 == pytest.approx(params.left.hub_inertia_kg_m2 + rigid.inertia_kg_m2)
    assert m.absorbers is None


def test_study_absorber_from_the_command_line(capsys, tmp_path, monkeypatch):
    """The study, cut to one location and ratio (the full one: docs/absorbers.md): the
    absorber takes energy and lowers both peaks; the same inertia bolted on rigidly does not."""
    import csv
    import json

    from sim_core import absorber_study as A
    from sim_core.cli import main

    monkeypatch.setattr(A, "LOCATIONS", ("J3",))
    monkeypatch.setattr(A, "RATIOS", (0.1,))
    monkeypatch.setattr(A, "DETUNED", ())
    monkeypatch.setattr(A, "NES_AT", "none")  # (a sink is one more topology to compile)
    assert main(["study", "absorber", "--json", "--jobs", "1", "--out", str(tmp_path)]) == 0
    out = json.loads(capsys.readouterr().out)
    rows = {r["kind"]: r for r in out["rows"]}
    assert [r["kind"] for r in out["rows"]] == ["none", "tuned", "rigid"]
    nom, tva, rigid = rows["none"], rows["tuned"], rows["rigid"]
    assert nom["lh_change_pct"] == nom["rh_change_pct"] == 0.0 and nom["energy_taken_j"] == 0.0
    assert tva["lh_change_pct"] < -1.0 and tva["rh_change_pct"] < -1.0  # measured -3.95 / -3.95 %
    assert tva["energy_taken_j"] > 1.0 and tva["stroke_deg"] > 0.0
    assert rigid["energy_taken_j"] == 0.0 and rigid["lh_peak_nm"] > tva["lh_peak_nm"]
    assert tva["inertia_kg_m2"] == rigid["inertia_kg_m2"] > 0
    with (tmp_path / "study_absorber.csv").open() as fh:
        assert [r["kind"] for r in csv.DictReader(fh)] == ["none", "tuned", "rigid"]
    assert (tmp_path / "study_absorber.png").stat().st_size > 10_000


def test_study_absorber_refuses_a_set_that_has_absorbers(capsys):
    from sim_core.cli import main

    over = "absorbers={a: {kind: tuned, at: J3, inertia_kg_m2: 0.01, stiffness_nm_per_rad: 5, damping_nm_s_per_rad: 0.1}}"
    assert main(["study", "absorber", "--set", over]) == 2
    err = capsys.readouterr().err
    assert "attaches its own absorbers" in err and "Traceback" not in err
