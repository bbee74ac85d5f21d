"""Building scale (issue 13): an open-plan floor, a working day of occupancy, and the lighting
strategies compared over it (docs/building.md).

Modules: :mod:`floor` (luminaire grid, desks, sparse illuminance), :mod:`schedule` (the day),
:mod:`lp` (sparse minimum-power LP with constraint generation and warm starts),
:mod:`strategies` (fixed, zone occupancy, paper rule, personal zones), :mod:`day` (metrics and
the ``isci day`` document), :mod:`tiles` (sensing tables that scale with the floor).
"""

from .day import STRATEGIES, evaluate_trace, run_day
from .floor import Floor, floor_from_scenario
from .schedule import Schedule, make_schedule

__all__ = ["STRATEGIES", "evaluate_trace", "run_day", "Floor", "floor_from_scenario", "Schedule", "make_schedule"]
