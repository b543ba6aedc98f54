"""The vehicle-CAN database: loading the DBC, E2E protection (CRC + rolling counter),
range-checked encode/decode and the bus-load figure.

Every frame layout lives in ``driveline.dbc``; this module only knows the naming rule
for the protection signals (``<frame>_CRC``, one byte, byte aligned; ``<frame>_Counter``)
and takes widths, positions, cycle times, ranges and the bit rate from the DBC.

``python -m can_bridge.dbc [--dbc FILE] [--json]`` prints the per-frame bus-load table.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import cantools

DEFAULT_DBC = str(resources.files("can_bridge") / "driveline.dbc")
RIG_NODE = "RIG"  # sends driver inputs
SIM_NODE = "SIM"  # sends simulator outputs


def _crc8_table(poly: int) -> bytes:
    t = bytearray(256)
    for i in range(256):
        c = i
        for _ in range(8):
            c = ((c << 1) ^ poly) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        t[i] = c
    return bytes(t)


_CRC8_1D = _crc8_table(0x1D)


def crc8_sae_j1850(data: bytes) -> int:
    """CRC-8/SAE-J1850: poly 0x1D, init 0xFF, xorout 0xFF, not reflected (check 0x4B).

    Table-driven (the same result as ``crccheck``'s ``Crc8SaeJ1850``, which the tests
    compare it with; 5 x quicker per frame)."""
    c = 0xFF
    t = _CRC8_1D
    for b in data:
        c = t[c ^ b]
    return c ^ 0xFF


class _Codec:
    """A frame's signals as precomputed bit fields: encode and decode without cantools'
    per-call checks (it costs ~25 us per frame, and the bridge sends ~1550 frames/s).

    Built only for frames whose signals are all Intel-order integer signals without
    multiplexing (every frame of driveline.dbc); the raw value of each signal comes from
    the signal's own cantools conversion, so values and rounding are cantools' (the tests
    compare the bytes and the decoded values with cantools' for random values)."""

    def __init__(self, message: "cantools.database.Message", skip: tuple[str | None, ...]) -> None:
        self.length = message.length
        self.fields = []  # (name, start, mask, signed bit or 0, conversion, lo, hi, scale)
        self.tx_fields = []  # the fields encode() fills (not the CRC and counter)
        self.by_name = {}
        for sig in message.signals:
            if sig.byte_order != "little_endian" or sig.is_float or sig.multiplexer_ids or sig.is_multiplexer:
                raise ValueError(f"{message.name}.{sig.name}: no fast codec")
            mask = (1 << sig.length) - 1
            lo = sig.minimum if sig.minimum is not None else -math.inf
            hi = sig.maximum if sig.maximum is not None else math.inf
            for v in (lo, hi):  # the clamped range must be representable, as cantools' strict check
                if math.isfinite(v):
                    raw = sig.conversion.numeric_scaled_to_raw(v)
                    rlo, rhi = (-(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1) if sig.is_signed else (0, mask)
                    if not rlo <= raw <= rhi:
                        raise ValueError(f"{message.name}.{sig.name}: range not representable")
            f = (sig.name, sig.start, mask, (1 << (sig.length - 1)) if sig.is_signed else 0, sig.conversion,
                 lo, hi, abs(sig.scale))
            self.fields.append(f)
            self.by_name[sig.name] = f
            if sig.name not in skip:
                self.tx_fields.append(f)

    def decode(self, data: bytes) -> dict[str, float]:
        x = int.from_bytes(data, "little")
        out = {}
        for name, start, mask, sbit, conv, _lo, _hi, _sc in self.fields:
            raw = (x >> start) & mask
            if sbit and raw & sbit:
                raw -= mask + 1
            out[name] = conv.raw_to_scaled(raw, False)
        return out


class FrameError(ValueError):
    """A received frame failed a check; ``kind`` names which (a status counter key)."""

    def __init__(self, kind: str, detail: str) -> None:
        super().__init__(f"{kind}: {detail}")
        self.kind = kind
        self.detail = detail


@dataclass
class E2EFrame:
    """One DBC message with its protection signals located, plus a tx counter."""

    message: "cantools.database.Message"
    crc_signal: str | None
    counter_signal: str | None
    crc_byte: int | None
    counter_modulus: int
    max_delta: int
    data_id: bytes
    tx_counter: int = 0
    codec: "_Codec | None" = None  # precomputed bit fields (None: cantools does it)

    @property
    def name(self) -> str:
        return self.message.name

    @property
    def frame_id(self) -> int:
        return self.message.frame_id

    @property
    def cycle_time_s(self) -> float | None:
        ct = self.message.cycle_time
        return ct / 1000.0 if ct else None

    def crc(self, payload: bytes) -> int:
        assert self.crc_byte is not None
        covered = payload[: self.crc_byte] + payload[self.crc_byte + 1:]
        return crc8_sae_j1850(self.data_id + covered)

    # -- transmit ----------------------------------------------------------------------
    def encode(self, values: dict[str, float]) -> tuple[bytes, int]:
        """Encode physical values (clamped into the DBC ranges; returns the number of
        values that had to be clamped), insert the next counter value and the CRC."""
        c = self.codec
        if c is None:
            return self.encode_cantools(values)
        x = 0
        clamped = 0
        for name, start, mask, _sbit, conv, lo, hi, _sc in c.tx_fields:
            v = float(values.get(name, 0.0))
            if not math.isfinite(v):
                v, clamped = 0.0, clamped + 1
            if v < lo or v > hi:
                v, clamped = min(max(v, lo), hi), clamped + 1
            x |= (conv.numeric_scaled_to_raw(v) & mask) << start
        if self.counter_signal:
            _n, start, mask, *_ = c.by_name[self.counter_signal]
            x |= (self.tx_counter & mask) << start
            self.tx_counter = (self.tx_counter + 1) % self.counter_modulus
        if self.crc_signal:
            data = bytearray(x.to_bytes(c.length, "little"))  # the CRC byte is 0 here
            data[self.crc_byte] = self.crc(data)
            return bytes(data), clamped
        return x.to_bytes(c.length, "little"), clamped

    def encode_cantools(self, values: dict[str, float]) -> tuple[bytes, int]:
        """``encode`` by cantools (frames without a fast codec; the reference in the tests)."""
        sig_values: dict[str, float] = {}
        clamped = 0
        for sig in self.message.signals:
            if sig.name in (self.crc_signal, self.counter_signal):
                continue
            v = float(values.get(sig.name, 0.0))
            if not math.isfinite(v):
                v, clamped = 0.0, clamped + 1
            lo = sig.minimum if sig.minimum is not None else -math.inf
            hi = sig.maximum if sig.maximum is not None else math.inf
            if v < lo or v > hi:
                v, clamped = min(max(v, lo), hi), clamped + 1
            sig_values[sig.name] = v
        if self.counter_signal:
            sig_values[self.counter_signal] = self.tx_counter
            self.tx_counter = (self.tx_counter + 1) % self.counter_modulus
        if self.crc_signal:
            sig_values[self.crc_signal] = 0
        data = bytearray(self.message.encode(sig_values, scaling=True, padding=False, strict=True))
        if self.crc_signal:
            data[self.crc_byte] = self.crc(bytes(data))
        return bytes(data), clamped

    # -- receive -------------------------------------------------------------------------
    def check_and_decode(self, data: bytes) -> dict[str, float]:
        """Length, CRC and ranges (raises FrameError); the counter is the caller's."""
        if len(data) != self.message.length:
            raise FrameError("length", f"{self.name}: {len(data)} bytes, DBC says {self.message.length}")
        if self.crc_signal and data[self.crc_byte] != self.crc(data):
            raise FrameError("crc", f"{self.name}: CRC 0x{data[self.crc_byte]:02X}, expected 0x{self.crc(data):02X}")
        if self.codec is not None:
            values = self.codec.decode(data)
            for name, _st, _m, _sb, _cv, lo, hi, scale in self.codec.fields:
                v = values[name]
                tol = 0.5 * scale  # half a resolution step of slack for the scaling rounding
                if v < lo - tol or v > hi + tol:
                    sig = self.message.get_signal_by_name(name)
                    raise FrameError("range", f"{self.name}.{name} = {v:g} outside [{sig.minimum}, {sig.maximum}]")
            return values
        values = self.message.decode(data, decode_choices=False, scaling=True, allow_truncated=False)
        for sig in self.message.signals:
            v = values[sig.name]
            # half a resolution step of slack for the scaling rounding
            tol = 0.5 * abs(sig.scale)
            if sig.minimum is not None and v < sig.minimum - tol or sig.maximum is not None and v > sig.maximum + tol:
                raise FrameError("range", f"{self.name}.{sig.name} = {v:g} outside [{sig.minimum}, {sig.maximum}]")
        return values

    def counter_delta(self, new: int, last: int) -> int:
        return (new - last) % self.counter_modulus


class Database:
    """The loaded DBC with E2E metadata per frame."""

    def __init__(self, path: str | None = None) -> None:
        self.path = str(path or DEFAULT_DBC)
        try:
            self.db = cantools.database.load_file(self.path, strict=True)
        except FileNotFoundError:
            raise
        except Exception as exc:  # cantools raises several parser errors
            raise ValueError(f"{self.path}: not a usable DBC file: {exc}") from exc
        self.frames: dict[tuple[int, bool], E2EFrame] = {}
        self.by_name: dict[str, E2EFrame] = {}
        defs = getattr(self.db.dbc, "attribute_definitions", {}) or {}
        default_delta = int(defs["E2EMaxDeltaCounter"].default_value) if "E2EMaxDeltaCounter" in defs else 1
        for m in self.db.messages:
            names = {s.name for s in m.signals}
            crc = f"{m.name}_CRC" if f"{m.name}_CRC" in names else None
            ctr = f"{m.name}_Counter" if f"{m.name}_Counter" in names else None
            crc_byte = None
            if crc:
                s = m.get_signal_by_name(crc)
                if s.length != 8 or s.start % 8 or s.byte_order != "little_endian":
                    raise ValueError(f"{self.path}: {crc} must be one byte-aligned Intel byte")
                crc_byte = s.start // 8
            modulus = 2 ** m.get_signal_by_name(ctr).length if ctr else 1
            attr = m.dbc.attributes.get("E2EMaxDeltaCounter") if m.dbc else None
            max_delta = int(attr.value) if attr is not None else default_delta
            data_id = bytes([m.frame_id & 0xFF, (m.frame_id >> 8) & 0xFF])
            f = E2EFrame(m, crc, ctr, crc_byte, modulus, max_delta, data_id)
            try:
                f.codec = _Codec(m, (crc, ctr))
            except ValueError:  # big-endian, float or multiplexed signals: cantools encodes
                f.codec = None
            self.frames[(m.frame_id, bool(m.is_extended_frame))] = f
            self.by_name[m.name] = f
        attrs = self.db.dbc.attributes if self.db.dbc else {}
        self.bitrate = int(attrs["Baudrate"].value) if "Baudrate" in attrs else 500_000

    def sent_by(self, node: str) -> list[E2EFrame]:
        return [f for f in self.frames.values() if node in f.message.senders]

    def frame(self, name: str) -> E2EFrame:
        return self.by_name[name]

    def lookup(self, frame_id: int, extended: bool) -> E2EFrame | None:
        return self.frames.get((frame_id, bool(extended)))

    @property
    def comment(self) -> str:
        """The network comment (CM_ "..."), where the bus load is stated."""
        return _general_comment(self.path)


def _general_comment(path: str) -> str:
    """The DBC's network comment (CM_ "..." without an object); cantools drops it."""
    import re

    text = Path(path).read_text(encoding="utf-8", errors="replace")
    m = re.search(r'^CM_ "((?:[^"\\]|\\.)*)";', text, re.MULTILINE | re.DOTALL)
    return m.group(1) if m else ""


# -- bus load ----------------------------------------------------------------------------
def frame_bits(dlc: int, extended: bool = False, stuffing: bool = True) -> int:
    """Bits a classic CAN data frame occupies incl. the 3-bit intermission.

    Worst-case bit stuffing after Davis, Burns, Bril & Lukkien (2007): of the
    34 (11-bit id) / 54 (29-bit id) header bits + 8*DLC data bits subject to stuffing,
    at most one stuff bit per 4 after the first; 13 bits (CRC delimiter, ACK, EOF,
    intermission) are never stuffed.
    """
    g = 54 if extended else 34
    base = g + 8 * dlc + 13
    if not stuffing:
        return base
    return base + (g + 8 * dlc - 1) // 4


@dataclass(frozen=True)
class LoadRow:
    name: str
    frame_id: int
    dlc: int
    cycle_ms: float
    sender: str
    frames_per_s: float
    bits_worst: int
    bits_nominal: int
    load_worst_pct: float
    load_nominal_pct: float


def bus_load(database: Database) -> tuple[list[LoadRow], float, float]:
    """Per-frame rows and the total worst-case and unstuffed load, percent of bit rate."""
    rows = []
    for f in sorted(database.frames.values(), key=lambda f: f.frame_id):
        m = f.message
        if not m.cycle_time:
            raise ValueError(f"{m.name}: no GenMsgCycleTime")
        rate = 1000.0 / m.cycle_time
        bw = frame_bits(m.length, m.is_extended_frame, True)
        bn = frame_bits(m.length, m.is_extended_frame, False)
        rows.append(LoadRow(m.name, m.frame_id, m.length, float(m.cycle_time), ",".join(m.senders), rate,
                            bw, bn, 100.0 * rate * bw / database.bitrate, 100.0 * rate * bn / database.bitrate))
    return rows, sum(r.load_worst_pct for r in rows), sum(r.load_nominal_pct for r in rows)


def load_table_text(database: Database) -> str:
    rows, worst, nominal = bus_load(database)
    lines = [f"bus load of {Path(database.path).name} at {database.bitrate / 1000:g} kbit/s",
             f"{'frame':<16} {'id':>5} {'dlc':>3} {'cycle':>7} {'from':>4} {'1/s':>6} {'bits*':>5} {'load*':>7} {'load':>7}"]
    for r in rows:
        lines.append(f"{r.name:<16} 0x{r.frame_id:03X} {r.dlc:>3} {r.cycle_ms:>5g}ms {r.sender:>4} {r.frames_per_s:>6.0f} "
                     f"{r.bits_worst:>5} {r.load_worst_pct:>6.2f}% {r.load_nominal_pct:>6.2f}%")
    lines.append(f"{'total':<16} {'':>5} {'':>3} {'':>7} {'':>4} {sum(r.frames_per_s for r in rows):>6.0f} "
                 f"{'':>5} {worst:>6.2f}% {nominal:>6.2f}%")
    lines.append("* worst-case bit stuffing; 'load' = no stuff bits; both incl. 3-bit intermission")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m can_bridge.dbc", description="bus load of the driveline DBC")
    p.add_argument("--dbc", default=None, help="DBC file (default: the packaged driveline.dbc)")
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    d = Database(a.dbc)
    if a.json:
        rows, worst, nominal = bus_load(d)
        print(json.dumps({"bitrate": d.bitrate, "load_worst_pct": worst, "load_nominal_pct": nominal,
                          "frames": [r.__dict__ for r in rows]}, indent=2))
    else:
        print(load_table_text(d))
    return 0


if __name__ == "__main__":
    sys.exit(main())
