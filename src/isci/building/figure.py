"""The working-day figure: energy per hour and cumulative energy of every strategy (PNG)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["day_figure"]

LABELS = {"fixed": "fixed (design level)", "zone_occupancy": "zone occupancy (15 min hold)",
          "paper_rule": "paper rule (floor as one room)", "personal_zones": "isci personal zones"}


def day_figure(day: dict, path) -> Path:
    """Two panels: optical kWh per hour (bars) and cumulative kWh (lines), per strategy."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    strat = day["strategies"]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    names = list(strat)
    w = 0.8 / max(len(names), 1)
    for k, name in enumerate(names):
        e = np.asarray(strat[name]["energy_per_hour_kwh"])
        h = np.arange(len(e))
        a1.bar(h + (k - (len(names) - 1) / 2) * w, e, width=w, label=LABELS.get(name, name))
        a2.plot(np.r_[0, h + 1], np.r_[0, np.cumsum(e)], marker="o", ms=3, label=LABELS.get(name, name))
    a1.set_xlabel("hour of the day")
    a1.set_ylabel("energy per hour [kWh, optical]")
    a2.set_xlabel("hour of the day")
    a2.set_ylabel("cumulative energy [kWh, optical]")
    a2.legend(fontsize=8)
    fig.suptitle(f"working day: {day['occupants']} occupants, {day['luminaires']} luminaires, "
                 f"{day['duration_s'] / 3600:g} h ({day['occupancy_input'].split(' (')[0]} occupancy)")
    fig.tight_layout()
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.name + ".tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(p)
    return p
