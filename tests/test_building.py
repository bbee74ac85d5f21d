"""Building scale (issue 13): office scenario, schedule, floor LP, strategies, `isci day`.

Hand-derived values: a luminaire's illuminance straight below it (Eq. 3), the 15-min hold of a
zone detector on a hand-made presence record, the LP optimum of two-luminaire problems solved
by hand, the personal-zone requirement map, and the energy of a hand-made power trace.
"""

from __future__ import annotations

import functools
import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy import sparse

from isci.building.day import evaluate_trace, run_day
from isci.building.floor import floor_from_scenario
from isci.building.lp import FloorLP, personal_requirement
from isci.building.schedule import ACTIVITY, make_schedule
from isci.building import strategies as S
from isci.cli import main
from isci.errors import InfeasibleError, InputError
from isci.scenario import load_scenario, scenario_from_dict

ROOT = Path(__file__).resolve().parents[1]
OFFICE = ROOT / "examples" / "office.toml"


def office_dict() -> dict:
    return tomllib.loads(OFFICE.read_text())


def small_office(**office) -> dict:
    """The office floor with a short day and few people (fast tests)."""
    d = office_dict()
    d["office"].update({"duration_s": 1800.0, "occupants": 4, "arrival_mean_s": 300.0, "arrival_sd_s": 60.0,
                        "stay_mean_s": 3600.0, "meetings": 1, "meeting_min_people": 2, "meeting_max_people": 3,
                        "meeting_s": 300.0, "lunch_mean_s": 900.0, "lunch_sd_s": 10.0, "lunch_min_s": 120.0,
                        "lunch_max_s": 180.0, "sensing": "oracle"})  # estimated: its own tests
    d["office"].update(office)
    return d


# ----------------------------------------------------------------------------- scenario
def test_office_toml_is_a_150_luminaire_2m_grid_and_embedded_copy_identical():
    sc = load_scenario(OFFICE)
    xy = sc.led_xy()
    assert xy.shape == (150, 2)
    assert sorted(set(xy[:, 0])) == [1.0 + 2 * i for i in range(15)]
    assert sorted(set(xy[:, 1])) == [1.0 + 2 * j for j in range(10)]
    assert sc.pd_xy().shape == (150, 2)
    assert len(sc.office.desks_m) >= sc.office.occupants == 30
    assert (ROOT / "src" / "isci" / "data" / "office.toml").read_text() == OFFICE.read_text()


def test_more_people_than_desks_is_an_input_error_naming_the_field():
    d = office_dict()
    d["office"]["occupants"] = len(d["office"]["desks_m"]) + 1
    with pytest.raises(InputError) as e:
        scenario_from_dict(d)
    assert e.value.field == "office.occupants"
    assert "more people than desks" in str(e.value)


@pytest.mark.parametrize("field,value,name", [
    ("desks_m", [[29.5, 1.0, 31.0, 2.0]], "office.desks_m[0]"),
    ("desks_m", [[2.0, 1.0, 1.0, 2.0]], "office.desks_m[0]"),
    ("desks_m", [[float("nan"), 1.0, 2.0, 2.0]], "office.desks_m[0]"),
    ("door_m", [10.0, 10.0], "office.door_m"),
    ("meeting_area_m", [25.0, 12.0, 31.0, 16.0], "office.meeting_area_m"),
    ("task_lx", float("inf"), "office.task_lx"),
    ("hold_s", -1.0, "office.hold_s"),
    ("surround_lx", 600.0, "office.surround_lx"),
    ("sensing_recheck_steps", -1, "office.sensing_recheck_steps"),
])
def test_office_fields_are_validated(field, value, name):
    d = office_dict()
    d["office"][field] = value
    if field == "desks_m":
        d["office"]["occupants"] = 1
    with pytest.raises(InputError) as e:
        scenario_from_dict(d)
    assert e.value.field == name or e.value.field.startswith(name + "[")  # NaN: named down to its element


def test_desks_below_task_level_at_full_power_are_named():
    d = small_office()
    d["leds"]["p_max_w"] = 20.0
    d["leds"]["p_fixed_w"] = 10.0
    d["office"]["desks_m"][0] = [0.0, 0.0, 0.8, 0.8]  # a desk in the corner
    sc = scenario_from_dict(d)
    with pytest.raises(InfeasibleError) as e:
        floor_from_scenario(sc)
    assert "desk 0 " in str(e.value)
    assert 0 in e.value.diagnosis["desks_below_task"]


def _write(d, tmp):
    import tomli_w

    p = Path(tmp) / "office_test.toml"
    p.write_text(tomli_w.dumps(d))
    return p


def test_day_cli_exit_codes(tmp_path, capsys):
    d = small_office()
    d["office"]["occupants"] = 49
    p = _write(d, tmp_path)
    assert main(["day", str(p)]) == 2
    assert "office.occupants" in capsys.readouterr().err
    d = small_office()
    d["leds"]["p_max_w"] = 20.0
    d["leds"]["p_fixed_w"] = 10.0
    d["office"]["desks_m"][0] = [0.0, 0.0, 0.8, 0.8]
    assert main(["day", str(_write(d, tmp_path))]) == 3
    assert "desk 0" in capsys.readouterr().err


# ----------------------------------------------------------------------------- photometry
def test_single_luminaire_illuminance_straight_below_is_I0_over_h2():
    d = small_office(occupants=0, meetings=0)
    d["leds"]["positions_m"] = [[15.1, 10.1]]  # over a cell centre of the 0.2 m grid
    sc = scenario_from_dict(d)
    fl = floor_from_scenario(sc, check=False)
    k = int(np.argmin(((fl.xy - [15.1, 10.1]) ** 2).sum(1)))
    # Eq. 3, m = 1: I(0)/P = (m+1)/(2 pi) eta = 171.505/pi cd/W; h = 2.15 m
    expected = 171.505 / math.pi / 2.15 ** 2
    assert fl.e_sparse[k, 0] == pytest.approx(expected, rel=1e-12)
    assert expected == pytest.approx(11.810, abs=1e-3)
    # 2 m away horizontally: cos^2 / d^2 = h^2 / d^4
    k2 = int(np.argmin(((fl.xy - [17.1, 10.1]) ** 2).sum(1)))
    assert fl.e_sparse[k2, 0] == pytest.approx(171.505 / math.pi * 2.15 ** 2 / (4 + 2.15 ** 2) ** 2, rel=1e-12)


def test_cut_is_conservative_and_bounded():
    sc = load_scenario(OFFICE)
    fl = floor_from_scenario(sc)
    from isci.physics.photometry import illuminance_per_watt

    pts = np.column_stack([fl.xy[::97], np.full(len(fl.xy[::97]), sc.room.receiver_z_m)])
    led = np.column_stack([fl.led_xy, np.full(150, 3.0)])
    dense = illuminance_per_watt(led, pts, sc.leds.m, sc.leds.intensity_per_watt_cd)
    cut = fl.e_sparse[::97].toarray()
    assert np.all(cut <= dense + 1e-15)
    gap = (dense - cut).sum(1) * sc.leds.p_max_w
    assert gap.max() <= fl.cut_bound_lx + 1e-9
    # kept exactly the entries >= cut_rel times the row's largest
    c = sc.office.cut_rel
    assert c == 0.001
    big = dense >= c * dense.max(1, keepdims=True)
    assert np.array_equal(cut > 0, big)
    # m = 1, e(d) = I0 h^2 / (d^2 + h^2)^2: every point has a luminaire within d_n = sqrt(2) m (half
    # the diagonal of a 2 m cell), so its largest entry is >= e(d_n) and a kept entry has
    # (r^2 + h^2)^2 <= (d_n^2 + h^2)^2 / c, i.e. r <= sqrt((d_n^2 + h^2) / sqrt(c) - h^2) = 14.3 m
    h = sc.room.h_m
    r_max = math.sqrt((2.0 + h * h) / math.sqrt(c) - h * h)
    d = np.hypot(*(pts[:, None, :2] - led[None, :, :2]).transpose(2, 0, 1))
    assert np.all(d[big] <= r_max + 1e-9)


# ----------------------------------------------------------------------------- LP
def test_lp_two_luminaires_symmetric_by_hand():
    # rows a p1 + b p2 >= r and b p1 + a p2 >= r with a = 3, b = 1, r = 8: p1 = p2 = r/(a+b) = 2
    E = sparse.csr_matrix(np.array([[3.0, 1.0], [1.0, 3.0]]))
    res = FloorLP(E, 0.0, 10.0).solve(np.array([8.0, 8.0]))
    assert res.powers_w == pytest.approx([2.0, 2.0], abs=1e-7)


def test_lp_two_luminaires_one_row_and_bounds_by_hand():
    E = sparse.csr_matrix(np.array([[3.0, 1.0]]))
    # min p1 + p2, 3 p1 + p2 >= 6: the cheaper lux is luminaire 1 (3 lx/W): p = (2, 0)
    assert FloorLP(E, 0.0, 10.0).solve(np.array([6.0])).powers_w == pytest.approx([2.0, 0.0], abs=1e-7)
    # with p_max = 1.5: p1 = 1.5, p2 = 6 - 4.5 = 1.5
    assert FloorLP(E, 0.0, 1.5).solve(np.array([6.0])).powers_w == pytest.approx([1.5, 1.5], abs=1e-7)
    # above what full power gives (3*1 + 1 = 4 < 6 at p_max = 1): infeasible
    assert FloorLP(E, 0.0, 1.0).solve(np.array([6.0])).status == "infeasible"


def test_lp_warm_start_matches_cold_and_move_cost_damps():
    sc = load_scenario(OFFICE)
    fl = floor_from_scenario(sc)
    o = sc.office
    radii = (0.9, 1.4, 4.4)
    lv = (500.0, 300.0, 100.0)
    warm = FloorLP(fl.e_sparse, 0.0, 40.0)
    for occ in ([[5.0, 4.0], [10.0, 9.0]], [[5.2, 4.0], [10.0, 9.0], [20.0, 14.0]], [[6.0, 4.0]]):
        req = personal_requirement(fl.xs, fl.ys, np.array(occ), radii, lv)
        a = warm.solve(req)
        b = FloorLP(fl.e_sparse, 0.0, 40.0).solve(req, warm=False)
        assert a.powers_w.sum() == pytest.approx(b.powers_w.sum(), rel=1e-7)
        E = fl.e_sparse @ a.powers_w
        need = req > 0
        assert np.all(E[need] >= req[need] * (1 - 1e-6))
    assert o.move_cost >= 0


def test_personal_requirement_levels():
    xs = ys = np.arange(0.1, 10, 0.2)
    req = personal_requirement(xs, ys, np.array([[5.1, 5.1]]), (0.9, 1.4, 4.4), (500.0, 300.0, 100.0))
    grid = req.reshape(len(ys), len(xs))
    i = int(np.argmin(abs(xs - 5.1)))
    assert grid[i, i] == 500.0
    assert grid[i, int(np.argmin(abs(xs - 6.3)))] == 300.0  # d = 1.2 m
    assert grid[i, int(np.argmin(abs(xs - 8.1)))] == 100.0  # d = 3.0 m
    assert grid[i, int(np.argmin(abs(xs - 9.9)))] == 0.0  # d = 4.8 m


# ----------------------------------------------------------------------------- zone hold
def test_zone_hold_is_15_minutes_after_the_last_presence():
    T = 3000
    seen = np.zeros((T, 2), dtype=bool)
    seen[100, 0] = True  # seen once at 100 s
    seen[200:1000, 1] = True  # present 200..999 s
    on = S.zone_hold(seen, 900)
    assert not on[99, 0] and on[100, 0] and on[1000, 0] and not on[1001, 0]
    assert not on[199, 1] and on[999 + 900, 1] and not on[999 + 901, 1]


# ----------------------------------------------------------------------------- schedule
def test_schedule_is_seeded_and_consistent():
    sc = scenario_from_dict(small_office())
    a, b = make_schedule(sc), make_schedule(sc)
    assert np.array_equal(a.xy, b.xy, equal_nan=True)
    T = int(sc.office.duration_s / sc.office.step_s)
    assert a.xy.shape == (T, 4, 2) and a.xy.dtype == np.float64
    # absent <=> NaN; at the desk <=> at the desk centre
    assert np.array_equal(a.activity == ACTIVITY["absent"], ~a.present)
    desks = np.asarray(sc.office.desks_m)
    c = np.column_stack([(desks[:, 0] + desks[:, 2]) / 2, (desks[:, 1] + desks[:, 3]) / 2])
    t, j = np.nonzero(a.at_desk)
    assert np.allclose(a.xy[t, j], c[j])
    # every position on the floor
    p = a.xy[a.present]
    assert np.all((p >= 0) & (p <= [30, 20]))
    # a different seed gives a different day
    d = small_office()
    d["seed"] = 14
    assert not np.array_equal(make_schedule(scenario_from_dict(d)).xy, a.xy, equal_nan=True)


def test_walks_are_at_most_walk_speed():
    sc = scenario_from_dict(small_office())
    s = make_schedule(sc)
    step = np.linalg.norm(np.diff(s.xy, axis=0), axis=2)
    ok = np.isfinite(step)
    assert step[ok].max() <= sc.office.walk_speed_m_s * sc.office.step_s + 1e-9


# ----------------------------------------------------------------------------- strategies and metrics
def test_fixed_power_is_the_smallest_common_power_for_the_desks():
    sc = load_scenario(OFFICE)
    fl = floor_from_scenario(sc)
    p = S.fixed_power_w(fl, 500.0)
    assert fl.desk_min_lx(np.full(150, p)).min() == pytest.approx(500.0, rel=1e-12)
    assert fl.desk_min_lx(np.full(150, 0.999 * p)).min() < 500.0


def test_energy_and_switching_of_a_hand_made_trace():
    sc = scenario_from_dict(small_office())
    fl = floor_from_scenario(sc)
    s = make_schedule(sc)
    T = len(s.t_s)
    tr = S.PowerTrace(np.array([0, T // 2]), np.vstack([np.full(150, 10.0), np.full(150, 0.0)]))
    r = evaluate_trace(fl, s, tr)
    # 1500 W for T/2 s then 0: 1500 * T/2 / 3.6e6 kWh
    assert r["energy_kwh"] == pytest.approx(1500.0 * (T // 2) / 3.6e6, rel=1e-12)
    assert sum(r["energy_per_hour_kwh"]) == pytest.approx(r["energy_kwh"], rel=1e-12)
    # every luminaire dropped by 10 W >= 10 % of 40 W: one visible event per person present at T/2
    assert r["switching_events"] == int(s.present[T // 2].sum())


def test_day_document_and_personal_zones_meet_every_occupied_desk(tmp_path):
    sc = scenario_from_dict(small_office())
    doc = run_day(sc)
    st = doc["day"]["strategies"]
    assert set(st) == {"fixed", "zone_occupancy", "paper_rule", "personal_zones"}
    for r in st.values():
        assert set(r) >= {"energy_kwh", "saving_pct", "compliance_pct", "switching_events_per_occupant_hour"}
    assert st["fixed"]["compliance_pct"] == 100.0
    assert st["personal_zones"]["compliance_pct"] == 100.0
    assert st["fixed"]["saving_pct"] == 0.0
    assert st["personal_zones"]["energy_kwh"] < st["fixed"]["energy_kwh"]


def test_isci_day_cli_writes_the_must_hold_6_json(tmp_path, capsys):
    p = _write(small_office(), tmp_path)
    out = tmp_path / "day.json"
    fig = tmp_path / "day.png"
    assert main(["day", str(p), "--json", str(out), "--figure", str(fig)]) == 0
    doc = json.loads(out.read_text())
    d = doc["day"]
    assert isinstance(d["occupants"], int) and isinstance(d["duration_s"], float)
    assert set(d["strategies"]) == {"fixed", "zone_occupancy", "paper_rule", "personal_zones"}
    assert fig.stat().st_size > 1000
    assert "personal_zones" in capsys.readouterr().out


# ----------------------------------------------------------------------------- tiled sensing
def _small_floor(length_m=8.0, width_m=6.0) -> dict:
    """A regular 2 m luminaire grid (PDs 0.1 m beside), 0.2 m floor elements, no [office]."""
    d = office_dict()
    d.pop("office")
    d["room"].update({"length_m": length_m, "width_m": width_m})
    nx, ny = int(length_m // 2), int(width_m // 2)
    d["leds"]["positions_m"] = [[1.0 + 2 * i, 1.0 + 2 * j] for j in range(ny) for i in range(nx)]
    d["sensing"]["floor_element_m"] = 0.2
    return d


@functools.lru_cache(maxsize=1)
def _small_tiles():
    """Cell tables of :func:`_small_floor` shared by the estimator tests (built once)."""
    from isci.building.tiles import build_tiles

    return build_tiles(scenario_from_dict(_small_floor()), cell_m=2.0, halo_m=2.0, led_reach_m=3.0, pd_reach_m=2.0)


def _cell_D(c):
    """A cell's table as (K, m, n) with its luminaires and PDs sorted by global index."""
    D = c.Dm.reshape(len(c.leds), c.K, len(c.pds)).transpose(1, 0, 2)
    return D[:, np.argsort(c.leds)][:, :, np.argsort(c.pds)]


def test_subset_model_rows_equal_the_full_model():
    from isci.building.tiles import _Sys
    from isci.sensing import SensingModel
    from isci.sensing.table import SubsetSensingModel

    d = _small_floor(4.0, 4.0)
    sc = scenario_from_dict(d)
    sys_ = _Sys(sc, sc.led_xy(), sc.pd_xy(), sc.room.height_m)
    full = SensingModel(sys_)
    sub = SubsetSensingModel(sys_, (3, 5, 9, 8))  # columns 3..8, rows 5..7 of the 20 x 20 elements
    assert sub.K == 18 and full.K == 400
    idx = [r * 20 + c for r in range(5, 8) for c in range(3, 9)]
    assert np.allclose(sub.candidates_xy, full.candidates_xy[idx], atol=1e-12)
    assert np.allclose(sub.D, full.D[idx], rtol=1e-10, atol=1e-12 * np.abs(full.D).max())
    with pytest.raises(ValueError):
        SubsetSensingModel(sys_, (0, 0, 21, 1))


def test_lattice_continued_beyond_the_walls_only_for_a_complete_grid():
    from isci.building.tiles import _extended, _lattice

    g = np.array([[1.0 + 2 * i, 1.0 + 2 * j] for j in range(2) for i in range(3)])
    assert _lattice(g) == (1.0, 2.0, 3, 1.0, 2.0, 2)
    pts, idx = _extended(g, 2.0, 6.0, 4.0)
    # x in {-1, 1, 3, 5, 7}, y in {-1, 1, 3, 5}: all within 2 m of the 6 x 4 m floor
    assert len(pts) == 20 and (idx >= 0).sum() == 6
    assert np.allclose(pts[idx >= 0][np.argsort(idx[idx >= 0])], g)
    assert _lattice(g[:-1]) is None  # an incomplete grid has no virtual points
    pts, idx = _extended(g[:-1], 2.0, 6.0, 4.0)
    assert len(pts) == 5 and (idx == np.arange(5)).all()


def test_cell_tables_equal_the_full_model_when_the_window_is_the_floor():
    from isci.building.tiles import _Sys, build_tiles
    from isci.sensing import SensingModel

    sc = scenario_from_dict(_small_floor())
    full = SensingModel(_Sys(sc, sc.led_xy(), sc.pd_xy(), sc.room.height_m))
    tabs = build_tiles(sc, cell_m=2.0, halo_m=8.0, led_reach_m=20.0, pd_reach_m=20.0, virtual=False)
    assert len(tabs.cells) == 12
    xy = np.vstack([c.candidates_xy for c in tabs.cells])
    assert len(np.unique(np.round(xy, 6), axis=0)) == full.K  # every element in exactly one cell
    for c in tabs.cells:
        assert len(c.leds) == 12 and len(c.pds) == 12
        idx = [int(np.argmin(((full.candidates_xy - q) ** 2).sum(1))) for q in c.candidates_xy]
        assert np.allclose(_cell_D(c), full.D[idx], rtol=1e-5, atol=1e-6 * np.abs(full.D).max())  # float32
    # the y-mirror is a symmetry of this floor: cells mirrored about y = 3 m share a table
    assert len(tabs.classes) < 12 and any(c.mirror for c in tabs.cells)


def test_shared_cell_tables_equal_tables_built_cell_by_cell():
    """Translation (virtual luminaires beyond the walls, dropped as columns) and the y-mirror."""
    from isci.building.tiles import build_tiles

    sc = scenario_from_dict(_small_floor())
    kw = dict(cell_m=2.0, halo_m=2.0, led_reach_m=3.0, pd_reach_m=2.0)
    a = build_tiles(sc, **kw)
    b = build_tiles(sc, share=False, **kw)
    assert len(b.classes) == 12 and len(a.classes) < len(b.classes)
    assert any(c.mirror for c in a.cells)
    for ca, cb in zip(a.cells, b.cells):
        assert sorted(ca.leds) == sorted(cb.leds) and sorted(ca.pds) == sorted(cb.pds)
        assert np.allclose(_cell_D(ca), _cell_D(cb), rtol=1e-5, atol=1e-6 * np.abs(_cell_D(cb)).max())


def test_local_estimator_finds_people_and_follows_a_move():
    from isci.building.tiles import LocalEstimator, measure

    tabs = _small_tiles()
    p = np.full(12, 20.0)
    truth = np.array([[1.1, 1.1], [6.9, 4.9]])
    meas = measure(tabs, truth, p, None, None)
    sigma = np.full(12, 1e-6 * np.abs(meas).max())
    est = LocalEstimator(tabs, 1e-3)
    found = est.positions(est.estimate(meas, p, sigma))
    assert {tuple(np.round(q, 6)) for q in found} == {tuple(np.round(q, 6)) for q in truth}
    # the same measurement again: the previous estimates still explain every cell, no pursuit
    n = est.pursuits
    assert len(est.update(meas, p, sigma)) == 2 and est.pursuits == n
    # one person moves: re-estimated locally, the other kept
    truth2 = np.array([[1.1, 1.1], [4.1, 4.9]])
    found = est.positions(est.update(measure(tabs, truth2, p, None, None), p, sigma))
    assert {tuple(np.round(q, 6)) for q in found} == {tuple(np.round(q, 6)) for q in truth2}
    assert est.pursuits == n + 1
    # nobody: no estimate
    assert est.update(np.zeros(12), p, sigma) == []


def test_tracks_confirm_births_end_deaths_and_keep_jitter_from_the_controller():
    """The filtered tracks (control.multi.Tracker + slots + deadband): alpha = 0.7, beta = 0.3, dt = 1 s."""
    from isci.building.sensed import Tracks

    t = Tracks(3, gate_m=2.0, confirm=3, delete=5, deadband_m=0.3, persist=2)
    a, b = np.array([[1.0, 1.0]]), np.array([[1.0, 1.0], [6.0, 4.0]])
    assert np.isnan(t.assign(a)).all() and np.isnan(t.assign(b)).all()  # 1st, 2nd hit: tentative
    s = t.assign(a)  # 3rd hit confirms (1, 1); the phantom at (6, 4) lived 1 step: never shown
    assert np.allclose(s[0], [1.0, 1.0]) and np.isnan(s[1:]).all() and t.births == 1
    # jitter of one 0.1 m element: the track moves 0.07 m, inside the deadband: nothing moves
    assert np.allclose(t.assign(np.array([[1.1, 1.0]]))[0], [1.0, 1.0])
    assert np.allclose(t.assign(np.array([[1.0, 1.0]]))[0], [1.0, 1.0])
    # a one-step outlier 0.5 m off: the track leaves the deadband for one step only (persist 2)
    assert np.allclose(t.assign(np.array([[1.5, 1.0]]))[0], [1.0, 1.0])
    assert np.allclose(t.assign(np.array([[1.0, 1.0]]))[0], [1.0, 1.0])
    # a real move to (3, 1), from rest: track 1 + 0.7 * 2 = 2.4 (velocity 0.6), then the prediction
    # 3.0 is hit: beyond the deadband two steps running, the controller sees 3.0 at the 2nd step
    t2 = Tracks(2, confirm=1, deadband_m=0.3, persist=2)
    t2.assign(a)
    assert np.allclose(t2.assign(np.array([[3.0, 1.0]]))[0], [1.0, 1.0])
    assert np.allclose(t2.assign(np.array([[3.0, 1.0]]))[0], [3.0, 1.0])
    # deletion: a confirmed track coasts through 4 misses and ends at the 5th; its slot is not
    # reused in the step it ended
    for _ in range(4):
        assert np.isfinite(t2.assign(np.zeros((0, 2)))[0]).all()
    s = t2.assign(np.array([[7.0, 5.0]]))  # 5th miss of the old track; a new one (confirm = 1) takes slot 1
    assert np.isnan(s[0]).all() and np.allclose(s[1], [7.0, 5.0]) and t2.deaths == 1
    s = t2.assign(np.array([[7.0, 5.0], [2.0, 5.0]]))  # slot 0 is free again: the next birth takes it
    assert np.allclose(s[0], [2.0, 5.0]) and np.allclose(s[1], [7.0, 5.0])
    assert np.isnan(t2.assign(np.array([[7.0, 5.0], [2.0, 5.0], [4.0, 1.0]]))).sum() == 0 and t2.dropped == 1


def _cut_office(**office) -> dict:
    """A 12 x 8 m cut of the office (24 luminaires of its grid, three desks, 0.2 m elements)."""
    d = small_office(**office)
    d["room"].update({"length_m": 12.0, "width_m": 8.0})
    d["leds"]["positions_m"] = [[1.0 + 2 * i, 1.0 + 2 * j] for j in range(4) for i in range(6)]
    d["sensing"]["floor_element_m"] = 0.2
    d["office"].update({"desks_m": [[3.0, 3.2, 4.6, 4.0], [4.6, 3.2, 6.2, 4.0], [8.0, 3.2, 9.6, 4.0]],
                        "meeting_area_m": [8.0, 5.0, 10.0, 7.0], "door_m": [0.0, 4.0], "led_reach_m": 4.0})
    return d


def test_jitter_outliers_and_phantoms_do_not_move_the_lights():
    """Seated people whose estimates jitter by one 0.1 m element, with a one-step 0.5 m outlier and a
    one-step phantom: after the births are confirmed the controller never re-solves."""
    from isci.building.sensed import Tracks, _CappedZones

    sc = scenario_from_dict(_cut_office(occupants=3))
    fl = floor_from_scenario(sc)
    tracks = Tracks.from_office(8, sc.office)
    ctl = _CappedZones(fl, tracks)
    seated = np.array([[3.8, 3.6], [5.4, 3.6], [8.8, 3.6]])
    wobble = [0.0, 0.1, 0.0, -0.1]
    for k in range(40):
        est = seated + np.array([wobble[k % 4], 0.0])
        if k == 15:
            est[0] += [0.5, 0.0]
        if k == 20:
            est = np.vstack([est, [10.0, 6.0]])
        ctl.step(tracks.assign(est))
    # solve 1: nobody confirmed yet (step 0); solve 2: the three births at step 2 (3rd hit)
    assert ctl.solves == 2 and tracks.births == 3 and tracks.deaths == 0
    assert np.allclose(tracks.xy[:3], seated, atol=0.11)  # shown where they sit (to the wobble)


def test_local_estimator_refreshes_only_the_tables_whose_luminaires_changed(monkeypatch):
    """The per-cell table cache follows the powers: after some luminaires change, the people are still
    explained exactly (no search), and only the cells seeing those luminaires were recomputed."""
    from isci.building.tiles import LocalEstimator, measure

    tabs = _small_tiles()
    p = np.full(12, 20.0)
    truth = np.array([[1.1, 1.1], [6.9, 4.9]])
    est = LocalEstimator(tabs, 1e-3)
    sigma = np.full(12, 1e-9)
    est.estimate(measure(tabs, truth, p, None, None), p, sigma)
    n = est.pursuits
    p2 = p.copy()
    p2[0] = 5.0  # the luminaire at (1, 1)
    calls = []
    orig = tabs.signed_table
    monkeypatch.setattr(tabs, "signed_table", lambda k, pw: calls.append(k) or orig(k, pw))
    meas = measure(tabs, truth, p2, None, None)
    sigma = np.full(12, 1e-6 * np.abs(meas).max())
    found = est.positions(est.update(meas, p2, sigma))
    assert {tuple(np.round(q, 6)) for q in found} == {tuple(np.round(q, 6)) for q in truth}
    assert est.pursuits == n
    seeing = {k for k, c in enumerate(tabs.cells) if 0 in c.leds}
    assert set(calls) <= seeing and len(seeing) < len(tabs.cells)


@pytest.mark.parametrize("recheck", [0, 1, 4])
def test_local_estimator_retries_a_persistent_misfit_every_recheck_plus_one_updates(recheck):
    """A PD reading no person explains (a spike at one PD) keeps cells above threshold with the same
    residual: no search while the residual is unchanged, one search at the update after ``recheck``
    updates without one (ages 1..recheck wait, recheck + 1 retries), the person kept throughout."""
    from isci.building.tiles import LocalEstimator, measure

    tabs = _small_tiles()
    p = np.full(12, 20.0)
    truth = np.array([[1.1, 1.1]])
    meas = measure(tabs, truth, p, None, None)
    sigma = np.full(12, 1e-3 * np.abs(meas).max())
    meas[11] += 5e-2 * np.abs(meas).max()  # 50 sigma at the PD of the far corner's luminaire
    est = LocalEstimator(tabs, 1e-3, recheck=recheck)
    est.estimate(meas, p, sigma)
    n0 = est.pursuits
    searched = []
    for u in range(1, 3 * (recheck + 1) + 1):
        n = est.pursuits
        found = est.positions(est.update(meas, p, sigma))
        searched.append(est.pursuits > n)
        assert any(np.allclose(q, truth[0]) for q in found)
    assert searched == [u % (recheck + 1) == 0 for u in range(1, 3 * (recheck + 1) + 1)]
    assert est.pursuits > n0


def test_estimated_day_takes_the_recheck_from_the_office_section(monkeypatch):
    import isci.building.sensed as sensed_mod

    class Stop(Exception):
        pass

    seen = {}

    def fake(*a, **kw):
        seen.update(kw)
        raise Stop

    monkeypatch.setattr(sensed_mod, "LocalEstimator", fake)
    d = _cut_office(duration_s=20.0, occupants=1, meetings=0, sensing="estimated", sensing_recheck_steps=7)
    with pytest.raises(Stop):
        run_day(scenario_from_dict(d), strategies=("personal_zones",))
    assert seen["recheck"] == 7


def test_estimated_day_reports_its_input_and_the_sensing():
    d = _cut_office(duration_s=300.0, occupants=3, arrival_mean_s=10.0, arrival_sd_s=1.0, meetings=0,
                    sensing="estimated")
    doc = run_day(scenario_from_dict(d))["day"]
    assert doc["sensing"] == "estimated" and doc["occupancy_input"].startswith("estimated")
    rep = doc["sensing_report"]
    for k in ("count_accuracy_pct", "count_error_mean", "error_mean_m", "error_p95_m", "found_pct",
              "phantoms_per_step", "tables_build_s", "table_classes", "recheck_steps"):
        assert k in rep["personal_zones"] or k in rep
    pz = rep["personal_zones"]
    assert 0.0 <= pz["count_accuracy_pct"] <= 100.0 and pz["person_steps"] > 0
    tr = pz["tracks"]  # what the controller saw: confirmed, filtered tracks
    assert 0.0 <= tr["count_accuracy_pct"] <= 100.0 and tr["person_steps"] == pz["person_steps"]
    assert tr["births"] >= tr["deaths"] >= 0
    assert 0.0 <= rep["paper_rule"]["presence_detected_pct"] <= 100.0
    assert set(doc["strategies"]) == {"fixed", "zone_occupancy", "paper_rule", "personal_zones"}


def test_zone_occupancy_on_a_hand_made_schedule_holds_15_minutes():
    from isci.building.schedule import Schedule

    sc = scenario_from_dict(small_office(duration_s=1800.0))
    fl = floor_from_scenario(sc)
    T = 1800
    xy = np.full((T, 1, 2), np.nan)
    xy[0:10, 0] = [1.0, 1.0]  # in the corner zone (x < 6 m, y < 4 m) for 10 s, then gone
    s = Schedule(np.arange(T, dtype=float), xy, np.where(np.isfinite(xy[:, :, 0]), 1, 0).astype(np.int8),
                 np.array([0]))
    tr = S.zone_occupancy(fl, s)
    zone, rect = S.zones(fl)
    assert len(rect) == 25 and np.all(np.bincount(zone) == 6)
    corner = zone[np.argmin(((fl.led_xy - [1.0, 1.0]) ** 2).sum(1))]
    p_on = S.fixed_power_w(fl, 500.0)
    lum = np.flatnonzero(zone == corner)
    # on from step 0 through step 9 + 900, off from step 910; every other zone always off
    assert list(tr.steps) == [0, 910]
    assert np.allclose(tr.powers_w[0, lum], p_on) and np.allclose(tr.powers_w[1], 0.0)
    assert np.allclose(np.delete(tr.powers_w[0], lum), 0.0)


def test_personal_zones_resolve_on_walking_start_and_stop():
    sc = load_scenario(OFFICE)
    fl = floor_from_scenario(sc)
    ctl = S.PersonalZones(fl)
    xy = np.array([[10.0, 9.0], [np.nan, np.nan]])
    assert ctl.step(xy) and ctl.solves == 1
    seated = ctl.powers_w.sum()
    assert not ctl.step(xy.copy())  # nothing changed
    moved = xy + [[0.3, 0.0], [0.0, 0.0]]  # 0.3 m in 1 s > 0.2 m/s: walking; < 0.5 m: no move trigger
    assert ctl.step(moved) and ctl.solves == 2
    assert ctl.powers_w.sum() < seated  # walking: 100 lx circulation disc only
    assert ctl.step(moved.copy()) and ctl.solves == 3  # stopped walking: task zones again
    assert ctl.powers_w.sum() == pytest.approx(seated, rel=0.05)
    arrived = moved.copy()
    arrived[1] = [20.0, 14.0]
    assert ctl.step(arrived)  # someone arrived


# ----------------------------------------------------------------------------- properties and edge cases
from hypothesis import given, settings, strategies as st  # noqa: E402


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(-5, 35), st.floats(-5, 25), st.floats(0.01, 3), st.floats(0.01, 3)),
                min_size=1, max_size=4))
def test_desk_rectangles_are_accepted_iff_inside_the_room(rects):
    d = office_dict()
    desks = [[x, y, x + w, y + h] for x, y, w, h in rects]
    d["office"]["desks_m"] = desks
    d["office"]["occupants"] = 1
    inside = [0 <= a <= 30 and 0 <= c <= 30 and 0 <= b <= 20 and 0 <= e <= 20 for a, b, c, e in desks]
    if all(inside):
        assert len(scenario_from_dict(d).office.desks_m) == len(desks)
    else:
        with pytest.raises(InputError) as e:
            scenario_from_dict(d)
        assert e.value.field == f"office.desks_m[{inside.index(False)}]"


def test_paper_rule_and_personal_zones_with_nobody_stay_at_p_min():
    from isci.building.schedule import Schedule

    sc = scenario_from_dict(small_office(occupants=0, meetings=0))
    fl = floor_from_scenario(sc)
    T = 600
    s = Schedule(np.arange(T, dtype=float), np.full((T, 0, 2), np.nan), np.zeros((T, 0), np.int8),
                 np.zeros(0, int))
    for fn in (S.paper_rule, S.personal_zones):
        tr = fn(fl, s)
        assert np.allclose(tr.powers_w, sc.leds.p_min_w)
    assert np.allclose(S.zone_occupancy(fl, s).powers_w, 0.0)


def test_isci_day_without_an_office_section_is_exit_2(capsys):
    assert main(["day", str(ROOT / "examples" / "komine2004.toml")]) == 2
    assert "office" in capsys.readouterr().err


def test_isci_day_default_scenario_is_the_embedded_office():
    from isci.cli.day import default_office

    assert default_office() == load_scenario(OFFICE)
