"""Benchmarks of the closed loop: `isci reproduce` wall time and controller per-step latency.

Targets (issue 5): ``isci reproduce --no-figures`` <= 2 s and with figures <= 6 s on the
2-core machine, imports included (fresh interpreter per run); controller median per-step
latency <= 100 us. Issue 13, must-hold 3: ``--no-figures`` <= 0.7 s wall on an idle machine.

The CLI runs in a child process (``python -m isci``, this tree's ``src`` first on the path)
WITHOUT ``PYTHONDONTWRITEBYTECODE`` (a user's install has its ``.pyc`` files; the sandbox's
``PYTHONDONTWRITEBYTECODE=1`` adds ~0.2 s of compilation to every run), after one untimed run
that writes them. Medians over repeats; the child's CPU time (user + sys) is recorded beside
the wall time, and the load average (on a shared machine the wall time under load is not the
quiet-machine figure: compare CPU times, or A/B runs back to back).

``phases``: CPU and wall time of each stage of one cold run in a fresh interpreter (imports,
scenario, System, modes, the fingerprint table with the walk's change tensor beside it, the
paper loop, the safeguarded loop, JSON), medians over repeats. The table stage runs two
threads (``SensingModel(prefetch_xy=...)``): its wall time on an idle machine is below its CPU
time.

A/B against another tree (e.g. a checkout of main): ``python benchmarks/bench_reproduce.py
--against /path/to/other/src [--repeats 5]`` runs the two CLIs interleaved and prints the
medians and their ratio.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPEATS = 3
SRC = Path(__file__).resolve().parent.parent / "src"

_CPU: list[float] = []

#: one cold run, stage by stage (CPU ms), printed as JSON by a fresh interpreter
_PHASES = r"""
import time, json, os, tempfile
c, w = time.process_time, time.perf_counter
t, tw = [c()], [w()]
def mark():
    t.append(c()); tw.append(w())
import isci.cli
getattr(isci.cli, "_tune_malloc", lambda: None)()  # absent in trees before issue 13
from isci.reporting.report import evaluate_report, paper_table
from isci.scenario import load_scenario
from isci.sensing import SensingModel
from isci.control.simulation import simulate, timeline_json
from isci.control.trajectory import generate_trajectory
from isci.system import System
from isci.io import write_json
import numpy as np
mark()
sc = load_scenario(None); mark()
system = System(sc); mark()
report, modes = evaluate_report(system, None); mark()
traj = generate_trajectory(system)
uniq = np.unique(traj.xy[traj.occupied], axis=0)
try:  # the table and the walk's change tensor, as isci reproduce builds them
    sensing = SensingModel(system, prefetch_xy=uniq)
except TypeError:  # trees before issue 13: one after the other
    sensing = SensingModel(system)
sensing.change_tensor(uniq); mark()
sim = simulate(system, traj, sensing=sensing, modes=modes); mark()
safe = simulate(system, sim.trajectory, rng=sc.rng("noise"), sensing=sensing, modes=modes, policy="safeguarded")
mark()
report["trajectory"] = sim.summary
report["timeline"] = timeline_json(sim.timeline)
report["trajectory_safeguarded"] = {k: v for k, v in safe.summary.items() if k != "events"}
report["paper_comparison"] = paper_table(report)
write_json(os.path.join(tempfile.mkdtemp(), "report.json"), report); mark()
names = ["imports", "scenario", "system", "modes", "table_and_walk_change_tensor", "paper_loop",
         "safeguarded_loop", "json"]
print(json.dumps({"cpu_ms": {n: 1e3 * (b - a) for n, a, b in zip(names, t, t[1:])},
                  "wall_ms": {n: 1e3 * (b - a) for n, a, b in zip(names, tw, tw[1:])}}))
"""


def _env(src: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["PYTHONPATH"] = str(src) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def _wall(args: list[str], src: Path = SRC) -> float:
    """Wall seconds of one ``isci reproduce`` child run (its CPU seconds appended to ``_CPU``)."""
    import resource

    with tempfile.TemporaryDirectory() as d:
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "isci", "reproduce", "--out", d] + args, check=True,
                       capture_output=True, env=_env(src))
        t = time.perf_counter() - t0
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        _CPU.append((r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime))
        return t


def _phases(src: Path = SRC, repeats: int = REPEATS) -> dict:
    """Median CPU and wall ms of each stage of a cold run in a fresh interpreter."""
    runs = [json.loads(subprocess.run([sys.executable, "-c", _PHASES], check=True, capture_output=True, text=True,
                                      env=_env(src)).stdout.strip().splitlines()[-1]) for _ in range(repeats)]
    return {u: {k: statistics.median(r[u][k] for r in runs) for k in runs[0][u]} for u in ("cpu_ms", "wall_ms")}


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
    _wall(["--no-figures"])  # untimed: writes the .pyc files, as an installed package has them
    _CPU.clear()
    out["reproduce_no_figures_wall_s"] = statistics.median(_wall(["--no-figures"]) for _ in range(REPEATS))
    out["reproduce_no_figures_cpu_s"] = statistics.median(_CPU)
    out["reproduce_no_figures_target_s"] = 0.7  # issue 13 must-hold 3 (issue 5: 2 s)
    out["load_average_1min"] = float(os.getloadavg()[0])
    out["phases"] = _phases()
    out["reproduce_figures_wall_s"] = statistics.median(_wall([]) for _ in range(REPEATS))
    out["reproduce_figures_target_s"] = 6.0
    out["repeats"] = REPEATS
    return out


def ab(other_src: Path, repeats: int = 5) -> dict:
    """``--no-figures`` wall and CPU of this tree (B) and ``other_src`` (A), runs interleaved."""
    res = {"A": {"wall_s": [], "cpu_s": []}, "B": {"wall_s": [], "cpu_s": []}}
    for src in (other_src, SRC):  # .pyc files of both
        _wall(["--no-figures"], src)
    for _ in range(repeats):
        for name, src in (("A", other_src), ("B", SRC)):
            _CPU.clear()
            res[name]["wall_s"].append(_wall(["--no-figures"], src))
            res[name]["cpu_s"].append(_CPU[-1])
    out = {"A_src": str(other_src), "B_src": str(SRC), "repeats": repeats, "load_average_1min": os.getloadavg()[0]}
    for name in ("A", "B"):
        for k in ("wall_s", "cpu_s"):
            out[f"{name}_{k}_median"] = statistics.median(res[name][k])
    out["cpu_ratio_B_over_A"] = out["B_cpu_s_median"] / out["A_cpu_s_median"]
    out["wall_ratio_B_over_A"] = out["B_wall_s_median"] / out["A_wall_s_median"]
    out["A_phases"], out["B_phases"] = _phases(other_src, 1), _phases(SRC, 1)
    return out


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--against", type=Path, help="another tree's src folder: A/B the --no-figures CLI runs")
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    print(json.dumps(ab(a.against, a.repeats) if a.against else run(), indent=2))
