"""Several occupants (issue 11): the ``occupants`` report section and its figure.

:func:`occupants_report` runs :func:`isci.control.multi.multi_occupant_study` (every
controller on the same walkers) and returns the JSON section; :func:`occupants_figure`
draws the true tracks (lines, one colour per walker), the estimated tracks (dots, one
colour per track id) and the per-step true and estimated counts.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..control.multi import multi_occupant_study
from .figures import _draw_regions, _plt, _save

__all__ = ["occupants_report", "occupants_figure", "render_occupants"]


def occupants_report(system, walkers: int, model=None, out_dir=None, figures: bool = True) -> dict:
    """The JSON ``occupants`` section for ``walkers`` walkers (and ``occupants.png`` in ``out_dir``)."""
    sc = system.scenario.with_overrides({"occupants.walkers": int(walkers), "occupants.seeds": None})
    from ..system import System

    sys2 = System(sc) if sc != system.scenario else system
    res = multi_occupant_study(sys2, model=model)
    runs, traj = res.pop("_runs"), res.pop("_traj")
    res["figures"] = []
    if out_dir is not None and figures:
        p = occupants_figure(sys2, traj, runs["union"], Path(out_dir) / "occupants.png")
        res["figures"].append(p.name)
    return res


def occupants_figure(system, traj, run, path) -> Path:
    """True tracks (lines) and union-mode estimated tracks (dots by track id), and the counts."""
    plt = _plt()
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(12, 5.2), gridspec_kw={"width_ratios": [1, 1.4]})
    _draw_regions(ax, system)
    cm = plt.get_cmap("tab10")
    for p in range(traj.xy.shape[1]):
        ax.plot(traj.xy[:, p, 0], traj.xy[:, p, 1], "-", color=cm(p % 10), lw=1.5, label=f"true {traj.ids[p]}")
    for k, (ids, xy) in enumerate(zip(run.est_ids, run.est_xy)):
        if len(xy):
            ax.scatter(xy[:, 0], xy[:, 1], s=4, c=[cm((3 + int(i)) % 10) for i in ids], marker="o", alpha=0.6)
    L, W = system.scenario.room.length_m, system.scenario.room.width_m
    ax.set_xlim(0, L)
    ax.set_ylim(0, W)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("true tracks (lines) and estimated tracks (dots, colour = track id)")
    ax.legend(fontsize=7, loc="upper right")
    bx.step(traj.t_s, traj.present.sum(axis=1), where="post", label="true count", lw=2)
    bx.step(traj.t_s, run.count, where="post", label="estimated count (confirmed tracks)", lw=1)
    bx.set_xlabel("t [s]")
    bx.set_ylabel("occupants")
    bx.legend(fontsize=8)
    bx.set_title("per-step count (union mode)")
    return _save(fig, path)


def render_occupants(sec: dict) -> str:
    """Text table of the ``occupants`` section."""
    lines = [f"occupants: {sec['walkers']} walkers, {sec['duration_s']:.0f} s"]
    head = f"{'control':>9} {'energy [J]':>11} {'saving vs fixed [%]':>20} {'compliance [%]':>15} " \
           f"{'SNR ok [%]':>10} {'count ok [%]':>12} {'GOSPA mean [m]':>15}"
    lines.append(head)
    for c, r in sec["runs"].items():
        def f(v, d=1):
            return "-" if v is None else f"{v:.{d}f}"
        lines.append(f"{c:>9} {f(r['energy_j'], 0):>11} {f(r['energy_saving_vs_fixed_pct']):>20} "
                     f"{f(r['illuminance_compliance_pct']):>15} {f(r['snr_compliance_pct']):>10} "
                     f"{f(r.get('count_accuracy_pct')):>12} {f(r.get('gospa_m', {}).get('mean'), 3):>15}")
    s = sec["energy_saving_pct"]
    lines.append("energy saving [%]: " + ", ".join(f"{k} {'-' if v is None else f'{v:.1f}'}" for k, v in s.items()))
    return "\n".join(lines)
