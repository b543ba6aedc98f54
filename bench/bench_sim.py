#!/usr/bin/env python3
"""Benchmark of the sim_core integrator.

Measures, in one run on this machine:
  * the nominal 5 s snap-start at the reference 10 us RK4 step, warm (compiled code
    loaded), with histories recorded every 0.1 ms as `driveline simulate` does, and
    without recording: wall time and real-time factor (simulated s / wall s);
  * the same equations under scipy solve_ivp (DOP853, rtol = atol = 1e-9) with the
    plain-numpy right-hand side of sim_core.reference, over a shorter window, as wall
    time per simulated second; the ratio is the speed-up of the compiled RK4.
Usage: bench/bench_sim.py [--repeat N] [--scipy-window S] [--json]
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sim_core import load_params, load_scenario, simulate  # noqa: E402
from sim_core.batch import simulator_for  # noqa: E402
from sim_core.reference import solve_reference  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="timed repeats (median reported)")
    ap.add_argument("--scipy-window", type=float, default=0.05, metavar="S", help="simulated seconds for solve_ivp")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()

    params = load_params()
    sc = load_scenario("snap_start")
    simulate(sc.replace(duration_s=0.01), params)  # warm: load the compiled kernel

    def batch() -> float:
        t0 = time.perf_counter()
        simulate(sc, params)
        return time.perf_counter() - t0

    def kernel_only() -> float:
        sim = simulator_for(sc, params, record=False)
        sim.set_inputs(clutch_pedal=0.0)
        t0 = time.perf_counter()
        sim.advance_to(sc.duration_s)
        return time.perf_counter() - t0

    walls = [batch() for _ in range(a.repeat)]
    walls_nr = [kernel_only() for _ in range(a.repeat)]
    wall = statistics.median(walls)
    wall_nr = statistics.median(walls_nr)
    steps = round(sc.duration_s / 1e-5)

    t0 = time.perf_counter()
    ref = solve_reference(params, sc, a.scipy_window)
    scipy_wall = time.perf_counter() - t0
    scipy_per_s = scipy_wall / a.scipy_window
    rk4_per_s = wall / sc.duration_s

    out = {
        "simulated_s": sc.duration_s,
        "steps": steps,
        "wall_s": wall,
        "wall_s_all": walls,
        "realtime_factor": sc.duration_s / wall,
        "ns_per_step": wall / steps * 1e9,
        "wall_s_no_recording": wall_nr,
        "realtime_factor_no_recording": sc.duration_s / wall_nr,
        "scipy_window_s": a.scipy_window,
        "scipy_wall_s": scipy_wall,
        "scipy_rhs_evaluations": ref.nfev,
        "scipy_wall_per_simulated_s": scipy_per_s,
        "speedup_vs_scipy": scipy_per_s / rk4_per_s,
        "goal_realtime_factor": 100.0,
    }
    if a.json:
        print(json.dumps(out))
        return 0
    print(f"nominal snap-start, {sc.duration_s:g} s at 10 us RK4 ({steps} steps), median of {a.repeat}:")
    print(f"  with 0.1 ms histories : {wall * 1e3:8.1f} ms wall  -> {out['realtime_factor']:6.1f} x real time "
          f"({out['ns_per_step']:.0f} ns/step)")
    print(f"  kernel only           : {wall_nr * 1e3:8.1f} ms wall  -> {out['realtime_factor_no_recording']:6.1f} x real time")
    print(f"scipy solve_ivp DOP853 (rtol=atol=1e-9, numpy rhs), {a.scipy_window:g} s window: "
          f"{scipy_wall:.2f} s wall, {ref.nfev} rhs calls -> {scipy_per_s:.1f} s wall per simulated s")
    print(f"speed-up of the compiled RK4 over solve_ivp (same run): {out['speedup_vs_scipy']:.0f} x")
    print(f"goal: >= 100 x real time -> {'met' if out['realtime_factor'] >= 100 else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
