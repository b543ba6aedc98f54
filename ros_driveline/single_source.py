"""One source per topic: two ``driveline_node``s on the same topics (same name and
namespace, or a stray second simulator) would interleave two simulations in one
recording, which then looks like noise or a regression.

Clients (``driveline rig listen``, ``driveline bag record``, ``bag replay --live``) refuse
to record from more than one publisher per topic (``extra_publishers``); the node itself
refuses to start next to another node of its name or another publisher of its own outputs,
and reports one that appears later (``node_duplicates``, ``startup_refusal``).
"""
from __future__ import annotations


def extra_publishers(node, topics: list[str]) -> list[str]:
    """A line per topic that has more than one publisher, naming them."""
    out = []
    for topic in topics:
        infos = node.get_publishers_info_by_topic(node.resolve_topic_name(topic))
        if len(infos) > 1:
            who = ", ".join(sorted(f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos))
            out.append(f"{node.resolve_topic_name(topic)} has {len(infos)} publishers ({who})")
    return out


def refusal(problems: list[str]) -> str:
    return ("refusing to record from more than one publisher per topic: " + "; ".join(problems)
            + ": two simulations would be mixed in one recording; stop the extra one or give each node "
              "its own namespace (--namespace)")


# -- the node's side: one node per name, one publisher of its own outputs --------------------------
def node_duplicates(node, own_topics: list[str], mine: int = 1) -> list[str]:
    """What else runs as this node: nodes of the same name, other publishers on the topics
    only this node publishes (``own_topics``: the wheel torques; ``mine``: how many of their
    publishers are this node's, 0 before configure). Shared topics such as ``joint_states``
    (joint_state_publisher, ros2_control's broadcaster, other rigs) are not watched: another
    publisher there is normal."""
    me = (node.get_name(), node.get_namespace())
    found = []
    n = sum(1 for x in node.get_node_names_and_namespaces() if x == me)
    if n > 1:
        found.append(f"{n} nodes named {node.get_fully_qualified_name()}")
    for t in own_topics:
        c = node.count_publishers(t)
        if c > mine:
            found.append(f"{c + 1 - mine} publishers on {t}")
    return found


def graph_snapshot(node) -> tuple:
    """What discovery has shown this node so far: the nodes and the topics of the graph."""
    return (tuple(sorted(node.get_node_names_and_namespaces())),
            tuple(sorted(t for t, _types in node.get_topic_names_and_types())))


def startup_refusal(node, own_topics: list[str], until_monotonic: float, mine: int = 1,
                    settle_s: float = 0.5, quiet_s: float = 1.5, cap_monotonic: float | None = None,
                    sleep=None, clock=None) -> str | None:
    """Look at the graph for another node of this name or another publisher of ``own_topics``:
    the refusal line if one shows up (after ``settle_s`` more, so that it names everything the
    graph fills in: a publisher is often seen before its node), else None.

    Discovery has no "done" signal, so the look lasts until ``until_monotonic`` and, past it,
    for as long as the graph is still filling in (until it has not changed for ``quiet_s``;
    never past ``cap_monotonic``): a lone node starts after ``until_monotonic``, but on a loaded
    machine, where the other participants' endpoints arrive over seconds, it does not start in
    the middle of discovering them (a second node of the name was seen too late and ran on)."""
    import os
    import time

    sleep = sleep or time.sleep
    clock = clock or time.monotonic
    cap = until_monotonic if cap_monotonic is None else max(cap_monotonic, until_monotonic)
    seen, changed = graph_snapshot(node), clock()
    while True:
        found = node_duplicates(node, own_topics, mine)
        if found:
            settle = clock() + settle_s
            while len(found) < 1 + len(own_topics) and clock() < settle:
                sleep(0.05)
                found = node_duplicates(node, own_topics, mine) or found
            return (f"{'; '.join(found)} in ROS_DOMAIN_ID {os.environ.get('ROS_DOMAIN_ID', '0')}: another "
                    "driveline_node (or another source of its topics) is already running; refusing to run a "
                    "second one (stop it, or start this one in another namespace: --ros-args -r __ns:=/NS)")
        now = clock()
        snap = graph_snapshot(node)
        if snap != seen:
            seen, changed = snap, now
        if now >= until_monotonic and (now - changed >= quiet_s or now >= cap):
            return None
        sleep(0.05)
