"""System maps and region metrics: consistency with independent computations and invariants."""

from __future__ import annotations

import numpy as np
import pytest

from isci.metrics import thresholds
from isci.system import System


def test_maps_are_matrix_products(coarse_system):
    s = coarse_system
    p = np.linspace(10, 80, s.n_leds)
    # one LED at a time adds up to the full map (linearity of Eq. 3 in the powers)
    parts = sum(s.illuminance(np.eye(s.n_leds)[i] * p[i]) for i in range(s.n_leds))
    np.testing.assert_allclose(s.illuminance(p), parts, rtol=1e-12)
    assert s.gain.shape == s.illum_per_w.shape == (s.n_points, s.n_leds)


def test_region_metrics_by_hand(coarse_system):
    s = coarse_system
    p = s.baseline_powers()
    snr = s.snr(p)
    e = s.illuminance(p)
    reg = s.region_metrics(p)
    ref = s.masks["reference"]
    avg = snr[ref].mean()
    dev = avg - (avg - snr[ref].min()) / 2
    assert thresholds(snr[ref]) == pytest.approx((avg, dev))
    for name in ("reference", "receiving", "activity"):
        m = s.masks[name]
        r = reg[name]
        assert r["points"] == m.sum()
        assert r["snr_above_avg_pct"] == pytest.approx(100 * np.mean(snr[m] > avg))
        assert r["snr_below_dev_pct"] == pytest.approx(100 * np.mean(snr[m] < dev))
        sdb = 10 * np.log10(snr[m])
        assert r["snr_db"]["var_db2"] == pytest.approx(np.mean((sdb - sdb.mean()) ** 2))
        assert r["illuminance_lx"]["min"] == pytest.approx(e[m].min())
        assert r["u0"] == pytest.approx(e[m].min() / e[m].mean())
    # with m = 1, Psi = 90 deg and the shot-limited model SNR is proportional to E,
    # so the illuminance shares equal the SNR shares
    assert reg["reference"]["illum_above_avg_pct"] == pytest.approx(reg["reference"]["snr_above_avg_pct"])
    # nested regions: W inside I inside the room
    assert reg["activity"]["points"] <= reg["receiving"]["points"] <= reg["reference"]["points"]


def test_mirror_symmetric_layout_gives_symmetric_maps(paper):
    pos = [[1.0, 1.5], [4.0, 1.5], [1.5, 3.8], [3.5, 3.8], [2.5, 2.5]]
    sc = paper.with_overrides({"leds.layout": "explicit", "leds.positions_m": pos, "leds.count": None,
                               "leds.seed": 0, "leds.wall_margin_m": 0.0, "receiver.grid_spacing_m": 0.1})
    s = System(sc)
    E = s.illuminance(s.baseline_powers()).reshape(s.grid_shape)
    np.testing.assert_allclose(E, E[:, ::-1], rtol=1e-12)  # mirror x -> 5 - x
    for k, c in (("receiving", s.regions.mec), ("activity", s.regions.mic)):
        M = s.masks[k].reshape(s.grid_shape)
        # points exactly on the circle in exact arithmetic are floating-point ties: skip them
        tie = (np.abs(np.hypot(*(s.xy - c.center).T) - c.radius) < 1e-12).reshape(s.grid_shape)
        tie = tie | tie[:, ::-1]
        assert np.array_equal(M[~tie], M[:, ::-1][~tie])
    assert s.regions.mic.center[0] == pytest.approx(2.5, abs=1e-9)


def test_power_scaling_invariants(coarse_system):
    s = coarse_system
    p = s.baseline_powers()
    a = s.region_metrics(p)
    b = s.region_metrics(2 * p)
    # doubling every power doubles E and the shot-limited SNR: shares, U0 and var(dB) unchanged
    for k in ("reference", "receiving", "activity"):
        assert b[k]["snr_above_avg_pct"] == a[k]["snr_above_avg_pct"]
        assert b[k]["u0"] == pytest.approx(a[k]["u0"])
        assert b[k]["snr_db"]["var_db2"] == pytest.approx(a[k]["snr_db"]["var_db2"])
        assert b[k]["snr_db"]["mean"] == pytest.approx(a[k]["snr_db"]["mean"] + 10 * np.log10(2))
        assert b[k]["illuminance_lx"]["max"] == pytest.approx(2 * a[k]["illuminance_lx"]["max"])


def test_resolved_scenario_is_explicit(paper_system):
    d = paper_system.resolved_scenario()
    assert len(d["leds"]["positions_m"]) == 8 and len(d["sensing"]["pd_positions_m"]) == 8
    assert d["derived"]["h_m"] == pytest.approx(2.15)
    assert d["units"]["leds.p_fixed_w"] == "W"
    assert d["derived"]["grid_nx"] == 100
