"""Foundation benchmark: baseline evaluation of the paper room at 0.05 m and 0.01 m.

"Evaluation" = building the System (grid, LOS gain and illuminance matrices, regions) plus
the baseline region metrics, i.e. what ``isci evaluate`` does before the optimisation.
Target (issue 2): 0.01 m (250,000 points) under 1 s on the 2-core machine.

Issue 13, must-hold 2: the whole ``isci evaluate`` (a fresh process: imports, System, the three
modes with diagnosis and fallback, JSON) on a 50 x 50 m floor with 400 random LEDs at a 0.1 m
grid (``benchmarks/scenarios/floor_50m_random.toml``; such random layouts are infeasible, so the
diagnosis path runs). Targets: <= 5 s wall and <= 1.5 GB peak resident memory (``ru_maxrss``
of the child). The child's CPU time (user + sys, ``ru_utime + ru_stime``) and the 1-minute load
average are recorded beside it: on the shared machine the wall time mostly measures the other
sessions, the CPU time the work (with ``OPENBLAS_NUM_THREADS=1`` it is also free of OpenBLAS
threads spinning on a busy core, which under load made a 2-thread GEMM 5x slower than 1 thread).
"""

from __future__ import annotations

from _timing import timings

import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

FLOOR_50M = Path(__file__).resolve().parent / "scenarios" / "floor_50m_random.toml"
FLOOR_50M_GRID = Path(__file__).resolve().parent / "scenarios" / "floor_50m_grid.toml"


def evaluate_floor_50m(path: Path = FLOOR_50M, key: str = "evaluate_50m_400led") -> dict:
    """One ``isci evaluate`` of a 50 x 50 m floor in a child process: wall s, peak RSS, exit status.

    ``floor_50m_random.toml`` (infeasible: diagnosis and fallback) under ``evaluate_50m_400led_*``;
    ``floor_50m_grid.toml`` (a 2.5 m grid, feasible: the SNR-dB refinement runs) under
    ``evaluate_50m_grid_*``. The peak is the largest child so far (``ru_maxrss`` of the
    children): run the random floor first.
    """
    with tempfile.TemporaryDirectory() as d:
        ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        load0 = float(os.getloadavg()[0])
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, "-m", "isci", "evaluate", str(path), "--json", f"{d}/r.json"],
                           capture_output=True, text=True)
        wall = time.perf_counter() - t0
        ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    peak_kb = ru.ru_maxrss
    cpu = (ru.ru_utime - ru0.ru_utime) + (ru.ru_stime - ru0.ru_stime)
    return {f"{key}_wall_s": wall, f"{key}_cpu_s": cpu, f"{key}_peak_mb": peak_kb / 1024.0,
            f"{key}_peak_grew": peak_kb > ru0.ru_maxrss, f"{key}_exit": r.returncode,
            f"{key}_target_s": 5.0, f"{key}_target_mb": 1536.0,
            f"{key}_load_average_1min": max(load0, float(os.getloadavg()[0])),
            f"{key}_openblas_threads": os.environ.get("OPENBLAS_NUM_THREADS", "default")}


def run() -> dict:
    from isci.scenario import default_scenario
    from isci.system import System

    sc = default_scenario()
    res = {}
    for spacing, reps in ((0.05, 20), (0.01, 7)):
        s = sc.with_overrides({"receiver.grid_spacing_m": spacing})

        def job():
            sy = System(s)
            sy.region_metrics(sy.baseline_powers())
            return sy

        sy = job()  # warm-up (imports, caches)
        t = timings(job, reps)
        key = f"{spacing:.2f}m".replace(".", "p")
        res[f"baseline_eval_{key}_median_s"] = statistics.median(t)
        res[f"baseline_eval_{key}_min_s"] = min(t)
        res[f"baseline_eval_{key}_points"] = sy.n_points
    res["target_0p01m_s"] = 1.0
    res["meets_target"] = res["baseline_eval_0p01m_median_s"] < 1.0
    res.update(evaluate_floor_50m())
    res.update(evaluate_floor_50m(FLOOR_50M_GRID, "evaluate_50m_grid"))
    return res


if __name__ == "__main__":  # pragma: no cover
    import json

    if "--floor" in sys.argv:  # the two 50 x 50 m floors only
        out = evaluate_floor_50m()
        out.update(evaluate_floor_50m(FLOOR_50M_GRID, "evaluate_50m_grid"))
    else:
        out = run()
    print(json.dumps(out, indent=2))
