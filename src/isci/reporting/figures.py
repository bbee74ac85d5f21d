"""PNG figures of the reproduction (paper Figs. 2-4 and a mode/power timeline).

matplotlib is imported inside the functions (Agg backend), so importing this module and
``isci reproduce --no-figures`` stay fast. Every function takes arrays (or a
:class:`~isci.system.System` for the geometry), writes one PNG and returns its path.

- ``fig2a``..``fig2f``: SNR (dB) and illuminance (lx) maps for the baseline, uniformity and
  enhanced modes on the receiving-plane grid, with the hull C, the MEC (receiving plane I)
  and the MIC (activity area W); on the baseline maps the Lambda_avg (red) and Lambda_dev
  (violet; the paper's purple, lighter to show on dark colours) contours of paper Sec. IV-A (E_avg / E_dev on the illuminance map).
- ``fig3``: actual (blue solid) vs estimated (red dashed) trajectory on the floor plan.
- ``fig4``: localisation error over time.
- ``timeline``: chosen and true mode, and total optical power, over time.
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


def _draw_regions(ax, system, leds: bool = True) -> None:
    """Room outline, hull C (grey), MEC = I boundary (black dashed), MIC = W (white solid)."""
    from matplotlib.patches import Circle, Polygon, Rectangle

    reg = system.regions
    L, W = reg.room
    ax.add_patch(Rectangle((0, 0), L, W, fill=False, lw=1.0, ec="k"))
    ax.add_patch(Polygon(reg.hull, closed=True, fill=False, lw=1.2, ec="0.35", ls="-", label="hull C"))
    ax.add_patch(Circle(reg.mec.center, reg.mec.radius, fill=False, lw=1.4, ec="k", ls="--", label="MEC (I)"))
    ax.add_patch(Circle(reg.mic.center, reg.mic.radius, fill=False, lw=1.6, ec="w", ls="-", label="MIC (W)"))
    if leds:
        ax.plot(system.led_xyz[:, 0], system.led_xyz[:, 1], "^", ms=7, mfc="yellow", mec="k", label="LED", ls="")
    ax.set_xlim(0, L)
    ax.set_ylim(0, W)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def map_figure(system, values, path, title: str, cbar_label: str, contours=None, cmap: str = "viridis") -> Path:
    """One map of ``values`` (L,) on the grid, with the regions and optional contours.

    Parameters
    ----------
    values : ndarray (L,)
        Values at ``system.xy`` (row-major, ``reshape(ny, nx)``).
    contours : list of (level, colour, label), optional
        Iso-lines drawn on the map (e.g. Lambda_avg / Lambda_dev).
    """
    plt = _plt()
    ny, nx = system.grid_shape
    Z = np.asarray(values, dtype=float).reshape(ny, nx)
    fig, ax = plt.subplots(figsize=(5.4, 4.6))
    L, W = system.regions.room
    im = ax.imshow(Z, origin="lower", extent=(0, L, 0, W), cmap=cmap, interpolation="nearest")
    cb = fig.colorbar(im, ax=ax, shrink=0.9)
    cb.set_label(cbar_label)
    handles = []
    if contours:
        from matplotlib.lines import Line2D

        for level, colour, label in contours:
            if np.nanmin(Z) < level < np.nanmax(Z):
                ax.contour(system.xs, system.ys, Z, levels=[level], colors=[colour], linewidths=1.6)
            handles.append(Line2D([], [], color=colour, lw=1.6, label=label))
    _draw_regions(ax, system)
    h, lab = ax.get_legend_handles_labels()
    ax.legend(h + handles, lab + [x.get_label() for x in handles], loc="upper right", fontsize=6.5,
              framealpha=0.8, facecolor="0.85")
    ax.set_title(title, fontsize=9.5)
    fig.subplots_adjust(left=0.11, right=0.97, bottom=0.1, top=0.93)  # fixed layout: one draw per PNG
    return _save(fig, path, layout=False)


def fig2_maps(system, mode_powers: dict, out_dir) -> list[Path]:
    """fig2a..fig2f: SNR and illuminance maps for baseline, uniformity and enhanced powers.

    Parameters
    ----------
    mode_powers : dict
        ``{"baseline": (M,), "uniformity": (M,), "enhanced": (M,)}`` optical powers, W.
    """
    from ..metrics import thresholds
    from ..physics.noise import snr_db

    out = Path(out_dir)
    ref = system.masks["reference"]
    paths = []
    letters = iter("abcdef")
    for name in ("baseline", "uniformity", "enhanced"):
        p = np.asarray(mode_powers[name], dtype=float)
        snr = system.snr(p)
        illum = system.illuminance(p)
        s_avg, s_dev = thresholds(snr[ref])
        e_avg, e_dev = thresholds(illum[ref])
        base = name == "baseline"
        sc_ = [(float(snr_db(s_avg)), "red", "Lambda_avg"), (float(snr_db(s_dev)), "violet", "Lambda_dev")] if base else None
        ec_ = [(e_avg, "red", "E_avg"), (e_dev, "violet", "E_dev")] if base else None
        tot = p.sum()
        paths.append(map_figure(system, snr_db(snr), out / f"fig2{next(letters)}.png",
                                f"SNR, {name} (total {tot:.1f} W)", "SNR [dB]", sc_))
        paths.append(map_figure(system, illum, out / f"fig2{next(letters)}.png",
                                f"Illuminance, {name} (total {tot:.1f} W)", "illuminance [lx]", ec_,
                                cmap="inferno"))
    return paths


def trajectory_figure(system, timeline: dict, path) -> Path:
    """fig3: actual (blue solid) and estimated (red dashed) trajectory on the floor plan."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 5.0))
    reg = system.regions
    from matplotlib.patches import Circle

    ax.add_patch(Circle(reg.mec.center, reg.mec.radius, color="0.92", zorder=0))
    ax.add_patch(Circle(reg.mic.center, reg.mic.radius, color="#d9ead3", zorder=0))
    _draw_regions(ax, system)
    for patch in ax.patches:
        if patch.get_edgecolor()[:3] == (1.0, 1.0, 1.0):
            patch.set_edgecolor("green")
    xy, est = timeline["true_xy"], timeline["est_xy"]
    ax.plot(xy[:, 0], xy[:, 1], "-", color="tab:blue", lw=1.6, label="actual")
    ax.plot(est[:, 0], est[:, 1], "--", color="tab:red", lw=1.0, label="estimated")
    occ = np.flatnonzero(timeline["occupied"])
    if occ.size:
        ax.plot(*xy[occ[0]], "o", color="tab:blue", ms=6, label="enter / exit")
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=7, framealpha=0.85)
    ax.set_title("Actual and estimated user trajectory", fontsize=10)
    return _save(fig, path)


def error_figure(timeline: dict, path) -> Path:
    """fig4: localisation error |x_hat - x| over time (m); missed detections marked."""
    plt = _plt()
    t, err = timeline["t_s"], timeline["error_m"]
    fig, ax = plt.subplots(figsize=(6.0, 3.2))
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
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title("Localisation error over time", fontsize=10)
    return _save(fig, path)


def timeline_figure(timeline: dict, path, p_fixed_total_w: float | None = None) -> Path:
    """Mode (chosen and true) and total optical power over time."""
    from ..control.controller import MODES

    plt = _plt()
    t = timeline["t_s"]
    code = {m: i for i, m in enumerate(MODES)}
    chosen = np.array([code[m] for m in timeline["mode"]])
    true = np.array([code[m] for m in timeline["true_mode"]])
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(6.4, 4.4), sharex=True, gridspec_kw={"height_ratios": [1, 1.3]})
    a1.step(t, true, where="post", color="0.6", lw=3, label="true mode")
    a1.step(t, chosen, where="post", color="tab:blue", lw=1.2, label="chosen mode")
    a1.set_yticks(range(len(MODES)), MODES)
    a1.set_ylim(-0.4, len(MODES) - 0.6)
    a1.set_ylabel("mode")
    a1.legend(fontsize=7, loc="upper right")
    a2.step(t, timeline["total_power_w"], where="post", color="tab:orange", lw=1.4, label="adaptive")
    if p_fixed_total_w is not None:
        a2.axhline(p_fixed_total_w, color="k", ls="--", lw=1, label=f"fixed {p_fixed_total_w:.1f} W")
    a2.set_xlabel("time [s]")
    a2.set_ylabel("total optical power [W]")
    a2.set_ylim(bottom=0)
    a2.legend(fontsize=7, loc="upper right")
    a1.set_title("Mode and total power over the trajectory", fontsize=10)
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
