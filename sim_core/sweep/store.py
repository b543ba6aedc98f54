"""Where a sweep's results live: a directory with a Parquet dataset of rows.

    OUT/sweep.json            manifest: the spec (and its hash), design, inputs, outputs
    OUT/design.parquet        every variant's input values (and unit-cube point)
    OUT/rows/part-*.parquet   one file per finished chunk, written to a hidden temporary
                              name and renamed into place, so a file either holds a whole
                              chunk or does not exist: a killed sweep keeps every finished
                              row, and --resume runs only the variants not in rows/
    OUT/damaged/              parts whose checksum failed, moved aside by --resume (their
                              variants run again)
    OUT/results.parquet       all rows in variant order, written when the sweep completes

A single Parquet file cannot be appended to safely (its footer is written at close), so
rows stream into a dataset of small files instead; pyarrow reads the directory as one
table (files starting with '.' are ignored).

Each part is sealed: its name carries a sha256 of its bytes and variant range
(``part-FIRST-LAST-SHA256.parquet``), given with the rename that makes it appear, so a
flipped bit anywhere in it (or in its name) is found before the file is parsed. The
manifest records the code that computed the rows (provenance.py); a resume across a
code change is refused.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from .design import Design
from .provenance import code_identity, describe_change
from .spec import SweepSpec

MANIFEST = "sweep.json"
FORMAT = "ros-driveline-sweep/2"  # /2: sealed parts, code identity
PART = re.compile(r"part-(\d+)-(\d+)-([0-9a-f]{64})\.parquet")
DAMAGED = "damaged"


class StoreError(Exception):
    """The output directory cannot take this sweep (message for the user)."""


@contextlib.contextmanager
def writing(root: Path) -> Iterator[None]:
    """An output directory that cannot be made or written to (a file in the way, no
    permission, a full disk) is one line naming the path; what was written stays whole."""
    try:
        yield
    except OSError as exc:
        raise StoreError(f"{exc.filename or root}: {exc.strerror or exc}: cannot write the sweep's results "
                         f"there (--out {root}; rows already written are kept, --resume continues)") from None


def schema(spec: SweepSpec) -> pa.Schema:
    fields = [pa.field("variant", pa.int64())]
    fields += [pa.field(p.key, pa.string() if p.is_text else pa.float64()) for p in spec.parameters]
    fields += [pa.field(o, pa.float64()) for o in spec.outputs]
    fields += [pa.field("error", pa.string()), pa.field("wall_s", pa.float64()), pa.field("worker", pa.string())]
    if getattr(spec, "model", None) == "driveline":  # which integrator gave the row, and why auto chose RK4 (sweep/auto.py)
        fields += [pa.field("integrator", pa.string()), pa.field("integrator_note", pa.string())]
    return pa.schema(fields)


@dataclass
class SweepStore:
    root: Path
    spec: SweepSpec
    size: int
    damaged: list[str] = field(default_factory=list)  # parts moved aside on opening (their variants run again)
    _create: tuple | None = field(default=None, repr=False)  # (manifest, design) a new store writes in begin()

    @property
    def rows_dir(self) -> Path:
        return self.root / "rows"

    # -- opening ---------------------------------------------------------------------------
    @classmethod
    def open(cls, root: str | Path, spec: SweepSpec, design: Design, base_identity: dict, *,
             resume: bool) -> "SweepStore":
        """A new store, or with ``resume`` the existing one (which must be this sweep, from
        this code). A new store writes nothing before :meth:`begin` (a sweep refused once
        the workers are up leaves no directory behind)."""
        root = Path(root)
        with writing(root):
            return cls._open(root, spec, design, base_identity, resume)

    @classmethod
    def _open(cls, root: Path, spec: SweepSpec, design: Design, base_identity: dict, resume: bool) -> "SweepStore":
        manifest = {"format": FORMAT, "name": spec.name, "spec_file": spec.source, "spec_sha256": spec.text_sha256,
                    "model": spec.model, "integrator": spec.integrator, "method": spec.design.method,
                    "design": vars(spec.design), "variants": design.size, "inputs": list(spec.input_names),
                    "input_kinds": {p.key: p.describe() for p in spec.parameters},
                    "outputs": list(spec.outputs), "base": base_identity, "code": code_identity()}
        existing = root / MANIFEST
        if existing.exists():
            try:
                old = json.loads(existing.read_text())
                if not isinstance(old, dict):
                    raise ValueError("not a JSON object")
            except (OSError, ValueError) as exc:
                raise StoreError(f"{existing}: unreadable sweep manifest ({exc})") from None
            if not resume:
                n = len(np.unique(_variants([q for q in _parts(root / "rows") if part_is_sound(q)])))
                raise StoreError(f"{root} already holds sweep {old.get('name')!r} ({n} of {old.get('variants')} "
                                 f"rows): --resume continues it, or choose another --out")
            for key in ("spec_sha256", "base", "variants"):
                if old.get(key) != manifest[key]:
                    what = {"spec_sha256": "the spec file changed", "base": "the base parameter set changed",
                            "variants": "the design size changed"}[key]
                    raise StoreError(f"cannot resume {root}: {what} since the sweep started; run the new spec "
                                     f"into another --out")
            change = describe_change(old.get("code"), manifest["code"]) if old.get("format") == FORMAT else \
                f"its format is {old.get('format')!r}, not {FORMAT!r} (rows without checksums or code identity)"
            if change:
                raise StoreError(f"cannot resume {root}: the code changed since the sweep started ({change}); its "
                                 f"rows would mix two versions of the simulator: run the sweep into another --out")
        else:
            stray = sorted(p.name for p in root.iterdir() if not p.name.startswith(".")) if root.exists() else []
            if stray:
                raise StoreError(f"{root} is not empty and holds no sweep ({', '.join(stray[:3])} ...): choose another --out")
            return cls(root, spec, design.size, _create=(manifest, design))
        (root / "rows").mkdir(exist_ok=True)
        for stale in (root / "rows").glob(".part-*.tmp"):  # a chunk being written when the driver died
            stale.unlink(missing_ok=True)
        store = cls(root, spec, design.size)
        store.damaged = _quarantine(root) + _mend_design(root, spec, design)
        return store

    def begin(self) -> None:
        """Write a new store's manifest and design (nothing to do when resuming)."""
        if self._create is None:
            return
        manifest, design = self._create
        with writing(self.root):
            self.root.mkdir(parents=True, exist_ok=True)
            pq.write_table(_design_table(self.spec, design), self.root / "design.parquet")
            self.rows_dir.mkdir(exist_ok=True)
            _write_atomic(self.root / MANIFEST, json.dumps(manifest, indent=2, default=str).encode())
        self._create = None

    # -- rows --------------------------------------------------------------------------------
    def done(self) -> np.ndarray:
        """Variant indices with a row in rows/ (sorted, unique; the parts were checked when
        the store was opened)."""
        return np.unique(_variants(_parts(self.rows_dir))).astype(np.int64)

    def write_rows(self, rows: list[dict[str, Any]]) -> Path:
        """One finished chunk: a sealed Parquet file that appears whole or not at all."""
        sch = schema(self.spec)
        table = pa.Table.from_pylist([{f.name: r.get(f.name) for f in sch} for r in rows], schema=sch)
        first, last = min(r["variant"] for r in rows), max(r["variant"] for r in rows)
        tmp = self.rows_dir / f".part-{first:07d}-{last:07d}-{uuid.uuid4().hex[:8]}.tmp"
        try:
            pq.write_table(table, tmp)
            stem = f"part-{first:07d}-{last:07d}"
            with open(tmp, "rb") as fh:
                digest = _seal(stem, fh.read())
                os.fsync(fh.fileno())
            final = self.rows_dir / f"{stem}-{digest}.parquet"
            os.replace(tmp, final)
        finally:
            tmp.unlink(missing_ok=True)  # a failed write (disk full) leaves nothing half-written
        return final

    def read(self) -> pa.Table:
        """Every row so far, one per variant, in variant order."""
        return read_rows(self.root)

    def finish(self) -> Path:
        path = self.root / "results.parquet"
        tmp = self.root / ".results.parquet.tmp"
        with writing(self.root):
            try:
                pq.write_table(self.read(), tmp)
                os.replace(tmp, path)
            finally:
                tmp.unlink(missing_ok=True)
        return path


def _seal(stem: str, data: bytes) -> str:
    """sha256 over the part's name (its variant range) and its bytes."""
    return hashlib.sha256(stem.encode() + b"\0" + data).hexdigest()


def part_is_sound(path: Path) -> bool:
    """The part's name parses and the sha256 in it matches its range and bytes."""
    m = PART.fullmatch(path.name)
    if m is None or int(m.group(1)) > int(m.group(2)):
        return False
    try:
        return _seal(path.name[:path.name.rindex("-")], path.read_bytes()) == m.group(3)
    except OSError:
        return False


def _parts(rows_dir: Path) -> list[Path]:
    return sorted(p for p in rows_dir.glob("part-*") if p.is_file()) if rows_dir.is_dir() else []


def _quarantine(root: Path) -> list[str]:
    """Move damaged parts out of rows/ (into OUT/damaged/, nothing deleted); their
    variants are then missing and run again."""
    moved = []
    for p in _parts(root / "rows"):
        if not part_is_sound(p):
            (root / DAMAGED).mkdir(exist_ok=True)
            os.replace(p, root / DAMAGED / p.name)
            moved.append(p.name)
    return moved


def read_rows(root: str | Path) -> pa.Table:
    """Every row of the sound parts, in variant order; a damaged part is refused by name."""
    import pyarrow.compute as pc
    import pyarrow.dataset as ds

    rows_dir = Path(root) / "rows"
    files = _parts(rows_dir)
    bad = [p.name for p in files if not part_is_sound(p)]
    if bad:
        raise StoreError(f"{rows_dir / bad[0]}: damaged (its checksum does not match; {len(bad)} damaged parts "
                         f"in all): --resume moves them aside and runs their variants again")
    if not files:
        return pa.table({"variant": pa.array([], pa.int64())})
    table = ds.dataset([str(f) for f in files], format="parquet").to_table()
    table = table.take(pc.sort_indices(table, sort_keys=[("variant", "ascending")]))
    # a variant is written once; should two files hold it (two drivers on one directory), keep one
    v = table.column("variant").to_numpy()
    if len(v) > 1 and (v[1:] == v[:-1]).any():
        keep = np.concatenate(([True], v[1:] != v[:-1]))
        table = table.filter(pa.array(keep))
    return table


def read_manifest(root: str | Path) -> dict:
    return json.loads((Path(root) / MANIFEST).read_text())


def read_design(root: str | Path) -> pa.Table:
    path = Path(root) / "design.parquet"
    try:
        return pq.read_table(path)
    except (OSError, pa.ArrowException) as exc:
        raise StoreError(f"{path}: corrupted or missing ({_first_line(exc)}): --resume with the sweep's spec "
                         f"writes it again") from None


def _first_line(exc: BaseException) -> str:
    return (str(exc).strip().splitlines() or [type(exc).__name__])[0]


def _mend_design(root: Path, spec: SweepSpec, design: Design) -> list[str]:
    """A resumed sweep's design.parquet against the design the spec draws (the same seed: the
    same table): a missing, unreadable or altered one (the report reads its unit-cube points
    for the sensitivity indices) is moved into OUT/damaged/ and written again. Returns
    ["design.parquet"] if it was, else []."""
    path = root / "design.parquet"
    want = _design_table(spec, design)
    try:
        if pq.read_table(path).equals(want):
            return []
    except (OSError, pa.ArrowException):
        pass
    if path.exists():
        (root / DAMAGED).mkdir(exist_ok=True)
        os.replace(path, root / DAMAGED / path.name)
    buf = pa.BufferOutputStream()
    pq.write_table(want, buf)
    _write_atomic(path, buf.getvalue().to_pybytes())
    return [path.name]


def _variants(parts: list[Path]) -> np.ndarray:
    if not parts:
        return np.zeros(0, np.int64)
    return np.concatenate([pq.read_table(f, columns=["variant"]).column("variant").to_numpy() for f in parts])


def _design_table(spec: SweepSpec, design: Design) -> pa.Table:
    cols: dict[str, Any] = {"variant": pa.array(np.arange(design.size), pa.int64())}
    for p, col in zip(spec.parameters, design.columns):
        cols[p.key] = pa.array(col, pa.string() if p.is_text else pa.float64())
    if design.unit is not None:
        for j, name in enumerate(design.names):
            cols[f"unit:{name}"] = pa.array(design.unit[:, j], pa.float64())
    return pa.table(cols)


def _write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


class DirectoryLock:
    """One sweep driver per output directory: OUT/.lock holds the driver's PID; a lock
    whose process is gone (a killed driver) is taken over."""

    def __init__(self, root: Path) -> None:
        self.path = Path(root) / ".lock"

    def __enter__(self) -> "DirectoryLock":
        with writing(self.path.parent):
            return self._take()

    def _take(self) -> "DirectoryLock":
        self.path.parent.mkdir(parents=True, exist_ok=True)
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                try:
                    pid = int(self.path.read_text().strip() or 0)
                except (OSError, ValueError):
                    pid = 0
                if pid and _alive(pid):
                    raise StoreError(f"{self.path.parent} is in use by another sweep (process {pid})") from None
                self.path.unlink(missing_ok=True)  # stale: its driver was killed
                continue
            with os.fdopen(fd, "w") as fh:
                fh.write(str(os.getpid()))
            return self
        raise StoreError(f"cannot lock {self.path.parent}")

    def __exit__(self, *exc: Iterable) -> None:
        self.path.unlink(missing_ok=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
