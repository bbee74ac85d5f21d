"""Several occupants (issue 11): multi-occupant fixes per second and the controller step.

* ``fixes_per_s_up_to_4``: :meth:`MultiLocalizer.locate` (presence test, greedy successive
  cancellation, joint refinement, model order up to 4) on a batch of 400 noisy per-LED
  measurements (paper room, 0.05 m elements) of 1, 2, 3 and 4 standing people (100 each,
  >= 1 m apart, exact joint model). Target >= 1,000 fixes/s.
* ``controller_step_4_occupants_median_ms``: one closed-loop step with 4 people in the room
  in the union mode: locate + tracker update + the lookup of the union powers. Target <= 2 ms.
  ``..._personal_median_ms``: the same in the personal-zone mode (an LP per new configuration).
Wall-clock medians (``time.perf_counter``).
"""

from __future__ import annotations

from _timing import timings

import statistics

import numpy as np


def run() -> dict:
    from isci.control.multi import Tracker, _region_needs
    from isci.optimize.zones import PersonalZones, union_modes
    from isci.scenario import default_scenario
    from isci.sensing import SensingModel
    from isci.sensing.multi import JointModel, MultiLocalizer, sample_separated
    from isci.system import System

    sc = default_scenario().with_overrides({"sensing.features": "per-led", "sensing.floor_element_m": 0.05})
    system = System(sc)
    model = SensingModel(system)
    p = system.baseline_powers()
    loc = MultiLocalizer(model, p)
    joint = JointModel(model)
    rng = np.random.default_rng(11)
    truths = [sample_separated(system, n, 1.0, rng) for n in (1, 2, 3, 4) for _ in range(100)]
    meas = np.stack([joint.measure(x, p, rng) for x in truths])
    t = timings(lambda: loc.locate(meas), 3)
    res = {"target_fixes_per_s": 1000, "target_step_ms": 2.0, "batch": len(meas)}
    res["fixes_per_s_up_to_4"] = len(meas) / statistics.median(t)
    counts = loc.locate(meas).count
    res["count_correct_pct_by_n"] = {str(n): float(100 * np.mean(counts[(n - 1) * 100:n * 100] == n))
                                     for n in (1, 2, 3, 4)}
    # controller step, 4 occupants
    union = union_modes(system)
    zones = PersonalZones(system)
    four = [i for i, x in enumerate(truths) if len(x) == 4][:50]
    for name in ("union", "personal"):
        tracker = Tracker()
        steps = []
        for i in four:
            m = meas[i]

            def step():
                r = loc.locate(m)
                _, pos = tracker.update(r.positions(0), 0.5)
                if name == "union":
                    return union[_region_needs(system, pos, 0.15)].powers_w
                return zones.powers(pos).powers_w

            steps += timings(step, 1)
        res[f"controller_step_4_occupants_{name}_median_ms"] = 1e3 * statistics.median(steps)
    res["controller_step_4_occupants_median_ms"] = res["controller_step_4_occupants_union_median_ms"]
    import os

    res["load_average_1min"] = os.getloadavg()[0]
    return res
