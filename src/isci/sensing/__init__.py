"""Device-free sensing (paper Sec. II-B, Eqs. 4-10).

* :mod:`.nlos` - first-order floor reflection gain (Eq. 4), separable factors.
* :mod:`.body` - the user as a cuboid of reflecting patches (Eq. 5) and its shadows.
* :mod:`.table` - :class:`SensingModel`: per-LED change tensor D (Eqs. 6-8).
* :mod:`.measure` - noisy "actual" measurements at continuous positions.
* :mod:`.localize` - :class:`Localizer` (Eqs. 9-10), presence detection, refinement.
* :mod:`.study` - :func:`localization_study` over random positions.
"""

from .localize import LocateResult, Localizer
from .study import error_stats, localization_study, sample_positions
from .table import SensingModel

__all__ = ["SensingModel", "Localizer", "LocateResult", "localization_study", "sample_positions", "error_stats"]
