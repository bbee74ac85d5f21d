"""Sensing that scales with the floor: cell tables shared by translation, local multi-occupant estimation.

The change tensor of one room, D (K, M, N), is quadratic in the floor area: 60,000 elements x
150 x 150 = 1.35e9 numbers for the office. A person changes only the PDs near them, so the
floor is cut into square *cells* (``cell_m``, by default the luminaire pitch, 2 m) and each cell
gets a table over its own candidates only (:class:`isci.sensing.table.SubsetSensingModel`), with

* the PDs within ``pd_reach_m`` of the cell (its features; 12 for the office at 3 m),
* the luminaires within ``led_reach_m`` of the cell (69 at 8 m), and
* the floor paths of a *window*: the cell plus ``table_halo_m`` (3 m) on every side, clipped
  to the room.

Measured on an interior cell of the office at 0.1 m (aggregate signed change at 20 W each,
relative vector error, ``docs/building.md``): a 3 m window against a 7 m one 1.5 % (median);
luminaires within 8 m against 12 m 4.0 %, 10 m 1.2 %, 6 m 9.3 %. The luminaire reach matters
because far luminaires light the body's sides and lengthen its shadow (their body gain and
removed floor gain partly cancel, so neither may be dropped alone: body gain only for the far
ones is worse, 21 %, than neither).

Translation. When the luminaires (and the PDs) form a complete regular grid, a cell's geometry
(its candidates, the luminaires and PDs within reach, the window) is the same up to a shift for
every cell whose window the walls clip the same way. The grid is continued beyond the walls by
*virtual* luminaires and PDs, so that a cell near a wall has the same luminaire set as an
interior one; the virtual ones are then dropped as columns (exact: D is per luminaire and per
PD, a missing one contributes nothing). A cell's geometry is keyed by the relative coordinates
of its window, luminaires and PDs; cells with equal keys share one table (one *class*), and a
mirror in y (x -> x, y -> cell height - y) is tried too (the office's PDs sit 0.1 m beside
their luminaire along x, so only y is a symmetry). The office: 150 cells, 15 classes, one
SensingModel build each. Without a regular grid every cell is its own class (still linear in
the floor area).

Memory: a class table is K_cell x M_c x N_c float32 (400 x 69 x 12 x 4 B = 1.3 MB); each cell
keeps its columns as an (m, K_cell n) float32 view-copy for fast signed tables (200 MB for the
office in all). The transient of one class build is its SensingModel (prefix sums over the
window: 69 x 12 x 80 x 81 x 2 float64 = 21 MB per layout).

Multi-occupant estimation (:class:`LocalEstimator`), local and merged: the signed PD changes
of several people are taken as additive (helper Q's ``sensing/multi.py`` models overlapping
bodies; here the people are taken far enough apart). Each cell's residual over its PDs is
tested against the chi-square false-alarm threshold of ``sensing.false_alarm_rate``; matching
pursuit takes, among the cells above threshold, the candidate whose predicted change most
reduces the normalised residual energy of its cell's PDs, and removes that change; rounds stop
when no cell is above threshold or no candidate reduces the energy by more than the threshold.
Across time steps the estimator keeps its previous estimates while they still explain every
cell (all cells below threshold) and re-estimates only the 3 x 3 blocks of cells around the
cells that fail *anew* (above threshold with a residual that changed by more than the noise
since they were last explained or searched; a misfit that persists is retried every
``recheck`` steps, not at every step or power change), first by re-placing only the estimates
in the failing cells (the person who moved): the work per step follows the occupants who
moved, not the floor, and the estimates elsewhere are kept.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from ..physics.noise import NoiseParams, chi2_isf, shot_variance, thermal_variance
from ..scenario import Scenario, scenario_from_dict
from ..sensing.nlos import FloorGrid, floor_factors
from ..sensing.table import SubsetSensingModel

__all__ = ["Cell", "CellClass", "TiledTables", "plan_cells", "build_tiles", "LocalEstimator", "count_study",
           "floor_empty_gain"]

_ROUND = 6  # relative coordinates are keyed to 1e-6 m


@dataclass
class CellClass:
    """One table shared by every cell of the same geometry (up to a shift or a y-mirror)."""

    D: np.ndarray  # (K_cell, M_c, N_c) float32, W per W
    led_rel: np.ndarray  # (M_c, 2) luminaire positions relative to the cell origin, m (virtual ones included)
    pd_rel: np.ndarray  # (N_c, 2)
    build_s: float = 0.0


@dataclass
class Cell:
    rect: tuple  # (x0, y0, x1, y1), m
    ix0: int  # first floor-element column / row of the cell
    iy0: int
    nx: int
    ny: int
    box: tuple = ()  # the window: the cell + halo, clipped to the room, m
    key: tuple = ()
    key_m: tuple = ()
    led_rel: np.ndarray | None = None  # (m_v, 2) luminaires within reach (virtual ones included)
    led_idx: np.ndarray | None = None  # (m_v,) global index, -1 for a virtual luminaire
    pd_rel: np.ndarray | None = None
    pd_idx: np.ndarray | None = None
    cls: int = -1
    mirror: bool = False
    leds: np.ndarray | None = None  # (m,) global indices of the real luminaires of the table
    pds: np.ndarray | None = None  # (n,) global indices of the real PDs
    Dm: np.ndarray | None = None  # (m, K n) float32: the cell's table, luminaire-major
    candidates_xy: np.ndarray | None = None  # (K, 2), m

    @property
    def K(self) -> int:
        return self.nx * self.ny

    @property
    def nbytes(self) -> int:
        return int(self.Dm.nbytes if self.Dm is not None else 0)


@dataclass
class TiledTables:
    cells: list
    classes: list
    M: int
    N: int
    element_m: float
    ncx: int  # elements per cell along x (the last cell of a row may be narrower)
    ncy: int
    NX: int  # floor elements along x, y
    NY: int
    params: dict = field(default_factory=dict)
    build_s: float = 0.0

    @property
    def nbytes(self) -> int:
        return sum(c.nbytes for c in self.cells)

    def locate(self, xy) -> tuple[np.ndarray, np.ndarray]:
        """Cell and candidate index of the floor element containing each position (B, 2)."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        s = self.element_m
        ix = np.clip(np.floor(xy[:, 0] / s).astype(int), 0, self.NX - 1)
        iy = np.clip(np.floor(xy[:, 1] / s).astype(int), 0, self.NY - 1)
        cx, cy = ix // self.ncx, iy // self.ncy
        ncells_x = -(-self.NX // self.ncx)
        c = cy * ncells_x + cx
        nx = np.array([self.cells[k].nx for k in c], dtype=int) if len(c) else np.zeros(0, int)
        k = (iy - cy * self.ncy) * nx + (ix - cx * self.ncx)
        return c, k

    def change(self, cell: int, cand: int, powers_w: np.ndarray) -> np.ndarray:
        """Signed aggregate change at the cell's PDs for a person at candidate ``cand``, (n,), W."""
        c = self.cells[cell]
        n = len(c.pds)
        return powers_w[c.leds].astype(np.float32) @ c.Dm[:, cand * n:(cand + 1) * n]

    def signed_table(self, cell: int, powers_w: np.ndarray) -> np.ndarray:
        """Signed aggregate change at every candidate of the cell, (K, n), W (Eq. 8 without the modulus)."""
        c = self.cells[cell]
        return (powers_w[c.leds].astype(np.float32) @ c.Dm).reshape(c.K, len(c.pds))


def _snap(v: float, s: float) -> float:
    return round(v / s) * s


def _rect_dist(rect, q: np.ndarray) -> np.ndarray:
    x0, y0, x1, y1 = rect
    dx = np.maximum(np.maximum(x0 - q[:, 0], q[:, 0] - x1), 0.0)
    dy = np.maximum(np.maximum(y0 - q[:, 1], q[:, 1] - y1), 0.0)
    return np.hypot(dx, dy)


def _lattice(xy: np.ndarray):
    """(x0, ax, nx, y0, ay, ny) if the points are a complete evenly spaced rectangular grid, else None."""
    if len(xy) < 4:
        return None
    ux = np.unique(np.round(xy[:, 0], _ROUND))
    uy = np.unique(np.round(xy[:, 1], _ROUND))
    if len(ux) < 2 or len(uy) < 2 or len(ux) * len(uy) != len(xy):
        return None
    dx, dy = np.diff(ux), np.diff(uy)
    if np.ptp(dx) > 1e-6 or np.ptp(dy) > 1e-6:
        return None
    if len(np.unique(np.round(xy, _ROUND), axis=0)) != len(xy):
        return None
    return float(ux[0]), float(dx.mean()), len(ux), float(uy[0]), float(dy.mean()), len(uy)


def _extended(xy: np.ndarray, pad_m: float, L: float, W: float):
    """The points plus, when they are a complete regular grid, that grid continued ``pad_m`` beyond the
    walls (virtual points). Returns (P, 2) positions and (P,) global index (-1: virtual)."""
    lat = _lattice(xy)
    if lat is None:
        return xy.copy(), np.arange(len(xy))
    x0, ax, nx, y0, ay, ny = lat
    ia = np.arange(-int(math.ceil(pad_m / ax)) - 1, nx + int(math.ceil(pad_m / ax)) + 1)
    ja = np.arange(-int(math.ceil(pad_m / ay)) - 1, ny + int(math.ceil(pad_m / ay)) + 1)
    gi, gj = np.meshgrid(ia, ja)
    pts = np.column_stack([x0 + ax * gi.ravel(), y0 + ay * gj.ravel()])
    keep = (pts[:, 0] >= -pad_m) & (pts[:, 0] <= L + pad_m) & (pts[:, 1] >= -pad_m) & (pts[:, 1] <= W + pad_m)
    pts = pts[keep]
    lookup = {tuple(np.round(q, _ROUND)): k for k, q in enumerate(xy)}
    idx = np.array([lookup.get(tuple(np.round(q, _ROUND)), -1) for q in pts], dtype=int)
    return pts, idx


def _key(rel_box, nx, ny, led_rel, pd_rel):
    lk = tuple(map(tuple, np.round(led_rel[np.lexsort((led_rel[:, 1], led_rel[:, 0]))], _ROUND)))
    pk = tuple(map(tuple, np.round(pd_rel[np.lexsort((pd_rel[:, 1], pd_rel[:, 0]))], _ROUND)))
    return (nx, ny, tuple(np.round(rel_box, _ROUND)), lk, pk)


def plan_cells(sc: Scenario, cell_m: float | None = None, halo_m: float | None = None,
               led_reach_m: float | None = None, pd_reach_m: float | None = None,
               virtual: bool = True) -> tuple[list, dict]:
    """The cells of the floor and their geometry keys (module docstring); defaults from ``[office]``.

    ``virtual=False`` does not continue a regular grid beyond the walls (fewer shared cells).
    """
    o = sc.office
    cell_m = float(cell_m if cell_m is not None else (o.cell_m if o else 2.0))
    halo_m = float(halo_m if halo_m is not None else (o.table_halo_m if o else 3.0))
    led_reach_m = float(led_reach_m if led_reach_m is not None else (o.led_reach_m if o else 8.0))
    pd_reach_m = float(pd_reach_m if pd_reach_m is not None else (o.pd_reach_m if o else 3.0))
    L, W = sc.room.length_m, sc.room.width_m
    s = sc.sensing.floor_element_m
    grid = FloorGrid(L, W, s)
    NX, NY = grid.nx, grid.ny
    ncx = ncy = max(int(round(cell_m / s)), 1)
    if virtual:
        led_v, led_i = _extended(sc.led_xy(), led_reach_m, L, W)
        pd_v, pd_i = _extended(sc.pd_xy(), pd_reach_m, L, W)
    else:
        led_v, led_i = sc.led_xy(), np.arange(len(sc.led_xy()))
        pd_v, pd_i = sc.pd_xy(), np.arange(len(sc.pd_xy()))
    cells = []
    for cy in range(0, NY, ncy):
        for cx in range(0, NX, ncx):
            nx, ny = min(ncx, NX - cx), min(ncy, NY - cy)
            # the cell's rectangle: the extent of its elements
            x0 = grid.xs[cx] - s / 2
            y0 = grid.ys[cy] - s / 2
            rect = (x0, y0, x0 + nx * s, y0 + ny * s)
            box = (max(rect[0] - halo_m, 0.0), max(rect[1] - halo_m, 0.0), min(rect[2] + halo_m, L),
                   min(rect[3] + halo_m, W))
            lm = _rect_dist(rect, led_v) <= led_reach_m + 1e-9
            pm = _rect_dist(rect, pd_v) <= pd_reach_m + 1e-9
            o_ = np.array([x0, y0])
            c = Cell(rect, cx, cy, nx, ny, box=box, led_rel=led_v[lm] - o_, led_idx=led_i[lm], pd_rel=pd_v[pm] - o_,
                     pd_idx=pd_i[pm])
            h = ny * s
            rb = np.array([box[0] - x0, box[1] - y0, box[2] - x0, box[3] - y0])
            c.key = _key(rb, nx, ny, c.led_rel, c.pd_rel)
            mir = lambda q: np.column_stack([q[:, 0], h - q[:, 1]])  # noqa: E731
            c.key_m = _key(np.array([rb[0], h - rb[3], rb[2], h - rb[1]]), nx, ny, mir(c.led_rel), mir(c.pd_rel))

            cells.append(c)
    params = {"cell_m": ncx * s, "table_halo_m": halo_m, "led_reach_m": led_reach_m, "pd_reach_m": pd_reach_m,
              "NX": NX, "NY": NY, "ncx": ncx, "ncy": ncy}
    return cells, params


class _Sys:
    """The minimal system a SensingModel reads: scenario, led_xyz, pd_xyz (may lie outside its room)."""

    def __init__(self, sc: Scenario, led_xy: np.ndarray, pd_xy: np.ndarray, z: float):
        self.scenario = sc
        self.led_xyz = np.column_stack([led_xy, np.full(len(led_xy), z)])
        self.pd_xyz = np.column_stack([pd_xy, np.full(len(pd_xy), z)])


def _window_model(sc: Scenario, c: Cell) -> SubsetSensingModel:
    """SensingModel of the cell's window as a room of its own, D over the cell's elements only."""
    bx0, by0, bx1, by1 = c.box
    d = sc.to_dict()
    d.pop("office", None)
    d["room"]["length_m"] = bx1 - bx0
    d["room"]["width_m"] = by1 - by0
    mid = [[(bx1 - bx0) / 2, (by1 - by0) / 2]]  # placeholders: the model reads the system's positions
    d["leds"]["layout"] = "explicit"
    d["leds"].pop("count", None)
    d["leds"]["positions_m"] = mid
    d["sensing"]["pd_layout"] = "explicit"
    d["sensing"]["pd_positions_m"] = mid
    d["receiver"]["grid_spacing_m"] = min(d["receiver"].get("grid_spacing_m", 0.05), bx1 - bx0, by1 - by0)
    wsc = scenario_from_dict(d)
    o_ = np.array([c.rect[0], c.rect[1]])
    shift = o_ - [bx0, by0]
    s = sc.sensing.floor_element_m
    ix0 = int(round((c.rect[0] - bx0) / s))
    iy0 = int(round((c.rect[1] - by0) / s))
    sys_ = _Sys(wsc, c.led_rel + shift, c.pd_rel + shift, sc.room.height_m)
    # one block of removed-gain positions for the whole cell (4 * block >= K): the pair loop of the
    # shadow term runs once per (LED, PD) pair instead of once per pair and block
    return SubsetSensingModel(sys_, (ix0, iy0, ix0 + c.nx, iy0 + c.ny), block=max(16, -(-c.K // 4)))


def _order(rel: np.ndarray) -> np.ndarray:
    return np.lexsort((np.round(rel[:, 1], _ROUND), np.round(rel[:, 0], _ROUND)))


def build_tiles(sc: Scenario, cell_m: float | None = None, halo_m: float | None = None,
                led_reach_m: float | None = None, pd_reach_m: float | None = None, mirror: bool = True,
                share: bool = True, virtual: bool = True) -> TiledTables:
    """Build the cell tables of the floor (module docstring): one SubsetSensingModel per geometry class.

    ``share=False`` builds every cell on its own (the reference for the sharing test).
    """
    t_all = time.perf_counter()
    cells, par = plan_cells(sc, cell_m, halo_m, led_reach_m, pd_reach_m, virtual)
    classes: list = []
    by_key: dict = {}
    for c in cells:
        if share and c.key in by_key:
            c.cls, c.mirror = by_key[c.key], False
            continue
        if share and mirror and c.key_m in by_key:
            c.cls, c.mirror = by_key[c.key_m], True
            continue
        t0 = time.perf_counter()
        model = _window_model(sc, c)
        o = _order(c.led_rel)
        p = _order(c.pd_rel)
        D = model.D[:, o][:, :, p].astype(np.float32)
        classes.append(CellClass(D, c.led_rel[o], c.pd_rel[p], time.perf_counter() - t0))
        del model
        c.cls, c.mirror = len(classes) - 1, False
        if share:
            by_key[c.key] = c.cls
    s = sc.sensing.floor_element_m
    for c in cells:
        k = classes[c.cls]
        h = c.ny * s
        lrel = c.led_rel if not c.mirror else np.column_stack([c.led_rel[:, 0], h - c.led_rel[:, 1]])
        prel = c.pd_rel if not c.mirror else np.column_stack([c.pd_rel[:, 0], h - c.pd_rel[:, 1]])
        lcol = {tuple(np.round(q, _ROUND)): j for j, q in enumerate(k.led_rel)}
        pcol = {tuple(np.round(q, _ROUND)): j for j, q in enumerate(k.pd_rel)}
        lj = np.array([lcol[tuple(np.round(q, _ROUND))] for q in lrel], dtype=int)
        pj = np.array([pcol[tuple(np.round(q, _ROUND))] for q in prel], dtype=int)
        lr, pr = c.led_idx >= 0, c.pd_idx >= 0
        c.leds, c.pds = c.led_idx[lr], c.pd_idx[pr]
        iy, ix = np.divmod(np.arange(c.K), c.nx)
        rows = ((c.ny - 1 - iy) * c.nx + ix) if c.mirror else np.arange(c.K)
        sub = k.D[rows][:, lj[lr]][:, :, pj[pr]]  # (K, m, n)
        c.Dm = np.ascontiguousarray(sub.transpose(1, 0, 2)).reshape(len(c.leds), -1)
        gx = c.rect[0] + s * (ix + 0.5)
        gy = c.rect[1] + s * (iy + 0.5)
        c.candidates_xy = np.column_stack([gx, gy])
    tt = TiledTables(cells, classes, len(sc.led_xy()), len(sc.pd_xy()), s, par["ncx"], par["ncy"], par["NX"],
                     par["NY"], par)
    tt.build_s = time.perf_counter() - t_all
    return tt


# ---------------------------------------------------------------------------- noise of the whole floor
def floor_empty_gain(sc: Scenario, block: int = 4096) -> np.ndarray:
    """Empty-floor received power per emitted watt ``G[i, j] = c sum_k a_ik b_kj`` (Eq. 6), (M, N).

    Over the whole floor (the cells' windows are cut at their halo), in blocks of ``block``
    elements: a (M, B) and b (B, N) float64 per block (150 x 4,096 x 8 B = 4.9 MB).
    """
    s = sc.sensing
    z = sc.room.height_m
    led = np.column_stack([sc.led_xy(), np.full(len(sc.led_xy()), z)])
    pd = np.column_stack([sc.pd_xy(), np.full(len(sc.pd_xy()), z)])
    grid = FloorGrid(sc.room.length_m, sc.room.width_m, s.floor_element_m)
    m = float(sc.leds.m)
    fov = math.radians(s.fov_deg)
    c = s.floor_reflectivity * (m + 1.0) * s.area_m2 * grid.area_m2 / (2.0 * math.pi**2)
    G = np.zeros((len(led), len(pd)))
    for k0 in range(0, grid.n, block):
        a, b = floor_factors(led, pd, grid.xy[k0:k0 + block], m, fov, s.refractive_index, s.filter_gain)
        G += a @ b
    return c * G


class FloorNoise:
    """Std of each PD's measured change in an empty floor at powers p, (N,), W (as
    :meth:`isci.sensing.SensingModel.null_sigma` for aggregate features, with the whole floor's
    empty-room power): ``sqrt(shot + thermal) / R * sqrt(1 + 1 / n_ref)``."""

    def __init__(self, sc: Scenario, G: np.ndarray | None = None):
        self.G = floor_empty_gain(sc) if G is None else G
        self.npar = NoiseParams.sensing_from_scenario(sc)
        self.ref = math.sqrt(1.0 + 1.0 / sc.sensing.reference_samples)

    def sigma(self, powers_w: np.ndarray) -> np.ndarray:
        rec = np.asarray(powers_w, float) @ self.G
        var = shot_variance(rec, self.npar) + thermal_variance(self.npar)
        return np.sqrt(var) / self.npar.responsivity_a_per_w * self.ref


# ---------------------------------------------------------------------------- estimation
class LocalEstimator:
    """Local multi-occupant estimation on :class:`TiledTables` (module docstring).

    Greedy pursuit with refinement: a person is added at the candidate of largest reduction of
    the normalised residual energy (``|r|^2 - |r - T_k|^2`` over the candidate's cell PDs) among
    the cells above threshold; after every addition each estimate of the region is re-placed
    (coordinate descent: its change put back into the residual, the best candidate of its own and
    the adjacent cells taken) and dropped when no candidate reduces the energy by more than the
    threshold. Between time steps the estimates are kept while every cell stays below threshold;
    otherwise the 3 x 3 blocks of cells around the failing cells are refined starting from the
    previous estimates (tracking), the estimates elsewhere kept as they are.

    Work per step (issue 13, must-hold 1): a cell's signed table and its squares are cached as one
    (K, 2n) float64 block ``[T, T*T]`` and recomputed only when the power of one of the cell's own
    luminaires changed (an incidence test per step, not a key per call); the reduction of every
    candidate of a cell is then one mat-vec ``[T, T*T] @ [2 r / sigma^2, -1 / sigma^2]``. A cell
    whose residual stays above threshold after a search is *stuck*: it is searched again only
    when its residual has changed by more than the noise since (``|r - r_0|^2 / (2 sigma^2) >``
    its threshold over its PDs), not on every power change.

    Parameters
    ----------
    tables : TiledTables
    false_alarm : float
        Per-cell false-alarm probability of the residual test (``sensing.false_alarm_rate``).
    model_rel : float
        Each PD's std widened to ``sqrt(sigma^2 + (model_rel * meas)^2)`` for a truth that is not
        the tables themselves (0 when the measurements come from the tables).
    max_people : int
        Most people added in one update.
    sweeps : int
        Refinement sweeps after each addition.
    recheck : int
        A cell above threshold whose residual has not changed is searched again once it has not been
        searched for this many updates (``[office] sensing_recheck_steps`` on the day; choice: 30, a stuck
        misfit is retried every 30 s of the day; 5 and 10 measured on the whole day in docs/building.md).
    """

    def __init__(self, tables: TiledTables, false_alarm: float = 1e-3, model_rel: float = 0.0,
                 max_people: int = 200, sweeps: int = 2, recheck: int = 30):
        self.t = tables
        self.recheck = int(recheck)
        self.model_rel = float(model_rel)
        self.max_people = int(max_people)
        self.sweeps = int(sweeps)
        cells = tables.cells
        N = tables.N
        n = max(len(c.pds) for c in cells)
        self.pad = np.zeros((len(cells), n), dtype=int)
        self.mask = np.zeros((len(cells), n), dtype=bool)
        for k, c in enumerate(cells):
            self.pad[k, :len(c.pds)] = c.pds
            self.mask[k, :len(c.pds)] = True
        self.pds = [np.asarray(c.pds, dtype=np.intp) for c in cells]
        self.pds2 = [np.r_[c.pds, N + np.asarray(c.pds)].astype(np.intp) for c in cells]  # into [r-part, w-part]
        self.thr = np.array([chi2_isf(max(len(c.pds), 1), false_alarm) for c in cells])
        self._inc = np.zeros((len(cells), tables.M), dtype=bool)  # cell x luminaire of its table
        for k, c in enumerate(cells):
            self._inc[k, c.leds] = True
        ncx = -(-tables.NX // tables.ncx)
        ncy = -(-tables.NY // tables.ncy)
        self.adj = []
        for k in range(len(cells)):
            cy, cx = divmod(k, ncx)
            self.adj.append(np.array([yy * ncx + xx for yy in range(max(cy - 1, 0), min(cy + 2, ncy))
                                      for xx in range(max(cx - 1, 0), min(cx + 2, ncx))]))
        # per cell [T, T*T] (K, 2n) float64 at the powers in force: 150 x 400 x 24 x 8 B = 11.5 MB (office)
        self._A: list = [None] * len(cells)
        self._dirty = np.ones(len(cells), dtype=bool)
        self._p: np.ndarray | None = None
        self.prev: list = []  # (cell, cand) of the last estimate
        self.pursuits = 0
        # per cell: its residual over its PDs at the last step it was below threshold or was searched
        self._ref = np.zeros(self.pad.shape)
        self._has_ref = np.zeros(len(cells), dtype=bool)
        self._age = np.zeros(len(cells), dtype=int)  # updates since the cell was last in a searched region

    def reset(self) -> None:
        self.prev = []
        self._has_ref[:] = False
        self._dirty[:] = True

    def _powers(self, p: np.ndarray) -> None:
        """Mark the cells whose tables the new powers change (one of their luminaires changed)."""
        if self._p is None or self._p.shape != p.shape:
            self._dirty[:] = True
        else:
            ch = self._p != p
            if ch.any():
                self._dirty |= self._inc[:, ch].any(axis=1)
        self._p = p.copy()

    def _table(self, k: int) -> np.ndarray:
        """``[T, T*T]`` of cell k at the powers in force, (K, 2n) float64 (cached)."""
        if self._dirty[k] or self._A[k] is None:
            T = self.t.signed_table(k, self._p).astype(np.float64)
            self._A[k] = np.hstack([T, T * T])
            self._dirty[k] = False
        return self._A[k]

    def cell_stats(self, r: np.ndarray, sig: np.ndarray) -> np.ndarray:
        """Normalised residual energy of every cell over its PDs, (cells,)."""
        z = (r / sig)[self.pad]
        return np.where(self.mask, z * z, 0.0).sum(axis=1)

    def _best(self, r, w2, cells) -> tuple[float, int, int]:
        """(excess reduction over the cell's threshold, cell, candidate) of the best candidate in ``cells``;
        ``w2`` = 1 / sigma^2 (N,)."""
        v = np.concatenate([2.0 * r * w2, -w2])
        best, bk, bi = -np.inf, -1, -1
        for k in cells:
            k = int(k)
            red = self._table(k) @ v[self.pds2[k]]
            i = int(red.argmax())
            ex = float(red[i]) - self.thr[k]
            if ex > best:
                best, bk, bi = ex, k, i
        return best, bk, bi

    def _sub(self, r, k, i, sign=-1.0):
        pds = self.pds[k]
        r[pds] += sign * self._table(k)[i, :len(pds)]

    def _refine(self, work: list, r, w2) -> list:
        for _ in range(self.sweeps):
            changed = False
            out = []
            for k, i in work:
                self._sub(r, k, i, +1.0)  # put the person's change back
                ex, k2, i2 = self._best(r, w2, self.adj[k])
                if ex <= 0.0:  # not needed any more: dropped
                    changed = True
                    continue
                self._sub(r, k2, i2)
                out.append((k2, i2))
                changed |= (k2, i2) != (k, i)
            work = out
            if not changed:
                break
        return work

    def _pursue(self, r, sig, w2, region, work: list) -> list:
        self.pursuits += 1
        work = self._refine(work, r, w2)
        for _ in range(self.max_people):
            stats = self.cell_stats(r, sig)[region]
            live = region[stats > self.thr[region]]
            if live.size == 0:
                break
            ex, k, i = self._best(r, w2, live)
            if ex <= 0.0:
                break
            self._sub(r, k, i)
            near = np.isin([kk for kk, _ in work], self.adj[k]) if work else np.zeros(0, bool)
            work = [w for w, f in zip(work, near) if not f] + \
                self._refine([w for w, f in zip(work, near) if f] + [(k, i)], r, w2)
        return work

    def _sigma(self, meas: np.ndarray, sigma_w: np.ndarray) -> np.ndarray:
        if self.model_rel:
            return np.sqrt(sigma_w ** 2 + (self.model_rel * meas) ** 2)
        return sigma_w

    def _unchanged(self, r: np.ndarray, sig: np.ndarray) -> np.ndarray:
        """(cells,) bool: the cell's residual is within the noise of its reference,
        ``|r - r_ref|^2 / (2 sigma^2) <=`` its threshold over its PDs (False without a reference)."""
        d = (r[self.pad] - self._ref) / sig[self.pad]
        return self._has_ref & (0.5 * np.where(self.mask, d * d, 0.0).sum(axis=1) <= self.thr)

    def _remember(self, r: np.ndarray, rows: np.ndarray) -> None:
        self._ref[rows] = r[self.pad][rows]
        self._has_ref[rows] = True

    def estimate(self, meas: np.ndarray, powers_w: np.ndarray, sigma_w: np.ndarray) -> list:
        """Estimate from scratch over the whole floor; returns [(cell, candidate), ...]."""
        self.prev = []
        self._has_ref[:] = False
        return self.update(meas, powers_w, sigma_w, region=np.arange(len(self.t.cells)))

    def update(self, meas: np.ndarray, powers_w: np.ndarray, sigma_w: np.ndarray, region=None) -> list:
        """One time step: keep the previous estimates where they still explain the cells, refine the
        cells that fail anew and their neighbours from the previous estimates (class docstring).

        A cell *fails anew* when it is above threshold and its residual is not within the noise of its
        reference (the residual at the last step it was below threshold, or at the end of the last
        search of it). The region is the 3 x 3 block of cells around each cell failing anew. First
        only the estimates in the failing cells are re-placed (a person who moved); when that leaves
        a cell of the region failing anew, the region is searched (pursuit from the previous
        estimates), and when that too leaves one, estimated again from no estimates (cold), the
        result with fewer cells above threshold (then less residual energy) kept.
        """
        p = np.asarray(powers_w, float)
        self._powers(p)
        meas = np.asarray(meas, float)
        sig = self._sigma(meas, sigma_w)
        w2 = 1.0 / (sig * sig)
        r = meas.copy()
        for k, i in self.prev:
            self._sub(r, k, i)
        fresh = None
        self._age += 1
        stale = self._age > self.recheck
        if region is None:
            bad = self.cell_stats(r, sig) > self.thr
            fresh = bad & (~self._unchanged(r, sig) | stale)
            if not fresh.any():
                self._remember(r, ~bad)
                return self.prev
            region = np.unique(np.concatenate([self.adj[k] for k in np.flatnonzero(fresh)]))
        region = np.asarray(region)
        inr = np.zeros(len(self.t.cells), dtype=bool)
        inr[region] = True
        self._age[inr] = 0
        keep = [(k, i) for k, i in self.prev if not inr[k]]
        work = [(k, i) for k, i in self.prev if inr[k]]
        if fresh is not None and work:
            self.pursuits += 1
            r1 = r.copy()
            moved = self._refine([w for w in work if fresh[w[0]]], r1, w2)
            s1 = self.cell_stats(r1, sig)
            if not self._failing(inr, r1, s1, sig, stale):
                self._remember(r1, (s1 <= self.thr) | inr)
                self.prev = keep + [w for w in work if not fresh[w[0]]] + moved
                return self.prev
        r_best = r.copy()
        best = self._pursue(r_best, sig, w2, region, work)
        s_best = self.cell_stats(r_best, sig)
        n_bad = int((s_best[region] > self.thr[region]).sum())
        if n_bad and work and (fresh is None or self._failing(inr, r_best, s_best, sig, stale)):
            r_cold = meas.copy()
            for k, i in keep:
                self._sub(r_cold, k, i)
            cold = self._pursue(r_cold, sig, w2, region, [])
            s_cold = self.cell_stats(r_cold, sig)
            n_cold = int((s_cold[region] > self.thr[region]).sum())
            if (n_cold, s_cold[region].sum()) < (n_bad, s_best[region].sum()):
                best, r_best, s_best = cold, r_cold, s_cold
        self._remember(r_best, (s_best <= self.thr) | inr)
        self.prev = keep + best
        return self.prev

    def _failing(self, inr: np.ndarray, r, stats, sig, stale: np.ndarray) -> bool:
        """Whether a cell of the region (mask ``inr``) is above threshold and changed or due a recheck."""
        return bool(np.any(inr & (stats > self.thr) & (~self._unchanged(r, sig) | stale)))

    def positions(self, found: list) -> np.ndarray:
        """Floor positions (n, 2) of a list of (cell, candidate), m."""
        if not found:
            return np.zeros((0, 2))
        return np.array([self.t.cells[k].candidates_xy[i] for k, i in found])


def measure(tables: TiledTables, xy: np.ndarray, powers_w: np.ndarray, sigma_w: np.ndarray | None,
            rng: np.random.Generator | None) -> np.ndarray:
    """Simulated signed PD changes (N,), W, of people at ``xy`` (n, 2): the sum of each person's change
    from the tables at the element containing them (additive people), plus Gaussian noise of std
    ``sigma_w`` (none when ``rng`` is None)."""
    p = np.asarray(powers_w, float)
    out = np.zeros(tables.N)
    xy = np.asarray(xy, float).reshape(-1, 2)
    if len(xy):
        cs, ks = tables.locate(xy)
        for c, k in zip(cs, ks):
            out[tables.cells[c].pds] += tables.change(int(c), int(k), p)
    if rng is not None:
        out += rng.normal(0.0, sigma_w)
    return out


def match_errors(truth: np.ndarray, est: np.ndarray) -> np.ndarray:
    """Each true person matched greedily (closest pair first) to an unused estimate: distances (<= n), m."""
    if len(truth) == 0 or len(est) == 0:
        return np.zeros(0)
    d = np.hypot(truth[:, None, 0] - est[None, :, 0], truth[:, None, 1] - est[None, :, 1])
    out = []
    d = d.copy()
    for _ in range(min(d.shape)):
        a, b = np.unravel_index(int(np.argmin(d)), d.shape)
        out.append(float(d[a, b]))
        d[a, :] = np.inf
        d[:, b] = np.inf
    return np.asarray(out)


def count_study(sc: Scenario, tables: TiledTables, people=(1, 2, 3, 4), trials: int = 20, min_sep_m: float = 3.0,
                powers_w: np.ndarray | None = None, seed_stream: str = "tiles-study", model_rel: float = 0.15,
                truth: str = "full") -> dict:
    """Count accuracy and per-person error of :class:`LocalEstimator` on a floor small enough for one full model.

    Truth (``truth = "full"``): n people at random floor elements at least ``min_sep_m`` apart,
    their signed PD changes from the full-floor :class:`isci.sensing.SensingModel` added (the
    additivity the estimator assumes, so this measures the cells' truncation and the search, not
    body overlap), plus the sensing noise (``null_sigma`` at the powers). ``truth = "tables"``
    uses the tables themselves (as the day does). Errors: greedy matching (:func:`match_errors`),
    m. Randomness: ``scenario.rng(seed_stream)``.
    """
    from ..sensing import SensingModel

    z = sc.room.height_m
    full = SensingModel(_Sys(sc, sc.led_xy(), sc.pd_xy(), z)) if truth == "full" else None
    p = np.full(tables.M, sc.leds.p_fixed_w) if powers_w is None else np.asarray(powers_w, dtype=float)
    sigma = full.null_sigma(p) if full is not None else FloorNoise(sc).sigma(p)
    cand = np.vstack([c.candidates_xy for c in tables.cells])
    rng = sc.rng(seed_stream)
    est = LocalEstimator(tables, sc.sensing.false_alarm_rate, model_rel=model_rel if full is not None else 0.0)
    out = {}
    for n in people:
        correct, errs = 0, []
        for _ in range(trials):
            pts: list = []
            while len(pts) < n:
                q = cand[rng.integers(len(cand))]
                if all(np.hypot(*(q - r)) >= min_sep_m for r in pts):
                    pts.append(q)
            tr = np.asarray(pts)
            if full is not None:
                meas = np.einsum("i,bij->j", p, full.change_tensor(tr)) + rng.normal(0.0, sigma)
            else:
                meas = measure(tables, tr, p, sigma, rng)
            found = est.positions(est.estimate(meas, p, sigma))
            correct += int(len(found) == n)
            errs.extend(match_errors(tr, found).tolist())
        e = np.asarray(errs) if errs else np.zeros(1)
        out[str(n)] = {"count_accuracy_pct": 100.0 * correct / trials, "error_mean_m": float(e.mean()),
                       "error_p95_m": float(np.percentile(e, 95)), "trials": trials}
    return out
