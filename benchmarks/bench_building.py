"""Building-scale benchmark (issue 13, must-hold 1) on ``examples/office.toml`` (30 x 20 m, 150 luminaires).

* ``tables_*``: the tiled sensing tables at 0.1 m floor elements (:mod:`isci.building.tiles`,
  4 m cores, 3 m halo, 40 tiles). ``ISCI_BENCH_TILES`` tiles (default 1: tile 9, an interior
  one with the most luminaires) are built and timed; ``tables_total_s_extrapolated`` is the mean
  per built tile times the tile count, ``tables_bytes`` the stored tables extrapolated the same
  way, ``tables_peak_traced_bytes`` the tracemalloc peak of building one tile (NumPy allocations).
  Target: <= 30 s and <= 2 GB for all tiles.
* ``step_*``: one step of the personal-zone controller with 30 occupants, i.e. the
  material-change test plus, when it fires, the requirement map and the warm-started sparse LP.
  Timed on 200 consecutive steps at which one occupant has moved 0.6 m (every step re-solves:
  the worst case) and, from the day run, the median over all 36,000 steps (most do not
  re-solve). Target: <= 20 ms median.
* ``study_*``: count accuracy and per-person error of the local estimator
  (:func:`isci.building.tiles.count_study`: 1-4 people >= 3 m apart, 20 trials each, sensing
  noise, additive truth from the full model) on a 12 x 8 m cut of the office (24 luminaires of
  the same grid) at 0.2 m elements, where one full model still fits.
* ``day_*``: :func:`isci.building.run_day` (floor, schedule, all four strategies, metrics) for
  the 10 h day at 1 s, wall-clock on one core. Target: <= 600 s.

Wall-clock (``time.perf_counter``) on whatever the machine is doing: record the load with the
numbers (``load_avg_1min``).
"""

from __future__ import annotations

import os
import statistics
import time
import tracemalloc
from pathlib import Path

import numpy as np

from _timing import timings  # noqa: F401  (shared helper; timed inline here)

OFFICE = Path(__file__).resolve().parents[1] / "examples" / "office.toml"


def run() -> dict:
    from isci.building import floor_from_scenario, make_schedule, run_day
    from isci.building.strategies import PersonalZones
    from isci.building.tiles import build_tiles, plan_tiles
    from isci.scenario import load_scenario

    res: dict = {"target_tables_s": 30.0, "target_tables_bytes": 2e9, "target_step_median_ms": 20.0,
                 "target_day_s": 600.0, "load_avg_1min_start": os.getloadavg()[0]}
    sc = load_scenario(OFFICE)
    # ---- controller step
    fl = floor_from_scenario(sc)
    sched = make_schedule(sc)
    k = int(np.argmax(sched.present.sum(axis=1)))
    xy = sched.xy[k].copy()
    ctl = PersonalZones(fl)
    ctl.step(xy)
    rng = np.random.default_rng(0)
    dts = []
    for s in range(200):
        j = int(rng.choice(np.flatnonzero(np.isfinite(xy[:, 0]))))
        ang = rng.uniform(0, 2 * np.pi)
        xy[j] = np.clip(xy[j] + 0.6 * np.array([np.cos(ang), np.sin(ang)]), 0.5, [29.5, 19.5])
        t0 = time.perf_counter()
        ctl.step(xy)
        dts.append(time.perf_counter() - t0)
    res["step_resolve_occupants"] = int(np.isfinite(xy[:, 0]).sum())
    res["step_resolve_median_ms"] = 1e3 * statistics.median(dts)
    res["step_resolve_p90_ms"] = 1e3 * float(np.percentile(dts, 90))
    res["lp_cold_retries"] = ctl.lp.retries
    # ---- the day
    t0, c0 = time.perf_counter(), time.process_time()
    doc = run_day(sc)["day"]
    res["day_wall_s"] = time.perf_counter() - t0
    res["day_cpu_s"] = time.process_time() - c0  # what the day costs, less sensitive to the load
    pz = doc["strategies"]["personal_zones"]
    res["day_step_median_ms"] = pz["info"]["step_median_ms"]
    res["day_step_p99_ms"] = pz["info"]["step_p99_ms"]
    res["day_solves"] = pz["info"]["solves"]
    res["day_lp_runs"] = pz["info"].get("lp_runs")  # HiGHS runs (constraint-generation rounds included)
    res["day_lp_kept"] = pz["info"].get("lp_kept")  # re-solves answered by the provably optimal last solution
    res["day_steps_skipped"] = pz["info"].get("steps_skipped")
    res["day_solve_median_ms"] = pz["info"]["solve_median_ms"]
    res["day_strategy_wall_s"] = {n: r["wall_s"] for n, r in doc["strategies"].items()}
    # ---- tiled tables at 0.1 m
    n_tiles = len(plan_tiles(sc))
    want = int(os.environ.get("ISCI_BENCH_TILES", "1"))
    only = [9] if want <= 1 else list(range(min(want, n_tiles)))
    tracemalloc.start()
    tabs = build_tiles(sc, only=only)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    built = [t for t in tabs.tiles if t.D is not None]
    per = statistics.mean(t.build_s for t in built)
    res["tables_floor_element_m"] = sc.sensing.floor_element_m
    res["tables_tiles"] = n_tiles
    res["tables_tiles_built"] = len(built)
    res["tables_per_tile_s"] = per
    res["tables_total_s_extrapolated"] = per * n_tiles
    res["tables_bytes_extrapolated"] = statistics.mean(t.nbytes for t in built) * n_tiles
    res["tables_peak_traced_bytes"] = peak
    # ---- multi-occupant count accuracy on a 12 x 8 m cut of the floor
    import tomllib

    from isci.building.tiles import count_study
    from isci.scenario import scenario_from_dict

    d = tomllib.loads(OFFICE.read_text())
    d.pop("office")
    d["room"].update({"length_m": 12.0, "width_m": 8.0})
    d["leds"]["positions_m"] = [[1.0 + 2 * i, 1.0 + 2 * j] for j in range(4) for i in range(6)]
    d["sensing"]["floor_element_m"] = 0.2
    sub = scenario_from_dict(d)
    t0 = time.perf_counter()
    st = build_tiles(sub, tile_m=4.0, halo_m=3.0)
    res["study_tables_s"] = time.perf_counter() - t0
    res["study"] = count_study(sub, st, trials=20)
    res["load_avg_1min_end"] = os.getloadavg()[0]
    return res
