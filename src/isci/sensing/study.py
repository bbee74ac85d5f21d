"""Localisation studies: random positions, batch measurement and error statistics.

Above :mod:`isci.sensing.table` (the fingerprint model) and :mod:`isci.sensing.localize`
(the matcher), so that neither of those imports the other's user.
"""

from __future__ import annotations

import numpy as np

from .. import resources
from ..errors import InputError
from .table import SensingModel


def sample_positions(system, n: int, rng: np.random.Generator, only_receiving: bool = False) -> np.ndarray:
    """``n`` uniform random positions in the room, or in the receiving plane I = MEC n room, (n, 2), m."""
    room = system.scenario.room
    lo, hi = np.zeros(2), np.array([room.length_m, room.width_m])
    if not only_receiving:
        return lo + rng.random((n, 2)) * (hi - lo)
    mec = system.regions.mec
    c, r = np.asarray(mec.center, float), float(mec.radius)
    out = np.empty((0, 2))
    while len(out) < n:  # rejection sampling; acceptance = area(I) / area(room)
        pts = lo + rng.random((2 * n + 16, 2)) * (hi - lo)
        pts = pts[np.sum((pts - c) ** 2, axis=1) <= r * r]
        out = np.vstack([out, pts])
    return out[:n]


def error_stats(err_m) -> dict:
    """mean / median / p95 / max of localisation errors, m (NaN-free input; None if empty)."""
    e = np.asarray(err_m, float)
    if e.size == 0:
        return {"mean": None, "median": None, "p95": None, "max": None}
    return {"mean": float(e.mean()), "median": float(np.median(e)), "p95": float(np.percentile(e, 95)),
            "max": float(e.max())}


def localization_study(system, positions: int = 1000, seed: int | None = None, only_receiving: bool = False,
                       model=None, powers_w=None) -> dict:
    """Locate people at random positions under the baseline powers: the JSON "localization" section.

    Parameters
    ----------
    system : isci.system.System
    positions : int
        Number of random true positions (>= 1).
    seed : int, optional
        Seed of positions and noise; default: the scenario stream ``"locate"``.
    only_receiving : bool
        Draw positions only inside the receiving plane I (MEC n room).
    model : SensingModel, optional
        Reuse a built model.
    powers_w : (M,), optional
        LED powers (default ``system.baseline_powers()``).

    Returns
    -------
    dict
        ``{"positions", "candidates", "floor_element_m", "error_m": {"mean", "median", "p95",
        "max"}, "detected_pct"}``; errors in m over the detected samples, detected_pct in %.
    """
    if isinstance(positions, bool) or not isinstance(positions, (int, np.integer)) or positions < 1:
        raise InputError("positions", positions, "must be an integer >= 1")
    sc = system.scenario
    floor_rows = resources.floor_shape(sc.room.length_m, sc.room.width_m, sc.sensing.floor_element_m)[1]
    patches = resources.body_patch_count(sc.user.width_m, sc.user.depth_m, sc.user.height_m, sc.user.patch_m)[0]
    if model is None:  # the table's own guard first, so that the message names its field
        resources.check_table(sc, system.n_leds, len(system.pd_xyz))
    resources.check_batch("--positions", int(positions), system.n_leds, len(system.pd_xyz), patches, floor_rows)
    model = model or SensingModel(system)
    rng = np.random.default_rng(seed) if seed is not None else system.scenario.rng("locate")
    p = system.baseline_powers() if powers_w is None else np.asarray(powers_w, float)
    xy = sample_positions(system, int(positions), rng, only_receiving)
    meas = model.measure_batch(xy, p, rng)
    res = model.localizer(p).locate(meas)
    err = np.linalg.norm(res.xy[res.detected] - xy[res.detected], axis=1)
    return {
        "positions": int(positions),
        "candidates": int(model.K),
        "floor_element_m": float(model.grid.side_m),
        "error_m": error_stats(err),
        "detected_pct": float(100.0 * res.detected.mean()),
    }
