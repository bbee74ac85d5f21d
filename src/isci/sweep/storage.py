"""Parquet storage of a sweep: chunks written as runs complete, resumable, atomic.

Layout of a sweep directory::

    DIR/sweep.json                     the spec (isci.sweep.spec.SweepSpec), written first
    DIR/chunks/chunk-<first run_id>-<uuid>.parquet
    DIR/summary.json                   counts and throughput of the last invocation
    DIR/.lock                          held (flock) while a sweep writes to DIR

Each chunk is written to ``chunks/.tmp-<name>.<random>``, flushed, ``fsync``-ed and renamed
to its final name (``os.replace`` is atomic on POSIX; :func:`isci.io.atomic_write`), then
the directory is ``fsync``-ed. A kill at any moment therefore leaves either a complete chunk
or a temporary file, which is never read and is removed on the next start. A chunk damaged
afterwards (a truncated copy, a bad disk) is renamed to ``<name>.corrupt`` by the next
``isci sweep`` (one warning line) and its runs are computed again; readers skip it. The set of stored runs is the union of the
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

from ..errors import InputError, IsciIOError
from ..io import TMP_PREFIX, atomic_write, warn, write_json
from .spec import SPEC_FILE, SweepSpec

__all__ = [
    "ChunkWriter",
    "write_chunk",
    "read_rows",
    "stored_run_ids",
    "chunk_files",
    "prepare_directory",
    "locked",
    "quarantine_corrupt_chunks",
    "CORRUPT_SUFFIX",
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
    """Write ``rows`` as one Parquet chunk atomically (:func:`isci.io.atomic_write`); return its path."""
    if not rows:
        raise ValueError("no rows")
    cdir = Path(directory) / CHUNK_DIR
    table = rows_to_table(rows)
    tag = uuid.uuid4().hex
    first = min(int(r["run_id"]) for r in rows)
    final = cdir / f"chunk-{first:09d}-{tag}.parquet"
    with atomic_write(final, "wb") as f:
        pq.write_table(table, f, compression="zstd")
    return final


def chunk_files(directory: str | Path) -> list[Path]:
    """Complete chunks of a sweep directory, sorted by name."""
    cdir = Path(directory) / CHUNK_DIR
    if not cdir.is_dir():
        return []
    return sorted(cdir.glob("chunk-*.parquet"))


def _remove_temporaries(directory: Path) -> int:
    n = 0
    for p in list((directory / CHUNK_DIR).glob(f"{TMP_PREFIX}*")) + list(directory.glob(f"{TMP_PREFIX}*")):
        p.unlink(missing_ok=True)
        n += 1
    return n


#: Suffix given to a chunk that cannot be read (it stays in ``chunks/`` for inspection but is
#: no longer a ``chunk-*.parquet``, so its runs count as not stored and are recomputed).
CORRUPT_SUFFIX = ".corrupt"

_warned: set[str] = set()


def _chunk_problem(path: Path, columns: list[str] | None = None) -> tuple[pa.Table | None, str | None]:
    """Read a chunk; ``(table, None)``, or ``(None, one-line reason)`` if it is not a readable
    Parquet file holding a non-null integer ``run_id`` column."""
    try:
        table = pq.read_table(path, columns=columns)
    except OSError as err:
        if err.errno is not None:  # the system refused (EACCES, EIO): an I/O failure, not a bad file
            raise IsciIOError.from_os_error(err, path, "cannot read") from None
        return None, f"{type(err).__name__}: {' '.join(str(err).split())}"[:300]
    except (pa.ArrowException, ValueError) as err:
        return None, f"{type(err).__name__}: {' '.join(str(err).split())}"[:300]
    if "run_id" not in table.column_names:
        return None, "no run_id column"
    col = table.column("run_id")
    if not pa.types.is_integer(col.type) or col.null_count:
        return None, "run_id column is not a non-null integer column"
    return table, None


def _read_chunk(path: Path, columns: list[str] | None = None) -> pa.Table | None:
    """A chunk's table, or None (with one warning line per chunk) when it is corrupt; readers
    (``sweep-report``, ``--rerun``) skip such a chunk, the next ``isci sweep`` quarantines it."""
    table, problem = _chunk_problem(path, columns)
    if problem is not None and str(path) not in _warned:
        _warned.add(str(path))
        warn(f"skipping corrupt chunk {path} ({problem}); run the sweep command again to quarantine it "
             "and recompute its runs")
    return table


def quarantine_corrupt_chunks(directory: str | Path) -> list[tuple[Path, Path, str]]:
    """Rename every unreadable chunk to ``<name>.corrupt`` and say so (one line each).

    Each chunk is read in full (a truncated file, a damaged page, a missing ``run_id``). Called
    by the sweep under its lock before it decides which runs to compute, so the runs of a
    quarantined chunk are computed again. Returns ``[(chunk, new path, reason)]``.
    """
    out = []
    for p in chunk_files(directory):
        _, problem = _chunk_problem(p)
        if problem is None:
            continue
        q = p.with_name(p.name + CORRUPT_SUFFIX)
        try:
            os.replace(p, q)
        except OSError as err:
            raise IsciIOError.from_os_error(err, p, "cannot quarantine corrupt chunk") from None
        _warned.add(str(p))
        warn(f"corrupt chunk {p} ({problem}) moved to {q.name}; its runs will be recomputed")
        out.append((p, q, problem))
    if out:
        _fsync_dir(Path(directory) / CHUNK_DIR)
    return out


def stored_run_ids(directory: str | Path) -> set[int]:
    """``run_id`` of every stored run (reads only that column of each readable chunk)."""
    ids: set[int] = set()
    for p in chunk_files(directory):
        t = _read_chunk(p, columns=["run_id"])
        if t is not None:
            ids.update(int(i) for i in t.column("run_id").to_pylist())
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
    tables = [t for t in (_read_chunk(p) for p in files) if t is not None]
    if not tables:
        return pa.table({"run_id": pa.array([], pa.int64())})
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
