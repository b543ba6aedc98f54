"""Re-derive the fitted (FIT) values of the measured test car.

    .venv/bin/python tools/calibrate_measured_car.py [--params FILE]

Prints the values to write into sim_core/data/measured_car.yaml; it does not edit the
file. The study publishes figures, not traces, of its test car: peak driveshaft torque
1885 N m LH and 1911 N m RH, and an oscillation of ~9 Hz after the peak. This fits three
parameters to those four figures with the least squares of `driveline calibrate`
(sim_core.calibration, the figures read off the simulation as off a 1 kHz transducer
record), starting from the file's own values:
  tyre_road.road_mu                     the grip, which caps the LH peak (the lighter corner slips first)
  right.halfshaft_stiffness_nm_per_rad  the LH/RH split
  damping.tyre_ratio                    the peak level of the lightly damped ~9 Hz ringing
The 9 Hz itself is not fitted: it follows from the real clutch-plate and input-shaft
inertias (MEAS values); docs/calibration.md has the reasoning.
"""
from __future__ import annotations

import argparse
import sys

from sim_core import load_params, load_scenario
from sim_core.calibration import FitError, TargetObjective, fit, parse_fit_keys, table_text

TARGETS = dict(peak_lh_nm=1885.0, peak_rh_nm=1911.0, frequency_hz=9.0)
KEYS = ("tyre_road.road_mu", "right.halfshaft_stiffness_nm_per_rad", "damping.tyre_ratio")
BOUNDS = ("tyre_road.road_mu=0.8:2.5", "right.halfshaft_stiffness_nm_per_rad=5000:9000",  # spec: LH the stiffer (or equal)
          "damping.tyre_ratio=0.0:0.2")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", default="measured_car", help="start values (default: the built-in measured car)")
    args = ap.parse_args()
    base = load_params(args.params)
    try:
        keys = parse_fit_keys(base, KEYS, BOUNDS)
        res = fit(base, keys, TargetObjective(**TARGETS, duration_s=0.7), load_scenario("snap_start"),
                  progress=lambda line: print(line, file=sys.stderr))
    except FitError as exc:
        raise SystemExit(f"calibrate_measured_car: {exc}") from None
    print(table_text(res))
    print("\nvalues for sim_core/data/measured_car.yaml:")
    for v in res.values:
        print(f"  {v.key}: {v.value:.4g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
