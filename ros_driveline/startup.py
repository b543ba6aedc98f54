"""Checks the node makes before and just after rclpy starts, and its signal handling
(no node, no middleware).

``rclpy.init`` parses ``--ros-args``; a missing or malformed ``--params-file`` makes
it raise ``RCLError`` with a long rcl message. :func:`params_file_error` checks those
files first and returns one line naming the file and what is wrong.
:func:`unknown_parameters` lists the overrides (``-p`` or a params file) that name
no parameter of the node, so that a typo is warned about instead of being ignored.
"""
from __future__ import annotations

import os
import signal
import sys
import time
from pathlib import Path
from typing import Callable

from sim_core.errors import ParameterError
from sim_core.userfiles import MAX_YAML_BYTES, load_yaml, read_text

# parameters rclpy itself declares or reads on every node
RCLPY_PARAMETERS = ("use_sim_time", "start_type_description_service")
RCLPY_PREFIXES = ("qos_overrides.",)


def ros_args(argv: list[str]) -> list[str]:
    """The arguments inside ``--ros-args ... [--]`` sections."""
    out: list[str] = []
    inside = False
    for a in argv:
        if a == "--ros-args":
            inside = True
        elif a == "--" and inside:
            inside = False
        elif inside:
            out.append(a)
    return out


def params_files(argv: list[str]) -> list[str]:
    args = ros_args(argv)
    return [args[i + 1] for i, a in enumerate(args) if a == "--params-file" and i + 1 < len(args)]


def params_file_error(argv: list[str]) -> str | None:
    """One line for the first unusable ``--params-file``, or None if all look sound.

    Checks what rcl's parser would choke on: a file that is not there or not readable,
    YAML that does not parse, and a document that is not ``{node: {ros__parameters: {...}}}``.
    """
    args = ros_args(argv)
    if args and args[-1] == "--params-file":
        return "--params-file needs a file name"
    for name in params_files(argv):
        p = Path(name)
        if not p.is_file():
            return f"--params-file {name}: no such file"
        try:
            # the project's guarded loader: bounded size and depth, and a key given twice
            # refused (YAML, and so rcl, would keep the last one silently)
            data = load_yaml(read_text(p, "ROS parameter file", MAX_YAML_BYTES), name)
        except ParameterError as exc:
            return f"--params-file {exc}"  # the message starts with the file's name
        if data is None:
            continue  # an empty file sets nothing; rcl accepts it
        if not isinstance(data, dict):
            return f"--params-file {name}: expected a mapping of node names, got {type(data).__name__}"
        bad = _layout_error(data, [])
        if bad:
            return f"--params-file {name}: {bad}"
    return None


def _layout_error(data: dict, path: list[str]) -> str | None:
    """rcl's layout: node names (namespaces may nest) down to a ``ros__parameters`` mapping."""
    for key, body in data.items():
        where = ".".join([*path, str(key)])
        if key == "ros__parameters":
            if not isinstance(body, dict):
                return f"{where} is not a mapping of parameter names"
            continue
        if not isinstance(body, dict):
            return (f"entry {where!r} is not a node name with a 'ros__parameters' mapping "
                    "(expected  node_name: {ros__parameters: {name: value}})")
        bad = _layout_error(body, [*path, str(key)])
        if bad:
            return bad
    return None


def unknown_parameters(overrides, known) -> list[str]:
    """Names of ``overrides`` (a node's parameter overrides) that are not ``known``."""
    known = set(known) | set(RCLPY_PARAMETERS)
    return sorted(n for n in overrides if n not in known and not n.startswith(RCLPY_PREFIXES))


class Signals:
    """SIGINT/SIGTERM ask for a clean stop (``on_stop``) and never raise: rclpy's own handlers
    raise KeyboardInterrupt wherever the main thread is, and a second Ctrl-C during the
    shutdown gave a traceback from destroy_node (about 1 run in 8). Signals during a normal
    shutdown are ignored; one more after ``force_after_s`` of a shutdown that hangs ends the
    process at once (status 130)."""

    def __init__(self, force_after_s: float = 5.0) -> None:
        self.count = 0
        self.first: float | None = None
        self.force_after_s = force_after_s
        self.on_stop: Callable[[], None] | None = None
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, self._on_signal)

    def _on_signal(self, signum, frame) -> None:
        self.count += 1
        now = time.monotonic()
        if self.first is None:
            self.first = now
        elif now - self.first > self.force_after_s:
            print("driveline_node: shutdown did not finish; exiting at once", file=sys.stderr, flush=True)
            os._exit(130)
        if self.on_stop is not None:
            self.on_stop()

    @staticmethod
    def ignore() -> None:
        """At the very end: a late signal must not kill the exiting interpreter (Python's
        finalisation puts its own handlers back to the default, SIG_IGN stays)."""
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, signal.SIG_IGN)
