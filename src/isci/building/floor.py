"""An open-plan floor: luminaire grid, calculation points, desks and the sparse illuminance matrix.

The illuminance of every luminaire on every calculation point of the receiving (desk) plane is
paper Eq. 3 (:func:`isci.physics.photometry.illuminance_per_watt`, lx per optical W). On a
floor the matrix is stored sparse: a luminaire's entry on a point is kept only where it is at
least ``cut_rel`` times the largest entry of that point (:attr:`Floor.e_sparse`).

Error bound of the cut. Every entry is >= 0, so the sparse illuminance never exceeds the true
one: a power vector that meets a lower bound with the sparse rows meets it with the true rows
(the cut is *conservative*; it can only cost energy, never compliance). The neglected
illuminance at point l is at most ``p_max * sum_dropped e_li``; its largest value over the
floor is :attr:`Floor.cut_bound_lx` (computed exactly, not estimated). For a Lambertian m = 1
luminaire, ``e(r) / e(0) = h^4 / (r^2 + h^2)^2``, so a cut c keeps the luminaires within
``r = h sqrt(c^(-1/2) - 1)`` of a point: 3 h = 6.45 m for c = 0.01, 5.5 h = 11.9 m for the
default c = 0.001 (at most ~110 luminaires of a 2 m grid per point on any floor size). Measured
on the office at 11 instants of the day: c = 0.01 costs 3.0-3.7 % more power than the uncut
LP (bound 115 lx), c = 0.001 costs 0.24-0.40 % (bound 16.4 lx).

Sizes for ``examples/office.toml`` (30 x 20 m, 0.2 m grid, M = 150): L = 15,000 points; the
dense block built per 4,096 points is 4,096 x 150 x 8 B = 4.9 MB; the sparse matrix keeps about
76 of 150 luminaires per point at c = 0.001 (1.1 M entries, 14 MB in CSR; 30 at c = 0.01).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import sparse

from ..errors import InfeasibleError, InputError
from ..physics.photometry import illuminance_per_watt
from ..scenario import Scenario

__all__ = ["Floor", "floor_from_scenario", "cell_centres", "points_in_rect"]

_BLOCK = 4096


def cell_centres(length_m: float, width_m: float, spacing_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Cell-centre coordinates of a grid of about ``spacing_m`` covering the floor, m."""
    nx = max(int(round(length_m / spacing_m)), 1)
    ny = max(int(round(width_m / spacing_m)), 1)
    xs = (np.arange(nx) + 0.5) * (length_m / nx)
    ys = (np.arange(ny) + 0.5) * (width_m / ny)
    return xs, ys


def points_in_rect(xy: np.ndarray, rect) -> np.ndarray:
    """Boolean mask (L,) of the points inside ``rect = [x0, y0, x1, y1]`` (edges included)."""
    x0, y0, x1, y1 = rect
    return (xy[:, 0] >= x0) & (xy[:, 0] <= x1) & (xy[:, 1] >= y0) & (xy[:, 1] <= y1)


@dataclass
class Floor:
    """The floor of an ``[office]`` scenario bound to its photometry.

    Attributes
    ----------
    led_xy : ndarray (M, 2)
        Luminaire ceiling positions, m.
    xs, ys : ndarray (nx,), (ny,)
        Calculation-grid coordinates (cell centres), m.
    xy : ndarray (L, 2)
        Points, row-major (``xy.reshape(ny, nx, 2)``), m.
    e_sparse : scipy.sparse.csr_matrix (L, M)
        Illuminance per optical watt after the cut, lx/W.
    cut_bound_lx : float
        Largest illuminance the cut can neglect at a point with every luminaire at p_max, lx.
    desk_points : list of ndarray
        Point indices of each desk (its task area), into ``xy``.
    desk_e : ndarray (P, M)
        Dense (uncut) illuminance per watt at the stacked desk points, lx/W (compliance).
    desk_of_point : ndarray (P,)
        Desk index of each stacked desk point.
    """

    scenario: Scenario
    led_xy: np.ndarray
    xs: np.ndarray
    ys: np.ndarray
    xy: np.ndarray
    e_sparse: sparse.csr_matrix
    cut_bound_lx: float
    desk_rects: np.ndarray
    desk_points: list
    desk_e: np.ndarray
    desk_of_point: np.ndarray
    p_min_w: float
    p_max_w: float

    @property
    def n_leds(self) -> int:
        return len(self.led_xy)

    @property
    def spacing_m(self) -> tuple[float, float]:
        return float(self.xs[1] - self.xs[0]) if len(self.xs) > 1 else 0.0, \
            float(self.ys[1] - self.ys[0]) if len(self.ys) > 1 else 0.0

    def desk_min_lx(self, powers_w: np.ndarray) -> np.ndarray:
        """Least (uncut) illuminance over each desk's task area, lx, shape (desks,)."""
        e = self.desk_e @ np.asarray(powers_w, dtype=float)
        out = np.full(len(self.desk_points), np.inf)
        np.minimum.at(out, self.desk_of_point, e)
        return out

    def desk_min_lx_many(self, powers_w: np.ndarray) -> np.ndarray:
        """:meth:`desk_min_lx` for a stack of power vectors (S, M) -> (S, desks)."""
        e = np.asarray(powers_w, dtype=float) @ self.desk_e.T  # (S, P)
        bounds = np.r_[0, np.cumsum([len(p) for p in self.desk_points])]
        return np.minimum.reduceat(e, bounds[:-1], axis=1)

    def check_desks_reachable(self, task_lx: float) -> None:
        """Must-hold 7: raise :class:`InfeasibleError` naming every desk below ``task_lx`` at full power."""
        low = self.desk_min_lx(np.full(self.n_leds, self.p_max_w))
        bad = np.flatnonzero(low < task_lx * (1 - 1e-9))
        if bad.size:
            names = ", ".join(f"desk {k} ({low[k]:.1f} lx)" for k in bad[:20])
            more = f" and {bad.size - 20} more" if bad.size > 20 else ""
            raise InfeasibleError(
                f"office: {bad.size} desk(s) stay below the task level {task_lx:g} lx with every luminaire at "
                f"p_max_w = {self.p_max_w:g} W: {names}{more}",
                {"desks_below_task": bad.tolist(), "desk_min_lx_at_p_max": low[bad].tolist(), "task_lx": task_lx})


def _sparse_illuminance(led_xyz: np.ndarray, pts_xyz: np.ndarray, m: float, i0: float, cut_rel: float,
                        p_max: float) -> tuple[sparse.csr_matrix, float]:
    """Blockwise (4,096 points) Eq. 3 with the relative cut; returns (CSR (L, M), bound lx)."""
    rows, cols, vals = [], [], []
    bound = 0.0
    for a in range(0, len(pts_xyz), _BLOCK):
        e = illuminance_per_watt(led_xyz, pts_xyz[a:a + _BLOCK], m, i0)  # (B, M)
        keep = e >= cut_rel * e.max(axis=1, keepdims=True)
        dropped = np.where(keep, 0.0, e).sum(axis=1)
        if dropped.size:
            bound = max(bound, float(dropped.max()) * p_max)
        r, c = np.nonzero(keep)
        rows.append(r + a)
        cols.append(c)
        vals.append(e[r, c])
    L, M = len(pts_xyz), len(led_xyz)
    mat = sparse.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(L, M))
    return mat, bound


def floor_from_scenario(sc: Scenario, check: bool = True) -> Floor:
    """Build the :class:`Floor` of a scenario with an ``[office]`` section.

    The calculation grid is ``receiver.grid_spacing_m`` (EN 12464-1's grid rule gives 0.2 m for
    a 1 m task area; ``examples/office.toml`` uses 0.2 m). Raises :class:`InputError` without an
    ``[office]`` section, :class:`InfeasibleError` if a desk is below the task level at full
    power (``check``).
    """
    if sc.office is None:
        raise InputError("office", None, "this command needs a scenario with an [office] section "
                                         "(see examples/office.toml)")
    o, room = sc.office, sc.room
    led_xy = sc.led_xy()
    z_c = room.height_m
    led_xyz = np.column_stack([led_xy, np.full(len(led_xy), z_c)])
    xs, ys = cell_centres(room.length_m, room.width_m, sc.receiver.grid_spacing_m)
    X, Y = np.meshgrid(xs, ys)
    xy = np.column_stack([X.ravel(), Y.ravel()])
    z = room.receiver_z_m
    pts = np.column_stack([xy, np.full(len(xy), z)])
    m, i0 = sc.leds.m, sc.leds.intensity_per_watt_cd
    e_sp, bound = _sparse_illuminance(led_xyz, pts, m, i0, o.cut_rel, sc.leds.p_max_w)
    rects = np.asarray(o.desks_m, dtype=float).reshape(-1, 4)
    desk_points = []
    for k, r in enumerate(rects):
        idx = np.flatnonzero(points_in_rect(xy, r))
        if idx.size == 0:  # a desk smaller than a grid cell: its nearest point
            c = np.array([(r[0] + r[2]) / 2, (r[1] + r[3]) / 2])
            idx = np.array([int(np.argmin(((xy - c) ** 2).sum(1)))])
        desk_points.append(idx)
    allp = np.concatenate(desk_points) if desk_points else np.zeros(0, dtype=int)
    desk_of_point = np.concatenate([np.full(len(p), k) for k, p in enumerate(desk_points)]) if desk_points \
        else np.zeros(0, dtype=int)
    desk_e = illuminance_per_watt(led_xyz, pts[allp], m, i0) if allp.size else np.zeros((0, len(led_xy)))
    fl = Floor(sc, led_xy, xs, ys, xy, e_sp, bound, rects, desk_points, desk_e, desk_of_point,
               float(sc.leds.p_min_w), float(sc.leds.p_max_w))
    if check and rects.size:
        fl.check_desks_reachable(o.task_lx)
    return fl
