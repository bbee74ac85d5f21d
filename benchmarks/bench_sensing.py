"""Sensing benchmark (issue 3, item 4): table build and localisation throughput.

* ``build_<e>m_median_s``: building the :class:`~isci.sensing.SensingModel` of the paper room
  (floor factors, body-patch lattice sums, shadow occlusion, change tensor D) at 0.10 m
  (2,500 candidates) and 0.05 m (10,000 candidates) floor elements. Target: < 5 s at 0.05 m.
* ``build_0p025m_s``, ``table_method_0p025m`` (issue 13): 0.025 m elements, not a multiple of
  the 0.05 m body patch; the lattice sums now cover it (common lattice pitch 0.025 m).
* ``fixes_per_s_kdtree``: :meth:`Localizer.locate` (presence test + exact argmin of Eq. 9 by
  the k-d tree, all cores) on a batch of 100,000 noisy measurements at 0.05 m.
  ``fixes_per_s_bruteforce``: the same argmin by explicit NumPy evaluation of all K losses
  (BLAS, blocks of 256; timed on 20,000 of them). Target: >= 100,000 fixes/s.
* ``single_*_us``: per-call latency of the controller's path (one measurement, one locate).

Measurements for the throughput test: 2,000 continuous random positions (D computed
exactly), each measured 50 times with independent noise (default noise model).
Medians over repeats, wall-clock (``time.perf_counter``).
"""

from __future__ import annotations

from _timing import timings

import statistics
import time

import numpy as np


def run() -> dict:
    from isci.scenario import default_scenario
    from isci.sensing import SensingModel
    from isci.sensing.measure import noisy_change, signed_change
    from isci.system import System

    res: dict = {"target_build_0p05m_s": 5.0, "target_fixes_per_s": 100_000}
    sc = default_scenario()
    model = None
    for e, reps in ((0.10, 5), (0.05, 3)):
        s = sc.with_overrides({"sensing.floor_element_m": e, "sensing.occlusion": "shadow"})
        system = System(s)
        c0 = time.process_time()
        t = timings(lambda: SensingModel(system), reps)
        key = f"{e:.2f}m".replace(".", "p")
        res[f"build_{key}_median_s"] = statistics.median(t)
        res[f"build_{key}_cpu_mean_s"] = (time.process_time() - c0) / reps
        res[f"build_{key}_candidates"] = int(SensingModel(system).K) if e == 0.10 else None
        if e == 0.05:
            model = SensingModel(system)
            res[f"build_{key}_candidates"] = int(model.K)
            res["table_method"] = model.table_method
    s025 = sc.with_overrides({"sensing.floor_element_m": 0.025, "sensing.occlusion": "shadow"})
    sys025 = System(s025)
    t0 = time.perf_counter()
    m025 = SensingModel(sys025)
    res["build_0p025m_s"] = time.perf_counter() - t0
    res["table_method_0p025m"] = m025.table_method
    del m025, sys025
    system = model.system
    p = system.baseline_powers()
    rng = np.random.default_rng(0)
    xy = rng.random((2000, 2)) * 5.0
    D = model.change_tensor(xy)
    idx = np.repeat(np.arange(2000), 50)
    meas = noisy_change(model, signed_change(model, D[idx], p), p, rng)  # (100000, 8)
    loc = model.localizer(p)
    loc.locate(meas[:1000])  # warm-up
    t_tree = statistics.median(timings(lambda: loc.locate(meas), 5))
    t_nn = statistics.median(timings(lambda: loc.nearest(meas), 5))
    sub = meas[:20_000]  # the brute force is slow: timed on 20,000 of the measurements
    t_bf = statistics.median(timings(lambda: loc.brute_force(sub), 3)) * len(meas) / len(sub)
    _, i_t = loc.nearest(sub)
    _, i_b = loc.brute_force(sub)
    res.update({
        "batch_measurements": int(len(meas)),
        "fixes_per_s_kdtree": len(meas) / t_tree,
        "argmin_per_s_kdtree": len(meas) / t_nn,
        "fixes_per_s_bruteforce": len(meas) / t_bf,
        "kdtree_equals_bruteforce_pct": float(100.0 * np.mean(i_t == i_b)),
        "load_average_1min": float(__import__("os").getloadavg()[0]),
    })
    # controller path: one measurement + one locate per step
    x0 = np.array([2.31, 1.77])
    model.measure(x0, p, rng)
    n = 2000
    t0 = time.perf_counter()
    for _ in range(n):
        loc.locate(model.measure(x0, p, rng))
    res["single_measure_locate_standing_us"] = (time.perf_counter() - t0) / n * 1e6
    n = 300
    t0 = time.perf_counter()
    for k in range(n):
        loc.locate(model.measure(x0 + [1e-3 * k, 0.0], p, rng))
    res["single_measure_locate_moving_us"] = (time.perf_counter() - t0) / n * 1e6
    m1 = meas[0]
    n = 3000
    t0 = time.perf_counter()
    for _ in range(n):
        loc.locate(m1)
    res["single_locate_us"] = (time.perf_counter() - t0) / n * 1e6
    return res


if __name__ == "__main__":  # pragma: no cover
    import json

    print(json.dumps(run(), indent=2))
