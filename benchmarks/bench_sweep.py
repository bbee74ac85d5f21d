"""Sweep throughput on the paper scenario: runs/s with 1 and 2 local workers, time per stage.

Every run is the full per-layout pipeline of ``isci sweep`` (baseline regions, sensing
tables, three modes, one closed-loop trajectory) on the embedded paper scenario with a
random layout. Measured with :class:`isci.sweep.LocalProcessEngine` (spawned workers,
single-threaded BLAS): each worker first computes one warm-up run (imports, caches; not
timed), then the same ``RUNS`` run ids are timed with 1 and with 2 workers; the median over
``REPEATS`` is reported. Parallel efficiency = runs_per_s(2) / (2 runs_per_s(1)).

The stage breakdown (``stage_median_s``) is the median over all timed runs of the columns
``time_tables_s`` (System + SensingModel + baseline metrics), ``time_modes_s``
(solve_modes + modes_section + mode metrics), ``time_trajectory_s`` (simulate),
``time_total_s`` and ``time_cpu_s`` (the worker's CPU time). ``cpu_per_wall_<n>`` is the
median ratio CPU / wall time per run: close to 1 on an idle machine, lower when other
processes took the cores -- then the efficiency measures the machine's load, not the sweep.

``machinery_runs_per_s_2_workers`` is the throughput of the sweep machinery alone
(:func:`isci.sweep.run_sweep` with Parquet chunks, 2 workers, the synthetic ``stand-in``
pipeline of ~1 ms per run): the ceiling the engine and storage put on any pipeline.

A faster, explicitly named preset (``preset_coarse_sensing``: ``sensing.floor_element_m =
0.2`` instead of 0.1 m, 625 instead of 2,500 candidate positions) is measured with 2 workers
as well; it is *not* the paper scenario.
"""

from __future__ import annotations

import functools
import json
import os
import statistics
import time

from isci.sweep import LocalProcessEngine, SweepSpec
from isci.sweep.pipeline import execute_run

RUNS = 12
REPEATS = 2
TARGET_RUNS_PER_S_2W = 2.0
TARGET_EFFICIENCY = 0.8
#: as in the 1,000-layout study: random LEDs 0.25 m from the walls (so their PDs, 0.1 m
#: away, stay inside the room; the embedded scenario's explicit layout has no margin)
PAPER = ["leds.wall_margin_m=0.25"]
PRESET = PAPER + ["sensing.floor_element_m=0.2"]
MACHINERY_RUNS = 400


def _measure(params: list[str], workers: int, runs: int, repeats: int) -> tuple[float, list[dict]]:
    spec = SweepSpec.build(None, runs + workers, seed=0, params=params)
    fn = functools.partial(execute_run, json.dumps(spec.to_json_dict()))
    ids = list(range(runs))
    warm = list(range(runs, runs + workers))
    rates, rows = [], []
    for _ in range(repeats):
        with LocalProcessEngine(workers=workers) as eng:
            list(eng.imap_unordered(fn, warm, window=workers))  # one warm-up run per worker
            t0 = time.perf_counter()
            out = list(eng.imap_unordered(fn, ids))
            wall = time.perf_counter() - t0
        rates.append(len(out) / wall)
        rows.extend(out)
    return statistics.median(rates), rows


def _machinery(runs: int) -> float:
    import tempfile

    from isci.sweep import run_sweep

    spec = SweepSpec.build(None, runs, seed=0, params=PAPER, pipeline="stand-in")
    with tempfile.TemporaryDirectory() as d, LocalProcessEngine(workers=2) as eng:
        list(eng.imap_unordered(abs, [0, 0], window=2))  # start both workers
        t0 = time.perf_counter()
        summary = run_sweep(spec, d, eng, progress=False)
        wall = time.perf_counter() - t0
    return summary.runs_new / wall


def _stages(rows: list[dict]) -> dict:
    out = {}
    for col in ("time_tables_s", "time_modes_s", "time_trajectory_s", "time_total_s", "time_cpu_s"):
        vals = [r[col] for r in rows if r.get(col) is not None]
        out[col.replace("time_", "")] = statistics.median(vals) if vals else None
    return out


def run(runs: int = RUNS, repeats: int = REPEATS) -> dict:
    load_before = os.getloadavg()[0]
    r1, rows1 = _measure(PAPER, 1, runs, repeats)
    r2, rows2 = _measure(PAPER, 2, runs, repeats)
    rp, rowsp = _measure(PRESET, 2, runs, repeats)
    machinery = _machinery(MACHINERY_RUNS)
    eff = r2 / (2.0 * r1)

    def cpu_share(rows: list[dict]) -> float:  # CPU / wall per run: < 1 when other processes took the core
        return statistics.median(r["time_cpu_s"] / r["time_total_s"] for r in rows if r.get("time_total_s"))

    statuses = {}
    for r in rows1 + rows2:
        statuses[r["status"]] = statuses.get(r["status"], 0) + 1
    return {
        "scenario": "paper (embedded), random layouts 0.25 m from the walls, sweep seed 0",
        "params": PAPER,
        "runs_timed": runs,
        "repeats": repeats,
        "cpus": os.cpu_count(),
        "load_avg_1min_before": load_before,
        "runs_per_s_1_worker": r1,
        "runs_per_s_2_workers": r2,
        "parallel_efficiency_2_workers": eff,
        "target_runs_per_s_2_workers": TARGET_RUNS_PER_S_2W,
        "target_parallel_efficiency": TARGET_EFFICIENCY,
        "meets_runs_per_s_target": r2 >= TARGET_RUNS_PER_S_2W,
        "meets_efficiency_target": eff >= TARGET_EFFICIENCY,
        "stage_median_s": _stages(rows1 + rows2),
        "cpu_per_wall_1_worker": cpu_share(rows1),
        "cpu_per_wall_2_workers": cpu_share(rows2),
        "status_counts": statuses,
        "machinery_runs_per_s_2_workers": machinery,
        "preset_coarse_sensing": {
            "params": PRESET,
            "runs_per_s_2_workers": rp,
            "meets_runs_per_s_target": rp >= TARGET_RUNS_PER_S_2W,
            "stage_median_s": _stages(rowsp),
        },
    }


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
