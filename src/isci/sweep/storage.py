"""Parquet storage of a sweep: chunks written as runs complete, resumable, atomic.

Layout of a sweep directory::

    DIR/sweep.json                     the spec (isci.sweep.spec.SweepSpec), written first
    DIR/chunks/chunk-<first run_id>-<uuid>.parquet
    DIR/summary.json                   counts and throughput of the last invocation
    DIR/.lock                          held (flock) while a sweep writes to DIR

Each chunk is written to ``chunks/.tmp-<uuid>``, flushed, ``fsync``-ed and renamed to its
final name (``os.replace`` is atomic on POSIX), then the directory is ``fsync``-ed. A kill
at any moment therefore leaves either a complete chunk or a temporary file, which is never
read and is removed on the next start. The set of stored runs is the union of the
``run_id`` columns of the complete chunks; a restart computes only the others, so no run
is lost and none is stored twice. Only the process holding ``DIR/.lock`` writes chunks.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import time
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from ..errors import InputError
from ..io import write_json
from .spec import SPEC_FILE, SweepSpec

__all__ = [
    "ChunkWriter",
    "write_chunk",
    "read_rows",
    "stored_run_ids",
    "chunk_files",
    "prepare_directory",
    "locked",
    "write_json_atomic",
    "ID_COLUMNS",
    "TIMING_PREFIX",
    "comparable",
]

CHUNK_DIR = "chunks"
LOCK_FILE = ".lock"

#: Identification columns, first in every table.
ID_COLUMNS = ("run_id", "combo_index", "layout_index", "leds_seed", "run_seed", "status", "reason")

#: Columns starting with this prefix hold wall-clock times (seconds); they are the only
#: columns that differ between two computations of the same run.
TIMING_PREFIX = "time_"


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_json_atomic(path: Path, data: Any) -> None:
    """Write JSON to ``path`` atomically (:func:`isci.io.write_json`: temp file, fsync, rename,
    folder fsync; non-finite numbers as null)."""
    write_json(path, data)


def rows_to_table(rows: list[dict]) -> pa.Table:
    """Arrow table of row dicts; the columns are the union of the rows' keys (missing: null)."""
    keys: dict[str, None] = {}
    for r in rows:
        for k in r:
            keys.setdefault(k, None)
    return pa.table({k: pa.array([r.get(k) for r in rows]) for k in keys})


def write_chunk(directory: str | Path, rows: list[dict]) -> Path:
    """Write ``rows`` as one Parquet chunk atomically; return its path."""
    if not rows:
        raise ValueError("no rows")
    cdir = Path(directory) / CHUNK_DIR
    cdir.mkdir(parents=True, exist_ok=True)
    table = rows_to_table(rows)
    tag = uuid.uuid4().hex
    first = min(int(r["run_id"]) for r in rows)
    tmp = cdir / f".tmp-{tag}"
    final = cdir / f"chunk-{first:09d}-{tag}.parquet"
    with open(tmp, "wb") as f:
        pq.write_table(table, f, compression="zstd")
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, final)
    _fsync_dir(cdir)
    return final


def chunk_files(directory: str | Path) -> list[Path]:
    """Complete chunks of a sweep directory, sorted by name."""
    cdir = Path(directory) / CHUNK_DIR
    if not cdir.is_dir():
        return []
    return sorted(cdir.glob("chunk-*.parquet"))


def _remove_temporaries(directory: Path) -> int:
    n = 0
    for p in list((directory / CHUNK_DIR).glob(".tmp-*")) + list(directory.glob(".tmp-*")):
        p.unlink(missing_ok=True)
        n += 1
    return n


def stored_run_ids(directory: str | Path) -> set[int]:
    """``run_id`` of every stored run (reads only that column of each chunk)."""
    ids: set[int] = set()
    for p in chunk_files(directory):
        col = pq.read_table(p, columns=["run_id"]).column("run_id").to_pylist()
        ids.update(int(i) for i in col)
    return ids


def _order_columns(table: pa.Table, param_names: list[str] | None = None) -> pa.Table:
    names = table.column_names
    first = [c for c in ID_COLUMNS if c in names]
    params = [c for c in names if c.startswith("param.")]
    if param_names:
        params = [f"param.{n}" for n in param_names if f"param.{n}" in names] + [
            c for c in params if c[len("param."):] not in param_names
        ]
    rest = sorted(c for c in names if c not in first and c not in params)
    return table.select(first + params + rest)


def read_rows(directory: str | Path, *, check_unique: bool = True) -> pa.Table:
    """All stored rows of a sweep as one Arrow table, sorted by ``run_id``.

    Columns: :data:`ID_COLUMNS`, then ``param.<dotted name>`` in grid order, then the
    metric and timing columns in alphabetical order. Chunks whose rows lack a column
    (e.g. failed runs) get nulls there.
    """
    d = Path(directory)
    files = chunk_files(d)
    if not files:
        return pa.table({"run_id": pa.array([], pa.int64())})
    tables = [pq.read_table(p) for p in files]
    table = pa.concat_tables(tables, promote_options="permissive")
    table = table.sort_by("run_id")
    if check_unique:
        ids = table.column("run_id").to_pylist()
        if len(set(ids)) != len(ids):
            raise InputError("DIR", str(directory), "duplicate run_id in stored chunks (corrupt sweep)")
    names = None
    if (d / SPEC_FILE).is_file():
        with contextlib.suppress(Exception):
            names = SweepSpec.load(d).param_names
    return _order_columns(table, names)


def comparable(table: pa.Table) -> pa.Table:
    """The table without timing columns: what must be identical between two computations."""
    return table.select([c for c in table.column_names if not c.startswith(TIMING_PREFIX)])


@contextlib.contextmanager
def locked(directory: str | Path) -> Iterator[None]:
    """Hold an exclusive lock on ``DIR/.lock`` (``InputError`` if another sweep holds it).

    The kernel releases the lock when the process dies, so a killed sweep never blocks
    its restart.
    """
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    fd = os.open(d / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise InputError("--out", str(d), "another sweep is writing to this directory") from None
        yield
    finally:
        os.close(fd)


def prepare_directory(directory: str | Path, spec: SweepSpec) -> SweepSpec:
    """Create or check ``DIR/sweep.json``; remove leftovers of killed writes.

    A new directory gets ``spec``. An existing one must hold the same sweep (same scenario,
    seed, grid and pipeline); ``--layouts`` may grow (new runs get new ids, old ids keep
    their meaning) but not shrink. Returns the spec to run.
    """
    d = Path(directory)
    if d.exists() and not d.is_dir():
        raise InputError("--out", str(d), "exists and is not a directory")
    d.mkdir(parents=True, exist_ok=True)
    f = d / SPEC_FILE
    if f.is_file():
        old = SweepSpec.load(d)
        if not old.same_sweep(spec):
            raise InputError("--out", str(d), "holds a different sweep (scenario, seed, --param or pipeline differ); use a new --out")
        if spec.layouts < old.layouts:
            raise InputError("--layouts", spec.layouts, f"this directory holds {old.layouts} layouts; --layouts may grow, not shrink")
    elif chunk_files(d):
        raise InputError("--out", str(d), f"holds chunks but no {SPEC_FILE}")
    write_json_atomic(f, spec.to_json_dict())
    _remove_temporaries(d)
    return spec


class ChunkWriter:
    """Buffer rows and write a chunk every ``chunk_rows`` rows or ``flush_s`` seconds.

    Parameters
    ----------
    directory : path
        Sweep directory.
    chunk_rows : int
        Rows per chunk (>= 1). Small chunks lose less work on a kill; large chunks read faster.
    flush_s : float
        Also write when the oldest buffered row is this old (bounds the work lost on a kill).
    """

    def __init__(self, directory: str | Path, chunk_rows: int = 50, flush_s: float = 10.0):
        if chunk_rows < 1:
            raise InputError("--chunk-rows", chunk_rows, "must be >= 1")
        self.directory = Path(directory)
        self.chunk_rows = int(chunk_rows)
        self.flush_s = float(flush_s)
        self._rows: list[dict] = []
        self._since = time.monotonic()
        self.chunks_written = 0

    def add(self, row: dict) -> None:
        if not self._rows:
            self._since = time.monotonic()
        self._rows.append(row)
        if len(self._rows) >= self.chunk_rows or time.monotonic() - self._since >= self.flush_s:
            self.flush()

    def flush(self) -> None:
        if self._rows:
            write_chunk(self.directory, self._rows)
            self._rows = []
            self.chunks_written += 1
