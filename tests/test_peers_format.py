"""The peers benchmark's plumbing (issue 12, item 6), without the peers: the runners' JSON format
with a fake peer, the documented constant factors and the shape statistics. The comparison
itself runs only in ``make bench`` (benchmarks/bench_reflections_peers.py)."""

from __future__ import annotations

import importlib.util
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


def _load(name, path):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


room_format = _load("room_format", BENCH / "peers" / "room_format.py")
bench = _load("bench_reflections_peers", BENCH / "bench_reflections_peers.py")


def _fake_peer(room):
    """A fake peer: LOS = 1e-6 per receiver, each bounce 10x weaker, one delta per order."""
    R = len(room["receivers"]["positions_m"])
    K = room["bounces"]
    dt = room["ir_bin_s"]
    return {"peer": "fake", "peer_version": "0", "n_patches": 1,
            "dc_gain": [[1e-6 * 10.0**-k] * R for k in range(K + 1)],
            "impulse": {"bin_s": dt, "t0_s": 0.0,
                        "per_order": [[room_format.bin_impulse([10.1e-9 + k * 5e-9], [1e-6 * 10.0**-k], dt)] * R
                                      for k in range(K + 1)]},
            "elapsed_s": {"total": 0.5, "first_receiver": 0.4, "per_further_receiver": 0.05}}


def test_runner_json_format(tmp_path):
    fin, fout = tmp_path / "room.json", tmp_path / "out.json"
    fin.write_text(json.dumps(bench.ROOM))
    assert room_format.main(_fake_peer, [str(fin), str(fout)]) == 0
    out = json.loads(fout.read_text())
    K, R = bench.ROOM["bounces"], len(bench.ROOM["receivers"]["positions_m"])
    assert np.shape(out["dc_gain"]) == (K + 1, R)
    assert len(out["impulse"]["per_order"]) == K + 1 and len(out["impulse"]["per_order"][0]) == R
    assert out["peak_rss_mb"] > 0 and out["elapsed_s"]["wall_total"] >= 0 and "python" in out
    # a delta of weight w at t lands in bin floor(t / dt) with height w / dt, so it integrates to w
    h = np.asarray(out["impulse"]["per_order"][1][0])
    dt = bench.ROOM["ir_bin_s"]
    assert h.sum() * dt == pytest.approx(1e-7)
    assert int(np.argmax(h)) == int(15.1e-9 // dt)


def test_runner_reports_errors_as_json(tmp_path):
    fin, fout = tmp_path / "room.json", tmp_path / "out.json"
    fin.write_text(json.dumps({"room_m": [1, 1, 1]}))  # incomplete room
    assert room_format.main(_fake_peer, [str(fin), str(fout)]) == 1
    assert "misses" in json.loads(fout.read_text())["error"]


def test_documented_factors():
    room = bench.ROOM
    g = 1.5**2 / math.sin(math.radians(85.0)) ** 2
    assert bench.concentrator_gain(room) == pytest.approx(g)
    raw = np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]])
    np.testing.assert_allclose(bench.corrected("vlc-rm", raw, room), raw * g)
    v = bench.corrected("vlppy", raw[:2], room)
    np.testing.assert_allclose(v[0], raw[0])
    np.testing.assert_allclose(v[1], raw[1] / math.pi)
    assert bench.agreement(np.array([[1.01, 0.98]]), np.array([[1.0, 1.0]])) == [pytest.approx(0.02)]


def test_shape_statistics_by_hand():
    dt = 1e-9
    h = np.zeros(10)
    h[2] = h[4] = 1.0  # bin centres 2.5 ns and 4.5 ns: mean 3.5 ns, RMS spread 1 ns
    s = bench.shape_stats(h, dt)
    assert s["mean_delay_s"] == pytest.approx(3.5e-9)
    assert s["rms_delay_spread_s"] == pytest.approx(1e-9)
    assert bench.l1_shape_distance(h, 3 * h, dt) == pytest.approx(0.0)
    g = np.zeros(10)
    g[7] = 1.0
    assert bench.l1_shape_distance(h, g, dt) == pytest.approx(1.0)


def test_patch_count():
    assert bench.n_patches(bench.ROOM, 0.1) == 11_000
    assert bench.n_patches(bench.ROOM, 0.25) == 1_760
