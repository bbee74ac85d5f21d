"""Physics of the LOS channel, illuminance and noise against hand-derived values.

Every expected number below is derived by hand in the comment next to it (or by an
independent scalar implementation written in this file), never copied from the code.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from isci.physics.channel import los_gain
from isci.physics.lambertian import concentrator_gain, lambertian_order, semi_angle
from isci.physics.noise import NoiseParams, constant_variance, required_received_power, snr, snr_db, thermal_variance
from isci.physics.photometry import illuminance_per_watt
from isci.scenario import load_scenario
from isci.system import System, shot_limited_snr_of_illuminance

ROOT = Path(__file__).resolve().parents[1]
LED = np.array([[0.0, 0.0, 3.0]])


def test_lambertian_order_of_60_deg_is_one():
    # cos 60 = 1/2  ->  m = -ln 2 / ln(1/2) = 1
    assert lambertian_order(math.radians(60)) == pytest.approx(1.0, rel=1e-12)
    # cos 70 = 0.34202  ->  m = 0.693147 / 1.072886 = 0.646059
    assert lambertian_order(math.radians(70)) == pytest.approx(0.646059, rel=1e-5)
    assert semi_angle(1.0) == pytest.approx(math.radians(60))


def test_concentrator_gain():
    assert concentrator_gain(1.5, math.pi / 2) == pytest.approx(2.25)  # n^2 / sin^2(90 deg)
    assert concentrator_gain(1.5, math.radians(60)) == pytest.approx(3.0)  # 2.25 / 0.75


def test_los_gain_directly_below():
    # psi = phi = 0, d = h = 2.15 m: H = (m+1) A g / (2 pi h^2) = 4.5e-4 / 29.04403 = 1.549372e-5
    rx = np.array([[0.0, 0.0, 0.85]])
    h = los_gain(LED, rx, m=1.0, area_m2=1e-4, fov_rad=math.pi / 2, n=1.5)
    assert h.shape == (1, 1)
    assert h[0, 0] == pytest.approx(1.549372e-5, rel=1e-6)


def test_los_gain_off_axis_and_fov():
    # receiver 1 m off axis: d^2 = 1 + 2.15^2 = 5.6225, cos = 2.15 / 2.371181 = 0.906721,
    # psi = 24.96 deg. m = 2, FOV 60 deg: g = 2.25 / 0.75 = 3,
    # H = 3 * 1e-4 * 3 / (2 pi) * cos^2 * cos / d^2 = 1.432394e-4 * 0.745451 / 5.6225 = 1.899123e-5
    rx = np.array([[1.0, 0.0, 0.85]])
    h = los_gain(LED, rx, m=2.0, area_m2=1e-4, fov_rad=math.radians(60), n=1.5)
    assert h[0, 0] == pytest.approx(1.899123e-5, rel=1e-5)
    # the same receiver with a 20 deg FOV does not see the LED (psi = 24.96 deg)
    assert los_gain(LED, rx, m=2.0, area_m2=1e-4, fov_rad=math.radians(20), n=1.5)[0, 0] == 0.0
    # and with 25 deg it does
    assert los_gain(LED, rx, m=2.0, area_m2=1e-4, fov_rad=math.radians(25), n=1.5)[0, 0] > 0.0


def test_los_gain_zero_behind_and_shapes():
    rx = np.array([[0.0, 0.0, 3.5], [0.2, 0.1, 0.0], [4.0, 4.0, 0.0]])
    tx = np.array([[0.0, 0.0, 3.0], [1.0, 1.0, 3.0]])
    h = los_gain(tx, rx, 1.0, 1e-4, math.pi / 2, 1.5)
    assert h.shape == (3, 2)
    assert np.all(h[0] == 0.0)  # above the LED: behind the emitter
    assert np.all(h[1:] > 0)


def test_los_reciprocity_for_lambertian_order_one():
    # With m = 1 both ends have the same cos * cos / d^2 form: swapping transmitter and receiver
    # (and their normals) leaves (m+1)/(2 pi) cos(phi) cos(psi) / d^2 unchanged.
    rng = np.random.default_rng(1)
    a = np.column_stack([rng.uniform(0, 5, 6), rng.uniform(0, 5, 6), np.full(6, 3.0)])
    b = np.column_stack([rng.uniform(0, 5, 9), rng.uniform(0, 5, 9), np.full(9, 0.85)])
    ab = los_gain(a, b, 1.0, 1e-4, math.pi / 2, 1.0)
    ba = los_gain(b, a, 1.0, 1e-4, math.pi / 2, 1.0, tx_normal=(0, 0, 1), rx_normal=(0, 0, -1))
    np.testing.assert_allclose(ab, ba.T, rtol=1e-12)


@given(area=st.floats(1e-6, 1e-2), scale=st.floats(0.1, 10.0))
@settings(max_examples=30, deadline=None)
def test_los_gain_scaling(area, scale):
    # Linear in the area; a room scaled by s scales the gain by 1/s^2 (all angles unchanged).
    tx = np.array([[1.0, 2.0, 3.0], [4.0, 1.0, 3.0]])
    rx = np.array([[2.0, 2.0, 0.85], [0.5, 4.0, 0.85]])
    h1 = los_gain(tx, rx, 1.3, 1e-4, math.radians(80), 1.5)
    h2 = los_gain(tx, rx, 1.3, area, math.radians(80), 1.5)
    np.testing.assert_allclose(h2, h1 * area / 1e-4, rtol=1e-10)
    h3 = los_gain(tx * scale, rx * scale, 1.3, 1e-4, math.radians(80), 1.5)
    np.testing.assert_allclose(h3, h1 / scale**2, rtol=1e-10)


def test_illuminance_directly_below_and_off_axis():
    # I(0)/P = (m+1) eta / (2 pi) = 229.4 / 6.283185 = 36.51014 cd/W
    # below: E/P = 36.51014 / 4.6225 = 7.898355 lx/W
    # off axis (1 m): 36.51014 * (4.6225 / 5.6225) / 5.6225 = 36.51014 * 0.822143 / 5.6225 = 5.338651 lx/W
    ipw = 2 * 114.7 / (2 * math.pi)
    rx = np.array([[0.0, 0.0, 0.85], [1.0, 0.0, 0.85]])
    e = illuminance_per_watt(LED, rx, 1.0, ipw)
    assert e[0, 0] == pytest.approx(7.898355, rel=1e-6)
    assert e[1, 0] == pytest.approx(5.338651, rel=1e-6)


def _komine_scalar(x, y):
    """Independent scalar implementation of Eq. 3 for the Komine room (not using isci)."""
    m = -math.log(2) / math.log(math.cos(math.radians(70)))
    i0 = 3600 * 0.73  # cd per lamp
    e = 0.0
    for lx, ly in ((1.25, 1.25), (1.25, 3.75), (3.75, 1.25), (3.75, 3.75)):
        h = 3.0 - 0.85
        d = math.sqrt((x - lx) ** 2 + (y - ly) ** 2 + h * h)
        c = h / d
        e += i0 * c**m * c / d**2
    return e


def test_komine_2004_room_independent():
    sc = load_scenario(ROOT / "examples" / "komine2004.toml")
    s = System(sc)
    e = s.illuminance(s.baseline_powers())
    # hand values (see module docs): below a lamp 568.5 + 2 * 119.6 + 52.3 = 860.0 lx,
    # room centre 4 * 221.7 = 886.8 lx, exact corner 221.7 + 2 * 38.45 + 16.0 = 314.6 lx
    assert _komine_scalar(1.25, 1.25) == pytest.approx(860.0, rel=2e-3)
    assert _komine_scalar(2.5, 2.5) == pytest.approx(886.8, rel=2e-3)
    assert _komine_scalar(0.0, 0.0) == pytest.approx(314.6, rel=2e-3)
    # the vectorised map equals the scalar implementation at every 7th grid point
    idx = np.arange(0, s.n_points, 7)
    ref = np.array([_komine_scalar(x, y) for x, y in s.xy[idx]])
    np.testing.assert_allclose(e[idx], ref, rtol=1e-10)
    # the published range (Komine 2004: minimum about 300 lx at the corners) and symmetry
    assert 300 < e.min() < 330
    E = e.reshape(s.grid_shape)
    np.testing.assert_allclose(E, E[::-1, :], rtol=1e-12)
    np.testing.assert_allclose(E, E[:, ::-1], rtol=1e-12)
    np.testing.assert_allclose(E, E.T, rtol=1e-12)


def test_thermal_and_constant_noise_by_hand():
    p = NoiseParams()
    # C = 112 pF/cm^2 * 1 cm^2 = 1.12e-10 F
    # feedback: 8 pi k T / G * C I2 B^2 = 8 pi 1.380649e-23 295 / 10 * 1.12e-10 * 0.562 * 1e16 = 6.4430e-15
    # FET: 16 pi^2 k T Gamma / gm * C^2 I3 B^3 = 3.21631e-17 * 1.2544e-20 * 0.0868 * 1e24 = 3.50205e-14
    assert p.capacitance_f == pytest.approx(1.12e-10)
    assert thermal_variance(p) == pytest.approx(6.4430e-15 + 3.50205e-14, rel=1e-4)
    # background shot: 2 q I_B I2 B = 2 * 1.602177e-19 * 5.1e-3 * 0.562 * 1e8 = 9.18431e-14
    assert constant_variance(p) == pytest.approx(9.18431e-14 + 4.14635e-14, rel=1e-4)
    assert constant_variance(p, "shot-limited") == 0.0


def test_snr_models():
    p = NoiseParams()
    pr = 1e-5
    # shot-limited: R P / (2 q B) = 5.3e-6 / (2 * 1.602177e-19 * 1e8) = 5.3e-6 / 3.204353e-11 = 1.654000e5
    assert snr(pr, p, "shot-limited") == pytest.approx(1.654000e5, rel=1e-6)
    # full: (R P)^2 / (2 q R P B + c0) = 2.809e-11 / (1.698307e-16 + 1.333066e-13) = 210.458
    assert snr(pr, p, "full") == pytest.approx(210.458, rel=1e-5)
    assert snr_db(100.0) == pytest.approx(20.0)


@given(lam_db=st.floats(-10, 120), model=st.sampled_from(["full", "shot-limited"]),
       ib=st.floats(0, 1e-2), bw=st.floats(1e3, 1e9))
@settings(max_examples=60, deadline=None)
def test_required_received_power_inverts_snr(lam_db, model, ib, bw):
    p = NoiseParams(background_current_a=ib, bandwidth_hz=bw)
    lam = 10 ** (lam_db / 10)
    pr = required_received_power(lam, p, model)
    assert pr > 0
    assert snr(pr, p, model) == pytest.approx(lam, rel=1e-9)
    # monotone: slightly less power misses the threshold
    assert snr(pr * (1 - 1e-6), p, model) < lam


def test_default_threshold_equivalent_to_1500_lx(paper):
    paper = paper.with_overrides({"leds.eta_lm_per_w": 114.7})  # the parameters.md value
    # kappa = h_L / e = (m+1) A g / (2 pi I0/P) = A n^2 / eta = 1e-4 * 2.25 / 114.7 = 1.961639e-6 W/lx
    # SNR = R kappa E / (2 q B) = 0.53 * 1.961639e-6 * 1500 / 3.204353e-11 = 4.866826e7 -> 76.8724 dB
    assert shot_limited_snr_of_illuminance(paper, 1500.0) == pytest.approx(4.866826e7, rel=1e-6)
    s = System(paper.with_overrides({"receiver.grid_spacing_m": 0.25}))
    assert s.snr_threshold_db == pytest.approx(76.8724, abs=1e-4)


def test_snr_proportional_to_illuminance_in_paper_model(coarse_system):
    # m = 1 and Psi = 90 deg: SNR / E is the same constant at every point (parameters.md note)
    s = coarse_system
    rng = np.random.default_rng(0)
    p = rng.uniform(10, 80, s.n_leds)
    ratio = s.snr(p) / s.illuminance(p)
    np.testing.assert_allclose(ratio, ratio[0], rtol=1e-10)
    # the full model breaks the proportionality
    full = s.snr(p, model="full") / s.illuminance(p)
    assert np.ptp(full) / full.mean() > 1e-3
