"""Compare a simulation with measured wheel-torque histories (e.g. wheel force transducers)."""
from __future__ import annotations

import csv
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .history import History, dominant_frequency_hz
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
    peak_time_shift_s: float  # simulated - measured
    dominant_frequency_measured_hz: float
    dominant_frequency_simulated_hz: float
    alignment_shift_s: float  # shift applied to the simulation before the RMS
    rms_error_nm: float


@dataclass(frozen=True)
class Comparison:
    sides: dict[str, SideComparison]

    def as_dict(self) -> dict:
        return {side: asdict(c) for side, c in self.sides.items()}


def load_measured(path: str | Path) -> Measured:
    """CSV with three columns time [s], LH torque [N m], RH torque [N m]; one header row allowed.

    Parsed by pyarrow's CSV reader (a 1 MHz, 10 s DAQ file is 10 million rows); only
    when that fails does a row-by-row pass find the row to blame."""
    from .userfiles import read_text

    p = Path(path)
    text = read_text(p, "CSV file of measured data")
    first = next((ln for ln in text[:65536].splitlines() if ln.strip()), "")
    header = 1 if first and not _is_number(first.split(",")[0]) else 0
    try:
        a = _parse_csv(p, _skip_rows(text, header))
    except (ValueError, IndexError):
        _blame_row(p, text)  # raises with the row; falls through only if every row looks fine
        raise ParameterError(f"{p}: not a CSV of three numeric columns (time_s, lh_nm, rh_nm)") from None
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
    return Measured(np.ascontiguousarray(a[:, 0]), np.ascontiguousarray(a[:, 1]), np.ascontiguousarray(a[:, 2]),
                    str(p))


def _parse_csv(path: Path, skip: int) -> np.ndarray:
    """The first three columns as float64 [rows, 3], by pyarrow's multi-threaded CSV reader
    (10 million rows in seconds; numpy's loadtxt took ~10 s); ValueError on anything
    malformed."""
    import pyarrow as pa
    from pyarrow import csv as pcsv

    names = ("f0", "f1", "f2")
    try:
        table = pcsv.read_csv(
            path, read_options=pcsv.ReadOptions(skip_rows=skip, autogenerate_column_names=True),
            convert_options=pcsv.ConvertOptions(include_columns=list(names),
                                                column_types={c: pa.float64() for c in names}))
    except (pa.ArrowInvalid, pa.ArrowKeyError, KeyError) as exc:
        raise ValueError(str(exc)) from None
    out = np.empty((table.num_rows, 3))
    for j, c in enumerate(names):
        out[:, j] = table.column(c).to_numpy()
    return out


def _skip_rows(text: str, header: int) -> int:
    """Leading blank lines plus the header line (read from the start of the text only)."""
    if not header:
        return 0
    n = 0
    for ln in text[:65536].splitlines():
        n += 1
        if ln.strip():
            return n
    return n


def _blame_row(p: Path, text: str) -> None:
    from .userfiles import short

    rows = [r for r in csv.reader(text.splitlines()) if r and any(c.strip() for c in r)]
    if rows and not _is_number(rows[0][0]):
        rows = rows[1:]  # header
    for i, r in enumerate(rows, start=1):
        if len(r) < 3:
            raise ParameterError(f"{p}: data row {i}: expected 3 columns (time_s, lh_nm, rh_nm), got {len(r)}")
        try:
            [float(c) for c in r[:3]]
        except ValueError:
            raise ParameterError(f"{p}: data row {i}: not a number in {short(r[:3])}") from None


def _is_number(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


def _peak(t: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    i = int(np.argmax(np.abs(y)))
    return float(y[i]), float(t[i])


MAX_SHIFT_S = 0.2  # alignment searches +-0.2 s
MIN_OVERLAP_S = 2 * MAX_SHIFT_S


def check_time_axes(t_sim: np.ndarray, t_meas: np.ndarray, source: str = "measured data") -> None:
    """Refuse, with the reason, a measurement that cannot be compared: time in the
    wrong unit, no overlap with the simulation, or too short an overlap to align."""
    sim_span = float(t_sim[-1] - t_sim[0])
    meas_span = float(t_meas[-1] - t_meas[0])
    if meas_span > 10 * sim_span:
        hint = " (is the time column in milliseconds? it must be seconds)" if meas_span / 1000 <= 10 * sim_span else ""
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


def best_shift(t_sim: np.ndarray, y_sim: np.ndarray, t_meas: np.ndarray, y_meas: np.ndarray,
               max_shift_s: float = MAX_SHIFT_S) -> float:
    """The shift s of the simulation (sim(t - s) against meas(t)) with the least RMS
    difference, |s| <= max_shift_s, by FFT correlation on a common uniform grid (step
    = the coarser of the two sample steps), refined between grid points by a parabola."""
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
    ok = count > 15.5
    if not np.any(ok):
        return 0.0
    mse = np.where(ok, np.maximum(sq, 0.0) / np.maximum(count, 1.0), np.inf)
    j = int(np.argmin(mse))
    frac = 0.0
    if 0 < j < len(mse) - 1 and np.all(np.isfinite(mse[j - 1:j + 2])):
        y0, y1, y2 = mse[j - 1], mse[j], mse[j + 1]
        den = y0 - 2 * y1 + y2
        frac = 0.5 * (y0 - y2) / den if den > 0 else 0.0
    return float((j - k + frac) * g)


def compare_side(t_sim: np.ndarray, y_sim: np.ndarray, t_meas: np.ndarray, y_meas: np.ndarray,
                 max_shift_s: float = MAX_SHIFT_S) -> SideComparison:
    ps, ts = _peak(t_sim, y_sim)
    pm, tm = _peak(t_meas, y_meas)
    f_sim = dominant_frequency_hz(t_sim, y_sim, ts, ts + 1.5)
    # a dense DAQ record: its spectrum from cell means at the simulation's step (same band)
    dt_sim = _step(t_sim)
    if _step(t_meas) < dt_sim / 2:
        n = int(np.floor((t_meas[-1] - t_meas[0]) / dt_sim)) + 1
        yg, mg = _on_grid(t_meas, y_meas, float(t_meas[0]), dt_sim, n)
        tg = t_meas[0] + dt_sim * np.arange(n)
        f_meas = dominant_frequency_hz(tg[mg], yg[mg], tm, tm + 1.5)
    else:
        f_meas = dominant_frequency_hz(t_meas, y_meas, tm, tm + 1.5)
    best = best_shift(t_sim, y_sim, t_meas, y_meas, max_shift_s)
    sel = (t_meas - best >= t_sim[0]) & (t_meas - best <= t_sim[-1])
    ys = np.interp(t_meas[sel] - best, t_sim, y_sim)
    best_rms = float(np.sqrt(np.mean((ys - y_meas[sel]) ** 2))) if sel.sum() else math.inf
    return SideComparison(
        peak_measured_nm=pm, peak_simulated_nm=ps, peak_error_nm=ps - pm,
        peak_error_pct=(ps - pm) / abs(pm) * 100 if pm else math.nan,
        peak_time_shift_s=ts - tm,
        dominant_frequency_measured_hz=f_meas, dominant_frequency_simulated_hz=f_sim,
        alignment_shift_s=best, rms_error_nm=best_rms,
    )


def compare(h: History, measured: Measured) -> Comparison:
    check_time_axes(h.t, measured.time_s, measured.source)
    return Comparison({
        side: compare_side(h.t, h.torque(elem), measured.time_s, getattr(measured, f"{side}_nm"))
        for side, elem in SIDES.items()
    })


def report_text(c: Comparison) -> str:
    head = f"{'':<34} {'LH':>12} {'RH':>12}"
    rows = [head, "-" * len(head)]
    fields = [
        ("peak measured [N m]", "peak_measured_nm", "{:.1f}"),
        ("peak simulated [N m]", "peak_simulated_nm", "{:.1f}"),
        ("peak error [N m]", "peak_error_nm", "{:+.1f}"),
        ("peak error [%]", "peak_error_pct", "{:+.2f}"),
        ("peak-time shift sim - meas [s]", "peak_time_shift_s", "{:+.4f}"),
        ("dominant frequency measured [Hz]", "dominant_frequency_measured_hz", "{:.2f}"),
        ("dominant frequency simulated [Hz]", "dominant_frequency_simulated_hz", "{:.2f}"),
        ("alignment shift [s]", "alignment_shift_s", "{:+.4f}"),
        ("RMS error after alignment [N m]", "rms_error_nm", "{:.1f}"),
    ]
    for label, key, fmt in fields:
        rows.append(f"{label:<34} {fmt.format(getattr(c.sides['lh'], key)):>12} {fmt.format(getattr(c.sides['rh'], key)):>12}")
    return "\n".join(rows)
