#!/usr/bin/env python3
"""Benchmark of `driveline sweep` on the embedded Dask LocalCluster, against the kernel.

One run measures, for this tree and (``--base DIR``) for another checkout with its own
Python (e.g. /work/wt/base and its .venv), each in a process of its own, one after the other:
  * ``kernel_s_per_variant``: bare fast runs of the sweep's own variants in one process (the
    Simulator built for the variant's parameter set, run to the end, nothing recorded;
    the parameter sets are built before the clock starts);
  * a Sobol' sweep of the full 5 s snap-start (8 inputs, N (D + 2) variants; outputs: LH/RH
    peaks, lock-up time, slip energy, LH half-shaft DET) on 1 and on 2 local workers, timed
    from the first submission to the last row stored (``run_wall_s``; the cluster's start
    and the workers' warm-up are in ``wall_s_total``): ``variants_per_s_per_worker``,
    ``overhead_ratio`` = run wall x workers / sum of the bare run times of the same
    variants (goal <= 1.3) and ``scaling_2v1`` (variants/s on 2 workers / on 1; goal >= 1.8);
    beside it ``cpu_overhead_ratio``: CPU seconds of the driver (the scheduler runs in it) and
    the workers during the sweep / CPU seconds of the bare runs, which other jobs on the
    shared cores move far less than wall times;
  * with ``--big N``: the whole ``driveline sweep`` of the Sobol' design of base N (10 N
    variants; N = 1024: 10 240) on all cores, cluster start included; with the 1/2-worker runs,
    ``command_overhead_ratio``: that command's wall x workers / (10 N x kernel_s_per_variant),
    what an engineer waits for (cluster start, the workers' kernel loading, the summary and the
    indices included), and ``run_overhead_ratio``, its run alone (the goal's definition);
  * with ``--example``: examples/sweep_clutch_spread.yaml with its integrator (auto) and
    with rk4, the largest per-variant difference of each output (the fast integrator's
    stated accuracy: 0.5 % for torques and energies, 2 ms for times).
The load average (os.getloadavg) is taken before and after each part: other engineers'
jobs share the cores, so read the figures with it.
Usage: bench/bench_sweep.py [--samples N] [--integrator I] [--big N] [--example]
                            [--base DIR --base-python PY --base-samples N --base-integrators rk4,fast] [--json]
"""
from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]
PORT = 56200  # this bench's clusters listen on 127.0.0.1:56202-56205

SPEC = """\
name: {name}
scenario: snap_start
integrator: {integrator}
design:
  method: sobol
  samples: {samples}
  seed: {seed}
parameters:
  clutch.mu_kinetic: {{range: [0.25, 0.30]}}
  clutch.max_clamp_load_n: {{distribution: normal, mean: 5000, std: 250, range: [4500, 5500]}}
  left.halfshaft_stiffness_nm_per_rad: {{range: [8100, 9900]}}
  right.halfshaft_stiffness_nm_per_rad: {{range: [6990, 8550]}}
  left.tyre_stiffness_nm_per_rad: {{range: [13500, 16500]}}
  right.tyre_stiffness_nm_per_rad: {{range: [13500, 16500]}}
  scenario.clamp_ramp_s: {{range: [0.05, 0.2]}}
  scenario.engine_speed_rpm: {{range: [2200, 2600]}}
outputs:
  - peak_torque_nm.driveshaft_lh
  - peak_torque_nm.driveshaft_rh
  - clutch_lockup_time_s
  - clutch_slip_energy_j
  - durability.driveshaft_lh.det_range_nm
"""


def load_avg() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


# -- what runs inside one tree's process ---------------------------------------------------------
def _spec(tmp: Path, name: str, samples: int, integrator: str, seed: int = 1):
    from sim_core.sweep import load_spec

    path = tmp / f"{name}.yaml"
    path.write_text(SPEC.format(name=name, samples=samples, integrator=integrator, seed=seed))
    return load_spec(path)


def bare_runs(spec, limit: int) -> dict:
    """Bare fast runs of the first ``limit`` variants of the spec's design, one process."""
    from sim_core.batch import simulator_for
    from sim_core.sweep.design import build_design

    design = build_design(spec)
    base, scen0 = spec.base_params(), spec.load_scenario()
    cases = []
    for i in range(min(limit, design.size)):
        values = design.row(i) if hasattr(design, "row") else design.values[i]
        scen = {k[len("scenario."):]: float(v) for k, v in values.items() if k.startswith("scenario.")}
        over = {k: v for k, v in values.items() if not k.startswith("scenario.")}
        cases.append((base.replace(over), scen0.replace(**scen)))

    def run(p, sc) -> tuple[float, float]:
        t0, c0 = time.perf_counter(), time.process_time()
        sim = simulator_for(sc, p, record=False, integrator="fast")
        sim.advance_to(sc.pedal_release_s)
        sim.set_inputs(clutch_pedal=0.0)  # the snap-start's one input: the foot off the pedal
        sim.advance_to(sc.duration_s)
        return time.perf_counter() - t0, time.process_time() - c0

    run(*cases[0])  # the compiled kernel loaded
    before = load_avg()
    times, cpu = [], []
    for p, sc in cases:
        try:
            t, c = run(p, sc)
        except Exception:  # noqa: BLE001 - a variant fast gives up on: not a bare fast run
            continue
        times.append(t)
        cpu.append(c)
    return {"variants": len(times), "kernel_s_per_variant": statistics.fmean(times),
            "kernel_s_median": statistics.median(times), "kernel_cpu_s_per_variant": statistics.fmean(cpu),
            "load_before": before, "load_after": load_avg()}


def cpu_s(pids: list[int]) -> float:
    """CPU seconds (user + system) so far of these processes and of this one (the driver and
    the scheduler, which an embedded LocalCluster runs in the driver's process)."""
    import psutil

    own = os.times()
    return own.user + own.system + sum(sum(psutil.Process(p).cpu_times()[:2]) for p in pids)


def sweep(tmp: Path, spec, workers: int | None, scheduler: str | None = None, tag: str = "") -> dict:
    from sim_core.sweep.run import run_sweep

    before = load_avg()
    t0 = time.perf_counter()
    out = tmp / f"{spec.name}{tag}"
    o = run_sweep(spec, out, workers=workers, scheduler=scheduler, progress=False)
    total = time.perf_counter() - t0
    import pyarrow.parquet as pq

    t = pq.read_table(out / "results.parquet")
    used = {}
    if "integrator" in t.column_names:
        for name in t.column("integrator").to_pylist():
            used[str(name)] = used.get(str(name), 0) + 1
    return {"variants": o.size, "workers": o.workers, "chunk_size": o.chunk_size, "wall_s_total": total,
            "run_wall_s": o.run_wall_s, "variants_per_s": o.variants_per_s,
            "failed_variants": sum(e is not None for e in t.column("error").to_pylist()), "integrators": used,
            "load_before": before, "load_after": load_avg()}


def cluster(workers: int):
    """The tree's embedded LocalCluster (``sim_core.sweep.run.local_cluster``: what `driveline
    sweep` starts) of ``workers`` single-threaded processes on
    127.0.0.1, scheduler and dashboard on ports of this bench's range, kept for the repeats
    of one worker count; a tree without that function gets the cluster it started then."""
    import logging

    ports = {"scheduler_port": PORT + 2 * workers, "dashboard_address": f"127.0.0.1:{PORT + 2 * workers + 1}"}
    try:
        from sim_core.sweep.run import local_cluster
    except ImportError:  # cbe128d: the LocalCluster its dask_client made, as written there
        from distributed import LocalCluster

        return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                            worker_dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR, **ports)
    return local_cluster(workers, **ports)


def measure_tree(samples: int, integrators: list[str], big: int, repeat: int, tmp: Path) -> dict:
    """Everything measured in one tree's process (this one's sim_core on sys.path). Per
    worker count, on one cluster: bare runs and the sweep, interleaved ``repeat`` times,
    the best of each kept (the machine is shared: the best is the least disturbed)."""
    import sim_core

    out: dict = {"root": str(Path(sim_core.__file__).resolve().parents[1]), "samples": samples, "repeat": repeat}
    for integ in integrators if samples else ():  # --samples 0: only the large sweep
        spec = _spec(tmp, f"{integ}", samples, integ)
        r: dict = {}
        for w in (1, 2):
            bares, sweeps = [], []
            with cluster(w) as c:
                from distributed import Client

                with Client(c) as client:
                    pids = list(client.run(os.getpid).values())
                for k in range(repeat):
                    bares.append(bare_runs(spec, 10 ** 9))
                    c0 = cpu_s(pids)
                    sweeps.append(sweep(tmp, spec, None, scheduler=c.scheduler_address, tag=f"_w{w}_{k}"))
                    sweeps[-1]["cpu_s"] = cpu_s(pids) - c0  # warm-up and store included
            bare = min(bares, key=lambda b: b["kernel_s_per_variant"])
            best = min(sweeps, key=lambda s: s["run_wall_s"])
            kernel_sum = bare["kernel_s_per_variant"] * best["variants"]
            pairs = [s["run_wall_s"] * w / (b["kernel_s_per_variant"] * s["variants"]) for b, s in zip(bares, sweeps)]
            cpu = [s["cpu_s"] / (b["kernel_cpu_s_per_variant"] * s["variants"]) for b, s in zip(bares, sweeps)]
            r[str(w)] = {"bare_fast": bare, "sweep": best, "kernel_s_per_variant": bare["kernel_s_per_variant"],
                         "variants_per_s_per_worker": best["variants_per_s"] / w,
                         "overhead_ratio": best["run_wall_s"] * w / kernel_sum,
                         "overhead_ratio_pairs": pairs, "cpu_overhead_ratio": min(cpu), "cpu_overhead_ratios": cpu,
                         "all_run_wall_s": [s["run_wall_s"] for s in sweeps],
                         "all_kernel_s_per_variant": [b["kernel_s_per_variant"] for b in bares]}
        r["kernel_s_per_variant"] = min(r["1"]["kernel_s_per_variant"], r["2"]["kernel_s_per_variant"])
        r["scaling_2v1"] = r["2"]["sweep"]["variants_per_s"] / r["1"]["sweep"]["variants_per_s"]
        out[integ] = r
    if big:
        out["big"] = g = big_sweep(tmp, big, integrators[0])
        if integrators[0] in out:  # what the engineer waits for, one-offs and all, against the kernel
            bare = g["variants"] * out[integrators[0]]["kernel_s_per_variant"]
            g["command_overhead_ratio"] = g["wall_s_total"] * g["workers"] / bare
            g["run_overhead_ratio"] = g["run_wall_s"] * g["workers"] / bare
    return out


def big_sweep(tmp: Path, samples: int, integrator: str) -> dict:
    """The whole `driveline sweep SPEC --no-plots --json` of the Sobol' design of base N on the
    embedded LocalCluster, in a process of its own: cluster start, warm-up, the run, the
    results file, the summary and the Sobol' indices."""
    spec = _spec(tmp, "sobol_big", samples, integrator, seed=2)
    before = load_avg()
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "sim_core.cli", "sweep", spec.source, "--no-plots", "--json",
                        "--out", str(tmp / "sobol_big")], capture_output=True, text=True)
    total = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"bench_sweep: the large sweep failed:\n{r.stderr[-3000:]}")
    o = json.loads(r.stdout)
    return {"variants": o["variants"], "workers": o["workers"], "chunk_size": o["chunk_size"], "wall_s_total": total,
            "run_wall_s": o["run_wall_s"], "variants_per_s": o["variants_per_s"],
            "failed_variants": len(o["failed_variants"]), "integrators": o.get("integrators", {}),
            "load_before": before, "load_after": load_avg()}


def example_check(tmp: Path) -> dict:
    """The shipped example with its integrator and with rk4: largest difference per output."""
    import dataclasses

    import pyarrow.parquet as pq

    from sim_core.sweep import load_spec
    from sim_core.sweep.run import run_sweep

    spec = load_spec(HERE / "examples" / "sweep_clutch_spread.yaml")
    runs = {}
    for integ in (spec.integrator, "rk4"):
        s = dataclasses.replace(spec, integrator=integ, name=f"example_{integ}")
        t0 = time.perf_counter()
        o = run_sweep(s, tmp / s.name, progress=False)
        runs[integ] = {"wall_s_total": time.perf_counter() - t0, "run_wall_s": o.run_wall_s,
                       "table": pq.read_table(tmp / s.name / "results.parquet").to_pydict()}
    a, r = runs[spec.integrator]["table"], runs["rk4"]["table"]
    diffs = {}
    for o in spec.outputs:
        if o.endswith("_time_s"):
            diffs[o] = {"max_abs_s": max(abs(x - y) for x, y in zip(a[o], r[o]))}
        else:
            diffs[o] = {"max_rel": max(abs(x - y) / abs(y) for x, y in zip(a[o], r[o]))}
    used = {k: a["integrator"].count(k) for k in set(a["integrator"])}
    return {"integrator": spec.integrator, "variants": len(a["variant"]), "integrators": used,
            "wall_s_total": {k: v["wall_s_total"] for k, v in runs.items()},
            "run_wall_s": {k: v["run_wall_s"] for k, v in runs.items()}, "max_difference": diffs,
            "within_fast_accuracy": all(d.get("max_rel", 0) <= 0.005 and d.get("max_abs_s", 0) <= 2e-3
                                        for d in diffs.values())}


# -- the driver ------------------------------------------------------------------------------------
def run_tree(python: str, root: Path, samples: int, integrators: list[str], big: int, repeat: int) -> dict:
    """One tree's measurements in a process of its own (its own sim_core and Python)."""
    cmd = [python, str(Path(__file__).resolve()), "--tree", str(root), "--samples", str(samples),
           "--integrator", ",".join(integrators), "--big", str(big), "--repeat", str(repeat)]
    r = subprocess.run(cmd, cwd=root, capture_output=True, text=True,
                       env={**os.environ, "PYTHONWARNINGS": "ignore", "PYTHONPATH": str(root)})
    if r.returncode != 0:
        raise SystemExit(f"bench_sweep: the run in {root} failed:\n{r.stderr[-3000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=64, help="Sobol' base N of the 1- and 2-worker runs (10 N variants; "
                                                           "0 = skip them)")
    ap.add_argument("--integrator", default="auto", help="integrator(s) of this tree's runs, comma-separated")
    ap.add_argument("--big", type=int, default=0, help="Sobol' base N of the large sweep (1024: 10 240 variants; 0 = skip)")
    ap.add_argument("--example", action="store_true", help="the shipped example: its integrator against rk4")
    ap.add_argument("--base", type=Path, help="another checkout to measure the same way (e.g. /work/wt/base)")
    ap.add_argument("--base-python", help="its Python (default DIR/.venv/bin/python)")
    ap.add_argument("--base-samples", type=int, default=8)
    ap.add_argument("--base-integrators", default="rk4,fast")
    ap.add_argument("--repeat", type=int, default=3, help="interleaved repeats of bare runs and sweep (best kept)")
    ap.add_argument("--tree", type=Path, help=argparse.SUPPRESS)  # internal: measure in this process
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    if a.tree:  # one tree's process: its sim_core first on the path
        sys.path.insert(0, str(a.tree))
        with tempfile.TemporaryDirectory(prefix="bench_sweep_") as d:
            print(json.dumps(measure_tree(a.samples, a.integrator.split(","), a.big, a.repeat, Path(d))))
        return 0
    out: dict = {"cores": os.cpu_count(), "scenario": "snap_start, 5 s", "load_start": load_avg()}
    out["this"] = run_tree(sys.executable, HERE, a.samples, a.integrator.split(","), a.big, a.repeat)
    if a.base:
        py = a.base_python or str(a.base / ".venv" / "bin" / "python")
        out["base"] = run_tree(py, a.base.resolve(), a.base_samples, a.base_integrators.split(","), 0, a.repeat)
    if a.example:
        sys.path.insert(0, str(HERE))
        with tempfile.TemporaryDirectory(prefix="bench_sweep_") as d:
            out["example"] = example_check(Path(d))
    out["load_end"] = load_avg()
    if a.json:
        print(json.dumps(out))
        return 0
    print_report(out, a.big)
    return 0


def print_report(out: dict, big: int) -> None:
    for label in ("this", "base"):
        tree = out.get(label)
        if not tree:
            continue
        print(f"{label} ({tree['root']}): Sobol' N = {tree['samples']} (10 N variants), 8 inputs, 5 s snap-start, "
              f"best of {tree['repeat']}")
        for integ, r in tree.items():
            if not isinstance(r, dict) or "scaling_2v1" not in r:
                continue
            print(f"  [{integ}] kernel_s_per_variant {r['kernel_s_per_variant'] * 1e3:.2f} ms (bare fast runs of the "
                  f"same variants)")
            for w in ("1", "2"):
                x, s, b = r[w], r[w]["sweep"], r[w]["bare_fast"]
                print(f"    {w} worker{'s' if w == '2' else ' '}: {s['variants']} variants in {s['run_wall_s']:.2f} s, "
                      f"{x['variants_per_s_per_worker']:.2f} variants/s per worker, overhead_ratio "
                      f"{x['overhead_ratio']:.2f} (goal <= 1.3; bare {b['kernel_s_per_variant'] * 1e3:.2f} ms; each "
                      f"repeat with its own bare runs: {', '.join(f'{v:.2f}' for v in x['overhead_ratio_pairs'])}; CPU "
                      f"seconds of driver and workers / of the bare runs: {x['cpu_overhead_ratio']:.2f}), chunks "
                      f"of {s['chunk_size']}, integrators {s['integrators']}; load {s['load_before']} -> "
                      f"{s['load_after']}")
            print(f"    scaling_2v1 {r['scaling_2v1']:.2f} (goal >= 1.8)")
        if "big" in tree:
            g = tree["big"]
            print(f"  {g['variants']}-variant Sobol' on {g['workers']} workers (embedded LocalCluster), "
                  f"`driveline sweep --no-plots`: {g['wall_s_total']:.1f} s for the command ({g['run_wall_s']:.1f} s running, {g['variants_per_s']:.1f} "
                  f"variants/s, chunks of {g['chunk_size']}, integrators {g['integrators']}, {g['failed_variants']} "
                  f"failed; load {g['load_before']} -> {g['load_after']})")
            if "command_overhead_ratio" in g:
                print(f"    against {g['variants']} x kernel_s_per_variant: the command x workers "
                      f"{g['command_overhead_ratio']:.2f}, its run {g['run_overhead_ratio']:.2f}")
    if "base" in out:
        n = 10 * (big or 1024)
        for integ, r in out["base"].items():
            if isinstance(r, dict) and "2" in r:
                print(f"  base [{integ}] at its 2-worker rate: {n} variants would run "
                      f"{n / r['2']['sweep']['variants_per_s']:.0f} s (extrapolated)")
    if "example" in out:
        e = out["example"]
        print(f"example ({e['variants']} variants, {e['integrator']}: {e['integrators']}) against rk4: "
              f"running {e['run_wall_s']}, total {e['wall_s_total']}")
        for o, d in e["max_difference"].items():
            print(f"    {o}: " + ", ".join(f"{k} {v:.2e}" for k, v in d.items()))
        print(f"    within the fast integrator's stated accuracy: {e['within_fast_accuracy']}")
    print(f"load average at start {out['load_start']}, at end {out['load_end']}")


if __name__ == "__main__":
    sys.exit(main())
