"""Trajectories: the representative story, random waypoint and CSV replay (isci.control.trajectory)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from isci.control import classify_regions
from isci.errors import InputError
from isci.scenario import default_scenario
from isci.system import System
from isci.control.trajectory import TrajectoryData, door_point, generate_trajectory, load_csv_trajectory


@pytest.fixture(scope="module")
def system():
    sc = default_scenario().with_overrides({"receiver.grid_spacing_m": 0.25})
    return System(sc)


def _step_lengths(tr):
    d = np.diff(tr.xy, axis=0)
    return np.hypot(d[:, 0], d[:, 1])


def test_representative_story(system):
    sc = system.scenario
    t = sc.trajectory
    tr = generate_trajectory(system, np.random.default_rng(1))
    assert tr.kind == "representative"
    assert np.allclose(np.diff(tr.t_s), t.dt_s)
    occ = tr.occupied
    # empty before and after, one contiguous visit
    assert not occ[: int(t.empty_before_s / t.dt_s) - 1].any()
    assert not occ[-int(t.empty_after_s / t.dt_s) + 1:].any()
    idx = np.flatnonzero(occ)
    assert np.all(np.diff(idx) == 1)
    # enters and leaves at the door
    door = door_point(sc)
    assert np.hypot(*(tr.xy[idx[0]] - door)) <= t.walk_speed_m_s * t.dt_s + 1e-9
    assert np.hypot(*(tr.xy[idx[-1]] - door)) <= t.walk_speed_m_s * t.dt_s + 1e-9
    # never faster than the walking speed
    steps = _step_lengths(tr)[occ[1:] & occ[:-1]]
    assert steps.max() <= t.walk_speed_m_s * t.dt_s * (1 + 1e-9)
    region = classify_regions(system.regions, tr.xy)
    # wander stays in the non-activity area, dwell in W at one point for dwell_s
    assert set(region[tr.phase == "wander"]) == {"non_activity"}
    dwell = tr.phase == "dwell"
    assert set(region[dwell]) == {"activity"}
    assert np.ptp(tr.xy[dwell], axis=0).max() == 0.0
    assert abs(dwell.sum() * t.dt_s - t.dwell_s) <= t.dt_s + 1e-9
    assert abs((tr.phase == "wander").sum() * t.dt_s - (t.wander_s + t.wander_back_s)) <= 2 * t.dt_s + 1e-9
    # the story order
    order = [p for k, p in enumerate(tr.phase) if k == 0 or tr.phase[k - 1] != p]
    assert order == ["empty", "enter", "wander", "approach", "dwell", "depart", "wander", "exit", "empty"]


def test_seeded_and_reproducible(system):
    a = generate_trajectory(system, np.random.default_rng(5))
    b = generate_trajectory(system, np.random.default_rng(5))
    c = generate_trajectory(system, np.random.default_rng(6))
    np.testing.assert_array_equal(a.xy, b.xy)
    assert len(a) != len(c) or not np.array_equal(a.xy, c.xy, equal_nan=True)
    # default stream: scenario.rng("trajectory")
    d = generate_trajectory(system)
    e = generate_trajectory(system, system.scenario.rng("trajectory"))
    np.testing.assert_array_equal(d.xy, e.xy)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_rwp_stays_in_room_and_speed_range(system, seed):
    sc = system.scenario
    t = sc.trajectory
    tr = generate_trajectory(system, np.random.default_rng(seed), kind="rwp")
    assert abs(len(tr) * t.dt_s - t.duration_s) <= t.dt_s + 1e-9
    occ = tr.occupied
    margin = 0.5 * max(sc.user.width_m, sc.user.depth_m)
    p = tr.xy[occ]
    assert (p >= margin - 1e-9).all() and (p[:, 0] <= sc.room.length_m - margin + 1e-9).all()
    assert (p[:, 1] <= sc.room.width_m - margin + 1e-9).all()
    steps = _step_lengths(tr)[occ[1:] & occ[:-1]]
    assert steps.max() <= t.speed_max_m_s * t.dt_s * (1 + 1e-9)
    entries = np.count_nonzero(occ[1:] & ~occ[:-1]) + int(occ[0])
    assert entries == t.visits


def test_csv_roundtrip_and_empty_cells(system, tmp_path):
    tr = generate_trajectory(system, np.random.default_rng(2))
    f = tmp_path / "track.csv"
    tr.to_csv(f)
    back = load_csv_trajectory(f, system.scenario.room)
    np.testing.assert_array_equal(back.t_s, tr.t_s)
    np.testing.assert_array_equal(back.xy, tr.xy)
    np.testing.assert_array_equal(back.occupied, tr.occupied)
    g = tmp_path / "hand.csv"
    g.write_text("t,x,y\n0,,\n0.5,1.0,2.0\n1.0,1.5,2.0\n")
    h = load_csv_trajectory(g)
    assert h.occupied.tolist() == [False, True, True]
    assert h.durations_s.tolist() == [0.5, 0.5, 0.5]


@pytest.mark.parametrize("text, rule", [
    ("0,1,1\n0,1,1\n", "strictly increasing"),
    ("0,1,\n", "both given"),
    ("0,9,1\n", "inside the room"),
    ("0,1,1\nx,1,1\n", "numbers"),
    ("t,x,y\n", "no t,x,y rows"),
])
def test_csv_bad_input(system, tmp_path, text, rule):
    f = tmp_path / "bad.csv"
    f.write_text(text)
    with pytest.raises(InputError, match=rule):
        load_csv_trajectory(f, system.scenario.room)


def test_csv_missing_file():
    with pytest.raises(InputError, match="file not found"):
        load_csv_trajectory("/nonexistent/track.csv")


def test_rwp_bad_duration(system):
    sys2 = System(system.scenario.with_overrides({"trajectory.duration_s": 5.0, "trajectory.absence_s": 10.0,
                                                  "receiver.grid_spacing_m": 0.5}))
    with pytest.raises(InputError, match="duration_s"):
        generate_trajectory(sys2, np.random.default_rng(0), kind="rwp")


def test_lengths_must_agree():
    with pytest.raises(InputError):
        TrajectoryData(np.arange(3.0), np.zeros((2, 2)), np.array(["a"] * 3), "csv", 1.0)


@settings(max_examples=12, deadline=None)
@given(wall=st.sampled_from(["x0", "x1", "y0", "y1"]), offset=st.floats(0.0, 5.0), seed=st.integers(0, 1000))
def test_representative_any_door(system, wall, offset, seed):
    """Any door position: start and end at the door, wander only in the non-activity area."""
    sys2 = System(system.scenario.with_overrides({"trajectory.door_wall": wall, "trajectory.door_offset_m": offset,
                                                  "receiver.grid_spacing_m": 0.5}))
    tr = generate_trajectory(sys2, np.random.default_rng(seed))
    idx = np.flatnonzero(tr.occupied)
    door = door_point(sys2.scenario)
    v_dt = sys2.scenario.trajectory.walk_speed_m_s * sys2.scenario.trajectory.dt_s
    assert np.hypot(*(tr.xy[idx[0]] - door)) <= v_dt + 1e-9
    assert np.hypot(*(tr.xy[idx[-1]] - door)) <= v_dt + 1e-9
    assert set(classify_regions(sys2.regions, tr.xy)[tr.phase == "wander"]) == {"non_activity"}
