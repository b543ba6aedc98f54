#!/usr/bin/env python3
"""Benchmark of `driveline sweep` on the embedded Dask LocalCluster.

Measures, in one run on this machine:
  * throughput: variants per second of a Monte Carlo of the full 5 s snap-start with 1 and
    with 2 local workers (first submission to last row stored, so the cluster's start and
    the workers' kernel loading are not in it), and the speed-up 2 vs 1 (goal >= 1.7 on
    the 2-core machine);
  * a 1000-variant Monte Carlo of the snap-start on all cores: total wall time of the
    whole sweep, cluster start and store included.
The load average (os.getloadavg) is taken before and after each part: other engineers'
tests share the two cores, so read the figures with it.
Usage: bench/bench_sweep.py [--variants N] [--big N] [--json]
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import pyarrow.parquet as pq

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sim_core.sweep import load_spec  # noqa: E402
from sim_core.sweep.report import load  # noqa: E402
from sim_core.sweep.run import run_sweep  # noqa: E402

SPEC = """\
name: {name}
scenario: snap_start
design:
  method: monte_carlo
  samples: {samples}
  seed: {seed}
parameters:
  clutch.mu_kinetic: {{range: [0.25, 0.30]}}
  clutch.max_clamp_load_n: {{distribution: normal, mean: 4618, std: 231, range: [4156, 5080]}}
  left.tyre_stiffness_nm_per_rad: {{range: [13500, 16500]}}
  right.tyre_stiffness_nm_per_rad: {{range: [13500, 16500]}}
  scenario.clamp_ramp_s: {{range: [0.05, 0.2]}}
outputs:
  - peak_torque_nm.driveshaft_lh
  - peak_torque_nm.driveshaft_rh
  - clutch_lockup_time_s
  - durability.driveshaft_lh.det_range_nm
"""


def load_avg() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def sweep(tmp: Path, name: str, samples: int, workers: int, seed: int = 1) -> dict:
    spec_path = tmp / f"{name}.yaml"
    spec_path.write_text(SPEC.format(name=name, samples=samples, seed=seed))
    spec = load_spec(spec_path)
    before = load_avg()
    t0 = time.perf_counter()
    o = run_sweep(spec, tmp / name, workers=workers, progress=False)
    total = time.perf_counter() - t0
    data = load(tmp / name)
    walls = pq.read_table(tmp / name / "results.parquet", columns=["wall_s"]).column("wall_s").to_pylist()
    return {"variants": o.size, "workers": o.workers, "chunk_size": o.chunk_size, "wall_s_total": total,
            "run_wall_s": o.run_wall_s, "variants_per_s": o.variants_per_s, "rows": int(len(data.variant)),
            "failed_variants": len(data.errors), "median_variant_compute_s": statistics.median(walls),
            "load_before": before, "load_after": load_avg()}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variants", type=int, default=48, help="variants of each throughput run (default 48)")
    ap.add_argument("--big", type=int, default=1000, help="variants of the large Monte Carlo (default 1000; 0 = skip)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    out: dict = {"cores": os.cpu_count(), "scenario": "snap_start, 5 s at 10 us RK4"}
    with tempfile.TemporaryDirectory(prefix="bench_sweep_") as d:
        tmp = Path(d)
        one = sweep(tmp, "w1", a.variants, 1)
        two = sweep(tmp, "w2", a.variants, 2)
        out["one_worker"], out["two_workers"] = one, two
        out["speedup_2_vs_1"] = two["variants_per_s"] / one["variants_per_s"]
        out["goal_speedup"] = 1.7
        if a.big:
            out["monte_carlo_big"] = sweep(tmp, "mc_big", a.big, os.cpu_count() or 1, seed=2)
    if a.json:
        print(json.dumps(out))
        return 0
    for label, r in (("1 worker", one), ("2 workers", two)):
        print(f"{label:>9}: {r['variants']} variants in {r['run_wall_s']:.1f} s -> {r['variants_per_s']:.2f} variants/s "
              f"(chunks of {r['chunk_size']}; median compute {r['median_variant_compute_s'] * 1e3:.0f} ms/variant; "
              f"load {r['load_before']} -> {r['load_after']})")
    s = out["speedup_2_vs_1"]
    print(f"speed-up 2 vs 1 worker: {s:.2f} x (goal >= 1.7: {'met' if s >= 1.7 else 'NOT met'})")
    if a.big:
        b = out["monte_carlo_big"]
        print(f"{b['variants']}-variant Monte Carlo of the snap-start on {b['workers']} workers: {b['wall_s_total']:.1f} s "
              f"total ({b['run_wall_s']:.1f} s running, {b['variants_per_s']:.2f} variants/s; "
              f"load {b['load_before']} -> {b['load_after']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
