"""Running a sweep on Dask: an embedded LocalCluster on this machine's cores, or an
existing cluster by its scheduler address, with no other change.

The driver splits the variants not yet in the store into chunks, submits one Dask task
per chunk (each carries everything it needs, so the scheduler can re-run it on another
worker when one dies), and writes each finished chunk to the store as it arrives. Rows
are written by the driver, so the workers need no shared file system.

Before anything is built, the sweep's memory and disk needs are estimated from the design
size and refused with the numbers when they do not fit; once the workers are up, the run
time is estimated from one variant timed on a worker and refused beyond ``max_hours``.
Chunks are made and submitted as the cluster takes them (a bounded window in flight), so a
large design never sits in the driver or the scheduler as a million tasks. Every wait
(connecting, the first worker, the results) polls the ``stop`` flag: Ctrl-C and SIGTERM
end the sweep cleanly at any stage.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import math
import os
import shutil
import sys
import time
import uuid
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from ..stoprequest import StopRequest
from .design import Design, build_design, expected_size
from .evaluate import Chunk, Job, evaluate_chunk, warm_up
from .provenance import sources_sha256
from .spec import SweepSpec
from .store import DirectoryLock, SweepStore

NO_WORKER_TIMEOUT_S = 60.0  # give up (keeping every finished row) when a cluster has no worker this long
MAX_SUBMISSIONS = 4  # a chunk lost with a dead worker is submitted again, this often at most
CHUNK_CAP = {"driveline": 8, "ishigami": 4096}  # variants per task at most (auto chunking)
TASK_S = 0.5  # fast/auto: seconds of work per task aimed at (Dask's and the store's ~10 ms a task stay ~2 %)
FAST_CHUNK_CAP = 512  # variants per task at most (fast/auto)
IN_FLIGHT_PER_WORKER = 4  # chunks submitted ahead per worker: enough to keep it busy, few to re-run
MEMORY_SHARE = 0.5  # of the memory available now, at most, for the driver's tables
POLL_S = 0.2  # how often a wait looks at the stop flag


class SweepError(Exception):
    """The sweep cannot run or finish: a one-line message for the user."""


class SweepInterrupted(Exception):
    def __init__(self, kept: int, size: int, out_dir: Path) -> None:
        super().__init__(f"interrupted: {kept} of {size} rows kept in {out_dir}; "
                         f"--resume continues the sweep")
        self.kept, self.size, self.out_dir = kept, size, out_dir


@dataclass(frozen=True)
class SweepOutcome:
    spec: SweepSpec
    out_dir: Path
    size: int
    done_before: int  # rows already in the store (a resumed sweep)
    ran: int  # variants run now
    failed_chunks: tuple[str, ...]  # chunks the cluster could not run (not in the store)
    wall_s: float  # the whole command, cluster start included
    run_wall_s: float  # first submission to last row
    workers: int
    scheduler: str  # "local" or the address
    chunk_size: int
    worker_versions: dict[str, str] = field(default_factory=dict)
    damaged_parts: tuple[str, ...] = ()  # moved to OUT/damaged on resume; their variants ran again
    estimate: dict = field(default_factory=dict)

    @property
    def variants_per_s(self) -> float:
        return self.ran / self.run_wall_s if self.run_wall_s > 0 else math.nan

    @property
    def complete(self) -> bool:
        return not self.failed_chunks

    def as_dict(self) -> dict:
        return {"out": str(self.out_dir), "variants": self.size, "done_before": self.done_before,
                "ran": self.ran, "failed_chunks": list(self.failed_chunks), "wall_s": self.wall_s,
                "run_wall_s": self.run_wall_s, "variants_per_s": self.variants_per_s, "workers": self.workers,
                "scheduler": self.scheduler, "chunk_size": self.chunk_size,
                "worker_versions": self.worker_versions, "damaged_parts": list(self.damaged_parts),
                "estimate": self.estimate}


def base_identity(spec: SweepSpec, extra_overrides: dict | None) -> dict:
    """What the rows depend on besides the spec: the base parameter set and scenario."""
    from ..params import to_dict

    if spec.model != "driveline":
        return {"model": spec.model}
    params = spec.base_params(extra_overrides)
    text = json.dumps(to_dict(params), sort_keys=True, default=str)
    return {"params_sha256": hashlib.sha256(text.encode()).hexdigest(), "params_name": params.name,
            "overrides": {k: str(v) for k, v in (extra_overrides or {}).items()},
            "scenario": {k: v for k, v in asdict(spec.load_scenario()).items()}}


def run_sweep(spec: SweepSpec, out_dir: str | Path, *, scheduler: str | None = None, workers: int | None = None,
              resume: bool = False, chunk_size: int | None = None, progress: bool = True,
              extra_overrides: dict | None = None, connect_timeout_s: float = 30.0,
              stop: StopRequest | None = None, max_hours: float = 24.0) -> SweepOutcome:
    """Run (or resume) a sweep. ``stop`` (a :class:`sim_core.stoprequest.StopRequest`; anything
    with ``set``/``is_set`` will do): set it (e.g. from a signal handler) to end the sweep
    as Ctrl-C does, between two waits of the driver: raising from a signal handler inside
    Dask's own calls left the client half-way (a traceback, once a hang at close)."""
    t_start = time.perf_counter()
    stop = stop or StopRequest()
    out_dir = Path(out_dir)
    need = estimate_resources(spec, out_dir)
    need.refuse_if_too_big(out_dir)
    design = build_design(spec)
    kept = 0
    made_dir = not out_dir.exists()
    try:
        with DirectoryLock(out_dir):
            store = SweepStore.open(out_dir, spec, design, base_identity(spec, extra_overrides), resume=resume)
            done = store.done()
            kept = len(done)
            todo = np.setdiff1d(np.arange(design.size), done, assume_unique=True)
            job = _job(spec, extra_overrides)
            if not len(todo):
                store.finish()
                return SweepOutcome(spec, out_dir, design.size, kept, 0, (), time.perf_counter() - t_start, 0.0,
                                    0, scheduler or "local", 0, damaged_parts=tuple(store.damaged))
            with dask_client(scheduler, workers, connect_timeout_s, stop) as client:
                versions, variant_s, variant_cpu_s = _preflight(client, job, stop)
                n_workers = max(1, len(versions))
                need = need.with_time(len(todo), variant_s, n_workers)
                need.refuse_if_too_long(max_hours)
                if progress:
                    print(f"sweep {spec.name}: {len(todo)} variants to run on {n_workers} worker"
                          f"{'s' if n_workers != 1 else ''}; estimated {need.text()}", file=sys.stderr, flush=True)
                store.begin()
                cs = chunk_size or auto_chunk_size(spec, len(todo), n_workers, variant_cpu_s)
                # fast/auto chunks sized by time: the last ones smaller, so the workers finish together
                taper = n_workers if (n_workers > 1 and not chunk_size and spec.model == "driveline"
                                      and spec.integrator != "rk4") else 0
                t_run = time.perf_counter()
                ran, failed = _submit_and_store(client, store, job, design, todo, cs, spec, kept, progress, stop,
                                                window=IN_FLIGHT_PER_WORKER * n_workers, taper=taper)
                run_wall = time.perf_counter() - t_run
            if not failed:
                store.finish()
    except KeyboardInterrupt:  # stopped while connecting or starting: nothing submitted yet
        raise SweepInterrupted(kept, design.size, out_dir) from None
    finally:
        if made_dir and out_dir.is_dir() and not any(out_dir.iterdir()):
            out_dir.rmdir()  # refused or stopped before the store began: leave nothing behind
    return SweepOutcome(spec, out_dir, design.size, kept, ran, tuple(failed), time.perf_counter() - t_start,
                        run_wall, n_workers, scheduler or "local", cs, versions, tuple(store.damaged), need.as_dict())


@dataclass(frozen=True)
class Resources:
    """What a sweep will take: driver memory and disk (from the design size), and time
    (from one variant timed on a worker, once the cluster is up)."""

    variants: int
    memory_bytes: float
    disk_bytes: float
    memory_available_bytes: float
    disk_free_bytes: float
    time_s: float | None = None
    variant_s: float | None = None
    workers: int | None = None

    def with_time(self, n_todo: int, variant_s: float, workers: int) -> "Resources":
        return Resources(self.variants, self.memory_bytes, self.disk_bytes, self.memory_available_bytes,
                         self.disk_free_bytes, n_todo * variant_s / max(workers, 1), variant_s, workers)

    def text(self) -> str:
        t = "" if self.time_s is None else (f"{_duration(self.time_s)} ({self.variant_s:.3g} s a variant, "
                                             f"timed on a worker), ")
        return f"{t}{_bytes(self.memory_bytes)} of driver memory, {_bytes(self.disk_bytes)} of disk"

    def refuse_if_too_big(self, out_dir: Path) -> None:
        why = []
        if self.memory_bytes > MEMORY_SHARE * self.memory_available_bytes:
            why.append(f"about {_bytes(self.memory_bytes)} of driver memory (this machine has "
                       f"{_bytes(self.memory_available_bytes)} available; at most {MEMORY_SHARE:.0%} of it is taken)")
        if self.disk_bytes > self.disk_free_bytes:
            why.append(f"up to {_bytes(self.disk_bytes)} of disk in {out_dir} ({_bytes(self.disk_free_bytes)} free)")
        if why:
            raise SweepError(f"a design of {self.variants:,} variants needs {' and '.join(why)}: refused before "
                             f"anything was built; lower design.samples (or the grid's points) or split the sweep")

    def refuse_if_too_long(self, max_hours: float) -> None:
        if self.time_s is not None and self.time_s > max_hours * 3600:
            raise SweepError(f"the sweep would take about {_duration(self.time_s)} on {self.workers} worker"
                             f"{'s' if self.workers != 1 else ''} ({self.variant_s:.3g} s a variant, timed on a "
                             f"worker), over --max-hours {max_hours:g}: refused; lower design.samples, add "
                             f"workers, or raise --max-hours")

    def as_dict(self) -> dict:
        return {k: v for k, v in asdict(self).items()}


def estimate_resources(spec: SweepSpec, out_dir: Path) -> Resources:
    """Memory and disk of a sweep of this spec, from its design size alone (nothing built).

    Per variant, in bytes: the design (8 per input and unit-cube coordinate), its table
    for design.parquet, and at the end the rows read back twice (results.parquet and the
    report, each sorted once: a copy) with the report's numeric columns; on disk the
    design, the parts and results.parquet (uncompressed: an upper bound); checked
    against the driver's peak RSS in docs/sweeps.md."""
    import psutil

    n = expected_size(spec)
    d, o = len(spec.parameters), len(spec.outputs)
    n_text = sum(p.is_text for p in spec.parameters)
    row = 8 * (2 + d + o) + 40 + 16 * n_text  # variant, wall_s, inputs, outputs; error, worker and text columns
    design = 16 * d + 8 * (1 + 2 * d)
    report = 2 * row + 8 + 8 * (d + o) + 8 + 60 * n_text + 8 * (1 + 2 * d)
    memory = n * max(design, 2 * row + 16, report)
    disk = n * (8 * (1 + 2 * d) + 2 * row)
    if (out_dir / "sweep.json").exists():  # a resume: the design and the finished parts are written already
        written = sum(f.stat().st_size for f in (out_dir / "rows").glob("part-*")) if (out_dir / "rows").is_dir() \
            else 0
        disk = max(n * row - written, 0) + n * row
    probe = out_dir
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    try:
        free = shutil.disk_usage(probe).free
    except OSError:
        free = math.inf
    return Resources(n, float(memory), float(disk), float(psutil.virtual_memory().available), float(free))


def _bytes(b: float) -> str:
    for unit, size in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if b >= size:
            return f"{b / size:.3g} {unit}"
    return f"{b:.0f} B"


def _duration(s: float) -> str:
    for unit, size in (("days", 86400), ("h", 3600), ("min", 60)):
        if s >= 2 * size:
            return f"{s / size:.3g} {unit}"
    return f"{s:.3g} s"


def auto_chunk_size(spec: SweepSpec, n_todo: int, n_workers: int, variant_s: float | None = None) -> int:
    """Variants per task: about four tasks per worker (a dead worker costs little, the
    load balances), at most CHUNK_CAP. An RK4 driveline sweep takes whole lock-step blocks
    (sim_core.vector.NV variants in one compiled call) once there are enough variants
    to give every worker one; a fast or auto one about TASK_S of work a task (from
    ``variant_s``, the CPU seconds of a variant timed on a worker: on a loaded worker its
    wall time gave tasks of 7-13 variants instead of ~30): a 5 s snap-start takes ~15 ms
    with fast, and tasks of 8 left the driver's per-task work (Dask, one Parquet part each)
    on a par with the simulation."""
    quarter = math.ceil(n_todo / (4 * n_workers))
    cs = max(1, min(CHUNK_CAP.get(spec.model, 8), quarter))
    if spec.model == "driveline" and spec.integrator == "rk4":
        from ..vector import NV

        cs = NV if n_todo >= NV * n_workers else max(1, math.ceil(n_todo / n_workers))
    elif spec.model == "driveline" and variant_s and variant_s > 0:
        cs = max(1, min(quarter, FAST_CHUNK_CAP, round(TASK_S / variant_s)))
    return cs


def chunk_bounds(n: int, cs: int, taper: int = 0) -> Iterator[tuple[int, int]]:
    """(start, stop) of each chunk of ``n`` variants: ``cs`` each; with ``taper`` (the number
    of workers) the chunks near the end shrink to what is left / (2 x taper), down to a
    quarter of ``cs``: with whole chunks to the end one worker sat idle while the other ran
    the last one (measured: 0.2 s of an 8.6 s, 640-variant sweep on 2 workers)."""
    start = 0
    while start < n:
        size = cs if not taper else min(cs, max(math.ceil((n - start) / (2 * taper)), math.ceil(cs / 4)))
        yield start, min(start + size, n)
        start += size


def _job(spec: SweepSpec, extra_overrides: dict | None) -> Job:
    if spec.model != "driveline":
        return Job(spec.model, spec.outputs, spec.integrator)
    return Job(spec.model, spec.outputs, spec.integrator, spec.base_params(extra_overrides), spec.load_scenario())


def _submit_and_store(client, store: SweepStore, job: Job, design: Design, todo: np.ndarray, cs: int,
                      spec: SweepSpec, done_before: int, progress: bool, stop: StopRequest,
                      window: int, taper: int = 0) -> tuple[int, list[str]]:
    """Chunks of ``todo`` made and submitted as the cluster takes them (at most ``window``
    in flight), each finished one written to the store; ``taper``: see :func:`chunk_bounds`."""
    from distributed import wait

    from ..progress import progress_bar

    token = uuid.uuid4().hex[:8]
    attempts: dict[int, int] = {}
    size = design.size
    slices = chunk_bounds(len(todo), cs, taper)

    def submit(c: Chunk):
        first = c.variants[0][0]
        attempts[first] = attempts.get(first, 0) + 1
        return client.submit(evaluate_chunk, c, key=f"sweep-{spec.name}-{token}-{first}-{attempts[first]}",
                             retries=2, pure=False)

    futures: dict = {}
    pending: set = set()

    def top_up() -> None:
        while len(pending) < window:
            bounds = next(slices, None)
            if bounds is None:
                return
            chunk = Chunk(job, tuple((int(i), design.row(int(i))) for i in todo[bounds[0]:bounds[1]]))
            fut = submit(chunk)
            futures[fut] = chunk
            pending.add(fut)

    ran, failed = 0, []
    bar = progress_bar(size, f"sweep {spec.name}", "variant", initial=done_before, enabled=progress, leave=True)
    no_worker_since: float | None = None
    try:
        top_up()
        while pending:
            if stop.is_set():
                raise KeyboardInterrupt
            try:
                done, pending = wait(pending, timeout=0.5, return_when="FIRST_COMPLETED")
            except TimeoutError:
                done = set()
            for fut in done:
                chunk = futures.pop(fut)
                first, last = chunk.variants[0][0], chunk.variants[-1][0]
                if fut.status == "finished":
                    rows = fut.result()
                    try:
                        store.write_rows(rows)
                    except OSError as exc:  # a full disk: what is written stays whole, nothing else
                        raise SweepError(f"cannot write rows to {store.rows_dir}: {exc.strerror or exc}; "
                                         f"{done_before + ran} of {size} rows kept; free some space, then "
                                         f"--resume continues the sweep") from None
                    ran += len(rows)
                    bar.update(len(rows))
                elif fut.status in ("lost", "cancelled") and attempts[first] < MAX_SUBMISSIONS:
                    # its result sat on a worker that died before the driver fetched it: run it again
                    again = submit(chunk)
                    futures[again] = chunk
                    pending.add(again)
                else:
                    exc = fut.exception() if fut.status == "error" else None
                    failed.append(f"variants {first}..{last}: {fut.status}: {type(exc).__name__}: {str(exc)[:200]}")
                fut.release()
            top_up()
            if not done and pending:
                if not client.scheduler_info().get("workers"):
                    no_worker_since = no_worker_since or time.monotonic()
                    if time.monotonic() - no_worker_since > NO_WORKER_TIMEOUT_S:
                        raise SweepError(f"no worker left on the cluster for {NO_WORKER_TIMEOUT_S:.0f} s; "
                                         f"{done_before + ran} of {size} rows kept in {store.root}; "
                                         f"--resume continues the sweep")
                else:
                    no_worker_since = None
    except KeyboardInterrupt:
        client.cancel(list(pending))
        raise SweepInterrupted(done_before + ran, size, store.root) from None
    except SweepError:
        client.cancel(list(pending))
        raise
    finally:
        bar.close()
    return ran, failed


def _preflight(client, job: Job, stop: StopRequest) -> tuple[dict[str, str], float, float]:
    """Every worker can import sim_core, runs the driver's code (the same sources) and has
    its compiled kernel loaded; (worker versions, seconds a variant takes on the slowest,
    CPU seconds it takes on the slowest).
    One task per worker, waited for in short steps (a first compile takes minutes: Ctrl-C
    must still end it)."""
    from distributed import wait

    mine = sources_sha256()
    futures = {w: client.submit(warm_up, job, workers=[w], allow_other_workers=False, pure=False,
                                key=f"sweep-warm-up-{uuid.uuid4().hex[:8]}")
               for w in client.scheduler_info()["workers"]}
    pending = set(futures.values())
    while pending:
        if stop.is_set():
            client.cancel(list(futures.values()))
            raise KeyboardInterrupt
        try:
            _, pending = wait(pending, timeout=POLL_S)
        except TimeoutError:
            pass
    reports = {}
    for w, fut in futures.items():
        if fut.status != "finished":
            exc = fut.exception() if fut.status == "error" else fut.status
            raise SweepError(f"a worker cannot run the sweep ({type(exc).__name__}: {exc}); install ros-driveline "
                             f"in every worker's environment")
        reports[w] = fut.result()
        if reports[w]["code"] != mine:
            raise SweepError(f"worker {w} runs other sim_core sources than this driver (sha256 "
                             f"{reports[w]['code'][:12]} vs {mine[:12]}; version {reports[w]['version']}): its "
                             f"rows would not match; install the same ros-driveline on every worker")
    versions = {str(k): str(r["version"]) for k, r in reports.items()}
    return (versions, max(r["variant_s"] for r in reports.values()),
            max(r["variant_cpu_s"] for r in reports.values()))


@contextlib.contextmanager
def dask_client(scheduler: str | None, workers: int | None, timeout_s: float = 30.0,
                stop: StopRequest | None = None) -> Iterator[Any]:
    """A Dask client: on the cluster at ``scheduler``, or on an embedded LocalCluster
    (one single-threaded worker process per core, everything on 127.0.0.1). Reaching the
    scheduler and its first worker takes at most ``timeout_s`` and ends when ``stop`` is
    set (KeyboardInterrupt)."""
    from distributed import Client

    stop = stop or StopRequest()
    quiet = [logging.getLogger(n) for n in ("distributed", "tornado", "bokeh")]
    levels = [lg.level for lg in quiet]
    for lg in quiet:
        lg.setLevel(logging.ERROR)  # the cluster's own shutdown chatter is not the user's business
    cluster = None
    try:
        if scheduler:
            connection_args = _probe_scheduler(scheduler, timeout_s, stop)
            try:
                client = Client(scheduler, timeout=timeout_s, **connection_args)
            except (OSError, TimeoutError, ValueError) as exc:
                raise SweepError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
            try:
                _wait_for_a_worker(client, scheduler, timeout_s, stop)
            except BaseException:
                client.close()
                raise
        else:
            cluster = local_cluster(workers or os.cpu_count() or 1)
            client = Client(cluster)
        try:
            if stop.is_set():
                raise KeyboardInterrupt
            yield client
        finally:
            # an interrupted cluster's shutdown can log a traceback from Dask's own callbacks
            # (distributed.utils cancel racing the close): not the user's business either
            for lg in quiet:
                lg.setLevel(logging.CRITICAL)
            if cluster is not None:  # the embedded workers write to this process's stderr
                _quiet_workers(client)
            client.close()
            if cluster is not None:
                cluster.close()
    finally:
        for lg, lv in zip(quiet, levels):
            lg.setLevel(lv)


QUIET_LOGGERS = ("distributed", "tornado", "asyncio")


def quiet_logging() -> None:
    """This process's Dask, tornado and asyncio loggers (and their handlers) to CRITICAL."""
    names = [n for n in logging.root.manager.loggerDict if n.partition(".")[0] in QUIET_LOGGERS]
    for name in set(QUIET_LOGGERS) | set(names):
        lg = logging.getLogger(name)
        lg.setLevel(logging.CRITICAL)
        for h in lg.handlers:
            h.setLevel(logging.CRITICAL)


def _quiet_workers(client, timeout_s: float = 5.0) -> None:
    """Before the embedded cluster closes, its workers' loggers to CRITICAL: a worker whose close
    lags the scheduler's (a loaded machine) logged "Failed to communicate with scheduler during
    heartbeat" with a traceback onto the user's terminal after an interrupted sweep. Only then:
    a worker's error during the sweep is still shown. A worker gone or stuck does not hold the
    shutdown up beyond ``timeout_s``."""
    try:
        client.run(quiet_logging, on_error="ignore", callback_timeout=timeout_s)
    except Exception:  # noqa: BLE001 - closing anyway: what is left to say is not the user's business
        pass


def local_cluster(n_workers: int, scheduler_port: int = 0, dashboard_address: str = "127.0.0.1:0"):
    """The embedded LocalCluster (bench/bench_sweep.py starts the same): ``n_workers``
    single-threaded worker processes, every listening socket on 127.0.0.1 (the dashboards'
    HTTP servers too: with dashboard_address=None the scheduler's would still take
    127.0.0.1:8787). The workers' statistical profiler is off: it sampled the running chunk's
    stack 100 times a second for a dashboard nobody is shown (its address is not printed),
    1.5-2 % of a worker's CPU (docs/sweeps.md)."""
    import dask
    from distributed import LocalCluster

    with dask.config.set({"distributed.worker.profile.enabled": False}):  # the nannies pass it on
        return LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                            scheduler_port=scheduler_port, dashboard_address=dashboard_address,
                            worker_dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR)


def _probe_scheduler(address: str, timeout_s: float, stop: StopRequest) -> dict:
    """Open and close one connection to the scheduler, handshake included, within
    ``timeout_s`` and watching ``stop``: distributed's own connect waits for the peer's
    handshake without a time limit, so a port held by anything else (an HTTP server, say)
    hung the sweep, deaf to --timeout, SIGINT and SIGTERM. Returns the client's TLS
    arguments (``security=``) for tls:// addresses."""
    import asyncio

    from distributed.comm import connect
    from distributed.security import Security

    kwargs: dict = {}
    conn_args: dict = {}
    if address.startswith("tls://"):
        security = Security()  # distributed.comm.tls.* of the Dask configuration
        conn_args = security.get_connection_args("client")
        if conn_args.get("ssl_context") is None:
            raise SweepError(f"{address}: a tls:// scheduler needs the client's TLS settings in the Dask "
                             f"configuration (distributed.comm.tls.ca-file, .client.cert and .client.key, e.g. "
                             f"DASK_DISTRIBUTED__COMM__TLS__CA_FILE=...): none are set")
        kwargs = {"security": security}

    async def probe() -> None:
        comm = await connect(address, timeout=timeout_s, **conn_args)
        await comm.close()

    async def watched() -> str | None:
        task = asyncio.ensure_future(probe())
        deadline = time.monotonic() + timeout_s
        try:
            while not task.done():
                if stop.is_set():
                    return "stop"
                if time.monotonic() > deadline:
                    return "timeout"
                await asyncio.wait({task}, timeout=POLL_S)
            task.result()
            return None
        finally:
            task.cancel()

    try:
        outcome = asyncio.run(watched())
    except (OSError, TimeoutError, ValueError, TypeError) as exc:
        raise SweepError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
    except Exception as exc:  # noqa: BLE001 - CommClosedError and kin: not a Dask scheduler
        raise SweepError(f"cannot reach the Dask scheduler at {address}: {type(exc).__name__}: {exc}") from None
    if outcome == "stop":
        raise KeyboardInterrupt
    if outcome == "timeout":
        raise SweepError(f"no Dask scheduler answered at {address} within {timeout_s:g} s (--timeout): the "
                         f"connection opened but the Dask handshake never came; is it a Dask scheduler?")
    return kwargs


def _wait_for_a_worker(client, scheduler: str, timeout_s: float, stop: StopRequest) -> None:
    deadline = time.monotonic() + timeout_s
    while True:
        if stop.is_set():
            raise KeyboardInterrupt
        try:
            client.wait_for_workers(1, timeout=min(POLL_S * 5, max(deadline - time.monotonic(), 0.01)))
            return
        except TimeoutError:
            if time.monotonic() >= deadline:
                raise SweepError(f"no worker joined the scheduler at {scheduler} within {timeout_s:g} s") from None
