"""Real-time scheduling of the node's threads, as a HIL rig runs its control loop (no ROS).

Off by default (``realtime_priority`` 0): a simulator process that turns its threads
SCHED_FIFO and re-prioritises the middleware's threads surprises a desktop user. A rig
sets ``realtime_priority:=P``: the pacing thread then runs SCHED_FIFO P, the main thread
P-1 (preempted while it holds the GIL, it would keep a tick waiting: priority
inversion) and Fast DDS's receive threads (``dds.shm.*`` / ``dds.udp.*``, which stamp the
inputs) P-2. All of them only wake for work, so a real-time priority costs no CPU.
"""
from __future__ import annotations

import os

DDS_RECEIVE_PREFIXES = ("dds.shm.", "dds.udp.")


def _fifo(tid: int, prio: int) -> str | None:
    """SCHED_FIFO ``prio`` for thread ``tid`` (0 = the calling one); the reason if refused."""
    try:
        os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(prio))
        return None
    except (OSError, AttributeError) as exc:
        return getattr(exc, "strerror", None) or str(exc)


def threads_named(prefixes: tuple[str, ...]) -> dict[int, str]:
    """This process's threads whose name starts with one of ``prefixes``: {tid: name}."""
    out = {}
    try:
        tids = os.listdir("/proc/self/task")
    except OSError:
        return out
    for tid in tids:
        try:
            with open(f"/proc/self/task/{tid}/comm") as f:
                name = f.read().strip()
        except OSError:
            continue
        if name.startswith(prefixes):
            out[int(tid)] = name
    return out


def participant_threads() -> dict[int, str]:
    """Fast DDS's threads of a live DomainParticipant (receive, events, flow control); none
    once every node of the process is destroyed. The shared-memory watchdog (``dds.shm.wdog``)
    is process-wide and stays until exit."""
    return {t: n for t, n in threads_named(("dds.",)).items() if n != "dds.shm.wdog"}


def _dds_receive_threads() -> list[int]:
    return list(threads_named(DDS_RECEIVE_PREFIXES))


def apply(prio: int, pacing_tid: int, main_tid: int) -> tuple[dict[str, str], str]:
    """Schedule the node's threads for ``realtime_priority`` ``prio``.

    Returns (per-thread description for diagnostics, the one line to log)."""
    if prio <= 0:
        return ({"pacing_thread": "normal"},
                "scheduling: normal (realtime_priority 0, the default; a HIL rig sets realtime_priority:=50 "
                "for SCHED_FIFO)")
    refused = _fifo(pacing_tid, prio)
    if refused is not None:
        return ({"pacing_thread": f"normal (SCHED_FIFO {prio} refused: {refused})"},
                f"scheduling: realtime_priority {prio} not applied ({refused}: needs CAP_SYS_NICE or an rtprio "
                "limit, e.g. `ulimit -r 99`); all threads at normal scheduling")
    sched = {"pacing_thread": f"SCHED_FIFO {prio}"}
    if prio > 2:
        if _fifo(main_tid, prio - 1) is None:
            sched["main_thread"] = f"SCHED_FIFO {prio - 1}"
        tids = _dds_receive_threads()
        n = sum(1 for t in tids if _fifo(t, prio - 2) is None)
        sched["dds_receive_threads"] = f"{n} at SCHED_FIFO {prio - 2}"
    return sched, "scheduling: " + ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in sched.items())


def restore(tids: list[int]) -> None:
    """Back to normal scheduling (deactivate: the pacing thread then only serves requests)."""
    for tid in tids:
        try:
            os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
        except (OSError, AttributeError):
            pass
