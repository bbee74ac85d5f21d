"""The sweep loop: pending runs -> engine -> Parquet chunks, with progress and a summary.

One loop for every engine: :func:`run_sweep` asks the engine for results in completion
order (:meth:`isci.sweep.engine.Engine.imap_unordered`) and hands each row to the
:class:`~isci.sweep.storage.ChunkWriter`. Rerunning one stored row goes through the
same worker entry point (:func:`rerun`).
"""

from __future__ import annotations

import contextlib
import functools
import json
import re
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from concurrent.futures.process import BrokenProcessPool

import pyarrow.compute as pc

from ..errors import InputError, IsciError, SolverError
from . import storage
from .engine import Engine, LocalProcessEngine
from .pipeline import execute_run
from .spec import SPEC_FILE, SweepSpec

__all__ = ["run_sweep", "rerun", "SweepSummary", "rows_equal", "WorkerLostError", "AllRunsFailedError"]


class WorkerLostError(IsciError):
    """A worker process died (killed, out of memory, crashed in native code).

    The rows stored so far are kept; running the same command again resumes the sweep.
    """

    exit_code = 1


@dataclass
class SweepSummary:
    """Outcome of one invocation of :func:`run_sweep` (``summary.json``)."""

    directory: str
    runs_total: int
    runs_stored_before: int
    runs_new: int
    status_counts: dict[str, int] = field(default_factory=dict)
    feasible_pct: dict[str, float] = field(default_factory=dict)
    wall_s: float = 0.0
    runs_per_s: float | None = None
    engine: dict[str, Any] = field(default_factory=dict)
    chunks_written: int = 0
    code: dict[str, Any] = field(default_factory=dict)
    error_reasons: list[list] = field(default_factory=list)  # [[example reason, runs]], most common first
    quarantined: list[str] = field(default_factory=list)  # corrupt chunks renamed by this invocation

    @property
    def all_failed(self) -> bool:
        """True when runs are stored and every one of them has ``status = "error"``."""
        return self.runs_total > 0 and self.status_counts.get("error", 0) == self.runs_total

    def to_dict(self) -> dict:
        return dict(self.__dict__)

    def text(self) -> str:
        counts = ", ".join(f"{k} {v}" for k, v in sorted(self.status_counts.items())) or "none"
        feas = ", ".join(f"{k} {v:.1f} %" for k, v in self.feasible_pct.items())
        rate = f"{self.runs_per_s:.2f} runs/s" if self.runs_per_s else "-"
        lines = [
            f"sweep {self.directory}: {self.runs_total} runs stored ({self.runs_stored_before} before, "
            f"{self.runs_new} new in {self.wall_s:.1f} s, {rate}, {self.engine.get('engine')} x{self.engine.get('workers')})",
            f"status: {counts}",
        ]
        if feas:
            lines.append(f"feasible layouts: {feas}")
        if self.error_reasons:
            why, n = self.error_reasons[0]
            lines.append(f"most common error ({n} of {self.status_counts.get('error', 0)} failed runs): {why}")
        return "\n".join(lines)


def code_version() -> dict[str, Any]:
    """Package version and, in a git checkout, ``git describe --always --dirty`` (taken when the sweep starts)."""
    import subprocess
    from importlib import metadata

    out: dict[str, Any] = {}
    try:
        out["isci_version"] = metadata.version("isci")
    except metadata.PackageNotFoundError:
        out["isci_version"] = None
    try:
        res = subprocess.run(["git", "describe", "--always", "--dirty", "--abbrev=12"], cwd=Path(__file__).parent,
                             capture_output=True, text=True, timeout=5)
        out["git_commit"] = res.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        out["git_commit"] = None
    return out


def _reason_key(reason: str) -> str:
    """Reasons that differ only in numbers (seeds, sizes) count as the same reason."""
    return re.sub(r"\d+(\.\d+)?(e[-+]?\d+)?", "#", reason)


def _all_status(directory: Path) -> tuple[dict[str, int], dict[str, float], list[list]]:
    """Status counts, feasible shares and the most common error reasons of the stored rows."""
    table = storage.read_rows(directory)
    if table.num_rows == 0:
        return {}, {}, []
    status = table.column("status").to_pylist()
    counts = Counter(status)
    feas: dict[str, float] = {}
    for c in table.column_names:  # share of all runs, failed runs counting as infeasible (as the report)
        if c.endswith("_feasible"):
            col = pc.fill_null(table.column(c), False)
            feas[c[: -len("_feasible")]] = 100.0 * float(pc.sum(pc.cast(col, "int64")).as_py() or 0) / table.num_rows
    reasons = table.column("reason").to_pylist() if "reason" in table.column_names else [None] * len(status)
    groups: dict[str, list] = {}
    for st, why in zip(status, reasons):
        if st == "error":
            why = why or "(no reason recorded)"
            groups.setdefault(_reason_key(why), [why, 0])[1] += 1
    top = sorted(groups.values(), key=lambda g: -g[1])[:3]
    return dict(counts), feas, [[why, n] for why, n in top]


class AllRunsFailedError(SolverError):
    """Every run of a sweep failed (``status = "error"``): exit status 4 with the most common
    reason. The rows are stored (``isci sweep-report`` and ``--rerun`` work on them)."""


def _cleanup_new_directory(d: Path, existed: bool, had_spec: bool, had_lock: bool) -> None:
    """After a sweep that failed before storing any row, remove what it created
    (``sweep.json``, ``.lock``, an empty ``chunks/``, the folder itself)."""
    if storage.chunk_files(d):
        return
    with contextlib.suppress(OSError):
        if not had_spec:
            (d / SPEC_FILE).unlink(missing_ok=True)
        if not had_lock:
            (d / storage.LOCK_FILE).unlink(missing_ok=True)
        if not existed:
            if (d / storage.CHUNK_DIR).is_dir():
                (d / storage.CHUNK_DIR).rmdir()  # only if empty
            d.rmdir()


def run_sweep(
    spec: SweepSpec,
    directory: str | Path,
    engine: Engine | None = None,
    *,
    chunk_rows: int = 50,
    flush_s: float = 10.0,
    progress: bool = True,
) -> SweepSummary:
    """Run every run of ``spec`` not yet stored in ``directory``.

    Parameters
    ----------
    spec : SweepSpec
    directory : path
        Sweep directory (created; or resumed when it holds the same sweep).
    engine : Engine, optional
        Default: :class:`LocalProcessEngine` with one worker per CPU.
    chunk_rows, flush_s : int, float
        Chunking of the Parquet output (see :class:`~isci.sweep.storage.ChunkWriter`).
    progress : bool
        Show a tqdm progress bar (rate and ETA) on stderr.

    Returns
    -------
    SweepSummary
        Also written to ``DIR/summary.json``.

    The engine is started (workers spawned, scheduler connected) before anything is written,
    so an unreachable scheduler leaves no ``sweep.json`` or ``.lock`` behind; a sweep that
    fails before storing its first row removes the files it created. Corrupt chunks are
    quarantined (:func:`~isci.sweep.storage.quarantine_corrupt_chunks`) and their runs
    computed again. Raises :class:`AllRunsFailedError` (exit 4) when every stored run failed.
    """
    d = Path(directory)
    if d.exists() and not d.is_dir():
        raise InputError("--out", str(d), "exists and is not a directory")
    existed, had_lock = d.is_dir(), (d / storage.LOCK_FILE).exists()
    code = code_version()  # the code the workers will import
    engine = engine or LocalProcessEngine()
    writer = storage.ChunkWriter(d, chunk_rows=chunk_rows, flush_s=flush_s)
    with engine, storage.locked(d):
        # only the holder of the lock may remove what this invocation created (never another sweep's files)
        had_spec = (d / SPEC_FILE).is_file()
        try:
            storage.prepare_directory(d, spec)
            quarantined = storage.quarantine_corrupt_chunks(d)
            done = storage.stored_run_ids(d)
            todo = [i for i in range(spec.n_runs) if i not in done]
            t0 = time.perf_counter()
            new = 0
            if todo:
                fn = functools.partial(execute_run, json.dumps(spec.to_json_dict()))
                from tqdm import tqdm

                with tqdm(total=spec.n_runs, initial=len(done), unit="run", disable=not progress,
                          file=sys.stderr, dynamic_ncols=True, smoothing=0.1) as bar:
                    try:
                        for row in engine.imap_unordered(fn, todo):
                            writer.add(row)
                            new += 1
                            bar.update(1)
                    except BrokenProcessPool as err:
                        raise WorkerLostError(
                            f"a worker process died ({err}); {len(done) + new} runs are stored in {d}, "
                            "run the same command again to resume") from None
                    finally:
                        writer.flush()  # keep what finished, also on Ctrl-C / SIGTERM
            wall = time.perf_counter() - t0
            counts, feas, reasons = _all_status(d)
            summary = SweepSummary(
                directory=str(d),
                runs_total=sum(counts.values()),
                runs_stored_before=len(done),
                runs_new=new,
                status_counts=counts,
                feasible_pct=feas,
                wall_s=wall,
                runs_per_s=(new / wall) if new and wall > 0 else None,
                engine=engine.describe(),
                chunks_written=writer.chunks_written,
                code=code,
                error_reasons=reasons,
                quarantined=[str(q) for _, q, _ in quarantined],
            )
            storage.write_json_atomic(d / "summary.json", summary.to_dict())
        except BaseException:
            _cleanup_new_directory(d, existed, had_spec, had_lock)
            raise
    return summary


def _same(a: Any, b: Any) -> bool:
    """Exact equality; ints and floats compare by value (Parquet may widen int to float)."""
    if a is None or b is None:
        return a is None and b is None
    if isinstance(a, bool) or isinstance(b, bool):
        return type(a) is type(b) and a == b
    return a == b


def rows_equal(stored: dict, fresh: dict) -> dict[str, tuple[Any, Any]]:
    """Columns (timing excluded) whose values differ between two rows: ``{col: (a, b)}``.

    A column absent from one row counts as null there. Comparison is exact (no tolerance).
    """
    keys = [k for k in dict.fromkeys([*stored, *fresh]) if not k.startswith(storage.TIMING_PREFIX)]
    diff = {}
    for k in keys:
        a, b = stored.get(k), fresh.get(k)
        if not _same(a, b):
            diff[k] = (a, b)
    return diff


def rerun(directory: str | Path, run_id: int, engine: Engine | None = None) -> tuple[dict, dict, dict]:
    """Recompute one stored row and compare it with the stored one.

    The run is computed in a fresh single-threaded worker process (the same entry point and
    environment as the sweep's workers). Returns ``(stored_row, fresh_row, differences)``.
    """
    d = Path(directory)
    spec = SweepSpec.load(d)
    spec.task(run_id)  # InputError for an id outside the sweep
    table = storage.read_rows(d)
    mask = pc.equal(table.column("run_id"), run_id) if table.num_rows else None
    hits = table.filter(mask).to_pylist() if mask is not None else []
    if not hits:
        raise InputError("RUN_ID", run_id, f"not stored in {d} (the sweep has not computed it yet)")
    fn = functools.partial(execute_run, json.dumps(spec.to_json_dict()))
    with engine or LocalProcessEngine(workers=1) as eng:
        fresh = next(iter(eng.imap_unordered(fn, [run_id])))
    return hits[0], fresh, rows_equal(hits[0], fresh)
