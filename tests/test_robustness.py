"""Issue 10: fault models, robust sensing, safeguarded controller, `isci faults` (short seeded runs)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from isci.cli import main
from isci.errors import InputError
from isci.scenario import Fault, default_scenario, scenario_from_dict
from isci.system import System

FAST = {"trajectory.wander_s": 8.0, "trajectory.dwell_s": 6.0, "trajectory.wander_back_s": 6.0}


@pytest.fixture(scope="module")
def stack():
    from isci.optimize import solve_modes
    from isci.sensing import SensingModel

    system = System(default_scenario().with_overrides(FAST))
    return system, SensingModel(system), solve_modes(system)


@pytest.fixture(scope="module")
def paper_stack():
    """The default (paper) scenario, as must-hold 1 states it."""
    from isci.optimize import solve_modes
    from isci.sensing import SensingModel

    system = System(default_scenario())
    return system, SensingModel(system), solve_modes(system)


@pytest.fixture(scope="module")
def paper_healthy(paper_stack):
    return _sim(paper_stack, [])


def _sim(stack, faults, policy="safeguarded", seed=1, control=None):
    from isci.control.simulation import simulate

    system, sensing, modes = stack
    return simulate(system, sensing=sensing, modes=modes, faults=faults, policy=policy, control=control,
                    rng=np.random.default_rng(seed), fault_rng=np.random.default_rng(seed + 1))


# ---------------------------------------------------------------- fault models (hand values)
def test_fault_models_hand_values(stack):
    from isci.faults import FaultSet

    system, sensing, _ = stack
    t = np.arange(0, 10, 0.1)
    fs = FaultSet([Fault(kind="led_depreciation", target=2, start_s=2.0, ramp_s=4.0, output_pct=70.0),
                   Fault(kind="led_dead", target=0, start_s=1.0),
                   Fault(kind="pd_gain", target=1, start_s=5.0, gain_pct=-20.0),
                   Fault(kind="pd_offset", target=2, start_s=5.0, offset_w=1e-6, ramp_s=2.0)], sensing, t)
    p = np.full(8, 40.0)
    k = int(np.argmin(np.abs(t - 4.0)))  # halfway through the depreciation ramp: 85 %
    a = fs.led_output(k, p)
    assert a[0] == 0.0 and a[2] == pytest.approx(40.0 * 0.85) and a[1] == 40.0
    k = int(np.argmin(np.abs(t - 6.0)))  # offset halfway, gain stepped
    r = fs.pd_reading(k, np.full(8, 1e-4), np.full(8, 1e-9))
    assert r[1] == pytest.approx(0.8e-4) and r[2] == pytest.approx(1e-4 + 0.5e-6) and r[0] == 1e-4


def test_ambient_coupling_uniform_hand_formula(stack):
    """Uniform ambient E lx: A_j = rho E / (pi eta) A_k A_s sum_k b_kj (first-order floor reflection)."""
    from isci.faults import ambient_pd_gain

    system, sensing, _ = stack
    sc = system.scenario
    eta = sc.leds.eta_lm_per_w
    g = ambient_pd_gain(sensing, "uniform", 2.0)
    ref = sc.sensing.floor_reflectivity / (np.pi * eta) * sensing.grid.area_m2 * sc.sensing.area_m2 * sensing.b.sum(0)
    np.testing.assert_allclose(g, ref, rtol=1e-12)
    assert (ambient_pd_gain(sensing, "x0", 1.0) < g).all()


# ---------------------------------------------------------------- bad input (must-hold 4)
@pytest.mark.parametrize("faults,field", [
    ([{"kind": "bogus", "target": 1}], "faults[0].kind"),
    ([{"kind": "pd_dead", "target": 8}], "faults[0].target"),
    ([{"kind": "led_stuck", "target": 99}], "faults[0].target"),
    ([{"kind": "pd_dead"}], "faults[0].target"),
])
def test_bad_fault_sections(faults, field):
    d = default_scenario().to_dict()
    d["faults"] = faults
    with pytest.raises(InputError) as e:
        scenario_from_dict(d)
    assert e.value.field == field


@pytest.mark.parametrize("key", ["hold_s", "fade_up_s", "fade_down_s", "hysteresis_s"])
def test_negative_times_rejected(key):
    d = default_scenario().to_dict()
    d["control"] = {key: -1.0}
    with pytest.raises(InputError) as e:
        scenario_from_dict(d)
    assert e.value.field == f"control.{key}"


def test_fault_start_outside_trajectory(stack):
    with pytest.raises(InputError) as e:
        _sim(stack, [Fault(kind="pd_dead", target=0, start_s=1e5)])
    assert e.value.field == "faults[0].start_s"


@pytest.mark.parametrize("arg,field", [("nope:1", "--fault[0]"), ("pd_dead:9", "--fault[0].target"),
                                       ("pd_gain:1,gain_pct=abc", "--fault[0].gain_pct"),
                                       ("pd_dead:1,start_s=99999", "--fault[0].start_s")])
def test_cli_bad_fault_exit_2(arg, field, tmp_path, capsys):
    js = tmp_path / "f.json"
    assert main(["faults", "--fault", arg, "--json", str(js)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and field in err and not js.exists()


# ---------------------------------------------------------------- healthy and paper path
def test_paper_path_unchanged_without_faults(stack):
    """No faults + paper policy = the paper loop (bit-identical to before issue 10)."""
    a = _sim(stack, [], policy="paper")
    from isci.control.simulation import simulate

    system, sensing, modes = stack
    b = simulate(system, sensing=sensing, modes=modes, rng=np.random.default_rng(1))
    assert a.summary == b.summary


def test_safeguarded_healthy_run(stack):
    r = _sim(stack, [])
    s = r.summary
    assert s["false_vacancy_steps"] == 0 and s["events"] == [] and s["false_alarms"] == 0
    assert s["error_m"]["mean"] < 0.1


# ---------------------------------------------------------------- PD faults flagged with class (must-hold 1/3)
@pytest.mark.parametrize("fault,cls", [
    (dict(kind="pd_dead"), "dead"),
    (dict(kind="pd_stuck"), "stuck"),
    (dict(kind="pd_gain", gain_pct=20.0), "drift"),
    (dict(kind="pd_gain", gain_pct=-20.0), "drift"),
    (dict(kind="pd_offset", offset_w=2e-5), "drift"),
])
def test_pd_fault_flagged_within_5s_and_excluded(paper_stack, paper_healthy, fault, cls):
    f = Fault(target=3, start_s=10.0, **fault)
    r = _sim(paper_stack, [f])
    ev = [e for e in r.summary["events"] if e.get("pd") == 3]
    assert ev and ev[0]["class"] == cls and 0 <= ev[0]["t_s"] - 10.0 <= 5.0
    assert all(e.get("pd") == 3 for e in r.summary["events"])  # no healthy PD flagged
    assert r.summary["false_vacancy_steps"] == 0
    assert r.summary["error_m"]["mean"] <= 2 * paper_healthy.summary["error_m"]["mean"]
    tl = r.timeline
    assert tl["excluded_pds"][-1, 3] and tl["excluded_pds"][-1].sum() == 1


@pytest.mark.parametrize("kind,cls", [("led_dead", "dead"), ("led_stuck", "stuck")])
def test_led_not_following_command_flagged_and_modes_resolved(paper_stack, paper_healthy, kind, cls):
    """An LED that dies (or sticks, seen at the next command change) is flagged with its class
    from the PD readings alone, the modes are re-solved without it, and nobody loses light."""
    r = _sim(paper_stack, [Fault(kind=kind, target=1, start_s=10.0)])
    ev = [e for e in r.summary["events"] if "led" in e]
    assert ev and ev[0]["led"] == 1 and ev[0]["class"] == cls
    assert not any("pd" in e for e in r.summary["events"])
    assert r.summary["false_vacancy_steps"] == 0
    assert r.summary["error_m"]["mean"] <= 2 * paper_healthy.summary["error_m"]["mean"]
    ctl = r.controller
    assert set(ctl.resolved) == {"uniformity", "enhanced"}
    if kind == "led_dead":  # the re-solved modes command nothing useful from the dead LED
        assert ctl.ref.led_fixed[1] == 0.0


def test_ambient_step_rejected_by_common_mode(stack):
    """A uniform ambient step is a common-mode change: no false vacancy, no flag, error as healthy."""
    r = _sim(stack, [Fault(kind="ambient_step", start_s=6.0, lx=200.0, region="uniform")])
    h = _sim(stack, [])
    assert r.summary["false_vacancy_steps"] == 0 and r.summary["events"] == []
    assert r.summary["error_m"]["mean"] <= 1.01 * h.summary["error_m"]["mean"]


# ---------------------------------------------------------------- health monitor: one healthy hour
def test_health_monitor_one_hour_healthy_no_flag(stack):
    """36,000 samples (1 h at 0.1 s) of healthy empty-room readings through the safeguarded
    controller's sensing: no PD is flagged and the false-alarm rate stays near alpha."""
    from isci.control.raw_loop import _noise_consts
    from isci.control.safeguarded import SafeController

    system, sensing, modes = stack
    ctl = SafeController(system, sensing, modes)
    G = sensing.empty_gain
    c0, c1, R = _noise_consts(sensing)
    rng = np.random.default_rng(12345)
    T = 36_000
    rx = ctl.powers_w @ G
    sig = np.sqrt(c0 + c1 * rx) / R
    r = rx[None, :] + sig[None, :] * rng.standard_normal((T, len(rx)))
    det = 0
    for k in range(T):
        det += ctl.step(r[k], 0.1 * k).detected
    assert not ctl.health.flagged.any() and not ctl.led.flagged.any()
    assert det / T <= 3e-3  # nominal alpha = 1e-3 (binomial: mean 36, sd 6)


# ---------------------------------------------------------------- a person standing still is not absorbed
def test_standing_person_not_absorbed_one_hour(stack):
    """A person standing still for one hour (36,000 samples, noise-free apart from the PD noise):
    still detected and located on the last sample as on the first."""
    from isci.control.raw_loop import _noise_consts
    from isci.control.safeguarded import SafeController

    system, sensing, modes = stack
    ctl = SafeController(system, sensing, modes)
    G = sensing.empty_gain
    c0, c1, R = _noise_consts(sensing)
    rng = np.random.default_rng(7)
    x = system.regions.mic.center + np.array([0.03, -0.02])
    D = sensing.change_at(x)
    first = last = None
    for k in range(36_000):
        p = ctl.powers_w
        rx = p @ (G + D)
        d = ctl.step(rx + np.sqrt(c0 + c1 * rx) / R * rng.standard_normal(len(rx)), 0.1 * k)
        if k == 20:
            first = d
        last = d
    assert first.detected and last.detected and last.mode == "enhanced"
    assert np.hypot(*(last.tracked_xy - x)) < 0.15


# ---------------------------------------------------------------- exact sensing during fades
def test_fingerprints_exact_at_intermediate_powers(stack):
    """F(a) = D a for any power vector: a noise-free reading at a candidate under a power vector
    halfway through a fade is located exactly at that candidate."""
    from isci.sensing.robust import RobustMatcher

    system, sensing, modes = stack
    rm = RobustMatcher(sensing, "planar")
    a = 0.37 * modes["no_user"].powers_w + 0.63 * modes["enhanced"].powers_w
    rng = np.random.default_rng(0)
    keep = np.ones(sensing.N, bool)
    for k in rng.choice(sensing.K, 30, replace=False):
        y = a @ sensing.D[k]
        m = rm.match(y, a, keep)
        assert m.detected and m.index == k
        np.testing.assert_allclose(rm.signatures(a)[k], np.einsum("i,ij->j", a, sensing.D[k]), rtol=1e-12)


def test_fade_is_linear_ramp_with_dali_time(stack):
    from isci.control.safeguarded import SafeController

    system, sensing, modes = stack
    ctl = SafeController(system, sensing, modes)
    ctl.t_prev = 0.0
    ctl._set_target("enhanced", 0.0)
    p0, p1 = modes["no_user"].powers_w, modes["enhanced"].powers_w
    ctl._advance_fade(0.0, 0.1)  # 0.1 s of the 0.7 s fade-up
    np.testing.assert_allclose(ctl.powers_w, p0 + (p1 - p0) / 7, rtol=1e-12)
    ctl._advance_fade(0.6, 0.1)
    np.testing.assert_allclose(ctl.powers_w, p1)


# ---------------------------------------------------------------- hold, hysteresis, tracker
def test_vacancy_hold_and_boundary_hysteresis(stack):
    from isci.control.safeguarded import SafeController

    system, sensing, modes = stack
    ctl = SafeController(system, sensing, modes)
    mic = system.regions.mic
    c = mic.center
    u = np.array([1.0, 0.0])
    inside = c + u * (mic.radius - 0.01)
    just_out = c + u * (mic.radius + 0.05)   # within the 0.1 m hysteresis
    far_out = c + u * (mic.radius + 0.2)
    assert ctl.region_of(*just_out, current="activity") == "activity"
    assert ctl.region_of(*just_out, current="non_activity") == "non_activity"
    assert ctl.region_of(*inside, current="non_activity") == "activity"
    assert ctl.region_of(*far_out, current="activity") in ("non_activity", "outside")


def test_tracker_rejects_single_outlier():
    from isci.control.tracker import AlphaBetaTracker

    tr = AlphaBetaTracker()
    for k in range(10):
        x = tr.update(np.array([1.0 + 0.05 * k, 2.0]), 0.1)
    x_out = tr.update(np.array([4.0, 0.5]), 0.1)  # a multi-metre outlier
    assert np.hypot(*(x_out - np.array([1.5, 2.0]))) < 0.1
    for _ in range(4):  # the person really moved: re-acquired after reacquire_steps
        x = tr.update(np.array([4.0, 0.5]), 0.1)
    np.testing.assert_allclose(x, [4.0, 0.5])


# ---------------------------------------------------------------- state save / restore (for issue 14)
def _two_controllers_and_readings(stack, seed):
    """Two safeguarded controllers of the stack and ``reading(ctl, k)``: one noisy sample (N,) W
    under ``ctl``'s powers at step k, the room empty up to step 20, then a person at the MIC."""
    from isci.control.raw_loop import _noise_consts
    from isci.control.safeguarded import SafeController

    system, sensing, modes = stack
    a, b = SafeController(system, sensing, modes), SafeController(system, sensing, modes)
    G = sensing.empty_gain
    c0, c1, R = _noise_consts(sensing)
    rng = np.random.default_rng(seed)
    D = sensing.change_at(system.regions.mic.center)

    def reading(ctl, k):
        rx = ctl.powers_w @ (G + (D if k > 20 else 0 * G))
        return rx + np.sqrt(c0 + c1 * rx) / R * rng.standard_normal(len(rx))

    return a, b, reading


def test_state_dict_round_trip(stack):
    a, b, reading = _two_controllers_and_readings(stack, 3)
    for k in range(60):
        a.step(reading(a, k), 0.1 * k)
    s = json.loads(json.dumps(a.state_dict()))
    b.load_state_dict(s)
    for k in range(60, 80):
        r = reading(a, k)
        da, db = a.step(r, 0.1 * k), b.step(r, 0.1 * k)
        assert da.mode == db.mode and np.array_equal(da.powers_w, db.powers_w)


# ---------------------------------------------------------------- isci faults JSON (must-hold 5)
def test_cli_faults_json_schema(tmp_path, capsys):
    sc = default_scenario().with_overrides(dict(FAST, **{"receiver.grid_spacing_m": 0.1}))
    f = tmp_path / "s.toml"
    sc.to_toml(f)
    js = tmp_path / "f.json"
    assert main(["faults", str(f), "--fault", "pd_dead:2,start_s=5", "--empty-s", "10", "--json", str(js)]) == 0
    d = json.loads(js.read_text())
    assert set(d) == {"scenario", "faults"}
    cases = [d["faults"]["healthy"]] + d["faults"]["cases"]
    from isci.scenario import FAULT_KINDS

    for c in cases:
        assert {"fault", "target", "false_vacancy_pct", "false_alarm_pct", "detection_delay_s", "flagged",
                "error_m", "compliance_pct", "energy_j"} <= set(c)
        assert set(c["error_m"]) == {"mean", "median", "p95", "max"}
    assert d["faults"]["cases"][0]["fault"] in FAULT_KINDS and d["faults"]["cases"][0]["flagged"]
    assert "pd_dead" in capsys.readouterr().out


# ---------------------------------------------------------------- PD offset next to a person standing still
def test_pd_offset_beside_still_person_flagged_error_bounded(stack):
    """A person standing still next to PD1 (the study's still position 1, 0.045 m off the
    candidate grid: the table's own mismatch there is ~4e4 per degree of freedom, far above
    the noise) and a 2e-5 W offset on PD1 from 5 s: the step marks PD1 and leaving it out
    brings the loss back to its pre-step level, so PD1 is flagged (class drift) within 5 s,
    no other PD is, and the error stays <= 2x the healthy run's (it was 0.61 m mean, 13x)."""
    from isci.control.simulation import simulate
    from isci.control.trajectory import TrajectoryData

    system, sensing, modes = stack
    T, dt = 150, 0.1
    q = np.array([2.0722, 3.7111])
    tr = TrajectoryData(np.arange(T) * dt, np.tile(q, (T, 1)), np.full(T, "still"), "still", dt)

    def run(faults):
        return simulate(system, tr, sensing=sensing, modes=modes, faults=faults, policy="safeguarded",
                        rng=np.random.default_rng(3), fault_rng=np.random.default_rng(4))

    h = run([])
    r = run([Fault(kind="pd_offset", target=1, start_s=5.0, offset_w=2e-5)])
    ev = r.summary["events"]
    assert ev and all(e.get("pd") == 1 for e in ev) and ev[0]["class"] == "drift"
    assert 0.0 <= ev[0]["t_s"] - 5.0 <= 5.0
    assert r.summary["false_vacancy_steps"] == 0
    assert np.nanmean(r.timeline["error_m"]) <= 2 * np.nanmean(h.timeline["error_m"]) + 1e-9


# ---------------------------------------------------------------- LED depreciation while occupied (tracked)
def test_led_depreciation_while_occupied_tracked(paper_stack, paper_healthy):
    """LED1 (the LED that carries the enhanced mode, 80 W) loses 30 % of its output over 60 s
    while a person walks (the matrix case, 98.5 % common mode at the PDs, so the projection
    hides it and the LED monitor does not see it): with the LED output tracking
    (`[control] led_gain_tracking`, on by default) the factors tracked from the
    post-match residual of the moving person keep the common-mode-free part of the reference
    within half of the untracked drift, nobody loses light, and the walk's mean error stays
    <= 2x healthy (it was 0.33 m, 5.7x, without the tracking)."""
    system, sensing, modes = paper_stack
    on = system.scenario.control
    assert on.led_gain_tracking  # the default
    healthy = _sim(paper_stack, [], control=on)
    # the tracking itself flags nothing in the healthy walk (a wandering factor once made the
    # LED monitor flag a healthy LED1 'stuck' at a command change)
    assert healthy.summary["events"] == [] and healthy.summary["false_vacancy_steps"] == 0
    assert healthy.summary["error_m"]["mean"] <= 1.2 * paper_healthy.summary["error_m"]["mean"]
    r = _sim(paper_stack, [Fault(kind="led_depreciation", target=1, start_s=10.0, output_pct=70.0, ramp_s=60.0)],
             control=on)
    assert r.summary["false_vacancy_steps"] == 0
    assert r.summary["error_m"]["mean"] <= 2 * paper_healthy.summary["error_m"]["mean"]
    ctl = r.controller
    p = ctl.powers_w
    a_true = p * np.where(np.arange(sensing.M) == 1, 0.7, 1.0)  # the ramp has ended (70 s)
    keep = ctl.health.keep
    _, w, P, *_ = ctl.matcher._prepared(ctl.ref.actual(p), keep)
    G = sensing.empty_gain

    def cm_free(err):  # whitened, common-mode-free norm of a reference error (N,) W
        return float(np.linalg.norm(P @ (err[keep] * w)))

    tracked = cm_free(ctl.ref.reference(p) - a_true @ G)
    untracked = cm_free((p - a_true) @ G)
    assert untracked > 100.0  # the drift is far above the noise (noise std = 1 here)
    assert tracked < 0.5 * untracked


# ---------------------------------------------------------------- LED output tracking (on by default)
def _loop_with_factors(stack, traj, rng_seed, faults=(), control=None):
    """The raw-reading loop of ``simulate`` (same draws) driven step by step, recording the
    largest excursion of the tracked LED output factors and, per step, the factors."""
    from isci.control.raw_loop import RawRoom
    from isci.control.safeguarded import SafeController
    from isci.faults import FaultSet

    system, sensing, modes = stack
    room = RawRoom(sensing, traj, FaultSet(list(faults), sensing, traj.t_s), np.random.default_rng(rng_seed))
    ctl = SafeController(system, sensing, modes, control=control, dt_s=traj.dt_s)
    factors, decisions = [], []
    for k in range(len(traj)):
        r, _ = room.reading(k, ctl.powers_w)
        decisions.append(ctl.step(r, float(traj.t_s[k])))
        factors.append(ctl.ref.occ_factor.copy())
    return ctl, np.asarray(factors), decisions


def test_led_gain_tracking_keeps_healthy_short_walk(stack):
    """The suite's short walk (seed 1), which the first version of the LED output tracking
    failed (31 occupied steps at no_user, 0.39 m mean error: the lattice match leaves the
    person's sub-grid offset signature in the residual, which moved healthy LEDs' factors by
    5-14 %, and folding the factors into the additive reference at a command change left the
    drift's pattern at the new powers unexplained): with the tracking on (the default) no
    flag, nobody loses light, no factor leaves 1 by more than 7 %, half of what the first
    version reached (measured: 4.4 %), and the mean error stays within 1.5x the untracked
    run's (measured: 0.060 against 0.052 m; over six other seeds of the walk the ratio is
    0.5-1.2)."""
    from isci.control.trajectory import generate_trajectory

    system, sensing, modes = stack
    assert system.scenario.control.led_gain_tracking  # the default
    on = _sim(stack, [])
    off = _sim(stack, [], control=system.scenario.control.model_copy(update={"led_gain_tracking": False}))
    s = on.summary
    assert s["false_vacancy_steps"] == 0 and s["events"] == [] and s["false_alarms"] == 0
    assert s["error_m"]["mean"] <= 1.5 * off.summary["error_m"]["mean"]
    _, f, _ = _loop_with_factors(stack, generate_trajectory(system), 1)
    assert np.abs(f - 1.0).max() <= 0.07
    assert np.abs(f - 1.0).max() > 0.0  # the tracking did run (the person walks)


def test_led_gain_tracking_does_not_absorb_still_person(stack):
    """A person walks in (the factors are tracked and leave 1), then stands still off the
    candidate grid beside the MIC for 5 minutes (3,000 samples; the table's mismatch there
    is far above the noise and, unlike a walker's, does not average out) while LED1 loses
    10 % of its output: nothing is learned from the still person (the factors do not move
    at all after the track has slowed below the 0.3 m/s gate), and on the last sample the
    person is still detected, lit in the enhanced mode and located within 0.15 m. "Long"
    has no limit here: the gate, not a time constant, keeps the still person out."""
    from isci.control.trajectory import TrajectoryData

    system, sensing, modes = stack
    dt = 0.1
    x = system.regions.mic.center + np.array([0.03, -0.02])
    start = np.array([0.6, 0.6])
    n_walk = int(round(np.hypot(*(x - start)) / (0.5 * dt)))  # 0.5 m/s
    walk = start + (x - start) * (np.arange(n_walk) / n_walk)[:, None]
    xy = np.vstack([walk, np.tile(x, (3000, 1))])
    T = len(xy)
    tr = TrajectoryData(np.arange(T) * dt, xy, np.array(["walk"] * n_walk + ["pause"] * 3000), "still", dt)
    dep = Fault(kind="led_depreciation", target=1, start_s=float(n_walk * dt + 5.0), output_pct=90.0, ramp_s=60.0)
    ctl, f, dec = _loop_with_factors(stack, tr, 2, [dep])
    assert np.abs(f[n_walk - 1] - 1.0).max() > 0.0  # tracked during the walk
    still = n_walk + 30  # 3 s after stopping: the track is below the speed gate
    assert np.array_equal(f[still:], np.broadcast_to(f[still], f[still:].shape))  # nothing learned after
    last = dec[-1]
    assert last.detected and last.mode == "enhanced" and not last.events
    assert np.hypot(*(last.tracked_xy - x)) < 0.15
    assert not any(d.events for d in dec)


def test_state_dict_round_trip_while_tracking(stack):
    """A restart in the middle of a batch of tracked samples (a person walking at 0.5 m/s)
    resumes the LED output tracking exactly: same decisions and same factors."""
    from isci.control.raw_loop import _noise_consts
    from isci.control.safeguarded import SafeController

    system, sensing, modes = stack
    a, b = SafeController(system, sensing, modes), SafeController(system, sensing, modes)
    G = sensing.empty_gain
    c0, c1, R = _noise_consts(sensing)
    rng = np.random.default_rng(4)

    def reading(ctl, k):
        xy = np.array([0.8 + 0.05 * k, 1.0 + 0.02 * k])
        rx = ctl.powers_w @ (G + sensing.change_at(xy))
        return rx + np.sqrt(c0 + c1 * rx) / R * rng.standard_normal(len(rx))

    for k in range(45):
        a.step(reading(a, k), 0.1 * k)
    assert a._gain_batch and np.any(a.ref.occ_factor != 1.0)  # mid-batch, factors applied before
    b.load_state_dict(json.loads(json.dumps(a.state_dict())))
    for k in range(45, 75):
        r = reading(a, k)
        da, db = a.step(r, 0.1 * k), b.step(r, 0.1 * k)
        assert da.mode == db.mode and np.array_equal(da.powers_w, db.powers_w)
    np.testing.assert_allclose(b.ref.occ_factor, a.ref.occ_factor, rtol=0, atol=1e-12)


# ---------------------------------------------------------------- LED monitor: floor vs the walker's signature
@pytest.mark.parametrize("seed", [0, 14])
def test_led_monitor_no_false_flag_on_healthy_short_walks(stack, seed):
    """The suite's short walk with scenario seeds 0 and 14 (healthy), with and without the LED
    output tracking: no LED (or PD) is flagged and nobody loses light. Before the floor grew
    with the person's signature, LED0 was flagged on all four runs (24.6-28.0 s, "stuck" or
    "depreciated"), each during a fade: the LED test sums the per-sample changes from the
    fade's start (5-11 samples), so the walk over that time (0.25-0.55 m, towards LED0's PD)
    was in the sum and had LED0's pattern to < 2 %."""
    from isci.control.simulation import simulate

    base, sensing, modes = stack
    system = System(default_scenario().with_overrides({**FAST, "seed": seed}))
    assert np.array_equal(system.scenario.led_xy(), base.scenario.led_xy())  # same room
    for tracking in (True, False):
        ctl = system.scenario.control.model_copy(update={"led_gain_tracking": tracking})
        res = simulate(system, sensing=sensing, modes=modes, policy="safeguarded", control=ctl)
        s = res.summary
        assert s["events"] == [] and s["false_vacancy_steps"] == 0
        assert "uniformity" in set(res.timeline["mode"])  # the walk crossed a fade into the mode


# ---------------------------------------------------------------- PD step test vs the walker's own change
def test_pd_monitor_no_false_flag_walking_near_pd0(stack):
    """The suite's short walk with scenario seed 25 (healthy; the person enters 0.55-0.65 m from
    PD0), with and without the LED output tracking: no PD (or LED) is flagged and nobody loses
    light. Before the step test's walking bound, PD0 was flagged "drift" at 4.0 s in both runs:
    a 387-std change of PD0's innovation in one sample (98 % of the change's energy on PD0)
    marked a step, and the table's mismatch near PD0 (~1e4 per dof, concentrated on PD0) made
    leaving PD0 out "explain" the match on 7 of the 9 marked samples."""
    from isci.control.simulation import simulate

    base, sensing, modes = stack
    system = System(default_scenario().with_overrides({**FAST, "seed": 25}))
    assert np.array_equal(system.scenario.led_xy(), base.scenario.led_xy())  # same room
    for tracking in (True, False):
        ctl = system.scenario.control.model_copy(update={"led_gain_tracking": tracking})
        s = simulate(system, sensing=sensing, modes=modes, policy="safeguarded", control=ctl).summary
        assert s["events"] == [] and s["false_vacancy_steps"] == 0


def test_pd_step_test_walking_bound_hand_values():
    """PDHealthMonitor.step_update marks a concentrated step on PD j only when it exceeds
    ``motion(j)`` (the whitened change the located person's walk can make on PD j): hand-made
    changes, threshold 8 (energy floor (5 x 8)^2 = 1600), 100 % on PD 2, whitened size
    |d| sqrt(2) = 300 sqrt(2) = 424.3."""
    from isci.sensing.health import WALK_MAX_M_S, PDHealthMonitor

    assert WALK_MAX_M_S == 2.0
    N = 8
    keep = np.ones(N, bool)
    d = np.zeros(N)
    d[2] = 300.0
    z, one = np.zeros(N), np.ones(N)
    for motion, marked in ((None, True), (lambda j: 424.0, True), (lambda j: 425.0, False),
                           (lambda j: 0.0 if j == 2 else 1e9, True)):
        mon = PDHealthMonitor(N, 10, 8.0)
        mon.step_update(1.0, d, keep, z, one, one, 5.0, motion)
        assert (mon._step is not None) == marked
        if marked:
            assert mon._step[0] == 2 and mon._step[1] == pytest.approx(300.0 * np.sqrt(2.0))
    mon = PDHealthMonitor(N, 10, 8.0)  # spread over two PDs: never a step, whatever the bound
    d2 = d.copy()
    d2[3] = 100.0
    mon.step_update(1.0, d2, keep, z, one, one, 5.0, None)
    assert mon._step is None


def test_led_monitor_floor_scales_with_signature_and_window(stack):
    """Hand values of LEDMonitor.floor = max((500 thr)^2, min(rate tau, 2)^2 S), and one
    LED-shaped change judged against it: the same change (energy 4e7, exactly LED0's pattern,
    no command) is blamed on LED0 over one 0.1 s sample next to a signature of energy 1e9
    (floor 1.6e7) and not when it is summed over 0.5 s (floor 2.5e8); the cap is 4 S."""
    from isci.sensing.health import SIGNATURE_RATE_PER_S, LEDMonitor

    _, sensing, _ = stack
    thr = 8.0
    mon = LEDMonitor(sensing.empty_gain, thr)
    assert SIGNATURE_RATE_PER_S == 1.0
    assert mon.floor() == (500.0 * thr) ** 2 == 1.6e7  # nobody located: the constant floor
    assert mon.floor(1e9, 0.1) == 1.6e7  # (0.1 x 1)^2 1e9 = 1e7 is below the constant part
    assert mon.floor(1e10, 0.1) == pytest.approx(0.01 * 1e10)
    assert mon.floor(1e9, 0.5) == pytest.approx(0.25 * 1e9)
    assert mon.floor(1e9, 30.0) == pytest.approx(4.0 * 1e9)  # at most twice the signature's amplitude
    M, N = sensing.M, sensing.N
    H = np.zeros((M, N))
    H[np.arange(M), np.arange(N)] = 1.0  # LED i's whitened pattern: PD i only
    H[:, (np.arange(N) + 1) % N] += 0.3
    dr = H[0] * (np.sqrt(4e7) / np.linalg.norm(H[0]))
    p = np.full(M, 40.0)
    args = (dr, H, np.ones((N, 1)), p, p, np.zeros(M), np.zeros(M))
    mon.window_s = 0.5
    assert mon.update(1.0, *args, signature_energy=1e9) is None
    mon.window_s = 0.1
    ev = mon.update(1.0, *args, signature_energy=1e9)
    assert ev is not None and ev["led"] == 0 and ev["class"] == "stuck"  # moved without a command
    s = json.loads(json.dumps(mon.state_dict()))
    back = LEDMonitor(sensing.empty_gain, thr)
    back.load_state_dict(s)
    assert back.window_s == mon.window_s == 0.1 and back.flagged[0]


def test_state_dict_round_trip_mid_fade(stack):
    """A restart in the middle of a fade (the LED test's sums and their time span running)
    resumes the same test: same decisions, same span."""
    a, b, reading = _two_controllers_and_readings(stack, 6)

    k = 0
    while not (a._acc_p0 is not None and a.led.window_s > 0.15):  # two samples into a fade at least
        a.step(reading(a, k), 0.1 * k)
        k += 1
        assert k < 60
    b.load_state_dict(json.loads(json.dumps(a.state_dict())))
    assert b.led.window_s == a.led.window_s
    for k in range(k, k + 20):
        r = reading(a, k)
        da, db = a.step(r, 0.1 * k), b.step(r, 0.1 * k)
        assert da.mode == db.mode and np.array_equal(da.powers_w, db.powers_w)
        assert b.led.window_s == a.led.window_s


# ---------------------------------------------------------------- the common-mode anchor (still person in W never lit)
def test_still_person_lit_where_projection_alone_is_ambiguous(stack):
    """The fault study's seed-2 still position (2.560, 3.654) m lies in W (true mode enhanced).
    At no_user powers > 99 % of the person's whitened fingerprint there is common mode, which
    the planar projection discards, and the shadow model's row-by-row step puts the nearest
    table point (1.1 cm away) > 100 noise std off on one PD: the projected match alone picks a
    candidate outside I (no light; the study's healthy run had this person at no_user for all
    200 steps). Anchored on the commissioned reference (no common-mode change: zero) the match
    must also explain the common mode, and lands within 0.15 m; in the loop, with the study's
    noise stream, the person is lit (enhanced, after the 0.7 s fade up) within 1 s and stays lit."""
    from isci.control.safeguarded import SafeController
    from isci.control.simulation import simulate
    from isci.control.trajectory import TrajectoryData
    from isci.sensing.robust import RobustMatcher

    system, sensing, modes = stack
    q = np.array([2.55998477, 3.65373465])
    ctl = SafeController(system, sensing, modes)
    assert ctl.region_of(*q) == "activity"
    p = np.asarray(modes["no_user"].powers_w, float)
    mt = RobustMatcher(sensing, "planar", ctl.ref.extra_var)
    keep = np.ones(sensing.N, bool)
    F, w, P, Tw, t2, thr, dof, sig, r, Q, *_ = mt._prepared(p, keep)
    y = p @ sensing.change_at(q)  # noise-free signed change (N,) W
    assert float(np.sum(((y * w) @ Q) ** 2)) > 0.99 * float(np.sum((y * w) ** 2))
    k_near = int(np.argmin(np.hypot(*(sensing.candidates_xy - q).T)))
    assert np.hypot(*(sensing.candidates_xy[k_near] - q)) < 0.012
    assert np.abs((y - F[k_near]) * w).max() > 100.0
    m0 = mt.match(y, p, keep)
    assert m0.detected and ctl.region_of(*m0.xy) == "outside"
    m1 = mt.match(y, p, keep, (np.zeros(r), None, -1))
    assert m1.detected and np.hypot(*(m1.xy - q)) < 0.15
    assert m1.loss == m0.loss  # the health tests still see the best projected loss
    T, dt = 30, 0.1
    tr = TrajectoryData(np.arange(T) * dt, np.tile(q, (T, 1)), np.full(T, "still"), "still", dt)
    res = simulate(system, tr, sensing=sensing, modes=modes, faults=[], policy="safeguarded",
                   rng=np.random.default_rng(6), fault_rng=np.random.default_rng(7))  # the study's stream
    tl = res.timeline
    assert (tl["true_mode"] == "enhanced").all()
    assert (tl["mode"][10:] == "enhanced").all() and res.summary["false_vacancy_steps"] <= 10
    assert np.nanmax(tl["error_m"]) < 0.15


def test_common_mode_anchor_follows_a_room_change(stack):
    """A uniform 2 lx step (a lamp; ~380 noise std on every PD, common mode) while a person
    stands still: the anchor is stale after it, but the anchored match may not move the fix
    farther from the previous one than the projection's best (which the step does not
    disturb), so the step is re-anchored and the lights and the error stay as without it
    (without that rule the stale anchor moved this person 0.5 m and dropped the lights)."""
    from isci.control.simulation import simulate
    from isci.control.trajectory import TrajectoryData

    system, sensing, modes = stack
    q = np.array([0.79857937, 1.77274047])
    T, dt = 60, 0.1
    tr = TrajectoryData(np.arange(T) * dt, np.tile(q, (T, 1)), np.full(T, "still"), "still", dt)

    def run(faults):
        return simulate(system, tr, sensing=sensing, modes=modes, faults=faults, policy="safeguarded",
                        rng=np.random.default_rng(103), fault_rng=np.random.default_rng(203))

    h = run([])
    s = run([Fault(kind="ambient_step", start_s=3.0, lx=2.0, region="uniform")])
    assert h.summary["false_vacancy_steps"] == 0 and s.summary["false_vacancy_steps"] == 0
    after = tr.t_s >= 3.0
    assert np.nanmean(s.timeline["error_m"][after]) <= np.nanmean(h.timeline["error_m"][after]) + 0.02
    assert (s.timeline["mode"][after] == h.timeline["mode"][after]).all()


def test_common_mode_anchor_survives_restart(stack):
    """The anchor is part of the state: a controller restored mid-run (JSON round trip) at the
    seed-2 still position takes the same decisions as the one that kept running."""
    from isci.control.raw_loop import RawRoom
    from isci.control.safeguarded import SafeController
    from isci.control.trajectory import TrajectoryData
    from isci.faults import FaultSet

    system, sensing, modes = stack
    q = np.array([2.55998477, 3.65373465])
    T, dt = 30, 0.1
    tr = TrajectoryData(np.arange(T) * dt, np.tile(q, (T, 1)), np.full(T, "still"), "still", dt)
    room = RawRoom(sensing, tr, FaultSet([], sensing, tr.t_s, np.random.default_rng(7)), np.random.default_rng(6))
    a = SafeController(system, sensing, modes)
    b = None
    for k in range(T):
        r, _ = room.reading(k, a.powers_w)
        if k == 12:
            st = json.loads(json.dumps(a.state_dict()))
            assert st["controller"]["common_mode_anchor"] is not None
            b = SafeController(system, sensing, modes)
            b.load_state_dict(st)
        da = a.step(r, float(tr.t_s[k]))
        if b is not None:
            db = b.step(r, float(tr.t_s[k]))
            assert db.mode == da.mode and np.array_equal(db.estimate_xy, da.estimate_xy)
    assert da.mode == "enhanced"
