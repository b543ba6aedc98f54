"""Damaged CAN logs and vanishing bus clients: one clear line naming file and line,
never a traceback (issue 9, items 10 and 12)."""
from __future__ import annotations

import base64
import os
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from .conftest import free_port, wait_port

from can_bridge.log import LogError, read_log, write_log

REPO = Path(__file__).resolve().parents[2]
PY = sys.executable


def _frames(n=700):
    return [can.Message(arbitration_id=0x100, data=bytes([i % 256, 1, 2, 3, 4, 5, 6, 7]), timestamp=100 + i * 0.01,
                        is_extended_id=False) for i in range(n)]


def _info(path) -> subprocess.CompletedProcess:
    return subprocess.run([str(Path(PY).parent / "driveline"), "can-log", "info", str(path)], capture_output=True,
                          text=True, cwd=REPO, timeout=60)


@pytest.mark.parametrize("name, content, why", [
    ("garbage.blf", os.urandom(3000), "not a BLF file"),
    ("empty.blf", b"", "empty file"),
    ("empty.log", b"", "empty file"),
    ("binary.log", bytes(range(256)) * 4, ":1: "),
])
def test_garbage_and_empty_logs(tmp_path, name, content, why):
    p = tmp_path / name
    p.write_bytes(content)
    with pytest.raises(LogError, match=why):
        read_log(str(p))
    r = _info(p)
    assert r.returncode == 2 and str(p) in r.stderr and "Traceback" not in r.stderr


def test_bit_flipped_blf_is_corrupted(tmp_path):
    p = tmp_path / "x.blf"
    write_log(str(p), _frames())
    data = bytearray(p.read_bytes())
    data[len(data) // 2] ^= 0x10
    p.write_bytes(bytes(data))
    r = _info(p)
    assert r.returncode == 2 and "corrupted BLF data" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize("suffix, why", [(".asc", "no closing 'End TriggerBlock'"), (".blf", "truncated")])
def test_truncated_logs_are_refused(tmp_path, suffix, why):
    p = tmp_path / f"x{suffix}"
    write_log(str(p), _frames())
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    with pytest.raises(LogError, match=why):
        read_log(str(p))


def test_cut_last_line_of_a_candump_log(tmp_path):
    p = tmp_path / "x.log"
    write_log(str(p), _frames(10))
    p.write_bytes(p.read_bytes()[:-7])
    with pytest.raises(LogError, match=r"x.log:10: truncated"):
        read_log(str(p))


@pytest.mark.parametrize("suffix", [".log", ".asc"])
def test_parse_errors_name_file_and_line(tmp_path, suffix):
    p = tmp_path / f"x{suffix}"
    write_log(str(p), _frames(10))
    lines = p.read_text().splitlines(keepends=True)
    k = next(i for i, ln in enumerate(lines) if "100" in ln and ("#" in ln or " Rx " in ln)) + 3
    lines[k] = lines[k].replace("100", "1Z0", 1) if suffix == ".log" else lines[k].replace(" d 8 ", " d 8 Q", 1)
    p.write_text("".join(lines))
    r = _info(p)
    assert r.returncode == 2 and f"{p}:{k + 1}:" in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_unsorted_log_is_warned_with_its_line_and_duration_stays_positive(tmp_path):
    m = _frames()
    m[300], m[301] = m[301], m[300]
    p = tmp_path / "u.log"
    write_log(str(p), m)
    r = _info(p)
    assert r.returncode == 0 and "line 302: time goes back" in r.stderr
    assert "over 6.990 s" in r.stdout
    with pytest.raises(LogError, match="not sorted"):
        read_log(str(p))  # replay refuses it


def test_serve_survives_abrupt_disconnects_without_tracebacks():
    port = free_port()
    sim = subprocess.Popen([PY, "-m", "can_bridge.cli", "--serve", str(port), "--duration", "4",
                            "--status-interval", "0"], stderr=subprocess.PIPE, stdout=subprocess.DEVNULL,
                           text=True, cwd=REPO)
    try:
        wait_port(port)
        for _ in range(3):
            s = socket.create_connection(("127.0.0.1", port))
            key = base64.b64encode(os.urandom(16)).decode()
            s.sendall((f"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                       f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n").encode())
            s.recv(4096)
            time.sleep(0.2)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))  # RST, not FIN
            s.close()
            time.sleep(0.2)
        _, err = sim.communicate(timeout=30)
    finally:
        if sim.poll() is None:
            sim.kill()
            sim.wait()
    assert sim.returncode == 0
    assert "Traceback" not in err and "ConnectionResetError" in err
    assert err.count("disconnected abruptly") >= 1
