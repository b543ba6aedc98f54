"""Runs the fast integrator's generated kernel as plain Python (``NUMBA_DISABLE_JIT=1``) and
prints each run's figures as JSON: the same generated source that numba compiles, without
the minutes a new topology's first compile takes. Used by tests/sim/test_fast_breakaway.py.

    NUMBA_DISABLE_JIT=1 python tests/sim/fast_python_mode.py impact_reverse:capacity ...
"""
from __future__ import annotations

import json
import os
import sys
import types
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))


def main(cases: list[str]) -> int:
    if os.environ.get("NUMBA_DISABLE_JIT") != "1":
        print("fast_python_mode.py: set NUMBA_DISABLE_JIT=1 (it runs the kernel as Python)", file=sys.stderr)
        return 2
    from sim_core import laws

    # with the JIT off numba's decorators return the plain function, which has no .py_func;
    # the generated module inlines the coupling laws through it
    for name in dir(laws):
        f = getattr(laws, name)
        if isinstance(f, types.FunctionType) and not hasattr(f, "py_func"):
            f.py_func = f
    from sim_core import load_params, load_scenario
    from sim_core.batch import drive, simulator_for

    out = {}
    for case in cases:
        scenario, law = case.split(":")
        sc = load_scenario(scenario)
        sim = simulator_for(sc, load_params().replace({"clutch.slip_torque_law": law}), integrator="fast")
        k = sim._k
        events = []  # (time, 1 lock-up / 0 breakaway) at every sub-step that changes the clutch's state
        book, was = k.bookkeeping, [None]

        def bookkeeping(z, peaks, elem_t, aux, t, book=book, was=was, events=events, k=k):
            stuck = int(aux[k.A_STUCK] > 0.5)
            if was[0] is not None and stuck != was[0]:
                events.append((float(t), stuck))
            was[0] = stuck
            return book(z, peaks, elem_t, aux, t)

        k.bookkeeping = bookkeeping  # a module global the (uncompiled) drivers look up at each call
        try:
            drive(sim, sc.inputs(), sc.duration_s, output=False)
        finally:
            k.bookkeeping = book
        h = sim.history()
        out[case] = {"peaks_nm": {e: h.peak(e).torque_nm for e in ("driveshaft_lh", "driveshaft_rh")},
                     "lockup_time_s": h.lockup_time_s, "breakaways": h.breakaways, "events": events,
                     "energy_residual": h.energy_balance()["relative_residual"]}
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
