"""Per-run seeds, derived with :class:`numpy.random.SeedSequence`.

Choice (documented in ``docs/sweep.md``): the seeds of a run depend on the sweep seed and
the run's **layout index** only::

    ss = SeedSequence([sweep_seed, layout_index])
    leds_seed, run_seed = ss.generate_state(2, dtype=uint32)

- ``leds_seed`` becomes the scenario field ``leds.seed`` (the random LED layout);
- ``run_seed`` becomes the scenario's root ``seed`` (measurement noise, trajectory, ... via
  ``Scenario.rng(stream)``).

Runs of different parameter combinations with the same layout index therefore share their
layout and their noise draws (common random numbers): a parameter's effect is measured on
paired layouts, with the layout-to-layout spread removed from the comparison. Since
``run_id = layout_index * n_combos + combo_index``, the seeds are a pure function of
``(sweep_seed, run_id, n_combos)``: any row can be recomputed alone, in any process, and
the rows do not depend on the number of workers or the order of completion.

``SeedSequence([a, b])`` hashes its whole entropy list, so neighbouring layout indices give
statistically independent streams (unlike ``seed + index``).
"""

from __future__ import annotations

import numpy as np

__all__ = ["run_seeds"]


def run_seeds(sweep_seed: int, layout_index: int) -> dict[str, int]:
    """Seeds of the runs of one layout.

    Parameters
    ----------
    sweep_seed : int
        Root seed of the sweep, >= 0.
    layout_index : int
        Index of the layout, 0 <= layout_index < layouts.

    Returns
    -------
    dict
        ``{"leds_seed": int, "run_seed": int}``, both in [0, 2**32).
    """
    if sweep_seed < 0 or layout_index < 0:
        raise ValueError("seeds and indices must be >= 0")
    words = np.random.SeedSequence([int(sweep_seed), int(layout_index)]).generate_state(2, dtype=np.uint32)
    return {"leds_seed": int(words[0]), "run_seed": int(words[1])}
