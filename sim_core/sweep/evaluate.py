"""Evaluating variants: the one place a sweep simulates.

:func:`run_variants` takes a chunk of ready cases (parameter set + scenario each) and
returns one row of outputs per case, with the integrator the spec's ``integrator`` field
names: rk4 (the reference) runs cases of one timing in lock step, NV per compiled call
(``sim_core.vector.simulate_many``, the same numbers as single runs), once there are
``vector.MIN_LOCK_STEP`` of them; fast loops over single runs; auto (auto.py) runs fast and
sends what fails its gate to rk4. A run records a time series only when an output needs one
(:func:`needs_history`). :func:`evaluate_chunk` is what a Dask worker runs.
"""
from __future__ import annotations

import ctypes
import gc
import math
import os
import socket
import time
from dataclasses import dataclass
from typing import Any, Sequence

from ..durability import history_durability
from ..params import ParameterError, VehicleModel
from ..scenario import Scenario
from .models import SCENARIO_PREFIX, driveline_output_names, evaluate_ishigami  # noqa: F401  (output names: re-exported)


SERIES_OUTPUTS = ("ring_frequency_hz", "fft_peak_hz", "durability")  # read off the recorded time series


def needs_history(outputs: Sequence[str]) -> bool:
    """Whether any output is read off the recorded time series (the rest come from the
    simulator's peak table, lock-up bookkeeping and the first and last record rows; a
    clutch body's peak temperature is the largest recorded value, not the end's)."""
    return any(o.partition(".")[0] in SERIES_OUTPUTS or (o.startswith("clutch_temperatures_c.") and
                                                           o.endswith(".peak_c")) for o in outputs)


def series_torques(outputs: Sequence[str]) -> tuple[str, ...]:
    """The couplings whose torque series the outputs read (durability, ring and FFT
    frequencies of an element): a run records those torques and no other."""
    return tuple(sorted({o.split(".")[1] for o in outputs if o.partition(".")[0] in SERIES_OUTPUTS}))


def collect_outputs(h, names: Sequence[str]) -> dict[str, float]:
    """The requested outputs of one run (only what is asked for is computed: the
    frequencies and rainflow counts cost more than the peaks)."""
    out: dict[str, float] = {}
    wanted_elements = sorted({n.split(".")[1] for n in names if n.startswith("durability.")})
    dur = history_durability(h, elements=wanted_elements) if wanted_elements else {}
    for n in names:
        head, _, tail = n.partition(".")
        if head == "peak_torque_nm":
            v = h.peak(tail).torque_nm
        elif head == "peak_time_s":
            v = h.peak(tail).time_s
        elif head == "wheel_speed_final_rad_s":
            v = h.wheel_speed_final_rad_s()[0 if tail == "lh" else 1]
        elif n == "engine_speed_final_rpm":
            v = float(h.speed("J1")[-1] * 60 / (2 * math.pi))
        elif n == "clutch_lockup_time_s":
            v = h.lockup_time_s if h.lockup_time_s is not None else math.nan
        elif n == "clutch_breakaways_after_lockup":
            v = h.breakaways
        elif n == "clutch_slip_energy_j":
            v = clutch_slip_energy_j(h)
        elif head == "ring_frequency_hz":
            v = h.ring_frequency_hz(tail)
        elif head == "fft_peak_hz":
            v = h.fft_peak_hz(tail)
        elif head == "durability":
            element, figure = tail.split(".")
            v = dur[element].scalars()[figure]
        elif head == "clutch_temperatures_c":
            from ..thermal import temperatures

            body, figure = tail.split(".")
            temps = temperatures(h)
            v = math.nan if temps is None else temps[body][figure]
        else:  # the spec checked every name against driveline_output_names()
            raise KeyError(n)
        out[n] = float(v)
    return out


def clutch_slip_energy_j(h) -> float:
    """Heat the clutch facings take during the run (friction work while slipping)."""
    e = h.channel("energy_clutch_slip_j")
    return float(e[-1] - e[0])


@dataclass(frozen=True)
class Case:
    """One variant, ready to simulate."""

    index: int
    params: VehicleModel
    scenario: Scenario


def simulate_case(case: Case, integrator: str, record: bool = True, torques: Sequence[str] | None = None):
    """Run one case to its end: the History ``batch.simulate`` gives (``record``), or, for
    outputs that need no time series, a History of just the two rows a recording would
    hold first and last (t = 0 and the last record time): the same peaks, lock-up,
    re-slips and end values without writing a row every step (a fast run spends ~15 % of
    its time recording). Either records only the series channels (``layout.series_channels``:
    time, speeds, coupling torques, energies, clutch temperatures), which every sweep output
    is read off: the same values as a full recording, a third of the columns; of the coupling
    torques only ``torques``' (names; None: all), which spares the fast integrator the rest of
    the right-hand side at every record."""
    from ..batch import check_run, simulator_for
    from ..inputs import drive
    from ..simulator import check_step_s

    sc = case.scenario
    step = check_step_s(None, integrator)
    check_run(sc, step)
    if not record:
        every = max(1, int(round(sc.record_interval_s / step)))
        last = (int(math.floor(sc.duration_s / step + 1e-9)) - 1) // every * every  # the last recorded step
        sc = sc.replace(record_interval_s=max(last, 1) * step)
    sim = simulator_for(sc, case.params, step_s=step, integrator=integrator, record_channels="series",
                        record_torques=torques)
    drive(sim, sc.inputs(), sc.duration_s, output=False)
    return sim.history()


def run_variants(cases: Sequence[Case], outputs: Sequence[str], integrator: str = "rk4") -> list[dict[str, Any]]:
    """Simulate every case and collect its outputs: one row per case, in order.

    ``integrator`` rk4, fast or auto (sim_core/sweep/auto.py: fast, and RK4 for a case where
    fast gives up or its clutch re-slips, or for every case when an output is outside fast's
    gate); each row names the integrator that gave it (``integrator``) and, for a case auto
    moved to RK4, why (``integrator_note``). A case whose simulation fails (diverged,
    invalid) gives a row with NaN outputs and the reason in ``error``; the rest of the chunk
    goes on. Only outputs read off a time series make a run record one."""
    from ..simulator import INTEGRATORS, FastRefused, SimulationDiverged
    from .auto import fast_rejects, outside_gate

    if integrator not in INTEGRATORS + ("auto",):
        raise ValueError(f"integrator {integrator!r} is not available (have: {', '.join(INTEGRATORS)}, auto)")
    record, torques = needs_history(outputs), series_torques(outputs)
    notes: dict[int, str] = {}
    if integrator == "auto":
        outside = outside_gate(outputs)
        if outside:
            notes = {c.index: f"output {outside[0]} is outside the fast integrator's gate" for c in cases}
    rows: dict[int, dict[str, Any]] = {}
    tried: dict[int, float] = {}  # seconds a case spent in a fast run auto did not keep
    if integrator in ("fast", "auto"):
        for case in cases:
            if case.index in notes:
                continue
            t0 = time.perf_counter()
            try:
                h = simulate_case(case, "fast", record, torques)
            except FastRefused as exc:  # a driveline fast cannot run at all (tyre-road slip, a coupling on J1)
                if integrator == "auto":
                    notes[case.index] = exc.why
                    continue
                h = exc
            except SimulationDiverged as exc:
                if integrator == "auto":  # its first clause: where and how it gave up
                    notes[case.index], tried[case.index] = str(exc).split(":")[0], time.perf_counter() - t0
                    continue
                h = exc
            except (ParameterError, ValueError) as exc:
                h = exc
            if integrator == "auto" and not isinstance(h, Exception) and (why := fast_rejects(h, outputs)):
                notes[case.index], tried[case.index] = why, time.perf_counter() - t0
                continue
            rows[case.index] = _row(case, h, outputs, time.perf_counter() - t0, "fast")
    rk4 = [c for c in cases if c.index not in rows]
    rows.update(_run_lock_step(rk4, outputs))
    for case in rk4:
        if case.index not in rows:
            t0 = time.perf_counter()
            try:
                h = simulate_case(case, "rk4", record, torques)
            except (SimulationDiverged, ParameterError, ValueError) as exc:
                h = exc
            rows[case.index] = _row(case, h, outputs, time.perf_counter() - t0, "rk4")
        if case.index in notes:
            rows[case.index]["integrator_note"] = notes[case.index]
            rows[case.index]["wall_s"] += tried.get(case.index, 0.0)
    return [rows[c.index] for c in cases]


def _row(case: Case, h, outputs: Sequence[str], wall_s: float, integrator: str) -> dict[str, Any]:
    """A case's row: its outputs, or NaN outputs and the reason when ``h`` is an exception."""
    if isinstance(h, Exception):
        row = {o: math.nan for o in outputs}
        row["error"] = f"{type(h).__name__}: {h}"
    else:
        row = collect_outputs(h, outputs)
        row["error"] = None
    row["variant"] = case.index
    row["wall_s"] = wall_s
    row["integrator"] = integrator
    row["integrator_note"] = None
    return row


def _run_lock_step(cases: Sequence[Case], outputs: Sequence[str]) -> dict[int, dict[str, Any]]:
    """Rows of the RK4 cases that ran in lock step (groups of one timing, MIN_LOCK_STEP or
    more); wall_s is the group's time shared out. A group with a case the batch refuses (an
    invalid scenario, say) is left to the single runs, which name the case."""
    from ..params import ParameterError
    from ..vector import MIN_LOCK_STEP, simulate_many, timing

    groups: dict[tuple, list[Case]] = {}
    for case in cases:
        groups.setdefault(timing(case.scenario), []).append(case)
    rows: dict[int, dict[str, Any]] = {}
    for group in groups.values():
        if len(group) < MIN_LOCK_STEP:
            continue
        t0 = time.perf_counter()
        try:
            results = simulate_many([c.scenario for c in group], [c.params for c in group])
        except (ParameterError, ValueError):
            continue
        per = (time.perf_counter() - t0) / len(group)
        for case, h in zip(group, results):
            rows[case.index] = _row(case, h, outputs, per, "rk4")
    return rows


@dataclass(frozen=True)
class Job:
    """What every chunk of one sweep shares (shipped with each chunk, so a chunk can be
    re-run on any worker after another one died)."""

    model: str
    outputs: tuple[str, ...]
    integrator: str = "rk4"
    base_params: VehicleModel | None = None
    scenario: Scenario | None = None


@dataclass(frozen=True)
class Chunk:
    job: Job
    variants: tuple[tuple[int, dict[str, Any]], ...]  # (variant index, swept values)


# glibc malloc settings of a process that runs sweep chunks (mallopt's parameter numbers). A Dask
# nanny starts its worker with MALLOC_TRIM_THRESHOLD_=65536 (distributed.nanny.pre-spawn-environ),
# which also pins the mmap threshold at 128 KiB: each variant's series buffer (2.4 MB for a 5 s
# snap-start) was then a fresh mmap, 586 page faults a variant, 20 % more CPU on the worker than the
# same chunk in a plain process (docs/sweeps.md). Blocks up to 32 MiB (glibc's largest threshold)
# now come from the heap, and up to 64 MiB of freed heap stays for the next variant.
MALLOC_SETTINGS = {"M_TRIM_THRESHOLD": (-1, 64 << 20), "M_MMAP_THRESHOLD": (-3, 32 << 20)}
_malloc_pid: int | None = None  # the process whose allocator is set (a forked child sets its own)


def keep_freed_blocks() -> bool:
    """Apply :data:`MALLOC_SETTINGS` to this process, once; False where the C library has no
    ``mallopt`` (not glibc) or refuses a setting: the sweep runs as before, only slower."""
    global _malloc_pid
    if _malloc_pid == os.getpid():
        return True
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    if not all(mallopt(param, value) == 1 for param, value in MALLOC_SETTINGS.values()):
        return False
    _malloc_pid = os.getpid()
    return True


def evaluate_chunk(chunk: Chunk) -> list[dict[str, Any]]:
    """Run one chunk of variants (on a Dask worker): rows with variant, inputs, outputs,
    error, wall_s and worker."""
    keep_freed_blocks()
    collecting = gc.isenabled()
    gc.disable()  # the chunk's objects go by reference counting; a full collection scanned the
    try:  # worker's ~180 000 objects (Dask's) several times a sweep: ~1.5 % of its time
        return _evaluate_chunk(chunk)
    finally:
        if collecting:
            gc.enable()


def _evaluate_chunk(chunk: Chunk) -> list[dict[str, Any]]:
    job = chunk.job
    worker = f"{socket.gethostname()}:{os.getpid()}"
    if job.model == "ishigami":
        t0 = time.perf_counter()
        ys = evaluate_ishigami([v for _, v in chunk.variants])
        per = (time.perf_counter() - t0) / max(len(ys), 1)
        rows = [{**values, **y, "variant": i, "error": None, "wall_s": per}
                for (i, values), y in zip(chunk.variants, ys)]
    else:
        cases, rows_by_index = [], {}
        for i, values in chunk.variants:
            scen = {k[len(SCENARIO_PREFIX):]: float(v) for k, v in values.items() if k.startswith(SCENARIO_PREFIX)}
            over = {k: v for k, v in values.items() if not k.startswith(SCENARIO_PREFIX)}
            try:
                params = job.base_params.replace(over) if over else job.base_params
                scenario = job.scenario.replace(**scen) if scen else job.scenario
            except ParameterError as exc:  # e.g. mu_static drawn below mu_kinetic
                rows_by_index[i] = {**{o: math.nan for o in job.outputs}, "variant": i,
                                    "error": f"ParameterError: {exc}", "wall_s": 0.0, "integrator": None}
                continue
            cases.append(Case(i, params, scenario))
        for row in run_variants(cases, job.outputs, job.integrator):
            rows_by_index[row["variant"]] = row
        rows = []
        for i, values in chunk.variants:
            rows.append({**values, **rows_by_index[i]})
    for r in rows:
        r["worker"] = worker
    return rows


def warm_up(job: Job) -> dict[str, Any]:
    """Run on each worker before the sweep: load the compiled kernels (rk4: the lock-step
    one too) and time one variant of the job's base case, outputs included (the sweep's
    time estimate; lock-step blocks run faster, so it errs long). Returns sim_core's
    version, the digest of its sources (provenance.py) and ``variant_s``."""
    import sim_core

    from .provenance import sources_sha256

    keep_freed_blocks()  # before the timed variant: the chunks run so
    if job.model == "ishigami":
        from .models import evaluate_ishigami

        evaluate_ishigami([{"x1": 0.1, "x2": 0.2, "x3": 0.3}])  # imports
        t0 = time.perf_counter()
        evaluate_ishigami([{"x1": 0.1, "x2": 0.2, "x3": 0.3}] * 1000)
        variant_s = (time.perf_counter() - t0) / 1000
        variant_cpu_s = variant_s
    else:
        from ..batch import simulate
        from ..params import load_params
        from ..scenario import load_scenario

        simulate(load_scenario("snap_start").replace(duration_s=0.001))
        if job.integrator != "rk4":
            simulate(load_scenario("snap_start").replace(duration_s=0.01), integrator="fast")
        if job.integrator == "rk4":
            from ..vector import simulate_many

            simulate_many([load_scenario("snap_start").replace(duration_s=0.01, record_interval_s=1e-3)],
                          [load_params()])
        base = [Case(-1, job.base_params, job.scenario)]
        if job.integrator != "rk4":  # a fast run is short: the first one's set-up would skew the chunk size
            run_variants(base, job.outputs, job.integrator)
        t0, c0 = time.perf_counter(), time.process_time()
        run_variants(base, job.outputs, job.integrator)
        variant_s, variant_cpu_s = time.perf_counter() - t0, time.process_time() - c0
    return {"version": sim_core.__version__, "code": sources_sha256(),
            "variant_s": variant_s, "variant_cpu_s": variant_cpu_s}
