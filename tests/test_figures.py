"""Figure content (issue 9 item 6): shared colour scales, labelled contours, PNGs written."""

from __future__ import annotations

import numpy as np

from isci.physics.noise import snr_db
from isci.reporting import figures
from isci.scenario import default_scenario
from isci.system import System


def test_fig2_maps_share_one_colour_scale_per_quantity(tmp_path, monkeypatch):
    """2a/2c/2e get the same (vmin, vmax) = range of the SNR in dB over all three maps, and
    2b/2d/2f the range of the illuminance; only the baseline maps carry threshold contours,
    labelled in dB / lx."""
    s = System(default_scenario().with_overrides({"receiver.grid_spacing_m": 0.1}))
    P = {"baseline": s.baseline_powers(), "uniformity": np.full(8, 20.0), "enhanced": np.linspace(10, 80, 8)}
    calls = []
    monkeypatch.setattr(figures, "map_figure", lambda system, values, path, title, cbar, contours=None, cmap="viridis",
                        vmin=None, vmax=None, contour_unit="": calls.append((path.name, vmin, vmax, contours,
                                                                              contour_unit)) or path)
    figures.fig2_maps(s, P, tmp_path)
    by = {c[0]: c for c in calls}
    sdb = np.concatenate([snr_db(s.snr(p)) for p in P.values()])
    ill = np.concatenate([s.illuminance(p) for p in P.values()])
    for n in ("fig2a.png", "fig2c.png", "fig2e.png"):
        assert by[n][1:3] == (sdb.min(), sdb.max()) and by[n][4] == "dB"
    for n in ("fig2b.png", "fig2d.png", "fig2f.png"):
        assert by[n][1:3] == (ill.min(), ill.max()) and by[n][4] == "lx"
    assert [c[2] for c in by["fig2a.png"][3]] == ["Lambda_avg", "Lambda_dev"]
    assert by["fig2c.png"][3] is None and by["fig2e.png"][3] is None


def test_all_figures_write_pngs_with_a_mode_mismatch(tmp_path):
    """Every figure renders, also with a timeline whose chosen mode differs from the true one."""
    s = System(default_scenario().with_overrides({"receiver.grid_spacing_m": 0.1}))
    T = 40
    t = np.arange(T) * 0.1
    xy = np.column_stack([np.linspace(2.5, 2.6, T), np.linspace(0.2, 3.2, T)])
    true_mode = np.array(["no_user"] * 5 + ["uniformity"] * 20 + ["enhanced"] * 15)
    mode = true_mode.copy()
    mode[10] = "enhanced"
    tl = {"t_s": t, "true_xy": xy, "est_xy": xy + 0.02, "occupied": np.ones(T, bool), "detected": np.ones(T, bool),
          "error_m": np.full(T, 0.03), "mode": mode, "true_mode": true_mode, "total_power_w": np.full(T, 200.0)}
    P = {"baseline": s.baseline_powers(), "uniformity": np.full(8, 20.0), "enhanced": np.full(8, 40.0)}
    paths = figures.all_figures(s, P, tl, tmp_path)
    assert len(paths) == 9
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
