"""Sensing that scales with the floor: tiled fingerprint tables and local multi-occupant estimation.

The change tensor of one room, D (K, M, N), is quadratic in the floor area (K and M, N all grow
with it): 60,000 elements x 150 x 150 is 1.35e9 numbers for the office. A person changes only the
PDs near them, so the floor is cut into square *tiles* (cores of ``tile_m``); each tile has a
*box* = core + ``halo_m`` on every side (clipped to the floor), and its table is built by the
ordinary :class:`isci.sensing.SensingModel` of the box as a room of its own, with the luminaires
and PDs that lie in the box, and kept only for the candidates of the core (float32).

Memory per tile: K_core x M_box x N_box x 4 B; for the office (4 m cores, 3 m halo, 0.1 m
elements): 1,600 x ~25 x ~25 x 4 B = 4 MB per tile, 40 tiles, about 160 MB; it grows with the
number of tiles, i.e. linearly in the floor area. Build time: one box model per tile (its own
table over the box, 10,000 x 25 x 25 float64 = 50 MB transient), also linear in the area.

What the box leaves out (stated, not bounded here): the body gain and removed floor paths of
luminaires and PDs outside the box, and floor paths outside the box. With a halo >= the floor
footprint radius of a PD's FOV (z_ceiling tan(FOV) = 5.2 m for 60 deg) nothing a box PD sees is
left out except the light of luminaires beyond the halo; the default 3 m halo trades that for
memory. A tile's ``max_error`` against a full-floor model is measured on small floors in the
tests (exact when the box is the whole floor).

Multi-occupant estimation (:func:`estimate`), local and merged: the signed PD changes of several
people far apart are taken as additive (the bodies' shadows do not overlap; helper H's
``sensing/multi.py`` on branch i11 models the overlap and should replace this assumption after
the merge). Greedy (matching pursuit), one person per round: every tile is searched for the
candidate that best explains its residual (least squares over the tile's PDs), and the candidate
of largest reduction of the normalised residual energy over all tiles whose residual statistic exceeds its chi-square false-alarm threshold is taken (tiles share
PDs, so the tile is chosen by the fit, not by its statistic); that person's predicted change is
subtracted from the residual of the tile's PDs, and the rounds stop when no tile is above its
threshold or no candidate reduces the residual energy by more than that threshold.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from scipy.special import chdtri

from ..scenario import Scenario, scenario_from_dict
from ..sensing import SensingModel

__all__ = ["Tile", "TiledTables", "plan_tiles", "build_tiles", "estimate", "count_study"]


@dataclass
class Tile:
    core: tuple[float, float, float, float]
    box: tuple[float, float, float, float]
    leds: np.ndarray  # global LED indices in the box
    pds: np.ndarray  # global PD indices in the box
    candidates_xy: np.ndarray | None = None  # (K_core, 2) global, m
    D: np.ndarray | None = None  # (K_core, M_box, N_box) float32, W per W
    build_s: float = 0.0

    @property
    def nbytes(self) -> int:
        return int(self.D.nbytes if self.D is not None else 0)


@dataclass
class TiledTables:
    tiles: list
    M: int
    N: int
    element_m: float

    @property
    def nbytes(self) -> int:
        return sum(t.nbytes for t in self.tiles)

    def signed_tables(self, powers_w: np.ndarray) -> list:
        """Per tile, the signed aggregate change at every core candidate, (K_core, N_box), W."""
        p = np.asarray(powers_w, dtype=float)
        return [np.einsum("i,kij->kj", p[t.leds].astype(np.float32), t.D).astype(float) for t in self.tiles]


def _snap(v: float, s: float) -> float:
    return round(v / s) * s


def plan_tiles(sc: Scenario, tile_m: float = 4.0, halo_m: float = 3.0) -> list:
    """Cut the floor into tiles of side ``tile_m`` (snapped to floor elements) with boxes of ``halo_m``."""
    L, W = sc.room.length_m, sc.room.width_m
    s = sc.sensing.floor_element_m
    tile_m = max(_snap(tile_m, s), s)
    halo_m = _snap(halo_m, s)
    led, pd = sc.led_xy(), sc.pd_xy()
    tiles = []
    for y0 in np.arange(0.0, W - 1e-9, tile_m):
        for x0 in np.arange(0.0, L - 1e-9, tile_m):
            core = (float(x0), float(y0), float(min(x0 + tile_m, L)), float(min(y0 + tile_m, W)))
            box = (max(core[0] - halo_m, 0.0), max(core[1] - halo_m, 0.0), min(core[2] + halo_m, L),
                   min(core[3] + halo_m, W))
            inb = lambda q: (q[:, 0] >= box[0]) & (q[:, 0] <= box[2]) & (q[:, 1] >= box[1]) & (q[:, 1] <= box[3])  # noqa: E731
            tiles.append(Tile(core, box, np.flatnonzero(inb(led)), np.flatnonzero(inb(pd))))
    return tiles


def _box_scenario(sc: Scenario, t: Tile) -> Scenario:
    d = sc.to_dict()
    d.pop("office", None)
    bx0, by0, bx1, by1 = t.box
    d["room"]["length_m"] = bx1 - bx0
    d["room"]["width_m"] = by1 - by0
    d["leds"]["layout"] = "explicit"
    d["leds"].pop("count", None)
    d["leds"]["positions_m"] = (sc.led_xy()[t.leds] - [bx0, by0]).tolist()
    d["sensing"]["pd_layout"] = "explicit"
    d["sensing"]["pd_positions_m"] = (sc.pd_xy()[t.pds] - [bx0, by0]).tolist()
    d["receiver"]["grid_spacing_m"] = min(d["receiver"].get("grid_spacing_m", 0.05), min(bx1 - bx0, by1 - by0))
    return scenario_from_dict(d)


class _Box:
    """The minimal system a SensingModel reads: scenario, led_xyz, pd_xyz."""

    def __init__(self, sc: Scenario):
        z = sc.room.height_m
        self.scenario = sc
        self.led_xyz = np.column_stack([sc.led_xy(), np.full(len(sc.led_xy()), z)])
        self.pd_xyz = np.column_stack([sc.pd_xy(), np.full(len(sc.pd_xy()), z)])


def build_tiles(sc: Scenario, tile_m: float = 4.0, halo_m: float = 3.0, only: list | None = None) -> TiledTables:
    """Build every tile's table (or the tiles with indices ``only``); see the module docstring."""
    tiles = plan_tiles(sc, tile_m, halo_m)
    for k, t in enumerate(tiles):
        if only is not None and k not in only:
            continue
        t0 = time.perf_counter()
        bsc = _box_scenario(sc, t)
        model = SensingModel(_Box(bsc))
        gxy = model.candidates_xy + [t.box[0], t.box[1]]
        s = sc.sensing.floor_element_m
        c = t.core
        keep = (gxy[:, 0] >= c[0]) & (gxy[:, 0] < c[2] - 1e-9 + (s if c[2] >= sc.room.length_m else 0)) & \
               (gxy[:, 1] >= c[1]) & (gxy[:, 1] < c[3] - 1e-9 + (s if c[3] >= sc.room.width_m else 0))
        t.candidates_xy = gxy[keep]
        t.D = model.D[keep].astype(np.float32)
        t.build_s = time.perf_counter() - t0
        del model
    return TiledTables(tiles, len(sc.led_xy()), len(sc.pd_xy()), sc.sensing.floor_element_m)


def estimate(tables: TiledTables, signed_meas: np.ndarray, powers_w: np.ndarray, sigma_w: np.ndarray,
             false_alarm: float = 1e-3, max_people: int = 100, model_rel: float = 0.15) -> np.ndarray:
    """Positions (n, 2) of the people explaining a signed PD change vector (N,), W (module docstring).

    ``sigma_w`` (N,) is the noise std of each PD's change; a tile is searched while
    ``sum_j (r_j / sigma_j)^2`` over its PDs exceeds the chi-square quantile of ``false_alarm``.
    The tables are a model (tiles leave out luminaires beyond the halo, people are not exactly
    additive), so each PD's std is widened to ``sqrt(sigma_j^2 + (model_rel * meas_j)^2)``
    (``model_rel`` = 15 %: a choice, above the 6-12 % tile error measured with a 3 m halo on a
    12 x 8 m floor; 0 for a noise-only test).
    """
    r = np.asarray(signed_meas, dtype=float).copy()
    sig = np.sqrt(np.asarray(sigma_w, dtype=float) ** 2 + (model_rel * r) ** 2)
    tabs = tables.signed_tables(powers_w)
    built = [k for k, t in enumerate(tables.tiles) if t.D is not None]
    thr = {k: float(chdtri(max(len(tables.tiles[k].pds), 1), false_alarm)) for k in built}
    found = []
    for _ in range(max_people):
        live = [k for k in built
                if np.sum((r[tables.tiles[k].pds] / sig[tables.tiles[k].pds]) ** 2) > thr[k]]
        if not live:
            break
        best = None  # (reduction of the normalised residual energy, tile, candidate)
        for k in live:
            t = tables.tiles[k]
            rt = r[t.pds] / sig[t.pds]
            T = tabs[k] / sig[t.pds]
            red = (rt * rt).sum() - ((T - rt) ** 2).sum(axis=1)
            i = int(np.argmax(red))
            if red[i] > thr[k] and (best is None or red[i] > best[0]):
                best = (float(red[i]), k, i)
        if best is None:  # no candidate explains more than the noise threshold of its tile
            break
        _, k, i = best
        t = tables.tiles[k]
        found.append(t.candidates_xy[i])
        r[t.pds] -= tabs[k][i]  # the person's predicted change leaves the residual of the tile's PDs
    return np.asarray(found).reshape(-1, 2)


def count_study(sc: Scenario, tables: TiledTables, people=(1, 2, 3, 4), trials: int = 20, min_sep_m: float = 3.0,
                powers_w: np.ndarray | None = None, seed_stream: str = "tiles-study", model_rel: float = 0.15) -> dict:
    """Count accuracy and per-person error of :func:`estimate` on a floor small enough for one full model.

    Truth: n people at random candidate positions at least ``min_sep_m`` apart; their signed PD
    changes from the full-floor :class:`SensingModel` added (the same additivity the estimator
    assumes, so this measures the tiling and the greedy search, not body overlap), plus the
    sensing noise (``null_sigma`` at the powers, Gaussian). Errors: each true person matched to
    the nearest unused estimate (greedy), m. Randomness: ``scenario.rng(seed_stream)``.
    """
    from ..sensing import SensingModel

    full = SensingModel(_Box(sc))
    p = np.full(full.M, sc.leds.p_fixed_w) if powers_w is None else np.asarray(powers_w, dtype=float)
    sigma = full.null_sigma(p)
    rng = sc.rng(seed_stream)
    out = {}
    for n in people:
        correct, errs = 0, []
        for _ in range(trials):
            pts: list = []
            while len(pts) < n:
                q = full.candidates_xy[rng.integers(full.K)]
                if all(np.hypot(*(q - r)) >= min_sep_m for r in pts):
                    pts.append(q)
            truth = np.asarray(pts)
            meas = np.einsum("i,bij->j", p, full.change_tensor(truth)) + rng.normal(0.0, sigma)
            est = estimate(tables, meas, p, sigma, sc.sensing.false_alarm_rate, max_people=2 * n + 2,
                           model_rel=model_rel)
            correct += int(len(est) == n)
            used = np.zeros(len(est), dtype=bool)
            for t in truth:
                if used.all():
                    break
                d = np.where(used, np.inf, np.hypot(*(est - t).T))
                k = int(np.argmin(d))
                used[k] = True
                errs.append(float(d[k]))
        e = np.asarray(errs) if errs else np.zeros(1)
        out[str(n)] = {"count_accuracy_pct": 100.0 * correct / trials, "error_mean_m": float(e.mean()),
                       "error_p95_m": float(np.percentile(e, 95)), "trials": trials}
    return out
