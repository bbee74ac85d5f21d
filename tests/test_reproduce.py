"""End to end with the real sensing and optimisation layers (isci.reporting.reproduce, CLI, controller)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from isci.cli import main
from isci.control import Controller, classify_regions, mode_of_region
from isci.reporting.report import PAPER, paper_table, render_table
from isci.reporting.reproduce import reproduce, run_pipeline
from isci.scenario import default_scenario
from isci.system import System
from isci.control.trajectory import TrajectoryData

FAST = {"receiver.grid_spacing_m": 0.1, "sensing.floor_element_m": 0.2, "trajectory.wander_s": 8.0,
        "trajectory.dwell_s": 6.0, "trajectory.wander_back_s": 6.0, "trajectory.empty_before_s": 1.0,
        "trajectory.empty_after_s": 1.0}


@pytest.fixture(scope="module")
def fast_scenario():
    return default_scenario().with_overrides(FAST)


@pytest.fixture(scope="module")
def stack(fast_scenario):
    from isci.optimize import solve_modes
    from isci.sensing import SensingModel

    system = System(fast_scenario)
    return system, SensingModel(system), solve_modes(system)


@pytest.fixture(scope="module")
def pipeline(stack):
    system, sensing, modes = stack
    return run_pipeline(system, sensing=sensing, modes=modes)


def test_report_fields(pipeline):
    report, modes, sim = pipeline
    t = report["trajectory"]
    for k in ("steps", "duration_s", "energy_j", "fixed_energy_j", "energy_saving_pct", "error_m",
              "mode_accuracy_pct", "compliance_pct"):
        assert k in t
    assert set(t["error_m"]) == {"mean", "median", "p95", "max"}
    assert t["error_m"]["mean"] <= t["error_m"]["p95"] <= t["error_m"]["max"]
    for k in ("scenario", "geometry", "baseline", "modes", "timeline"):
        assert k in report
    tl = report["timeline"]
    assert all(len(v) == t["steps"] for v in tl.values())
    for k in ("t_s", "true_x_m", "true_y_m", "detected", "est_x_m", "est_y_m", "region", "mode", "total_power_w"):
        assert k in tl
    # energy = sum of the per-step total power x dt over the entry-to-exit window (independent recomputation)
    occ = [x is not None for x in tl["true_x_m"]]
    i0, i1 = occ.index(True), len(occ) - 1 - occ[::-1].index(True)
    dt = report["scenario"]["trajectory"]["dt_s"]
    assert t["energy_j"] == pytest.approx(sum(tl["total_power_w"][i0:i1 + 1]) * dt, rel=1e-6)
    assert t["fixed_energy_j"] == pytest.approx((i1 - i0 + 1) * dt * 8 * 45.2, rel=1e-9)
    json.dumps(report["trajectory"])  # plain JSON types


def test_every_mode_follows_estimate_region(pipeline):
    """Issue item 3: on the whole representative trajectory each mode follows from the region
    of the estimate by the rule, and the region is the region of the recorded estimate."""
    report, modes, sim = pipeline
    tl = report["timeline"]
    est = np.array([[np.nan if x is None else x, np.nan if y is None else y]
                    for x, y in zip(tl["est_x_m"], tl["est_y_m"])])
    system = System(default_scenario().with_overrides(FAST))
    np.testing.assert_array_equal(np.asarray(tl["region"]), classify_regions(system.regions, est))
    np.testing.assert_array_equal(np.asarray(tl["mode"]), mode_of_region(tl["region"]))
    for m, p in zip(tl["mode"], tl["total_power_w"]):
        assert p == pytest.approx(float(np.sum(modes[m].powers_w)), abs=1e-6)
    assert all(d == (r != "none") for d, r in zip(tl["detected"], tl["region"]))


def test_dwell_in_W_enhanced_after_one_step(pipeline):
    report, modes, sim = pipeline
    tl = sim.timeline
    dwell = np.flatnonzero(sim.trajectory.phase == "dwell")
    assert len(dwell) > 10
    assert set(tl["mode"][dwell[1:]]) == {"enhanced"}


def test_noise_free_mode_equals_true_mode_on_candidates(stack):
    """Noise-free sensing at the candidate positions: the measurement equals a fingerprint,
    the estimate is that candidate, and the chosen mode is the true mode for all of them,
    whatever mode was in force when measuring."""
    from isci.sensing.measure import signed_change

    system, sensing, modes = stack
    rng = np.random.default_rng(0)
    k = rng.choice(len(sensing.candidates_xy), 150, replace=False)
    xy = sensing.candidates_xy[k]
    D = sensing.change_tensor(xy)
    true = mode_of_region(classify_regions(system.regions, xy))
    ctl = Controller(system, sensing, modes)
    for mode in ("no_user", "uniformity", "enhanced"):
        meas = np.abs(signed_change(sensing, D, ctl.mode_powers(mode)))
        for j in range(len(xy)):
            ctl.mode = mode
            d = ctl.step(meas[j])
            assert d.detected
            np.testing.assert_allclose(d.estimate_xy, xy[j], atol=1e-12)
            assert d.mode == true[j]
        ctl.mode = mode
        assert ctl.step(np.zeros(sensing.n_features)).mode == "no_user"  # empty room: nothing detected


def test_grid_snapped_estimates_differ_only_near_boundaries(stack):
    """An estimate snapped to the nearest candidate (the noise-free limit of the paper's
    argmin) changes the mode only within one candidate cell of a region boundary."""
    system, sensing, modes = stack
    reg = system.regions
    rng = np.random.default_rng(1)
    xy = np.column_stack([rng.uniform(0, 5, 4000), rng.uniform(0, 5, 4000)])
    cand = sensing.candidates_xy
    snapped = cand[np.argmin(((xy[:, None, :] - cand[None]) ** 2).sum(-1), axis=1)]
    diff = mode_of_region(classify_regions(reg, xy)) != mode_of_region(classify_regions(reg, snapped))
    cell = system.scenario.sensing.floor_element_m * np.sqrt(2)
    d_mec = np.abs(np.hypot(*(xy - reg.mec.center).T) - reg.mec.radius)
    d_mic = np.abs(np.hypot(*(xy - reg.mic.center).T) - reg.mic.radius)
    d_wall = np.minimum.reduce([xy[:, 0], 5 - xy[:, 0], xy[:, 1], 5 - xy[:, 1]])
    near = np.minimum.reduce([d_mec, d_mic, d_wall]) <= cell
    assert diff.any()
    assert not (diff & ~near).any()


def test_never_in_I_stays_no_user_real_sensing(stack):
    """Noise-free real sensing on a track that stays two cells away from I: always no_user."""
    from isci.sensing.measure import signed_change

    system, sensing, modes = stack
    reg = system.regions
    cand = sensing.candidates_xy
    far = cand[np.hypot(*(cand - reg.mec.center).T) > reg.mec.radius + 0.5]
    assert len(far) > 5
    ctl = Controller(system, sensing, modes)
    D = sensing.change_tensor(far)
    for j in range(len(far)):
        meas = np.abs(signed_change(sensing, D[j:j + 1], ctl.powers_w))[0]
        assert ctl.step(meas).mode == "no_user"


def test_paper_table_rows(pipeline):
    report, _, _ = pipeline
    rows = paper_table(report)
    assert [r["key"] for r in rows] == [p[0] for p in PAPER]
    assert all(r["isci"] is not None for r in rows)
    byk = {r["key"]: r for r in rows}
    b = report["baseline"]["regions"]["receiving"]["snr_db"]["var_db2"]
    u = report["modes"]["uniformity"]["regions"]["receiving"]["snr_db"]["var_db2"]
    assert byk["uniformity_gain"]["isci"] == pytest.approx(100 * (1 - u / b))
    # the paper scenario runs the paper's QP; the SNR-dB objective beside it, recomputed
    # independently of the report from the solve through the System
    from isci.optimize import solve_modes

    system = System(default_scenario().with_overrides(FAST))
    assert report["uniformity_objective"] == "linear_snr_variance"
    db = solve_modes(system, uniformity_objective="snr_db_variance")["uniformity"]
    u_db = system.region_metrics(db.powers_w)["receiving"]["snr_db"]["var_db2"]
    assert byk["var_uniformity_other"]["isci"] == pytest.approx(u_db, rel=1e-9)
    assert byk["uniformity_gain_other"]["isci"] == pytest.approx(100 * (1 - u_db / b))
    assert "SNR-dB objective" in byk["var_uniformity_other"]["quantity"]
    assert "paper's QP objective" in byk["var_uniformity"]["quantity"]
    assert u_db <= u  # issue 9, What must hold 5: the SNR-dB objective is not worse on the reported metric
    assert byk["p_fixed"]["isci"] == pytest.approx(361.6)
    text = render_table(rows)
    assert "53.59" in text and "0.071" in text and "lx" in text


def test_reproduce_writes_report_and_figures(fast_scenario, tmp_path):
    rep = reproduce(fast_scenario, out_dir=tmp_path, figures=True)
    names = {"fig2a.png", "fig2b.png", "fig2c.png", "fig2d.png", "fig2e.png", "fig2f.png", "fig3.png", "fig4.png",
             "timeline.png"}
    assert set(rep["figures"]) == names
    for n in names:
        assert (tmp_path / n).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    j = json.loads((tmp_path / "report.json").read_text())
    assert j["trajectory"]["steps"] == rep["trajectory"]["steps"]


def test_cli_reproduce_json_and_bad_out(fast_scenario, tmp_path, capsys):
    scen = tmp_path / "fast.toml"
    fast_scenario.to_toml(scen)
    js = tmp_path / "r.json"
    assert main(["reproduce", str(scen), "--out", str(tmp_path / "o"), "--no-figures", "--json", str(js)]) == 0
    out = capsys.readouterr().out
    assert "energy saving over the trajectory" in out and "paper" in out
    assert json.loads(js.read_text())["trajectory"]["steps"] > 0
    bad = tmp_path / "afile"
    bad.write_text("x")
    assert main(["reproduce", str(scen), "--out", str(bad), "--no-figures"]) == 2
    assert bad.read_text() == "x"


def test_csv_trajectory_through_simulate(stack, tmp_path):
    from isci.control.simulation import simulate

    system, sensing, modes = stack
    f = tmp_path / "t.csv"
    c = system.regions.mic.center
    f.write_text(f"t,x,y\n0,,\n0.1,{c[0]},{c[1]}\n0.2,{c[0]},{c[1]}\n0.3,,\n")
    sc = system.scenario.with_overrides({"trajectory.kind": "csv", "trajectory.csv_path": str(f)})
    from isci.control.trajectory import generate_trajectory

    tr = generate_trajectory(System(sc))
    assert isinstance(tr, TrajectoryData) and tr.occupied.tolist() == [False, True, True, False]
    res = simulate(system, tr, sensing=sensing, modes=modes, rng=np.random.default_rng(0))
    assert res.timeline["mode"][1:3].tolist() == ["enhanced", "enhanced"]


def test_infeasible_enhanced_uses_fallback_and_says_so(fast_scenario):
    """An SNR threshold no allowed power can reach (5000 lx equivalent > e_max_e): the enhanced
    mode is infeasible, the controller applies its fallback powers and flags every such step."""
    from isci.optimize import solve_modes
    from isci.sensing import SensingModel
    from isci.control.simulation import simulate

    sc = fast_scenario.with_overrides({"modes.snr_threshold_equiv_lx": 5000.0})
    system = System(sc)
    modes = solve_modes(system)
    assert modes["enhanced"].status == "infeasible" and modes["enhanced"].fallback
    res = simulate(system, sensing=SensingModel(system), modes=modes, rng=np.random.default_rng(0))
    tl = res.timeline
    enh = tl["mode"] == "enhanced"
    assert enh.any()
    np.testing.assert_array_equal(tl["fallback"], enh)
    assert res.summary["fallback_steps"] == int(enh.sum())
    np.testing.assert_allclose(tl["total_power_w"][enh], modes["enhanced"].powers_w.sum())


def test_noise_free_continuous_positions_mode_matches_away_from_boundaries():
    """Issue item 2: with noise-free sensing at 1000 random continuous positions (the paper
    scenario's 0.1 m candidate grid), the chosen mode equals the true mode except within one
    candidate cell (its diagonal, 0.141 m) of a region boundary, whatever mode's powers the
    measurement was taken under."""
    from isci.optimize import solve_modes
    from isci.sensing import SensingModel
    from isci.sensing.measure import signed_change

    system = System(default_scenario().with_overrides({"receiver.grid_spacing_m": 0.1}))
    sensing, modes = SensingModel(system), solve_modes(system)
    reg = system.regions
    rng = np.random.default_rng(0)
    xy = np.column_stack([rng.uniform(0.2, 4.8, 1000), rng.uniform(0.2, 4.8, 1000)])
    D = sensing.change_tensor(xy)
    true = mode_of_region(classify_regions(reg, xy))
    cell = system.scenario.sensing.floor_element_m * np.sqrt(2)
    d_mec = np.abs(np.hypot(*(xy - reg.mec.center).T) - reg.mec.radius)
    d_mic = np.abs(np.hypot(*(xy - reg.mic.center).T) - reg.mic.radius)
    near = np.minimum(d_mec, d_mic) <= cell
    ctl = Controller(system, sensing, modes)
    for mode in ("no_user", "uniformity", "enhanced"):
        meas = np.abs(signed_change(sensing, D, ctl.mode_powers(mode)))
        chosen = []
        for j in range(len(xy)):
            ctl.mode = mode
            chosen.append(ctl.step(meas[j]).mode)
        bad = np.asarray(chosen) != true
        assert not (bad & ~near).any(), xy[bad & ~near]


def test_reproduce_with_per_led_features_has_no_safeguarded_comparison(fast_scenario):
    # the safeguarded controller takes the N aggregate readings only: with per-LED features the
    # reproduction still runs, and says there is no comparison rather than exiting 2
    sc = fast_scenario.with_overrides({"sensing.features": "per-led"})
    rep = reproduce(sc, out_dir=None, figures=False)
    assert rep["trajectory_safeguarded"] is None and rep["trajectory"]["steps"] > 0


def test_safeguarded_comparison_beside_the_paper_controller(pipeline):
    report, _, sim = pipeline
    sg = report["trajectory_safeguarded"]
    assert sg["steps"] == sim.summary["steps"] and "events" not in sg
