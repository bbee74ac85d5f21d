"""The office-day pipeline of ``isci sweep --pipeline office-day`` (issue 13, must-hold 5).

One run is one working day of an ``[office]`` floor (:func:`isci.building.run_day`: the fixed,
zone-occupancy, paper-rule and personal-zone strategies over the same seeded day) with its own
schedule seed and its own layout, both drawn from the run's seeds (:mod:`isci.sweep.seeds`):

* ``seed`` (the scenario's root seed, so the schedule stream ``scenario.rng("schedule")``) is the
  run's ``run_seed``;
* the layout comes from ``numpy.random.default_rng(leds_seed)`` (choices, docs/building.md):

  - the luminaire grid pitch a ~ Uniform(:data:`PITCH_RANGE_M`) m, the same in x and y (the
    office's 2 m +- 10 %); nx = round(length / a), ny = round(width / a) luminaires, one sensing PD
    beside each (``sensing.pd_layout = "per-led"`` of the base scenario);
  - per axis of length D, n = ceil(D/a - 1/4) luminaires (so the centred grid's wall margin m
    is in (a/8, 5a/8]), the grid shifted by u s with u ~ Uniform(-1, 1) and
    s = min(a/8, m - a/8, 5a/8 - m): both wall margins stay in [a/8, 5a/8] (0.23-1.38 m);
  - the luminaire's power limits ``leds.p_min_w`` and ``leds.p_max_w`` scaled by (a / 2 m)^2, the
    floor area each luminaire serves relative to the office's 2 m grid (a product chosen for the
    spacing; the base limits are sized for 2 m, examples/office.toml);
  - the desks taken in a random order (``office.desks_m`` permuted): person j sits at the j-th
    desk, so which 30 of the 48 desks are used changes from day to day.

Every layout of these ranges reaches the task level on every desk and the paper rule's
uniformity level at full power (checked at pitch 1.8 and 2.2 m with both margins at 5a/8, the
worst case; without the power scaling a 2.2 m grid misses the paper rule's 500 lx in the design
area's corners at 40 W, and so did a 2.07 m grid with a 1.8 m margin before the margins were
bounded); a layout that did not would be a row with ``status = "infeasible"`` and the
diagnosis as ``reason``.

Row columns: ``layout_pitch_m``, ``layout_margin_x_m``/``_y_m`` (grid to wall), ``luminaires``,
``occupants``, ``person_hours``, ``peak_present``, ``cut_bound_lx``; per strategy S in
:data:`isci.building.STRATEGIES`: ``S_energy_kwh``, ``S_saving_pct``, ``S_compliance_pct``,
``S_switching_events_per_occupant_hour``, ``S_switching_events``, ``S_change_points``,
``S_mean_power_w``; the personal zones' ``personal_zones_solves``, ``_lp_runs``, ``_lp_kept``;
wall times ``time_S_s`` and ``time_floor_s`` (the only columns that differ between two
computations of a run).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from ..errors import InfeasibleError
from ..scenario import Scenario

__all__ = ["PITCH_RANGE_M", "SHIFT_FRAC", "PITCH_REF_M", "office_overrides", "office_day_pipeline", "office_day_summary"]

#: Luminaire grid pitch range of the office-day layouts, m (choice: the office's 2 m +- 10 %).
PITCH_RANGE_M = (1.8, 2.2)
#: Grid shift range as a fraction of the pitch, each axis (choice).
SHIFT_FRAC = 0.125
#: Pitch the base scenario's power limits are sized for, m (examples/office.toml).
PITCH_REF_M = 2.0


def office_overrides(sc: Scenario, leds_seed: int, run_seed: int) -> dict[str, Any]:
    """Scenario overrides of one office day: root seed, luminaire grid and desk order (module docstring)."""
    rng = np.random.default_rng(leds_seed)
    room = sc.room
    a = float(rng.uniform(*PITCH_RANGE_M))
    shift = rng.uniform(-1.0, 1.0, 2)
    axes = []
    for size, u in zip((room.length_m, room.width_m), shift):
        n = max(int(math.ceil(size / a - 0.25)), 1)  # centred margin m = (size - (n-1) a)/2 in (a/8, 5a/8]
        m = (size - (n - 1) * a) / 2
        s = max(min(SHIFT_FRAC * a, m - a / 8, 5 * a / 8 - m), 0.0)  # both margins stay in [a/8, 5a/8]
        axes.append(m + u * s + a * np.arange(n))
    x, y = axes
    X, Y = np.meshgrid(x, y)  # row-major, y outer (as examples/office.toml)
    pos = [[float(px), float(py)] for px, py in zip(X.ravel(), Y.ravel())]
    desks = [list(map(float, d)) for d in sc.office.desks_m]
    order = rng.permutation(len(desks))
    k = (a / PITCH_REF_M) ** 2
    return {"seed": int(run_seed), "leds.layout": "explicit", "leds.positions_m": pos,
            "leds.p_min_w": float(sc.leds.p_min_w * k), "leds.p_max_w": float(sc.leds.p_max_w * k),
            "office.desks_m": [desks[i] for i in order]}


def office_day_pipeline(sc: Scenario) -> dict[str, Any]:
    """One working day of all four strategies, flattened into a row (module docstring)."""
    from ..building import STRATEGIES, run_day

    if sc.office is None:
        return {"status": "error", "reason": "the office-day pipeline needs a scenario with an [office] section"}
    xy = sc.led_xy()
    ux = np.unique(np.round(xy[:, 0], 9))
    row: dict[str, Any] = {
        "layout_pitch_m": float(np.median(np.diff(ux))) if len(ux) > 1 else None,
        "layout_margin_x_m": float(xy[:, 0].min()),
        "layout_margin_y_m": float(xy[:, 1].min()),
        "luminaires": int(len(xy)),
        "p_max_w": float(sc.leds.p_max_w),
    }
    t0 = time.perf_counter()
    try:
        day = run_day(sc)["day"]
    except InfeasibleError as err:
        row.update({"status": "infeasible", "reason": " ".join(str(err).split())[:500]})
        return row
    row.update({"occupants": day["occupants"], "person_hours": day["person_hours"],
                "peak_present": day["peak_present"], "cut_bound_lx": day["cut_bound_lx"],
                "time_floor_s": day["floor_build_s"], "time_day_s": time.perf_counter() - t0})
    for name in STRATEGIES:
        r = day["strategies"][name]
        for key in ("energy_kwh", "saving_pct", "compliance_pct", "switching_events_per_occupant_hour",
                    "switching_events", "change_points", "mean_power_w"):
            row[f"{name}_{key}"] = r[key]
        row[f"time_{name}_s"] = r["wall_s"]
    info = day["strategies"]["personal_zones"]["info"]
    for key in ("solves", "lp_runs", "lp_kept"):
        row[f"personal_zones_{key}"] = info.get(key)
    row["status"], row["reason"] = "ok", ""
    return row


def office_day_summary(rows: list[dict]) -> dict[str, Any]:
    """Mean, min and max over the ``ok`` days of each strategy's energy, saving, compliance and switching.

    ``rows``: the stored rows (``read_rows(DIR).to_pylist()``). Returns ``{"days": n,
    "strategies": {S: {"saving_pct": {"mean", "min", "max"}, "energy_kwh": ..., "compliance_pct": ...,
    "switching_events_per_occupant_hour": ...}}}``.
    """
    from ..building import STRATEGIES

    ok = [r for r in rows if r.get("status") == "ok"]
    out: dict[str, Any] = {"days": len(ok), "strategies": {}}
    for name in STRATEGIES:
        stats = {}
        for key in ("energy_kwh", "saving_pct", "compliance_pct", "switching_events_per_occupant_hour"):
            v = np.array([r[f"{name}_{key}"] for r in ok], dtype=float)
            stats[key] = ({"mean": float(v.mean()), "min": float(v.min()), "max": float(v.max())} if v.size
                          else {"mean": None, "min": None, "max": None})
        out["strategies"][name] = stats
    return out
