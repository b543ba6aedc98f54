"""Real-time loop of the standalone CAN simulator (``driveline can-sim``).

Pacing as in the ROS node (the same ``ros_driveline.pacing.Deadlines``, which imports
nothing of ROS): every tick (default 1 ms) the simulator is advanced to
exactly the elapsed monotonic time since start (many 10 us steps in sim_core's
compiled kernel per call), so simulated time never drifts from the clock; a late tick
is caught up in the next call and counted as an overrun, never dropped: the catch-up
runs in tick-sized chunks and sends the frames that fell due meanwhile (up to
max_catchup_s, default 0.25 s; longer stalls skip them, counted as tx_late). Inputs
received during a tick take effect at its end (the simulator is advanced first).
"""
from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass, field
from typing import IO, Callable

from ros_driveline.pacing import Deadlines
from sim_core.stoprequest import StopRequest

from .bridge import CanBridge


@dataclass
class RunStats:
    start_monotonic: float = 0.0
    ticks: int = 0
    overruns: int = 0
    max_tick_late_s: float = 0.0
    divergences: int = 0
    catchup_ticks: int = 0
    applied_inputs: list[tuple[float, float, float]] = field(default_factory=list)  # (sim t, pedal, throttle)


class RealTimeSim:
    def __init__(self, bridge: CanBridge, params=None, *, launch_speed_rpm: float = 2400.0,
                 engine_speed_rpm: float = 800.0, tick_s: float = 0.001, status_interval_s: float = 1.0,
                 status_out: IO[str] | None = sys.stderr, record_interval_s: float | None = None,
                 max_catchup_s: float = 0.25,
                 clock: Callable[[], float] = time.monotonic) -> None:
        from sim_core import InitialCondition, Simulator

        if not (tick_s > 0 and math.isfinite(tick_s)):
            raise ValueError("tick_s must be > 0")
        self.bridge = bridge
        self.params = params if params is not None else bridge.params
        self.initial = InitialCondition(engine_speed_rpm=engine_speed_rpm)
        self.sim = Simulator(self.params, self.initial,
                             governor_speed_rpm=launch_speed_rpm if launch_speed_rpm and launch_speed_rpm > 0 else None,
                             record_interval_s=record_interval_s)
        self.tick_s = float(tick_s)
        self.max_catchup_s = float(max_catchup_s)
        self.status_interval_s = status_interval_s
        self.status_out = status_out
        self.clock = clock
        self.stats = RunStats()
        self.stop_request = StopRequest()  # set from a signal handler: no lock (sim_core.stoprequest)
        self.last_output = None
        self._t_base = 0.0  # sim time = clock - start - offsets after a restart

    def stop(self) -> None:
        self.stop_request.set()

    def run(self, duration_s: float | None = None) -> RunStats:
        from sim_core import SimulationDiverged

        sim, bridge, st = self.sim, self.bridge, self.stats
        out = sim.output()
        t0 = self.clock()
        st.start_monotonic = t0
        pace = Deadlines(self.tick_s, clock=self.clock, sleep=self.stop_request.wait, rephase=True)
        pace.next_s = t0  # the first tick at once
        next_status = t0 + self.status_interval_s if self.status_interval_s else math.inf
        last_status_t, last_tx, last_rx = t0, 0, 0
        while not self.stop_request.is_set():
            pace.wait()
            if self.stop_request.is_set():
                break
            now = self.clock()
            t = now - t0
            if duration_s is not None and t >= duration_s:
                break
            bridge.poll()
            try:
                # after a late tick, catch up in tick-sized chunks so every frame that
                # fell due meanwhile still goes out (late, with its own sample) - up to
                # max_catchup_s; beyond that the frames in between are skipped (tx_late)
                behind = t - self._t_base - sim.time_s
                if 1.5 * self.tick_s < behind <= self.max_catchup_s:
                    st.catchup_ticks += 1
                    while t - self._t_base - sim.time_s > 1.5 * self.tick_s:
                        t_chunk = sim.time_s + self.tick_s
                        bridge.publish(sim.advance_to(t_chunk), t_chunk + self._t_base)
                out = sim.advance_to(t - self._t_base)
            except SimulationDiverged:
                st.divergences += 1
                sim.reset()
                self._t_base = t
                bridge.diverged = True
                out = sim.output()
            pedal, thr = bridge.latest_inputs
            if pedal is not None and thr is not None and (pedal, thr) != sim.inputs:
                sim.set_inputs(clutch_pedal=pedal, throttle=thr)
                st.applied_inputs.append((sim.time_s + self._t_base, pedal, thr))
            bridge.publish(out, t)
            self.last_output = out
            st.ticks += 1
            if now >= next_status:
                dt = now - last_status_t
                s = bridge.status()
                self._print_status(t, out, s, (s["tx_frames"] - last_tx) / dt, (s["rx_frames"] - last_rx) / dt)
                last_status_t, last_tx, last_rx = now, s["tx_frames"], s["rx_frames"]
                next_status += self.status_interval_s
            late = pace.advance()  # whole missed periods are skipped: the next tick catches up
            if late > self.tick_s:
                st.overruns += 1
                st.max_tick_late_s = max(st.max_tick_late_s, late)
        self.last_output = out
        return st

    def _print_status(self, t: float, out, s: dict, tx_rate: float, rx_rate: float) -> None:
        if self.status_out is None:
            return
        rej = ", ".join(f"{k} {v}" for k, v in s["rejected"].items() if v) or "none"
        age = s["input_age_s"]
        inp = "never" if age is None else f"{1000 * age:.0f} ms{' STALE' if s['input_stale'] else ''}"
        pedal = "-" if s["clutch_pedal"] is None else f"{s['clutch_pedal']:.3f}"
        thr = "-" if s["throttle"] is None else f"{s['throttle']:.3f}"
        bus = s["bus_state"] + (f" ({s['last_bus_error']})" if s["bus_state"] != "up" and s["last_bus_error"] else "")
        rtf = (self.sim.time_s + self._t_base) / t if t > 0 else 0.0
        line = (f"can-sim t={t:7.1f}s rtf={rtf:.3f} overruns={self.stats.overruns} | bus {bus} "
                f"rx {rx_rate:.0f}/s tx {tx_rate:.0f}/s | pedal {pedal} thr {thr} age {inp} | "
                f"rejected {rej} | eng {out.engine_speed_rpm:.0f} r/min My LH {out.driveshaft_torque_lh_nm:.0f} "
                f"RH {out.driveshaft_torque_rh_nm:.0f} N m")
        print(line, file=self.status_out, flush=True)

    def summary(self) -> dict:
        st = self.stats
        d = {
            "start_monotonic": st.start_monotonic,
            "sim_time_s": self.sim.time_s + self._t_base,
            "ticks": st.ticks,
            "overruns": st.overruns,
            "max_tick_late_s": st.max_tick_late_s,
            "divergences": st.divergences,
            "catchup_ticks": st.catchup_ticks,
            "applied_inputs": st.applied_inputs,
            "bridge": self.bridge.status(),
        }
        return d

    def write_summary(self, path: str) -> None:
        from sim_core.cli import to_jsonable

        with open(path, "w", encoding="utf-8") as fh:
            json.dump(to_jsonable(self.summary()), fh, indent=1)
