"""Re-derive the calibrated (CAL) values of the reference vehicle.

    .venv/bin/python tools/calibrate_reference.py [--params FILE]

Prints the values to write into sim_core/data/reference_vehicle.yaml; it does not edit the
file. Two nested solves, as docs/calibration.md describes:
  inner: gearbox.input_shaft_inertia_kg_m2 (J3) by root-finding on the eigenproblem so the
         3rd natural frequency of the free system from J2 is 5.24 Hz;
  outer: clutch.max_clamp_load_n and right.halfshaft_stiffness_nm_per_rad by a secant
         (Broyden) iteration so the nominal snap-start peaks are 2047 / 1903 N m.
"""
from __future__ import annotations

import argparse

import numpy as np
from scipy.optimize import brentq

from sim_core import load_params, load_scenario, modes, simulate

TARGET_F3_HZ = 5.24
TARGET_PEAKS_NM = np.array([2047.0, 1903.0])
J3_KEY = "gearbox.input_shaft_inertia_kg_m2"
CLAMP_KEY = "clutch.max_clamp_load_n"
RH_KEY = "right.halfshaft_stiffness_nm_per_rad"


def with_j3(m):
    """The parameter set with J3 solved for the 3rd mode at 5.24 Hz."""
    def f3(j3):
        return modes(m.replace({J3_KEY: j3})).natural_frequencies_hz[2] - TARGET_F3_HZ
    return m.replace({J3_KEY: brentq(f3, 1e-3, 1.0, xtol=1e-9)})


def peaks(m, clamp_n, k_rh):
    m = with_j3(m.replace({CLAMP_KEY: clamp_n, RH_KEY: k_rh}))
    sc = load_scenario("snap_start").replace(duration_s=0.8, record_interval_s=1e-3)
    h = simulate(sc, m)
    return m, np.array([h.peak("driveshaft_lh").torque_nm, h.peak("driveshaft_rh").torque_nm])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", default=None, help="parameter file (default: the reference vehicle)")
    ap.add_argument("--tol-nm", type=float, default=0.5)
    args = ap.parse_args()
    base = load_params(args.params)
    x = np.array([base.clutch.max_clamp_load_n, base.right.halfshaft_stiffness_nm_per_rad])
    m, y = peaks(base, *x)
    # initial Jacobian by finite differences, then Broyden updates
    J = np.empty((2, 2))
    for i, dx in enumerate((50.0, 100.0)):
        xp = x.copy()
        xp[i] += dx
        J[:, i] = (peaks(base, *xp)[1] - y) / dx
    for it in range(20):
        r = y - TARGET_PEAKS_NM
        print(f"iter {it}: clamp {x[0]:.1f} N, k_RH {x[1]:.1f} N m/rad, J3 {m.gearbox.input_shaft_inertia_kg_m2:.5f}"
              f" -> LH {y[0]:.1f}, RH {y[1]:.1f} N m")
        if np.all(np.abs(r) < args.tol_nm):
            break
        step = -np.linalg.solve(J, r)
        x_new = x + step
        m, y_new = peaks(base, *x_new)
        J += np.outer((y_new - y) - J @ step, step) / (step @ step)
        x, y = x_new, y_new
    else:
        raise SystemExit("calibration did not converge in 20 iterations")
    print("\nvalues for sim_core/data/reference_vehicle.yaml:")
    print(f"  {J3_KEY}: {m.gearbox.input_shaft_inertia_kg_m2:.5f}")
    print(f"  {CLAMP_KEY}: {x[0]:.0f}")
    print(f"  {RH_KEY}: {x[1]:.0f}")


if __name__ == "__main__":
    main()
