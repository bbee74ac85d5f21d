"""Reflections benchmark (issue 12, must-hold 4): radiosity and impulse response of the paper room.

* ``steady_all_s``: paper room, 0.1 m patches (11,000), all bounces (Neumann series to a
  1e-10 tail): surfaces, exact Toeplitz form factors, LED -> patch flux (6 x 6 Gauss points),
  solve, exact reflected irradiance at the 10,000 work-plane points and the FOV-limited gain
  at the 8 sensing PDs. Target <= 5 s.
* ``steady_peak_rss_mb``: peak resident memory of a fresh process doing the same (VmHWM of
  the child, includes the interpreter and NumPy, ~60 MB; not ru_maxrss, which Linux carries
  over from the forked parent across exec). Target <= 2 GB.
* ``impulse_one_rx_s``: one receiver, all 8 LEDs, 3 bounces, 0.5 ns bins, 0.25 m time patches
  (1,760): coarse grid, dense F, B^(1), B^(2), the receiver's W^(2) and orders 0-3. Target <= 1 s.
* ``sensing_build_reflections_s``: the sensing table (K = 2,500) with every reflection term
  (coarse room, 0.25 m body-position lattice, T1..T7); no target (0.4 s without reflections).
Medians over repeats, wall-clock (``time.perf_counter``); CPU time beside it.
"""

from __future__ import annotations

from _timing import timings

import json
import math
import statistics
import subprocess
import sys
import time

_CHILD = r"""
import json, math, resource, time, numpy as np
from isci.scenario import default_scenario
from isci.physics.radiosity import RoomLight
from isci.system import System
sc = default_scenario().with_overrides({"reflections.model": "all"})
t = time.perf_counter()
s = System(sc)
rl = s.room_light
se = sc.sensing
pd = rl.pd_gain(s.pd_xyz, se.area_m2, math.radians(se.fov_deg), se.refractive_index, se.filter_gain, (0, 0, -1.0))
dt = time.perf_counter() - t
# peak RSS of this process image: VmHWM (reset by exec), not ru_maxrss, which Linux carries over
# from the forked parent (run.py, gigabytes after the office benchmark) across execve
hwm = [int(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmHWM:")]
rss = hwm[0] / 1024 if hwm else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps({"s": dt, "rss_mb": rss,
                  "patches": rl.surfaces.n, "iterations": rl.result.iterations, "points": int(len(s.xy))}))
"""


def run() -> dict:
    import numpy as np

    from isci.physics.channel import los_gain
    from isci.physics.impulse import TimeModel
    from isci.physics.radiosity import RoomLight
    from isci.scenario import default_scenario
    from isci.system import System

    res: dict = {"target_steady_s": 5.0, "target_rss_mb": 2048, "target_impulse_s": 1.0}
    sc = default_scenario().with_overrides({"reflections.model": "all"})
    base = System(default_scenario())
    se = sc.sensing

    def steady():
        rl = RoomLight(sc, base.led_xyz)
        rl.irradiance(base.rx_xyz)
        rl.pd_gain(base.pd_xyz, se.area_m2, math.radians(se.fov_deg), se.refractive_index, se.filter_gain,
                   (0, 0, -1.0))
        return rl

    c0 = time.process_time()
    t = timings(steady, 3)
    res["steady_all_s"] = statistics.median(t)
    res["steady_all_cpu_s"] = (time.process_time() - c0) / 3
    child = subprocess.run([sys.executable, "-c", _CHILD], capture_output=True, text=True, check=True)
    info = json.loads(child.stdout.strip().splitlines()[-1])
    res["steady_child_system_s"] = info["s"]
    res["steady_peak_rss_mb"] = info["rss_mb"]
    res["patches"] = info["patches"]
    res["neumann_iterations"] = info["iterations"]
    res["points"] = info["points"]
    rf, room, r = sc.reflections, sc.room, sc.receiver
    w = base.baseline_powers() / base.baseline_powers().sum()
    rx = np.array([[2.5, 2.5, room.receiver_z_m]])
    fov = math.radians(r.fov_deg)

    def impulse():
        tm = TimeModel((room.length_m, room.width_m, room.height_m), sc.surface_reflectivities(), base.led_xyz,
                       sc.leds.m, w, rf.time_patch_m, rf.time_bin_s, 3)
        H = los_gain(base.led_xyz, rx, sc.leds.m, r.area_m2, fov, r.refractive_index, r.filter_gain)
        return tm.responses(rx, (0, 0, 1.0), r.area_m2, fov, r.refractive_index, r.filter_gain, los_gain=H)

    c0 = time.process_time()
    t = timings(impulse, 3)
    res["impulse_one_rx_s"] = statistics.median(t)
    res["impulse_one_rx_cpu_s"] = (time.process_time() - c0) / 3
    res["impulse_bins"] = int(impulse().h.shape[-1])
    # the sensing table (2,500 candidates at 0.1 m) with every reflection term
    from isci.sensing import SensingModel

    srefl = System(sc)
    c0 = time.process_time()
    t = timings(lambda: SensingModel(srefl), 1)
    res["sensing_build_reflections_s"] = t[0]
    res["sensing_build_reflections_cpu_s"] = time.process_time() - c0
    return res


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
