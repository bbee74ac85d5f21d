"""isci: adaptive integrated sensing, communication and illumination for indoor VLC.

Start with :func:`isci.scenario.default_scenario` (the paper scenario) and
:class:`isci.system.System`; see ``docs/architecture.md`` for the layers.
"""

from .errors import InfeasibleError, InputError, IsciError, SolverError
from .scenario import Scenario, default_scenario, load_scenario

__version__ = "0.1.0"
__all__ = ["Scenario", "default_scenario", "load_scenario", "IsciError", "InputError", "InfeasibleError",
           "SolverError", "__version__"]
