"""``isci sweep`` / ``isci sweep-report`` end to end: kill and resume, rerun, bad arguments.

The kill test stops the sweep part-way without relying on timing: the stand-in pipeline's
gate (``ISCI_SWEEP_STANDIN_GATE``) holds every run except the first K layouts until a file
exists, so exactly K rows can be stored before the SIGKILL, whatever the machine's speed.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest

from isci.cli import main
from isci.sweep import LocalProcessEngine, SweepSpec, comparable, read_rows, run_sweep
from isci.sweep.seeds import run_seeds
from isci.sweep.storage import chunk_files, stored_run_ids

N = 20
K = 6
MARGIN = "leds.wall_margin_m=0.25"  # random LEDs (and their PDs at +0.1 m) stay inside the room
CMD = ["sweep", "--layouts", str(N), "--seed", "3", "--pipeline", "stand-in", "--workers", "2",
       "--param", MARGIN, "--chunk-rows", "1", "--no-progress"]


def _isci(args: list[str], env: dict | None = None, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "isci.cli", *args], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)


def _uninterrupted(tmp_path: Path) -> object:
    d = tmp_path / "uninterrupted"
    run_sweep(SweepSpec.build(None, N, seed=3, params=[MARGIN], pipeline="stand-in"), d, LocalProcessEngine(workers=2), progress=False)
    return comparable(read_rows(d))


def test_sigkill_part_way_then_resume(tmp_path):
    out = tmp_path / "killed"
    gate = tmp_path / "gate"
    env = dict(os.environ)
    env["ISCI_SWEEP_STANDIN_GATE"] = str(gate)
    env["ISCI_SWEEP_STANDIN_FREE"] = ",".join(str(run_seeds(3, k)["leds_seed"]) for k in range(K))
    proc = _isci([*CMD, "--out", str(out)], env=env, start_new_session=True)
    try:
        deadline = time.monotonic() + 120  # guard against a hang only; the test does not time anything
        while len(chunk_files(out)) < K:
            assert proc.poll() is None, proc.stderr.read()
            assert time.monotonic() < deadline, "sweep did not store its first runs"
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its workers, at once
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert stored_run_ids(out) == set(range(K))  # part-way: the gated runs never finished
    # a chunk write killed half-way leaves a temporary file: it must never be read back
    (out / "chunks" / ".tmp-killed-mid-write").write_bytes(b"PAR1\x00\x00 truncated")

    env["ISCI_SWEEP_STANDIN_FREE"] = ""
    gate.write_text("open")
    again = _isci([*CMD, "--out", str(out)], env=env)
    stdout, stderr = again.communicate(timeout=300)
    assert again.returncode == 0, stderr
    assert f"{N} runs stored ({K} before, {N - K} new" in stdout

    table = read_rows(out)
    ids = table.column("run_id").to_pylist()
    assert sorted(ids) == list(range(N)) and len(set(ids)) == N  # exactly N rows, each once
    assert comparable(table).equals(_uninterrupted(tmp_path))
    assert not list((out / "chunks").glob(".tmp-*"))

    # the same command once more: nothing to do, nothing duplicated
    assert main([*CMD, "--out", str(out)]) == 0
    assert read_rows(out).num_rows == N


@pytest.fixture(scope="module")
def small_sweep(tmp_path_factory):
    d = tmp_path_factory.mktemp("small")
    assert main(["sweep", "--layouts", "6", "--seed", "1", "--pipeline", "stand-in", "--workers", "1",
                 "--param", "sensing.floor_element_m=0.2,0.1", "--chunk-rows", "4", "--no-progress",
                 "--out", str(d)]) == 0
    return d


def test_rerun_reproduces_stored_rows(small_sweep, capsys):
    table = read_rows(small_sweep)
    assert table.num_rows == 12
    capsys.readouterr()
    assert main(["sweep", "--rerun", str(small_sweep), "7"]) == 0
    out = json.loads(capsys.readouterr().out)
    stored = table.filter(pc.equal(table.column("run_id"), 7)).to_pylist()[0]
    assert out["identical"] is True and out["differences"] == {}
    for k, v in stored.items():
        if not k.startswith("time_") and k in out["row"]:
            assert out["row"][k] == v


def test_rerun_detects_a_tampered_row(tmp_path, capsys):
    d = tmp_path / "s"
    assert main(["sweep", "--layouts", "2", "--pipeline", "stand-in", "--workers", "1", "--no-progress",
                 "--out", str(d)]) == 0
    (chunk,) = chunk_files(d)
    t = pq.read_table(chunk)
    col = t.schema.get_field_index("run_seed")
    t = t.set_column(col, "run_seed", pc.add(t.column("run_seed"), 1))
    pq.write_table(t, chunk)
    capsys.readouterr()
    assert main(["sweep", "--rerun", str(d), "0"]) == 1
    assert "run_seed" in json.loads(capsys.readouterr().out)["differences"]


def test_report(small_sweep, tmp_path, capsys):
    out = tmp_path / "rep"
    assert main(["sweep-report", str(small_sweep), "--out", str(out)]) == 0
    rep = json.loads((out / "report.json").read_text())
    assert [c["params"] for c in rep["combos"]] == [{"sensing.floor_element_m": 0.2}, {"sensing.floor_element_m": 0.1}]
    table = read_rows(small_sweep)
    for c in rep["combos"]:
        rows = [r for r in table.to_pylist() if r["combo_index"] == c["combo_index"]]
        # shares counted by hand from the stored rows
        n_ok = sum(r["status"] == "ok" for r in rows)
        assert c["status_counts"]["ok"] == n_ok and c["runs"] == 6
        feas = 100.0 * sum(bool(r["enhanced_feasible"]) for r in rows) / 6
        assert c["feasible_pct"]["enhanced"] == pytest.approx(feas)
        vals = sorted(r["mean_nn_distance_m"] for r in rows if r["mean_nn_distance_m"] is not None)
        assert c["metrics"]["mean_nn_distance_m"]["min"] == vals[0]
        assert c["metrics"]["mean_nn_distance_m"]["max"] == vals[-1]
    assert (out / "report.md").is_file() and (out / "figures" / "feasibility.png").is_file()
    assert "Sweep report" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv, field",
    [
        (["sweep", "--layouts", "2", "--param", "sensing.nope=1,2", "--out", "{d}"], "sensing.nope"),
        (["sweep", "--layouts", "2", "--param", "sensing.floor_element_m", "--out", "{d}"], "--param"),
        (["sweep", "--layouts", "2", "--param", "sensing.floor_element_m=0.1,abc", "--out", "{d}"], "--param"),
        (["sweep", "--layouts", "0", "--out", "{d}"], "--layouts"),
        (["sweep", "--layouts", "x", "--out", "{d}"], "--layouts"),
        (["sweep", "--out", "{d}"], "--layouts"),
        (["sweep", "--layouts", "2"], "--out"),
        (["sweep", "--layouts", "2", "--workers", "0", "--out", "{d}"], "--workers"),
        (["sweep", "--rerun", "{d}/missing", "0"], "DIR"),
        (["sweep", "--rerun", "{small}", "999"], "RUN_ID"),
        (["sweep", "--rerun", "{small}", "-1"], "RUN_ID"),
        (["sweep-report", "{d}/missing"], "DIR"),
        (["sweep", "--layouts", "3", "--pipeline", "stand-in", "--out", "{small}"], "--out"),  # different sweep
    ],
)
def test_bad_arguments_exit_2_with_one_line(argv, field, tmp_path, small_sweep, capsys):
    argv = [a.format(d=tmp_path, small=small_sweep) for a in argv]
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("isci: error: ") and "\n" not in err and field in err
    assert not (tmp_path / "chunks").exists()


def test_rerun_reproduces_a_real_pipeline_row(tmp_path, capsys):
    coarse = ["receiver.grid_spacing_m=0.25", "sensing.floor_element_m=0.5", "user.patch_m=0.2", "trajectory.dt_s=1.0"]
    d = tmp_path / "real"
    argv = ["sweep", "--layouts", "3", "--workers", "1", "--no-progress", "--out", str(d)]
    for p in coarse:
        argv += ["--param", p]
    assert main(argv) == 0
    capsys.readouterr()
    for rid in (0, 2):
        assert main(["sweep", "--rerun", str(d), str(rid)]) == 0
        out = json.loads(capsys.readouterr().out)
        assert out["identical"] is True
        assert "baseline_receiving_snr_db_var_db2" in out["row"] or out["row"]["status"] == "error"
