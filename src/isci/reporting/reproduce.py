"""The paper reproduction: regions, modes, closed-loop trajectory, table and figures.

:func:`reproduce` runs the whole pipeline on one scenario (default: the embedded paper
scenario) and returns the ``report.json`` dict:

- ``scenario``, ``geometry``, ``baseline`` -- :meth:`isci.system.System.evaluate_dict`;
- ``modes`` (and the optimisation layer's summary keys) -- :func:`isci.optimize.modes_section`;
- ``trajectory`` -- :func:`isci.control.simulation.simulate` summary (steps, duration_s, energy_j,
  fixed_energy_j, energy_saving_pct, error_m {mean, median, p95, max}, mode_accuracy_pct,
  compliance_pct, ...);
- ``timeline`` -- per-step columns (:func:`isci.control.simulation.timeline_json`);
- ``paper_comparison`` -- rows of :func:`isci.reporting.report.paper_table`;
- ``figures`` -- the PNG file names written (empty with ``figures=False``).
"""

from __future__ import annotations

import time
from pathlib import Path

from .. import progress
from .report import evaluate_report, paper_table
from ..scenario import Scenario, load_scenario
from ..control.simulation import simulate, timeline_json
from ..system import System

__all__ = ["reproduce", "run_pipeline"]


def run_pipeline(system: System, *, sensing=None, modes=None, trajectory=None, rng=None):
    """Modes, sensing model and closed-loop simulation of one system.

    Returns
    -------
    (report, modes, sim) : (dict, dict, SimulationResult)
        ``report`` holds the evaluate sections, ``trajectory`` and ``timeline``.
    """
    import numpy as np

    from ..control.trajectory import generate_trajectory
    from ..sensing import SensingModel

    report, modes = evaluate_report(system, modes)
    traj = generate_trajectory(system) if trajectory is None else trajectory  # what simulate would draw
    if sensing is None:
        # the walk's change tensor is built beside the table (SensingModel prefetch_xy): the
        # positions simulate asks for (the distinct occupied ones), so it finds them cached
        occ = traj.occupied
        sensing = SensingModel(system, prefetch_xy=np.unique(traj.xy[occ], axis=0) if occ.any() else None)
    sim = simulate(system, traj, rng=rng, sensing=sensing, modes=modes)
    report["trajectory"] = sim.summary
    report["timeline"] = timeline_json(sim.timeline)
    sc = system.scenario
    report["trajectory_safeguarded"] = None
    if sc.control.policy == "paper" and not sc.faults and sc.sensing.features == "aggregate":
        # issue 10: the safeguarded controller on the same trajectory, beside the paper's (it
        # works on the N aggregate readings: with per-LED features there is no comparison)
        safe = simulate(system, sim.trajectory, rng=sc.rng("noise"), sensing=sensing, modes=modes,
                        policy="safeguarded")
        report["trajectory_safeguarded"] = {k: v for k, v in safe.summary.items() if k != "events"}
    return report, modes, sim


def reproduce(scenario: Scenario | str | Path | None = None, out_dir: str | Path | None = "out",
              figures: bool = True) -> dict:
    """Run the reproduction and write ``out_dir/report.json`` and the PNGs.

    Parameters
    ----------
    scenario : Scenario or path, optional
        Default: the embedded paper scenario.
    out_dir : path or None
        Folder for ``report.json`` and the figures; ``None`` writes nothing.
    figures : bool
        Make the PNG figures (imports matplotlib).

    Returns
    -------
    dict
        The report (see module docstring); ``timing_s`` has the wall time of each stage.
    """
    t0 = time.perf_counter()
    bar = progress.start(3 if figures and out_dir is not None else 2, "reproduce", "stage")  # silent unless enabled
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    system = System(sc)
    bar.update(1)
    t1 = time.perf_counter()
    report, modes, sim = run_pipeline(system)
    bar.update(1)
    t2 = time.perf_counter()
    report["paper_comparison"] = paper_table(report)
    report["figures"] = []
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        if figures:
            from .figures import all_figures

            powers = {"baseline": system.baseline_powers(), "uniformity": modes["uniformity"].powers_w,
                      "enhanced": modes["enhanced"].powers_w}
            report["figures"] = [p.name for p in all_figures(system, powers, sim.timeline, out)]
            bar.update(1)
    bar.close()
    t3 = time.perf_counter()
    report["timing_s"] = {"system": t1 - t0, "modes_sensing_simulation": t2 - t1, "figures": t3 - t2}
    if out_dir is not None:
        from ..io import write_json

        write_json(Path(out_dir) / "report.json", report)
    return report
