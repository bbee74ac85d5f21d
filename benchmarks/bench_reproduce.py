"""Benchmarks of the closed loop: `isci reproduce` wall time and controller per-step latency.

Targets (issue 5): ``isci reproduce --no-figures`` <= 2 s and with figures <= 6 s on the
2-core machine, imports included (fresh interpreter per run); controller median per-step
latency <= 100 us. Issue 13, must-hold 3: ``--no-figures`` <= 0.7 s. Medians over repeats;
the child's CPU time (user + sys) is recorded beside the wall time, and the load average (the
machine is shared: wall time under load is not the quiet-machine figure).
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPEATS = 3


_CPU: list[float] = []


def _wall(args: list[str]) -> float:
    import resource

    exe = Path(sys.executable).with_name("isci")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "isci.cli"]
    with tempfile.TemporaryDirectory() as d:
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        subprocess.run(cmd + ["reproduce", "--out", d] + args, check=True, capture_output=True)
        t = time.perf_counter() - t0
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        _CPU.append((r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime))
        return t


def _step_latency() -> dict:
    from isci.optimize import solve_modes
    from isci.scenario import default_scenario
    from isci.sensing import SensingModel
    from isci.control.simulation import simulate
    from isci.system import System
    from isci.control import MODES, Controller

    system = System(default_scenario())
    t0 = time.perf_counter()
    sensing = SensingModel(system)
    t1 = time.perf_counter()
    modes = solve_modes(system)
    t2 = time.perf_counter()
    sims = []
    for r in range(REPEATS):
        a = time.perf_counter()
        res = simulate(system, rng=np.random.default_rng(r), sensing=sensing, modes=modes)
        sims.append(time.perf_counter() - a)
    # per-step latency on recorded measurements under each mode's powers
    ctl = Controller(system, sensing, modes)
    xy = res.trajectory.xy
    meas = {m: sensing.measure_batch(xy, ctl.mode_powers(m), np.random.default_rng(9)) for m in MODES}
    lat = []
    for k in range(len(xy)):
        m = meas[ctl.mode][k]
        a = time.perf_counter_ns()
        ctl.step(m)
        lat.append(time.perf_counter_ns() - a)
    lat_us = np.asarray(lat) / 1e3
    return {"sensing_build_s": t1 - t0, "solve_modes_s": t2 - t1, "simulate_s": statistics.median(sims),
            "trajectory_steps": len(xy), "step_latency_median_us": float(np.median(lat_us)),
            "step_latency_p95_us": float(np.percentile(lat_us, 95)), "step_latency_target_us": 100.0}


def run() -> dict:
    out = _step_latency()
    _CPU.clear()
    out["reproduce_no_figures_wall_s"] = statistics.median(_wall(["--no-figures"]) for _ in range(REPEATS))
    out["reproduce_no_figures_cpu_s"] = statistics.median(_CPU)
    out["reproduce_no_figures_target_s"] = 0.7  # issue 13 must-hold 3 (issue 5: 2 s)
    out["load_average_1min"] = float(__import__("os").getloadavg()[0])
    out["reproduce_figures_wall_s"] = statistics.median(_wall([]) for _ in range(REPEATS))
    out["reproduce_figures_target_s"] = 6.0
    out["repeats"] = REPEATS
    return out


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2))
