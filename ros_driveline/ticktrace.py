"""Per-tick instrumentation of the pacing thread (off unless asked for; no ROS).

``DRIVELINE_TICK_TRACE=FILE`` in the node's environment turns it on: every tick's phases
are timed, and for every overrun (compute > period) and every tick slower than
``DRIVELINE_TICK_TRACE_MIN_MS`` (default: the period) one JSON line is written to FILE
at the end of the run (nothing is written while ticking), with what the tick was doing:

- ``phases_us``: wall time of each phase of the tick (inputs, physics, publish, can, stats);
- ``cpu_us``: CPU time of the pacing thread during the tick (``time.thread_time_ns``);
  ``wall_us - cpu_us`` is time the thread was not running: waiting for the GIL or a
  lock, preempted, or its virtual CPU not scheduled by the hypervisor;
- ``nvcsw`` / ``nivcsw``: voluntary (blocked: GIL, lock, futex) and involuntary
  (preempted by the guest kernel) context switches of the thread during the tick, and
  ``minflt`` / ``majflt`` its page faults (``getrusage(RUSAGE_THREAD)``);
- ``gc``: the cyclic garbage collections that ran during the tick (generation, us,
  objects collected), seen through ``gc.callbacks``;
- ``since_last_tick_us``: from the previous tick's start (a late tick has more to catch up).

A summary line (ticks, overruns, histogram of compute times, all gc collections of the
run by generation with their total and largest duration, which thread ran them) comes last.
The cost per tick is two ``getrusage`` calls and a few clock reads (~3 us).
"""
from __future__ import annotations

import gc
import json
import os
import resource
import threading
import time

PHASES = ("inputs", "physics", "publish", "can")
_RUSAGE_THREAD = getattr(resource, "RUSAGE_THREAD", None)


def _steal_ticks() -> int:
    try:
        with open("/proc/stat") as f:
            return int(f.readline().split()[8])
    except (OSError, IndexError, ValueError):
        return 0


class TickTrace:
    def __init__(self, path: str, period_s: float, min_ms: float | None = None) -> None:
        self.path = path
        self.period_ns = int(period_s * 1e9)
        self.min_ns = int((min_ms if min_ms is not None else period_s * 1e3) * 1e6)
        self.marks = [0] * (len(PHASES) + 1)
        self.records: list[dict] = []
        self.ticks = 0
        self.overruns = 0
        self.phase_sum_ns = [0] * (len(PHASES) + 1)  # all ticks: total time per phase (+ rest)
        self.hist = [0] * 12  # compute time: <0.1, <0.2, ... <1.0, <2, >=2 ms
        self._gc_t0 = 0
        self._gc_tick: list[tuple[int, int, int, str]] = []
        self.gc_all: dict[str, list] = {}  # "gen/thread" -> [count, total us, max us]
        self._pacing_ident: int | None = None
        self._last_start = 0
        self._steal_start = _steal_ticks()
        self._hz = os.sysconf("SC_CLK_TCK")
        gc.callbacks.append(self._on_gc)

    # -- gc -------------------------------------------------------------------------------
    def _on_gc(self, phase: str, info: dict) -> None:
        if phase == "start":
            self._gc_t0 = time.perf_counter_ns()
            return
        dt = time.perf_counter_ns() - self._gc_t0
        who = "pacing" if threading.get_ident() == self._pacing_ident else threading.current_thread().name
        key = f"gen{info['generation']}/{who}"
        s = self.gc_all.setdefault(key, [0, 0, 0])
        s[0] += 1
        s[1] += dt // 1000
        s[2] = max(s[2], dt // 1000)
        self._gc_tick.append((info["generation"], dt // 1000, info.get("collected", 0), who))

    # -- per tick -------------------------------------------------------------------------
    def begin(self) -> None:
        if self._pacing_ident is None:
            self._pacing_ident = threading.get_ident()
        self._gc_tick.clear()
        self._ru0 = resource.getrusage(_RUSAGE_THREAD) if _RUSAGE_THREAD is not None else None
        self._cpu0 = time.thread_time_ns()
        self.marks[0] = time.perf_counter_ns()

    def mark(self, i: int) -> None:
        """End of phase i (1-based index into PHASES); later phases default to it."""
        self.marks[i] = time.perf_counter_ns()

    def end(self, start_ns: int, end_ns: int) -> None:
        """``start_ns``/``end_ns``: the perf_counter times TickStats saw (its compute time)."""
        self.ticks += 1
        last_start, self._last_start = self._last_start, start_ns
        compute = end_ns - start_ns
        ms = compute / 1e6
        self.hist[min(11, int(ms * 10)) if ms < 1.0 else (10 if ms < 2.0 else 11)] += 1
        over = compute > self.period_ns
        self.overruns += over
        m = self.marks
        last = m[0]
        ps = self.phase_sum_ns
        for i in range(1, len(m)):
            t = m[i] if m[i] > last else last
            ps[i - 1] += t - last
            last = t
        ps[-1] += end_ns - last if end_ns > last else 0
        if compute < self.min_ns and not over:
            return
        cpu = time.thread_time_ns() - self._cpu0
        ru1 = resource.getrusage(_RUSAGE_THREAD) if self._ru0 is not None else None
        m = self.marks
        last = m[0]
        phases = {}
        for i, name in enumerate(PHASES, 1):
            t = max(m[i], last)
            phases[name] = (t - last) // 1000
            last = t
        phases["rest"] = max(0, end_ns - last) // 1000
        rec = {"t_s": round(start_ns * 1e-9, 6), "overrun": bool(over), "wall_us": compute // 1000,
               "cpu_us": cpu // 1000, "phases_us": phases,
               "gc": [{"gen": g, "us": us, "collected": c, "thread": w} for g, us, c, w in self._gc_tick],
               "since_last_tick_us": (start_ns - last_start) // 1000 if last_start else None}
        if ru1 is not None:
            r0 = self._ru0
            rec.update(nvcsw=ru1.ru_nvcsw - r0.ru_nvcsw, nivcsw=ru1.ru_nivcsw - r0.ru_nivcsw,
                       minflt=ru1.ru_minflt - r0.ru_minflt, majflt=ru1.ru_majflt - r0.ru_majflt)
        if len(self.records) < 100_000:
            self.records.append(rec)

    def note(self, kind: str, start_ns: int, end_ns: int) -> None:
        """Work of the pacing thread between ticks (e.g. the diagnostics), if slow."""
        if end_ns - start_ns >= self.min_ns // 4 and len(self.records) < 100_000:
            self.records.append({"t_s": round(start_ns * 1e-9, 6), "between_ticks": kind,
                                 "wall_us": (end_ns - start_ns) // 1000,
                                 "gc": [{"gen": g, "us": us, "collected": c, "thread": w}
                                        for g, us, c, w in self._gc_tick]})

    def reset_marks(self) -> None:
        for i in range(1, len(self.marks)):
            self.marks[i] = 0

    # -- end of run ------------------------------------------------------------------------
    def write(self) -> None:
        try:
            gc.callbacks.remove(self._on_gc)
        except ValueError:
            pass
        with open(self.path, "w") as f:
            for r in self.records:
                f.write(json.dumps(r) + "\n")
            f.write(json.dumps({"summary": True, "ticks": self.ticks, "overruns": self.overruns,
                                "phase_mean_us": {k: round(v / max(1, self.ticks) / 1000, 2) for k, v in
                                                  zip(PHASES + ("rest",), self.phase_sum_ns)},
                                "compute_hist_ms": dict(zip(
                                    [f"<{(i + 1) / 10:.1f}" for i in range(10)] + ["<2", ">=2"], self.hist)),
                                "gc": self.gc_all, "gc_enabled": gc.isenabled(),
                                "gc_threshold": gc.get_threshold(),
                                "steal_s": (_steal_ticks() - self._steal_start) / self._hz, "gc_frozen": gc.get_freeze_count()}) + "\n")


def from_env(period_s: float) -> TickTrace | None:
    path = os.environ.get("DRIVELINE_TICK_TRACE")
    if not path:
        return None
    mn = os.environ.get("DRIVELINE_TICK_TRACE_MIN_MS")
    return TickTrace(path, period_s, float(mn) if mn else None)
