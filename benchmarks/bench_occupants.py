"""Several occupants (issue 11): multi-occupant fixes per second and the controller step.

* ``fixes_per_s_up_to_4``: :meth:`MultiLocalizer.locate` (presence test, greedy successive
  cancellation, joint refinement, model order up to 4) on a batch of 400 noisy per-LED
  measurements (paper room, 0.05 m elements) of 1, 2, 3 and 4 standing people (100 each,
  >= 1 m apart, exact joint model). Target >= 1,000 fixes/s.
* ``controller_step_4_occupants_median_ms``: one closed-loop step with 4 people walking in the
  room (0.3 m per step) in the union mode: locate from the previous fix
  (:meth:`MultiLocalizer.locate_from`) + tracker update + the lookup of the union powers,
  median over 55 steps after 5 warm-up steps. Target <= 2 ms.
  ``..._personal_median_ms``: the same in the personal-zone mode: a new LP per new
  configuration (every step: the people move 0.3 m, positions snapped to 0.1 m), solved by
  the warm-started constraint generation of :class:`isci.optimize.zones.PersonalZones`
  (about half of these walking configurations are infeasible and take the minimum-violation
  fallback; ``personal_infeasible_share``). ``controller_step_4_occupants_median_ms`` is the
  slower of the two modes' medians (target <= 2 ms).
Wall-clock medians (``time.perf_counter``) and process CPU time (``time.process_time``, which
counts every thread: run with ``OMP_NUM_THREADS=1`` for a one-core figure) beside them: on the
shared 2-core machine the wall time is inflated by the load average (recorded).
"""

from __future__ import annotations

from _timing import cpu_timings, timings

import statistics
import time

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
    res["fixes_per_cpu_s_up_to_4"] = len(meas) / statistics.median(cpu_timings(lambda: loc.locate(meas), 3))
    for n in (1, 2, 3, 4):
        sub = meas[(n - 1) * 100:n * 100]
        res[f"fixes_per_cpu_s_{n}_occupants"] = len(sub) / statistics.median(cpu_timings(lambda: loc.locate(sub), 3))
    counts = loc.locate(meas).count
    res["count_correct_pct_by_n"] = {str(n): float(100 * np.mean(counts[(n - 1) * 100:n * 100] == n))
                                     for n in (1, 2, 3, 4)}
    # controller step, 4 occupants walking (0.3 m per 0.5 s step, reflected at the walls)
    union = union_modes(system)
    zones = PersonalZones(system)
    L, W = sc.room.length_m, sc.room.width_m
    pos = sample_separated(system, 4, 1.0, rng)
    vel = rng.normal(size=(4, 2))
    vel *= 0.3 / np.linalg.norm(vel, axis=1, keepdims=True)
    seq = []
    for _ in range(60):
        pos = pos + vel
        for ax, hi in ((0, L - 0.2), (1, W - 0.2)):
            out = (pos[:, ax] < 0.2) | (pos[:, ax] > hi)
            vel[out, ax] *= -1
            pos[:, ax] = np.clip(pos[:, ax], 0.2, hi)
        seq.append(joint.measure(pos, p, rng))
    for name in ("union", "personal"):
        tracker = Tracker()
        steps = []
        state = {"prev": np.zeros(0, int)}
        cpu = [time.process_time()]
        for m in seq:

            def step():
                r = loc.locate_from(m, state["prev"]) if state["prev"].size else loc.locate(m)
                state["prev"] = r.index[0, : r.count[0]]
                _, est = tracker.update(r.positions(0), 0.5)
                if name == "union":
                    return union[_region_needs(system, est, 0.15)].powers_w
                return zones.powers(est).powers_w

            steps += timings(step, 1)
            cpu.append(time.process_time())
        res[f"controller_step_4_occupants_{name}_median_ms"] = 1e3 * statistics.median(steps[5:])
        res[f"controller_step_4_occupants_{name}_cpu_median_ms"] = 1e3 * statistics.median(np.diff(cpu)[5:])
    res["personal_solves"] = zones.solves
    res["personal_warm_solves"] = zones.warm_solves
    res["personal_infeasible_share"] = float(np.mean([not r.feasible for r in zones._cache.values()]))
    res["controller_step_4_occupants_median_ms"] = max(res["controller_step_4_occupants_union_median_ms"],
                                                       res["controller_step_4_occupants_personal_median_ms"])
    import os

    res["load_average_1min"] = os.getloadavg()[0]
    return res
