"""One publisher per topic, or no recording: two ``driveline_node``s on the same
topics (same name and namespace, or a stray second simulator) would interleave two
simulations in one recording, which then looks like noise or a regression.

Used by ``driveline rig listen``, ``driveline bag record`` and (through its recorder)
``driveline bag replay --live``.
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
