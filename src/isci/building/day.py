"""The working-day comparison (issue 13): four strategies over one seeded day of one floor.

Metrics of a :class:`~isci.building.strategies.PowerTrace` over a :class:`~isci.building.schedule.Schedule`:

* ``energy_kwh``: sum_t sum_i p_i(t) dt / 3.6e6, optical kWh (electrical power is taken as
  proportional to optical power, so savings in % are the same for electrical energy);
* ``saving_pct``: 100 (1 - E / E_fixed);
* ``compliance_pct``: share of occupied-desk seconds (a person seated at their desk) at which the
  least illuminance over the desk's task area, with the uncut matrix, is >= ``task_lx`` (1e-6
  relative tolerance);
* ``switching_events_per_occupant_hour``: a *visible switching event* for a person on the floor
  is a step at which at least one luminaire within ``view_radius_m`` (horizontal) changes its
  power by at least ``visible_step_frac * p_max_w`` (choice: 10 % steps within 6 m); counted
  once per person and step, divided by the person-hours on the floor.
"""

from __future__ import annotations

import time

import numpy as np

from .floor import Floor, floor_from_scenario
from .schedule import Schedule, make_schedule
from . import strategies as S
from .sensed import SENSED_INPUT, SensedDay

__all__ = ["evaluate_trace", "run_day", "STRATEGIES"]

STRATEGIES = ("fixed", "zone_occupancy", "paper_rule", "personal_zones")


def evaluate_trace(floor: Floor, sched: Schedule, trace: S.PowerTrace) -> dict:
    """Energy, hourly energy, desk compliance and visible switching of one strategy."""
    o = floor.scenario.office
    T, N = sched.xy.shape[:2]
    dt = float(o.step_s)
    total = trace.total_w(T)
    energy_kwh = float(total.sum() * dt / 3.6e6)
    hour = (sched.t_s // 3600.0).astype(int)
    per_hour = np.bincount(hour, weights=total * dt / 3.6e6)
    # compliance over segments
    at = sched.at_desk
    cum = np.vstack([np.zeros((1, N)), np.cumsum(at, axis=0)])  # (T+1, N)
    bounds = np.r_[trace.steps, T]
    desk_min = floor.desk_min_lx_many(trace.powers_w)  # (S, desks)
    ok_desk = desk_min[:, sched.desk] >= o.task_lx * (1 - 1e-6)  # (S, N)
    occ_steps = cum[bounds[1:]] - cum[bounds[:-1]]  # (S, N)
    occupied = float(occ_steps.sum())
    compliant = float((occ_steps * ok_desk).sum())
    # visible switching
    present = sched.present
    person_hours = float(present.sum() * dt / 3600.0)
    thr = o.visible_step_frac * floor.p_max_w
    events = 0
    r2 = o.view_radius_m ** 2
    for s in range(1, len(trace.steps)):
        vis = np.abs(trace.powers_w[s] - trace.powers_w[s - 1]) >= thr
        if not vis.any():
            continue
        k = trace.steps[s]
        who = sched.xy[k][present[k]]
        if who.size == 0:
            continue
        d2 = ((who[:, None, :] - floor.led_xy[vis][None, :, :]) ** 2).sum(axis=2)
        events += int(np.any(d2 <= r2, axis=1).sum())
    return {
        "energy_kwh": energy_kwh,
        "energy_per_hour_kwh": per_hour.tolist(),
        "compliance_pct": 100.0 * compliant / occupied if occupied else 100.0,
        "switching_events_per_occupant_hour": events / person_hours if person_hours else 0.0,
        "switching_events": events,
        "mean_power_w": float(total.mean()),
        "change_points": int(len(trace.steps)),
        "info": trace.info,
    }


def run_day(sc, strategies=STRATEGIES) -> dict:
    """Run the working-day comparison of a scenario with an ``[office]`` section.

    Returns the ``{"day": ...}`` document of ``isci day`` (docs/building.md): the fields of
    must-hold 6 under ``day.strategies.<name>`` plus the hourly energy, the schedule's sizes,
    the oracle input and the wall time of each strategy.
    """
    t0 = time.perf_counter()
    floor = floor_from_scenario(sc)
    t_floor = time.perf_counter() - t0
    sched = make_schedule(sc)
    o = sc.office
    out: dict = {}
    wall: dict = {}
    sensed = SensedDay(floor, sched) if o.sensing == "estimated" else None  # issue 13: estimated positions
    for name in strategies:
        t1 = time.perf_counter()
        trace = sensed.run(name) if sensed is not None and name in sensed.names else getattr(S, name)(floor, sched)
        wall[name] = time.perf_counter() - t1
        out[name] = evaluate_trace(floor, sched, trace)
    e_fix = out["fixed"]["energy_kwh"] if "fixed" in out else None
    for name, r in out.items():
        r["saving_pct"] = 100.0 * (1.0 - r["energy_kwh"] / e_fix) if e_fix else 0.0
        r["wall_s"] = wall[name]
    present = sched.present
    return {"day": {
        "occupants": int(o.occupants),
        "duration_s": float(o.duration_s),
        "step_s": float(o.step_s),
        "luminaires": int(floor.n_leds),
        "desks": int(len(floor.desk_points)),
        "occupancy_input": SENSED_INPUT if sensed is not None else "oracle (the schedule's true positions and presence)",
        "sensing": o.sensing,
        "person_hours": float(present.sum() * o.step_s / 3600.0),
        "peak_present": int(present.sum(axis=1).max()),
        "grid_points": int(len(floor.xy)),
        "cut_rel": float(o.cut_rel),
        "cut_bound_lx": float(floor.cut_bound_lx),
        "floor_build_s": t_floor,
        "strategies": out,
        **({"sensing_report": sensed.document()} if sensed is not None else {}),
    }}
