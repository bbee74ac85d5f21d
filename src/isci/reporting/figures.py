"""PNG figures of the reproduction (paper Figs. 2-4 and a mode/power timeline).

matplotlib is imported inside the functions (Agg backend), so importing this module and
``isci reproduce --no-figures`` stay fast. Every function takes arrays (or a
:class:`~isci.system.System` for the geometry), writes one PNG and returns its path.

- ``fig2a``..``fig2f``: SNR (dB) and illuminance (lx) maps for the baseline, uniformity and
  enhanced modes on the receiving-plane grid, with the hull C, the MEC (receiving plane I),
  the MIC (activity area W), the LEDs and the sensing PDs. The three SNR maps (2a, 2c, 2e)
  share one colour scale, and so do the three illuminance maps (2b, 2d, 2f), so the
  uniformity gain is visible. On the baseline maps the Lambda_avg (red) and Lambda_dev
  (violet; the paper's purple, lighter to show on dark colours) contours of paper Sec. IV-A
  are drawn and labelled with their values in dB (E_avg / E_dev in lx on the illuminance map).
  Legends sit below the map, outside the data.
- ``fig3``: actual trajectory coloured by time (colour bar, arrows in the direction of
  travel, entry and exit marked) and the estimated trajectory (red dashed) on the floor plan.
- ``fig4``: localisation error over time.
- ``timeline``: true mode (thick grey) and chosen mode (thin blue), steps where they differ
  shaded and marked, and the total optical power, over time; legends above the panels.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["map_figure", "fig2_maps", "trajectory_figure", "error_figure", "timeline_figure", "all_figures"]

_DPI = 110


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path, layout: bool = True) -> Path:
    """Lay out, write the PNG atomically (``isci.io.save_figure``: temp file in the same folder,
    fsync, rename; never a partial PNG) and free the figure, also when the write fails."""
    from ..io import save_figure

    try:
        if layout:
            fig.tight_layout()
        return save_figure(fig, path, dpi=_DPI)
    finally:
        _plt().close(fig)


def _mic_effects():
    from matplotlib import patheffects

    return [patheffects.withStroke(linewidth=3.4, foreground="k")]


def _draw_regions(ax, system, leds: bool = True, pds: bool = True, mic_colour: str = "w") -> list:
    """Room outline, hull C (grey), MEC = I boundary (black dashed), MIC = W (white with a black
    edge, visible on any colour), LEDs (yellow triangles) and sensing PDs (cyan squares).

    Returns legend handles (proxies drawn like the map, so no entry is white on white)."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle, Polygon, Rectangle

    reg = system.regions
    L, W = reg.room
    fx = _mic_effects() if mic_colour == "w" else None
    ax.add_patch(Rectangle((0, 0), L, W, fill=False, lw=1.0, ec="k"))
    ax.add_patch(Polygon(reg.hull, closed=True, fill=False, lw=1.2, ec="0.35", ls="-"))
    ax.add_patch(Circle(reg.mec.center, reg.mec.radius, fill=False, lw=1.4, ec="k", ls="--"))
    ax.add_patch(Circle(reg.mic.center, reg.mic.radius, fill=False, lw=1.6, ec=mic_colour, ls="-", path_effects=fx))
    handles = [Line2D([], [], color="0.35", lw=1.2, label="hull C"),
               Line2D([], [], color="k", lw=1.4, ls="--", label="MEC (plane I)"),
               Line2D([], [], color=mic_colour, lw=1.6, path_effects=fx, label="MIC (area W)")]
    if leds:
        ax.plot(system.led_xyz[:, 0], system.led_xyz[:, 1], "^", ms=7, mfc="yellow", mec="k", ls="")
        handles.append(Line2D([], [], marker="^", ms=7, mfc="yellow", mec="k", ls="", label="LED"))
    if pds:
        pd = np.asarray(system.pd_xyz)
        ax.plot(pd[:, 0], pd[:, 1], "s", ms=4.5, mfc="cyan", mec="k", ls="")
        handles.append(Line2D([], [], marker="s", ms=4.5, mfc="cyan", mec="k", ls="", label="sensing PD"))
    ax.set_xlim(0, L)
    ax.set_ylim(0, W)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    return handles


def map_figure(system, values, path, title: str, cbar_label: str, contours=None, cmap: str = "viridis",
               vmin: float | None = None, vmax: float | None = None, contour_unit: str = "") -> Path:
    """One map of ``values`` (L,) on the grid, with the regions, LEDs, PDs and optional contours.

    Parameters
    ----------
    values : ndarray (L,)
        Values at ``system.xy`` (row-major, ``reshape(ny, nx)``).
    contours : list of (level, colour, label), optional
        Iso-lines drawn on the map (e.g. Lambda_avg / Lambda_dev), labelled on the map and in
        the legend with their value in ``contour_unit``.
    vmin, vmax : float, optional
        Colour-scale limits (shared between the maps of one quantity); default: the data's.
    """
    plt = _plt()
    from matplotlib.lines import Line2D

    ny, nx = system.grid_shape
    Z = np.asarray(values, dtype=float).reshape(ny, nx)
    fig, ax = plt.subplots(figsize=(5.4, 5.6))
    L, W = system.regions.room
    im = ax.imshow(Z, origin="lower", extent=(0, L, 0, W), cmap=cmap, interpolation="nearest", vmin=vmin, vmax=vmax)
    cb = fig.colorbar(im, ax=ax, shrink=0.8)
    cb.set_label(cbar_label)
    handles = _draw_regions(ax, system)
    for level, colour, label in contours or []:
        text = f"{label} = {level:.2f} {contour_unit}".strip()
        if np.nanmin(Z) < level < np.nanmax(Z):
            cs = ax.contour(system.xs, system.ys, Z, levels=[level], colors=[colour], linewidths=1.6)
            ax.clabel(cs, fmt={cs.levels[0]: f"{level:.2f} {contour_unit}".strip()}, fontsize=7, inline=True)
        else:
            text += " (not reached)"
        handles.append(Line2D([], [], color=colour, lw=1.6, label=text))
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=3, fontsize=7,
              frameon=True, facecolor="0.88", edgecolor="0.6")
    ax.set_title(title, fontsize=9.5)
    return _save(fig, path)


def _common_range(maps) -> tuple[float, float]:
    v = np.concatenate([np.asarray(m, dtype=float).ravel() for m in maps])
    v = v[np.isfinite(v)]
    return (float(v.min()), float(v.max())) if v.size else (0.0, 1.0)


def fig2_maps(system, mode_powers: dict, out_dir) -> list[Path]:
    """fig2a..fig2f: SNR and illuminance maps for baseline, uniformity and enhanced powers.

    The three SNR maps share one colour scale (the range over all three), and so do the three
    illuminance maps.

    Parameters
    ----------
    mode_powers : dict
        ``{"baseline": (M,), "uniformity": (M,), "enhanced": (M,)}`` optical powers, W.
    """
    from ..metrics import thresholds
    from ..physics.noise import snr_db

    out = Path(out_dir)
    ref = system.masks["reference"]
    names = ("baseline", "uniformity", "enhanced")
    P = {n: np.asarray(mode_powers[n], dtype=float) for n in names}
    snr = {n: system.snr(P[n]) for n in names}
    with np.errstate(divide="ignore"):
        sdb = {n: snr_db(snr[n]) for n in names}
    ill = {n: system.illuminance(P[n]) for n in names}
    s_rng, e_rng = _common_range(sdb.values()), _common_range(ill.values())
    paths = []
    letters = iter("abcdef")
    for name in names:
        s_avg, s_dev = thresholds(snr[name][ref])
        e_avg, e_dev = thresholds(ill[name][ref])
        base = name == "baseline"
        with np.errstate(divide="ignore"):
            sc_ = [(float(snr_db(s_avg)), "red", "Lambda_avg"), (float(snr_db(s_dev)), "violet", "Lambda_dev")] if base else None
        ec_ = [(e_avg, "red", "E_avg"), (e_dev, "violet", "E_dev")] if base else None
        tot = P[name].sum()
        paths.append(map_figure(system, sdb[name], out / f"fig2{next(letters)}.png",
                                f"SNR, {name} (total {tot:.1f} W)", "SNR [dB]", sc_, vmin=s_rng[0], vmax=s_rng[1],
                                contour_unit="dB"))
        paths.append(map_figure(system, ill[name], out / f"fig2{next(letters)}.png",
                                f"Illuminance, {name} (total {tot:.1f} W)", "illuminance [lx]", ec_,
                                cmap="inferno", vmin=e_rng[0], vmax=e_rng[1], contour_unit="lx"))
    return paths


def trajectory_figure(system, timeline: dict, path) -> Path:
    """fig3: actual trajectory coloured by time (colour bar; arrows in the direction of travel;
    entry and exit marked) and the estimated trajectory (red dashed) on the floor plan."""
    plt = _plt()
    from matplotlib.collections import LineCollection
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle

    fig, ax = plt.subplots(figsize=(6.4, 6.2))
    reg = system.regions
    ax.add_patch(Circle(reg.mec.center, reg.mec.radius, color="0.93", zorder=0))
    ax.add_patch(Circle(reg.mic.center, reg.mic.radius, color="#d9ead3", zorder=0))
    handles = _draw_regions(ax, system, mic_colour="green")
    t = np.asarray(timeline["t_s"], dtype=float)
    xy, est = np.asarray(timeline["true_xy"], float), np.asarray(timeline["est_xy"], float)
    ok = np.isfinite(xy).all(axis=1)
    seg_ok = ok[:-1] & ok[1:]
    segs = np.stack([xy[:-1], xy[1:]], axis=1)[seg_ok]
    if len(segs):
        lc = LineCollection(segs, cmap="viridis", lw=2.2, zorder=3)
        lc.set_array(t[:-1][seg_ok])
        lc.set_clim(t[0], t[-1] if t[-1] > t[0] else t[0] + 1)
        ax.add_collection(lc)
        cb = fig.colorbar(lc, ax=ax, shrink=0.85, pad=0.02)
        cb.set_label("time [s]")
        # arrows along the walk, about every 3 s of travel, pointing the way the person moved
        idx = np.flatnonzero(seg_ok)
        step = max(1, int(round(3.0 / max(float(np.median(np.diff(t))) if len(t) > 1 else 1.0, 1e-9))))
        for i in idx[::step]:
            d = xy[i + 1] - xy[i]
            if np.hypot(*d) > 1e-9:
                ax.annotate("", xy=xy[i + 1], xytext=xy[i], zorder=4,
                            arrowprops=dict(arrowstyle="-|>", color=plt.get_cmap("viridis")(
                                (t[i] - t[0]) / max(t[-1] - t[0], 1e-9)), lw=1.4, mutation_scale=13))
    ax.plot(est[:, 0], est[:, 1], "--", color="tab:red", lw=0.9, zorder=5)
    handles += [Line2D([], [], color=plt.get_cmap("viridis")(0.6), lw=2.2, label="actual (colour: time)"),
                Line2D([], [], color="tab:red", ls="--", lw=0.9, label="estimated")]
    occ = np.flatnonzero(timeline["occupied"])
    if occ.size:
        a, b = xy[occ[0]], xy[occ[-1]]
        if np.hypot(*(a - b)) < 0.05:  # the representative walk leaves through the door it came in by
            ax.plot(*a, "o", color="k", mfc="w", ms=8, mew=1.6, zorder=6)
            handles.append(Line2D([], [], marker="o", color="k", mfc="w", ms=8, mew=1.6, ls="",
                                  label="entry and exit (door)"))
        else:
            ax.plot(*a, "o", color="k", mfc="w", ms=7, zorder=6)
            ax.plot(*b, "s", color="k", mfc="k", ms=6, zorder=6)
            handles += [Line2D([], [], marker="o", color="k", mfc="w", ls="", ms=7, label="entry"),
                        Line2D([], [], marker="s", color="k", mfc="k", ls="", ms=6, label="exit")]
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=4, fontsize=7,
              framealpha=0.9)
    ax.set_title("Actual and estimated user trajectory", fontsize=10)
    return _save(fig, path)


def error_figure(timeline: dict, path) -> Path:
    """fig4: localisation error |x_hat - x| over time (m); missed detections marked."""
    plt = _plt()
    t, err = timeline["t_s"], timeline["error_m"]
    fig, ax = plt.subplots(figsize=(6.0, 3.4))
    ax.plot(t, err, "-", color="tab:red", lw=1.0, label="localisation error")
    missed = timeline["occupied"] & ~timeline["detected"]
    if missed.any():
        ax.plot(t[missed], np.zeros(missed.sum()), "x", color="k", ms=4, label="missed detection")
    if np.isfinite(err).any():
        ax.axhline(np.nanmean(err), color="0.4", ls=":", lw=1, label=f"mean {np.nanmean(err):.3f} m")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("localisation error [m]")
    ax.set_xlim(t[0], t[-1] if len(t) > 1 else t[0] + 1)
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=7, loc="lower left", bbox_to_anchor=(0.0, 1.0), ncol=3, frameon=False)
    ax.set_title("Localisation error over time", fontsize=10, pad=18)
    return _save(fig, path)


def timeline_figure(timeline: dict, path, p_fixed_total_w: float | None = None) -> Path:
    """Mode (true: thick grey; chosen: thin blue; differing steps shaded red and marked) and
    total optical power over time; legends above the panels, outside the data."""
    from ..control.controller import MODES

    plt = _plt()
    t = np.asarray(timeline["t_s"], dtype=float)
    code = {m: i for i, m in enumerate(MODES)}
    chosen = np.array([code[m] for m in timeline["mode"]])
    true = np.array([code[m] for m in timeline["true_mode"]])
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(6.6, 5.0), sharex=True, gridspec_kw={"height_ratios": [1, 1.3]})
    a1.step(t, true, where="post", color="0.65", lw=4, label="true mode")
    a1.step(t, chosen, where="post", color="tab:blue", lw=1.2, label="chosen mode")
    diff = chosen != true
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    if diff.any():
        for i in np.flatnonzero(diff):
            a1.axvspan(t[i], t[i] + dt, color="tab:red", alpha=0.25, lw=0)
        a1.plot(t[diff] + dt / 2, chosen[diff], "x", color="tab:red", ms=5, label=f"differ ({int(diff.sum())} steps)")
    a1.set_yticks(range(len(MODES)), MODES)
    a1.set_ylim(-0.5, len(MODES) - 0.5)
    a1.set_ylabel("mode")
    a1.legend(fontsize=7, loc="lower left", bbox_to_anchor=(0.0, 1.0), ncol=3, frameon=False)
    a2.step(t, timeline["total_power_w"], where="post", color="tab:orange", lw=1.4, label="adaptive")
    if p_fixed_total_w is not None:
        a2.axhline(p_fixed_total_w, color="k", ls="--", lw=1, label=f"fixed {p_fixed_total_w:.1f} W")
    a2.set_xlabel("time [s]")
    a2.set_ylabel("total optical power [W]")
    top = max(float(np.nanmax(timeline["total_power_w"])) if len(t) else 0.0, p_fixed_total_w or 0.0)
    a2.set_ylim(0, 1.08 * top if top > 0 else 1.0)
    a2.legend(fontsize=7, loc="lower left", bbox_to_anchor=(0.0, 1.0), ncol=2, frameon=False)
    fig.suptitle("Mode and total power over the trajectory", fontsize=10)
    return _save(fig, path)


def all_figures(system, mode_powers: dict, timeline: dict, out_dir) -> list[Path]:
    """Every PNG of ``isci reproduce`` into ``out_dir``; returns their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = fig2_maps(system, mode_powers, out)
    paths.append(trajectory_figure(system, timeline, out / "fig3.png"))
    paths.append(error_figure(timeline, out / "fig4.png"))
    paths.append(timeline_figure(timeline, out / "timeline.png", float(np.sum(mode_powers["baseline"]))))
    return paths
