"""Fitting parameters to a measurement: least squares (scipy.optimize.least_squares)
of named parameter keys, with uncertainties from the Jacobian at the solution.

Two objectives share the machinery:
  * :class:`TraceObjective` - a measured wheel-torque CSV (what `driveline validate`
    reads): the aligned LH/RH time histories, their peaks and the frequency of the
    oscillation after the peak. The time offset between measurement and simulation is
    fitted with the parameters (it is not known to better than a sample or two);
  * :class:`TargetObjective` - published summary figures only (peak torques, frequency),
    how the built-in measured car was derived from the study's test-car figures.

Every variable is scaled by its start value, so the optimiser sees numbers near 1.
"""
from __future__ import annotations

import difflib
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
from scipy.optimize import least_squares

from .history import WFT_SAMPLE_S, History, crest_index, read_trace, transducer_samples, wft_record
from .params import ParameterError, VehicleModel, to_dict
from .scenario import Scenario
from .validation import (Measured, check_one_clock, check_one_event, first_rise_s, rebased, shared_shift,
                         transducer_record)

SIDES = (("lh", "driveshaft_lh"), ("rh", "driveshaft_rh"))
DIFF_STEP = 2e-3  # relative finite-difference step: well above the integrator's noise floor
DEFAULT_SPAN = 4.0  # default bounds: start / 4 .. start x 4
RECORD_S = 1e-4  # simulation record: fine enough that sampling it adds no error
BOOTSTRAP_REPLICAS = 200  # pseudo-measurements behind each fit's 1-sigma
AR_MAX_ORDER = 30  # of the residual's noise model
MIN_EXPLAINED = 0.5  # a fit explaining less of a side's variance than this is no fit


class FitError(ValueError):
    """A fit that cannot start or did not converge; the message says which and why."""


# -- which parameters --------------------------------------------------------------------
@dataclass(frozen=True)
class FitKey:
    key: str  # dotted parameter key
    start: float
    lower: float
    upper: float

    @property
    def scale(self) -> float:
        return abs(self.start) if self.start != 0 else 1.0


def _lookup(params: VehicleModel, key: str) -> Any:
    node: Any = to_dict(params)
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            raise KeyError(key)
        node = node[part]
    return node


def _scalar_keys(node: Any, prefix: str = "") -> list[str]:
    if isinstance(node, dict):
        return [k for name, v in node.items() for k in _scalar_keys(v, f"{prefix}{name}.")]
    return [prefix.rstrip(".")] if isinstance(node, float) else []


def parse_fit_keys(params: VehicleModel, keys: Sequence[str], bounds: Sequence[str] = ()) -> list[FitKey]:
    """Validate ``--fit`` keys and ``--bounds KEY=LO:HI``; errors name the key."""
    if not keys:
        raise FitError("--fit: name at least one parameter key")
    out: dict[str, FitKey] = {}
    for key in keys:
        if key in out:
            raise FitError(f"--fit: {key!r} is named twice")
        try:
            v = _lookup(params, key)
        except KeyError:
            near = difflib.get_close_matches(key, _scalar_keys(to_dict(params)), n=1)
            hint = f"; did you mean {near[0]!r}?" if near else ""
            raise FitError(f"--fit: unknown parameter key {key!r}{hint}") from None
        if isinstance(v, dict):
            raise FitError(f"--fit: {key!r} is a section, not a parameter")
        if v is None:
            raise FitError(f"--fit: {key!r} has no value in this parameter set (null); set one to fit it")
        if isinstance(v, bool) or not isinstance(v, float):
            kind = "a list" if isinstance(v, list) else "a whole number" if isinstance(v, int) else "not a number"
            raise FitError(f"--fit: {key!r} is {kind}; only single real-valued parameters can be fitted")
        meta = _field_meta(key)
        check = meta.get("check", "finite")
        if check == "unit":
            lo, hi = 0.0, 1.0
        elif check in ("positive", "nonneg"):
            lo, hi = (v / DEFAULT_SPAN, v * DEFAULT_SPAN) if v > 0 else (0.0, 1.0)
        else:
            span = DEFAULT_SPAN * abs(v) if v != 0 else 1.0
            lo, hi = v - span, v + span
        if "within" in meta:  # the parameter's physical range (a friction coefficient's 0.01 .. 100)
            lo, hi = max(lo, meta["within"][0]), min(hi, meta["within"][1])
        out[key] = FitKey(key, float(v), lo, hi)
    for text in bounds:
        m = re.fullmatch(r"\s*([^=\s]+)\s*=\s*([^:]+):(.+)", text)
        if not m:
            raise FitError(f"--bounds {text!r}: expected KEY=LO:HI")
        key = m.group(1)
        if key not in out:
            raise FitError(f"--bounds {text!r}: {key!r} is not one of the --fit keys")
        try:
            lo, hi = float(m.group(2)), float(m.group(3))
        except ValueError:
            raise FitError(f"--bounds {text!r}: LO and HI must be numbers") from None
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise FitError(f"--bounds {text!r}: need finite LO < HI")
        start = out[key].start
        if not lo <= start <= hi:
            raise FitError(f"--bounds {text!r}: the start value {start:g} of {key} lies outside")
        out[key] = FitKey(key, start, lo, hi)
    return list(out.values())


def _field_meta(key: str) -> dict:
    """The validation metadata (check: positive, unit, ...; within) of a dotted parameter key."""
    import dataclasses
    import typing

    cls: Any = VehicleModel
    parts = key.split(".")
    for part in parts[:-1]:
        hint = typing.get_type_hints(cls)[part]
        cls = next((h for h in typing.get_args(hint) if dataclasses.is_dataclass(h)), hint)
    f = {f.name: f for f in dataclasses.fields(cls)}[parts[-1]]
    return dict(f.metadata)


def apply(params: VehicleModel, keys: Sequence[FitKey], values: Sequence[float]) -> VehicleModel:
    try:
        return params.replace({k.key: float(v) for k, v in zip(keys, values)})
    except ParameterError as exc:
        trial = ", ".join(f"{k.key}={v:.6g}" for k, v in zip(keys, values))
        raise FitError(f"trial values {trial} are not a valid parameter set ({exc}); narrow --bounds") from None


# -- objectives ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Extra:
    """A fitted variable that is not a vehicle parameter (e.g. the time offset)."""

    name: str
    start: float
    lower: float
    upper: float
    scale: float
    clock_s: float = 0.0  # added to show it on the user's clock (the fit runs on the record's re-based one)


class TraceObjective:
    """Measured LH/RH wheel torques: aligned histories, peaks, ring frequency.

    Residuals, each side: the history error at every measured sample over the peak
    magnitude and sqrt(samples) (their squares sum to (RMS / peak)^2); the relative
    error of the peak; the relative error of the ring frequency after it. Peak and ring
    are read off both traces alike (``read_trace``), the simulation sampled at the
    measured times. The samples are those of the record as a 1 kHz transducer takes it
    (``history.wft_record``: a denser DAQ record anti-alias filtered and sampled), from
    PRE_RISE_S before the torque's first rise on, so a record's own clock (a logger's
    absolute time, a node idling for seconds) does not matter; its times are counted from
    its first sample (``validation.rebased``: 10^12 s would round every time to 1.2e-4 s).
    The time offset between the two is fitted as well, about the first-rise alignment.
    """

    PEAK_WEIGHT = 1.0  # on the relative peak error, as on (RMS / peak) of the history
    FREQUENCY_WEIGHT = 1.0  # on the relative ring-frequency error
    PRE_RISE_S = 0.25  # samples kept before the first rise: the alignment window and a margin
    SIM_LEAD_S = 1.0  # the scenario's own first rise comes within this of its start

    def __init__(self, measured: Measured, max_shift_s: float = 0.2) -> None:
        self.measured = measured  # on the user's clock (the plot); the fit runs on self.rebased's
        self.rebased, self.clock_s = rebased(measured)
        self.max_shift_s = max_shift_s
        t_rel = self.rebased.time_s
        self.rise_measured_s = first_rise_s(t_rel, measured.lh_nm + measured.rh_nm)
        keep = t_rel >= self.rise_measured_s - self.PRE_RISE_S
        t_all = t_rel[keep]
        self.meas = {}
        for side, _ in SIDES:
            self.t, self.meas[side] = wft_record(t_all, getattr(measured, f"{side}_nm")[keep])
        self.crest = {side: crest_index(self.t, self.meas[side]) for side, _ in SIDES}
        self.read_meas = {side: read_trace(self.t, self.meas[side]) for side, _ in SIDES}
        for side, _ in SIDES:
            if self.read_meas[side][0] == 0.0:
                raise FitError(f"{measured.source}: the {side.upper()} torque is zero throughout")
        self.rise_simulated_s: float | None = None
        self.extras: tuple[Extra, ...] = ()

    def duration_s(self) -> float:
        """Simulated time the fit needs: up to the record's end, from the simulation's own
        first rise (a first guess before ``start`` has seen one)."""
        after = float(self.t[-1]) - self.rise_measured_s
        lead = self.SIM_LEAD_S if self.rise_simulated_s is None else self.rise_simulated_s
        return lead + after + self.max_shift_s + 0.05

    def start(self, h: History) -> None:
        """Initial alignment from the start simulation: first rises, then least RMS (as `validate`)."""
        rec = transducer_record(self.rebased)
        check_one_event(h, rec, self.clock_s)
        check_one_clock(h, rec, self.clock_s)
        self.rise_simulated_s = first_rise_s(h.t, h.torque("driveshaft_lh") + h.torque("driveshaft_rh"))
        offset = self.rise_measured_s - self.rise_simulated_s
        s0 = offset + shared_shift(h.t + offset, [h.torque(elem) for _, elem in SIDES], self.t,
                                   [self.meas[side] for side, _ in SIDES], self.max_shift_s)
        self.extras = (Extra("time_shift_s", s0, s0 - 0.05, s0 + 0.05, 0.01, self.clock_s),)

    def _read(self, h: History, extra: Sequence[float]) -> list[tuple[str, np.ndarray, tuple[float, float]]]:
        """Per side: the simulation at the measured times and its (peak, ring) reading."""
        out = []
        for side, elem in SIDES:
            y_sim = transducer_samples(h, elem, self.t, extra[0])
            out.append((side, y_sim, read_trace(self.t, y_sim, self.crest[side])))
        return out

    def residuals(self, h: History, extra: Sequence[float]) -> np.ndarray:
        return self._vector(self._read(h, extra), {side: (self.meas[side], self.read_meas[side]) for side, _ in SIDES})

    def _vector(self, sims, meas: dict[str, tuple[np.ndarray, tuple[float, float]]]) -> np.ndarray:
        """The residual vector of simulated against measured (trace, (peak, ring)) per side."""
        n = self.t.size
        parts = []
        for side, y_sim, (ps, fs) in sims:
            y_meas, (pm, fm) = meas[side]
            scale_pm, scale_fm = self.read_meas[side]  # fixed normalisation
            parts.append((y_sim - y_meas) / (abs(scale_pm) * math.sqrt(n)))
            parts.append([self.PEAK_WEIGHT * (ps - pm) / abs(scale_pm)])
            if math.isfinite(scale_fm):
                ok = math.isfinite(fs) and math.isfinite(fm)
                parts.append([self.FREQUENCY_WEIGHT * ((fs - fm) / scale_fm if ok else 1.0)])
        return np.concatenate([np.ravel(p) for p in parts])

    def resampled_residuals(self, h: History, extra: Sequence[float], n_fitted: int,
                            replicas: int = BOOTSTRAP_REPLICAS, seed: int = 0) -> np.ndarray:
        """Residual vectors at the fit for pseudo-measurements: the fitted simulation plus
        noise like the fit's own residual trace (``NoiseModel``: its variance and its
        correlation in time), the peak and ring read again off each."""
        rng = np.random.default_rng(seed)
        sims = self._read(h, extra)
        noise = {side: NoiseModel.of(self.meas[side] - y_sim) for side, y_sim, _ in sims}
        dof = math.sqrt(2 * self.t.size / max(2 * self.t.size - n_fitted, 1))
        out = []
        for _ in range(replicas):
            pseudo = {}
            for side, y_sim, _ in sims:
                y = y_sim + dof * noise[side].sample(self.t.size, rng)
                pseudo[side] = (y, read_trace(self.t, y))
            # a ring the noise hides is no sample of its spread; one the record is too short to
            # hold (no ring read off the measurement either) is not in the residual at all
            if all(math.isfinite(v) or not math.isfinite(self.read_meas[side][k])
                   for side, (_, reading) in pseudo.items() for k, v in enumerate(reading)):
                out.append(self._vector(sims, pseudo))
        if len(out) < replicas // 2:
            raise FitError(f"the peak or ring frequency cannot be read off {replicas - len(out)} of {replicas} "
                           f"noisy copies of the fitted trace: the measurement is too noisy for a sigma")
        return np.array(out)

    def explained(self, h: History, extra: Sequence[float]) -> dict[str, tuple[float, float, float]]:
        """Per side: (fraction of the measured trace's variance the simulation explains,
        RMS error, the trace's own RMS about its mean)."""
        out = {}
        for side, y_sim, _ in self._read(h, extra):
            y = self.meas[side]
            rms_err = float(np.sqrt(np.mean((y_sim - y) ** 2)))
            rms_own = float(np.std(y))
            out[side] = (1.0 - (rms_err / rms_own) ** 2 if rms_own > 0 else -math.inf, rms_err, rms_own)
        return out

    def metrics(self, h: History, extra: Sequence[float]) -> dict[str, dict[str, float]]:
        out = {}
        for side, y_sim, (ps, fs) in self._read(h, extra):
            pm, fm = self.read_meas[side]
            out[side] = {"peak_measured_nm": pm, "peak_simulated_nm": ps, "ring_frequency_measured_hz": fm,
                         "ring_frequency_simulated_hz": fs,
                         "rms_error_nm": float(np.sqrt(np.mean((y_sim - self.meas[side]) ** 2)))}
        return out


class TargetObjective:
    """Published figures only: LH/RH peak torque and the ring frequency after the peak,
    read off the simulation as off a wheel-force transducer's 1 kHz record (``read_trace``)."""

    extras: tuple[Extra, ...] = ()

    def __init__(self, peak_lh_nm: float, peak_rh_nm: float, frequency_hz: float, duration_s: float = 1.0) -> None:
        self.peaks = {"lh": peak_lh_nm, "rh": peak_rh_nm}
        self.frequency_hz = frequency_hz
        self._duration_s = duration_s
        self.t = np.arange(0.0, duration_s, WFT_SAMPLE_S)

    def duration_s(self) -> float:
        return self._duration_s

    def start(self, h: History) -> None:
        pass

    def metrics(self, h: History, extra: Sequence[float] = ()) -> dict[str, dict[str, float]]:
        out = {}
        for side, elem in SIDES:
            ps, fs = read_trace(self.t, transducer_samples(h, elem, self.t))
            out[side] = {"peak_measured_nm": self.peaks[side], "peak_simulated_nm": ps,
                         "ring_frequency_measured_hz": self.frequency_hz, "ring_frequency_simulated_hz": fs}
        return out

    def residuals(self, h: History, extra: Sequence[float] = ()) -> np.ndarray:
        r = []
        for m in self.metrics(h).values():
            r.append((m["peak_simulated_nm"] - m["peak_measured_nm"]) / m["peak_measured_nm"])
            f = m["ring_frequency_simulated_hz"]
            r.append((f - self.frequency_hz) / self.frequency_hz if math.isfinite(f) else 1.0)
        return np.array(r)

    def resampled_residuals(self, h: History, extra: Sequence[float], n_fitted: int) -> None:
        return None  # exact figures: no measurement noise to carry to the fitted values

    def explained(self, h: History, extra: Sequence[float]) -> dict:
        return {}  # figures, no trace


# -- the fit -------------------------------------------------------------------------------
@dataclass(frozen=True)
class FittedValue:
    key: str
    start: float
    value: float
    sigma: float  # 1-sigma from the Jacobian (nan when not estimable)
    lower: float
    upper: float

    @property
    def at_bound(self) -> bool:
        tol = 1e-6 * (self.upper - self.lower)
        return self.value <= self.lower + tol or self.value >= self.upper - tol

    def as_dict(self) -> dict:
        return {"key": self.key, "start": self.start, "fitted": self.value, "sigma": self.sigma,
                "sigma_pct": 100 * self.sigma / abs(self.value) if self.value else math.nan,
                "lower": self.lower, "upper": self.upper, "at_bound": self.at_bound}


@dataclass(frozen=True)
class FitResult:
    base: VehicleModel
    fitted: VehicleModel
    values: tuple[FittedValue, ...]  # vehicle parameters, then the extras
    correlation: np.ndarray
    cost_start: float
    cost_end: float
    nfev: int  # trial points of the least squares
    message: str
    before: History
    after: History
    metrics_before: dict
    metrics_after: dict
    extra_start: tuple[float, ...] = ()
    extra_end: tuple[float, ...] = ()
    history_of_cost: tuple[float, ...] = field(default=(), repr=False)

    def as_dict(self) -> dict:
        return {
            "parameters": [v.as_dict() for v in self.values],
            "correlation": self.correlation,
            "cost_start": self.cost_start, "cost_end": self.cost_end, "evaluations": self.nfev,
            "simulations": len(self.history_of_cost),
            "message": self.message, "before": self.metrics_before, "after": self.metrics_after,
        }


def _simulate(params: VehicleModel, scenario: Scenario) -> History:
    from .batch import simulate
    from .simulator import SimulationDiverged

    try:
        return simulate(scenario, params)
    except SimulationDiverged as exc:
        raise FitError(f"the simulation diverged with trial parameters ({exc}); narrow --bounds") from None


def fit(params: VehicleModel, keys: Sequence[FitKey], objective: TraceObjective | TargetObjective,
        scenario: Scenario, *, max_evaluations: int = 200, progress: Callable[[str], None] | None = None,
        xtol: float = 1e-6, ftol: float = 1e-8) -> FitResult:
    """Least-squares fit of ``keys`` to ``objective`` on ``scenario`` (bounded trust region).

    Parameters are scaled by their start values, extras (the time offset) enter as their
    change from the start over their scale. A fit that leaves the measured trace as
    unexplained as no fit at all (``MIN_EXPLAINED``) is a FitError, not a result."""
    record = dict(record_interval_s=RECORD_S)
    before = _simulate(params, scenario.replace(duration_s=objective.duration_s(), **record))
    objective.start(before)
    sc = scenario.replace(duration_s=objective.duration_s(), **record)
    extras = objective.extras
    n_par = len(keys)
    scales = np.array([k.scale for k in keys] + [e.scale for e in extras])
    origin = np.array([0.0] * n_par + [e.start for e in extras])
    lo = (np.array([k.lower for k in keys] + [e.lower for e in extras]) - origin) / scales
    hi = (np.array([k.upper for k in keys] + [e.upper for e in extras]) - origin) / scales
    x0 = (np.array([k.start for k in keys] + [e.start for e in extras]) - origin) / scales
    costs: list[float] = []

    def unpack(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = origin + theta * scales
        return x[:n_par], x[n_par:]

    def residuals(theta: np.ndarray) -> np.ndarray:
        values, extra = unpack(theta)
        h = _simulate(apply(params, keys, values), sc)
        r = objective.residuals(h, extra)
        costs.append(0.5 * float(r @ r))
        if progress is not None:
            shown = "  ".join(f"{k.key.split('.')[-1]}={v:.5g}" for k, v in zip(keys, values))
            progress(f"simulation {len(costs):3d}: cost {costs[-1]:.4e}  {shown}")
        return r

    r0 = objective.residuals(before, [e.start for e in extras])
    cost0 = 0.5 * float(r0 @ r0)
    res = least_squares(residuals, x0, bounds=(lo, hi), method="trf", diff_step=DIFF_STEP,
                        x_scale=1.0, xtol=xtol, ftol=ftol, gtol=1e-10, max_nfev=max_evaluations)
    if res.status <= 0:
        raise FitError(f"the fit did not converge within {max_evaluations} evaluations ({len(costs)} simulations "
                       f"with the Jacobian's; cost {cost0:.4g} -> {res.cost:.4g}): try fewer keys, tighter --bounds, "
                       f"a closer --params start or more --max-evaluations")
    values, extra = unpack(res.x)
    J = res.jac
    names = [k.key for k in keys] + [e.name for e in extras]
    if np.linalg.matrix_rank(J) < res.x.size:
        dead = [name for name, col in zip(names, J.T) if not np.any(col)]
        raise FitError(f"the objective does not change with {', '.join(dead) or 'some combination of the keys'}: "
                       f"the measurement cannot determine {'it' if len(dead) == 1 else 'them'}; fit fewer keys")
    fitted = apply(params, keys, values)
    after = _simulate(fitted, sc)
    _check_explained(objective, after, extra)
    # 1-sigma: noise like the fit's residual, with its correlation in time, carried through
    # the linearised least squares (a residual bootstrap without refits, ``bootstrap_covariance``)
    resampled = objective.resampled_residuals(after, extra, n_par)
    sigma = np.full(res.x.size, math.nan)
    corr = np.full((res.x.size, res.x.size), math.nan)
    if resampled is not None:
        cov = bootstrap_covariance(J, resampled - objective.residuals(after, extra))
        d = np.sqrt(np.diag(cov))
        sigma = d * scales
        corr = cov / np.outer(d, d)
    out = [FittedValue(k.key, k.start, float(v), float(s), k.lower, k.upper)
           for k, v, s in zip(keys, values, sigma[:n_par])]
    out += [FittedValue(e.name, e.clock_s + e.start, e.clock_s + float(v), float(s), e.clock_s + e.lower,
                        e.clock_s + e.upper) for e, v, s in zip(extras, extra, sigma[n_par:])]
    return FitResult(params, fitted, tuple(out), corr, cost0, float(res.cost), int(res.nfev), res.message,
                     before, after, objective.metrics(before, [e.start for e in extras]),
                     objective.metrics(after, extra), tuple(e.clock_s + e.start for e in extras),
                     tuple(e.clock_s + float(v) for e, v in zip(extras, extra)), tuple(costs))


def _check_explained(objective, after: History, extra: Sequence[float]) -> None:
    for side, (frac, rms_err, rms_own) in objective.explained(after, extra).items():
        if frac < MIN_EXPLAINED:
            m = objective.metrics(after, extra)[side]
            raise FitError(
                f"no fit: the fitted simulation explains {max(frac, 0.0):.0%} of the measured {side.upper()} torque's "
                f"variation (RMS error {rms_err:.1f} N m against the trace's own {rms_own:.1f} N m; peak "
                f"{m['peak_simulated_nm']:.0f} simulated, {m['peak_measured_nm']:.0f} N m measured; at least "
                f"{MIN_EXPLAINED:.0%} needed): is the measurement of this manoeuvre (--scenario), its time in "
                f"seconds, its columns the wheel torques? No parameter file written")


# -- uncertainty: correlated residuals --------------------------------------------------------
@dataclass(frozen=True)
class NoiseModel:
    """An autoregressive model of a residual trace: e[k] = sum a[i] e[k-1-i] + w[k], w white."""

    a: np.ndarray  # AR coefficients, order len(a) (0: white)
    innovation_var: float

    @classmethod
    def of(cls, e: np.ndarray, max_order: int = AR_MAX_ORDER) -> "NoiseModel":
        """Yule-Walker fit (the biased autocovariance: always a stable model), order by AIC.

        Why a model and not the residual's own spectrum: the fit removes from its residual
        just the noise that looks like the parameters' effect (the Jacobian's columns). With
        white noise that is a few of many independent samples and does not matter; with
        noise correlated over tens of samples it is much of the noise in the band that
        decides the parameters, and a residual-spectrum surrogate then gave half the sigma
        (tests/sim/test_measured_input.py). A low-order AR model reads the correlation from
        short lags, where the fit took almost nothing (the AR-sieve bootstrap)."""
        from scipy.linalg import solve_toeplitz

        e = np.asarray(e, float) - float(np.mean(e))
        n = e.size
        order_max = int(min(max_order, n // 10))
        acov = np.fft.irfft(np.abs(np.fft.rfft(e, 2 * n)) ** 2)[:order_max + 1] / n
        if acov[0] <= 0:
            return cls(np.zeros(0), 0.0)
        best = (n * math.log(acov[0]), np.zeros(0), float(acov[0]))
        for p in range(1, order_max + 1):
            a = solve_toeplitz(acov[:p], acov[1:p + 1])
            s2 = float(acov[0] - a @ acov[1:p + 1])
            if s2 <= 0:
                break
            aic = n * math.log(s2) + 2 * p
            if aic < best[0]:
                best = (aic, a, s2)
        return cls(best[1], best[2])

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """A realisation of n samples (Gaussian innovations, started well before the first)."""
        from scipy.signal import lfilter

        burn = 10 * self.a.size + 100
        w = rng.normal(0.0, math.sqrt(self.innovation_var), n + burn)
        return lfilter([1.0], np.concatenate([[1.0], -self.a]), w)[burn:]


def bootstrap_covariance(J: np.ndarray, dr: np.ndarray) -> np.ndarray:
    """Covariance of the fitted variables from resampled residual vectors ``dr`` (one per
    row: the residual's change under a pseudo-measurement), each carried to the variables
    by the Gauss-Newton step -(J^T J)^-1 J^T dr at the solution (no refit per replica)."""
    steps = -np.asarray(dr) @ J @ np.linalg.pinv(J.T @ J)
    return np.atleast_2d(np.cov(steps, rowvar=False))


# -- results as text and as a parameter file --------------------------------------------------
def table_text(res: FitResult) -> str:
    rows = [f"{'parameter':<40} {'start':>12} {'fitted':>12} {'+- 1 sigma':>12} {'[%]':>7}  bounds"]
    rows.append("-" * (len(rows[0]) + 24))
    for v in res.values:
        # a relative sigma only for parameters: an offset near zero makes it meaningless
        pct = f"{100 * v.sigma / abs(v.value):.2f}" if "." in v.key and v.value and math.isfinite(v.sigma) else "-"
        mark = "  (at its bound)" if v.at_bound else ""
        f, fb = (".6g", ".4g") if "." in v.key else (".6f", ".4f")  # a time on the user's clock: to the us
        rows.append(f"{v.key:<40} {v.start:>12{f}} {v.value:>12{f}} {v.sigma:>12.3g} {pct:>7}  "
                    f"{v.lower:{fb}} .. {v.upper:{fb}}{mark}")
    rows.append(f"\ncost {res.cost_start:.4g} -> {res.cost_end:.4g} in {res.nfev} evaluations, "
                f"{len(res.history_of_cost)} simulations with the Jacobian's ({res.message})")
    rows.append("1 sigma: the fit's residual (noise, and what the model leaves unexplained), with its correlation "
                "in time, carried through the Jacobian"
                if any(math.isfinite(v.sigma) for v in res.values) else
                "1 sigma: none, the targets are exact figures")
    rows.append(f"\n{'':<34} {'measured':>10} {'before':>10} {'after':>10}")
    labels = (("peak [N m]", "peak_measured_nm", "peak_simulated_nm", "{:.1f}"),
              ("ring frequency [Hz]", "ring_frequency_measured_hz", "ring_frequency_simulated_hz", "{:.2f}"))
    for side in ("lh", "rh"):
        b, a = res.metrics_before[side], res.metrics_after[side]
        for label, km, ks, fmt in labels:
            rows.append(f"{side.upper() + ' ' + label:<34} {fmt.format(b[km]):>10} {fmt.format(b[ks]):>10} "
                        f"{fmt.format(a[ks]):>10}")
        if "rms_error_nm" in b:
            rows.append(f"{side.upper() + ' RMS error [N m]':<34} {'':>10} {b['rms_error_nm']:>10.1f} "
                        f"{a['rms_error_nm']:>10.1f}")
    return "\n".join(rows)


def write_params(res: FitResult, path: Path, note: str) -> Path:
    """The fitted parameter set as a file `--params` accepts.

    When the base set came from a YAML file, that file is copied with the fitted lines
    changed in place (its comments kept, each changed line marked FIT); otherwise the
    whole set is written out plainly.
    """
    fitted = {v.key: v for v in res.values if "." in v.key}
    text = None
    src = Path(res.base.source)
    if src.suffix.lower() in (".yaml", ".yml") and src.is_file():
        text = _edit_yaml(src.read_text(), fitted)
    if text is None:
        import yaml

        text = yaml.safe_dump(to_dict(res.fitted), sort_keys=False)
    head = [f"# {line}" if line else "#" for line in note.splitlines()]
    path.write_text("\n".join(head) + "\n" + text)
    from .params import load_params

    load_params(path)  # what we write must load
    return path


def _edit_yaml(text: str, fitted: dict[str, FittedValue]) -> str | None:
    """Replace ``key: value`` lines of block-style YAML by dotted key; None if one is missing."""
    lines = text.splitlines()
    stack: list[tuple[int, str]] = []
    found = set()
    for i, line in enumerate(lines):
        m = re.match(r"^(\s*)([A-Za-z0-9_]+):(\s*)([^#\n]*?)(\s*)(#.*)?$", line)
        if not m or line.lstrip().startswith("#"):
            continue
        indent = len(m.group(1))
        while stack and stack[-1][0] >= indent:
            stack.pop()
        key = ".".join([s for _, s in stack] + [m.group(2)])
        if not m.group(4):
            stack.append((indent, m.group(2)))
            continue
        if key in fitted:
            v = fitted[key]
            sig = f" +- {v.sigma:.3g}" if math.isfinite(v.sigma) else ""
            comment = (m.group(6) or "#").lstrip("#").strip()
            lines[i] = f"{m.group(1)}{m.group(2)}: {v.value:.6g}  # FIT{sig} (was {v.start:.6g}: {comment})"
            found.add(key)
    if found != set(fitted):
        return None
    return "\n".join(lines) + "\n"


def plot_fit(res: FitResult, measured: Measured | None, out: Path) -> Path:
    """Before/after: measured, start and fitted simulation, LH and RH."""
    from .plots import plt, _save

    shift_before = res.extra_start[0] if res.extra_start else 0.0
    shift_after = res.extra_end[0] if res.extra_end else 0.0
    fig, ax = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    for i, (side, elem) in enumerate(SIDES):
        if measured is not None:
            ax[i].plot(measured.time_s, getattr(measured, f"{side}_nm"), color="k", lw=1.0, label="measured")
        ax[i].plot(res.before.t + shift_before, res.before.torque(elem), color="0.55", ls="--", lw=1.0,
                   label="before (start values)")
        ax[i].plot(res.after.t + shift_after, res.after.torque(elem), color="C3", lw=1.1, label="after (fitted)")
        b, a = res.metrics_before[side], res.metrics_after[side]
        ax[i].set_title(f"{side.upper()}: peak {b['peak_measured_nm']:.0f} measured, {b['peak_simulated_nm']:.0f} "
                        f"before, {a['peak_simulated_nm']:.0f} N m after", fontsize=9)
        ax[i].set_ylabel("torque [N m]")
        ax[i].grid(alpha=0.3)
        ax[i].legend(loc="best", fontsize=8)
    if measured is not None:
        ax[1].set_xlim(float(measured.time_s[0]), float(measured.time_s[-1]))
    ax[1].set_xlabel("time [s] (measurement's time axis)")
    return _save(fig, Path(out) / "calibration.png")
