"""A sweep chunk on a Dask worker reuses the memory of its variants' series buffers.

A Dask nanny starts its worker with MALLOC_TRIM_THRESHOLD_=65536, which also pins glibc's mmap
threshold at 128 KiB: every variant's series buffer was a fresh mmap, its pages faulted in one by
one (586 a variant for a 5 s snap-start: 20 % more CPU than the same chunk in a plain process).
Counted, not timed: minor page faults of the worker's compute thread per variant."""
from __future__ import annotations

import sys

import pytest

from sim_core import load_params, load_scenario

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's allocator, Linux page faults")

OUTPUTS = ("peak_torque_nm.driveshaft_lh", "clutch_slip_energy_j", "durability.driveshaft_lh.det_range_nm")


def _faults_on_the_worker(chunk) -> dict:
    """Run in the worker's task thread, as the sweep's chunks are."""
    import mmap
    import resource

    import numpy as np

    from sim_core.sweep.evaluate import evaluate_chunk

    def faults() -> int:
        return resource.getrusage(resource.RUSAGE_THREAD).ru_minflt

    for _ in range(2):  # kernels loaded, the allocator's heap grown to a chunk's needs (measured: the
        evaluate_chunk(chunk)  # second chunk still took 45 faults a variant, the third and on < 1)
    f0 = faults()
    rows = evaluate_chunk(chunk)
    per_variant = (faults() - f0) / len(chunk.variants)
    # the counter counts: 1 MiB of fresh anonymous pages, touched
    f0 = faults()
    with mmap.mmap(-1, 1 << 20) as m:
        np.frombuffer(m, dtype=np.uint8)[::4096] = 1
    fresh = faults() - f0
    return {"per_variant": per_variant, "fresh_mib": fresh, "errors": [r["error"] for r in rows]}


def test_a_worker_reuses_its_variants_buffers_instead_of_faulting_fresh_pages():
    from sim_core.sweep.evaluate import Chunk, Job
    from sim_core.sweep.run import dask_client

    scenario = load_scenario("snap_start").replace(duration_s=2.0)  # a ~1 MB series buffer a variant
    job = Job("driveline", OUTPUTS, "fast", load_params(), scenario)
    chunk = Chunk(job, tuple((i, {"clutch.mu_kinetic": 0.25 + 0.01 * i}) for i in range(4)))
    with dask_client(None, 1) as client:
        r = client.submit(_faults_on_the_worker, chunk, pure=False).result()
        # and the embedded worker's statistical profiler (a stack sample every 10 ms) is off
        import dask

        assert set(client.run(lambda: dask.config.get("distributed.worker.profile.enabled")).values()) == {False}
    assert r["errors"] == [None] * 4
    assert r["fresh_mib"] >= 200, r  # 256 pages: the count sees fresh memory
    # a fresh series buffer would be ~240 pages a variant; reused: a handful
    assert r["per_variant"] < 25, r
