"""Closed-loop accounting (isci.control.simulation) with an injected oracle sensing model."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from isci.control import mode_of_region
from isci.scenario import default_scenario
from isci.control.simulation import energy_summary, simulate, timeline_json
from isci.system import System
from isci.control.trajectory import TrajectoryData, generate_trajectory

from test_control import OracleSensing, fake_modes


@pytest.fixture(scope="module")
def system():
    return System(default_scenario().with_overrides({"receiver.grid_spacing_m": 0.25}))


def _ring_point(system):
    reg = system.regions
    u = reg.mic.center - reg.mec.center
    u = u / np.hypot(*u)
    p = reg.mic.center - u * (reg.mic.radius + 0.05)
    assert reg.in_receiving(p) and not reg.in_activity(p)
    return p


def test_energy_hand_sum_three_steps(system):
    """Empty, then in W, then in the non-activity area: 80 W, 240 W, 160 W for 0.1 s each."""
    xy = np.array([[np.nan, np.nan], system.regions.mic.center, _ring_point(system)])
    tr = TrajectoryData(np.array([0.0, 0.1, 0.2]), xy, np.array(["empty", "a", "b"]), "csv", 0.1)
    res = simulate(system, tr, rng=np.random.default_rng(0), sensing=OracleSensing(),
                   modes=fake_modes(system.n_leds), energy_window="all")
    s = res.summary
    assert res.timeline["mode"].tolist() == ["no_user", "enhanced", "uniformity"]
    assert s["energy_j"] == pytest.approx(0.1 * 80 + 0.1 * 240 + 0.1 * 160)       # 48 J
    assert s["fixed_energy_j"] == pytest.approx(0.3 * 8 * 45.2)                    # 108.48 J
    assert s["energy_saving_pct"] == pytest.approx(100 * (1 - 48 / 108.48))
    e2e = s["energy_entry_to_exit"]                                                # steps 1-2 only
    assert e2e["energy_j"] == pytest.approx(40.0)
    assert e2e["fixed_energy_j"] == pytest.approx(0.2 * 361.6)
    assert s["steps"] == 3 and s["duration_s"] == pytest.approx(0.3)
    assert s["error_m"]["max"] == 0.0 and s["mode_accuracy_pct"] == 100.0


def test_energy_summary_uneven_steps():
    e = energy_summary([10.0, 20.0, 30.0], [1.0, 2.0, 0.5], n_leds=2, p_fixed_w=25.0, window=[True, True, False])
    assert e["energy_j"] == pytest.approx(10 + 40)
    assert e["fixed_energy_j"] == pytest.approx(3.0 * 50.0)
    assert e["energy_saving_pct"] == pytest.approx(100 * (1 - 50 / 150))


def test_compliance_against_direct_formula(system):
    """Illuminance at the true position, m = 1: E = I0/P * sum_i P_i h^2 / d_i^4 (paper Eq. 3)."""
    sc = system.scenario
    rng = np.random.default_rng(3)
    pts = np.column_stack([rng.uniform(0.3, 4.7, 40), rng.uniform(0.3, 4.7, 40)])
    tr = TrajectoryData(np.arange(40) * 0.1, pts, np.array(["csv"] * 40), "csv", 0.1)
    modes = fake_modes(system.n_leds)
    res = simulate(system, tr, sensing=OracleSensing(), modes=modes)
    tl = res.timeline
    h = sc.room.h_m
    d2 = ((pts[:, None, :] - system.led_xyz[None, :, :2]) ** 2).sum(-1) + h**2
    e = sc.leds.intensity_per_watt_cd * (tl["powers_w"] * h**2 / d2**2).sum(1)
    np.testing.assert_allclose(tl["illuminance_lx"], e, rtol=1e-12)
    lo = np.select([tl["true_mode"] == "uniformity", tl["true_mode"] == "enhanced"], [300.0, 800.0], -np.inf)
    hi = np.select([tl["true_mode"] == "uniformity", tl["true_mode"] == "enhanced"], [1500.0, 2000.0], np.inf)
    np.testing.assert_array_equal(tl["compliant"], (e >= lo) & (e <= hi))
    assert res.summary["compliance_pct"] == pytest.approx(100 * np.mean((e >= lo) & (e <= hi)))


def test_representative_modes_follow_estimate_regions(system):
    tr = generate_trajectory(system, np.random.default_rng(4))
    res = simulate(system, tr, sensing=OracleSensing(), modes=fake_modes(system.n_leds))
    tl = res.timeline
    np.testing.assert_array_equal(tl["mode"], mode_of_region(tl["region"]))
    # oracle sensing: chosen mode = true mode everywhere, zero error, no missed detections
    np.testing.assert_array_equal(tl["mode"], tl["true_mode"])
    s = res.summary
    assert s["missed_detections"] == 0 and s["false_alarms"] == 0 and s["error_m"]["max"] == 0.0
    conf = s["confusion"]
    assert sum(v for row in conf.values() for v in row.values()) == len(tr)
    assert sum(s["mode_time_s"].values()) == pytest.approx(s["duration_s"])
    j = timeline_json(tl)
    assert len(j["t_s"]) == len(tr) and j["true_x_m"][0] is None and j["mode"][0] == "no_user"


def test_dwell_in_W_is_enhanced(system):
    tr = generate_trajectory(system, np.random.default_rng(7))
    res = simulate(system, tr, sensing=OracleSensing(), modes=fake_modes(system.n_leds))
    dwell = np.flatnonzero(tr.phase == "dwell")
    assert set(res.timeline["mode"][dwell[1:]]) == {"enhanced"}



@settings(max_examples=50, deadline=None)
@given(p=st.lists(st.floats(0, 640), min_size=1, max_size=30), k=st.floats(0.1, 10), dt=st.floats(0.01, 2))
def test_energy_invariants(p, k, dt):
    """Energy is linear in power and in time; the fixed system saves nothing against itself."""
    dts = np.full(len(p), dt)
    a = energy_summary(p, dts, 8, 45.2)
    b = energy_summary(np.asarray(p) * k, dts, 8, 45.2)
    assert b["energy_j"] == pytest.approx(k * a["energy_j"], rel=1e-9, abs=1e-9)
    c = energy_summary(p, 2 * dts, 8, 45.2)
    assert c["energy_j"] == pytest.approx(2 * a["energy_j"], rel=1e-9, abs=1e-9)
    f = energy_summary(np.full(len(p), 8 * 45.2), dts, 8, 45.2)
    assert f["energy_saving_pct"] == pytest.approx(0.0, abs=1e-9)
