"""Repeated abuse: N clutch-abuse events in a row with a cool-down between, the clutch's
temperatures carried from one to the next (fade).

Each event is the scenario's manoeuvre from its own start (the car braked to rest between
events, the engine back at its launch speed: the driveline starts afresh), on the thermal
clutch (:mod:`sim_core.thermal`) at the temperatures the previous events and cool-downs
left. Between events only the clutch's thermal network runs, for ``interval_s`` minus the
event's duration, with no slip power: a linear network, integrated exactly by the matrix
exponential (the driveline is not stepped at 10 us through 30 s of standing still).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .params import VehicleModel
from .scenario import Scenario
from .thermal import BODIES, heat_balance, with_thermal

DEFAULT_EVENTS = 5
# one sequence is one session of abuse (a vehicle life: a duty cycle's count of sessions); each
# event is a full run, ~1 s of CPU at RK4 here (a duty cycle's 'repeat' has the same bound)
MAX_EVENTS = 100
DEFAULT_INTERVAL_S = 30.0
EVENT_DURATION_S = 3.0  # a snap-start's slip ends within 1 s, a faded one's within 2 s


def network_matrices(values) -> tuple[np.ndarray, np.ndarray]:
    """(C, K) of the network without slip heat: C dT/dt = -K (T - T_ambient), T = (facing,
    pressure plate, flywheel face); K holds the conductances and the convection."""
    v = values
    g_fp, g_fw = v["facing_to_pressure_plate_w_per_k"], v["facing_to_flywheel_w_per_k"]
    h = (v["facing_to_ambient_w_per_k"], v["pressure_plate_to_ambient_w_per_k"], v["flywheel_to_ambient_w_per_k"])
    K = np.array([[g_fp + g_fw + h[0], -g_fp, -g_fw], [-g_fp, g_fp + h[1], 0.0], [-g_fw, 0.0, g_fw + h[2]]])
    C = np.diag([v["facing_j_per_k"], v["pressure_plate_j_per_k"], v["flywheel_j_per_k"]])
    return C, K


def cool_down(values, temps_c: np.ndarray, seconds: float) -> np.ndarray:
    """The three temperatures after ``seconds`` of cooling (no slip), exactly."""
    C, K = network_matrices(values)
    amb = values["ambient_c"]
    A = -np.linalg.solve(C, K)
    return amb + scipy.linalg.expm(A * seconds) @ (np.asarray(temps_c, dtype=float) - amb)


@dataclass(frozen=True)
class AbuseEvent:
    index: int  # 1..N
    start_s: float  # since the first event
    start_c: tuple[float, float, float]  # facing, pressure plate, flywheel face at the event's start
    peak_c: tuple[float, float, float]
    end_c: tuple[float, float, float]
    mu_kinetic_start: float  # the facings' mu_k at the start (at zero sliding speed)
    peak_nm: tuple[float, float]  # LH, RH driveshaft
    lockup_time_s: float | None
    slip_energy_j: float
    t: np.ndarray  # the event's time [s] (since its start) and facing temperature, for the plot
    facing_c: np.ndarray


@dataclass(frozen=True)
class AbuseResult:
    scenario: str
    events: tuple[AbuseEvent, ...]
    interval_s: float
    integrator: str

    def as_dict(self) -> dict:
        return {"scenario": self.scenario, "interval_s": self.interval_s, "integrator": self.integrator,
                "events": [{
                    "event": e.index, "start_s": e.start_s,
                    "temperature_start_c": dict(zip(BODIES, e.start_c)),
                    "temperature_peak_c": dict(zip(BODIES, e.peak_c)),
                    "temperature_end_c": dict(zip(BODIES, e.end_c)),
                    "mu_kinetic_start": e.mu_kinetic_start,
                    "peak_torque_nm": {"lh": e.peak_nm[0], "rh": e.peak_nm[1]},
                    "clutch_lockup_time_s": e.lockup_time_s, "clutch_slip_energy_j": e.slip_energy_j,
                } for e in self.events]}


def _mu_at(values, facing_c: float) -> float:
    from .laws import interp2

    axes, mu = values["axes"][0], values["mu"][0]
    p = np.concatenate([axes, mu])
    return float(interp2(facing_c, 0.0, p, 0, int(values["n_temperatures"]), int(values["n_slip_speeds"]), axes.size))


def run_repeated(params: VehicleModel, scenario: Scenario, *, events: int = DEFAULT_EVENTS,
                 interval_s: float = DEFAULT_INTERVAL_S, integrator: str = "rk4", step_s: float | None = None,
                 start_c: float | None = None, on_event=None) -> AbuseResult:
    """``events`` runs of ``scenario`` (its duration the event's), ``interval_s`` apart (start
    to start), on the parameter set's thermal clutch (the reference's if it has none);
    ``start_c``: every body soaked at that temperature before the first (None: the section's);
    ``on_event(history)``: called with each event's history (e.g. to count its cycles)."""
    from .batch import simulate
    from .errors import ParameterError
    from .layout import THERMAL_CHANNELS

    if not (isinstance(events, int) and events >= 1):
        raise ParameterError(f"repeated abuse: events must be a whole number >= 1, got {events!r}")
    if events > MAX_EVENTS:
        raise ParameterError(f"repeated abuse: {events} events in one sequence, at most {MAX_EVENTS} (each is a "
                             "full simulation); for a vehicle life give a durability duty cycle's event "
                             "'repeat' and its 'count' of such sessions")
    if not interval_s >= scenario.duration_s:
        raise ParameterError(f"repeated abuse: interval_s ({interval_s:g} s, start to start) must be at least the "
                             f"event's duration ({scenario.duration_s:g} s)")
    base = with_thermal(params)
    th = base.clutch_thermal
    temps = np.array([th.facing_initial_c, th.pressure_plate_initial_c, th.flywheel_initial_c], dtype=float)
    if start_c is not None:
        temps[:] = start_c
    out = []
    for i in range(events):
        p = with_thermal(base, **{f"{b}_initial_c": float(t) for b, t in zip(BODIES, temps)})
        h = simulate(scenario, p, integrator=integrator, step_s=step_s)
        if on_event is not None:
            on_event(h)
        values = h.driveline.thermal.values
        ch = [h.channel(c) for c in THERMAL_CHANNELS]
        lh, rh = h.peak("driveshaft_lh"), h.peak("driveshaft_rh")
        every = max(1, len(h.t) // 2000)
        out.append(AbuseEvent(i + 1, i * interval_s, tuple(map(float, temps)), tuple(float(c.max()) for c in ch),
                              tuple(float(c[-1]) for c in ch), _mu_at(values, float(temps[0])),
                              (lh.torque_nm, rh.torque_nm), h.lockup_time_s, heat_balance(h)["slip_energy_j"],
                              h.t[::every].copy(), ch[0][::every].copy()))
        end = np.array([c[-1] for c in ch])
        temps = cool_down(values, end, interval_s - float(h.t[-1]))
    return AbuseResult(scenario.name, tuple(out), interval_s, integrator)


def abuse_text(res: AbuseResult) -> str:
    head = (f"{'event':>5} {'start [s]':>9} {'facing start':>12} {'facing peak':>11} {'p.plate peak':>12} "
            f"{'flywheel peak':>13} {'mu_k':>6} {'LH peak [N m]':>13} {'RH peak [N m]':>13} {'lock-up [s]':>11} "
            f"{'slip [kJ]':>9}")
    rows = [f"repeated abuse: {len(res.events)} x {res.scenario}, {res.interval_s:g} s apart (start to start), "
            f"the clutch cooling between; temperatures in C; integrator {res.integrator}", head, "-" * len(head)]
    for e in res.events:
        lock = "never" if e.lockup_time_s is None else f"{e.lockup_time_s:.3f}"
        rows.append(f"{e.index:>5d} {e.start_s:>9.0f} {e.start_c[0]:>12.1f} {e.peak_c[0]:>11.1f} {e.peak_c[1]:>12.1f} "
                    f"{e.peak_c[2]:>13.1f} {e.mu_kinetic_start:>6.3f} {e.peak_nm[0]:>13.1f} {e.peak_nm[1]:>13.1f} "
                    f"{lock:>11} {e.slip_energy_j / 1e3:>9.2f}")
    return "\n".join(rows)


def write_abuse_plot(res: AbuseResult, out):
    """Facing temperature through the events (cool-downs as straight gaps), and per event the
    driveshaft peaks and the slip energy."""
    from pathlib import Path

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(3, 1, figsize=(9, 8))
    for e in res.events:
        ax[0].plot(e.start_s + e.t, e.facing_c, color="C3")
    ends = [(e.start_s + e.t[-1], e.end_c[0]) for e in res.events[:-1]]
    starts = [(e.start_s, e.start_c[0]) for e in res.events[1:]]
    for (t0, y0), (t1, y1) in zip(ends, starts):
        ax[0].plot([t0, t1], [y0, y1], ":", color="C3")
    ax[0].set_xlabel("time since the first event [s] (dotted: cool-down)")
    ax[0].set_ylabel("facing [C]")
    n = [e.index for e in res.events]
    ax[1].plot(n, [e.peak_nm[0] for e in res.events], "o-", label="LH")
    ax[1].plot(n, [e.peak_nm[1] for e in res.events], "s-", label="RH")
    ax[1].set_ylabel("driveshaft peak [N m]")
    ax[1].legend()
    ax[2].bar(n, [e.slip_energy_j / 1e3 for e in res.events])
    ax[2].set_ylabel("slip energy [kJ]")
    ax[2].set_xlabel("event")
    ax[0].set_title(f"Repeated abuse: {len(res.events)} x {res.scenario}, {res.interval_s:g} s apart")
    fig.tight_layout()
    png = Path(out) / f"abuse_{res.scenario}.png"
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return png


# -- the study family: how many events in a row ------------------------------------------------
STUDY_COUNTS = (1, 5, 10, 20)


@dataclass(frozen=True)
class AbuseStudy:
    counts: tuple[int, ...]
    run: AbuseResult  # the longest sequence: the first n events of it are the n-event sequence

    def rows(self) -> list[AbuseEvent]:
        return [self.run.events[n - 1] for n in self.counts]

    def as_dict(self) -> dict:
        d = self.run.as_dict()
        return {"study": "abuse-events", "title": "number of repeated snap-starts", "counts": list(self.counts),
                "interval_s": d["interval_s"], "integrator": d["integrator"],
                "rows": [d["events"][n - 1] for n in self.counts]}


def run_abuse_study(params: VehicleModel, *, counts: tuple[int, ...] = STUDY_COUNTS,
                    interval_s: float = DEFAULT_INTERVAL_S, integrator: str = "rk4",
                    step_s: float | None = None) -> AbuseStudy:
    """The n-th event of repeated snap-starts for each n of ``counts``: one sequence of
    max(counts) events (its first n events are the n-event sequence; each event is a run)."""
    from .scenario import load_scenario

    sc = load_scenario("snap_start").replace(duration_s=EVENT_DURATION_S, record_interval_s=1e-3)
    return AbuseStudy(tuple(counts), run_repeated(params, sc, events=max(counts), interval_s=interval_s,
                                                  integrator=integrator, step_s=step_s))


def abuse_study_text(st: AbuseStudy) -> str:
    res = AbuseResult(st.run.scenario, tuple(st.rows()), st.run.interval_s, st.run.integrator)
    text = abuse_text(res).splitlines()
    text[0] = (f"study abuse-events: the n-th of n snap-starts {st.run.interval_s:g} s apart (n = "
               f"{', '.join(map(str, st.counts))}), the clutch cooling between; temperatures in C; "
               f"integrator {st.run.integrator}")
    return "\n".join(text)


def write_abuse_study_outputs(st: AbuseStudy, out) -> list:
    return [write_abuse_plot(st.run, out)]
