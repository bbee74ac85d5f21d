"""Several occupants (issue 11): walkers, CSV, tracker, union / personal-zone problems, closed loop."""

from __future__ import annotations

import numpy as np
import pytest

from isci.control.multi import Tracker, generate_walkers, load_csv_occupants, simulate_occupants
from isci.errors import InputError
from isci.optimize.constraint_generation import max_violation
from isci.optimize.zones import personal_zone_problem, union_modes, union_problem
from isci.scenario import default_scenario
from isci.system import System


@pytest.fixture(scope="module")
def system():
    return System(default_scenario())


def test_csv_duplicate_id_is_input_error(tmp_path, system):
    f = tmp_path / "occ.csv"
    f.write_text("t_s,id,x_m,y_m\n0,a,1,1\n0,b,2,2\n0.5,a,1.1,1\n0.5,a,3,3\n")
    with pytest.raises(InputError, match="duplicated id"):
        load_csv_occupants(f, system.scenario.room)
    f.write_text("t_s,id,x_m,y_m,posture\n0,a,1,1,sitting\n0,b,2,2\n0.5,a,1.1,1\n")
    tr = load_csv_occupants(f, system.scenario.room)
    assert tr.xy.shape == (2, 2, 2) and tr.sitting[0, 0] and not tr.present[1, 1]
    f.write_text("t_s,id,x_m,y_m\n0,a,9,1\n")
    with pytest.raises(InputError):
        load_csv_occupants(f, system.scenario.room)


def test_cli_walkers_that_do_not_fit(tmp_path, capsys):
    from isci.cli import main

    sc = default_scenario().to_dict()
    sc.setdefault("occupants", {}).update({"walkers": 16, "sit_width_m": 1.0, "sit_depth_m": 1.0})
    import tomli_w

    f = tmp_path / "small.toml"
    f.write_text(tomli_w.dumps(sc))
    assert main(["locate", str(f), "--positions", "2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "occupants.walkers" in err[0]


def test_walker_seeds_are_independent(system):
    a = generate_walkers(System(system.scenario.with_overrides({"occupants.seeds": [1, 2, 3]})))
    b = generate_walkers(System(system.scenario.with_overrides({"occupants.seeds": [1, 9, 3]})))
    assert np.array_equal(a.xy[:, 0], b.xy[:, 0], equal_nan=True)
    assert np.array_equal(a.xy[:, 2], b.xy[:, 2], equal_nan=True)
    assert not np.array_equal(a.xy[:, 1], b.xy[:, 1], equal_nan=True)
    # every walker enters and leaves at the door and stays inside the room
    L, W = system.scenario.room.length_m, system.scenario.room.width_m
    p = a.xy[a.present]
    assert (p[:, 0] >= 0).all() and (p[:, 0] <= L).all() and (p[:, 1] >= 0).all() and (p[:, 1] <= W).all()


def test_tracker_keeps_identity_through_a_crossing():
    tr = Tracker(gate_m=0.5, confirm_hits=2, delete_misses=3)
    t = np.arange(40) * 0.5
    a = np.column_stack([0.5 + 0.1 * t, np.full_like(t, 2.5)])  # left -> right
    b = np.column_stack([2.5 + 0 * t, 0.5 + 0.1 * t])  # bottom -> top, crossing at (2.5, 2.5)
    ids = []
    for k in range(len(t)):
        i, pos = tr.update(np.vstack([a[k], b[k]]), 0.5)
        if len(i) == 2:
            order = np.argsort(np.hypot(*(pos - a[k]).T))
            ids.append(tuple(i[order]))
    assert len(set(ids)) == 1  # the same track follows the same walker before and after the crossing


def test_union_problems(system):
    res = union_modes(system)
    assert all(r.status == "optimal" for r in res.values())
    both = union_problem(system, True, True)
    assert max_violation(both, res[(True, True)].powers_w) <= 1e-6
    # the 'both' solution also satisfies the enhanced rows over W
    enh = union_problem(system, False, True)
    assert max_violation(enh, res[(True, True)].powers_w) <= 1e-6


def test_personal_zone_rows(system):
    o = system.scenario.occupants
    prob = personal_zone_problem(system, [(1.0, 1.0), (4.0, 4.0)])
    n_rows = sum(b.A.shape[0] for b in prob.blocks if b.name == "illuminance")
    assert n_rows == len(system.xy)  # task + band + background tile the plane once
    task = prob.blocks[0]
    d = np.min(np.hypot(task.xy[:, None, 0] - np.array([1.0, 4.0]), task.xy[:, None, 1] - np.array([1.0, 4.0])),
               axis=1)
    assert (d <= o.zone_radius_m).all() and task.lo == o.zone_task_lx


def test_short_closed_loop_runs(system):
    from isci.sensing import SensingModel

    sc = system.scenario.with_overrides({"sensing.features": "per-led", "occupants.duration_s": 20.0,
                                         "occupants.enter_window_s": 0.0, "occupants.walkers": 2,
                                         "occupants.sit_probability": 0.0})
    sy = System(sc)
    model = SensingModel(sy)
    tr = generate_walkers(sy)
    run = simulate_occupants(sy, tr, "union", model)
    s = run.summary
    assert s["steps"] == len(tr) and 0 <= s["illuminance_compliance_pct"] <= 100
    assert set(s["gospa_m"]) >= {"mean", "p95", "c_m", "p", "alpha"}
    fixed = simulate_occupants(sy, tr, "fixed", model)
    assert fixed.summary["energy_j"] == pytest.approx(fixed.summary["fixed_energy_j"])


def test_cli_reproduce_occupants(tmp_path):
    import json

    from isci.cli import main

    sc = default_scenario().with_overrides({"occupants.duration_s": 15.0, "occupants.enter_window_s": 0.0,
                                            "occupants.sit_probability": 0.0})
    f = tmp_path / "s.toml"
    sc.to_toml(f)
    out = tmp_path / "out"
    assert main(["reproduce", str(f), "--occupants", "2", "--no-figures", "--out", str(out)]) == 0
    rep = json.loads((out / "report.json").read_text())
    occ = rep["occupants"]
    assert occ["walkers"] == 2 and set(occ["runs"]) == {"union", "personal", "single", "fixed"}
    for r in occ["runs"].values():
        assert r["energy_j"] > 0 and "illuminance_compliance_pct" in r
    assert "trajectory" in rep  # the paper reproduction is still there


def test_personal_zones_warm_start_equals_cold_solve(system):
    """The warm-started constraint generation gives the cold solve_problem's optimum (and fallback).

    A short walk of four people ending with one at the wall (0.2, 1.5) m, where the zones
    cannot all be met (500 lx at the wall disc vs 1500 lx under the LEDs): the fallback's
    minimum-violation s* and its total power must match the cold path as well.
    """
    from isci.optimize.modes import solve_problem
    from isci.optimize.zones import PersonalZones

    start = np.array([[1.5, 1.5], [2.4, 4.5], [2.8, 2.1], [3.4, 0.8]])
    end = np.array([[0.2, 1.5], [2.4, 4.5], [2.8, 2.1], [3.4, 0.8]])
    warm, cold = PersonalZones(system), PersonalZones(system, warm=False)
    seen = set()
    for f in np.linspace(0.0, 1.0, 6):
        X = (1 - f) * start + f * end
        a, b = warm.powers(X), cold.powers(X)
        assert a.status == b.status
        assert a.total_power_w == pytest.approx(b.total_power_w, rel=1e-7, abs=1e-6)
        prob = personal_zone_problem(system, np.round(X / 0.1) * 0.1)
        assert max_violation(prob, a.powers_w) <= b.max_violation + 1e-7
        if a.fallback:
            s_w = a.diagnosis["fallback"]["max_relative_violation"]
            assert s_w == pytest.approx(b.diagnosis["fallback"]["max_relative_violation"], rel=1e-6, abs=1e-9)
        seen.add(a.status)
    assert seen == {"optimal", "infeasible"} and warm.warm_solves == 6
    assert solve_problem(personal_zone_problem(system, end), "personal").status == "infeasible"


def test_personal_zone_rows_left_out_hold_for_every_admissible_power(system):
    """The warm path checks only the rows some power vector of the box can violate.

    Its zone bounds equal those of personal_zone_problem (computed there on the full grid);
    every row it leaves out holds at the box corner p_min (lower bounds; E >= 0, so at every
    admissible p) or cannot exceed zone_max at p_max (upper bounds), with the stated margin.
    """
    from isci.optimize.zones import PersonalZones

    z = PersonalZones(system)
    o = system.scenario.occupants
    E = system.illum_per_w
    assert np.all(E >= 0)
    p_lo = np.full(system.n_leds, system.scenario.leds.p_min_w)
    p_hi = np.full(system.n_leds, system.scenario.leds.p_max_w)
    rng = np.random.default_rng(3)
    for k in range(12):
        X = np.round(rng.uniform(-0.2, 5.2, size=(1 + k % 5, 2)) / 0.1) * 0.1
        prob = personal_zone_problem(system, X)
        lo = np.full(len(system.xy), np.nan)
        task = np.zeros(len(system.xy), bool)
        key = system.xy[:, 0] * 1e4 + system.xy[:, 1]  # one number per grid point (x steps >> room width)
        for b in prob.blocks:  # the problem's blocks by their points (task, band, rest)
            i = np.flatnonzero(np.isin(key, b.xy[:, 0] * 1e4 + b.xy[:, 1]))
            lo[i] = b.lo
            if b.hi is not None:
                task[i] = True
        rw = z._rows(X)
        assert np.array_equal(rw.lo, lo[rw.RL])
        out = np.setdiff1d(np.arange(len(lo)), rw.RL)
        assert np.all(E[out] @ p_lo >= lo[out] * (1 + 1e-6))
        assert set(rw.RH) <= set(np.flatnonzero(task))
        out_h = np.setdiff1d(np.flatnonzero(task), rw.RH)
        assert np.all(E[out_h] @ p_hi <= o.zone_max_lx * (1 - 1e-6))


def test_personal_zones_warm_start_on_a_random_walk(system):
    """Warm vs cold on a random walk of four people (0.3 m per step, about half infeasible)."""
    from isci.optimize.zones import PersonalZones

    warm, cold = PersonalZones(system), PersonalZones(system, warm=False)
    rng = np.random.default_rng(7)
    X = rng.uniform(0.5, 4.5, size=(4, 2))
    v = rng.normal(size=(4, 2))
    v *= 0.3 / np.linalg.norm(v, axis=1, keepdims=True)
    statuses = []
    for _ in range(14):
        X = X + v
        for ax in (0, 1):
            out = (X[:, ax] < 0.2) | (X[:, ax] > 4.8)
            v[out, ax] *= -1
            X[:, ax] = np.clip(X[:, ax], 0.2, 4.8)
        a, b = warm.powers(X), cold.powers(X)
        assert a.status == b.status
        assert a.total_power_w == pytest.approx(b.total_power_w, rel=1e-7, abs=1e-6)
        if a.fallback:
            assert a.diagnosis["fallback"]["max_relative_violation"] == pytest.approx(
                b.diagnosis["fallback"]["max_relative_violation"], rel=1e-6, abs=1e-9)
        statuses.append(a.status)
    assert {"optimal", "infeasible"} <= set(statuses) and warm.warm_solves == 14
