"""Durability of the driveline parts from simulated torque histories.

* Rainflow cycle counting after ASTM E1049-85 (the ``rainflow`` library), each full
  cycle counted 1, each residual half cycle 0.5.
* Range-mean matrix of the counted cycles.
* Damage-equivalent torque (DET): the constant-amplitude torque *range* that, applied
  ``reference_cycles`` times, does the same damage as the counted spectrum on a Basquin
  S-N line of slope m (``durability.wohler_exponent``)::

      DET = (sum_i n_i * dT_i^m / N_ref) ** (1/m)

* A duty cycle (so many snap-starts, so many rolling-back drops, ... in a vehicle life)
  summed by Miner's rule: damage adds over events, so the life's damage sum is
  ``sum_events count_e * sum_i n_i dT_i^m`` and the life DET follows from it. It is the
  fatigue strength (range at N_ref cycles) a part needs for a Miner damage of 1; with a
  part's strength given, D = (DET_life / strength)^m. Elementary Miner: the S-N line goes
  on below the knee (no endurance limit), the conservative choice for abuse spectra.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable, Sequence

import numpy as np
from numba import njit

from .abuse import MAX_EVENTS
from .layout import ELEMENTS

if TYPE_CHECKING:
    from .history import History
    from .params import DurabilityParams, VehicleModel
    from .scenario import Scenario

# Every shaft, gear, spline and the clutch damper; not the tyres (their torsional
# compliance is a model element, not a part that fails in fatigue).
DURABILITY_ELEMENTS = tuple(e.name for e in ELEMENTS if not e.name.startswith("tyre"))
RANGE_MEAN_BINS = 20  # per axis of the range-mean matrix: enough to read a spectrum, small in JSON


# -- counting ---------------------------------------------------------------------------
def turning_points(series: np.ndarray) -> np.ndarray:
    """The series reduced to its reversals (plus both ends), vectorised.

    Rainflow counting only ever sees reversals; reducing a 5 s half-shaft history
    (50 000 samples, ~3000 reversals) with numpy first halves the pure-Python counter's
    time. Same result as counting the full series (tests/sweep/test_durability.py)."""
    y = np.asarray(series, dtype=float)
    if y.size < 3:
        return y
    keep = np.concatenate(([True], np.diff(y) != 0))  # drop repeated values
    y = y[keep]
    if y.size < 3:
        return y
    d = np.sign(np.diff(y))
    rev = np.flatnonzero(d[1:] != d[:-1]) + 1
    return np.concatenate((y[:1], y[rev], y[-1:]))


@dataclass(frozen=True)
class Cycles:
    """Rainflow cycles of one history: ranges and means in N m, counts 0.5 or 1."""

    ranges_nm: np.ndarray
    means_nm: np.ndarray
    counts: np.ndarray

    @property
    def total(self) -> float:
        return float(self.counts.sum())

    def damage_sum(self, m: float) -> float:
        """sum n_i dT_i^m: the spectrum's damage on a unit S-N line of slope m."""
        return float(np.sum(self.counts * self.ranges_nm ** m))


def rainflow_cycles(series: Sequence[float] | np.ndarray) -> Cycles:
    """ASTM E1049-85 rainflow count of one history: the ``rainflow`` library's
    ``extract_cycles``, operation for operation, compiled (:func:`_rainflow_rows`): the
    library's Python loop took 1.2 ms of a 15 ms sweep variant; the rows are equal to the
    library's, in its order (tests/sweep/test_durability.py)."""
    y = turning_points(np.asarray(series, dtype=float))
    out = np.empty((max(y.size, 1), 3))
    n = _rainflow_rows(y, out)
    return Cycles(out[:n, 0].copy(), out[:n, 1].copy(), out[:n, 2].copy())


@njit(cache=True)
def _rainflow_rows(series, out):
    """rainflow.extract_cycles(series) (v3.3) as rows (range, mean, count) in ``out``; returns
    the row count. Its ``reversals`` first, then the three-point rule on a deque held as an
    array between ``lo`` and ``hi``."""
    n = series.size
    if n < 2:
        return 0
    rev = np.empty(n)
    m = 0
    x_last, x = series[0], series[1]
    d_last = x - x_last
    rev[m] = x_last
    m += 1
    x_next = x
    for k in range(2, n):
        x_next = series[k]
        if x_next == x:
            continue
        d_next = x_next - x
        if d_last * d_next < 0:
            rev[m] = x
            m += 1
        x_last, x = x, x_next
        d_last = d_next
    rev[m] = x if n == 2 else x_next
    m += 1
    pts = np.empty(m)
    lo = hi = rows = 0
    for j in range(m):
        pts[hi] = rev[j]
        hi += 1
        while hi - lo >= 3:
            x1, x2, x3 = pts[hi - 3], pts[hi - 2], pts[hi - 1]
            if abs(x3 - x2) < abs(x2 - x1):
                break
            if hi - lo == 3:  # Y holds the starting point: half a cycle, drop the first point
                out[rows, 0], out[rows, 1], out[rows, 2] = abs(pts[lo] - pts[lo + 1]), 0.5 * (pts[lo] + pts[lo + 1]), 0.5
                lo += 1
            else:  # a full cycle: drop Y's peak and valley
                out[rows, 0], out[rows, 1], out[rows, 2] = abs(x1 - x2), 0.5 * (x1 + x2), 1.0
                pts[hi - 3] = x3
                hi -= 2
            rows += 1
    while hi - lo > 1:  # the residue: half cycles
        out[rows, 0], out[rows, 1], out[rows, 2] = abs(pts[lo] - pts[lo + 1]), 0.5 * (pts[lo] + pts[lo + 1]), 0.5
        lo += 1
        rows += 1
    return rows


def det_range_nm(damage_sum: float, m: float, reference_cycles: float) -> float:
    """Damage-equivalent torque range at ``reference_cycles`` for a damage sum (N m)."""
    return (damage_sum / reference_cycles) ** (1.0 / m) if damage_sum > 0 else 0.0


@dataclass(frozen=True)
class RangeMeanMatrix:
    range_edges_nm: np.ndarray  # RANGE_MEAN_BINS + 1
    mean_edges_nm: np.ndarray
    counts: np.ndarray  # [range bin, mean bin]

    def as_dict(self) -> dict:
        return {"range_edges_nm": self.range_edges_nm, "mean_edges_nm": self.mean_edges_nm,
                "counts": self.counts}


def range_mean_matrix(c: Cycles, bins: int = RANGE_MEAN_BINS) -> RangeMeanMatrix:
    r_hi = float(c.ranges_nm.max()) if c.ranges_nm.size else 1.0
    m_lo = float(c.means_nm.min()) if c.means_nm.size else -0.5
    m_hi = float(c.means_nm.max()) if c.means_nm.size else 0.5
    if m_hi <= m_lo:
        m_lo, m_hi = m_lo - 0.5, m_hi + 0.5
    r_edges = np.linspace(0.0, r_hi if r_hi > 0 else 1.0, bins + 1)
    m_edges = np.linspace(m_lo, m_hi, bins + 1)
    counts, _, _ = np.histogram2d(c.ranges_nm, c.means_nm, bins=(r_edges, m_edges), weights=c.counts)
    return RangeMeanMatrix(r_edges, m_edges, counts)


@dataclass(frozen=True)
class ElementDurability:
    element: str
    cycles: Cycles
    wohler_exponent: float
    reference_cycles: float

    @property
    def damage_sum(self) -> float:
        return self.cycles.damage_sum(self.wohler_exponent)

    @property
    def det_range_nm(self) -> float:
        return det_range_nm(self.damage_sum, self.wohler_exponent, self.reference_cycles)

    @property
    def max_range_nm(self) -> float:
        return float(self.cycles.ranges_nm.max()) if self.cycles.ranges_nm.size else 0.0

    def scalars(self) -> dict[str, float]:
        """The per-run figures a sweep collects (see sweep outputs durability.*)."""
        return {"cycles": self.cycles.total, "max_range_nm": self.max_range_nm,
                "det_range_nm": self.det_range_nm}

    def as_dict(self, matrix: bool = True) -> dict:
        d: dict[str, Any] = self.scalars()
        if matrix:
            d["range_mean"] = range_mean_matrix(self.cycles).as_dict()
        return d


def history_durability(h: "History", params: "DurabilityParams | None" = None,
                       elements: Iterable[str] = DURABILITY_ELEMENTS) -> dict[str, ElementDurability]:
    """Rainflow count and DET of each element's recorded torque history."""
    p = params if params is not None else h.params.durability
    return {e: ElementDurability(e, rainflow_cycles(h.torque(e)), p.wohler_exponent, p.reference_cycles)
            for e in elements}


def durability_dict(h: "History", matrix: bool = True) -> dict:
    """The ``durability`` block of ``simulate --json``."""
    p = h.params.durability
    res = history_durability(h, p)
    # elements sit beside the settings, so durability.ELEMENT.det_range_nm is also a sweep output's name
    return {"wohler_exponent": p.wohler_exponent, "reference_cycles": p.reference_cycles,
            "method": "rainflow ASTM E1049-85 of the recorded torque history; DET range = (sum n dT^m / N_ref)^(1/m)",
            **{e: r.as_dict(matrix) for e, r in res.items()}}


def durability_text(h: "History") -> str:
    p = h.params.durability
    res = history_durability(h, p)
    head = f"{'element':<16} {'cycles':>9} {'max range [N m]':>16} {'DET range [N m]':>16}"
    rows = [f"durability (rainflow ASTM E1049; DET at {p.reference_cycles:.3g} cycles, "
            f"Woehler exponent {p.wohler_exponent:g})", head, "-" * len(head)]
    for e, r in res.items():
        rows.append(f"{e:<16} {r.cycles.total:>9.1f} {r.max_range_nm:>16.1f} {r.det_range_nm:>16.2f}")
    return "\n".join(rows)


# -- duty cycles and Miner's rule ------------------------------------------------------------
@dataclass(frozen=True)
class DutyEvent:
    """One kind of event in a vehicle life: a scenario (with changes), how often."""

    label: str
    scenario: "Scenario"
    count: float  # per vehicle life
    overrides: dict[str, Any] = field(default_factory=dict)  # dotted parameter keys
    # repeated abuse (sim_core.abuse): one occurrence is this many runs of the scenario in a
    # row, interval_s apart, on the thermal clutch; 0: a single run (no thermal clutch)
    repeat: int = 0
    interval_s: float = 30.0


@dataclass(frozen=True)
class DutyCycle:
    name: str
    life_km: float | None
    events: tuple[DutyEvent, ...]
    elements: tuple[str, ...] = DURABILITY_ELEMENTS
    strength_range_nm: dict[str, float] = field(default_factory=dict)  # part strength at N_ref cycles
    source: str = "<memory>"


DUTY_KEYS = {"name", "life_km", "events", "elements", "strength_range_nm"}
EVENT_KEYS = {"label", "scenario", "count", "scenario_set", "set", "repeat"}
REPEAT_KEYS = {"events", "interval_s"}
MAX_REPEAT = MAX_EVENTS  # runs in one repeated-abuse occurrence
# occurrences of one event in a vehicle life: a billion launches is already ~30 a minute over
# 15 years; far beyond, the count is a typo (and 1e300 overflows the damage sum to inf)
MAX_EVENT_COUNT = 1e12


def load_duty_cycle(path: str | Path) -> DutyCycle:
    """A duty-cycle YAML file; every error names the file and line."""
    from .params import scenario_run_ignores
    from .scenario import Scenario, load_scenario
    from .yaml_lines import YamlFile, check_keys, expect_mapping, expect_number

    f = YamlFile(path, "duty cycle")
    raw = expect_mapping(f, f.data, ())
    check_keys(f, raw, (), DUTY_KEYS, required=("name", "events"))
    events_raw = raw["events"]
    if not isinstance(events_raw, list) or not events_raw:
        raise f.error(("events",), "expected a non-empty list of events")
    events = []
    label_line: dict[str, int] = {}
    scen_fields = set(Scenario.__dataclass_fields__) - {"name", "description", "gear"}
    for i, ev in enumerate(events_raw):
        where = ("events", i)
        ev = expect_mapping(f, ev, where)
        check_keys(f, ev, where, EVENT_KEYS, required=("scenario", "count"))
        if not isinstance(ev["scenario"], str):
            raise f.error(where + ("scenario",), "expected a scenario name or file")
        name = ev["scenario"]
        if Path(name).suffix:
            name = str((f.path.parent / name).resolve())
        try:
            sc = load_scenario(name)
        except Exception as exc:  # noqa: BLE001 - reported with the line
            raise f.error(where + ("scenario",), str(exc)) from None
        changes = expect_mapping(f, ev.get("scenario_set") or {}, where + ("scenario_set",))
        for k, v in changes.items():
            if k not in scen_fields:
                raise f.error(where + ("scenario_set", k), f"not a numeric scenario field ({', '.join(sorted(scen_fields))})")
            changes[k] = expect_number(f, v, where + ("scenario_set", k))
        try:
            sc = sc.replace(**changes)
        except Exception as exc:  # noqa: BLE001
            raise f.error(where + ("scenario_set",), str(exc)) from None
        count = expect_number(f, ev["count"], where + ("count",))
        if not 0 < count <= MAX_EVENT_COUNT:
            why = "an event that never happens does no damage: leave it out" if count == 0 else \
                f"more than {MAX_EVENT_COUNT:.0e} occurrences in a vehicle life" if count > 0 else "must be > 0"
            raise f.error(where + ("count",), f"count {ev['count']!r}: {why} (0 < count <= {MAX_EVENT_COUNT:.0e})")
        overrides = expect_mapping(f, ev.get("set") or {}, where + ("set",))
        for key in overrides:
            if scenario_run_ignores(str(key)):
                raise f.error(where + ("set", key), scenario_run_ignores(str(key)))
        label = ev.get("label", sc.name)
        if not isinstance(label, str) or not label.strip():
            raise f.error(where + ("label",), "expected text")
        if label in label_line:
            raise f.error(where + ("label",) if "label" in ev else where,
                          f"label {label!r} is taken by the event on line {label_line[label]}: every event needs "
                          f"its own label (the damage shares are reported per label)")
        label_line[label] = f.line(where)
        repeat, interval = 0, 30.0
        if "repeat" in ev:  # a repeated-abuse occurrence: events runs in a row on the thermal clutch
            rep = expect_mapping(f, ev["repeat"], where + ("repeat",))
            check_keys(f, rep, where + ("repeat",), REPEAT_KEYS, required=("events",))
            n = expect_number(f, rep["events"], where + ("repeat", "events"))
            if n != int(n) or not 1 <= n <= MAX_REPEAT:
                raise f.error(where + ("repeat", "events"), f"a whole number 1..{MAX_REPEAT}, got {rep['events']!r}")
            repeat = int(n)
            interval = expect_number(f, rep.get("interval_s", interval), where + ("repeat", "interval_s"))
            if not interval >= sc.duration_s:
                raise f.error(where + ("repeat", "interval_s"), f"start to start, at least the scenario's "
                                                                f"{sc.duration_s:g} s, got {interval!r}")
        events.append(DutyEvent(label, sc, count, dict(overrides), repeat, interval))
    elements = raw.get("elements", list(DURABILITY_ELEMENTS))
    if not isinstance(elements, list) or not elements:
        raise f.error(("elements",), "expected a non-empty list of element names")
    for i, e in enumerate(elements):
        if e not in DURABILITY_ELEMENTS:
            raise f.error(("elements", i), f"unknown element {e!r} (have: {', '.join(DURABILITY_ELEMENTS)})")
        if e in elements[:i]:
            raise f.error(("elements", i), f"element {e!r} is listed twice")
    strength = expect_mapping(f, raw.get("strength_range_nm") or {}, ("strength_range_nm",))
    for e, v in strength.items():
        if e not in elements:
            raise f.error(("strength_range_nm", e), f"not one of the duty cycle's elements ({', '.join(elements)})")
        strength[e] = expect_number(f, v, ("strength_range_nm", e))
        if strength[e] <= 0:
            raise f.error(("strength_range_nm", e), "must be > 0")
    life = raw.get("life_km")
    if life is not None:
        life = expect_number(f, life, ("life_km",))
        if not life > 0:
            raise f.error(("life_km",), f"must be > 0 (the distance of the vehicle life), got {raw['life_km']!r}")
    return DutyCycle(str(raw["name"]), life, tuple(events), tuple(elements), strength, str(f.path))


@dataclass(frozen=True)
class EventResult:
    event: DutyEvent
    per_event: dict[str, ElementDurability]  # one occurrence


@dataclass(frozen=True)
class DutyResult:
    duty: DutyCycle
    events: tuple[EventResult, ...]
    wohler_exponent: float
    reference_cycles: float

    def life_damage_sum(self, element: str) -> float:
        """Miner's rule: damage sums add over every occurrence of every event."""
        return sum(r.event.count * r.per_event[element].damage_sum for r in self.events)

    def life_det_range_nm(self, element: str) -> float:
        return det_range_nm(self.life_damage_sum(element), self.wohler_exponent, self.reference_cycles)

    def shares(self, element: str) -> list[float]:
        """Each event's share of the life's damage; NaN when the element counted no cycle."""
        total = self.life_damage_sum(element)
        return [r.event.count * r.per_event[element].damage_sum / total if total > 0 else math.nan
                for r in self.events]

    def miner_damage(self, element: str) -> float | None:
        s = self.duty.strength_range_nm.get(element)
        if s is None:
            return None
        return self.life_damage_sum(element) / (self.reference_cycles * s ** self.wohler_exponent)

    def as_dict(self) -> dict:
        els = {}
        for e in self.duty.elements:
            els[e] = {
                "life_cycles": sum(r.event.count * r.per_event[e].cycles.total for r in self.events),
                "life_det_range_nm": self.life_det_range_nm(e),
                "damage_share": {r.event.label: s for r, s in zip(self.events, self.shares(e))},
                "strength_range_nm": self.duty.strength_range_nm.get(e),
                "miner_damage": self.miner_damage(e),
                "per_event": {r.event.label: r.per_event[e].scalars() for r in self.events},
            }
        return {"duty_cycle": self.duty.name, "source": self.duty.source, "life_km": self.duty.life_km,
                "wohler_exponent": self.wohler_exponent, "reference_cycles": self.reference_cycles,
                "events": [{"label": r.event.label, "scenario": r.event.scenario.name, "count": r.event.count,
                            "set": r.event.overrides,
                            **({"repeat": {"events": r.event.repeat, "interval_s": r.event.interval_s}}
                               if r.event.repeat else {})} for r in self.events],
                "elements": els}


def evaluate_duty_cycle(duty: DutyCycle, params: "VehicleModel") -> DutyResult:
    """Simulate each event once, count its cycles, sum the life by Miner's rule."""
    from .batch import simulate

    from .params import ParameterError

    p = params.durability
    results = []
    for ev in duty.events:
        run_params = params.replace(ev.overrides) if ev.overrides else params
        if ev.repeat:
            results.append(EventResult(ev, _repeated_durability(ev, run_params, p, duty.elements)))
            continue
        h = simulate(ev.scenario, run_params)
        results.append(EventResult(ev, history_durability(h, p, duty.elements)))
    res = DutyResult(duty, tuple(results), p.wohler_exponent, p.reference_cycles)
    for e in duty.elements:
        total = res.life_damage_sum(e)
        if not math.isfinite(total):  # never an inf DET or a "nan %" share reported as a result
            raise ParameterError(f"{duty.source}: {e}: the life damage sum overflows (sum of count x n x range^m "
                                 f"with m = {p.wohler_exponent:g}): check the event counts and "
                                 f"durability.wohler_exponent")
    return res


def _repeated_durability(ev: DutyEvent, params: "VehicleModel", p: "DurabilityParams",
                         elements: Sequence[str]) -> dict[str, ElementDurability]:
    """One repeated-abuse occurrence: the cycles of its runs together (damage adds, Miner)."""
    from .abuse import run_repeated

    counted: list[dict[str, ElementDurability]] = []
    run_repeated(params, ev.scenario, events=ev.repeat, interval_s=ev.interval_s,
                 on_event=lambda h: counted.append(history_durability(h, p, elements)))
    out = {}
    for e in elements:
        cs = [c[e].cycles for c in counted]
        joined = Cycles(*(np.concatenate([getattr(c, k) for c in cs]) for k in ("ranges_nm", "means_nm", "counts")))
        out[e] = ElementDurability(e, joined, p.wohler_exponent, p.reference_cycles)
    return out


def duty_text(res: DutyResult) -> str:
    d = res.duty
    life = f", life {d.life_km:,.0f} km" if d.life_km else ""
    out = [f"duty cycle: {d.name}{life} (Miner's rule, Basquin slope m = {res.wohler_exponent:g}, "
           f"DET stated at {res.reference_cycles:.3g} cycles)", "",
           f"{'event':<28} {'scenario':<20} {'per life':>10}"]
    out += [f"{r.event.label:<28} {r.event.scenario.name:<20} {r.event.count:>10,.0f}"
            + (f"  ({r.event.repeat} in a row, {r.event.interval_s:g} s apart, thermal clutch)" if r.event.repeat else "")
            for r in res.events]
    labels = [r.event.label for r in res.events]
    head = (f"{'element':<16} {'life cycles':>12} {'life DET [N m]':>15} "
            + " ".join(f"{'share ' + lb[:18]:>24}" for lb in labels) + f" {'Miner D':>9}")
    out += ["", "life DET = the fatigue strength (torque range at N_ref cycles) a part needs for D = 1",
            head, "-" * len(head)]
    for e in d.elements:
        shares = res.shares(e)
        D = res.miner_damage(e)
        life_cycles = sum(r.event.count * r.per_event[e].cycles.total for r in res.events)
        out.append(f"{e:<16} {life_cycles:>12,.0f} {res.life_det_range_nm(e):>15.1f} "
                   + " ".join(f"{s * 100:>23.1f}%" if math.isfinite(s) else f"{'- (no cycles)':>24}" for s in shares)
                   + f" {('%.3g' % D) if D is not None else '-':>9}")
    return "\n".join(out)


def plot_duty(res: DutyResult, out_dir: str | Path) -> Path:
    """Life load spectra (cumulative cycles over range) and each event's damage share."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    fig, ax = plt.subplots(1, 2, figsize=(13, 5))
    for e in res.duty.elements:
        r = np.concatenate([x.per_event[e].cycles.ranges_nm for x in res.events])
        n = np.concatenate([x.event.count * x.per_event[e].cycles.counts for x in res.events])
        if r.size == 0:
            continue
        order = np.argsort(r)[::-1]
        ax[0].step(np.cumsum(n[order]), r[order], where="pre", label=e)  # range r[i] is exceeded cumsum[i] times
    ax[0].set_xscale("log")
    ax[0].set_xlabel("cumulative cycles in the life (range exceeded)")
    ax[0].set_ylabel("torque range [N m]")
    ax[0].set_title("life load spectrum per element (rainflow)")
    ax[0].legend(fontsize=7)
    ax[0].grid(True, which="both", alpha=0.3)
    els = list(res.duty.elements)
    bottom = np.zeros(len(els))
    for j, r in enumerate(res.events):
        share = np.array([res.shares(e)[j] for e in els]) * 100
        ax[1].barh(els, share, left=bottom, label=f"{r.event.label} (x{r.event.count:,.0f})")
        bottom += np.nan_to_num(share)
    for i, e in enumerate(els):
        ax[1].text(101, i, f"DET {res.life_det_range_nm(e):.0f} N m", va="center", fontsize=7)
    ax[1].set_xlim(0, 130)
    ax[1].set_xlabel("share of the life's fatigue damage [%] (Miner)")
    ax[1].set_title(f"damage by event, m = {res.wohler_exponent:g}")
    ax[1].legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    png = out / "durability.png"
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return png
