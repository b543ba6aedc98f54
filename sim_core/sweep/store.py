"""Where a sweep's results live: a directory with a Parquet dataset of rows.

    OUT/sweep.json            manifest: the spec (and its hash), design, inputs, outputs
    OUT/design.parquet        every variant's input values (and unit-cube point)
    OUT/rows/part-*.parquet   one file per finished chunk, written to a hidden temporary
                              name and renamed into place, so a file either holds a whole
                              chunk or does not exist: a killed sweep keeps every finished
                              row, and --resume runs only the variants not in rows/
    OUT/results.parquet       all rows in variant order, written when the sweep completes

A single Parquet file cannot be appended to safely (its footer is written at close), so
rows stream into a dataset of small files instead; pyarrow reads the directory as one
table (files starting with '.' are ignored).
"""
from __future__ import annotations

import json
import os
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

import pyarrow as pa
import pyarrow.parquet as pq

from .design import Design
from .spec import SweepSpec

MANIFEST = "sweep.json"
FORMAT = "ros-driveline-sweep/1"


class StoreError(Exception):
    """The output directory cannot take this sweep (message for the user)."""


def schema(spec: SweepSpec) -> pa.Schema:
    fields = [pa.field("variant", pa.int64())]
    fields += [pa.field(p.key, pa.string() if p.is_text else pa.float64()) for p in spec.parameters]
    fields += [pa.field(o, pa.float64()) for o in spec.outputs]
    fields += [pa.field("error", pa.string()), pa.field("wall_s", pa.float64()), pa.field("worker", pa.string())]
    return pa.schema(fields)


@dataclass
class SweepStore:
    root: Path
    spec: SweepSpec
    size: int

    @property
    def rows_dir(self) -> Path:
        return self.root / "rows"

    # -- opening ---------------------------------------------------------------------------
    @classmethod
    def open(cls, root: str | Path, spec: SweepSpec, design: Design, base_identity: dict, *,
             resume: bool) -> "SweepStore":
        """A new store, or with ``resume`` the existing one (which must be this sweep)."""
        root = Path(root)
        manifest = {"format": FORMAT, "name": spec.name, "spec_file": spec.source, "spec_sha256": spec.text_sha256,
                    "model": spec.model, "integrator": spec.integrator, "method": spec.design.method,
                    "design": vars(spec.design), "variants": design.size, "inputs": list(spec.input_names),
                    "input_kinds": {p.key: p.describe() for p in spec.parameters},
                    "outputs": list(spec.outputs), "base": base_identity}
        existing = root / MANIFEST
        if existing.exists():
            try:
                old = json.loads(existing.read_text())
            except (OSError, ValueError) as exc:
                raise StoreError(f"{existing}: unreadable sweep manifest ({exc})") from None
            if not resume:
                n = len(_done(root / "rows"))
                raise StoreError(f"{root} already holds sweep {old.get('name')!r} ({n} of {old.get('variants')} "
                                 f"rows): --resume continues it, or choose another --out")
            for key in ("spec_sha256", "base", "variants"):
                if old.get(key) != manifest[key]:
                    what = {"spec_sha256": "the spec file changed", "base": "the base parameter set changed",
                            "variants": "the design size changed"}[key]
                    raise StoreError(f"cannot resume {root}: {what} since the sweep started; run the new spec "
                                     f"into another --out")
        else:
            stray = sorted(p.name for p in root.iterdir() if not p.name.startswith(".")) if root.exists() else []
            if stray:
                raise StoreError(f"{root} is not empty and holds no sweep ({', '.join(stray[:3])} ...): choose another --out")
            root.mkdir(parents=True, exist_ok=True)
            _write_atomic(existing, json.dumps(manifest, indent=2, default=str).encode())
            pq.write_table(_design_table(spec, design), root / "design.parquet")
        (root / "rows").mkdir(exist_ok=True)
        for stale in (root / "rows").glob(".part-*.tmp"):  # a chunk being written when the driver died
            stale.unlink(missing_ok=True)
        return cls(root, spec, design.size)

    # -- rows --------------------------------------------------------------------------------
    def done(self) -> set[int]:
        return _done(self.rows_dir)

    def write_rows(self, rows: list[dict[str, Any]]) -> Path:
        """One finished chunk: a Parquet file that appears whole or not at all."""
        sch = schema(self.spec)
        table = pa.Table.from_pylist([{f.name: r.get(f.name) for f in sch} for r in rows], schema=sch)
        first, last = min(r["variant"] for r in rows), max(r["variant"] for r in rows)
        final = self.rows_dir / f"part-{first:07d}-{last:07d}-{uuid.uuid4().hex[:8]}.parquet"
        tmp = self.rows_dir / f".{final.name}.tmp"
        pq.write_table(table, tmp)
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, final)
        return final

    def read(self) -> pa.Table:
        """Every row so far, one per variant, in variant order."""
        return read_rows(self.root)

    def finish(self) -> Path:
        path = self.root / "results.parquet"
        tmp = self.root / ".results.parquet.tmp"
        pq.write_table(self.read(), tmp)
        os.replace(tmp, path)
        return path


def read_rows(root: str | Path) -> pa.Table:
    import pyarrow.compute as pc
    import pyarrow.dataset as ds

    rows_dir = Path(root) / "rows"
    files = sorted(str(p) for p in rows_dir.glob("part-*.parquet"))
    if not files:
        return pa.table({"variant": pa.array([], pa.int64())})
    table = ds.dataset(files, format="parquet").to_table()
    table = table.take(pc.sort_indices(table, sort_keys=[("variant", "ascending")]))
    # a variant is written once; should two files hold it (two drivers on one directory), keep one
    v = table.column("variant").to_numpy()
    if len(v) > 1 and (v[1:] == v[:-1]).any():
        import numpy as np

        keep = np.concatenate(([True], v[1:] != v[:-1]))
        table = table.filter(pa.array(keep))
    return table


def read_manifest(root: str | Path) -> dict:
    return json.loads((Path(root) / MANIFEST).read_text())


def read_design(root: str | Path) -> pa.Table:
    return pq.read_table(Path(root) / "design.parquet")


def _done(rows_dir: Path) -> set[int]:
    files = sorted(rows_dir.glob("part-*.parquet")) if rows_dir.is_dir() else []
    out: set[int] = set()
    for f in files:
        out.update(pq.read_table(f, columns=["variant"]).column("variant").to_pylist())
    return out


def _design_table(spec: SweepSpec, design: Design) -> pa.Table:
    cols: dict[str, Any] = {"variant": pa.array(range(design.size), pa.int64())}
    for p in spec.parameters:
        cols[p.key] = pa.array([v[p.key] for v in design.values], pa.string() if p.is_text else pa.float64())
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
