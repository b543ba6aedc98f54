"""``driveline can-sim``: the simulator on a CAN bus, without ROS.

    driveline can-sim --interface socketcan --channel vcan0
    driveline can-sim --interface remote --channel ws://127.0.0.1:54701/

Pedal frames in, engine / clutch / wheel-force-transducer frames out (see
can_bridge/driveline.dbc); a status line every --status-interval seconds on stderr;
SIGINT / SIGTERM stop it cleanly (bus closed, summary printed).
"""
from __future__ import annotations

import argparse
import signal
import sys

from .bridge import INTERFACES


def add_bus_options(p: argparse.ArgumentParser, *, default_interface: str | None = "remote",
                    default_channel: str | None = "ws://127.0.0.1:54701/") -> None:
    p.add_argument("--interface", default=default_interface, choices=INTERFACES,
                   help="python-can interface: socketcan (vcan0 / can0), remote (python-can-remote server, "
                        "channel ws://127.0.0.1:PORT/), virtual (this process only) (default: %(default)s)")
    p.add_argument("--channel", default=default_channel,
                   help="vcan0 | ws://127.0.0.1:PORT/ | virtual channel name (default: %(default)s)")
    p.add_argument("--dbc", default=None, help="DBC file (default: the packaged can_bridge/driveline.dbc)")


def register(sub: argparse._SubParsersAction) -> None:
    from sim_core.cli import add_params_options

    p = sub.add_parser("can-sim", help="run the simulator in real time on a CAN bus (pedals in, WFT frames out)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_bus_options(p)
    add_params_options(p)
    p.add_argument("--input-timeout", type=float, default=0.1, metavar="S",
                   help="pedal frames older than this make the input stale (default: %(default)s)")
    p.add_argument("--launch-speed", type=float, default=2400.0, metavar="RPM",
                   help="launch limiter set-point like the node's launch_speed_rpm; 0 = off (default: %(default)s)")
    p.add_argument("--tick", type=float, default=0.001, metavar="S", help="loop period (default: %(default)s)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after this long (default: run until SIGINT)")
    p.add_argument("--status-interval", type=float, default=1.0, metavar="S",
                   help="status line period on stderr; 0 = none (default: %(default)s)")
    p.add_argument("--serve", type=int, metavar="PORT",
                   help="also serve this simulator's bus to other processes: a python-can-remote server on "
                        "127.0.0.1:PORT in this process (clients: --interface remote --channel "
                        "ws://127.0.0.1:PORT/); --interface/--channel are then ignored")
    p.add_argument("--summary", metavar="FILE", help="write a JSON summary at exit (counters, applied inputs, start time)")
    p.add_argument("--json", action="store_true", help="print the exit summary as JSON on stdout")
    p.set_defaults(func=cmd_can_sim)


def cmd_can_sim(args: argparse.Namespace) -> int:
    from sim_core.cli import CommandError, params_from_args, print_json

    from .bridge import CanBridge
    from .runner import RealTimeSim

    if not (args.input_timeout > 0):
        raise CommandError("--input-timeout must be > 0")
    if args.duration is not None and not args.duration > 0:
        raise CommandError("--duration must be > 0")
    if not args.channel:
        raise CommandError("--channel is required")
    params = params_from_args(args)
    server = None
    if args.serve is not None:
        if not 1 <= args.serve <= 65535:
            raise CommandError("--serve needs a TCP port 1..65535")
        args.interface, args.channel = "virtual", f"can-sim-serve-{args.serve}"
        server = _start_server(args.serve, args.channel)
    try:
        bridge = CanBridge(args.interface, args.channel, dbc=args.dbc, input_timeout_s=args.input_timeout, params=params)
    except ValueError as exc:
        if server is not None:
            server.shutdown()
            server.server_close()
        raise CommandError(str(exc)) from None
    try:
        rt = RealTimeSim(bridge, params, launch_speed_rpm=args.launch_speed, tick_s=args.tick,
                         status_interval_s=args.status_interval or 0.0)
        st = bridge.status()
        print(f"can-sim: {args.interface} {args.channel}: bus {st['bus_state']}"
              f"{'' if st['bus_state'] == 'up' else ' (' + str(st['last_bus_error']) + '; retrying)'}; "
              f"DBC {bridge.db.path}; launch limiter {args.launch_speed:g} r/min; Ctrl-C to stop",
              file=sys.stderr, flush=True)
        if server is not None:
            print(f"can-sim: serving the bus on ws://127.0.0.1:{args.serve}/ (python-can-remote; "
                  f"e.g. driveline rig snap-start --via can --interface remote --channel ws://127.0.0.1:{args.serve}/)",
                  file=sys.stderr, flush=True)

        def on_signal(signum, frame):  # noqa: ARG001
            rt.stop()

        old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            rt.run(args.duration)
        finally:
            for s, h in old.items():
                signal.signal(s, h)
        summary = rt.summary()
        if args.summary:
            rt.write_summary(args.summary)
        if args.json:
            summary = dict(summary)
            summary.pop("applied_inputs", None)
            print_json(summary)
        else:
            b = summary["bridge"]
            print(f"can-sim: stopped after {summary['sim_time_s']:.1f} s simulated, {summary['ticks']} ticks, "
                  f"{summary['overruns']} overruns; rx {b['rx_frames']} accepted {b['accepted']} "
                  f"rejected {b['rejected_total']} {b['rejected']}; tx {b['tx_frames']}", file=sys.stderr)
    finally:
        bridge.close()
        if server is not None:
            server.shutdown()
            server.server_close()
    return 0


def _start_server(port: int, channel: str):
    """A python-can-remote server on 127.0.0.1 serving the in-process virtual bus."""
    import threading

    from can_remote import RemoteServer
    from sim_core.cli import CommandError

    class QuietServer(RemoteServer):
        """A client that vanishes (reset, broken pipe) is one line, never a traceback
        (socketserver prints the whole traceback of any error in a request)."""

        def handle_error(self, request, client_address):  # noqa: ARG002 - socketserver's signature
            exc = sys.exc_info()[1]
            _client_gone(client_address, exc)

    _quiet_remote_logging()
    try:
        server = QuietServer("127.0.0.1", port, interface="virtual", channel=channel)
    except OSError as exc:
        raise CommandError(f"--serve {port}: cannot listen on 127.0.0.1:{port}: {exc}") from None
    threading.Thread(target=server.serve_forever, name="can-remote-server", daemon=True).start()
    return server


def _client_gone(client_address, exc: BaseException | None) -> None:
    who = f"{client_address[0]}:{client_address[1]}" if client_address else "a client"
    what = "disconnected abruptly" if isinstance(exc, (ConnectionError, TimeoutError)) else "failed"
    print(f"can-sim: bus client {who} {what} ({type(exc).__name__}: {exc}); still serving",
          file=sys.stderr, flush=True)


def _quiet_remote_logging() -> None:
    """python-can-remote logs a failing client with logger.exception (a traceback on
    stderr through logging's last-resort handler) and lets a failing send thread die
    with one: both become one line."""
    import logging
    import threading

    class OneLine(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            exc = record.exc_info[1] if record.exc_info else None
            text = f"{type(exc).__name__}: {exc}" if exc is not None else record.getMessage()
            print(f"can-sim: bus server: {text}", file=sys.stderr, flush=True)

    log = logging.getLogger("can_remote")
    log.setLevel(logging.WARNING)
    log.handlers = [OneLine()]
    log.propagate = False
    previous = threading.excepthook

    def hook(args) -> None:
        if isinstance(args.exc_value, (ConnectionError, OSError)) and args.thread is not threading.main_thread():
            _client_gone(None, args.exc_value)
            return
        previous(args)

    threading.excepthook = hook


def main(argv: list[str] | None = None) -> int:
    """``python -m can_bridge.cli ...`` == ``driveline can-sim ...`` (without needing the
    installed entry point)."""
    from sim_core.cli import CommandError
    from sim_core.params import ParameterError

    parser = argparse.ArgumentParser(prog="python -m can_bridge.cli")
    sub = parser.add_subparsers(dest="command")
    register(sub)
    args = parser.parse_args(["can-sim", *(argv if argv is not None else sys.argv[1:])])
    try:
        return int(args.func(args) or 0)
    except (ParameterError, CommandError, FileNotFoundError) as exc:
        print(f"can-sim: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
