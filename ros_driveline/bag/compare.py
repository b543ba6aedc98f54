"""Compare replayed outputs with recorded ones: max abs error, peak error, peak-time shift.

Each channel is judged against a tolerance of its kind (see :data:`STRICT` and
:data:`LIVE`; docs/bags.md explains the numbers):

* trace: ``max |replay - recorded| <= trace_rtol * max|recorded| + atol`` (live: the
  distance outside the recorded trace's min..max within +-``tube_s``)
* peak: ``|peak_replay - peak_recorded| <= peak_rtol * |peak_recorded| + atol``
  (peak = signed sample of largest magnitude)
* peak time: ``|t_peak_replay - t_peak_recorded| <= peak_shift_s``; skipped ("flat")
  when the recorded trace comes within the peak tolerance of its peak more than
  ``peak_shift_s`` away from it (a plateau has no well-defined peak time).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from . import topics as T


@dataclass(frozen=True)
class Tol:
    trace_rtol: float
    peak_rtol: float
    peak_shift_s: float
    atol: float
    gate: bool = True  # False: reported, never fails the check
    tube_s: float = 0.0  # > 0: trace error = distance outside the recorded trace's range within +-tube_s


# Inertias whose motion is dominated by gear-lash rattle (gearbox J4-J6, differential
# J7, inboard joints J8): chaotic, so a perturbation at floating-point level (1e-12 of a
# parameter) already changes their velocity trace by ~10 % and their net torques by
# ~100 % -- measured with `driveline bag noise` (docs/bags.md). Net torques of every
# inertia between the clutch plate and the hub (J2-J9) rattle the same way.
RATTLE_VELOCITY = ("J4", "J5", "J6", "J7", "J8L", "J8R")
SMOOTH_EFFORT = ("J1", "J10L", "J10R")


def _kind(channel: str) -> str:
    if channel.endswith("torque.y"):
        return "hub_torque"
    if channel.endswith("force.x"):
        return "tyre_force"
    field_, joint = channel.split(".")[1:3]
    if field_ == "velocity" and joint in RATTLE_VELOCITY:
        return "velocity_rattle"
    if field_ == "effort" and joint not in SMOOTH_EFFORT:
        return "effort_rattle"
    return field_  # position | velocity | effort


NOT_GATED = dict(trace_rtol=1.0, peak_rtol=1.0, peak_shift_s=10.0, atol=1.0, gate=False)

# Deterministic lock-step replay reproduces every sample bit for bit on the same
# machine, code and parameters. Across machines (another CPU, numba or LLVM version)
# floating-point rounding differs at 1e-16, and the gear rattle amplifies it; the bounds
# are set from the measured response to 1e-12..1e-7 parameter perturbations (the worst
# gated channel reaches ~0.3 of its allowance: `driveline bag noise bags`), and a 0.5 %
# change of clutch mu_k or engine inertia fails on every reference bag, a 1 % change of
# a halfshaft stiffness too (docs/bags.md has the measurements).
STRICT = {
    "hub_torque": Tol(trace_rtol=0.05, peak_rtol=0.001, peak_shift_s=0.001, atol=0.01),
    "tyre_force": Tol(trace_rtol=0.01, peak_rtol=0.001, peak_shift_s=0.001, atol=0.05),
    "position": Tol(trace_rtol=1e-4, peak_rtol=1e-4, peak_shift_s=0.001, atol=1e-6),
    "velocity": Tol(trace_rtol=0.01, peak_rtol=0.001, peak_shift_s=0.001, atol=1e-5),
    "velocity_rattle": Tol(trace_rtol=0.5, peak_rtol=0.05, peak_shift_s=10.0, atol=1e-3),
    "effort": Tol(trace_rtol=0.05, peak_rtol=0.001, peak_shift_s=0.001, atol=0.01),
    "effort_rattle": Tol(**NOT_GATED),
}

# Live replay through the real-time node: inputs reach it with DDS latency (median
# 0.2-0.3 ms, p99 ~1.4 ms, outliers of tens of ms on a loaded machine) and outputs are
# sampled at its tick instants; the node's response delay at each input change is
# measured and taken out first (gated on its own, live.RESPONSE_DELAY_MAX_S). Peaks must
# then agree within 5 % (the node issue's acceptance figure) and 20 ms; every trace must
# stay within 10 % of its range of the "tube" the recorded trace spans over +-20 ms
# (net torques of the engine and tyre belts: 50 %, they step with the inputs and are
# sampled at other instants). Rattling channels are gated as loosely as in STRICT, or
# not at all.
LIVE = {
    "hub_torque": Tol(trace_rtol=0.10, peak_rtol=0.05, peak_shift_s=0.02, atol=1.0, tube_s=0.02),
    "tyre_force": Tol(trace_rtol=0.10, peak_rtol=0.05, peak_shift_s=0.02, atol=5.0, tube_s=0.02),
    "position": Tol(trace_rtol=0.05, peak_rtol=0.05, peak_shift_s=0.02, atol=0.01, tube_s=0.02),
    "velocity": Tol(trace_rtol=0.10, peak_rtol=0.05, peak_shift_s=0.02, atol=0.5, tube_s=0.02),
    "velocity_rattle": Tol(trace_rtol=0.5, peak_rtol=0.05, peak_shift_s=10.0, atol=0.5, tube_s=0.02),
    "effort": Tol(trace_rtol=0.5, peak_rtol=0.05, peak_shift_s=0.02, atol=1.0, tube_s=0.02),
    "effort_rattle": Tol(**NOT_GATED),
}

TOLERANCES = {"strict": STRICT, "live": LIVE}

# Beyond these no car's driveline goes (the reference vehicle peaks at ~2 kN m hub
# torque, ~6 kN tyre force, ~700 rad/s engine speed): a recorded value past them is
# damage, not a regression. Angles grow with distance: 1e7 rad is ~3000 km of rolling.
PLAUSIBLE = {"hub_torque": 1e5, "tyre_force": 1e6, "position": 1e7, "velocity": 1e4,
             "velocity_rattle": 1e4, "effort": 1e7, "effort_rattle": 1e7}
UNITS = {"hub_torque": "N m", "tyre_force": "N", "position": "rad", "velocity": "rad/s",
         "velocity_rattle": "rad/s", "effort": "N m", "effort_rattle": "N m"}


def implausible(name: str, values: np.ndarray) -> tuple[int, str] | None:
    """(index, why) of the first non-finite or physically absurd sample, else None."""
    kind = _kind(name)
    bad = ~np.isfinite(values) | (np.abs(values) > PLAUSIBLE[kind])
    if not np.any(bad):
        return None
    i = int(np.argmax(bad))
    return i, f"{float(values[i])!r} is {'not finite' if not np.isfinite(values[i]) else 'beyond any physical value'} " \
              f"(|x| <= {PLAUSIBLE[kind]:g} {UNITS[kind]})"


@dataclass
class ChannelResult:
    channel: str
    kind: str
    samples: int
    scale: float
    max_abs_error: float
    max_error_time_s: float
    allowed_error: float
    peak_recorded: float
    peak_replay: float
    peak_error: float
    allowed_peak_error: float
    peak_time_recorded_s: float
    peak_time_replay_s: float
    peak_shift_s: float | None  # None = flat (not judged)
    allowed_peak_shift_s: float
    gate: bool
    failures: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.failures or not self.gate

    @property
    def worst_ratio(self) -> float:
        r = [self.max_abs_error / self.allowed_error if self.allowed_error > 0 else 0.0,
             self.peak_error / self.allowed_peak_error if self.allowed_peak_error > 0 else 0.0]
        if self.peak_shift_s is not None and self.allowed_peak_shift_s > 0:
            r.append(abs(self.peak_shift_s) / self.allowed_peak_shift_s)
        return max(r)


def _tube(t: np.ndarray, y: np.ndarray, half_s: float, at: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Min and max of the recorded trace within +-half_s of each time in ``at``
    (the trace resampled on a uniform grid at its median step)."""
    from scipy.ndimage import maximum_filter1d, minimum_filter1d

    dt = float(np.median(np.diff(t)))
    if not dt > 0:
        return np.interp(at, t, y), np.interp(at, t, y)
    grid = np.arange(t[0], t[-1] + dt / 2, dt)
    yu = np.interp(grid, t, y)
    size = 2 * int(np.ceil(half_s / dt)) + 1
    lo = minimum_filter1d(yu, size, mode="nearest")
    hi = maximum_filter1d(yu, size, mode="nearest")
    return np.interp(at, grid, lo), np.interp(at, grid, hi)


def _peak(t: np.ndarray, y: np.ndarray) -> tuple[float, float, int]:
    i = int(np.argmax(np.abs(y)))
    return float(y[i]), float(t[i]), i


def compare_channel(name: str, t_s: np.ndarray, recorded: np.ndarray, replay: np.ndarray, tol: Tol,
                    t_replay_s: np.ndarray | None = None, trusted: str = "replay") -> ChannelResult:
    """``replay`` sampled at ``t_replay_s`` (default: the recorded times; else the
    recorded trace is linearly interpolated onto the replay times).

    ``trusted`` says which trace the allowances scale with: ``"replay"`` (--check: the
    fresh re-simulation) or ``"recorded"`` (--live: the verified reference bag, the
    live node being under test). Scaling with the trace under test would let a
    corrupted spike widen its own allowance."""
    if t_replay_s is None:
        t_replay_s, ref_at = t_s, recorded
    else:
        ref_at = np.interp(t_replay_s, t_s, recorded)
    bound = replay if trusted == "replay" else recorded
    finite = bound[np.isfinite(bound)]
    scale = float(np.max(np.abs(finite))) if len(finite) else 0.0
    if tol.tube_s > 0 and len(recorded) > 1:
        lo, hi = _tube(t_s, recorded, tol.tube_s, t_replay_s)
        err = np.maximum(0.0, np.maximum(replay - hi, lo - replay))
    else:
        err = np.abs(replay - ref_at)
    if len(err) and not np.all(np.isfinite(err)):
        err = np.where(np.isfinite(err), err, np.inf)
    k = int(np.argmax(err)) if len(err) else 0
    max_err = float(err[k]) if len(err) else 0.0
    allowed = tol.trace_rtol * scale + tol.atol
    pk_rec, t_rec, _ = _peak(t_s, recorded)
    pk_rep, t_rep, _ = _peak(t_replay_s, replay)
    pk_ref = pk_rep if trusted == "replay" else pk_rec
    allowed_pk = tol.peak_rtol * abs(pk_ref) + tol.atol if np.isfinite(pk_ref) else 0.0
    pk_err = abs(pk_rep - pk_rec)
    if not np.isfinite(pk_err):
        pk_err = np.inf
    # a plateau (the trusted trace near its peak far from it) has no peak time to judge
    t_b, y_b, t_pk_b = (t_replay_s, replay, t_rep) if trusted == "replay" else (t_s, recorded, t_rec)
    near = np.abs(y_b) >= abs(pk_ref) - allowed_pk
    flat = bool(np.any(np.abs(t_b[near] - t_pk_b) > tol.peak_shift_s))
    shift = None if flat else t_rep - t_rec
    r = ChannelResult(name, _kind(name), len(replay), scale, max_err, float(t_replay_s[k]) if len(err) else 0.0,
                      allowed, pk_rec, pk_rep, pk_err, allowed_pk, t_rec, t_rep, shift, tol.peak_shift_s, tol.gate)
    if not max_err <= allowed:
        r.failures.append(f"max abs error {max_err:.4g} > {allowed:.4g} (at t = {r.max_error_time_s:.4f} s)")
    if not pk_err <= allowed_pk:
        r.failures.append(f"peak {pk_rep:.6g} vs recorded {pk_rec:.6g}: error {pk_err:.4g} > {allowed_pk:.4g}")
    if shift is not None and not abs(shift) <= tol.peak_shift_s + 1e-12:
        r.failures.append(f"peak time {t_rep:.4f} s vs recorded {t_rec:.4f} s: shift {shift * 1e3:+.1f} ms "
                          f"> {tol.peak_shift_s * 1e3:.1f} ms")
    return r


HEADLINE = [f"{T.WHEEL_LEFT}.torque.y", f"{T.WHEEL_RIGHT}.torque.y"]


@dataclass
class Comparison:
    mode: str  # strict | live
    results: list[ChannelResult]

    @property
    def ok(self) -> bool:
        return all(r.ok for r in self.results)

    @property
    def failed(self) -> list[ChannelResult]:
        return [r for r in self.results if not r.ok]

    def result(self, channel: str) -> ChannelResult:
        for r in self.results:
            if r.channel == channel:
                return r
        raise KeyError(channel)

    def as_dict(self) -> dict:
        return {"mode": self.mode, "ok": self.ok,
                "channels": {r.channel: {**{k: v for k, v in asdict(r).items() if k != "channel"}, "ok": r.ok}
                             for r in self.results}}


def compare(recorded: dict, replay: dict, mode: str = "strict", replay_times: dict | None = None,
            origin_ns: int = 0, trusted: str = "replay") -> Comparison:
    """``recorded``: channel -> io.Channel; ``replay``: channel -> values, at the
    recorded times, or at ``replay_times[channel]`` (s since the origin). Times are
    reported relative to ``origin_ns`` (the recording's t = 0). ``trusted``: which
    side the allowances scale with (:func:`compare_channel`)."""
    tols = TOLERANCES[mode]
    results = []
    for name, ch in recorded.items():
        if name not in replay:
            continue
        t_rep = None if replay_times is None else np.asarray(replay_times[name])
        results.append(compare_channel(name, (ch.t_ns - origin_ns) * 1e-9, ch.values, np.asarray(replay[name]),
                                       tols[_kind(name)], t_rep, trusted))
    return Comparison(mode, results)


def report_text(cmp: Comparison, verbose: bool = False) -> str:
    lines = []
    hdr = (f"{'channel':<34} {'max|err|':>10} {'allowed':>10} {'peak rec':>11} {'peak now':>11} "
           f"{'Δpeak':>9} {'allowed':>9} {'Δt_pk ms':>9}  verdict")
    lines.append(hdr)
    lines.append("-" * len(hdr))
    shown = [r for r in cmp.results if verbose or r.channel in HEADLINE or not r.ok]
    for r in shown:
        shift = "flat" if r.peak_shift_s is None else f"{r.peak_shift_s * 1e3:+.1f}"
        verdict = "ok" if not r.failures else ("FAIL" if r.gate else "(not gated)")
        lines.append(f"{r.channel:<34} {r.max_abs_error:>10.4g} {r.allowed_error:>10.4g} {r.peak_recorded:>11.5g} "
                     f"{r.peak_replay:>11.5g} {r.peak_error:>9.3g} {r.allowed_peak_error:>9.3g} {shift:>9}  {verdict}")
    rest = [r for r in cmp.results if r not in shown]
    if rest:
        gated = [r for r in rest if r.gate]
        ungated = len(rest) - len(gated)
        text = f"... {len(rest)} more channels within tolerance"
        if gated:
            worst = max(gated, key=lambda r: r.worst_ratio)
            text += f" (worst: {worst.channel} at {worst.worst_ratio:.2g} of its allowance)"
        if ungated:
            text += f"; {ungated} reported only (not gated)"
        lines.append(text + "; --verbose lists all")
    for r in cmp.failed:
        for f in r.failures:
            lines.append(f"  {r.channel}: {f}")
    return "\n".join(lines)
