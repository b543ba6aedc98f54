"""Time histories of a run, and what engineers read off them (peaks, frequencies)."""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .layout import ELEMENTS, Layout, layout_of

if TYPE_CHECKING:
    from .description import Description
    from .params import VehicleModel

# the reference driveline's channels and peak rows (a History knows its own: History.layout)
PEAK_ROWS = tuple(e.name for e in ELEMENTS) + ("clutch",)
FFT_WINDOW_S = 1.5  # fft_peak_hz: the window after the peak


def channel_names() -> list[str]:
    """The record channels of the reference driveline."""
    from .layout import _REF

    return list(layout_of(_REF).channels)


CHANNELS = channel_names()


@dataclass(frozen=True)
class Peak:
    element: str
    torque_nm: float  # signed value of largest magnitude
    time_s: float


def peak_of(peaks: np.ndarray, peak_rows: tuple[str, ...], element: str) -> Peak:
    """The signed torque of largest magnitude of ``element`` (one of ``peak_rows``, the
    layout's peak-table rows) in a kernel peak table, and its time."""
    try:
        row = peaks[peak_rows.index(element)]
    except ValueError:
        raise KeyError(f"no element {element!r} with a peak (have: {', '.join(peak_rows)})") from None
    if abs(row[0]) >= abs(row[2]):
        return Peak(element, float(row[0]), float(row[1]))
    return Peak(element, float(row[2]), float(row[3]))


@dataclass(frozen=True)
class History:
    data: np.ndarray  # (samples, channels): columns = History.channels (the layout of its driveline)
    peaks: np.ndarray  # kernel peak table, every step: rows PEAK_ROWS; max, t_max, min, t_min
    lockup_time_s: float | None  # last slip->stick transition, if stuck at the end
    breakaways: int  # stick->slip transitions after a lock-up
    step_s: float
    params: "VehicleModel"
    gear: str
    integrator: str = "rk4"
    description: "Description | None" = None  # the driveline simulated (None: the parameter set's)
    # the data's columns when a run recorded fewer than its layout's channels (a sweep's
    # Simulator(record_channels="series"): layout.series_channels); None: all of them
    columns: tuple[str, ...] | None = None

    # -- raw access --------------------------------------------------------------------
    @property
    def driveline(self) -> "Description":
        if self.description is not None:
            return self.description
        from .plant import describe

        return describe(self.params, self.gear)

    @property
    def layout(self) -> Layout:
        return layout_of(self.driveline)

    @property
    def channels(self) -> tuple[str, ...]:
        """The names of the data's columns."""
        return self.layout.channels if self.columns is None else self.columns

    @property
    def t(self) -> np.ndarray:
        return self.data[:, 0]

    def channel(self, name: str) -> np.ndarray:
        try:
            j = self.layout.channel(name) if self.columns is None else self.columns.index(name)
        except (KeyError, ValueError):
            only = "" if self.columns is None else " (this run recorded only its series channels)"
            raise KeyError(f"no channel {name!r}{only}; see History.channels") from None
        return self.data[:, j]

    def torque(self, element: str) -> np.ndarray:
        return self.channel(f"torque_{element}_nm")

    def deflection(self, element: str) -> np.ndarray:
        return self.channel(f"deflection_{element}_rad")

    def speed(self, inertia: str) -> np.ndarray:
        return self.channel(f"speed_{inertia}_rad_s")

    # -- what the engineer reads ------------------------------------------------------------
    @property
    def peak_rows(self) -> tuple[str, ...]:
        return self.layout.peak_rows

    def peak(self, element: str) -> Peak:
        """Largest-magnitude torque over every 10 us step (not just recorded samples)."""
        return peak_of(self.peaks, self.peak_rows, element)

    def peak_table(self) -> list[Peak]:
        return [self.peak(name) for name in self.peak_rows]

    def wheel_speed_final_rad_s(self) -> tuple[float, float]:
        d = self.driveline
        return (float(self.speed(d.inertia_names[d.road.a])[-1]), float(self.speed(d.inertia_names[d.road.b])[-1]))

    # the two frequency readings (one meaning per name, in every command and table):
    def ring_frequency_hz(self, element: str) -> float:
        """Frequency of the ringing after the peak: the first 1.5 cycles after the crest of
        the torque as a 1 kHz wheel-force transducer records it (``wft_reading``)."""
        return self.wft_reading(element)[1]

    def fft_peak_hz(self, element: str, window_s: float = FFT_WINDOW_S) -> float:
        """Largest FFT peak of the torque over ``window_s`` after its peak (``fft_peak_hz``)."""
        return fft_peak_hz(self.t, self.torque(element), window_s)

    def wft_reading(self, element: str) -> tuple[float, float]:
        """(peak, ring frequency) of an element torque read as off a wheel-force transducer
        (``wft_read``), as the measured car's targets, ``validate`` and ``calibrate`` read."""
        return wft_read(self.t, self.torque(element))

    def energy_balance(self) -> dict[str, float]:
        """Engine work against kinetic + elastic energy + losses (J), at the end. Every
        energy channel of the description counts: an element booking its losses on its
        own (``energy_<name>_j``) appears as ``<name>_loss_j``."""
        if self.columns is not None:
            raise ValueError("energy_balance needs every channel (angles, deflections): this run recorded only "
                             "its series channels (record_channels='series')")
        d = self.driveline
        lay = layout_of(d)
        x_end, x0 = self.data[-1], self.data[0]
        J = d.inertia_kg_m2
        w0 = lay.channel(f"speed_{d.inertia_names[0]}_rad_s")
        slip = lay.road_law == "tyre_road"
        m_side = 0.5 * self.params.vehicle.mass_kg if slip else 0.0  # else inside J10
        veh = lay.channel("vehicle_speed_lh_m_s")

        def ke(row: np.ndarray) -> float:
            rot = 0.5 * float(np.sum(J * row[w0:w0 + d.n_dof] ** 2))
            return rot + 0.5 * m_side * float(np.sum(row[veh:veh + 2] ** 2))

        def en(name: str) -> float:
            i = lay.channel(name)
            return float(x_end[i] - x0[i])

        out = {
            "engine_work_j": en("energy_engine_j"),
            "kinetic_change_j": ke(x_end) - ke(x0),
            "elastic_change_j": elastic_energy_of(d, lay, x_end) - elastic_energy_of(d, lay, x0),
            "clutch_slip_loss_j": en("energy_clutch_slip_j"),
            "damping_loss_j": en("energy_damping_j") if "energy_damping_j" in lay.channels else 0.0,
            "road_loss_j": en("energy_road_j"),
            # slip losses in the contact patches (and the little energy left in the treads)
            "tyre_contact_loss_j": en("energy_tyre_contact_j"),
        }
        for e in d.couplings:
            if e.own_loss:
                out[f"{e.name}_loss_j"] = en(f"energy_{e.name}_j")
        heat = None
        if d.thermal is not None:  # the slip energy is the clutch's heat: stored in its bodies, or gone to ambient
            from .thermal import heat_balance

            heat = heat_balance(self)
            del out["clutch_slip_loss_j"]
            out["clutch_heat_stored_j"] = heat["heat_stored_j"]
            out["clutch_heat_to_ambient_j"] = heat["heat_to_ambient_j"]
        sinks = sum(v for k, v in out.items() if k != "engine_work_j")
        out["residual_j"] = out["engine_work_j"] - sinks
        out["relative_residual"] = out["residual_j"] / abs(out["engine_work_j"]) if out["engine_work_j"] else math.nan
        if heat is not None:
            out["clutch_slip_energy_j"] = heat["slip_energy_j"]  # not a sink of its own: the heat above
        return out

    # -- export ---------------------------------------------------------------------------
    def write_csv(self, path: str | Path) -> Path:
        path = Path(path)
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(self.channels)  # this run's driveline (a kerb, a thermal clutch: more columns)
            w.writerows(np.round(self.data, 9).tolist())
        return path

    def write_parquet(self, path: str | Path) -> Path:
        """Every channel as a Parquet table: the CSV's columns at full precision, byte-stream
        split and zstd (the nominal run: 19 MB against the CSV's 50 MB, written in a fifth of
        its time; pyarrow's default dictionary encoding gave 32 MB, slower, on these floats)."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        path = Path(path)
        pq.write_table(pa.table({name: self.data[:, j] for j, name in enumerate(self.channels)}), path,
                       compression="zstd", use_dictionary=False, use_byte_stream_split=True)
        return path

    def summary(self) -> dict:
        """The JSON-shaped summary of a run (see the CLI's ``simulate --json``)."""
        lh, rh = self.wheel_speed_final_rad_s()
        peaks = self.peak_table()
        return {
            "integrator": self.integrator,
            "step_s": self.step_s,
            "peak_torque_nm": {p.element: p.torque_nm for p in peaks},
            "peak_time_s": {p.element: p.time_s for p in peaks},
            "wheel_speed_final_rad_s": {"lh": lh, "rh": rh},
            "engine_speed_final_rpm": float(self.speed("J1")[-1] * 60 / (2 * math.pi)),
            "clutch_lockup_time_s": self.lockup_time_s,
            "clutch_breakaways_after_lockup": self.breakaways,
            # ring: 1.5 cycles after the crest; FFT: over FFT_WINDOW_S after the peak, where
            # the slip plateau and its fall after the lock-up dominate (docs/calibration.md)
            "ring_frequency_hz": {
                "driveshaft_lh": self.ring_frequency_hz("driveshaft_lh"),
                "driveshaft_rh": self.ring_frequency_hz("driveshaft_rh"),
            },
            "fft_peak_hz": {
                "driveshaft_lh": self.fft_peak_hz("driveshaft_lh"),
                "driveshaft_rh": self.fft_peak_hz("driveshaft_rh"),
            },
            "fft_window_s": FFT_WINDOW_S,
        } | self._thermal_summary()

    def _thermal_summary(self) -> dict:
        """A thermal clutch's temperatures and heat balance (without one: the temperatures null)."""
        from .thermal import BODIES, heat_balance, temperatures

        if self.driveline.thermal is None:
            return {"clutch_temperatures_c": {b: {"start_c": None, "peak_c": None, "final_c": None} for b in BODIES}}
        return {"clutch_temperatures_c": temperatures(self), "clutch_heat_j": heat_balance(self)}


def elastic_energy_of(desc: "Description", lay: Layout, row: np.ndarray) -> float:
    """Spring energy stored in every coupling at the deflections of a record row."""
    i0 = lay.channel(f"deflection_{desc.couplings[0].name}_rad")
    return sum(e.coupling_law.energy(float(row[i0 + i]), e.values) for i, e in enumerate(desc.couplings))


def elastic_energy(params: "VehicleModel", gear: str, deflections: np.ndarray) -> float:
    """Spring energy stored at given coupling deflections (dead bands and damper stages)."""
    from .description import structure

    d = structure(params, gear)
    return sum(e.coupling_law.energy(float(x), e.values) for e, x in zip(d.couplings, deflections))


def dominant_frequency_hz(t: np.ndarray, y: np.ndarray, t0: float, t1: float) -> float:
    """Frequency of the largest FFT peak of y over [t0, t1] (detrended, Hann, zero-padded)."""
    sel = (t >= t0) & (t <= t1)
    ts, ys = t[sel], y[sel]
    if ts.size < 16:
        return math.nan
    dt = float(np.median(np.diff(ts)))
    ys = ys - np.polyval(np.polyfit(ts, ys, 1), ts)
    n = ts.size
    nfft = 1 << int(math.ceil(math.log2(n * 8)))
    spec = np.abs(np.fft.rfft(ys * np.hanning(n), nfft))
    f = np.fft.rfftfreq(nfft, dt)
    spec[f < 0.5] = 0.0  # ignore what is left of the trend
    k = int(np.argmax(spec))
    if 0 < k < spec.size - 1:  # parabolic interpolation of the peak bin
        a, b, c = spec[k - 1], spec[k], spec[k + 1]
        denom = a - 2 * b + c
        shift = 0.5 * (a - c) / denom if denom != 0 else 0.0
        return float((k + shift) * (f[1] - f[0]))
    return float(f[k])


def fft_window(t: np.ndarray, y: np.ndarray, window_s: float = FFT_WINDOW_S) -> tuple[float, float]:
    """The window ``fft_peak_hz`` reads: ``window_s`` after the trace's peak (largest-magnitude sample)."""
    t_peak = float(t[int(np.argmax(np.abs(y)))])
    return t_peak, t_peak + window_s


def fft_peak_hz(t: np.ndarray, y: np.ndarray, window_s: float = FFT_WINDOW_S) -> float:
    """Largest FFT peak of a trace over ``window_s`` after its peak (largest-magnitude sample)."""
    return dominant_frequency_hz(t, y, *fft_window(t, y, window_s))


def oscillation_frequency_hz(t: np.ndarray, y: np.ndarray, t0: float, sign: float = 1.0, half_cycles: int = 3,
                             cutoff_hz: float = 25.0, min_prominence: float = 0.02) -> float:
    """Frequency of the oscillation that follows the crest at t0, from its first
    ``half_cycles`` half-periods (crest, trough, crest, ...), as an engineer reads a trace.

    Made to compare a measured trace with a simulated one and to be fitted to: the
    extrema are those of the trace low-passed at ``cutoff_hz`` with a prominence of at
    least ``min_prominence`` of its range (noise and lash ripple make none), each refined
    by a parabola through its three samples, so the result moves smoothly with the trace.
    """
    from .filters import low_pass
    from .peaks import find_peaks

    if t.size < 32:
        return math.nan
    dt = float(np.median(np.diff(t)))
    yf = low_pass(t, sign * y, cutoff_hz)
    lead = 0.5 / cutoff_hz  # start a little early, so that the crest at t0 is a peak
    start = int(np.searchsorted(t, t0 - lead))
    ys = yf[start:]
    if ys.size < 16:
        return math.nan
    prom = min_prominence * (float(np.ptp(ys)) or 1.0)
    crests = find_peaks(ys, prominence=prom)
    troughs = find_peaks(-ys, prominence=prom)
    crests = crests[t[start + crests] >= t0 - lead]
    if crests.size == 0:
        return math.nan
    # alternate crest, trough, crest ... from the first crest on
    ext, want_trough = [int(crests[0])], True
    for i in sorted(np.concatenate([crests, troughs])):
        if i > ext[-1] and (i in troughs) == want_trough:
            ext.append(int(i))
            want_trough = not want_trough
        if len(ext) > half_cycles:
            break
    if len(ext) < half_cycles + 1:
        return math.nan
    idx = np.array(ext)
    ym, y0, yp = ys[idx - 1], ys[idx], ys[np.minimum(idx + 1, ys.size - 1)]
    den = ym - 2 * y0 + yp
    shift = np.divide(0.5 * (ym - yp), den, out=np.zeros_like(den), where=den != 0)
    times = (idx + shift) * dt
    return float(half_cycles / (2.0 * (times[-1] - times[0])))


# -- reading a trace as off a wheel-force transducer ----------------------------------------
SMOOTH_HZ = 30.0  # traces are low-passed before their peak is read
ANTI_ALIAS_HZ = 60.0  # on the simulation before it is sampled at the measurement's times
CREST_S = 0.01  # half-width of the parabola fitted to the crest of a peak
WFT_SAMPLE_S = 1e-3  # a wheel-force transducer's sample interval, for published figures


def _low_pass(t: np.ndarray, y: np.ndarray, hz: float) -> np.ndarray:
    from .filters import low_pass

    return low_pass(t, y, hz)


def transducer_samples(h: "History", elem: str, t: np.ndarray, shift_s: float = 0.0) -> np.ndarray:
    """A simulated torque as an acquisition would record it at times ``t`` (shifted):
    anti-alias low-passed first, since the gear rattle's kHz ripple, whose phase jumps
    with every parameter change, would otherwise alias into the samples and make the
    objective rough."""
    return np.interp(t - shift_s, h.t, _low_pass(h.t, h.torque(elem), ANTI_ALIAS_HZ))


def wft_record(t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A trace as a 1 kHz wheel-force transducer records it: a denser one (a simulation,
    a fast DAQ) anti-alias low-passed and sampled every WFT_SAMPLE_S from its start; a
    record at 1 kHz or slower as it is."""
    if (t[-1] - t[0]) / (len(t) - 1) >= WFT_SAMPLE_S / 2:
        return t, y
    tk = np.arange(float(t[0]), float(t[-1]), WFT_SAMPLE_S)
    return tk, np.interp(tk, t, _low_pass(t, y, ANTI_ALIAS_HZ))


def wft_read(t: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """(peak, ring frequency) of a trace recorded as by a 1 kHz transducer (``read_trace``)."""
    return read_trace(*wft_record(t, y))


def crest_index(t: np.ndarray, y: np.ndarray) -> int:
    return int(np.argmax(np.abs(_low_pass(t, y, SMOOTH_HZ))))


def read_trace(t: np.ndarray, y: np.ndarray, near: int | None = None) -> tuple[float, float]:
    """(peak, frequency after it) of a sampled trace: how `driveline calibrate` reads a
    measured and a simulated trace alike, and the measured car's targets are read.

    The peak is the vertex of a parabola through the low-passed crest over +-CREST_S,
    unbiased by noise where the largest noisy sample is not; the frequency is that of
    the 1.5 cycles after it (``oscillation_frequency_hz``). ``near`` pins the crest to
    a sample (the measured one), so that the reading of a simulation moves smoothly with
    the parameters instead of jumping a sample at a time.
    """
    dt = float(np.median(np.diff(t)))
    ys = _low_pass(t, y, SMOOTH_HZ)
    w = max(int(round(CREST_S / dt)), 2)
    i = int(np.argmax(np.abs(ys)))
    if near is not None and abs(i - near) <= w // 2:
        i = near
    sign = float(np.sign(ys[i]) or 1.0)
    lo, hi = max(i - w, 0), min(i + w + 1, ys.size)
    c = np.polyfit(t[lo:hi] - t[i], ys[lo:hi], 2)
    t_v = -c[1] / (2 * c[0]) if c[0] * sign < 0 else 0.0
    t_v = min(max(t_v, t[lo] - t[i]), t[hi - 1] - t[i])
    return float(np.polyval(c, t_v)), oscillation_frequency_hz(t, y, float(t[i]), sign)
