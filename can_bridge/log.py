"""Record and replay standard CAN logs (candump ``.log``, Vector ``.asc``, ``.blf``)
with python-can's readers and writers; the format follows the file suffix.

    driveline can-log record --interface remote --channel ws://127.0.0.1:54701/ --out run.blf --duration 10
    driveline can-log replay --interface remote --channel ws://127.0.0.1:54701/ bags/snap_start_pedals.log
    driveline can-log info bags/snap_start_pedals.log
    (also: python -m can_bridge.log record|replay|info ...)

Replay keeps the recorded spacing of the frames (real time, or scaled by --speed)
and sends fresh frames (new time stamps), so the bridge's checks see them as live.
"""
from __future__ import annotations

import argparse
import copy
import json
import re
import sys
import threading
import time
from pathlib import Path
from typing import Iterable

import can
import numpy as np

from sim_core.stoprequest import StopRequest

SUFFIXES = (".log", ".asc", ".blf")


def _check_suffix(path: str) -> None:
    if Path(path).suffix.lower() not in SUFFIXES:
        raise ValueError(f"{path}: unsupported log format (use one of {', '.join(SUFFIXES)})")


def loggable(msg: can.Message) -> can.Message:
    """The message with a channel every writer can store: BLF/ASC keep a small channel
    number taken from the trailing digits of the name (vcan0 -> 0); a name whose digits
    do not fit (e.g. a virtual bus called 'bus-123456') is written as the default."""
    ch = can.util.channel2int(msg.channel)
    if ch is None or 0 <= ch < 255:
        return msg
    m = copy.copy(msg)
    m.channel = None
    return m


class LogError(ValueError):
    """A log file that cannot be used as it is; the message names the file (and line)."""


class _CountingLines:
    """A text file for python-can's line readers that knows which line it is on, so
    a parse error can name it (and, with ``keep``, every line read)."""

    def __init__(self, fh, keep: bool = False) -> None:
        self._fh = fh
        self.line = 0
        self.last = ""
        self.lines: list[str] | None = [] if keep else None

    def __iter__(self):
        return self

    def __next__(self) -> str:
        text = next(self._fh)
        self.line += 1
        self.last = text
        if self.lines is not None:
            self.lines.append(text)
        return text

    def close(self) -> None:
        self._fh.close()


def read_log(path: str, *, warnings: list[str] | None = None) -> list[can.Message]:
    """Every frame of a log file, in file order.

    Refused (:class:`LogError`, naming file and line): unparsable, non-UTF-8, binary
    garbage, truncated (.asc without its closing line, .log whose last line is cut,
    .blf shorter than its header says). Frames out of time order are reported in
    ``warnings`` (or refused when no list is given)."""
    _check_suffix(path)
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{path}: no such file")
    if not p.is_file():
        raise LogError(f"{path}: not a regular file (a folder, FIFO, device or socket): not a CAN log")
    if p.stat().st_size == 0:
        raise LogError(f"{path}: empty file (no frames)")
    suffix = p.suffix.lower()
    lines: list[int] = []
    msgs = _read_blf(p) if suffix == ".blf" else _read_text_log(p, suffix, lines)
    back = [i for i in range(1, len(msgs)) if msgs[i].timestamp < msgs[i - 1].timestamp]
    if back:
        i = back[0]
        where = f"frame {i + 1}" if suffix == ".blf" else f"line {lines[i]}"
        text = (f"{path}: {where}: time goes back by {msgs[i - 1].timestamp - msgs[i].timestamp:.6f} s "
                f"({len(back)} frames out of time order): the log is not sorted")
        if warnings is None:
            raise LogError(text)
        warnings.append(text)
    return msgs


def _read_text_log(p: Path, suffix: str, line_of: list[int]) -> list[can.Message]:
    """Frames of a .log/.asc; ``line_of`` gets the line number of each."""
    reader_cls = can.ASCReader if suffix == ".asc" else can.CanutilsLogReader
    msgs: list[can.Message] = []
    with p.open("r", encoding="utf-8", newline="") as fh:
        lines = _CountingLines(fh, keep=suffix == ".asc")
        try:
            for m in reader_cls(lines):
                line_of.append(lines.line)
                msgs.append(m)
        except UnicodeDecodeError as exc:
            raise LogError(f"{p}:{lines.line + 1}: not UTF-8 text (byte 0x{exc.object[exc.start]:02x}): "
                           f"not a {suffix} log") from None
        except Exception as exc:  # noqa: BLE001 - python-can raises ValueError, IndexError, ...
            raise LogError(f"{p}:{lines.line}: cannot parse this line as a {suffix} frame "
                           f"({type(exc).__name__}: {str(exc)[:120]}): {lines.last.strip()[:80]!r}") from None
    if suffix == ".asc" and not lines.last.strip().lower().startswith("end triggerblock"):
        raise LogError(f"{p}:{lines.line}: truncated: the .asc log has no closing 'End TriggerBlock' line "
                       f"({len(msgs)} frames read)")
    if suffix == ".asc":
        _check_asc_lines(p, lines.lines or [], set(line_of))
    if suffix == ".log" and lines.last and not lines.last.endswith("\n"):
        raise LogError(f"{p}:{lines.line}: truncated: the last line is cut (no newline at the end of the file)")
    return msgs


# .asc lines that are not frames (python-can's reader skips every line it does not read as
# a frame, silently; a damaged frame line, e.g. "=.200080 1 100 Rx d 8 ..." or "... $Rx ...",
# would vanish): the header, the trigger block, comments and the event kinds Vector tools
# write. Any other line is refused, naming it.
_TS = r"\d+\.\d+\s+"
ASC_OTHER_LINES = re.compile("|".join((
    r"", r"date\s+\S.*", r"base\s+(hex|dec)(\s+timestamps\s+(absolute|relative))?", r"//.*",
    r"(no\s+)?internal\s+events\s+logged", r"begin\s+triggerblock(\s+\S.*)?", r"end\s+triggerblock",
    _TS + r"start\s+of\s+measurement", _TS + r"can\s+\d+\s+status:.*", _TS + r"\d+\s+statistic:.*",
    _TS + r"sv:.*", _TS + r"\d+\s+j1939tp\s.*")), re.IGNORECASE)


_HEX2 = re.compile(r"[0-9A-Fa-f]{2}")
# what Vector tools may write after a classic frame's data bytes
_ASC_TRAILER = re.compile(r"(\s+Length\s*=\s*\d+)?(\s+BitCount\s*=\s*\d+)?(\s+ID\s*=\s*\d+x?)?\s*")


def _check_asc_lines(p: Path, lines: list[str], frame_lines: set[int]) -> None:
    for number, text in enumerate(lines, 1):
        line = text.strip()
        why = _asc_frame_problem(line) if number in frame_lines else \
            None if ASC_OTHER_LINES.fullmatch(line) else "neither a frame python-can reads nor a known .asc line"
        if why:
            raise LogError(f"{p}:{number}: {why} (python-can would drop or change a frame silently): {line[:80]!r}")


def _asc_frame_problem(line: str) -> str | None:
    """Why a line python-can read as a frame holds more or less than one frame (two lines
    run together by a lost line break, a data byte with a third digit), or None."""
    tok = line.split()
    if len(tok) >= 3 and tok[2].lower() == "errorframe":
        return None if not re.search(r"\b(Rx|Tx)\b|\d+\.\d+", " ".join(tok[3:])) else "text after an error frame"
    if tok[1].upper() == "CANFD":
        # CANFD ch dir id [name] brs esi dlc length data... then numeric fields only
        k = 5 if len(tok) > 5 and tok[5].isdigit() and len(tok[5]) == 1 and tok[4].isdigit() else 6
        try:
            n = int(tok[k + 2])
        except (IndexError, ValueError):
            return "no data length"
        data, rest = tok[k + 3:k + 3 + n], tok[k + 3 + n:]
        if len(data) != n or not all(_HEX2.fullmatch(b) for b in data):
            return f"not {n} data bytes"
        return None if all(re.fullmatch(r"[0-9A-Fa-f]+", t) for t in rest) else "text after the frame"
    if len(tok) < 5:
        return "a frame line cut short"
    if tok[4].lower() == "r":  # remote frame: ts ch id dir r [dlc]
        return None if len(tok) <= 6 or _ASC_TRAILER.fullmatch(" " + " ".join(tok[6:])) else "text after the frame"
    if tok[4].lower() != "d" or len(tok) < 6:
        return "not a data frame"
    try:
        n = min(8, can.util.dlc2len(int(tok[5], 16)))
    except ValueError:
        return "no data length code"
    data = tok[6:6 + n]
    if len(data) != n or not all(_HEX2.fullmatch(b) for b in data):
        return f"not {n} data bytes"
    rest = " ".join(tok[6 + n:])
    return None if _ASC_TRAILER.fullmatch(" " + rest if rest else "") else "text after the frame's data"


def _read_blf(p: Path) -> list[can.Message]:
    from can.io.blf import FILE_HEADER_STRUCT

    size = p.stat().st_size
    head = p.read_bytes()[:FILE_HEADER_STRUCT.size]
    if len(head) < FILE_HEADER_STRUCT.size or not head.startswith(b"LOGG"):
        raise LogError(f"{p}: not a BLF file (no 'LOGG' file header)")
    header = FILE_HEADER_STRUCT.unpack(head)
    declared = header[10]
    if declared == 0:
        raise LogError(f"{p}: truncated: the BLF header has no file size (the writer never finished)")
    if size < declared:
        raise LogError(f"{p}: truncated: the BLF header says {declared} bytes, the file has {size}")
    msgs: list[can.Message] = []
    try:
        with can.BLFReader(str(p)) as reader:
            for m in reader:
                msgs.append(m)
    except Exception as exc:  # noqa: BLE001 - BLFParseError, struct.error, zlib.error on damaged files
        raise LogError(f"{p}: corrupted BLF data after {len(msgs)} frames ({type(exc).__name__}: "
                       f"{str(exc)[:120] or 'unreadable object'})") from None
    if header[12] and len(msgs) < header[12]:
        raise LogError(f"{p}: truncated or corrupted: the BLF header counts {header[12]} objects, "
                       f"{len(msgs)} frames could be read")
    return msgs


def write_log(path: str, messages: Iterable[can.Message]) -> int:
    _check_suffix(path)
    n = 0
    with can.Logger(path) as writer:
        for m in messages:
            writer.on_message_received(loggable(m))
            n += 1
    return n


def record(bus: can.BusABC, path: str, *, duration_s: float | None = None, ids: set[int] | None = None,
           stop: threading.Event | None = None, max_frames: int | None = None) -> int:
    """Write received frames (optionally only ``ids``) to ``path`` until duration / stop."""
    _check_suffix(path)
    stop = stop or threading.Event()
    t_end = None if duration_s is None else time.monotonic() + duration_s
    n = 0
    with can.Logger(path) as writer:
        while not stop.is_set():
            if t_end is not None and time.monotonic() >= t_end:
                break
            msg = bus.recv(timeout=0.05)
            if msg is None or (ids is not None and msg.arbitration_id not in ids):
                continue
            writer.on_message_received(loggable(msg))
            n += 1
            if max_frames is not None and n >= max_frames:
                break
    return n


def replay(bus: can.BusABC, messages: list[can.Message], *, speed: float = 1.0, ids: set[int] | None = None,
           stop: threading.Event | None = None, on_sent=None) -> int:
    """Send frames keeping their recorded spacing (divided by ``speed``)."""
    if not speed > 0:
        raise ValueError("speed must be > 0")
    msgs = [m for m in messages if ids is None or m.arbitration_id in ids]
    if not msgs:
        return 0
    ts0 = msgs[0].timestamp
    t0 = time.monotonic()
    n = 0
    for m in msgs:
        if stop is not None and stop.is_set():
            break
        delay = t0 + (m.timestamp - ts0) / speed - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        fresh = can.Message(arbitration_id=m.arbitration_id, is_extended_id=m.is_extended_id,
                            is_remote_frame=m.is_remote_frame, is_error_frame=m.is_error_frame,
                            is_fd=m.is_fd, bitrate_switch=m.bitrate_switch, dlc=m.dlc, data=bytes(m.data),
                            timestamp=time.time())
        bus.send(fresh)
        n += 1
        if on_sent is not None:
            on_sent(fresh, time.monotonic())
    return n


def pedal_history(messages: list[can.Message], dbc: str | None = None):
    """The driver inputs in a log as a sim_core InputHistory (time from the first frame);
    frames failing the CRC / length / range checks are skipped."""
    from sim_core import InputHistory

    from .bridge import PEDAL_FRAME
    from .dbc import Database, FrameError

    f = Database(dbc).frame(PEDAL_FRAME)
    t, p, thr = [], [], []
    t0 = None
    for m in messages:
        if m.arbitration_id != f.frame_id or m.is_error_frame or m.is_remote_frame:
            continue
        try:
            v = f.check_and_decode(bytes(m.data))
        except FrameError:
            continue
        t0 = m.timestamp if t0 is None else t0
        t.append(m.timestamp - t0)
        p.append(v["VEH_ClutchPedal"] / 100.0)
        thr.append(v["VEH_AccelPedal"] / 100.0)
    return InputHistory(np.array(t), np.array(p), np.array(thr))


def info(messages: list[can.Message]) -> dict:
    ids: dict[str, int] = {}
    for m in messages:
        k = f"0x{m.arbitration_id:X}"
        ids[k] = ids.get(k, 0) + 1
    # max - min: an unsorted log (warned about) still has a non-negative duration
    ts = [m.timestamp for m in messages]
    span = max(ts) - min(ts) if ts else 0.0
    return {"frames": len(messages), "duration_s": span, "frames_per_id": ids}


def _ids(text: str | None) -> set[int] | None:
    if not text:
        return None
    try:
        return {int(x, 0) for x in text.split(",") if x.strip()}
    except ValueError:
        raise ValueError(f"--ids: comma-separated ids like 0x100,0x300, got {text!r}") from None


def add_parsers(sub: argparse._SubParsersAction) -> None:
    from .cli import add_bus_options

    p = sub.add_parser("record", help="record frames from a bus into .log/.asc/.blf")
    add_bus_options(p)
    p.add_argument("--out", required=True, metavar="FILE", help="output file; the suffix picks the format")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: Ctrl-C)")
    p.add_argument("--ids", metavar="ID,...", help="only these ids, e.g. 0x100 (default: all)")
    p.set_defaults(log_cmd="record")
    p = sub.add_parser("replay", help="replay a .log/.asc/.blf file onto a bus in real time")
    add_bus_options(p)
    p.add_argument("file")
    p.add_argument("--speed", type=float, default=1.0, help="time scale (default: %(default)s = real time)")
    p.add_argument("--ids", metavar="ID,...", help="only these ids (default: all)")
    p.set_defaults(log_cmd="replay")
    p = sub.add_parser("info", help="frames per id and duration of a log file")
    p.add_argument("file")
    p.add_argument("--json", action="store_true")
    p.set_defaults(log_cmd="info")


def run(args: argparse.Namespace) -> int:
    from .bus import open_bus

    if args.log_cmd == "info":
        warnings: list[str] = []
        d = info(read_log(args.file, warnings=warnings))
        for w in warnings:
            print(f"can-log info: warning: {w}", file=sys.stderr)
        if args.json:
            print(json.dumps(d, indent=2))
        else:
            print(f"{args.file}: {d['frames']} frames over {d['duration_s']:.3f} s; per id: {d['frames_per_id']}")
        return 0
    ids = _ids(args.ids)
    stop = StopRequest()  # set by a signal handler: no lock (sim_core.stoprequest)
    import signal

    old = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        if args.log_cmd == "replay":
            msgs = read_log(args.file)
            bus = open_bus(args.interface, args.channel)
            try:
                n = replay(bus, msgs, speed=args.speed, ids=ids, stop=stop)
            finally:
                bus.shutdown()
            print(f"replayed {n} frames from {args.file} onto {args.interface} {args.channel}", file=sys.stderr)
        else:
            _check_suffix(args.out)
            bus = open_bus(args.interface, args.channel)
            try:
                n = record(bus, args.out, duration_s=args.duration, ids=ids, stop=stop)
            finally:
                bus.shutdown()
            print(f"recorded {n} frames into {args.out}", file=sys.stderr)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """``driveline can-log record|replay|info``."""
    p = sub.add_parser("can-log", help="record / replay CAN logs (.log candump, .asc, .blf)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    inner = p.add_subparsers(dest="log_sub", metavar="ACTION")
    inner.required = True
    add_parsers(inner)

    def func(args: argparse.Namespace) -> int:
        from sim_core.cli import CommandError

        from .bus import BusOpenError

        try:
            return run(args)
        except (ValueError, BusOpenError) as exc:
            raise CommandError(str(exc)) from None

    p.set_defaults(func=func)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m can_bridge.log", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="log_sub", required=True)
    add_parsers(sub)
    args = p.parse_args(argv)
    from .bus import BusOpenError

    try:
        return run(args)
    except (ValueError, FileNotFoundError, BusOpenError) as exc:
        print(f"can-log: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
