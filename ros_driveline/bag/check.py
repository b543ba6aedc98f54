"""``driveline bag replay BAG --check``: deterministic lock-step replay through the
current sim_core, every output compared with the recorded one."""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from . import topics as T
from .compare import Comparison, compare, report_text
from .errors import BagTypeError
from .io import Recording, read_bag, zoh_inputs
from .simrun import ReplaySetup, code_version, lockstep, params_sha256, replay_setup

REQUIRED = [*T.INPUT_TOPICS, *T.OUTPUT_TOPICS]


@dataclass
class CheckResult:
    path: Path
    comparison: Comparison
    setup: ReplaySetup
    params_sha256: str
    read_s: float
    replay_s: float
    compare_s: float
    simulated_s: float
    metadata: dict | None
    replay: dict = field(repr=False, default_factory=dict)
    recording: Recording | None = field(repr=False, default=None)

    @property
    def ok(self) -> bool:
        return self.comparison.ok

    def as_dict(self) -> dict:
        d = self.comparison.as_dict()
        d.update({"bag": str(self.path), "params_sha256": self.params_sha256,
                  "recorded_params_sha256": self.setup.recorded_sha256,
                  "params_same_as_recorded": self.setup.recorded_sha256 == self.params_sha256,
                  "overrides": self.setup.overrides, "notes": self.setup.notes,
                  "timing_s": {"read": self.read_s, "replay": self.replay_s, "compare": self.compare_s},
                  "simulated_s": self.simulated_s})
        return d


def replay_recording(rec: Recording, setup: ReplaySetup) -> dict[str, np.ndarray]:
    """Lock-step outputs at the recorded output times (channel -> values)."""
    if rec.joint_names and rec.joint_names != _inertias():
        raise BagTypeError(f"{rec.path}: joint_states names {rec.joint_names} differ from sim_core.INERTIAS "
                           f"{_inertias()}: not a recording of this simulator")
    pedal0, thr0 = float(setup.initial.clutch_pedal), float(setup.initial.throttle)
    t_in, pedal, thr = zoh_inputs(rec, pedal0, thr0)
    early = {n: int(np.sum(c.t_ns < setup.origin_ns)) for n, c in rec.channels.items()}
    if any(early.values()):
        # recordings: samples the node stamped before t = 0 (e.g. just before its reset)
        # describe another run; leave them out of the comparison
        n = max(early.values())
        setup.notes.append(f"{n} output samples stamped before the time origin left out")
        for name, c in list(rec.channels.items()):
            keep = c.t_ns >= setup.origin_ns
            rec.channels[name] = type(c)(c.t_ns[keep], c.values[keep])
    times = np.unique(np.concatenate([c.t_ns for c in rec.channels.values()])) if rec.channels else np.array([], np.int64)
    out = lockstep(setup.params, setup.initial, setup.governor_speed_rpm, t_in, pedal, thr, times,
                   setup.origin_ns, setup.step_s)
    # back onto each channel's own sample times
    res = {}
    for name, ch in rec.channels.items():
        idx = np.searchsorted(out["t_ns"], ch.t_ns)
        res[name] = out[name][idx]
    return res


def _inertias() -> list[str]:
    from sim_core import INERTIAS

    return list(INERTIAS)


def check_bag(path: str | Path, *, params_file: str | None = None, overrides: Mapping[str, Any] | None = None,
              recorded_params: bool = False, mode: str | None = None, namespace: str = "") -> CheckResult:
    t0 = time.perf_counter()
    rec = read_bag(path, namespace=namespace)
    rec.require(REQUIRED)
    read_s = time.perf_counter() - t0
    setup = replay_setup(rec, params_file=params_file, cli_overrides=overrides, recorded_params=recorded_params)
    if mode is None:
        # bags recorded from a live node carry real-time input timing: judge them loosely
        mode = "live" if (rec.metadata or {}).get("source") in ("record", "live-replay") else "strict"
    t0 = time.perf_counter()
    rep = replay_recording(rec, setup)
    replay_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    cmp = compare(rec.channels, rep, mode, origin_ns=setup.origin_ns)
    compare_s = time.perf_counter() - t0
    sim_s = (max(int(c.t_ns[-1]) for c in rec.channels.values()) - setup.origin_ns) * 1e-9
    return CheckResult(Path(path), cmp, setup, params_sha256(setup.params), read_s, replay_s, compare_s, sim_s,
                       rec.metadata, rep, rec)


def check_report(res: CheckResult, verbose: bool = False) -> str:
    meta = res.metadata or {}
    scen = (meta.get("scenario") or {}).get("name", "?")
    code = meta.get("code") or {}
    now = code_version()
    lines = [f"bag: {res.path}  (scenario {scen}, made by '{meta.get('source', '?')}', "
             f"sim_core {code.get('sim_core', '?')} @ {str(code.get('git_commit', '?'))[:10]})"]
    same = res.setup.recorded_sha256 == res.params_sha256
    lines.append(f"replayed with: {res.setup.params.name} ({res.setup.params.source}), sha256 "
                 f"{res.params_sha256[:12]} — {'same as' if same else 'DIFFERS from'} the recorded set "
                 f"{(res.setup.recorded_sha256 or 'unknown')[:12]}; current code @ {str(now.get('git_commit'))[:10]}")
    if not same and res.setup.recorded_sha256 and res.metadata:
        lines += ["  changed parameters: " + d for d in _param_diff(res.metadata["params"]["set"], res.setup.params)]
    if res.setup.overrides:
        lines.append("overrides: " + ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}"
                                               for k, v in res.setup.overrides.items()))
    for n in res.setup.notes:
        lines.append(f"note: {n}")
    lines.append(f"tolerances: {res.comparison.mode} (docs/bags.md)\n")
    lines.append(report_text(res.comparison, verbose))
    n = len(res.comparison.results)
    lines.append(f"\n{n} channels, {res.simulated_s:.3f} s simulated; read {res.read_s:.2f} s, "
                 f"replay {res.replay_s:.2f} s, compare {res.compare_s:.2f} s")
    lines.append("PASS" if res.ok else f"FAIL: {len(res.comparison.failed)} of {n} channels out of tolerance "
                 f"(regression, or an intended change: regenerate the bag with --update, see bags/README.md)")
    return "\n".join(lines)


def _param_diff(recorded: dict, params) -> list[str]:
    from sim_core.params import to_dict

    out = []

    def walk(a, b, prefix):
        if isinstance(a, dict) and isinstance(b, dict):
            for k in sorted(set(a) | set(b)):
                walk(a.get(k), b.get(k), f"{prefix}{k}.")
        elif a != b:
            out.append(f"{prefix.rstrip('.')}: {a!r} -> {b!r}")

    walk(recorded, to_dict(params), "")
    return out[:20]


def plot_overlay(res: CheckResult, out_dir: str | Path, label: str = "replay") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rec = res.recording
    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(3, 1, figsize=(11, 9), sharex=True)
    for ax, names, unit in ((axes[0], [f"{T.WHEEL_LEFT}.torque.y", f"{T.WHEEL_RIGHT}.torque.y"], "N m"),
                            (axes[2], [f"{T.JOINT_STATES}.velocity.J1", f"{T.JOINT_STATES}.velocity.J10L",
                                       f"{T.JOINT_STATES}.velocity.J10R"], "rad/s")):
        for name in names:
            if name not in rec.channels:
                continue
            ch = rec.channels[name]
            ax.plot((ch.t_ns - res.setup.origin_ns) * 1e-9, ch.values, lw=1.6, alpha=0.6, label=f"{name} recorded")
            ax.plot((ch.t_ns - res.setup.origin_ns) * 1e-9, res.replay[name], lw=0.8, ls="--", label=f"{name} {label}")
        ax.set_ylabel(unit)
        ax.legend(fontsize=7, loc="best")
        ax.grid(alpha=0.3)
    for name in (f"{T.WHEEL_LEFT}.torque.y", f"{T.WHEEL_RIGHT}.torque.y"):
        if name in rec.channels:
            ch = rec.channels[name]
            axes[1].plot((ch.t_ns - res.setup.origin_ns) * 1e-9, res.replay[name] - ch.values, lw=0.8, label=f"{name} error")
    axes[1].set_ylabel("replay - recorded, N m")
    axes[1].legend(fontsize=7)
    axes[1].grid(alpha=0.3)
    axes[2].set_xlabel("simulated time, s")
    fig.suptitle(f"{res.path.name}: {label} vs recorded ({'PASS' if res.ok else 'FAIL'}, {res.comparison.mode})")
    fig.tight_layout()
    f = d / f"{res.path.name.removesuffix('.mcap')}_{label}_overlay.png"
    fig.savefig(f, dpi=110)
    plt.close(fig)
    return f


# -- tolerance audit ---------------------------------------------------------------------------
NOISE_KEYS = ("clutch.mu_kinetic", "left.halfshaft_stiffness_nm_per_rad", "engine.inertia_kg_m2")


def _param_value(params, key: str) -> float:
    from sim_core.params import to_dict

    node = to_dict(params)
    for part in key.split("."):
        node = node[part]
    return float(node)


def noise_study(path: str | Path, *, keys=NOISE_KEYS, eps=(1e-12, 1e-9, 1e-7), changes=(0.001, 0.005)) -> dict:
    """How the check's verdicts respond to parameter perturbations.

    ``eps``: relative perturbations at floating-point-noise level -- every gated channel
    must stay within tolerance (ratio < 1), else the tolerance is brittle across
    machines. ``changes``: physical changes (0.1 %, 0.5 %) -- the check should fail.
    Ratios are error / allowance, the worst of trace, peak and peak-time per channel.
    """
    rec = read_bag(path)
    rec.require(REQUIRED)
    base = replay_setup(rec)
    noise: dict[str, float] = {}
    caught = []
    for key in keys:
        v = _param_value(base.params, key)
        for e in eps:
            res = check_bag(path, overrides={key: v * (1 + e)})
            for r in res.comparison.results:
                if r.gate:
                    noise[r.channel] = max(noise.get(r.channel, 0.0), r.worst_ratio)
        for c in changes:
            res = check_bag(path, overrides={key: v * (1 - c)})
            caught.append({"key": key, "change": -c, "failed": not res.ok,
                           "headline_ratio": max(res.comparison.result(h).worst_ratio
                                                 for h in (f"{T.WHEEL_LEFT}.torque.y", f"{T.WHEEL_RIGHT}.torque.y"))})
    worst = max(noise.items(), key=lambda kv: kv[1]) if noise else ("", 0.0)
    return {"bag": str(path), "keys": list(keys), "eps": list(eps), "noise_ratio": noise,
            "worst_noise": {"channel": worst[0], "ratio": worst[1]},
            "changes": caught, "ok": worst[1] < 1.0}


def noise_text(d: dict) -> str:
    lines = [f"bag: {d['bag']}",
             f"perturbations at floating-point level: {', '.join(f'{e:g}' for e in d['eps'])} of "
             f"{', '.join(d['keys'])}",
             f"{'channel':<34} {'worst error / allowance':>24}"]
    for ch, r in sorted(d["noise_ratio"].items(), key=lambda kv: -kv[1])[:12]:
        lines.append(f"{ch:<34} {r:>24.3g}")
    lines.append(f"... {max(0, len(d['noise_ratio']) - 12)} more gated channels below that")
    w = d["worst_noise"]
    lines.append(f"worst: {w['channel']} at {w['ratio']:.3g} of its allowance "
                 f"({'ok: margin %.1fx' % (1 / w['ratio']) if 0 < w['ratio'] < 1 else 'ok' if w['ratio'] == 0 else 'TOO TIGHT'})")
    lines.append("physical changes (the check must fail):")
    for c in d["changes"]:
        lines.append(f"  {c['key']} {c['change'] * 100:+.1f} %: {'caught' if c['failed'] else 'NOT caught'} "
                     f"(hub torque at {c['headline_ratio']:.3g} of its allowance)")
    return "\n".join(lines)
