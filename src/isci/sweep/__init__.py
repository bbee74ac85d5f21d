"""Monte-Carlo studies over many random LED layouts (issue 6).

- :mod:`isci.sweep.spec` -- :class:`SweepSpec` (scenario, ``--param`` grid, layouts, seed);
- :mod:`isci.sweep.seeds` -- per-run seeds from ``SeedSequence([sweep_seed, layout_index])``;
- :mod:`isci.sweep.pipeline` -- :func:`run_one` ``(spec, run_id) -> row``;
- :mod:`isci.sweep.engine` -- :class:`Engine`, :class:`LocalProcessEngine`, :class:`DaskEngine`;
- :mod:`isci.sweep.storage` -- atomic, resumable Parquet chunks;
- :mod:`isci.sweep.runner` -- :func:`run_sweep`, :func:`rerun`;
- :mod:`isci.sweep.report` -- :func:`sweep_report` (statistics, paper percentiles, PNGs).

See ``docs/sweep.md``.
"""

from .engine import DaskEngine, Engine, LocalProcessEngine, make_engine
from .pipeline import PIPELINES, run_one
from .runner import SweepSummary, rerun, run_sweep
from .seeds import run_seeds
from .spec import SweepSpec
from .storage import comparable, read_rows

__all__ = [
    "SweepSpec",
    "run_seeds",
    "run_one",
    "PIPELINES",
    "Engine",
    "LocalProcessEngine",
    "DaskEngine",
    "make_engine",
    "run_sweep",
    "rerun",
    "SweepSummary",
    "read_rows",
    "comparable",
]
