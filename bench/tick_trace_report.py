#!/usr/bin/env python3
"""Classify the overruns of a tick trace (``DRIVELINE_TICK_TRACE=FILE``, ros_driveline/ticktrace.py).

    .venv/bin/python bench/tick_trace_report.py FILE [--json]

Each overrun (a tick whose compute exceeded the period) is put in the first class that fits:
- ``gc``: a garbage collection ran during it;
- ``blocked``: the thread blocked (a voluntary context switch: the GIL, a lock, a socket);
- ``preempted``: an involuntary context switch (a higher-priority thread, the guest kernel);
- ``page_fault``: it faulted pages in;
- ``stolen``: neither, and its CPU time is < 90 % of its wall time: the virtual CPU was not
  running and the hypervisor said so (steal time);
- ``invisible``: neither, and CPU time ~ wall time: the thread "ran" for the whole tick as
  the guest kernel sees it, yet the work took > 1 ms (the hypervisor or the host held the
  vCPU without accounting it as steal, or interrupts were charged to the thread);
and the phase that took the most time in it is counted (inputs, physics, publish, can).
"""
from __future__ import annotations

import argparse
import collections
import json
import sys


def classify(r: dict) -> str:
    if r.get("gc"):
        return "gc"
    if r.get("nvcsw", 0) > 0:
        return "blocked"
    if r.get("nivcsw", 0) > 0:
        return "preempted"
    if r.get("majflt", 0) > 0 or r.get("minflt", 0) > 0:
        return "page_fault"
    if r["cpu_us"] < 0.9 * r["wall_us"]:
        return "stolen"
    return "invisible"


def report(path: str) -> dict:
    recs, summary = [], {}
    with open(path) as f:
        for line in f:
            r = json.loads(line)
            if r.get("summary"):
                summary = r
            elif r.get("overrun"):
                recs.append(r)
    classes = collections.Counter(classify(r) for r in recs)
    phases = collections.Counter(max(r["phases_us"], key=r["phases_us"].get) for r in recs)
    walls = sorted(r["wall_us"] for r in recs)
    return {"overruns": len(recs), "ticks": summary.get("ticks"), "classes": dict(classes),
            "longest_phase": dict(phases), "wall_ms_median": walls[len(walls) // 2] / 1e3 if walls else None,
            "wall_ms_max": walls[-1] / 1e3 if walls else None,
            "phase_mean_us": summary.get("phase_mean_us"), "gc_runs": summary.get("gc"),
            "steal_s": summary.get("steal_s"), "gc_frozen": summary.get("gc_frozen")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("trace")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    r = report(a.trace)
    if a.json:
        print(json.dumps(r))
    else:
        for k, v in r.items():
            print(f"{k:<16} {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
