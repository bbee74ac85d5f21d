"""Benchmark of the SNR-dB-variance uniformity objective (issue 9, item 7).

For the paper scenario (0.05 m, 5,275 points in I, 8 LEDs) and the office of
``bench_optimize`` (0.10 m, 59,124 points in I, 150 LEDs): the time of the paper's QP
(``solve_problem``, problem already built) and of the SCP refinement on top of it
(:func:`isci.optimize.modes.uniformity_snr_db`, which includes the baseline start when that is
feasible), the SCP iterations, and both objective values (SNR variance in dB over I, dB^2).
Medians over repeats (paper), one run (office). ``run() -> dict``.
"""

from __future__ import annotations

import statistics

from _timing import timings
from bench_optimize import office_scenario

from isci.optimize import solve_problem, system_problems
from isci.optimize.modes import uniformity_snr_db
from isci.scenario import default_scenario
from isci.system import System


def _one(system: System, repeats: int) -> dict:
    prob = system_problems(system)["uniformity"]
    qp = solve_problem(prob, "uniformity")  # warm-up
    uniformity_snr_db(system, qp, prob)
    t_qp = statistics.median(timings(lambda: solve_problem(prob, "uniformity"), repeats))
    t_db = statistics.median(timings(lambda: uniformity_snr_db(system, qp, prob), repeats))
    u = uniformity_snr_db(system, qp, prob)
    r = u.extra["refinement"]
    return {"qp_s": t_qp, "scp_refinement_s": t_db, "scp_iterations": r["scp_iterations"],
            "scp_accepted_steps": r["scp_accepted_steps"], "chosen": r["chosen"],
            "qp_snr_db_var_db2": r["qp_snr_db_var_db2"], "snr_db_var_db2": r["snr_db_var_db2"],
            "qp_total_power_w": r["qp_total_power_w"], "total_power_w": u.total_power_w,
            "points_in_I": int(system.masks["receiving"].sum()), "leds": system.n_leds}


def run() -> dict:
    return {"paper": _one(System(default_scenario()), 7), "office": _one(System(office_scenario()), 1)}


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2))
