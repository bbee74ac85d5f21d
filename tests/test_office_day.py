"""The faster working day and the office-day sweep (issue 13, must-hold 5).

* the requirement map by nearest occupant equals the largest level over the occupants, computed
  independently by brute force over the whole grid;
* a solution the LP keeps without calling HiGHS has the optimal objective of a cold solve;
* :func:`unchanged_steps` on a hand-made record;
* the fast day (skipped steps, kept solutions) against the reference path (every step, HiGHS at
  every re-solve) on a short day with walkers: same switching events and compliance, energy to
  1e-6 relative;
* the office-day layouts (pitch and margins in their stated ranges, power scaled by (a/2)^2,
  desks permuted) and the rows of a few short days identical on the process pool and on a local
  Dask cluster.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from isci.building import strategies as S
from isci.building.day import evaluate_trace
from isci.building.floor import floor_from_scenario
from isci.building.lp import FloorLP, personal_requirement
from isci.building.schedule import make_schedule
from isci.scenario import load_scenario, scenario_from_dict

ROOT = Path(__file__).resolve().parents[1]
OFFICE = ROOT / "examples" / "office.toml"


@pytest.fixture(scope="module")
def floor():
    return floor_from_scenario(load_scenario(OFFICE))


def _brute_requirement(xs, ys, occ, radii, levels):
    """Largest level over the occupants, every occupant against every grid point."""
    X, Y = np.meshgrid(xs, ys)
    req = np.zeros(X.size)
    for x, y in occ:
        d2 = ((X - x) ** 2 + (Y - y) ** 2).ravel()
        lvl = np.zeros_like(d2)
        for r, v in zip(radii, levels):  # first (innermost) radius that holds
            lvl = np.where((lvl == 0) & (d2 <= r * r), v, lvl)
        req = np.maximum(req, lvl)
    return req


def test_requirement_by_nearest_occupant_equals_the_largest_level():
    rng = np.random.default_rng(3)
    xs = (np.arange(50) + 0.5) * 0.2
    ys = (np.arange(40) + 0.5) * 0.2
    radii, levels = (0.9, 1.4, 4.4), (500.0, 300.0, 100.0)
    for n in (0, 1, 2, 7):
        occ = rng.uniform([-1.0, -1.0], [11.0, 9.0], (n, 2))  # some beyond the grid's edge
        got = personal_requirement(xs, ys, occ, radii, levels)
        assert np.array_equal(got, _brute_requirement(xs, ys, occ, radii, levels))
    with pytest.raises(ValueError):
        personal_requirement(xs, ys, occ, radii, (100.0, 300.0, 500.0))  # levels growing outwards


def test_a_kept_solution_has_the_optimal_objective(floor):
    radii, levels = (0.9, 1.4, 4.4), (500.0, 300.0, 100.0)
    a = personal_requirement(floor.xs, floor.ys, np.array([[10.0, 9.0]]), radii, levels)
    walker = personal_requirement(floor.xs, floor.ys, np.array([[12.0, 9.0]]), (1.4,), (100.0,))
    grown = np.maximum(a, walker)  # inside the seated person's 100 lx band: nothing changes
    assert np.array_equal(grown, a)
    lp = FloorLP(floor.e_sparse, 0.4, 40.0, move_cost=0.5)
    first = lp.solve(a)
    kept = lp.solve(grown)
    assert lp.kept == 1 and kept.rounds == 0 and np.array_equal(kept.powers_w, first.powers_w)
    # a requirement that grows beyond what the last solution gives is solved
    b = np.maximum(a, personal_requirement(floor.xs, floor.ys, np.array([[20.0, 14.0]]), radii, levels))
    solved = lp.solve(b)
    assert lp.kept == 1 and solved.rounds >= 1
    # a smaller requirement may need less power: never kept
    lp.solve(a)
    assert lp.kept == 1
    # the kept answer is optimal: its objective equals a cold solve's (move cost from the same start)
    for req, prev in ((a, first.powers_w),):
        cold = FloorLP(floor.e_sparse, 0.4, 40.0, move_cost=0.5)
        cold._prev = prev.copy()
        ref = cold.solve(req, warm=False)
        obj = lambda p: p.sum() + 0.5 * np.abs(p - prev).sum()  # noqa: E731
        assert obj(kept.powers_w) == pytest.approx(obj(ref.powers_w), rel=1e-7)


def test_unchanged_steps_by_hand():
    nan = np.nan
    xy = np.array([
        [[1.0, 1.0], [nan, nan]],  # 0: first step, always handed on
        [[1.0, 1.0], [nan, nan]],  # 1: same, nobody walked before: unchanged
        [[1.5, 1.0], [nan, nan]],  # 2: moved 0.5 m (walking)
        [[1.5, 1.0], [nan, nan]],  # 3: same positions, but walking stopped: handed on
        [[1.5, 1.0], [nan, nan]],  # 4: unchanged
        [[1.5, 1.0], [2.0, 2.0]],  # 5: someone arrived
        [[1.5, 1.0], [2.0, 2.0]],  # 6: unchanged
        [[1.5, 1.1], [2.0, 2.0]],  # 7: moved 0.1 m < still 0.2 m: not walking, but not equal
        [[1.5, 1.1], [2.0, 2.0]],  # 8: unchanged
    ])
    assert S.unchanged_steps(xy, 0.2).tolist() == [False, True, False, False, True, False, True, False, True]


def _short_day():
    d = tomllib.loads(OFFICE.read_text())
    d["office"].update({"duration_s": 1200.0, "occupants": 5, "arrival_mean_s": 200.0, "arrival_sd_s": 100.0,
                        "stay_mean_s": 900.0, "stay_sd_s": 100.0, "meetings": 1, "meeting_min_people": 2,
                        "meeting_max_people": 3, "meeting_s": 300.0, "lunch_mean_s": 600.0, "lunch_sd_s": 30.0,
                        "lunch_min_s": 60.0, "lunch_max_s": 120.0, "break_rate_per_h": 4.0})
    return scenario_from_dict(d)


def test_fast_day_agrees_with_the_reference_path():
    sc = _short_day()
    fl = floor_from_scenario(sc)
    sched = make_schedule(sc)
    assert np.any(sched.activity == 4)  # the day has walkers
    fast = S.personal_zones(fl, sched)
    ref = S.personal_zones(fl, sched, keep=False, skip_unchanged=False)
    assert fast.info["solves"] == ref.info["solves"]  # the same material changes
    assert fast.info["steps_skipped"] > 0 and fast.info["lp_kept"] > 0
    assert fast.info["lp_runs"] < ref.info["lp_runs"]
    a, b = evaluate_trace(fl, sched, fast), evaluate_trace(fl, sched, ref)
    assert a["energy_kwh"] == pytest.approx(b["energy_kwh"], rel=1e-6)
    assert a["switching_events"] == b["switching_events"]
    assert a["compliance_pct"] == b["compliance_pct"] == 100.0
    # every kept or solved power vector meets the requirement of its step (uncut desk check)
    assert np.all(fl.desk_min_lx_many(fast.powers_w).min(axis=1) > 0)


# ----------------------------------------------------------------------------- the office-day sweep
def test_office_layouts_are_in_their_stated_ranges():
    from isci.sweep.office import PITCH_RANGE_M, office_overrides
    from isci.sweep.spec import office_scenario

    sc = office_scenario()
    desks = [list(map(float, d)) for d in sc.office.desks_m]
    pitches = []
    for seed in range(40):
        ov = office_overrides(sc, seed, 7)
        p = np.asarray(ov["leds.positions_m"])
        ux, uy = np.unique(np.round(p[:, 0], 9)), np.unique(np.round(p[:, 1], 9))
        a = float(np.diff(ux).mean())
        assert np.allclose(np.diff(ux), a) and np.allclose(np.diff(uy), a)  # one square grid
        assert PITCH_RANGE_M[0] <= a <= PITCH_RANGE_M[1]
        margins = [ux[0], 30.0 - ux[-1], uy[0], 20.0 - uy[-1]]
        assert min(margins) >= a / 8 - 1e-9 and max(margins) <= 5 * a / 8 + 1e-9
        assert len(p) == len(ux) * len(uy)
        assert ov["leds.p_max_w"] == pytest.approx(40.0 * (a / 2.0) ** 2, rel=1e-9)
        assert sorted(ov["office.desks_m"]) == sorted(desks) and ov["seed"] == 7
        pitches.append(a)
    assert max(pitches) - min(pitches) > 0.2  # the layouts do vary


def test_office_day_rows_identical_on_process_pool_and_dask(tmp_path):
    from isci.sweep import DaskEngine, LocalProcessEngine, SweepSpec, comparable, read_rows, run_sweep

    small = {"room.length_m": 12.0, "room.width_m": 8.0,  # a 12 x 8 m cut of the office, 4 desks, 2 min
             "leds.positions_m": [[x, y] for y in (1.0, 3.0, 5.0, 7.0) for x in (1.0, 3.0, 5.0, 7.0, 9.0, 11.0)],
             "office.desks_m": [[3.0, 3.2, 4.6, 4.0], [3.0, 4.0, 4.6, 4.8], [6.0, 3.2, 7.6, 4.0], [6.0, 4.0, 7.6, 4.8]],
             "office.meeting_area_m": [9.0, 2.0, 11.0, 6.0], "office.door_m": [0.0, 4.0],
             "office.occupants": 3, "office.meetings": 0, "office.duration_s": 120.0,
             "office.arrival_mean_s": 30.0, "office.arrival_sd_s": 10.0}
    spec = SweepSpec.build(None, 2, seed=4, pipeline="office-day", overrides=small)
    assert spec.scenario["name"] == "office"
    tables = []
    for name, eng in (("process", LocalProcessEngine(workers=1)), ("dask", DaskEngine(workers=1))):
        run_sweep(spec, tmp_path / name, eng, progress=False)
        tables.append(comparable(read_rows(tmp_path / name)))
    a, b = tables
    assert a.num_rows == 2 and a.column("status").to_pylist() == ["ok"] * 2
    assert len(set(a.column("layout_pitch_m").to_pylist())) == 2  # two layouts
    assert {"personal_zones_energy_kwh", "zone_occupancy_saving_pct", "paper_rule_compliance_pct",
            "fixed_switching_events_per_occupant_hour"} <= set(a.column_names)
    assert a.column_names == b.column_names and a.equals(b)


def test_office_day_summary_of_hand_made_rows():
    from isci.building import STRATEGIES
    from isci.sweep.office import office_day_summary

    rows = []
    for k, saving in enumerate((10.0, 20.0, 60.0)):
        r = {"status": "ok"}
        for s in STRATEGIES:
            r.update({f"{s}_energy_kwh": 1.0 + k, f"{s}_saving_pct": saving, f"{s}_compliance_pct": 100.0,
                      f"{s}_switching_events_per_occupant_hour": 0.5 * k})
        rows.append(r)
    rows.append({"status": "error"})  # not a day
    out = office_day_summary(rows)
    assert out["days"] == 3
    assert out["strategies"]["personal_zones"]["saving_pct"] == {"mean": 30.0, "min": 10.0, "max": 60.0}
    assert out["strategies"]["fixed"]["switching_events_per_occupant_hour"]["max"] == 1.0


def test_office_small_is_valid_and_its_desks_reachable():
    sc = load_scenario(ROOT / "examples" / "office_small.toml")
    fl = floor_from_scenario(sc)  # raises if a desk stays below the task level at full power
    assert fl.n_leds == 42 and len(fl.desk_points) == 16 and sc.office.occupants == 10
    assert sc.leds.p_max_w == load_scenario(OFFICE).leds.p_max_w  # the office's luminaire
