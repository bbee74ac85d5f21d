"""Control and closed-loop simulation.

- :mod:`isci.control.trajectory`: the person's trajectories (representative, random waypoint, CSV).
- :mod:`isci.control.controller`: the step-wise controller (presence, region, mode, powers).
- :mod:`isci.control.simulation`: the closed loop with energy and quality accounting.
"""

from .controller import MODES, Controller, Decision, classify_regions, mode_of_region
from .simulation import SimulationResult, energy_summary, simulate, timeline_json
from .trajectory import TrajectoryData, generate_trajectory, load_csv_trajectory

__all__ = [
    "MODES", "Controller", "Decision", "classify_regions", "mode_of_region",
    "SimulationResult", "energy_summary", "simulate", "timeline_json",
    "TrajectoryData", "generate_trajectory", "load_csv_trajectory",
]
