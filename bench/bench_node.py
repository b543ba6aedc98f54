#!/usr/bin/env python3
"""Live benchmark of driveline_node: 1 kHz, the node in its own process, this script the client.

    .venv/bin/python bench/bench_node.py [--duration S] [--json]

Measures, over the measurement window (after a short warm-up):
- rate_hz: wheel_torque/left messages received per second;
- jitter_p50/p99/max_ms: tick jitter, |interval between consecutive output stamps - 1 ms|
  (the node stamps each output with its tick's clock time, to one 10 us step);
- drift_ms: simulated time against this process's clock, end minus start of the window
  (minimum of receive time - sample time over the first and the last second, which
  removes the transport delay); drift_node_ms: the node's own figure at the end;
- latency_ms: median time from publishing a throttle step (pedal down, engine near
  idle) to the receipt of the wheel_torque/left message of the first tick that reflects
  it (found by that tick's joint_states: engine net torque past 50 N m); p99 and max too. A throttle step is used because the engine torque answers within
  one 10 us step, so the figure is transport + pacing, not physics;
- cpu_percent: the node process's CPU time over the window, % of one core;
- overruns / late_ticks: counted by the node during the window;
- baseline_jitter_p99_ms: a bare Python sleep loop's p99 jitter on this machine
  just before (what the OS and the other load give any Python process).
DDS stays on localhost (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST), domain 10-39.
"""
from __future__ import annotations

import argparse
import fcntl
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

VENV_BIN = Path(sys.executable).parent
PERIOD_S = 1e-3
EFFORT_THRESHOLD_NM = 50.0


def claim_domain():
    for d in range(10, 40):
        f = open(f"/tmp/ros_driveline_test_domain_{d}.lock", "w")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return d, f
        except OSError:
            f.close()
    raise SystemExit("bench_node: no free ROS_DOMAIN_ID in 10-39")


def pct(values, q):
    if not values:
        return math.nan
    s = sorted(values)
    return s[min(len(s) - 1, max(0, int(math.ceil(q / 100 * len(s))) - 1))]


def baseline_jitter(seconds: float = 3.0) -> float:
    nxt, last, j = time.monotonic() + PERIOD_S, None, []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        d = nxt - time.monotonic()
        if d > 0:
            time.sleep(d)
        now = time.perf_counter()
        if last is not None:
            j.append(abs(now - last - PERIOD_S))
        last = now
        nxt += PERIOD_S
    return pct(j, 99) * 1e3


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def run(duration: float, warmup: float, quiet: bool, rt_priority: int = 0, chrt: int = 0) -> dict:
    domain, lock = claim_domain()
    os.environ.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    for k in ("ROS_STATIC_PEERS", "FASTRTPS_DEFAULT_PROFILES_FILE"):
        os.environ.pop(k, None)
    base = baseline_jitter()
    log = tempfile.NamedTemporaryFile("w+", prefix="bench_node_", suffix=".log", delete=False)
    prefix = ["chrt", "-f", str(chrt)] if chrt else []
    exe = VENV_BIN / "driveline_node"  # the console script; the module if it is being reinstalled
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "ros_driveline.node"]
    node = subprocess.Popen(prefix + cmd + ["--ros-args", "-p", "publish_rate_hz:=1000.0",
                             "-p", f"realtime_priority:={rt_priority}"],
                            stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
                            cwd=str(Path(__file__).resolve().parents[1]))
    try:
        return measure(node, duration, warmup, base, domain, quiet)
    finally:
        if node.poll() is None:
            node.send_signal(signal.SIGINT)
            try:
                node.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(node.pid, signal.SIGKILL)
                node.wait()
                subprocess.run([str(VENV_BIN / "fastdds"), "shm", "clean"], capture_output=True)
        log.close()
        os.unlink(log.name)
        lock.close()


def measure(node, duration, warmup, base, domain, quiet) -> dict:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import WrenchStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    rclpy.init()
    n = rclpy.create_node("bench_node_client")
    ex = SingleThreadedExecutor()
    ex.add_node(n)
    clock = n.get_clock()
    st = {"measuring": False, "stamps": [], "offsets": [], "diag": None, "throttle": 0.0,
          "edge": None, "lat": [], "next_edge": None, "torque_recv": {}, "pending": []}

    def now() -> float:
        return clock.now().nanoseconds * 1e-9

    def on_torque(m: WrenchStamped) -> None:
        if st["measuring"]:
            recv = now()
            ns = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
            t = ns * 1e-9
            st["stamps"].append(t)
            st["offsets"].append((recv, recv - t))
            st["torque_recv"][ns] = recv

    def on_joints(m: JointState) -> None:
        e = st["edge"]
        if e is None or not m.effort:
            return
        t_pub, up = e
        effort = m.effort[0]
        if (up and effort > EFFORT_THRESHOLD_NM) or (not up and effort < EFFORT_THRESHOLD_NM):
            # the tick that reflects the step: its wheel-torque message (same stamp) is the
            # one that counts; it was published just before this joint_states message
            ns = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
            st["pending"].append((t_pub, ns, now()))
            st["edge"] = None

    def on_diag(m: DiagnosticArray) -> None:
        for s in m.status:
            if s.name.endswith(": pacing"):
                st["diag"] = {kv.key: kv.value for kv in s.values}

    n.create_subscription(WrenchStamped, "wheel_torque/left", on_torque, qos_profile_sensor_data)
    n.create_subscription(JointState, "joint_states", on_joints, qos_profile_sensor_data)
    n.create_subscription(DiagnosticArray, "diagnostics", on_diag, 10)
    pub_p = n.create_publisher(Float64, "clutch_pedal", 10)
    pub_t = n.create_publisher(Float64, "throttle", 10)

    def drive() -> None:  # 100 Hz input stream; throttle pulses 20 ms every 500 ms while measuring
        t = time.monotonic()
        if st["measuring"] and st["next_edge"] is not None and t >= st["next_edge"]:
            up = st["throttle"] == 0.0
            st["throttle"] = 1.0 if up else 0.0
            st["next_edge"] = t + (0.02 if up else 0.48)
            pub_t.publish(Float64(data=st["throttle"]))
            st["edge"] = (now(), up)
        else:
            pub_t.publish(Float64(data=st["throttle"]))
        pub_p.publish(Float64(data=1.0))

    n.create_timer(0.01, drive)

    def spin_for(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)
            if node.poll() is not None:
                raise SystemExit(f"bench_node: the node exited ({node.returncode})")

    t0 = time.monotonic()
    while st["diag"] is None:  # the node is up and talking
        spin_for(0.1)
        if time.monotonic() - t0 > 60:
            raise SystemExit("bench_node: no diagnostics from the node within 60 s")
    spin_for(warmup)
    d0 = dict(st["diag"])
    c0, w0 = cpu_seconds(node.pid), time.monotonic()
    st["measuring"] = True
    st["next_edge"] = time.monotonic() + 0.25
    if not quiet:
        print(f"bench_node: measuring for {duration:g} s (ROS_DOMAIN_ID={domain}) ...", file=sys.stderr, flush=True)
    spin_for(duration)
    st["measuring"] = False
    c1, w1 = cpu_seconds(node.pid), time.monotonic()
    spin_for(1.2)  # the node's diagnostics of the end of the window
    d1 = dict(st["diag"])
    n.destroy_node()
    rclpy.shutdown()

    for t_pub, ns, joints_recv in st["pending"]:
        st["lat"].append(st["torque_recv"].get(ns, joints_recv) - t_pub)
    stamps = st["stamps"]
    iv = [b - a for a, b in zip(stamps, stamps[1:])]
    jit = [abs(x - PERIOD_S) for x in iv]
    offs = st["offsets"]
    first = [o for t, o in offs if t - offs[0][0] <= 1.0]
    last = [o for t, o in offs if offs[-1][0] - t <= 1.0]
    lat = st["lat"]
    return {
        "duration_s": round(w1 - w0, 3),
        "rate_hz": len(stamps) / (w1 - w0),
        "jitter_p50_ms": pct(jit, 50) * 1e3,
        "jitter_p99_ms": pct(jit, 99) * 1e3,
        "jitter_max_ms": max(jit) * 1e3 if jit else math.nan,
        "drift_ms": (min(last) - min(first)) * 1e3 if first and last else math.nan,
        "drift_node_ms": float(d1.get("drift_ms", "nan")),
        "latency_ms": pct(lat, 50) * 1e3,
        "latency_p99_ms": pct(lat, 99) * 1e3,
        "latency_max_ms": max(lat) * 1e3 if lat else math.nan,
        "latency_samples": len(lat),
        "cpu_percent": 100.0 * (c1 - c0) / (w1 - w0),
        "overruns": int(d1["overruns"]) - int(d0["overruns"]),
        "late_ticks": int(d1["late_ticks"]) - int(d0["late_ticks"]),
        "baseline_jitter_p99_ms": base,
        "cores": os.cpu_count(),
        "load_average_1min": os.getloadavg()[0],
    }


GOALS = {"drift_ms": ("<", 1.0), "jitter_p99_ms": ("<", 0.5), "latency_ms": ("<=", 2.0), "cpu_percent": ("<", 50.0)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0, help="measurement window, s (default 20)")
    ap.add_argument("--warmup", type=float, default=2.0, help="seconds after the node is up before measuring")
    ap.add_argument("--json", action="store_true", help="print one JSON line")
    ap.add_argument("--rt-priority", type=int, default=0, metavar="N",
                    help="start the node with realtime_priority:=N (SCHED_FIFO pacing thread; default 0 = off)")
    ap.add_argument("--chrt", type=int, default=0, metavar="N",
                    help="start the whole node process under `chrt -f N` (every thread SCHED_FIFO; default off)")
    a = ap.parse_args(argv)
    if not a.duration > 0:
        ap.error("--duration must be > 0")
    r = run(a.duration, a.warmup, a.json, a.rt_priority, a.chrt)
    if a.json:
        print(json.dumps({k: (round(v, 4) if isinstance(v, float) and math.isfinite(v) else
                              (None if isinstance(v, float) else v)) for k, v in r.items()}))
        return 0
    print(f"driveline_node at 1 kHz, {r['duration_s']:.1f} s window, {r['cores']} cores")
    for k, v in r.items():
        goal = GOALS.get(k)
        mark = ""
        if goal and isinstance(v, float) and math.isfinite(v):
            ok = abs(v) < goal[1] if goal[0] == "<" else abs(v) <= goal[1]
            mark = f"   goal {goal[0]} {goal[1]:g}: {'met' if ok else 'NOT met'}"
        print(f"  {k:<24} {v:.4g}{mark}" if isinstance(v, float) else f"  {k:<24} {v}{mark}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
