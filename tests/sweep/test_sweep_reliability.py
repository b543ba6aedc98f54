"""A sweep under hostile conditions (issue 21 items 2, 4, 8, 9, 13): a port that speaks no
Dask, signals while connecting, impossible designs, a resume across a code change, damaged
row files, a full disk, bad options. The Ishigami model keeps the runs short; the cluster
is the session's hand-started one (conftest.dask_cluster)."""
from __future__ import annotations

import errno
import json
import os
import resource
import signal
import socket
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from sim_core.cli import main

from .conftest import BIN, ROOT, SPEC16, write_spec

ISHIGAMI_MC = """\
name: ish
model: ishigami
design:
  method: monte_carlo
  samples: {samples}
  seed: 5
parameters:
  x1: {{range: [-3.0, 3.0]}}
  x2: {{range: [-3.0, 3.0]}}
  x3: {{range: [-3.0, 3.0]}}
outputs: [y]
"""


def _err(capsys, *argv) -> tuple[int, str]:
    rc = main(list(argv))
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    return rc, err


def _last_line(err: str) -> str:
    return err.strip().splitlines()[-1]


class SilentServer:
    """Accepts TCP connections and never says a word (as an HTTP server waiting for a
    request line does to Dask's binary handshake)."""

    def __init__(self) -> None:
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(8)
        self.port = self.sock.getsockname()[1]
        self.accepted = threading.Event()
        self.conns: list[socket.socket] = []
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        while True:
            try:
                c, _ = self.sock.accept()
            except OSError:
                return
            self.conns.append(c)
            self.accepted.set()

    def close(self) -> None:
        for c in self.conns:
            c.close()
        self.sock.close()


@pytest.fixture
def silent():
    s = SilentServer()
    yield s
    s.close()


def _driver(tmp_path: Path, *args: str, limit_bytes: int | None = None) -> subprocess.Popen:
    def limits():
        if limit_bytes:
            resource.setrlimit(resource.RLIMIT_AS, (limit_bytes, limit_bytes))

    return subprocess.Popen([str(BIN / "driveline"), "sweep", *args], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, preexec_fn=limits, start_new_session=True)


def _finish(p: subprocess.Popen, timeout: float) -> tuple[int | None, str]:
    try:
        _, err = p.communicate(timeout=timeout)
        return p.returncode, err
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        _, err = p.communicate()
        return None, err  # hung


# -- item 2: a port that speaks no Dask --------------------------------------------------------------
def test_a_silent_port_times_out_as_asked(tmp_path, capsys, silent):
    spec = write_spec(tmp_path, SPEC16)
    t0 = time.monotonic()
    rc, err = _err(capsys, "sweep", str(spec), "--scheduler", f"tcp://127.0.0.1:{silent.port}", "--timeout", "1.5",
                   "--out", str(tmp_path / "o"))
    assert rc == 2 and "no Dask scheduler answered" in err and "within 1.5 s" in err, err
    assert len(err.strip().splitlines()) == 1 and silent.accepted.is_set() and time.monotonic() - t0 < 30


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_connecting_stops_the_sweep(tmp_path, capsys, silent, sig):
    spec = write_spec(tmp_path, SPEC16)

    def interrupt():
        if silent.accepted.wait(60):
            time.sleep(0.3)
            if signal.getsignal(sig) not in (signal.SIG_DFL, signal.default_int_handler):
                os.kill(os.getpid(), sig)  # the CLI's own handler: it sets the stop flag

    threading.Thread(target=interrupt, daemon=True).start()
    t0 = time.monotonic()
    rc, err = _err(capsys, "sweep", str(spec), "--scheduler", f"tcp://127.0.0.1:{silent.port}", "--timeout", "120",
                   "--out", str(tmp_path / "o"))
    assert rc == 130 and "interrupted: 0 of 16 rows kept" in err and time.monotonic() - t0 < 60, err


# -- item 13: options and output directories that cannot work -------------------------------------------
@pytest.mark.parametrize("args, words", [
    (["--scheduler", "tls://127.0.0.1:9", "--timeout", "2"], "needs the client's TLS settings"),
    (["--scheduler", "tcp://127.0.0.1:9", "--timeout", "nan"], "--timeout must be a positive number, got nan"),
    (["--scheduler", "tcp://127.0.0.1:9", "--timeout", "-1"], "--timeout must be a positive number, got -1"),
    (["--max-hours", "0"], "--max-hours must be a positive number"),
])
def test_bad_connection_options_are_one_line(tmp_path, capsys, args, words):
    spec = write_spec(tmp_path, SPEC16)
    rc, err = _err(capsys, "sweep", str(spec), "--out", str(tmp_path / "o"), *args)
    assert rc == 2 and words in err and len(err.strip().splitlines()) == 1, err


def test_an_output_path_that_cannot_be_a_directory_is_one_line(tmp_path, capsys):
    spec = write_spec(tmp_path, SPEC16)
    blocker = tmp_path / "afile"
    blocker.write_text("mine")
    for out in (blocker, blocker / "sub"):
        rc, err = _err(capsys, "sweep", str(spec), "--out", str(out))
        assert rc == 2 and str(blocker) in err and len(err.strip().splitlines()) == 1, err
    assert blocker.read_text() == "mine"


# -- item 4: a design too large for the machine is refused before anything is built -----------------------
def test_a_design_too_big_for_memory_and_disk_is_refused_up_front(tmp_path):
    spec = write_spec(tmp_path, ISHIGAMI_MC.format(samples=10**9))
    out = tmp_path / "o"
    t0 = time.monotonic()
    # 3 GB of address space: drawing the design would need 24 GB (the old driver's MemoryError)
    rc, err = _finish(_driver(tmp_path, str(spec), "--out", str(out), limit_bytes=3 * 1024**3), 120)
    assert rc == 2 and "Traceback" not in err, (rc, err)
    line = _last_line(err)
    assert "a design of 1,000,000,000 variants needs" in line and "GB of driver memory" in line, line
    assert "refused before anything was built" in line and time.monotonic() - t0 < 120
    assert not out.exists()


def test_a_sweep_estimated_too_long_is_refused_with_the_numbers(dask_cluster, tmp_path, capsys):
    spec = write_spec(tmp_path, ISHIGAMI_MC.format(samples=64))
    rc, err = _err(capsys, "sweep", str(spec), "--scheduler", dask_cluster.address, "--out", str(tmp_path / "o"),
                   "--max-hours", "1e-12")
    line = _last_line(err)
    assert rc == 2 and "the sweep would take about" in line and "s a variant, timed on a worker" in line, err
    assert "over --max-hours 1e-12" in line
    assert not list((tmp_path / "o" / "rows").glob("part-*"))


def test_a_large_design_streams_with_a_bounded_window(dask_cluster, tmp_path, capsys, monkeypatch):
    """No more chunks in flight than the window: a million-variant design never sits in
    the scheduler as a million tasks."""
    import sim_core.sweep.run as run

    seen = []
    real = run.Chunk

    def counting(job, variants):
        seen.append(len(variants))
        return real(job, variants)

    monkeypatch.setattr(run, "Chunk", counting)
    monkeypatch.setattr(run, "IN_FLIGHT_PER_WORKER", 1)
    spec = write_spec(tmp_path, ISHIGAMI_MC.format(samples=4000))
    capsys.readouterr()
    assert main(["sweep", str(spec), "--scheduler", dask_cluster.address, "--out", str(tmp_path / "o"),
                 "--chunk-size", "100", "--no-plots", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["rows"] == 4000 and sum(seen) == 4000 and len(seen) == 40
    assert res["estimate"]["variants"] == 4000 and res["estimate"]["time_s"] > 0


# -- items 8 and 9: provenance and sealed row files --------------------------------------------------------
@pytest.fixture
def finished(dask_cluster, tmp_path, capsys):
    spec = write_spec(tmp_path, ISHIGAMI_MC.format(samples=48))
    out = tmp_path / "o"
    capsys.readouterr()
    assert main(["sweep", str(spec), "--scheduler", dask_cluster.address, "--out", str(out), "--chunk-size", "8",
                 "--no-plots", "--json"]) == 0
    capsys.readouterr()
    return spec, out, pq.read_table(out / "results.parquet")


def _resume(capsys, spec, out, cluster) -> tuple[int, str]:
    return _err(capsys, "sweep", str(spec), "--scheduler", cluster.address, "--out", str(out), "--resume",
                "--no-plots")


def test_the_manifest_records_the_code_and_a_resume_across_a_change_is_refused(finished, dask_cluster, capsys):
    spec, out, _ = finished
    m = json.loads((out / "sweep.json").read_text())
    assert set(m["code"]) == {"ros_driveline", "sim_core", "kernel_sources_sha256", "sim_core_sources_sha256"}
    sorted((out / "rows").glob("part-*"))[2].unlink()  # an unfinished sweep
    for edit, words in ((lambda c: c.update(sim_core_sources_sha256="0" * 64), "sim_core sources sha256"),
                        (lambda c: c.update(kernel_sources_sha256="1" * 64), "kernel sources sha256"),
                        (lambda c: c.clear(), "sim_core None ->")):
        changed = json.loads(json.dumps(m))
        edit(changed["code"])
        (out / "sweep.json").write_text(json.dumps(changed))
        rc, err = _resume(capsys, spec, out, dask_cluster)
        assert rc == 2 and "the code changed since the sweep started" in err and words in err, err
    old = {k: v for k, v in m.items() if k != "code"}
    old["format"] = "ros-driveline-sweep/1"  # a directory written before this
    (out / "sweep.json").write_text(json.dumps(old))
    rc, err = _resume(capsys, spec, out, dask_cluster)
    assert rc == 2 and "'ros-driveline-sweep/1'" in err
    (out / "sweep.json").write_text(json.dumps(m))
    rc, err = _resume(capsys, spec, out, dask_cluster)
    assert rc == 0 and len(pq.read_table(out / "results.parquet")) == 48


def test_workers_running_other_code_are_refused(dask_cluster, tmp_path, capsys, monkeypatch):
    import sim_core.sweep.run as run

    monkeypatch.setattr(run, "sources_sha256", lambda: "f" * 64)
    spec = write_spec(tmp_path, ISHIGAMI_MC.format(samples=8))
    rc, err = _err(capsys, "sweep", str(spec), "--scheduler", dask_cluster.address, "--out", str(tmp_path / "o"))
    assert rc == 2 and "runs other sim_core sources than this driver" in err


def test_every_bit_flip_in_a_part_is_found():
    """200 single-bit flips anywhere in a sealed part (its name included): all found."""
    from sim_core.sweep.store import SweepStore, part_is_sound

    class Spec:  # what write_rows needs of a spec
        parameters, outputs = (), ("y",)

    tmp = Path(os.environ.get("TMPDIR", "/tmp")) / f"reliab-parts-{os.getpid()}"
    (tmp / "rows").mkdir(parents=True, exist_ok=True)
    try:
        store = SweepStore(tmp, Spec(), 8)
        path = store.write_rows([{"variant": i, "y": i * 0.5, "error": None, "wall_s": 0.0, "worker": "w"}
                                 for i in range(8)])
        assert part_is_sound(path) and pq.read_table(path).num_rows == 8
        data = path.read_bytes()
        rng = np.random.default_rng(21)
        for k in rng.integers(0, len(data) * 8, 200):
            flipped = bytearray(data)
            flipped[k // 8] ^= 1 << (k % 8)
            path.write_bytes(bytes(flipped))
            assert not part_is_sound(path), k
        path.write_bytes(data)
        renamed = path.with_name(path.name.replace("-0000007-", "-0000006-"))  # a flip in the variant range
        path.rename(renamed)
        assert not part_is_sound(renamed)
    finally:
        for f in (tmp / "rows").iterdir():
            f.unlink()
        (tmp / "rows").rmdir()
        tmp.rmdir()


def test_a_damaged_part_is_named_then_rerun_on_resume(finished, dask_cluster, capsys):
    from sim_core.sweep import report as R
    from sim_core.sweep.store import StoreError

    spec, out, before = finished
    victim = sorted((out / "rows").glob("part-*"))[1]
    data = bytearray(victim.read_bytes())
    data[len(data) // 2] ^= 0x10  # one bit, inside the column data
    victim.write_bytes(bytes(data))
    with pytest.raises(StoreError, match=f"{victim.name}: damaged"):
        R.load(out)
    rc, err = _resume(capsys, spec, out, dask_cluster)
    assert rc == 0 and f"rows/{victim.name} was damaged" in err and "its variants ran again" in err, err
    assert (out / "damaged" / victim.name).exists()  # kept aside, not deleted
    after = pq.read_table(out / "results.parquet")
    assert after.column("variant").to_pylist() == list(range(48))
    assert after.column("y").to_pylist() == before.column("y").to_pylist()


@pytest.mark.parametrize("damage", ["truncated", "value changed", "missing"])
def test_a_damaged_design_file_is_named_then_written_again_on_resume(finished, dask_cluster, capsys, damage):
    """design.parquet holds the unit-cube points the sensitivity indices are read off: a
    truncated, altered or missing one is refused by name (no traceback), and --resume moves it
    aside and writes the spec's design again (a user test: a pyarrow traceback on resume)."""
    from sim_core.sweep import report as R
    from sim_core.sweep.store import StoreError

    spec, out, before = finished
    path = out / "design.parquet"
    good = pq.read_table(path)
    if damage == "truncated":
        path.write_bytes(path.read_bytes()[:100])
    elif damage == "value changed":
        col = good.column_names[1]
        pq.write_table(good.set_column(1, col, pa.array([v + 1e-9 for v in good.column(col).to_pylist()])), path)
    else:
        path.unlink()
    if damage != "value changed":  # a readable, altered design is only found against the spec
        with pytest.raises(StoreError, match="design.parquet: corrupted or missing"):
            R.load(out)
    rc, err = _resume(capsys, spec, out, dask_cluster)
    assert rc == 0 and "design.parquet was corrupted or missing" in err and "Traceback" not in err, err
    assert pq.read_table(path).equals(good)
    assert (out / "damaged" / "design.parquet").exists() is (damage != "missing")  # kept aside, not deleted
    after = pq.read_table(out / "results.parquet")
    assert after.column("y").to_pylist() == before.column("y").to_pylist()


# -- item 13: a full disk in the middle of a sweep ---------------------------------------------------------
def test_a_full_disk_stops_the_sweep_in_one_line_and_keeps_the_rows_whole(dask_cluster, tmp_path, capsys,
                                                                          monkeypatch):
    import sim_core.sweep.store as store
    from sim_core.sweep.store import part_is_sound

    real = store.pq.write_table
    calls = {"n": 0}

    def filling(table, where, *a, **kw):
        calls["n"] += 1
        if calls["n"] > 3 and "rows" in str(where):  # design.parquet, then two parts, then the disk is full
            Path(where).write_bytes(b"PAR1 half a part")
            raise OSError(errno.ENOSPC, "No space left on device", str(where))
        return real(table, where, *a, **kw)

    monkeypatch.setattr(store.pq, "write_table", filling)
    spec = write_spec(tmp_path, ISHIGAMI_MC.format(samples=64))
    out = tmp_path / "o"
    rc, err = _err(capsys, "sweep", str(spec), "--scheduler", dask_cluster.address, "--out", str(out),
                   "--chunk-size", "8", "--no-plots")
    line = _last_line(err)
    assert rc == 2 and "No space left on device" in line and "16 of 64 rows kept" in line and "--resume" in line
    files = sorted(p.name for p in (out / "rows").iterdir())
    assert len(files) == 2 and all(part_is_sound(out / "rows" / f) for f in files), files  # no partial file
    monkeypatch.setattr(store.pq, "write_table", real)  # space freed
    rc, err = _resume(capsys, spec, out, dask_cluster)
    assert rc == 0 and pq.read_table(out / "results.parquet").column("variant").to_pylist() == list(range(64))
