"""Building-scale benchmark (issue 13, must-hold 1) on ``examples/office.toml`` (30 x 20 m, 150 luminaires).

* ``tables_*``: the cell sensing tables of the whole floor at 0.1 m floor elements
  (:func:`isci.building.tiles.build_tiles`: 2 m cells, 150 cells, 15 distinct tables shared by
  translation and y-mirror, luminaires within 8 m, PDs within 3 m, 3 m floor halo), built and
  timed in full; ``tables_bytes`` the stored tables, ``tables_peak_traced_bytes`` the
  tracemalloc peak of the whole build (NumPy allocations). Target: <= 30 s and <= 2 GB.
* ``sensed_step_*``: one step of the whole estimated-position controller with 30 occupants
  (simulated PD changes -> :class:`~isci.building.tiles.LocalEstimator` update -> filtered
  tracks :class:`~isci.building.sensed.Tracks` -> personal-zone LP), 200 consecutive steps at
  which one occupant has moved 0.6 m (every step re-estimates; the LP re-solves when the shown
  track moved materially: the worst case). ``sensed_step_sense_median_ms`` is the sensing part
  alone (measurement, estimator, tracks), ``sensed_step_solves`` the re-solves among the 200
  steps. Target: <= 20 ms median.
* ``step_*``: one step of the personal-zone controller with 30 occupants, i.e. the
  material-change test plus, when it fires, the requirement map and the warm-started sparse LP.
  Timed on 200 consecutive steps at which one occupant has moved 0.6 m (every step re-solves:
  the worst case) and, from the day run, the median over all 36,000 steps (most do not
  re-solve). Target: <= 20 ms median.
* ``study_*``: count accuracy and per-person error of the local estimator
  (:func:`isci.building.tiles.count_study`: 1-4 people >= 3 m apart, 20 trials each, sensing
  noise, additive truth from the *full* model, so the cells' truncation is included) on a
  12 x 8 m cut of the office (24 luminaires of the same grid) at 0.2 m elements, where one
  full model still fits.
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
    res["day_sensing"] = doc.get("sensing", "oracle")  # issue 13 must-hold 1: the day with estimated positions
    res["day_sensing_report"] = doc.get("sensing_report")
    # ---- cell tables at 0.1 m (the whole floor)
    from isci.building.sensed import Tracks, _CappedZones
    from isci.building.tiles import FloorNoise, LocalEstimator, build_tiles, count_study, measure

    tracemalloc.start()
    t0 = time.perf_counter()
    tabs = build_tiles(sc)
    res["tables_s"] = time.perf_counter() - t0
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    res["tables_floor_element_m"] = sc.sensing.floor_element_m
    res["tables_cells"] = len(tabs.cells)
    res["tables_classes"] = len(tabs.classes)
    res["tables_class_build_s"] = [c.build_s for c in tabs.classes]
    res["tables_bytes"] = tabs.nbytes
    res["tables_peak_traced_bytes"] = peak
    # ---- one step of the whole estimated-position controller, 30 occupants, one moved 0.6 m per step
    noise = FloorNoise(sc)
    xy = sched.xy[k].copy()
    while np.isfinite(xy[:, 0]).sum() < min(30, len(xy)):  # fill up to 30 occupants at their desks
        j = int(np.flatnonzero(~np.isfinite(xy[:, 0]))[0])
        r = np.asarray(sc.office.desks_m[sched.desk[j]])
        xy[j] = [(r[0] + r[2]) / 2, (r[1] + r[3]) / 2]
    est = LocalEstimator(tabs, sc.sensing.false_alarm_rate, model_rel=sc.office.sensing_model_rel,
                         recheck=sc.office.sensing_recheck_steps)
    tracks = Tracks.from_office(2 * len(xy) + 8, sc.office)
    ctl = _CappedZones(fl, tracks)
    rng = np.random.default_rng(0)

    dsense: list = []

    def sensed_step(xy):
        t0 = time.perf_counter()
        p = ctl.powers_w
        sig = noise.sigma(p)
        m = measure(tabs, xy[np.isfinite(xy[:, 0])], p, sig, rng)
        slots = tracks.assign(est.positions(est.update(m, p, sig)))
        dsense.append(time.perf_counter() - t0)
        ctl.step(slots)

    for _ in range(5):  # the tracks confirm their people (track_confirm_steps = 3)
        sensed_step(xy)
    dts = []
    dsense.clear()
    s0 = ctl.solves
    for s_ in range(200):
        j = int(rng.choice(np.flatnonzero(np.isfinite(xy[:, 0]))))
        ang = rng.uniform(0, 2 * np.pi)
        xy[j] = np.clip(xy[j] + 0.6 * np.array([np.cos(ang), np.sin(ang)]), 0.5, [29.5, 19.5])
        t0 = time.perf_counter()
        sensed_step(xy)
        dts.append(time.perf_counter() - t0)
    res["sensed_step_occupants"] = int(np.isfinite(xy[:, 0]).sum())
    res["sensed_step_median_ms"] = 1e3 * statistics.median(dts)
    res["sensed_step_p90_ms"] = 1e3 * float(np.percentile(dts, 90))
    res["sensed_step_sense_median_ms"] = 1e3 * statistics.median(dsense)  # measure + estimate + tracks
    res["sensed_step_solves"] = ctl.solves - s0  # of 200 steps
    res["sensed_step_pursuits"] = est.pursuits
    # ---- multi-occupant count accuracy on a 12 x 8 m cut of the floor (truth: the full model)
    import tomllib

    from isci.scenario import scenario_from_dict

    d = tomllib.loads(OFFICE.read_text())
    d.pop("office")
    d["room"].update({"length_m": 12.0, "width_m": 8.0})
    d["leds"]["positions_m"] = [[1.0 + 2 * i, 1.0 + 2 * j] for j in range(4) for i in range(6)]
    d["sensing"]["floor_element_m"] = 0.2
    sub = scenario_from_dict(d)
    t0 = time.perf_counter()
    st = build_tiles(sub)
    res["study_tables_s"] = time.perf_counter() - t0
    res["study"] = count_study(sub, st, trials=20, model_rel=sc.office.sensing_model_rel)
    res["load_avg_1min_end"] = os.getloadavg()[0]
    return res
