"""The FMU (`driveline fmu export`), checked with fmpy: it validates, and simulated on the
snap-start inputs it gives the peaks of `driveline simulate`, at 1 ms and 10 ms steps."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import sysconfig
import zipfile

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")
from fmpy.validation import validate_fmu  # noqa: E402

from sim_core import load_params, load_scenario, simulate  # noqa: E402
from sim_core.cli import main as driveline  # noqa: E402

OUTPUTS = ["wheel_torque_lh_nm", "wheel_torque_rh_nm", "peak_wheel_torque_lh_nm", "peak_wheel_torque_rh_nm",
           "engine_speed_rpm", "wheel_speed_lh_rad_s", "clutch_slip_rad_s", "clutch_state", "clutch_locked"]


def snap_start_inputs(stop_s: float) -> np.ndarray:
    """The snap-start as FMU inputs: the foot off the pedal at t = 0, full throttle."""
    return np.array([(0.0, 0.0, 1.0), (stop_s, 0.0, 1.0)],
                    dtype=[("time", float), ("clutch_pedal", float), ("throttle", float)])


@pytest.fixture(scope="module")
def fmu(tmp_path_factory):
    path = tmp_path_factory.mktemp("fmu") / "driveline.fmu"
    assert driveline(["fmu", "export", "--out", str(path), "--json"]) == 0
    return path


@pytest.fixture(scope="module")
def nominal():
    return simulate(load_scenario("snap_start"))


def test_fmu_validates_and_describes_the_driveline(fmu):
    assert validate_fmu(str(fmu)) == []
    md = fmpy.read_model_description(str(fmu))
    assert md.fmiVersion == "2.0" and md.coSimulation is not None
    by = {v.name: v for v in md.modelVariables}
    assert {n for n, v in by.items() if v.causality == "input"} == {"clutch_pedal", "throttle"}
    assert set(OUTPUTS) <= {n for n, v in by.items() if v.causality == "output"}
    params = load_params()
    # every scalar of the parameter set, with the file's value as its start value
    assert float(by["clutch.mu_kinetic"].start) == params.clutch.mu_kinetic
    assert int(by["clutch.faces"].start) == params.clutch.faces
    assert by["clutch.slip_torque_law"].start == params.clutch.slip_torque_law
    assert by["integrator"].start == "rk4"
    with zipfile.ZipFile(fmu) as z:  # the model travels with the FMU
        names = set(z.namelist())
    assert {"resources/sim_core/kernel.py", "resources/driveline_params.yaml", "binaries/linux64/Driveline.so"} <= names


@pytest.mark.parametrize("step_s", [1e-3, 1e-2])
def test_fmu_snap_start_peaks_match_simulate(fmu, nominal, step_s):
    r = fmpy.simulate_fmu(str(fmu), stop_time=5.0, output_interval=step_s, input=snap_start_inputs(5.0),
                          output=OUTPUTS)
    assert len(r) == round(5.0 / step_s) + 1
    for side in ("lh", "rh"):
        ref = nominal.peak(f"driveshaft_{side}").torque_nm
        # the peak over every internal 10 us step, and the largest sampled output
        assert r[f"peak_wheel_torque_{side}_nm"][-1] == pytest.approx(ref, rel=0.005)
        assert np.abs(r[f"wheel_torque_{side}_nm"]).max() == pytest.approx(abs(ref), rel=0.005)
        # the sampled trace is the batch history at the same instants (inputs applied in time)
        t = r["time"] <= nominal.t[-1]  # the history's last row is one record interval before the end
        hist = np.interp(r["time"][t], nominal.t, nominal.torque(f"driveshaft_{side}"))
        assert np.abs(r[f"wheel_torque_{side}_nm"][t] - hist).max() < 1e-6 * abs(ref)
    lock = nominal.summary()["clutch_lockup_time_s"]
    t_locked = r["time"][np.argmax(r["clutch_state"] == 2)]
    assert lock <= t_locked < lock + step_s + 1e-9
    assert r["clutch_locked"][-1] and r["clutch_state"][1] == 1  # slipping just after the release
    assert r["engine_speed_rpm"][0] == pytest.approx(2400.0)


def test_fmu_parameter_and_integrator_as_simulate_with_set(fmu):
    """An FMU parameter does what --set does; the fast integrator inside the step too."""
    stop = 0.4  # the peak is at 0.13 s
    params = load_params(None, {"clutch.mu_kinetic": 0.22})  # -2.9 % on the 6 kN clutch
    scen = load_scenario("snap_start").replace(duration_s=stop)
    for integrator in ("rk4", "fast"):
        ref = simulate(scen, params, integrator=integrator).peak("driveshaft_lh").torque_nm
        r = fmpy.simulate_fmu(str(fmu), stop_time=stop, output_interval=1e-2, input=snap_start_inputs(stop),
                              start_values={"clutch.mu_kinetic": 0.22, "integrator": integrator},
                              output=["peak_wheel_torque_lh_nm"])
        assert r["peak_wheel_torque_lh_nm"][-1] == pytest.approx(ref, rel=0.005), integrator
    nominal_peak = simulate(scen).peak("driveshaft_lh").torque_nm
    assert abs(ref - nominal_peak) > 0.01 * nominal_peak  # the parameter did change the run (2x the tolerance)


def test_fmu_bad_parameter_fails_initialisation_naming_it(fmu):
    log = []
    with pytest.raises(Exception, match="ExitInitializationMode"):
        fmpy.simulate_fmu(str(fmu), stop_time=0.1, start_values={"clutch.mu_static": 0.1}, debug_logging=True,
                          logger=lambda *a: log.append(a[-1].decode()))
    assert any("clutch.mu_static" in m and "mu_kinetic" in m for m in log), log


def test_fmu_bad_input_keeps_last_good_value(fmu):
    log = []
    inp = np.array([(0.0, 0.0, 1.0), (0.05, 0.0, np.nan), (0.1, 0.0, np.nan)],
                   dtype=[("time", float), ("clutch_pedal", float), ("throttle", float)])
    r = fmpy.simulate_fmu(str(fmu), stop_time=0.1, output_interval=1e-2, input=inp, debug_logging=True,
                          logger=lambda *a: log.append(a[-1].decode()), output=["engine_speed_rpm"])
    ok = fmpy.simulate_fmu(str(fmu), stop_time=0.1, output_interval=1e-2, input=snap_start_inputs(0.1),
                           output=["engine_speed_rpm"])
    assert np.array_equal(r["engine_speed_rpm"], ok["engine_speed_rpm"])  # throttle 1 kept
    refusals = [m for m in log if "throttle" in m and "refused" in m]
    assert len(refusals) == 1, log  # once for the stretch of NaN, not at each of its 5 steps


def test_fmu_parameter_set_after_initialisation_is_ignored_and_reported(fmu):
    """A fixed parameter changed mid-run would not be used: the FMU keeps (and reports) the used value."""
    from fmpy.fmi2 import FMU2Slave

    md = fmpy.read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    f = FMU2Slave(guid=md.guid, unzipDirectory=fmpy.extract(str(fmu)), modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="late")
    f.instantiate()
    try:
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        f.exitInitializationMode()
        used = f.getReal([vr["clutch.mu_kinetic"]])[0]
        f.setReal([vr["clutch.mu_kinetic"]], [0.1])
        assert f.getReal([vr["clutch.mu_kinetic"]])[0] == used == load_params().clutch.mu_kinetic
        f.doStep(0.0, 1e-3)
        f.terminate()
    finally:
        f.freeInstance()


def test_fmu_runs_where_only_the_fmu_has_sim_core(fmu, tmp_path):
    """A Python host without this project installed: the FMU's own copy of sim_core runs."""
    site = sysconfig.get_paths()["purelib"]
    code = (f"import sys; sys.path.append({site!r})\n"
            "try:\n    import sim_core; print(json.dumps({'error': 'sim_core importable'})); sys.exit()\n"
            "except ImportError: pass\n"
            "import numpy as np, fmpy\n"
            "inp = np.array([(0.0, 0.0, 1.0), (0.3, 0.0, 1.0)], dtype=[('time', float), ('clutch_pedal', float), ('throttle', float)])\n"
            f"r = fmpy.simulate_fmu({str(fmu)!r}, stop_time=0.3, output_interval=1e-2, input=inp, output=['peak_wheel_torque_lh_nm'])\n"
            "print(json.dumps({'peak': float(r['peak_wheel_torque_lh_nm'][-1]), 'sim_core': sys.modules['sim_core'].__file__}))\n")
    out = subprocess.run([sys.executable, "-S", "-c", "import json\n" + code], capture_output=True, text=True,
                         timeout=120, cwd=tmp_path)  # not the repo: its sim_core would be found there
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert "error" not in res
    assert "/resources/sim_core/" in res["sim_core"]
    ref = simulate(load_scenario("snap_start").replace(duration_s=0.3)).peak("driveshaft_lh").torque_nm
    assert res["peak"] == pytest.approx(ref, rel=1e-9)


# Each case ends an instance with fmi2Fatal. Run in a child with Python's debug allocator, which
# turns a use-after-free of a failed instance (pythonfmu 0.7 releases it once too often) into a crash.
FAILING_HOST = r"""
import gc, json, sys
import fmpy
from fmpy.fmi2 import FMU2Slave
fmu = sys.argv[1]
md = fmpy.read_model_description(fmu)
vr = {v.name: v.valueReference for v in md.modelVariables}
unzip = fmpy.extract(fmu)
snap = __import__("numpy").array([(0.0, 0.0, 1.0), (1.0, 0.0, 1.0)],
                                 dtype=[("time", float), ("clutch_pedal", float), ("throttle", float)])

def simulate(**start_values):
    return fmpy.simulate_fmu(fmu, stop_time=0.1, output_interval=1e-2, input=snap, start_values=start_values,
                             output=["peak_wheel_torque_lh_nm"])

def stepping(*steps, output=None):
    f = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="probe")
    f.instantiate()
    try:
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        f.exitInitializationMode()
        if output:
            f.setReal([vr[output]], [1.0])
        for t, h in steps:
            f.doStep(t, h)
    finally:
        f.freeInstance()

cases = {
    "bad parameter": lambda: simulate(**{"clutch.mu_static": 0.1}),
    "divergence": lambda: simulate(**{"left.halfshaft_stiffness_nm_per_rad": 1e12}),
    "nan step": lambda: stepping((0.0, float("nan"))),
    "time going back": lambda: stepping((0.0, 1e-3), (0.0, 1e-3)),
    "output set": lambda: stepping(output="wheel_torque_lh_nm"),
}
for name, case in [(n, cases[n]) for n in sys.argv[2].split(",")]:
    try:
        r = case()
        print(json.dumps({"case": name, "raised": False, "rows": None if r is None else len(r)}), flush=True)
    except Exception as exc:
        print(json.dumps({"case": name, "raised": True, "error": str(exc)}), flush=True)
gc.collect()
junk = [[dict(i=i) for i in range(100)] for _ in range(100)]
gc.collect()
print(json.dumps({"case": "survived"}), flush=True)
"""


def test_fmu_failures_end_the_run_with_one_clear_line(fmu, tmp_path):
    """A co-simulation master learns that a run failed, and why, even with the FMU log off: a
    bad parameter, a divergence (never a partial result that looks complete), a step size that
    is not a number, time going back, an output set; and the host process survives them."""
    env = {**os.environ, "PYTHONMALLOC": "debug"}
    # two host processes: with all five failed instances in one fmpy process, pythonfmu 0.7
    # crashes that process at a later garbage collection (docs/fmu.md, "Known limits")
    results, said = {}, []
    for group in ("bad parameter,divergence,nan step", "time going back,output set"):
        out = subprocess.run([sys.executable, "-c", FAILING_HOST, str(fmu), group], capture_output=True, text=True,
                             timeout=300, cwd=tmp_path, env=env)
        got = {r["case"]: r for r in map(json.loads, out.stdout.split("\n")[:-1])}
        assert "survived" in got and out.returncode == 0, (out.returncode, out.stdout, out.stderr[-2000:])
        assert all(got[c]["raised"] for c in got if c != "survived"), got
        results.update(got)
        said += [line for line in out.stderr.splitlines() if line.startswith("driveline FMU: ")]
        assert "Traceback" not in out.stderr
    assert len(results) == 6, results
    for words in (("parameter clutch.mu_static=0.1", "mu_kinetic"), ("diverged", "driveshaft_lh"),
                  ("step size nan", "finite"), ("cannot go back",), ("wheel_torque_lh_nm is an output",)):
        assert sum(all(w in line for w in words) for line in said) == 1, (words, said)


def test_fmu_export_refuses_a_bad_out_or_params(tmp_path, capsys):
    assert driveline(["fmu", "export", "--out", str(tmp_path / "x.zip")]) == 2
    assert "ends in .fmu" in capsys.readouterr().err
    (tmp_path / "plain").write_text("")
    assert driveline(["fmu", "export", "--out", str(tmp_path / "plain" / "x.fmu")]) == 2
    err = capsys.readouterr().err
    assert "plain is a file, not a folder" in err and len(err.strip().splitlines()) == 1
    assert driveline(["fmu", "export", "--set", "clutch.mu_kinetic=-1", "--out", str(tmp_path / "y.fmu")]) == 2
    err = capsys.readouterr().err
    assert "clutch.mu_kinetic" in err and "Traceback" not in err
    assert not (tmp_path / "y.fmu").exists()
