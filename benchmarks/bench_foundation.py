"""Foundation benchmark: baseline evaluation of the paper room at 0.05 m and 0.01 m.

"Evaluation" = building the System (grid, LOS gain and illuminance matrices, regions) plus
the baseline region metrics, i.e. what ``isci evaluate`` does before the optimisation.
Target (issue 2): 0.01 m (250,000 points) under 1 s on the 2-core machine.

Issue 13, must-hold 2: the whole ``isci evaluate`` (a fresh process: imports, System, the three
modes with diagnosis and fallback, JSON) on a 50 x 50 m floor with 400 random LEDs at a 0.1 m
grid (``benchmarks/scenarios/floor_50m_random.toml``; such random layouts are infeasible, so the
diagnosis path runs). Targets: <= 5 s wall and <= 1.5 GB peak resident memory (``ru_maxrss``
of the child). The 1-minute load average is recorded beside it (the machine is shared).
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
        before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, "-m", "isci", "evaluate", str(path), "--json", f"{d}/r.json"],
                           capture_output=True, text=True)
        wall = time.perf_counter() - t0
        peak_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return {f"{key}_wall_s": wall, f"{key}_peak_mb": peak_kb / 1024.0,
            f"{key}_peak_grew": peak_kb > before, f"{key}_exit": r.returncode,
            f"{key}_target_s": 5.0, f"{key}_target_mb": 1536.0,
            f"{key}_load_average_1min": float(os.getloadavg()[0])}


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

    print(json.dumps(evaluate_floor_50m() if "--floor" in sys.argv else run(), indent=2))
