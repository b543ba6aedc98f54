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
    """CSV with three columns time [s], LH torque [N m], RH torque [N m]; one header row allowed."""
    p = Path(path)
    try:
        lines = list(csv.reader(p.read_text().splitlines()))
    except OSError as exc:
        raise ParameterError(f"{p}: cannot read measured data ({exc.strerror})") from None
    rows = [r for r in lines if r and any(c.strip() for c in r)]
    if rows and not _is_number(rows[0][0]):
        rows = rows[1:]  # header
    data = []
    for i, r in enumerate(rows, start=1):
        if len(r) < 3:
            raise ParameterError(f"{p}: data row {i}: expected 3 columns (time_s, lh_nm, rh_nm), got {len(r)}")
        try:
            vals = [float(c) for c in r[:3]]
        except ValueError:
            raise ParameterError(f"{p}: data row {i}: not a number in {r[:3]}") from None
        if not all(math.isfinite(v) for v in vals):
            raise ParameterError(f"{p}: data row {i}: non-finite value in {r[:3]}")
        data.append(vals)
    if len(data) < 16:
        raise ParameterError(f"{p}: need at least 16 samples, got {len(data)}")
    a = np.array(data)
    if np.any(np.diff(a[:, 0]) <= 0):
        raise ParameterError(f"{p}: time column must be strictly increasing")
    return Measured(a[:, 0], a[:, 1], a[:, 2], str(p))


def _is_number(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


def _peak(t: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    i = int(np.argmax(np.abs(y)))
    return float(y[i]), float(t[i])


def compare_side(t_sim: np.ndarray, y_sim: np.ndarray, t_meas: np.ndarray, y_meas: np.ndarray,
                 max_shift_s: float = 0.2) -> SideComparison:
    ps, ts = _peak(t_sim, y_sim)
    pm, tm = _peak(t_meas, y_meas)
    f_sim = dominant_frequency_hz(t_sim, y_sim, ts, ts + 1.5)
    f_meas = dominant_frequency_hz(t_meas, y_meas, tm, tm + 1.5)
    # alignment: the time shift of the simulation that best matches the measurement
    dt = float(np.median(np.diff(t_meas)))
    shifts = np.arange(-max_shift_s, max_shift_s + dt / 2, dt)
    best, best_rms = 0.0, math.inf
    for s in shifts:
        sel = (t_meas - s >= t_sim[0]) & (t_meas - s <= t_sim[-1])
        if sel.sum() < 16:
            continue
        ys = np.interp(t_meas[sel] - s, t_sim, y_sim)
        rms = float(np.sqrt(np.mean((ys - y_meas[sel]) ** 2)))
        if rms < best_rms:
            best, best_rms = float(s), rms
    return SideComparison(
        peak_measured_nm=pm, peak_simulated_nm=ps, peak_error_nm=ps - pm,
        peak_error_pct=(ps - pm) / abs(pm) * 100 if pm else math.nan,
        peak_time_shift_s=ts - tm,
        dominant_frequency_measured_hz=f_meas, dominant_frequency_simulated_hz=f_sim,
        alignment_shift_s=best, rms_error_nm=best_rms,
    )


def compare(h: History, measured: Measured) -> Comparison:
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
