"""Wrong numbers the hostile-user probe found in `validate` / `calibrate` and the
parameter checks (reports/probe.md, "Left"): each record here is a plausible rig file
that main compared or fitted without a word, or a parameter it accepted."""
import numpy as np
import pytest

from sim_core.cli import main
from sim_core.validation import Measured, NotComparable, compare


@pytest.fixture(scope="module")
def fast_run():
    from sim_core import load_scenario, simulate

    return simulate(load_scenario("snap_start").replace(duration_s=1.4, record_interval_s=1e-3), integrator="fast",
                    step_s=1e-3)


def _record(h, rh_delay_s=0.0, t=None, noise_nm=0.0, seed=0):
    """The run's LH and RH torques as a 1 kHz logger records them, RH ``rh_delay_s`` late."""
    t = np.arange(0.0, 1.3, 1e-3) if t is None else t
    rng = np.random.default_rng(seed)
    lh = np.interp(t, h.t, h.torque("driveshaft_lh")) + rng.normal(0, noise_nm, t.size)
    rh = np.interp(t - rh_delay_s, h.t, h.torque("driveshaft_rh")) + rng.normal(0, noise_nm, t.size)
    return t, lh, rh


# -- 1: LH and RH share one clock -----------------------------------------------------------------
def test_a_channel_skewed_against_the_other_is_refused(fast_run):
    """RH 50 ms late: main aligned each side on its own and reported a perfect match
    (peak error 0.0 %, RMS 0.0, shifts +0.000 / +0.050 s)."""
    t, lh, rh = _record(fast_run, rh_delay_s=0.050, noise_nm=5.0)
    with pytest.raises(NotComparable, match=r"RH torque's first rise comes \+(49|50)\.\d ms from the LH's.*skewed"):
        compare(fast_run, Measured(t, lh, rh, "skew50.csv"))


def test_one_shift_for_both_sides_and_the_residual_timing_shown(fast_run):
    """RH 2 ms late (under the refusal limit): one shift for both sides, and the 2 ms
    stays visible as the sides' own-shift residuals and in RH's RMS, not aligned away."""
    t, lh, rh = _record(fast_run, rh_delay_s=0.002)
    c = compare(fast_run, Measured(t, lh, rh))
    assert c.sides["lh"].alignment_shift_s == c.sides["rh"].alignment_shift_s
    own = {s: c.sides[s].alignment_shift_s + c.sides[s].alignment_residual_s for s in ("lh", "rh")}
    assert own["rh"] - own["lh"] == pytest.approx(0.002, abs=3e-4)
    assert c.rh_minus_lh_rise_s[0] - c.rh_minus_lh_rise_s[1] == pytest.approx(0.002, abs=5e-4)
    t0, lh0, rh0 = _record(fast_run)
    c0 = compare(fast_run, Measured(t0, lh0, rh0))
    assert c.sides["rh"].rms_error_nm > 5 * max(c0.sides["rh"].rms_error_nm, 1.0)


def test_calibrate_refuses_a_skewed_channel_too(fast_run):
    from sim_core.calibration import TraceObjective

    t, lh, rh = _record(fast_run, rh_delay_s=0.030)
    with pytest.raises(NotComparable, match="skewed channel"):
        TraceObjective(Measured(t, lh, rh, "skew30.csv")).start(fast_run)


def test_validate_says_so_in_one_line(fast_run, tmp_path, capsys):
    t, lh, rh = _record(fast_run, rh_delay_s=0.050)
    f = tmp_path / "skew.csv"
    np.savetxt(f, np.column_stack([t, lh, rh]), delimiter=",", header="time_s,lh_nm,rh_nm", comments="")
    assert main(["validate", str(f), "--integrator", "fast"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "skewed channel" in err and "Traceback" not in err


# -- 2: a record of two events --------------------------------------------------------------------
@pytest.mark.parametrize("second", [1.0, 1.3, 0.7])
def test_a_record_of_two_events_is_refused_whichever_is_larger(fast_run, second):
    """The snap-start twice, 1.3 s apart: main compared the second silently when it was
    1.3x the first ("peak error -23.07 %", exit 0), and refused equal ones only because
    LH's peak and the sum's crest happened to fall in different events."""
    t, lh, rh = _record(fast_run, noise_nm=5.0)
    m = Measured(np.concatenate([t, t + 1.3]), np.concatenate([lh, second * lh]),
                 np.concatenate([rh, second * rh]), "twice.csv")
    with pytest.raises(NotComparable, match=r"the record holds 2 events \(LH \+ RH crests .* at 0\.1\d* s, .* at "
                                            r"1\.4\d* s.*the simulated manoeuvre 1"):
        compare(fast_run, m)


def test_one_event_with_its_rebound_is_compared(fast_run):
    """What is not a second event: the snap-start's own ring and lash rebound (under 20 %
    of the crest after the torque is back near zero), and noise."""
    t, lh, rh = _record(fast_run, noise_nm=10.0)
    c = compare(fast_run, Measured(t, lh, rh))
    assert abs(c.sides["lh"].peak_error_pct) < 1.0


# -- 3: friction coefficients have a physical range ----------------------------------------------
@pytest.mark.parametrize("override", ["clutch.mu_kinetic=1e-320", "clutch.mu_static=0.001", "clutch.mu_static=1e6",
                                      "tyre_road.road_mu=1e-9"])
def test_a_friction_coefficient_outside_its_physical_range_is_refused(capsys, override):
    """main checked only > 0: mu_k = 1e-320 simulated a clutch without friction."""
    params = ["--params", "measured_car"] if override.startswith("tyre_road") else []
    rc = main(["simulate", "--duration", "0.05", *params, "--set", override, "--json"])
    cap = capsys.readouterr()
    key, value = override.split("=")
    assert rc == 2 and cap.out == ""
    line = cap.err.strip()
    assert len(line.splitlines()) == 1 and f"--set {key}=" in line and "must be within 0.01..100" in line
    assert line.endswith(f"got {value}") or line.endswith(f"got {float(value)!r}")


def test_the_friction_range_holds_what_cars_have_and_bounds_a_fit():
    from sim_core import load_params
    from sim_core.calibration import parse_fit_keys
    from sim_core.params import ParameterError

    p = load_params()
    for mu in (0.05, 0.1, 0.6, 5.0):  # oiled, wet, sintered; a never-sliding limit case
        assert p.replace({"clutch.mu_kinetic": mu, "clutch.mu_static": mu}).clutch.mu_kinetic == mu
    from sim_core.thermal import reference_section, with_thermal

    n = len(reference_section()["mu_kinetic_points"])
    with pytest.raises(ParameterError, match=r"mu_kinetic_points\[1\]: must be within 0.01..100.*got 1e-30"):
        with_thermal(p, mu_kinetic_points=[0.3, 1e-30] + [0.3] * (n - 2))
    car = load_params("measured_car")
    (k,) = parse_fit_keys(car.replace({"tyre_road.road_mu": 0.02}), ["tyre_road.road_mu"])  # start / 4 = 0.005
    assert (k.lower, k.upper) == pytest.approx((0.01, 0.08))


# -- 4: a logger's absolute clock ------------------------------------------------------------------
def test_calibrate_on_a_clock_of_1e12_s_fits_the_time_shift_it_was_not_asked_for():
    """float64 steps at 10^12 s are 1.2e-4 s: main's fitted time shift could not move by
    the Jacobian's step, and the fit stopped with "the objective does not change with
    time_shift_s ... fit fewer keys". The record is re-based on its first sample; the
    shift is reported on the user's clock."""
    from sim_core import load_params, load_scenario, simulate
    from sim_core.calibration import TraceObjective, fit, parse_fit_keys

    k_true, clock, lead = 9450.0, 1e12, 0.012
    base = load_params()
    h = simulate(load_scenario("snap_start").replace(duration_s=0.9),
                 base.replace({"left.halfshaft_stiffness_nm_per_rad": k_true}))
    t = np.arange(0.0, 0.7, 1e-3)
    rng = np.random.default_rng(3)
    lh, rh = (np.interp(t - lead, h.t, h.torque(f"driveshaft_{s}")) + rng.normal(0, 10.0, t.size) for s in ("lh", "rh"))
    m = Measured(t + clock, lh, rh, "logger.csv")
    keys = parse_fit_keys(base, ["left.halfshaft_stiffness_nm_per_rad"])
    res = fit(base, keys, TraceObjective(m), load_scenario("snap_start"))
    k, shift = res.values
    assert abs(k.value - k_true) < 3 * k.sigma and k.sigma < 0.02 * k_true
    assert shift.key == "time_shift_s" and shift.value - clock == pytest.approx(lead, abs=1e-3)
    assert 0 < shift.sigma < 1e-3
