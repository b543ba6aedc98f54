"""``driveline bag info`` and ``driveline bag export`` (CSV + PNG)."""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from . import topics as T
from .io import Recording, read_bag, zoh_inputs
from .make import bag_size_bytes


def bag_stem(path: Path) -> str:
    return path.name.removesuffix(".mcap") or "bag"


def info_dict(rec: Recording) -> dict:
    dur = (rec.end_ns - rec.start_ns) * 1e-9
    topics = {}
    for name, (typ, count) in sorted(rec.topics.items()):
        topics[name] = {"type": typ, "messages": count,
                        "rate_hz": (count - 1) / dur if dur > 0 and count > 1 else None}
    meta = rec.metadata or {}
    pm = meta.get("params") or {}
    out = {
        "path": str(rec.path),
        "size_bytes": bag_size_bytes(rec.path),
        "chunks": mcap_chunks(rec.path),
        "start_ns": rec.start_ns,
        "duration_s": dur,
        "messages": sum(c for _, c in rec.topics.values()),
        "topics": topics,
        "metadata_source": rec.metadata_source,
        "source": meta.get("source"),
        "scenario": meta.get("scenario"),
        "params": {k: pm.get(k) for k in ("name", "source", "overrides", "sha256")} if pm else None,
        "code": meta.get("code"),
        "reason": meta.get("reason"),
        "sim": meta.get("sim"),
        "diagnostics_messages": len(rec.diagnostics),
    }
    peaks = {}
    for name in (f"{T.WHEEL_LEFT}.torque.y", f"{T.WHEEL_RIGHT}.torque.y"):
        ch = rec.channels.get(name)
        if ch is not None and len(ch.values):
            i = int(np.argmax(np.abs(ch.values)))
            peaks[name] = {"value": float(ch.values[i]), "time_s": float((ch.t_ns[i] - rec.origin_ns) * 1e-9)}
    out["peaks"] = peaks
    return out


def info_text(d: dict) -> str:
    lines = [f"bag:       {d['path']}",
             f"size:      {d['size_bytes'] / 1e6:.2f} MB ({d['size_bytes']} bytes) on disk",
             f"chunks:    {_chunks_text(d['chunks'])}",
             f"duration:  {d['duration_s']:.3f} s, {d['messages']} messages, start {d['start_ns']} ns"]
    lines.append("topics:")
    for name, t in d["topics"].items():
        rate = f"{t['rate_hz']:.1f} Hz" if t["rate_hz"] else "-"
        lines.append(f"  /{name:<22} {t['type']:<38} {t['messages']:>7}  {rate}")
    if d["metadata_source"]:
        s = d["scenario"] or {}
        p = d["params"] or {}
        c = d["code"] or {}
        lines.append(f"metadata:  from {d['metadata_source']}; made by '{d['source']}'")
        if s:
            ramp = s.get("clamp_ramp_s")
            lines.append(f"scenario:  {s.get('name')}: {s.get('description', '')}")
            lines.append(f"           release at {s.get('release_s')} s, hold {s.get('hold_s')} s, throttle "
                         f"{s.get('throttle')}, launch limiter {s.get('launch_speed_rpm')} r/min, clamp ramp "
                         f"{'parameter set' if ramp is None else f'{ramp} s'}")
        lines.append(f"params:    {p.get('name')} [{p.get('source')}] sha256 {str(p.get('sha256'))[:16]}"
                     + (f", overrides {p.get('overrides')}" if p.get("overrides") else ""))
        lines.append(f"code:      sim_core {c.get('sim_core')}, git {c.get('git_commit')}"
                     + (" (sim_core had uncommitted changes)" if c.get("sim_core_dirty") else ""))
        if d.get("reason"):
            lines.append(f"reason:    {d['reason']}")
        sim = d["sim"] or {}
        lines.append(f"sim:       step {sim.get('step_s')} s, initial {sim.get('initial')}, governor "
                     f"{sim.get('governor_speed_rpm')} r/min")
    else:
        lines.append("metadata:  none (not written by ros_driveline.bag)")
    for name, pk in d["peaks"].items():
        lines.append(f"peak:      {name} {pk['value']:.1f} N m at {pk['time_s']:.4f} s")
    return "\n".join(lines)


def _chunks_text(c: dict | None) -> str:
    if not c:
        return "unknown"
    comp = "/".join(sorted(c["compression"])) or "none"
    return (f"{c['count']} MCAP chunks, compression {comp}: {c['uncompressed_bytes'] / 1e6:.2f} MB of records "
            f"stored in {c['compressed_bytes'] / 1e6:.2f} MB")


def mcap_chunks(path: Path) -> dict | None:
    """Chunk statistics of the bag's .mcap file(s), read with the independent mcap library."""
    from mcap.reader import make_reader

    files = [path] if path.is_file() else sorted(path.glob("*.mcap"))
    out = {"count": 0, "compression": set(), "compressed_bytes": 0, "uncompressed_bytes": 0}
    try:
        for f in files:
            with f.open("rb") as fh:
                summary = make_reader(fh).get_summary()
            if summary is None:
                return None
            for ci in summary.chunk_indexes:
                out["count"] += 1
                out["compression"].add(ci.compression or "none")
                out["compressed_bytes"] += ci.compressed_size
                out["uncompressed_bytes"] += ci.uncompressed_size
    except Exception:  # noqa: BLE001 - info only
        return None
    out["compression"] = sorted(out["compression"])
    return out


def export_bag(path: str | Path, out_dir: str | Path, *, plots: bool = True, namespace: str = "") -> list[Path]:
    rec = read_bag(path, namespace=namespace)
    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    stem = bag_stem(rec.path)
    origin = rec.origin_ns
    files = []
    if rec.inputs[T.CLUTCH_PEDAL].t_ns.size or rec.inputs[T.THROTTLE].t_ns.size:
        t, ped, thr = zoh_inputs(rec)
        f = d / f"{stem}_inputs.csv"
        with f.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["time_s", "clutch_pedal", "throttle"])
            for row in zip((t - origin) * 1e-9, ped, thr):
                w.writerow([f"{row[0]:.9f}", repr(float(row[1])), repr(float(row[2]))])
        files.append(f)
    if rec.channels:
        # one table per time base (made bags: all outputs share one)
        names = list(rec.channels)
        base = rec.channels[names[0]].t_ns
        same = all(np.array_equal(rec.channels[n].t_ns, base) for n in names)
        groups = {"outputs": names} if same else {
            topic.replace("/", "_"): [n for n in names if n.startswith(topic + ".")]
            for topic in T.OUTPUT_TOPICS}
        for gname, chans in groups.items():
            if not chans:
                continue
            t = rec.channels[chans[0]].t_ns
            f = d / f"{stem}_{gname}.csv"
            with f.open("w", newline="") as fh:
                w = csv.writer(fh)
                w.writerow(["time_s"] + chans)
                cols = [rec.channels[c].values for c in chans]
                for k in range(len(t)):
                    w.writerow([f"{(t[k] - origin) * 1e-9:.9f}"] + [repr(float(c[k])) for c in cols])
            files.append(f)
    if plots:
        files += plot_recording(rec, d, stem)
    return files


def plot_recording(rec: Recording, d: Path, stem: str) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    origin = rec.origin_ns
    fig, axes = plt.subplots(4, 1, figsize=(11, 11), sharex=True)
    for name, ch in rec.inputs.items():
        if len(ch.t_ns):
            axes[0].step((ch.t_ns - origin) * 1e-9, ch.values, where="post", label=name)
    axes[0].set_ylabel("input, 0..1")
    axes[0].legend(fontsize=8)
    for ax, field, ylabel in ((axes[1], "torque.y", "hub torque, N m"), (axes[2], "force.x", "tyre force, N")):
        for name in (f"{T.WHEEL_LEFT}.{field}", f"{T.WHEEL_RIGHT}.{field}"):
            if name in rec.channels:
                ch = rec.channels[name]
                ax.plot((ch.t_ns - origin) * 1e-9, ch.values, lw=0.9, label=name)
        ax.set_ylabel(ylabel)
        ax.legend(fontsize=8)
    for j in ("J1", "J3", "J7", "J10L", "J10R"):
        name = f"{T.JOINT_STATES}.velocity.{j}"
        if name in rec.channels:
            ch = rec.channels[name]
            axes[3].plot((ch.t_ns - origin) * 1e-9, ch.values, lw=0.9, label=j)
    axes[3].set_ylabel("speed, rad/s")
    axes[3].set_xlabel("time from the recording's origin, s")
    axes[3].legend(fontsize=8, ncol=5)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(f"{rec.path.name}")
    fig.tight_layout()
    f = d / f"{stem}_overview.png"
    fig.savefig(f, dpi=110)
    plt.close(fig)
    out = [f]
    # every joint: speed and net torque
    if rec.joint_names:
        fig, axes = plt.subplots(2, 1, figsize=(11, 8), sharex=True)
        for j in rec.joint_names:
            for ax, fld in zip(axes, ("velocity", "effort")):
                ch = rec.channels[f"{T.JOINT_STATES}.{fld}.{j}"]
                ax.plot((ch.t_ns - origin) * 1e-9, ch.values, lw=0.7, label=j)
        axes[0].set_ylabel("joint_states.velocity, rad/s")
        axes[1].set_ylabel("joint_states.effort, N m")
        axes[1].set_xlabel("time from the recording's origin, s")
        axes[0].legend(fontsize=7, ncol=7)
        for ax in axes:
            ax.grid(alpha=0.3)
        fig.tight_layout()
        f = d / f"{stem}_joint_states.png"
        fig.savefig(f, dpi=110)
        plt.close(fig)
        out.append(f)
    return out
