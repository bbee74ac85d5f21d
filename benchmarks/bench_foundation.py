"""Foundation benchmark: baseline evaluation of the paper room at 0.05 m and 0.01 m.

"Evaluation" = building the System (grid, LOS gain and illuminance matrices, regions) plus
the baseline region metrics, i.e. what ``isci evaluate`` does before the optimisation.
Target (issue 2): 0.01 m (250,000 points) under 1 s on the 2-core machine.
"""

from __future__ import annotations

from _timing import timings

import statistics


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
    return res
