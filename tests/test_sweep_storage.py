"""Parquet chunk storage: atomic writes, union of columns, resume checks, locking."""

from __future__ import annotations

import json

import pyarrow.parquet as pq
import pytest

from isci.errors import InputError
from isci.sweep import storage
from isci.sweep.spec import SweepSpec


def _spec(layouts=4, **kw):
    return SweepSpec.build(None, layouts, pipeline="stand-in", **kw)


def test_chunks_are_complete_files_and_temporaries_are_ignored(tmp_path):
    storage.prepare_directory(tmp_path, _spec())
    p = storage.write_chunk(tmp_path, [{"run_id": 1, "status": "ok", "x_m": 1.5}, {"run_id": 0, "status": "ok", "x_m": 2.5}])
    assert p.name.startswith("chunk-000000000-") and pq.read_table(p).num_rows == 2
    # a write killed half-way leaves only a temporary file: never read, removed on restart
    (tmp_path / "chunks" / ".tmp-deadbeef").write_bytes(b"PAR1 half a chunk")
    assert storage.stored_run_ids(tmp_path) == {0, 1}
    t = storage.read_rows(tmp_path)
    assert t.column("run_id").to_pylist() == [0, 1] and t.column("x_m").to_pylist() == [2.5, 1.5]
    storage.prepare_directory(tmp_path, _spec())
    assert not list((tmp_path / "chunks").glob(".tmp-*"))


def test_rows_with_different_columns_get_nulls(tmp_path):
    storage.write_chunk(tmp_path, [{"run_id": 0, "status": "error", "reason": "boom"}])
    storage.write_chunk(tmp_path, [{"run_id": 1, "status": "ok", "reason": "", "a_w": 3.0, "ok": True},
                                   {"run_id": 2, "status": "ok", "reason": "", "b_lx": 7}])
    t = storage.read_rows(tmp_path)
    assert t.column_names[:3] == ["run_id", "status", "reason"]  # identification columns first
    assert t.column("a_w").to_pylist() == [None, 3.0, None]
    assert t.column("b_lx").to_pylist() == [None, None, 7]
    assert t.column("ok").to_pylist() == [None, True, None]


def test_duplicate_run_ids_are_detected(tmp_path):
    storage.write_chunk(tmp_path, [{"run_id": 0, "status": "ok"}])
    storage.write_chunk(tmp_path, [{"run_id": 0, "status": "ok"}])
    with pytest.raises(InputError, match="duplicate"):
        storage.read_rows(tmp_path)


def test_comparable_drops_timing_columns(tmp_path):
    storage.write_chunk(tmp_path, [{"run_id": 0, "status": "ok", "time_total_s": 0.3, "x_m": 1.0}])
    assert storage.comparable(storage.read_rows(tmp_path)).column_names == ["run_id", "status", "x_m"]


def test_prepare_directory_checks_the_sweep(tmp_path):
    storage.prepare_directory(tmp_path, _spec(4, seed=1))
    stored = json.loads((tmp_path / "sweep.json").read_text())
    assert stored["layouts"] == 4 and stored["seed"] == 1 and stored["n_runs"] == 4
    storage.prepare_directory(tmp_path, _spec(4, seed=1))  # same command: fine
    storage.prepare_directory(tmp_path, _spec(6, seed=1))  # more layouts: fine, grows
    assert json.loads((tmp_path / "sweep.json").read_text())["layouts"] == 6
    with pytest.raises(InputError, match="grow"):
        storage.prepare_directory(tmp_path, _spec(3, seed=1))
    with pytest.raises(InputError, match="different sweep"):
        storage.prepare_directory(tmp_path, _spec(6, seed=2))
    with pytest.raises(InputError, match="different sweep"):
        storage.prepare_directory(tmp_path, _spec(6, seed=1, params=["leds.count=6,8"]))


def test_chunks_without_spec_are_refused(tmp_path):
    storage.write_chunk(tmp_path, [{"run_id": 0, "status": "ok"}])
    with pytest.raises(InputError, match="no sweep.json"):
        storage.prepare_directory(tmp_path, _spec())


def test_out_is_a_file(tmp_path):
    f = tmp_path / "f"
    f.write_text("x")
    with pytest.raises(InputError):
        storage.prepare_directory(f, _spec())


def test_lock_is_exclusive_and_released(tmp_path):
    with storage.locked(tmp_path):
        with pytest.raises(InputError, match="another sweep"):
            with storage.locked(tmp_path):
                pass
    with storage.locked(tmp_path):  # released on exit
        pass


def test_chunk_writer_flushes_every_chunk_rows(tmp_path):
    w = storage.ChunkWriter(tmp_path, chunk_rows=2, flush_s=1e9)
    for i in range(5):
        w.add({"run_id": i, "status": "ok"})
    assert len(storage.chunk_files(tmp_path)) == 2  # 4 rows written, 1 buffered
    w.flush()
    assert len(storage.chunk_files(tmp_path)) == 3 and storage.stored_run_ids(tmp_path) == set(range(5))
    with pytest.raises(InputError):
        storage.ChunkWriter(tmp_path, chunk_rows=0)
