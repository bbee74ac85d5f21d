"""Time-resolved channel (issue 12, item 3) and ``isci channel`` (must-hold 6 names)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from isci.cli import main
from isci.physics import radiosity as R
from isci.physics.impulse import C_LIGHT_M_S, TimeModel, bandwidth_3db, delay_metrics

DIMS = (3.0, 2.0, 2.5)
RHO = {"floor": 0.3, "ceiling": 0.8, "x0": 0.6, "x1": 0.5, "y0": 0.7, "y1": 0.6}
LED = np.array([[1.1, 0.8, 2.5], [2.0, 1.3, 2.5]])


@pytest.fixture(scope="module")
def tm():
    return TimeModel(DIMS, RHO, LED, 1.0, [0.3, 0.7], 0.25, 0.5e-9, 4)


def test_orders_integrate_to_the_steady_state(tm):
    """sum_t h^(n)(t) = the steady-state DC gain of bounce n on the same patches (every order,
    including the meet-in-the-middle order 3 and the hopped order 4)."""
    rx = np.array([[0.7, 0.5, 0.8], [2.4, 1.5, 0.9]])
    A, n, fov = 1e-4, 1.5, math.pi / 2
    res = tm.responses(rx, (0, 0, 1.0), A, fov, n)
    S = R.RoomSurfaces(DIMS, RHO, 0.25)
    E0 = R.emission_irradiance(S, LED, 1.0, order=6) @ np.array([0.3, 0.7])
    orders = R.solve_radiosity(R.Transport(S), E0[:, None], 4).orders
    g = A * n**2 * R.receiver_factors(S, rx, True)
    for k in range(1, 5):
        assert res.h[:, k].sum(axis=1) == pytest.approx((g @ orders[k - 1])[:, 0], rel=1e-9)


def test_los_and_first_arrival_delays(tm):
    rx = np.array([[0.7, 0.5, 0.8]])
    H = np.array([[1e-6, 2e-6]])
    res = tm.responses(rx, (0, 0, 1.0), 1e-4, math.pi / 2, 1.5, los_gain=H)
    d = np.linalg.norm(LED - rx, axis=1)
    bins = np.nonzero(res.h[0, 0])[0]
    assert list(bins) == sorted(set((d / C_LIGHT_M_S / 0.5e-9).astype(int)))
    # the first reflected light arrives after the shortest LED -> surface -> receiver path >= LOS
    first1 = np.nonzero(res.h[0, 1])[0].min()
    assert first1 * 0.5e-9 >= d.min() / C_LIGHT_M_S - 0.5e-9


def test_delay_metrics_two_impulses():
    # h = a at t1, b at t2 (bin centres): mean = (a t1 + b t2)/(a+b), rms = sqrt(ab) |t2 - t1| / (a+b)
    dt = 1e-9
    h = np.zeros(40)
    h[3], h[13] = 3.0, 1.0
    mean, excess, rms = delay_metrics(h, dt)
    t1, t2 = 3.5e-9, 13.5e-9
    assert mean == pytest.approx((3 * t1 + t2) / 4)
    assert excess == pytest.approx(mean - t1)
    assert rms == pytest.approx(math.sqrt(3.0) * 10e-9 / 4)


def test_bandwidth_two_impulses():
    # |H(f)|^2 = a^2 + b^2 + 2ab cos(2 pi f tau); -3 dB where it is (a+b)^2 / 2
    dt, a, b, tau = 1e-9, 1.0, 0.8, 10e-9
    h = np.zeros(64)
    h[0], h[10] = a, b
    f, capped = bandwidth_3db(h, dt, oversample=64)
    cosx = ((a + b) ** 2 / 2 - a * a - b * b) / (2 * a * b)
    f_hand = math.acos(cosx) / (2 * math.pi * tau)
    assert not capped
    assert f == pytest.approx(f_hand, rel=2e-3)
    # a single impulse never drops: capped at the Nyquist frequency of the bins
    f1, c1 = bandwidth_3db(np.eye(1, 32)[0], dt)
    assert c1 and f1 == pytest.approx(0.5 / dt)


def test_channel_command_json(tmp_path):
    sc = tmp_path / "small.toml"
    sc.write_text(
        '[room]\nlength_m = 3.0\nwidth_m = 2.0\nheight_m = 2.5\n'
        '[leds]\nlayout = "explicit"\npositions_m = [[1.0, 0.8], [2.0, 1.2], [1.6, 0.5]]\np_fixed_w = 20.0\n'
        '[receiver]\ngrid_spacing_m = 0.25\n'
        '[sensing]\nfloor_element_m = 0.25\n'
        '[reflections]\npatch_m = 0.25\ntime_patch_m = 0.5\nmap_spacing_m = 1.0\n')
    out = tmp_path / "ch.json"
    png = tmp_path / "ch.png"
    assert main(["channel", str(sc), "--json", str(out), "--figure", str(png)]) == 0
    ch = json.loads(out.read_text())["channel"]
    for key in ("rms_delay_spread_s", "bandwidth_3db_hz"):
        assert set(ch[key]) == {"min", "mean", "max"}
        assert 0 < ch[key]["min"] <= ch[key]["mean"] <= ch[key]["max"]
    assert {"0", "1", "2", "3", "4+", "total"} <= set(ch["dc_gain"])
    tot = sum(ch["dc_gain"][k]["mean"] for k in ("0", "1", "2", "3", "4+"))
    assert ch["dc_gain"]["total"]["mean"] == pytest.approx(tot, rel=1e-12)
    assert png.stat().st_size > 1000


def test_channel_command_bad_arguments(tmp_path, capsys):
    out = tmp_path / "x.json"
    assert main(["channel", "--bounces", "0", "--json", str(out)]) == 2
    assert main(["channel", "--map-spacing", "-1", "--json", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert all(line.startswith("isci: error:") for line in err)
    assert not out.exists()


def test_round_off_is_not_an_arrival():
    h = np.zeros(50)
    h[:] = 1e-22  # FFT round-off level
    h[10], h[20] = 1.0, 0.5
    _, excess, _ = delay_metrics(h, 1e-9)
    mean = (10.5 * 1.0 + 20.5 * 0.5 + 1e-22 * (np.arange(50) + 0.5).sum()) / (1.5 + 48e-22) * 1e-9
    assert excess == pytest.approx(mean - 10.5e-9, rel=1e-9)
