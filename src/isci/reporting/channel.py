"""The ``channel`` section: per-bounce DC gains over the grid, delay spread and 3-dB bandwidth
over a map of the room, an example impulse response (``isci channel``; docs/reflections.md).

The transmitter is the whole LED array sending one signal, each LED at its baseline power
share ``w_i = p_i / sum p`` (``leds.p_fixed_w``), so every gain is W received per W emitted
in total. DC gains per bounce order come from the steady-state radiosity on
``reflections.patch_m`` patches at every communication grid point (L points, the
communication PD model: area, FOV, concentrator, facing up). Delay spread and bandwidth come
from the binned impulse responses (:mod:`isci.physics.impulse`, ``reflections.time_patch_m``
patches, ``reflections.time_bin_s`` bins, ``reflections.channel_bounces`` bounces) at the
points of a ``reflections.map_spacing_m`` map on the same plane.
"""

from __future__ import annotations

import math

import numpy as np

from ..physics.channel import los_gain
from ..physics.impulse import C_LIGHT_M_S, TimeModel, bandwidth_3db, delay_metrics
from ..physics.radiosity import RoomLight

__all__ = ["channel_section", "channel_figure", "render_channel"]


def _stats(x) -> dict:
    x = np.asarray(x, float)
    return {"min": float(x.min()), "mean": float(x.mean()), "max": float(x.max())}


def channel_section(system, bounces: int | None = None, map_spacing_m: float | None = None) -> dict:
    """The JSON ``channel`` section of a :class:`isci.system.System` (see docs/reflections.md).

    Fields: ``bounces``, ``dc_gain`` (per order "0" = LOS, "1".."K", "K+1+" the rest, "total";
    each {min, mean, max} over the L grid points, W/W), ``reflected_share`` ({min, mean, max} of
    the non-LOS fraction), ``rms_delay_spread_s``, ``mean_excess_delay_s``, ``bandwidth_3db_hz``
    (each {min, mean, max} over the map), ``bandwidth_capped_points``, ``map`` (xy_m,
    rms_delay_spread_s, shape), ``example`` (one receiver's binned h per order), and the
    discretisation: ``patch_m``, ``time_patch_m``, ``time_bin_s``, ``rescale`` (fine/coarse DC
    gain factors per order, {min, mean, max}).
    """
    sc = system.scenario
    rf = sc.reflections
    r = sc.receiver
    K = int(bounces or rf.channel_bounces)
    spacing = float(map_spacing_m or rf.map_spacing_m)
    p = system.baseline_powers()
    w = p / p.sum()
    fov = math.radians(r.fov_deg)
    up = (0.0, 0.0, 1.0)
    rl = RoomLight(sc, system.led_xyz, system.luminaire, bounces=None, keep_orders=K)
    orders = rl.result.orders  # K arrays (P, M)
    cols = [o @ w for o in orders] + [rl.B @ w - sum(o @ w for o in orders)]
    X = np.column_stack(cols)  # (P, K+1)
    g_fine = rl.pd_gain(system.rx_xyz, r.area_m2, fov, r.refractive_index, r.filter_gain, up, X)  # (L, K+1)
    los = system.gain_los @ w
    dc = {"0": _stats(los)}
    for n in range(1, K + 1):
        dc[str(n)] = _stats(g_fine[:, n - 1])
    dc[f"{K + 1}+"] = _stats(g_fine[:, K])
    total = los + g_fine.sum(axis=1)
    dc["total"] = _stats(total)
    # map
    room = sc.room
    nx = max(1, int(round(room.length_m / spacing)))
    ny = max(1, int(round(room.width_m / spacing)))
    mx = (np.arange(nx) + 0.5) * room.length_m / nx
    my = (np.arange(ny) + 0.5) * room.width_m / ny
    gx, gy = np.meshgrid(mx, my)
    pts = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, room.receiver_z_m)])
    tm = TimeModel((room.length_m, room.width_m, room.height_m), sc.surface_reflectivities(), system.led_xyz,
                   sc.leds.m, w, rf.time_patch_m, rf.time_bin_s, K, system.luminaire, rf.emission_order, rf.pd_order)
    steady = rl.pd_gain(pts, r.area_m2, fov, r.refractive_index, r.filter_gain, up, X[:, :K])
    H_los = los_gain(system.led_xyz, pts, sc.leds.m, r.area_m2, fov, r.refractive_index, r.filter_gain,
                     luminaire=system.luminaire)
    res = tm.responses(pts, up, r.area_m2, fov, r.refractive_index, r.filter_gain, los_gain=H_los, steady=steady)
    h = res.total
    _, excess, rms = delay_metrics(h, res.dt_s)
    bw, capped = bandwidth_3db(h, res.dt_s)
    centre = int(np.argmin(((pts[:, :2] - [room.length_m / 2, room.width_m / 2]) ** 2).sum(axis=1)))
    last = int(np.nonzero(res.h[centre].sum(axis=0))[0].max()) + 1
    return {
        "bounces": K,
        "transmitter": "all LEDs, one signal, baseline power shares p_i / sum p",
        "patch_m": rf.patch_m, "time_patch_m": rf.time_patch_m, "time_bin_s": rf.time_bin_s,
        "points": int(len(system.rx_xyz)),
        "dc_gain": dc,
        "reflected_share": _stats(1.0 - los / total),
        "map": {"spacing_m": spacing, "shape": [ny, nx], "xy_m": pts[:, :2].tolist(),
                "rms_delay_spread_s": rms.tolist(), "bandwidth_3db_hz": bw.tolist()},
        "rms_delay_spread_s": _stats(rms),
        "mean_excess_delay_s": _stats(excess),
        "bandwidth_3db_hz": _stats(bw),
        "bandwidth_capped_points": int(capped.sum()),
        "bandwidth_cap_hz": 0.5 / res.dt_s,
        "rescale": {str(n): _stats(res.rescale[:, n - 1]) for n in range(1, K + 1)},
        "example": {"xy_m": pts[centre, :2].tolist(), "t0_s": 0.0, "dt_s": res.dt_s,
                    "h_per_bin": {str(n): res.h[centre, n, :last].tolist() for n in range(K + 1)},
                    "rms_delay_spread_s": float(rms[centre]), "bandwidth_3db_hz": float(bw[centre])},
        "speed_of_light_m_s": C_LIGHT_M_S,
    }


def render_channel(ch: dict) -> str:
    """Summary table of a ``channel`` section."""
    lines = [f"channel: {ch['points']} grid points, {ch['bounces']} bounces (+ the rest), "
             f"patches {ch['patch_m']} m (DC) / {ch['time_patch_m']} m (time), bins {ch['time_bin_s'] * 1e9:.2f} ns"]
    hdr = f"{'quantity':<28}{'min':>12}{'mean':>12}{'max':>12}"
    lines += [hdr, "-" * len(hdr)]
    for k, v in ch["dc_gain"].items():
        name = "DC gain LOS [W/W]" if k == "0" else f"DC gain order {k} [W/W]"
        lines.append(f"{name:<28}{v['min']:>12.4e}{v['mean']:>12.4e}{v['max']:>12.4e}")
    v = ch["reflected_share"]
    lines.append(f"{'reflected share [%]':<28}{100 * v['min']:>12.2f}{100 * v['mean']:>12.2f}{100 * v['max']:>12.2f}")
    for key, name, sc in (("rms_delay_spread_s", "RMS delay spread [ns]", 1e9),
                          ("mean_excess_delay_s", "mean excess delay [ns]", 1e9),
                          ("bandwidth_3db_hz", "3-dB bandwidth [MHz]", 1e-6)):
        v = ch[key]
        lines.append(f"{name:<28}{v['min'] * sc:>12.3f}{v['mean'] * sc:>12.3f}{v['max'] * sc:>12.3f}")
    if ch["bandwidth_capped_points"]:
        lines.append(f"({ch['bandwidth_capped_points']} map points never drop 3 dB below DC before "
                     f"{ch['bandwidth_cap_hz'] / 1e6:.0f} MHz: reported at that cap)")
    return "\n".join(lines)


def channel_figure(ch: dict, path) -> None:
    """Delay-spread map and the example impulse response by bounce order, one PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mp = ch["map"]
    ny, nx = mp["shape"]
    rms = np.asarray(mp["rms_delay_spread_s"]).reshape(ny, nx) * 1e9
    xy = np.asarray(mp["xy_m"])
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.2))
    ext = [0, xy[:, 0].max() + xy[:, 0].min(), 0, xy[:, 1].max() + xy[:, 1].min()]
    im = a.imshow(rms, origin="lower", extent=ext, cmap="viridis")
    fig.colorbar(im, ax=a, label="RMS delay spread [ns]")
    a.set_xlabel("x [m]")
    a.set_ylabel("y [m]")
    a.set_title("delay spread on the receiving plane")
    ex = ch["example"]
    dt = ex["dt_s"]
    for k, hv in ex["h_per_bin"].items():
        hv = np.asarray(hv)
        t = (np.arange(len(hv)) + 0.5) * dt * 1e9
        b.step(t, hv / dt, where="mid", label="LOS" if k == "0" else f"bounce {k}")
    b.set_yscale("log")
    b.set_xlabel("t [ns]")
    b.set_ylabel("h(t) [1/s]")
    b.set_title(f"impulse response at ({ex['xy_m'][0]:.2f}, {ex['xy_m'][1]:.2f}) m")
    b.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
