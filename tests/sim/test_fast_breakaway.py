"""The fast integrator where a stuck clutch breaks loose: the impact manoeuvres (issue 23),
where the kerb breaks the engaged clutch loose at its static capacity, and the capacity-law
snap-start, which re-slips once after its lock-up; fast against the 10 us RK4 reference.

The kerb topology's fast kernel takes minutes to compile on a cold cache, so its runs here
execute the same generated kernel as plain Python (NUMBA_DISABLE_JIT=1, in a subprocess:
tests/sim/fast_python_mode.py, ~10 s for all four); the snap-start runs the compiled kernel
of the reference topology, which the suite compiles anyway.
"""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sim_core import load_scenario, simulate

from .test_fast_integrator import LOCKUP_TOL_S, PEAK_TOL

HELPER = Path(__file__).with_name("fast_python_mode.py")
CASES = [("impact_reverse", "engine_limited"), ("impact_reverse", "capacity"),
         ("impact_forward_stop", "engine_limited"), ("impact_forward_stop", "capacity")]
BREAKAWAY_TOL_S = 2e-4  # the first breakaway: RK4 read off its 0.1 ms record, fast to its 10 us sub-steps


@pytest.fixture(scope="module")
def fast_runs():
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    run = subprocess.run([sys.executable, str(HELPER), *[f"{s}:{law}" for s, law in CASES]], env=env,
                         capture_output=True, text=True, timeout=900, cwd=HELPER.parents[2])
    assert run.returncode == 0, run.stderr[-3000:]
    return json.loads(run.stdout)


def _first_breakaway_s(h):
    """RK4's first stuck-to-slipping change in its record (its rows every 0.1 ms)."""
    s = h.channel("clutch_stuck")
    i = np.nonzero((s[:-1] > 0.5) & (s[1:] < 0.5))[0]
    return float(h.t[i[0] + 1]) if len(i) else None


@pytest.mark.parametrize("scenario, law", CASES)
def test_fast_breaks_the_clutch_loose_with_rk4_in_impacts(params, fast_runs, scenario, law):
    """The kerb drives the holding torque of the engaged clutch up to its static capacity in
    about a millisecond (a lash zone closing behind the plate): fast finds the breakaway where
    RK4 does, and so the peaks, the lock-up and the re-slips after it. (Before the fix fast
    held the clutch 14 ms too long in impact_reverse and reported -2396 N m for RK4's -2022.)"""
    ref = simulate(load_scenario(scenario), params.replace({"clutch.slip_torque_law": law}))
    f = fast_runs[f"{scenario}:{law}"]
    for side in ("driveshaft_lh", "driveshaft_rh"):
        assert f["peaks_nm"][side] == pytest.approx(ref.peak(side).torque_nm, rel=PEAK_TOL), side
    breaks = [t for t, stuck in f["events"] if stuck == 0]
    assert breaks and abs(breaks[0] - _first_breakaway_s(ref)) <= BREAKAWAY_TOL_S
    assert (f["lockup_time_s"] is None) == (ref.lockup_time_s is None)
    if ref.lockup_time_s is not None:
        assert f["lockup_time_s"] == pytest.approx(ref.lockup_time_s, abs=LOCKUP_TOL_S)
    # the capacity law chatters: RK4 has one short stick (0.5 ms) more than fast in each impact
    assert abs(f["breakaways"] - ref.breakaways) <= (0 if law == "engine_limited" else 1)
    assert abs(f["energy_residual"]) < 1e-6


def test_compiled_fast_re_slips_with_rk4_under_the_capacity_law(params):
    """The compiled kernel, the same rule: under the capacity law the snap-start locks up at
    0.26 s, its ringing breaks the clutch loose once near 0.608 s and it locks up again; fast
    had held it until 0.623 s (lock-up 15 ms late), now within RK4's lock-up tolerance."""
    sc = load_scenario("snap_start").replace(duration_s=1.0)
    p = params.replace({"clutch.slip_torque_law": "capacity"})
    ref, fast = simulate(sc, p), simulate(sc, p, integrator="fast")
    assert ref.breakaways == fast.breakaways == 1
    assert fast.lockup_time_s == pytest.approx(ref.lockup_time_s, abs=LOCKUP_TOL_S)
    for side in ("driveshaft_lh", "driveshaft_rh"):
        assert fast.peak(side).torque_nm == pytest.approx(ref.peak(side).torque_nm, rel=PEAK_TOL), side
