"""Lighting modes on System scenarios (issue 4, "What must hold" 1-3).

Every check recomputes the physics through the System (``illuminance``, ``snr``) rather than
through the optimiser's own matrices, so a wrong row, mask or bound in isci.optimize fails.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from isci.physics.noise import snr_db
from isci.optimize import (
    infeasibility_line,
    modes_section,
    power_saving_pct,
    solve_full,
    solve_modes,
    system_problems,
    uniformity_improvement,
)
from isci.scenario import default_scenario
from isci.system import System

REL = 1e-6

# Tests that need particular numbers (a binding SNR row, a joint conflict) use this pinned
# layout and efficacy rather than whatever paper.toml holds (fit-layout may change it).
PINNED = {
    "leds.layout": "explicit",
    "leds.positions_m": [[3.4638, 0.4187], [1.5239, 3.0548], [4.2167, 1.3066], [1.3424, 3.8906],
                         [1.2719, 3.5324], [3.1114, 4.2706], [4.2213, 2.0165], [3.8706, 2.7486]],
    "leds.eta_lm_per_w": 114.7,
    "modes.snr_threshold_db": None,
}


def _sys(**ov) -> System:
    return System(default_scenario().with_overrides(ov))


def _pinned(**ov) -> System:
    return System(default_scenario().with_overrides({**PINNED, **ov}))


@pytest.fixture(scope="module")
def paper():
    s = System(default_scenario())
    return s, solve_modes(s)


def _holds(values, lo=None, hi=None, rel=REL):
    v = np.asarray(values)
    ok = True
    if lo is not None:
        ok &= bool(np.all(v >= lo * (1 - rel)))
    if hi is not None:
        ok &= bool(np.all(v <= hi * (1 + rel)))
    return ok


# ----------------------------------------------------------------------------- item 1
def test_default_scenario_both_modes_optimal_and_constraints_hold(paper):
    s, res = paper
    sc = s.scenario
    lo_p, hi_p = sc.leds.p_min_w, sc.leds.p_max_w
    I, W = s.masks["receiving"], s.masks["activity"]
    assert res["uniformity"].status == "optimal" and res["enhanced"].status == "optimal"
    for r in res.values():
        assert r.powers_w.shape == (s.n_leds,)
        assert np.all(r.powers_w >= lo_p - 1e-9) and np.all(r.powers_w <= hi_p + 1e-9)
        assert r.max_violation <= REL and r.diagnosis is None and not r.fallback
        assert r.total_power_w == pytest.approx(float(r.powers_w.sum()))
    # uniformity: E_min_u <= E <= E_max_u at every point of I
    e_u = s.illuminance(res["uniformity"].powers_w)[I]
    assert _holds(e_u, sc.modes.e_min_u, sc.modes.e_max_u)
    # enhanced: E_min_e <= E <= E_max_e and SNR >= threshold at every point of W
    p_e = res["enhanced"].powers_w
    assert _holds(s.illuminance(p_e)[W], sc.modes.e_min_e, sc.modes.e_max_e)
    assert _holds(s.snr(p_e)[W], s.snr_threshold_lin)


def test_uniformity_minimum_sits_at_the_lower_bound(paper):
    """Variance scales with p^2, so the QP lowers the powers until E_min_u binds (paper: 300.00 lx).
    (A property of the paper's QP objective, ``modes.uniformity_objective = "linear_snr_variance"``.)"""
    s, _ = paper
    res = solve_modes(s, uniformity_objective="linear_snr_variance")
    e_u = s.illuminance(res["uniformity"].powers_w)[s.masks["receiving"]]
    assert e_u.min() == pytest.approx(s.scenario.modes.e_min_u, rel=REL)


def test_no_user_mode_is_every_led_at_p_min(paper):
    s, res = paper
    r = res["no_user"]
    assert r.status == "optimal"
    np.testing.assert_array_equal(r.powers_w, np.full(s.n_leds, s.scenario.leds.p_min_w))


def test_enhanced_default_threshold_is_the_1500_lx_equivalent(paper):
    """Shot-limited, m = 1, FOV 90 deg: SNR is proportional to illuminance, so the SNR row is
    E >= 1500 lx in disguise; the LP's illuminance minimum over W is therefore 1500 lx."""
    s, res = paper
    W = s.masks["activity"]
    e = s.illuminance(res["enhanced"].powers_w)[W]
    assert e.min() == pytest.approx(s.scenario.modes.snr_threshold_equiv_lx, rel=1e-6)


def test_enhanced_agrees_with_a_full_solve_on_the_paper_grid(paper):
    """Constraint generation (DAQP) vs every row of W handed to linprog/HiGHS at once."""
    s, res = paper
    full = solve_full(system_problems(s)["enhanced"], "scipy")
    assert full.status == "optimal"
    assert res["enhanced"].total_power_w == pytest.approx(full.objective, rel=1e-6)


# ----------------------------------------------------------------------------- full noise model
def test_full_noise_model_binding_points_have_snr_at_threshold():
    """Full model: SNR >= Lambda_th is P_r >= required_received_power (the quadratic's root), so at
    the LP optimum the binding points sit at Lambda_th exactly (70 dB keeps the SNR row binding)."""
    s = _pinned(**{"noise.model": "full", "modes.snr_threshold_db": 70.0})
    r = solve_modes(s)["enhanced"]
    assert r.status == "optimal"
    W = s.masks["activity"]
    snr_w = s.snr(r.powers_w)[W]  # full model through isci.physics.noise.snr
    assert snr_w.min() == pytest.approx(s.snr_threshold_lin, rel=1e-6)
    assert float(snr_db(snr_w.min())) == pytest.approx(70.0, abs=1e-5)
    # the illuminance floor is slack here, so the SNR row is what binds
    assert s.illuminance(r.powers_w)[W].min() > s.scenario.modes.e_min_e * 1.01


def test_full_model_default_threshold_is_unreachable_and_diagnosed():
    """76.87 dB (shot-limited 1500 lx) needs ~3300 lx under the full model's thermal noise."""
    s = _pinned(**{"noise.model": "full"})
    r = solve_modes(s)["enhanced"]
    assert r.status == "infeasible" and r.fallback
    d = r.diagnosis
    assert d["failing_families"] == ["snr"] and d["conflict"] == "alone"
    W = s.masks["activity"]
    best = s.snr(np.full(s.n_leds, s.scenario.leds.p_max_w))[W].min()
    assert d["families"]["snr"]["achievable_snr_db"] == pytest.approx(float(snr_db(best)), abs=1e-9)


# ----------------------------------------------------------------------------- item 3
def test_unreachable_minimum_illuminance_is_infeasible_with_diagnosis():
    s = _sys(**{"modes.e_min_u": 5000.0, "modes.e_max_u": 10000.0})
    r = solve_modes(s)["uniformity"]
    assert r.status == "infeasible" and r.fallback
    d = r.diagnosis
    assert d["failing_families"] == ["illuminance_lower"] and d["conflict"] == "alone"
    I = s.masks["receiving"]
    p_max = s.scenario.leds.p_max_w
    # achievable = the largest attainable minimum illuminance over I = min E(p_max 1) (monotone)
    e_best = s.illuminance(np.full(s.n_leds, p_max))[I]
    fam = d["families"]["illuminance_lower"]
    assert fam["achievable"] == pytest.approx(e_best.min(), rel=1e-12)
    assert fam["points_failing"] == int(np.count_nonzero(e_best < 5000.0))
    x, y = fam["worst_points_xy_m"][0]
    k = np.argmin(e_best)
    assert (x, y) == pytest.approx(tuple(s.xy[I][k]), abs=1e-4)
    # fallback: minimum of the largest relative shortfall is 1 - min E(p_max)/5000 (upper bound far)
    fb = d["fallback"]
    assert fb["max_relative_violation"] == pytest.approx(1 - e_best.min() / 5000.0, rel=1e-6)
    assert np.all(r.powers_w >= s.scenario.leds.p_min_w - 1e-9) and np.all(r.powers_w <= p_max + 1e-9)
    line = infeasibility_line(r)
    assert "\n" not in line and "illuminance lower" in line and "uniformity" in line
    assert f"{e_best.min():.2f} lx" in line


def test_joint_conflict_is_named_with_attainable_values():
    """1000-1050 lx over W: each bound alone is attainable, together they are not."""
    s = _pinned(**{"modes.e_min_e": 1000.0, "modes.e_max_e": 1050.0, "modes.snr_threshold_db": 60.0})
    r = solve_modes(s)["enhanced"]
    assert r.status == "infeasible"
    d = r.diagnosis
    assert d["conflict"] == "joint"
    assert set(d["failing_families"]) <= {"illuminance_lower", "illuminance_upper"} and d["failing_families"]
    j = d["joint"]["illuminance_lower"]
    # the attainable minimum with E <= 1050 lx everywhere really is attainable: check its powers
    W = s.masks["activity"]
    e = s.illuminance(np.asarray(j["powers_w"]))[W]
    assert e.max() <= 1050.0 * (1 + 1e-6)
    assert e.min() == pytest.approx(j["achievable"], rel=1e-6)
    assert j["achievable"] < 1000.0


def test_infeasibility_line_is_empty_for_optimal(paper):
    _, res = paper
    assert infeasibility_line(res["enhanced"]) == ""


# ----------------------------------------------------------------------------- JSON section
def test_modes_section_json(paper):
    s, res = paper
    sec = modes_section(s, res)
    json.dumps(sec)  # serialisable
    assert set(sec["modes"]) == {"no_user", "uniformity", "enhanced"}
    for name, m in sec["modes"].items():
        for key in ("status", "powers_w", "total_power_w", "max_violation", "solve_s", "diagnosis", "regions"):
            assert key in m
        assert set(m["regions"]) == {"reference", "receiving", "activity"}
        assert m["regions"] == s.region_metrics(res[name].powers_w)
    assert set(sec["uniformity_improvement_pct"]) == {"snr_db_var", "snr_linear_var"}
    base = s.scenario.leds.p_fixed_w * s.n_leds
    assert sec["enhanced_power_saving_pct"] == pytest.approx(100 * (1 - res["enhanced"].total_power_w / base))


def test_uniformity_improvement_scaling_laws(paper):
    """Shot-limited SNR is linear in p: scaling the baseline by c leaves the dB variance unchanged
    (a constant offset) and multiplies the linear variance by c^2."""
    s, _ = paper
    base = s.baseline_powers()
    same = uniformity_improvement(s, base)
    assert same["snr_db_var"] == pytest.approx(0.0, abs=1e-9)
    assert same["snr_linear_var"] == pytest.approx(0.0, abs=1e-9)
    c = 0.5
    half = uniformity_improvement(s, c * base)
    assert half["snr_db_var"] == pytest.approx(0.0, abs=1e-7)
    assert half["snr_linear_var"] == pytest.approx(100 * (1 - c**2), rel=1e-9)
    assert power_saving_pct([30.0, 10.0], 80.0) == pytest.approx(50.0)


def test_symmetric_layout_gives_symmetric_powers():
    """Four LEDs on a square centred in the room: the (unique) QP optimum is invariant under the
    square's symmetries, so all four powers are equal; likewise the LP optimum total power."""
    pos = [[1.5, 1.5], [3.5, 1.5], [3.5, 3.5], [1.5, 3.5]]
    s = _sys(**{"leds.layout": "explicit", "leds.positions_m": pos, "leds.count": None,
                "receiver.grid_spacing_m": 0.1, "modes.snr_threshold_db": 60.0})
    res = solve_modes(s)
    u = res["uniformity"]
    assert u.status == "optimal"
    np.testing.assert_allclose(u.powers_w, u.powers_w.mean(), rtol=1e-5)
    # with equal powers p the minimum over I is p * min(sum_i e_i): the bound fixes p
    I = s.masks["receiving"]
    e1 = s.illum_per_w[I].sum(axis=1).min()
    expected = max(s.scenario.modes.e_min_u / e1, s.scenario.leds.p_min_w)
    assert u.powers_w.mean() == pytest.approx(expected, rel=1e-6)


# ----------------------------------------------------------------------------- CLI (item 3)
def test_cli_exit_status_3_and_one_line_per_infeasible_mode(tmp_path, capsys):
    from isci.cli import main

    path = tmp_path / "dark.toml"
    path.write_text(default_scenario().with_overrides({"modes.e_min_u": 5000.0, "modes.e_max_u": 10000.0,
                                                       "receiver.grid_spacing_m": 0.1}).to_toml())
    out_json = tmp_path / "out.json"
    rc = main(["evaluate", str(path), "--json", str(out_json)])
    err = capsys.readouterr().err
    assert rc == 3
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if "uniformity" in ln]
    assert len(lines) == 1 and "illuminance_lower" in lines[0]
