"""Compare a simulation with measured wheel-torque histories (e.g. wheel force transducers)."""
from __future__ import annotations

import csv
import dataclasses
import math
import re
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .history import FFT_WINDOW_S, SMOOTH_HZ, History, fft_peak_hz, wft_read, wft_record
from .params import ParameterError

SIDES = {"lh": "driveshaft_lh", "rh": "driveshaft_rh"}


@dataclass(frozen=True)
class Measured:
    time_s: np.ndarray
    lh_nm: np.ndarray
    rh_nm: np.ndarray
    source: str = "<memory>"


@dataclass(frozen=True)
class SideComparison:
    peak_measured_nm: float
    peak_simulated_nm: float
    peak_error_nm: float  # simulated - measured
    peak_error_pct: float
    peak_time_shift_s: float  # simulated - measured, each counted from its own first rise
    ring_frequency_measured_hz: float  # 1.5 cycles after the peak (history.wft_read)
    ring_frequency_simulated_hz: float
    fft_peak_measured_hz: float  # largest FFT peak over FFT_WINDOW_S after the peak
    fft_peak_simulated_hz: float
    alignment_shift_s: float  # shift applied to the simulation before the RMS: one for both sides (one clock)
    rms_error_nm: float
    alignment_residual_s: float = 0.0  # this side's own least-RMS shift minus the shared one


@dataclass(frozen=True)
class Comparison:
    sides: dict[str, SideComparison]
    rise_measured_s: float = math.nan  # the event both are aligned on, on each time axis
    rise_simulated_s: float = math.nan
    rh_minus_lh_rise_s: tuple[float, float] = (math.nan, math.nan)  # (measured, simulated)

    def as_dict(self) -> dict:
        return {**{side: asdict(c) for side, c in self.sides.items()},
                "first_rise_s": {"measured": self.rise_measured_s, "simulated": self.rise_simulated_s},
                "rh_minus_lh_first_rise_s": {"measured": self.rh_minus_lh_rise_s[0],
                                             "simulated": self.rh_minus_lh_rise_s[1]},
                "fft_window_s": FFT_WINDOW_S}


# named columns a measured-torque file may carry: the documented format (`rig listen`
# writes it), what `driveline simulate --out --history` writes, and `driveline bag export`
COLUMN_SETS = (
    ("time_s", "lh_nm", "rh_nm"),
    ("time_s", "torque_driveshaft_lh_nm", "torque_driveshaft_rh_nm"),
    ("time_s", "wheel_torque/left.torque.y", "wheel_torque/right.torque.y"),
)
COLUMNS_HELP = ("name them time_s, lh_nm, rh_nm (or time_s, torque_driveshaft_lh_nm, torque_driveshaft_rh_nm "
                "as `driveline simulate --history` writes them)")


def load_measured(path: str | Path) -> Measured:
    """Measured LH/RH torques: CSV (or Parquet) with a time column [s] and the two torques [N m].

    Columns are found by name (``COLUMN_SETS``: time_s, lh_nm, rh_nm; the driveshaft torque
    channels of ``driveline simulate``; a ``bag export``); a file without a header, or
    whose header names none of them, is read by position only when it has exactly three
    columns. CSV is parsed by pyarrow's reader (a 1 MHz, 10 s DAQ file is 10 million rows);
    only when that fails does a row-by-row pass find the row to blame."""
    from .userfiles import read_text

    p = Path(path)
    if _is_parquet(p):
        a = _read_parquet(p)
    else:
        text = read_text(p, "CSV file of measured data")
        header_line, skip = _first_line(text)
        if not header_line:
            raise ParameterError(f"{p}: empty: no header and no data rows")
        cols, has_header = _columns(p, header_line)
        try:
            a = _parse_csv(p, skip + has_header, cols)
        except (ValueError, IndexError):
            _blame_row(p, text, cols, has_header)  # raises with the row; falls through only if every row looks fine
            raise ParameterError(f"{p}: not a CSV of numeric columns (time_s, lh_nm, rh_nm)") from None
    bad = ~np.all(np.isfinite(a), axis=1)
    if np.any(bad):
        i = int(np.argmax(bad))
        raise ParameterError(f"{p}: data row {i + 1}: non-finite value in {a[i].tolist()}")
    if len(a) < 16:
        raise ParameterError(f"{p}: need at least 16 samples, got {len(a)}")
    steps = np.diff(a[:, 0])
    if np.any(steps <= 0):
        i = int(np.argmax(steps <= 0))
        raise ParameterError(f"{p}: time column must be strictly increasing (data row {i + 2}: "
                             f"{a[i + 1, 0]!r} after {a[i, 0]!r})")
    _check_no_gap(p, a[:, 0], steps)
    for j, side in ((1, "LH"), (2, "RH")):
        lo, hi = float(a[:, j].min()), float(a[:, j].max())
        if hi - lo <= 1e-9 * max(abs(lo), abs(hi), 1.0):
            raise ParameterError(f"{p}: the {side} torque is constant ({lo:g} N m throughout): nothing to compare "
                                 f"or fit (a dead channel, or not a torque column?)")
    return Measured(np.ascontiguousarray(a[:, 0]), np.ascontiguousarray(a[:, 1]), np.ascontiguousarray(a[:, 2]),
                    str(p))


GAP_STEPS = 20  # a step this many times the record's usual one (and over GAP_MIN_S) is a gap
GAP_MIN_S = 5e-3


def _check_no_gap(p: Path, t: np.ndarray, steps: np.ndarray) -> None:
    """Refuse a record with a hole in it (a logger that lost a second): the filters and the
    alignment would bridge it by a straight line and report on data nobody measured."""
    usual = float(np.median(steps))
    k = int(np.argmax(steps))
    if steps[k] > max(GAP_STEPS * usual, GAP_MIN_S):
        raise ParameterError(f"{p}: no samples for {steps[k]:.4g} s between t = {t[k]:.6g} and {t[k + 1]:.6g} s "
                             f"(data rows {k + 1} and {k + 2}; the record's usual step is {usual:.3g} s): a gap that "
                             f"every comparison would bridge with a straight line; cut the record to one side of it")


def _first_line(text: str) -> tuple[str, int]:
    """The first non-blank line and the number of blank lines before it."""
    for n, ln in enumerate(text[:65536].splitlines()):
        if ln.strip():
            return ln, n
    return "", 0


def _columns(p: Path, line: str) -> tuple[tuple[int, int, int], int]:
    """(column indices of time, LH, RH; 1 if the first line is a header else 0)."""
    from .userfiles import short

    cells = [c.strip() for c in next(csv.reader([line]), [])] if line else []
    has_header = int(bool(cells) and not _is_number(cells[0]))
    if has_header:
        found = []
        for names in COLUMN_SETS:
            twice = [n for n in names if cells.count(n) > 1]
            if twice:
                raise ParameterError(f"{p}: the header names column {twice[0]!r} {cells.count(twice[0])} times")
            if all(n in cells for n in names):
                found.append(names)
        _one_set(p, found)
        if found:
            return tuple(cells.index(n) for n in found[0]), 1  # type: ignore[return-value]
    if len(cells) == 3:
        if has_header:
            _check_positional_header(p, cells)
        return (0, 1, 2), has_header
    if has_header:
        best = max(COLUMN_SETS, key=lambda names: sum(n in cells for n in names))
        missing = [n for n in best if n not in cells]
        found = f" (it has {', '.join(n for n in best if n in cells)}, not {', '.join(missing)})" \
            if len(missing) < len(best) else ""
        raise ParameterError(f"{p}: {len(cells)} columns, and the header does not name the time and both "
                             f"torques{found}; the columns are {short(cells)}; {COLUMNS_HELP}")
    raise ParameterError(f"{p}: no header row and {len(cells)} columns: which are time and the LH, RH torques? "
                         f"Add a header row and {COLUMNS_HELP}")


def _one_set(p: Path, found: list[tuple[str, str, str]]) -> None:
    """Two complete sets of named columns (lh_nm and torque_driveshaft_lh_nm, say) leave
    the torques to compare ambiguous."""
    if len(found) > 1:
        raise ParameterError(f"{p}: the header names two sets of torque columns ({', '.join(found[0][1:])} and "
                             f"{', '.join(found[1][1:])}): which are the measured ones? Keep one set")


_ROLE_WORDS = {"time": ("time", "t", "zeit"), "LH": ("lh", "left", "l"), "RH": ("rh", "right", "r"),
               # what else a rig records (`rig listen`'s inputs.csv: time_s, clutch_pedal, throttle)
               "not a torque": ("pedal", "throttle", "speed", "rpm", "angle", "rad", "position", "slip")}


def _role(cell: str) -> str | None:
    """What a column name says it is (time, LH or RH torque), or None when it says neither."""
    words = set(re.split(r"[^a-z0-9]+", cell.lower())) - {""}
    named = {n: role for names in COLUMN_SETS for n, role in zip(names, ("time", "LH", "RH"))}
    if cell in named:
        return named[cell]
    if words & set(_ROLE_WORDS["not a torque"]):
        return "not a torque"
    sides = [r for r in ("LH", "RH") if words & set(_ROLE_WORDS[r])]
    if len(sides) == 1:
        return sides[0]
    return "time" if not sides and words & set(_ROLE_WORDS["time"]) else None


def _check_positional_header(p: Path, cells: list[str]) -> None:
    """Three columns whose header names none of COLUMN_SETS are read as time, LH, RH by
    position, but only when the names do not say otherwise: RH before LH, or a header
    that names the time and one torque and something else in the other's place, would be
    read wrongly without a word."""
    roles = [_role(c) for c in cells]
    if not {"LH", "RH", "not a torque"} & set(roles):
        return  # names that say nothing of the torques (t, ch1, ch2): position it is, as documented
    want = ("time", "LH", "RH")
    wrong = [(i, c, r) for i, (c, r) in enumerate(zip(cells, roles))
             if r != want[i] and (i > 0 or r is not None)]
    if wrong:
        said = ", ".join(f"column {i + 1} {c!r} reads as {r or 'neither torque'}, not {want[i]}"
                         for i, c, r in wrong)
        raise ParameterError(f"{p}: three columns are read as time, LH, RH by position, but the header "
                             f"{cells} says otherwise ({said}); {COLUMNS_HELP}")


def _parse_csv(path: Path, skip: int, cols: tuple[int, int, int] = (0, 1, 2)) -> np.ndarray:
    """Columns ``cols`` as float64 [rows, 3], by pyarrow's multi-threaded CSV reader
    (10 million rows in seconds; numpy's loadtxt took ~10 s); ValueError on anything
    malformed."""
    import pyarrow as pa
    from pyarrow import csv as pcsv

    names = [f"f{c}" for c in cols]
    try:
        table = pcsv.read_csv(
            path, read_options=pcsv.ReadOptions(skip_rows=skip, autogenerate_column_names=True),
            convert_options=pcsv.ConvertOptions(include_columns=names,
                                                column_types={c: pa.float64() for c in names}))
    except (pa.ArrowInvalid, pa.ArrowKeyError, KeyError) as exc:
        raise ValueError(str(exc)) from None
    out = np.empty((table.num_rows, 3))
    for j, c in enumerate(names):
        out[:, j] = table.column(c).to_numpy()
    return out


def _is_parquet(p: Path) -> bool:
    if not p.is_file():
        return False  # a FIFO would block the read below forever; read_text names what it is
    try:
        with p.open("rb") as fh:
            return fh.read(4) == b"PAR1"
    except OSError:
        return False  # read_text names the problem


def _read_parquet(p: Path) -> np.ndarray:
    """The time and torque columns of a Parquet table, found by name as in a CSV."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        schema = pq.read_schema(p)
    except (pa.ArrowException, OSError) as exc:
        raise ParameterError(f"{p}: not a readable Parquet file ({exc})") from None
    have = list(schema.names)
    found = [ns for ns in COLUMN_SETS if all(n in have for n in ns)]
    _one_set(p, found)
    names = found[0] if found else None
    if names is None:
        from .userfiles import short

        raise ParameterError(f"{p}: a Parquet table without time_s, lh_nm, rh_nm: it has {short(have)}; "
                             f"{COLUMNS_HELP}")
    try:
        table = pq.read_table(p, columns=list(names))
        return np.column_stack([_seconds_or_values(table.column(n)) for n in names])
    except (pa.ArrowException, OSError, ValueError, TypeError) as exc:
        raise ParameterError(f"{p}: cannot read columns {', '.join(names)} ({exc})") from None


def _seconds_or_values(col) -> np.ndarray:
    """A column as float64; a timestamp or duration column (a logger's clock) in seconds,
    not in its unit's integer counts (nanoseconds would read as 10^9 s per second)."""
    import pyarrow as pa

    t = col.type
    if pa.types.is_timestamp(t) or pa.types.is_duration(t):
        per_s = {"s": 1.0, "ms": 1e3, "us": 1e6, "ns": 1e9}[t.unit]
        ticks = col.cast(pa.int64()).to_numpy(zero_copy_only=False)
        return ticks.astype(float) / per_s
    return col.to_numpy().astype(float)


def _blame_row(p: Path, text: str, cols: tuple[int, int, int] = (0, 1, 2), header: int = 0) -> None:
    from .userfiles import short

    rows = [r for r in csv.reader(text.splitlines()) if r and any(c.strip() for c in r)]
    rows = rows[header:]
    if not rows:
        raise ParameterError(f"{p}: no data rows after the header")
    need = max(cols) + 1
    for i, r in enumerate(rows, start=1):
        if len(r) < need:
            raise ParameterError(f"{p}: data row {i}: expected {need} columns (time_s, lh_nm, rh_nm), got {len(r)}")
        cells = [r[c] for c in cols]
        try:
            [float(c) for c in cells]
        except ValueError:
            raise ParameterError(f"{p}: data row {i}: not a number in {short(cells)}") from None


def _is_number(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


def _peak(t: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    i = int(np.argmax(np.abs(y)))
    return float(y[i]), float(t[i])


MAX_SHIFT_S = 0.2  # after the first-rise alignment, the fine alignment searches +-0.2 s
MIN_OVERLAP_S = 2 * MAX_SHIFT_S
RISE_FRACTION = 0.1  # the first rise: where the torque last passes 10 % of its crest before it


class NotComparable(ParameterError):
    """Measured and simulated traces that are not of the same event."""


def first_rise_s(t: np.ndarray, y: np.ndarray) -> float:
    """When the event starts: the last time before the crest that the trace (as a 1 kHz
    transducer records it, low-passed at SMOOTH_HZ) was below RISE_FRACTION of the crest,
    interpolated between samples; the record's start if it starts inside the rise.

    Read backwards from the crest, so what went before (a node idling for seconds, a
    logger's absolute clock) does not matter."""
    from .filters import low_pass

    tr, yr = wft_record(t, y)
    ys = low_pass(tr, yr, SMOOTH_HZ) if tr.size >= 32 else yr
    i = int(np.argmax(np.abs(ys)))
    sign = float(np.sign(ys[i]) or 1.0)
    level = RISE_FRACTION * abs(float(ys[i]))
    below = np.flatnonzero(sign * ys[:i + 1] < level)
    if below.size == 0:
        return float(tr[0])
    j = int(below[-1])
    if j + 1 > i:
        return float(tr[j])
    a, b = sign * ys[j], sign * ys[j + 1]
    return float(tr[j] + (level - a) / (b - a) * (tr[j + 1] - tr[j])) if b != a else float(tr[j])


EVENT_FRACTION = 0.5  # a crest this share of the record's largest, the torque below RISE_FRACTION between: an event
SIM_EVENT_FRACTION = 0.25  # the simulation's events are counted down to this (a rebound near the line is one)


def events(t: np.ndarray, y: np.ndarray, fraction: float = EVENT_FRACTION) -> list[tuple[float, float]]:
    """(time, value) of each event's crest in a trace (as a 1 kHz transducer records it,
    low-passed at SMOOTH_HZ): stretches above RISE_FRACTION of the largest crest whose
    own crest reaches ``fraction`` of it."""
    from .filters import low_pass

    tr, yr = wft_record(t, y)
    ys = low_pass(tr, yr, SMOOTH_HZ) if tr.size >= 32 else yr
    a = np.abs(ys)
    top = float(a.max())
    edges = np.diff(np.concatenate([[0], (a >= RISE_FRACTION * top).astype(np.int8), [0]]))
    out = []
    for i, j in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):
        k = i + int(np.argmax(a[i:j]))
        if a[k] >= fraction * top:
            out.append((float(tr[k]), float(ys[k])))
    return out


def check_one_event(h: History, measured: Measured, clock_s: float = 0.0) -> None:
    """Refuse (``NotComparable``) a record holding more events than the simulated
    manoeuvre (the snap-start twice): the alignment would take the largest and say
    nothing of the other."""
    meas = events(measured.time_s, measured.lh_nm + measured.rh_nm)
    sim = events(h.t, h.torque(SIDES["lh"]) + h.torque(SIDES["rh"]), SIM_EVENT_FRACTION)
    if len(meas) > len(sim):
        crests = ", ".join(f"{v:.0f} N m at {clock_s + t_:.6g} s" for t_, v in meas[:4])
        crests += f" and {len(meas) - 4} more" if len(meas) > 4 else ""
        raise NotComparable(
            f"{measured.source}: the record holds {len(meas)} events (LH + RH crests {crests}; each at least "
            f"{EVENT_FRACTION:.0%} of the largest, the torque back under {RISE_FRACTION:.0%} between), the simulated "
            f"manoeuvre {len(sim)}: which one is to be compared? Cut the record to that one")


def check_time_axes(t_sim: np.ndarray, t_meas: np.ndarray, source: str = "measured data") -> None:
    """Refuse, with the reason, a measurement that cannot be compared: time in the
    wrong unit, no overlap with the (aligned) simulation, or too short an overlap to align."""
    sim_span = float(t_sim[-1] - t_sim[0])
    meas_span = float(t_meas[-1] - t_meas[0])
    if meas_span > 100 * sim_span:
        unit = next((u for u, f in (("milliseconds", 1e3), ("microseconds", 1e6), ("nanoseconds", 1e9))
                     if meas_span / f <= 10 * sim_span), None)
        hint = f" (is the time column in {unit}? it must be seconds)" if unit else ""
        raise ParameterError(f"{source}: time runs {t_meas[0]:g} .. {t_meas[-1]:g} s, {meas_span / sim_span:.0f} "
                             f"times the simulated {sim_span:g} s{hint}")
    lo, hi = max(t_sim[0], t_meas[0]), min(t_sim[-1], t_meas[-1])
    if hi <= lo:
        raise ParameterError(f"{source}: no time overlap: measured {t_meas[0]:g} .. {t_meas[-1]:g} s, "
                             f"simulated {t_sim[0]:g} .. {t_sim[-1]:g} s")
    if hi - lo < MIN_OVERLAP_S:
        raise ParameterError(f"{source}: measured and simulated time overlap for only {hi - lo:.3g} s "
                             f"({lo:g} .. {hi:g} s); aligning them by up to +-{MAX_SHIFT_S:g} s needs at "
                             f"least {MIN_OVERLAP_S:g} s")


def _step(t: np.ndarray) -> float:
    """Mean sample step (time is strictly increasing; a median would sort 10^7 values)."""
    return float(t[-1] - t[0]) / (len(t) - 1)


def _on_grid(t: np.ndarray, y: np.ndarray, t0: float, g: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(values, mask) of a trace on the grid t0 + k g: mean of the samples in each cell
    when they are denser than the grid, else linear interpolation inside their span."""
    grid = t0 + g * np.arange(n)
    dt = _step(t)
    if dt < g / 2:
        idx = np.rint((t - t0) / g).astype(np.int64)
        keep = (idx >= 0) & (idx < n)
        cnt = np.bincount(idx[keep], minlength=n)
        tot = np.bincount(idx[keep], weights=y[keep], minlength=n)
        mask = cnt > 0
        return np.where(mask, tot / np.maximum(cnt, 1), 0.0), mask
    mask = (grid >= t[0]) & (grid <= t[-1])
    return np.where(mask, np.interp(grid, t, y), 0.0), mask


def _mse_by_lag(t_sim: np.ndarray, y_sim: np.ndarray, t_meas: np.ndarray, y_meas: np.ndarray,
                max_shift_s: float) -> tuple[np.ndarray, float, int]:
    """(mean squared difference at each lag -k .. k, grid step g, k): the simulation
    shifted by lag * g against the measurement, by FFT correlation on a common uniform
    grid (step = the coarser of the two sample steps); inf where under 16 samples overlap."""
    g = max(_step(t_meas), _step(t_sim))
    t0 = min(t_sim[0], t_meas[0])
    n = int(np.floor((max(t_sim[-1], t_meas[-1]) - t0) / g)) + 1
    a, m = _on_grid(t_meas, y_meas, t0, g, n)
    b, q = _on_grid(t_sim, y_sim, t0, g, n)
    m, q = m.astype(float), q.astype(float)
    nfft = 1 << int(np.ceil(np.log2(2 * n)))
    F = lambda x: np.fft.rfft(x, nfft)  # noqa: E731
    Fm, Fq = F(m), F(q)
    k = min(int(round(max_shift_s / g)), n - 1)
    lags = np.arange(-k, k + 1)

    def corr(fx, fy):  # S(L) = sum_k x[k] y[k - L] at the lags -k .. k (circular, padded to 2n)
        return np.fft.irfft(fx * np.conj(fy), nfft)[lags % nfft]

    count = corr(Fm, Fq)
    sq = corr(F(m * a * a), Fq) + corr(Fm, F(q * b * b)) - 2 * corr(F(m * a), F(q * b))
    mse = np.where(count > 15.5, np.maximum(sq, 0.0) / np.maximum(count, 1.0), np.inf)
    return mse, g, k


def _least(mse: np.ndarray, g: float, k: int) -> float:
    """The lag of least ``mse`` in seconds, refined between grid points by a parabola."""
    if not np.any(np.isfinite(mse)):
        return 0.0
    j = int(np.argmin(mse))
    frac = 0.0
    if 0 < j < len(mse) - 1 and np.all(np.isfinite(mse[j - 1:j + 2])):
        y0, y1, y2 = mse[j - 1], mse[j], mse[j + 1]
        den = y0 - 2 * y1 + y2
        frac = 0.5 * (y0 - y2) / den if den > 0 else 0.0
    return float((j - k + frac) * g)


def best_shift(t_sim: np.ndarray, y_sim: np.ndarray, t_meas: np.ndarray, y_meas: np.ndarray,
               max_shift_s: float = MAX_SHIFT_S) -> float:
    """The shift s of the simulation (sim(t - s) against meas(t)) with the least RMS
    difference, |s| <= max_shift_s (``_mse_by_lag``)."""
    return _least(*_mse_by_lag(t_sim, y_sim, t_meas, y_meas, max_shift_s))


def shared_shift(t_sim: np.ndarray, ys_sim: list[np.ndarray], t_meas: np.ndarray, ys_meas: list[np.ndarray],
                 max_shift_s: float = MAX_SHIFT_S) -> float:
    """One shift for several channels of one clock (LH and RH): least RMS of all of them
    together, so a channel's own timing error stays in its residual instead of being
    aligned away."""
    curves = [_mse_by_lag(t_sim, a, t_meas, b, max_shift_s) for a, b in zip(ys_sim, ys_meas)]
    return _least(sum(c[0] for c in curves), curves[0][1], curves[0][2])


def compare_side(t_sim: np.ndarray, y_sim: np.ndarray, t_meas: np.ndarray, y_meas: np.ndarray,
                 max_shift_s: float = MAX_SHIFT_S, shift_s: float | None = None) -> SideComparison:
    """One side, the simulation already on the measurement's time axis (first rises
    aligned), moved by ``shift_s`` (the sides' shared shift; None: this side's own)."""
    ps, ts = _peak(t_sim, y_sim)
    pm, tm = _peak(t_meas, y_meas)
    t_rec, y_rec = wft_record(t_meas, y_meas)  # a dense DAQ record: its 1 kHz samples (same band)
    own = best_shift(t_sim, y_sim, t_meas, y_meas, max_shift_s)
    best = own if shift_s is None else shift_s
    sel = (t_meas - best >= t_sim[0]) & (t_meas - best <= t_sim[-1])
    ys = np.interp(t_meas[sel] - best, t_sim, y_sim)
    best_rms = float(np.sqrt(np.mean((ys - y_meas[sel]) ** 2))) if sel.sum() else math.inf
    return SideComparison(
        peak_measured_nm=pm, peak_simulated_nm=ps, peak_error_nm=ps - pm,
        peak_error_pct=(ps - pm) / abs(pm) * 100 if pm else math.nan,
        peak_time_shift_s=ts - tm,
        ring_frequency_measured_hz=wft_read(t_rec, y_rec)[1], ring_frequency_simulated_hz=wft_read(t_sim, y_sim)[1],
        fft_peak_measured_hz=fft_peak_hz(t_rec, y_rec), fft_peak_simulated_hz=fft_peak_hz(t_sim, y_sim),
        alignment_shift_s=best, rms_error_nm=best_rms, alignment_residual_s=own - best,
    )


def rise_offset_s(h: History, measured: Measured) -> tuple[float, float]:
    """(first rise of the measurement, of the simulation), each on its own time axis, of
    the LH + RH torque (both sides share one clock and one event)."""
    return (first_rise_s(measured.time_s, measured.lh_nm + measured.rh_nm),
            first_rise_s(h.t, h.torque(SIDES["lh"]) + h.torque(SIDES["rh"])))


def compare(h: History, measured: Measured, max_shift_s: float = MAX_SHIFT_S) -> Comparison:
    """Simulation against measurement, aligned on the event: the first rise of the torque
    (``first_rise_s``) on either time axis, then by least RMS within +-max_shift_s.

    The peak-time shift counts each peak from its own first rise; one beyond the fine
    alignment's window, or a best alignment at the window's edge, means the two traces
    are not of the same event, and is refused (``NotComparable``) rather than reported."""
    measured, clock = rebased(measured)
    rise_m, rise_s = rise_offset_s(h, measured)
    offset = rise_m - rise_s
    t_sim = h.t + offset
    check_time_axes(t_sim + clock, measured.time_s + clock, measured.source)
    rec = transducer_record(measured)
    check_one_event(h, rec, clock)
    skew = check_one_clock(h, rec, clock)
    sims = [h.torque(elem) for elem in SIDES.values()]
    meas = [getattr(measured, f"{side}_nm") for side in SIDES]
    shared = shared_shift(t_sim, sims, measured.time_s, meas, max_shift_s)
    sides = {}
    for (side, elem), y_sim, y_meas in zip(SIDES.items(), sims, meas):
        c = compare_side(t_sim, y_sim, measured.time_s, y_meas, max_shift_s, shift_s=shared)
        _check_same_event(c, side, measured.source, clock + rise_m, max_shift_s, _step(measured.time_s))
        sides[side] = dataclasses.replace(c, alignment_shift_s=clock + offset + c.alignment_shift_s)
    return Comparison(sides, clock + rise_m, rise_s, skew)


def rebased(measured: Measured) -> tuple[Measured, float]:
    """(the record with its time counted from its first sample, that sample's time): a
    logger's absolute clock (10^12 s: float64 steps of 1.2e-4 s) would round every time
    computed on it, and a fitted time shift could not move by less than that."""
    clock = float(measured.time_s[0])
    return dataclasses.replace(measured, time_s=measured.time_s - clock), clock


def transducer_record(measured: Measured) -> Measured:
    """The record as a 1 kHz transducer takes it (``history.wft_record``, each side): what
    the first rises and the event count read, a dense DAQ record filtered once for all."""
    t, lh = wft_record(measured.time_s, measured.lh_nm)
    return dataclasses.replace(measured, time_s=t, lh_nm=lh, rh_nm=wft_record(measured.time_s, measured.rh_nm)[1])


SKEW_LIMIT_S = 4e-3  # measured RH - LH first rises this far from the simulation's: a skewed channel
SKEW_LIMIT_SAMPLES = 3  # (or this many of the record's samples, if coarser)


def check_one_clock(h: History, measured: Measured, clock_s: float = 0.0) -> tuple[float, float]:
    """(measured, simulated) RH - LH first-rise time; refuse (``NotComparable``) when the
    two differ by more than a model's error moves them.

    Both transducers are read by one logger on one clock, and the clutch starts both
    sides' torque at once: the first rise of each side is where the model's timing is
    surest (halving or doubling one side's halfshaft or tyre stiffness moved the RH - LH
    difference by under 2 ms, while each side's least-RMS shift moved by up to 12 ms).
    A channel delayed against the other (a skewed channel, a splice of two runs) shows
    there, and no one alignment of both sides could make it a match."""
    m = [first_rise_s(measured.time_s, getattr(measured, f"{side}_nm")) for side in SIDES]
    s = [first_rise_s(h.t, h.torque(elem)) for elem in SIDES.values()]
    dm, ds = m[1] - m[0], s[1] - s[0]
    limit = max(SKEW_LIMIT_S, SKEW_LIMIT_SAMPLES * _step(measured.time_s))
    if abs(dm - ds) > limit:
        raise NotComparable(
            f"{measured.source}: the RH torque's first rise comes {dm * 1e3:+.1f} ms from the LH's "
            f"(at {clock_s + m[0]:.4f} s), the simulation's {ds * 1e3:+.1f} ms: {abs(dm - ds) * 1e3:.1f} ms apart, "
            f"more than the {limit * 1e3:.0f} ms a model's error moves them; both sides are one clock and one "
            f"event, so one channel is delayed against the other (a skewed channel, or a splice of two runs?): "
            f"not compared")
    return dm, ds


def _check_same_event(c: SideComparison, side: str, source: str, rise_m: float, window_s: float, dt: float) -> None:
    where = (f"{source}: {side.upper()}: the measured trace's first rise is at {rise_m:.4f} s on its time axis and "
             f"its peak {c.peak_measured_nm:.0f} N m")
    if c.peak_measured_nm * c.peak_simulated_nm < 0:  # main aligned a mirrored trace and reported +200 %
        raise NotComparable(f"{where}, the simulated peak {c.peak_simulated_nm:+.0f} N m: of opposite sign, so not "
                            f"the same event (is the transducer's sign the other way round, or the gear?)")
    if abs(c.peak_time_shift_s) > window_s:
        raise NotComparable(f"{where}; the simulated peak ({c.peak_simulated_nm:.0f} N m) comes "
                            f"{c.peak_time_shift_s:+.3f} s from it, counted from each first rise: beyond the "
                            f"+-{window_s:g} s alignment window, so not the same event (a measurement of another "
                            f"manoeuvre, or a second event in the record?)")
    if abs(c.alignment_shift_s) >= window_s - max(dt, 1e-3):
        raise NotComparable(f"{where}; the least-RMS alignment lies at the edge of the +-{window_s:g} s window "
                            f"({c.alignment_shift_s:+.3f} s after the first rises are aligned): the traces do not "
                            f"line up, so not the same event")


def report_text(c: Comparison) -> str:
    head = f"{'':<40} {'LH':>12} {'RH':>12}"
    rows = [f"aligned on the torque's first rise ({RISE_FRACTION:.0%} of its crest): measured at "
            f"{c.rise_measured_s:.4f} s, simulated at {c.rise_simulated_s:.4f} s on their own time axes", "",
            head, "-" * len(head)]
    fields = [
        ("peak measured [N m]", "peak_measured_nm", "{:.1f}"),
        ("peak simulated [N m]", "peak_simulated_nm", "{:.1f}"),
        ("peak error [N m]", "peak_error_nm", "{:+.1f}"),
        ("peak error [%]", "peak_error_pct", "{:+.2f}"),
        ("peak-time shift sim - meas [s]", "peak_time_shift_s", "{:+.4f}"),
        ("ring frequency measured [Hz]", "ring_frequency_measured_hz", "{:.2f}"),
        ("ring frequency simulated [Hz]", "ring_frequency_simulated_hz", "{:.2f}"),
        (f"FFT peak over {FFT_WINDOW_S:g} s, measured [Hz]", "fft_peak_measured_hz", "{:.2f}"),
        (f"FFT peak over {FFT_WINDOW_S:g} s, simulated [Hz]", "fft_peak_simulated_hz", "{:.2f}"),
        ("alignment shift, LH and RH as one [s]", "alignment_shift_s", "{:+.4f}"),
        ("RMS error after alignment [N m]", "rms_error_nm", "{:.1f}"),
        ("this side's own best shift - that [s]", "alignment_residual_s", "{:+.4f}"),
    ]
    for label, key, fmt in fields:
        lh, rh = (getattr(c.sides[side], key) for side in ("lh", "rh"))
        if key == "alignment_residual_s":  # 1e-9 s of parabola is no "-0.0000"
            lh, rh = round(lh, 4) + 0.0, round(rh, 4) + 0.0
        rows.append(f"{label:<40} {fmt.format(lh):>12} {fmt.format(rh):>12}")
    dm, ds = c.rh_minus_lh_rise_s
    rows.append(f"(peak times counted from each trace's first rise; ring: the 1.5 cycles after the peak; "
                f"FFT: over the {FFT_WINDOW_S:g} s after it)")
    rows.append(f"RH first rise - LH first rise: measured {dm * 1e3:+.1f} ms, simulated {ds * 1e3:+.1f} ms "
                f"(one clock: LH and RH are aligned by one shift)")
    return "\n".join(rows)
