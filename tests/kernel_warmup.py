"""Compile the reference vehicle's kernels into the kernel cache once, for a whole-suite run.

Nearly every test file runs the reference vehicle, and so do the processes the tests start
(ROS nodes, Dask workers, the CLI): on an empty cache each of them compiled the same kernel
again, side by side (the fast kernel alone is ~30 s of CPU, twice in a run on two workers).
tests/conftest.py starts these (PLAN) at the start of a whole-suite run; each holds an
exclusive lock on a file per kind of kernel until that kind is compiled, and the tests wait
for the locks before their first test (shared locks), so the kernels compile once and load
from the cache everywhere else. Nothing depends on it but time: a test that gets to a kernel
first compiles it itself, as without it.

    python -m tests.kernel_warmup FOLDER KIND[,KIND...]   (locks FOLDER/KIND.lock; KIND in KINDS)
"""
from __future__ import annotations

import fcntl
import sys
import time


def _rk4() -> None:
    from sim_core import load_scenario, simulate

    simulate(load_scenario("snap_start").replace(duration_s=0.002))


def _fast() -> None:
    from sim_core import load_scenario, simulate

    simulate(load_scenario("snap_start").replace(duration_s=0.02), integrator="fast")


def _block() -> None:
    from sim_core import load_scenario
    from sim_core.vector import simulate_many

    sc = load_scenario("snap_start").replace(duration_s=0.002)
    simulate_many([sc, sc], [None, None])


KINDS = {"rk4": _rk4, "fast": _fast, "block": _block}
# two processes: the fast kernel after RK4 in one (RK4 first: every test needs it), the
# lock-step block in the other once RK4 is done (the laws they share compile once)
PLAN = (("rk4", "fast"), ("block",))


def main(argv: list[str]) -> int:
    folder, kinds = argv[0], argv[1].split(",")
    locks = {}
    for kind in kinds:
        locks[kind] = open(f"{folder}/{kind}.lock", "w")
        fcntl.flock(locks[kind], fcntl.LOCK_EX)
    print("locked", flush=True)  # the parent goes on only once the locks are held
    if "rk4" not in kinds:
        with open(f"{folder}/rk4.lock") as rk4:
            fcntl.flock(rk4, fcntl.LOCK_SH)
    for kind in kinds:
        t0 = time.monotonic()
        KINDS[kind]()
        locks.pop(kind).close()  # done: the tests waiting for this one go on
        print(f"{kind}: {time.monotonic() - t0:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
