"""Engines: identical rows with 1 and 2 workers, process pool and local Dask cluster.

Uses the real pipeline on a coarse variant of the paper scenario (communication grid 0.25 m,
floor elements 0.5 m, body patches 0.2 m, trajectory step 1 s) so that 20 layouts take
about a second per engine; engine start-up dominates.
"""

from __future__ import annotations

import os

import pytest

from isci.errors import InputError
from isci.sweep import DaskEngine, LocalProcessEngine, SweepSpec, comparable, make_engine, read_rows, run_sweep
from isci.sweep.engine import SINGLE_THREAD_ENV, worker_environment

COARSE = ["receiver.grid_spacing_m=0.25", "sensing.floor_element_m=0.5", "user.patch_m=0.2", "trajectory.dt_s=1.0"]


@pytest.fixture(scope="module")
def coarse_spec():
    return SweepSpec.build(None, 20, seed=5, params=COARSE)


@pytest.fixture(scope="module")
def reference(tmp_path_factory, coarse_spec):
    d = tmp_path_factory.mktemp("one_worker")
    run_sweep(coarse_spec, d, LocalProcessEngine(workers=1), chunk_rows=3, progress=False)
    return comparable(read_rows(d))


def test_reference_is_a_full_real_sweep(reference):
    assert reference.num_rows == 20
    assert reference.column("run_id").to_pylist() == list(range(20))
    statuses = set(reference.column("status").to_pylist())
    assert statuses <= {"ok", "infeasible", "error"} and "ok" in statuses
    # the comparison below is not vacuous: layouts differ from row to row
    assert len(set(reference.column("leds_seed").to_pylist())) == 20
    assert "baseline_receiving_snr_db_var_db2" in reference.column_names


@pytest.mark.parametrize("make", [lambda: LocalProcessEngine(workers=2), lambda: DaskEngine(workers=2)],
                         ids=["process-2", "dask-local-2"])
def test_rows_identical_across_engines_and_worker_counts(tmp_path, coarse_spec, reference, make):
    before = {k: os.environ.get(k) for k in SINGLE_THREAD_ENV}
    eng = make()
    eng.start()
    # workers run single-threaded BLAS (set before they import NumPy)
    envs = list(eng.imap_unordered(_env_of_worker, range(4)))
    assert envs == [SINGLE_THREAD_ENV] * 4
    run_sweep(coarse_spec, tmp_path, eng, chunk_rows=2, progress=False)  # closes the engine
    assert {k: os.environ.get(k) for k in SINGLE_THREAD_ENV} == before  # parent restored
    table = comparable(read_rows(tmp_path))
    assert table.column_names == reference.column_names
    assert table.equals(reference)


def test_another_sweep_seed_gives_other_rows(tmp_path, reference):
    spec = SweepSpec.build(None, 2, seed=6, params=COARSE)
    run_sweep(spec, tmp_path, LocalProcessEngine(workers=1), progress=False)
    other = comparable(read_rows(tmp_path))
    assert other.column("leds_seed").to_pylist() != reference.column("leds_seed").to_pylist()[:2]


def _env_of_worker(_: int) -> dict:
    return worker_environment()


def test_imap_unordered_returns_each_result_once():
    with LocalProcessEngine(workers=2) as eng:
        out = list(eng.imap_unordered(abs, range(-30, 0), window=3))
        again = list(eng.imap_unordered(abs, [], window=3))
    assert sorted(out) == list(range(1, 31)) and again == []


def test_make_engine_choices():
    assert isinstance(make_engine(), LocalProcessEngine)
    assert isinstance(make_engine("dask", 2), DaskEngine)
    assert isinstance(make_engine(None, None, "tcp://127.0.0.1:1"), DaskEngine)
    with pytest.raises(InputError):
        make_engine("process", None, "tcp://127.0.0.1:1")
    with pytest.raises(InputError):
        make_engine("spark")
    with pytest.raises(InputError):
        LocalProcessEngine(workers=0)


def test_dask_engine_with_a_scheduler_address(tmp_path):
    """The --scheduler path: connect to a running scheduler (here a local one) by address."""
    from distributed import LocalCluster

    spec = SweepSpec.build(None, 6, seed=2, params=["leds.wall_margin_m=0.25"], pipeline="stand-in")
    run_sweep(spec, tmp_path / "p", LocalProcessEngine(workers=1), progress=False)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        eng = make_engine(None, None, cluster.scheduler_address)
        run_sweep(spec, tmp_path / "d", eng, progress=False)
    assert comparable(read_rows(tmp_path / "d")).equals(comparable(read_rows(tmp_path / "p")))


def test_unreachable_scheduler_is_an_io_error():
    # issue 9: an address that parses but does not answer is an I/O failure (exit 5), not bad input
    from isci.errors import IsciIOError

    with pytest.raises(IsciIOError, match="cannot connect") as err:
        DaskEngine(scheduler="tcp://127.0.0.1:9", connect_timeout_s=1.0).start()
    assert err.value.exit_code == 5


def test_dead_worker_keeps_stored_rows_and_resumes(tmp_path, monkeypatch):
    from isci.sweep.runner import WorkerLostError
    from isci.sweep.seeds import run_seeds
    from isci.sweep.storage import stored_run_ids

    spec = SweepSpec.build(None, 6, seed=4, params=["leds.wall_margin_m=0.25"], pipeline="stand-in")
    monkeypatch.setenv("ISCI_SWEEP_STANDIN_EXIT", str(run_seeds(4, 3)["leds_seed"]))
    with pytest.raises(WorkerLostError, match="run the same command again"):
        # one worker runs the ids in order: 0, 1, 2 are stored before run 3 kills it
        run_sweep(spec, tmp_path, LocalProcessEngine(workers=1), chunk_rows=1, progress=False)
    assert stored_run_ids(tmp_path) == {0, 1, 2}
    monkeypatch.delenv("ISCI_SWEEP_STANDIN_EXIT")
    summary = run_sweep(spec, tmp_path, LocalProcessEngine(workers=1), progress=False)
    assert (summary.runs_stored_before, summary.runs_new, summary.runs_total) == (3, 3, 6)
    assert read_rows(tmp_path).column("run_id").to_pylist() == list(range(6))
