"""``integrator: auto``: the fast integrator where its accuracy gate holds, RK4 where not.

The fast integrator (sim_core/implicit.py) is held to 10 us RK4 by its accuracy gate
(tests/sim/test_fast_integrator.py, docs/performance.md: peak LH/RH half-shaft torque
within 0.5 %, lock-up within 2 ms, equal re-slip counts) on the built-in scenarios and
every study variant. Where the gate holds is decided in two steps:

* **per sweep, by the outputs asked for.** :data:`FAST_OUTPUTS` are the outputs that
  agreed with RK4 within the gate's tolerances (0.5 % for torques, energies, ranges and
  frequencies; 2.1 ms for times) over the gate's 13 cases and the hostile cases without
  re-slips (tests/sweep/test_auto.py re-checks a subset). The clutch damper, the gear mesh
  and the clutch's own peak are outside the fast scheme's error control, and rainflow
  cycle *counts* depend on the record interval (0.5 ms against 0.1 ms): a sweep that asks
  for any of those runs RK4 throughout (:func:`outside_gate` names them).
* **per variant, by the fast run itself** (:func:`fast_rejects`): a run where fast gives
  up (its error control collapses: sustained stick-slip, an absurd element) or where the
  clutch re-slips after locking up is run again with RK4. With re-slips the gate does not
  hold: measured, the re-slip count differs by one, the lock-up time by up to 0.1 s and
  the slip energy by up to 1.6 % (capacity law, clamp 8-20 kN). A parameter set with
  tyre-road slip (which fast has no model of) runs RK4.

Not caught (docs/performance.md): a damper stop of 1e8 N m/rad, where fast misses a
re-slip that RK4 finds, shows no sign of it in the fast run.
"""
from __future__ import annotations

from typing import Iterable

from ..durability import DURABILITY_ELEMENTS
from ..history import FFT_WINDOW_S, PEAK_ROWS, fft_window

# elements whose peaks the fast run gives within the gate (the clutch damper, the gear mesh
# and the clutch itself not: 6 %, 2.7 % and 1.3 % off RK4 in the gate's cases)
_FAST_PEAK_ELEMENTS = tuple(e for e in PEAK_ROWS if e not in ("clutch_damper", "gear_mesh", "clutch"))
# durability ranges within the gate (output_shaft's DET: 1.1 % off; every element's cycle
# count: up to 130 % off, the small ripples a 0.5 ms record resolves differently)
_FAST_RANGE_ELEMENTS = tuple(e for e in DURABILITY_ELEMENTS if e in _FAST_PEAK_ELEMENTS)

FAST_OUTPUTS = frozenset(
    [f"peak_torque_nm.{e}" for e in _FAST_PEAK_ELEMENTS] + [f"peak_time_s.{e}" for e in _FAST_PEAK_ELEMENTS]
    + ["wheel_speed_final_rad_s.lh", "wheel_speed_final_rad_s.rh", "engine_speed_final_rpm", "clutch_lockup_time_s",
       "clutch_breakaways_after_lockup", "clutch_slip_energy_j"]
    + [f"{k}.{s}" for k in ("ring_frequency_hz", "fft_peak_hz") for s in ("driveshaft_lh", "driveshaft_rh")]
    + [f"durability.{e}.det_range_nm" for e in _FAST_RANGE_ELEMENTS if e != "output_shaft"]
    + [f"durability.{e}.max_range_nm" for e in _FAST_RANGE_ELEMENTS])


def outside_gate(outputs: Iterable[str]) -> list[str]:
    """The outputs the fast integrator is not held to RK4 on (an auto sweep asking for one
    runs RK4 for every variant)."""
    return [o for o in outputs if o not in FAST_OUTPUTS]


def fast_rejects(h, outputs: Iterable[str] = ()) -> str | None:
    """Why a finished fast run's result is outside the gate (then RK4 runs the variant), or
    None: the clutch re-slipped after locking up (stick-slip); or an ``fft_peak_hz`` output's
    window (FFT_WINDOW_S after the peak) runs past the end of the run: the gate held it on
    whole windows only, and on a cut one fast's 0.5 ms record and RK4's give different
    readings (a user test: 1.4 % apart at 1.2 s, 60 % at 0.15 s)."""
    if h.breakaways > 0:
        return f"stick-slip: fast saw {h.breakaways} re-slip{'s' if h.breakaways != 1 else ''} after lock-up"
    for o in outputs:
        head, _, element = o.partition(".")
        if head == "fft_peak_hz" and h.t.size and fft_window(h.t, h.torque(element))[1] > float(h.t[-1]):
            return f"{o}: its {FFT_WINDOW_S:g} s window after the peak runs past the end of the run"
    return None
