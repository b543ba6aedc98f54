"""Time `driveline validate` on a large DAQ file: 1 MHz for 10 s (10 million rows).

    .venv/bin/python bench/bench_validate.py [--rate-hz 1e6] [--seconds 10] [--keep FILE]

The "measurement" is the nominal snap-start (LH/RH hub torque) delayed by 20 ms, with
noise, sampled at --rate-hz; the script writes it as CSV, then runs the command line
exactly as a user would and reports the wall time and the alignment it found.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rate-hz", type=float, default=1e6)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--keep", metavar="FILE", help="write the CSV here and keep it")
    args = ap.parse_args()
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from sim_core import load_scenario, simulate

    h = simulate(load_scenario("snap_start"))
    n = int(args.rate_hz * args.seconds)
    t = np.arange(n) / args.rate_hz
    rng = np.random.default_rng(1)
    cols = [t]
    for side in ("lh", "rh"):
        cols.append(np.interp(t - 0.020, h.t, h.torque(f"driveshaft_{side}")) + rng.normal(0, 5.0, n))
    path = Path(args.keep) if args.keep else Path(tempfile.mkdtemp()) / "daq.csv"
    t0 = time.perf_counter()
    np.savetxt(path, np.column_stack(cols), delimiter=",", fmt=["%.7f", "%.3f", "%.3f"],
               header="time_s,lh_nm,rh_nm", comments="")
    write_s = time.perf_counter() - t0
    size = path.stat().st_size
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "sim_core.cli", "validate", str(path), "--json"],
                       capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        print(r.stderr, file=sys.stderr)
        return 1
    out = json.loads(r.stdout)
    print(f"{n} rows ({size / 1e6:.0f} MB CSV, written in {write_s:.1f} s): driveline validate took {wall:.1f} s "
          f"wall; alignment shift LH {out['lh']['alignment_shift_s'] * 1e3:+.2f} ms (true +20 ms), "
          f"RMS LH {out['lh']['rms_error_nm']:.2f} N m (noise 5 N m)")
    if not args.keep:
        path.unlink()
    return 0


if __name__ == "__main__":
    sys.exit(main())
