"""Per-step cost of the safeguarded controller (issue 10): tracking, health monitoring and fades on.

Target: <= 200 us median per step for the paper scenario (K = 2,500 candidates). Readings of
the representative trajectory are recorded first (raw PD readings under the powers the
controller applies, healthy), then ``SafeController.step`` is timed step by step
(``time.perf_counter_ns``). Also: the same with a PD flagged (masked matching), the same
with the LED output tracking off (``[control] led_gain_tracking``, on by default since issue
10's last round: its cost is the ratio of the two, measured back to back in this process) and
the whole faulted ``simulate`` of the trajectory.
"""

from __future__ import annotations

import os
import time

import numpy as np


def _record_and_time(system, sensing, modes, fault=None, control=None):
    from isci.control.raw_loop import _noise_consts
    from isci.control.safeguarded import SafeController
    from isci.control.trajectory import generate_trajectory

    tr = generate_trajectory(system)
    ctl = SafeController(system, sensing, modes, control=control)
    G = sensing.empty_gain
    c0, c1, R = _noise_consts(sensing)
    rng = np.random.default_rng(5)
    lat = []
    for k in range(len(tr)):
        D = sensing.change_at(tr.xy[k]) if tr.occupied[k] else 0.0 * G
        rx = ctl.powers_w @ (G + D)
        r = rx + np.sqrt(c0 + c1 * rx) / R * rng.standard_normal(len(rx))
        if fault == "pd_dead" and tr.t_s[k] >= 5.0:
            r[3] = 0.0
        a = time.perf_counter_ns()
        ctl.step(r, float(tr.t_s[k]))
        lat.append(time.perf_counter_ns() - a)
    return np.asarray(lat) / 1e3


def run() -> dict:
    from isci.control.simulation import simulate
    from isci.optimize import solve_modes
    from isci.scenario import Fault, default_scenario
    from isci.sensing import SensingModel
    from isci.system import System

    system = System(default_scenario())
    sensing = SensingModel(system)
    modes = solve_modes(system)
    off = system.scenario.control.model_copy(update={"led_gain_tracking": False})
    runs = {True: [], False: []}
    for _ in range(2):  # interleaved, so a load change hits both alike
        runs[True].append(_record_and_time(system, sensing, modes))
        runs[False].append(_record_and_time(system, sensing, modes, control=off))
    healthy, untracked = np.concatenate(runs[True]), np.concatenate(runs[False])
    faulty = _record_and_time(system, sensing, modes, "pd_dead")
    t0 = time.perf_counter()
    simulate(system, sensing=sensing, modes=modes, policy="safeguarded",
             faults=[Fault(kind="pd_gain", target=3, start_s=10.0)], rng=np.random.default_rng(0))
    sim_s = time.perf_counter() - t0
    return {"step_median_us": float(np.median(healthy)), "step_p95_us": float(np.percentile(healthy, 95)),
            "step_max_us": float(healthy.max()), "step_mean_us": float(healthy.mean()),
            "step_target_median_us": 200.0,
            "step_no_led_tracking_median_us": float(np.median(untracked)),
            "step_no_led_tracking_mean_us": float(untracked.mean()),
            "led_tracking_cost_ratio_median": float(np.median(healthy) / np.median(untracked)),
            "led_tracking_cost_ratio_mean": float(healthy.mean() / untracked.mean()),
            "step_pd_excluded_median_us": float(np.median(faulty)),
            "step_pd_excluded_p95_us": float(np.percentile(faulty, 95)),
            "simulate_safeguarded_pd_fault_s": sim_s, "steps": int(len(healthy) // 2),
            "load_average_1min": os.getloadavg()[0]}


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2))
