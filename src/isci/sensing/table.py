"""The fingerprint table: per-LED change tensor D (Eqs. 4-8) of a :class:`isci.system.System`.

For a person standing at floor position x, the received power at sensing PD j changes by

    DeltaP_j(x; p) = | sum_i p_i D[x, i, j] |                                (Eq. 8)
    D[x, i, j]     = sum_{u in U(x)} h_iuj  -  sum_{k not in K(x)} h_ikj        (Eqs. 5-7)

i.e. the body-patch gain (Eq. 5 summed over the patches) minus the floor gain (Eq. 4) of
the floor paths the body removes. D is linear-in-power data, so the table follows whatever
LED powers are in use: ``predicted(p)`` is one (K, M) x (M, N) contraction.

Removed floor paths (``occlusion = "shadow"``): path i -> k -> j is removed when element k
is in the shadow of the body seen from LED i (s_ik) or from PD j (t_jk); the removed gain
is ``sum_k c a_ik b_kj (s_ik + t_jk - s_ik t_jk)``. Each shadow is one interval per floor
row (:func:`isci.sensing.body.shadow_x_intervals`, evaluated on the row's centre line), so
each term is a difference of row-wise prefix sums of the separable weights
``w_ij[k] = c a_ik b_kj``; ``s_ik t_jk`` is the intersection of two intervals per row.
Along x the coverage is fractional: s_ik is the fraction of element k's x-extent inside the
interval (1 for an element whose whole x-extent is shadowed, 0 for one wholly outside), so
D is continuous as the person moves along x and mirror-symmetric even when the body's
edges fall on element centres; along y an element row counts when its centre line is
shadowed. ``occlusion = "footprint"`` removes only the elements under the body (the literal
set K of Eq. 6), with the same coverage rule.

Memory (paper room, 0.05 m elements, K = 10,000, M = N = 8, R = 100 rows of nx = 100):
D is K M N float64 = 5.1 MB; the (prefix sum, weight) pairs are three layouts of
2 M N R (nx + 1) float64 = 3 x 10.3 MB; the body lattice sums hold 100 x 105 x 34 x 8
float64 = 23 MB factor arrays; a removal block of 256 positions holds ragged row lists of
~0.4 M (LED/PD) entries and ~0.3 M entries per LED-PD pair loop (a few MB each). Direct
(off-grid) body sums allocate B x P x (M + N) float64 (B = 64, P = 924: 7.6 MB).
"""

from __future__ import annotations

import math
import os
from collections import OrderedDict

import numpy as np

from .. import progress, resources
from ..physics.lambertian import concentrator_gain
from ..physics.noise import NoiseParams, shot_variance, thermal_variance
from .body import (BodyPatches, footprint_x_intervals, lattice_body_gain, patch_sum_gain,
                   shadow_x_core, shadow_x_intervals, shadow_y_extent)
from .localize import require_no_user_detectable
from .nlos import FloorGrid, floor_factors
from .reflections import BodyReflections

__all__ = ["SensingModel", "SubsetSensingModel"]

_BLOCK = 64
#: build the lattice body sums (and a prefetched change tensor) in a worker thread (issue 13);
#: ``ISCI_TABLE_THREADS=0`` in the environment keeps everything in the calling thread
_TABLE_THREADS = os.environ.get("ISCI_TABLE_THREADS", "1") != "0"
_CT_CACHE_MAX = 100_000  #: change_tensor keeps its last result for up to this many positions (51 MB at M = N = 8)


class _Worker:
    """Run ``jobs`` (callables, more with :meth:`add`) one after the other in a daemon thread;
    :meth:`result` waits for job i and returns its value or raises its exception; :meth:`stop`
    ends the thread. (``threading`` and ``queue`` only: concurrent.futures would import
    logging, ~5 ms of every run.)"""

    def __init__(self, jobs):
        import queue
        import threading

        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._out: list = []
        self._done: list = []
        self._stop = False
        for job in jobs:
            self.add(job)
        self._thread = threading.Thread(target=self._run, name="isci-table", daemon=True)
        self._thread.start()

    def add(self, job) -> int:
        """Queue one more job; returns its index for :meth:`result`."""
        import threading

        self._out.append(None)
        self._done.append(threading.Event())
        self._queue.put((len(self._out) - 1, job))
        return len(self._out) - 1

    def _run(self):
        while True:
            i, job = self._queue.get()
            if job is None:
                return
            if self._stop:
                self._out[i] = (False, RuntimeError("cancelled"))
            else:
                try:
                    self._out[i] = (True, job())
                except BaseException as err:  # handed to the waiting thread
                    self._out[i] = (False, err)
            self._done[i].set()

    def result(self, i: int):
        self._done[i].wait()
        ok, value = self._out[i]
        if not ok:
            raise value
        return value

    def stop(self) -> None:
        """Skip the jobs not started and wait for the running one (nothing is left running)."""
        self._stop = True
        self._queue.put((-1, None))
        self._thread.join()


class SensingModel:
    """NLOS sensing model of one system: floor gains, body model, change tensor D.

    Parameters
    ----------
    system : isci.system.System
        Only ``scenario``, ``led_xyz`` (M, 3) and ``pd_xyz`` (N, 3) are read (ceiling points
        facing down, all higher than the body).
    block : int, optional
        Candidate positions per block while building D (memory above).
    prefetch_xy : array_like (B, 2), optional
        Positions whose change tensor is computed alongside the table (in the table's worker
        thread, see :meth:`_build_table`) and kept as :meth:`change_tensor`'s last result: a
        closed-loop run over a known trajectory (``isci reproduce``) then finds it there.

    Attributes
    ----------
    grid : FloorGrid
        The floor elements (= candidate positions).
    candidates_xy : ndarray (K, 2)
        Candidate positions, m (floor-element centres, row-major, rows of constant y).
    a : ndarray (M, K), b : ndarray (K, N)
        Separable factors of the floor gain, 1/m^2; ``h[i,k,j] = c a[i,k] b[k,j]``.
    c : float
        ``rho_floor (m+1) A_s A_k / (2 pi^2)``, m^4.
    empty_gain : ndarray (M, N)
        ``sum_k h[i, k, j]``: empty-room received power per emitted watt (Eq. 6).
    D : ndarray (K, M, N)
        Signed per-LED change of the received power when the person stands at each
        candidate, W per W.
    """

    def __init__(self, system, block: int = _BLOCK, prefetch_xy=None):
        self._prefetch = None if prefetch_xy is None else np.asarray(prefetch_xy, float).reshape(-1, 2)
        sc = system.scenario
        self.system = system
        self.scenario = sc
        s, u = sc.sensing, sc.user
        self.led_xyz = np.asarray(system.led_xyz, float)
        self.pd_xyz = np.asarray(system.pd_xyz, float)
        self.M, self.N = len(self.led_xyz), len(self.pd_xyz)
        self.m = float(sc.leds.m)
        self.fov_rad = math.radians(s.fov_deg)
        self.g = concentrator_gain(s.refractive_index, self.fov_rad)
        self.features = s.features
        self.occlusion = s.occlusion
        self.block = int(block)
        resources.check_table(sc, self.M, self.N)  # refuse before allocating the table
        self.grid = FloorGrid(sc.room.length_m, sc.room.width_m, s.floor_element_m)
        self.candidates_xy = self.grid.xy
        self.patches = BodyPatches(u.width_m, u.depth_m, u.height_m, u.patch_m)
        self.luminaire = getattr(system, "luminaire", None)  # issue 12: LED photometry (None: Lambertian)
        self.a, self.b = floor_factors(self.led_xyz, self.pd_xyz, self.grid.xy, self.m, self.fov_rad,
                                       s.refractive_index, s.filter_gain, luminaire=self.luminaire)
        self.c = s.floor_reflectivity * (self.m + 1.0) * s.area_m2 * self.grid.area_m2 / (2.0 * math.pi**2)
        self.empty_gain = self.c * (self.a @ self.b)  # (M, N)
        #: issue 12: room reflections (None without them; then nothing below changes)
        self.reflections = BodyReflections(self, system) if getattr(system, "room_light", None) is not None else None
        if self.reflections is not None:
            self.empty_gain = self.empty_gain + self.reflections.empty_extra
        self._prefix()
        self.noise = NoiseParams.sensing_from_scenario(sc)
        self.D = self._build_table()
        self._loc_cache: OrderedDict = OrderedDict()
        self._noise_cache: dict = {}
        self._d_cache: OrderedDict = OrderedDict()
        # refuse a scenario whose no-user mode leaves the sensing PDs dark (issue 9; InputError, exit 2)
        self.no_user_detectability = require_no_user_detectable(self)

    # ------------------------------------------------------------------ sizes
    @property
    def K(self) -> int:
        return self.grid.n

    @property
    def n_features(self) -> int:
        """N for ``features = "aggregate"`` (paper), M N for ``"per-led"``."""
        return self.N if self.features == "aggregate" else self.M * self.N

    # ------------------------------------------------------------------ floor prefix sums
    def _prefix(self) -> None:
        """Row-wise prefix sums C and weights w of ``w_ij[k] = c a_ik b_kj``, three layouts.

        Along a row, the removed weight of the x-interval [xl, xr] is ``F(u_r) - F(u_l)`` with
        ``u = (x - x_0) / s + 1/2`` in element units and ``F(u) = C[floor u] + frac(u) w[floor u]``
        (the prefix sum, linearly interpolated): an element counts with the fraction of its
        x-extent inside the interval. Stored as (C, w) pairs so that one gather fetches both.
        """
        ny, nx = self.grid.shape
        M, N = self.M, self.N
        w = self.c * self.a[:, :, None] * self.b[None, :, :]  # (M, K, N)
        w = w.reshape(M, ny, nx, N)
        cw = np.zeros((M, ny, nx + 1, 2, N))
        np.cumsum(w, axis=2, out=cw[:, :, 1:, 0, :])
        cw[:, :, :nx, 1, :] = w
        self._W_led = np.ascontiguousarray(cw).reshape(-1, 2, N)  # [(i, r, c), C|w, j]
        self._W_pd = np.ascontiguousarray(cw.transpose(4, 1, 2, 3, 0)).reshape(-1, 2, M)  # [(j, r, c), C|w, i]
        self._W_pair = np.ascontiguousarray(cw.transpose(0, 4, 1, 2, 3)).reshape(-1, 2)  # [(i, j, r, c), C|w]

    @staticmethod
    def _F(W, base, u):
        """Interpolated prefix sum at fractional column u (>= 0) of the rows ``base``."""
        i = u.astype(np.intp)
        f = u - i
        X = np.take(W, base + i, axis=0)  # np.take: several times faster than W[idx] here
        if X.ndim == u.ndim + 1:  # pair layout: (..., 2)
            return X[..., 0] + f * X[..., 1]
        return X[..., 0, :] + f[..., None] * X[..., 1, :]

    def _ucols(self, xl, xr):
        """Fractional column coordinates ``u_l <= u_r`` in [0, nx] of x-intervals (empty: equal)."""
        g = self.grid
        with np.errstate(invalid="ignore"):
            ul = np.clip((xl - g.x0) / g.side_m + 0.5, 0.0, g.nx)
            ur = np.clip((xr - g.x0) / g.side_m + 0.5, 0.0, g.nx)
        ul = np.nan_to_num(ul, nan=0.0)
        return ul, np.maximum(np.nan_to_num(ur, nan=0.0), ul)

    def removed_gain(self, xy) -> np.ndarray:
        """Floor gain removed by a body at each position, ``(B, M, N)``, W per W (>= 0)."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        u = self.scenario.user
        g = self.grid
        ny, nx = g.shape
        M = self.M
        B = len(xy)
        if self.occlusion == "footprint":
            xl, xr = footprint_x_intervals(xy, u.width_m, u.depth_m, g.ys)
            ul, ur = self._ucols(xl, xr)  # (B, 1, R)
            ul = np.broadcast_to(ul, (B, M, ny))
            ur = np.broadcast_to(ur, (B, M, ny))
            base = (np.arange(M)[:, None] * ny + np.arange(ny)[None, :]) * (nx + 1)
            Wl = self._W_led
            return (self._F(Wl, base, ur) - self._F(Wl, base, ul)).sum(axis=2)
        return self._removed_shadow(xy)

    def _segments(self, xy, src):
        """Shadow intervals on the rows each shadow can reach (ragged, flattened).

        For every (position b, ceiling point s) the rows from the shadow's y-extent
        (:func:`shadow_y_extent`, widened by one row against rounding) are listed one after
        another (ordered by point, then position, then row); returns ``r0, n, start`` (B, S)
        first row, row count and offset into the flat list, and per-row arrays ``row, ul, ur,
        point`` (E,) (row, fractional column interval, index of the ceiling point).
        """
        u = self.scenario.user
        g = self.grid
        ny = g.ny
        ymin, ymax = shadow_y_extent(xy, src, u.depth_m, u.height_m)
        r0 = np.clip(np.floor((ymin - g.y0) / g.side_m), 0, ny - 1).astype(np.intp)
        r1 = np.clip(np.ceil((ymax - g.y0) / g.side_m), 0, ny - 1).astype(np.intp)
        n = r1 - r0 + 1  # (B, S), >= 1
        B, S = n.shape
        nf = n.T.ravel()  # entries ordered (point s, position b, row): each point's rows contiguous
        start = np.cumsum(nf) - nf
        E = int(nf.sum())
        seg = np.repeat(np.arange(nf.size), nf)
        take = np.take
        row = take(r0.T.ravel(), seg) + (np.arange(E) - take(start, seg))
        ss, bb = np.divmod(seg, B)
        bx, by = take(xy[:, 0], bb), take(xy[:, 1], bb)
        hw, hd = u.width_m / 2, u.depth_m / 2
        xl, xr = shadow_x_core(bx - hw, bx + hw, by - hd, by + hd, take(src[:, 0], ss), take(src[:, 1], ss),
                               take(u.height_m / src[:, 2], ss), take(g.ys, row))
        ul, ur = self._ucols(xl, xr)
        return r0, n, start.reshape(S, B).T, row, ul, ur, ss

    def _removed_shadow(self, xy):
        """Removed floor gain with shadow occlusion, (B, M, N): over the union of the LED-i and
        PD-j shadows, ``sum_k w_ij[k] (s_ik + t_jk - s_ik t_jk)``, via ragged row lists (only
        the rows a shadow reaches).

        Work: E_L + E_P gathers of 2N (2M) values and E_pair gathers of 2 values, E counting
        (position, point, row) triples inside the shadows' y-extents: about 18 % (12 % for
        pairs) of the dense B x S x R count in the paper room.
        """
        g = self.grid
        ny, nx = g.shape
        M, N = self.M, self.N
        B = len(xy)
        r0L, nL, sL, rowL, ulL, urL, iL = self._segments(xy, self.led_xyz)
        r0P, nP, sP, rowP, ulP, urP, jP = self._segments(xy, self.pd_xyz)
        F = self._F
        bl = (iL * ny + rowL) * (nx + 1)
        Wl = self._W_led
        t1 = np.add.reduceat(F(Wl, bl, urL) - F(Wl, bl, ulL), sL.T.ravel(), axis=0)  # (M B, N)
        t1 = t1.reshape(M, B, N).transpose(1, 0, 2)
        bp = (jP * ny + rowP) * (nx + 1)
        Wq = self._W_pd
        t2 = np.add.reduceat(F(Wq, bp, urP) - F(Wq, bp, ulP), sP.T.ravel(), axis=0)  # (N B, M)
        t2 = t2.reshape(N, B, M).transpose(1, 2, 0)  # (B, M, N)
        if B <= 32:
            t3 = self._pairs_flat(B, r0L, nL, sL, ulL, urL, r0P, nP, sP, ulP, urP)
        else:
            t3 = self._pairs_looped(B, r0L, nL, sL, ulL, urL, r0P, nP, sP, ulP, urP)
        return t1 + t2 - t3

    def _pairs_looped(self, B, r0L, nL, sL, ulL, urL, r0P, nP, sP, ulP, urP):
        """Intersection term ``sum_k w_ij s_ik t_jk`` (B, M, N), LED by LED: for LED i one
        ragged list over (position b, PD j, row) on the rows common to both y-extents (the
        LED's prefix sums, 2 N (nx+1) ny values, stay in cache). For large blocks.

        Each (b, i, j) segment holds the same values in the same row order as a pair-by-pair
        loop (and as :meth:`_pairs_flat`), so its sum is the same to the last bit; M loop
        iterations instead of M N (issue 13: 1.5x on the paper table)."""
        g = self.grid
        ny, nx = g.shape
        M, N = self.M, self.N
        F = self._F
        t3 = np.zeros((B, M, N))
        Wp = self._W_pair
        endL, endP = r0L + nL, r0P + nP
        offL, offP = sL - r0L, (sP - r0P).ravel()  # entry index = off + row
        stride = ny * (nx + 1)
        take = np.take
        seg_all = np.arange(B * N)
        for i in range(M):
            a0 = np.maximum(r0L[:, i:i + 1], r0P)  # (B, N)
            n3 = np.maximum(np.minimum(endL[:, i:i + 1], endP) - a0, 0).ravel()  # segments in (b, j) order
            E3 = int(n3.sum())
            if not E3:
                continue
            st3 = np.cumsum(n3) - n3
            seg = np.repeat(seg_all, n3)
            row = take(a0.ravel(), seg) + (np.arange(E3) - take(st3, seg))
            sb, sj = np.divmod(seg, N)
            eL = take(offL[:, i], sb) + row
            eP = take(offP, seg) + row
            ul3 = np.maximum(take(ulL, eL), take(ulP, eP))
            ur3 = np.maximum(np.minimum(take(urL, eL), take(urP, eP)), ul3)
            base = (i * N + sj) * stride + row * (nx + 1)
            vals = F(Wp, base, ur3) - F(Wp, base, ul3)
            nz = n3 > 0
            acc = np.zeros(B * N)
            acc[nz] = np.add.reduceat(vals, st3[nz])
            t3[:, i, :] = acc.reshape(B, N)
        return t3

    def _pairs_flat(self, B, r0L, nL, sL, ulL, urL, r0P, nP, sP, ulP, urP):
        """Same as :meth:`_pairs_looped` in one flat ragged list over (b, i, j, row): fewer
        NumPy calls, for one or a few positions."""
        g = self.grid
        ny, nx = g.shape
        M, N = self.M, self.N
        a0 = np.maximum(r0L[:, :, None], r0P[:, None, :])  # (B, M, N)
        a1 = np.minimum((r0L + nL)[:, :, None], (r0P + nP)[:, None, :])
        n3 = np.maximum(a1 - a0, 0).ravel()
        t3 = np.zeros(B * M * N)
        E3 = int(n3.sum())
        if E3:
            seg = np.repeat(np.arange(n3.size), n3)
            st3 = np.cumsum(n3) - n3
            row = a0.ravel()[seg] + (np.arange(E3) - st3[seg])
            b_, rem = np.divmod(seg, M * N)
            i_, j_ = np.divmod(rem, N)
            eL = sL[b_, i_] + (row - r0L[b_, i_])
            eP = sP[b_, j_] + (row - r0P[b_, j_])
            ul3 = np.maximum(ulL[eL], ulP[eP])
            ur3 = np.maximum(np.minimum(urL[eL], urP[eP]), ul3)
            base = ((i_ * N + j_) * ny + row) * (nx + 1)
            vals = self._F(self._W_pair, base, ur3) - self._F(self._W_pair, base, ul3)
            nz = n3 > 0
            t3[nz] = np.add.reduceat(vals, st3[nz])
        return t3.reshape(B, M, N)

    def _removed_shadow_dense(self, xy):
        """Dense reference of :meth:`_removed_shadow` (every row of every shadow), (B, M, N)."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        u = self.scenario.user
        g = self.grid
        ny, nx = g.shape
        M, N = self.M, self.N
        rows = np.arange(ny)
        S = np.vstack([self.led_xyz, self.pd_xyz])
        xl, xr = shadow_x_intervals(xy, S, u.width_m, u.depth_m, u.height_m, g.ys)
        ul, ur = self._ucols(xl, xr)  # (B, M+N, R)
        ulL, urL, ulP, urP = ul[:, :M], ur[:, :M], ul[:, M:], ur[:, M:]
        F = self._F
        base_l = (np.arange(M)[:, None] * ny + rows[None, :]) * (nx + 1)  # (M, R)
        base_p = (np.arange(N)[:, None] * ny + rows[None, :]) * (nx + 1)  # (N, R)
        t1 = (F(self._W_led, base_l, urL) - F(self._W_led, base_l, ulL)).sum(axis=2)  # (B, M, N)
        t2 = (F(self._W_pd, base_p, urP) - F(self._W_pd, base_p, ulP)).sum(axis=2)  # (B, N, M)
        ul3 = np.maximum(ulL[:, :, None, :], ulP[:, None, :, :])  # (B, M, N, R)
        ur3 = np.maximum(np.minimum(urL[:, :, None, :], urP[:, None, :, :]), ul3)
        base3 = ((np.arange(M)[:, None, None] * N + np.arange(N)[None, :, None]) * ny + rows) * (nx + 1)
        Wp = self._W_pair
        t3 = (F(Wp, base3, ur3) - F(Wp, base3, ul3)).sum(axis=3)
        return t1 + t2.transpose(0, 2, 1) - t3

    def body_gain(self, xy) -> np.ndarray:
        """Gain added by the body's patches at each position, ``(B, M, N)``, W per W (Eq. 5)."""
        s, u = self.scenario.sensing, self.scenario.user
        return patch_sum_gain(xy, self.patches, self.led_xyz, self.pd_xyz, self.m, u.reflectivity,
                              s.area_m2, self.fov_rad, self.g, s.filter_gain, luminaire=self.luminaire)

    def change_tensor(self, xy) -> np.ndarray:
        """Signed per-LED change ``D(x) = body gain - removed floor gain``, (B, M, N), W per W.

        Exact for continuous (off-grid) positions; built in blocks of ``self.block``. The last
        result is kept (keyed by the positions' bytes, up to ``_CT_CACHE_MAX`` positions) and a
        copy returned for the same positions again: the paper-policy and the safeguarded runs of
        ``isci reproduce`` ask for the same trajectory's D.
        """
        xy = np.asarray(xy, float).reshape(-1, 2)
        key = xy.tobytes() if len(xy) <= _CT_CACHE_MAX else None
        hit = getattr(self, "_ct_last", None)
        if key is not None and hit is not None and hit[0] == key:
            return hit[1].copy()
        out = self._change_tensor(xy)
        if key is not None:
            self._ct_last = (key, out.copy())
        return out

    def _change_tensor(self, xy, show: bool | None = None) -> np.ndarray:
        out = np.empty((len(xy), self.M, self.N))
        bar = progress.start(len(xy), "change tensor", "position",
                             show=False if show is False or len(xy) <= 4 * self.block else None)
        step = 4 * self.block  # the removed gain's ragged lists amortise their NumPy calls over more positions
        for k0 in range(0, len(xy), step):  # (every position's D is independent of its block: same values)
            blk = xy[k0:k0 + step]
            out[k0:k0 + len(blk)] = self.body_gain(blk) - self.removed_gain(blk)
            bar.update(len(blk))
        bar.close()
        if self.reflections is not None:
            out += self.reflections.change(xy)
        return out

    def _build_table(self) -> np.ndarray:
        """D at every candidate: lattice sums for the body patches when the element side is a
        multiple of the patch pitch (:func:`lattice_body_gain`), else the direct sum; the
        removed floor gain in blocks of ``4 * block`` candidates.

        With more than one CPU the lattice sums (and then the change tensor at ``prefetch_xy``)
        run in a worker thread while this thread sums the removed floor gain: both are NumPy
        loops over arrays of 10^4-10^5 elements, which run without the GIL (issue 13: on the
        paper table ~60 ms of lattice and ~60 ms of the walk's D beside ~100 ms of removed
        gain). The arithmetic is the same as in sequence: D is bit-identical.
        """
        s, u = self.scenario.sensing, self.scenario.user
        xy = self.candidates_xy

        def lattice():
            return lattice_body_gain(self.grid, self.patches, self.led_xyz, self.pd_xyz, self.m, u.reflectivity,
                                     s.area_m2, self.fov_rad, s.refractive_index, s.filter_gain,
                                     luminaire=self.luminaire)

        pre = self._prefetch if self._prefetch is not None and len(self._prefetch) <= _CT_CACHE_MAX else None
        worker = _Worker([lattice]) if _TABLE_THREADS and (os.cpu_count() or 1) > 1 else None
        # the prefetched change tensor in the worker too, unless room reflections are modelled
        # (their lazily built lattice is shared state; then it is computed here, after the table)
        pre_job = worker.add(lambda: self._change_tensor(pre, False)) if worker is not None and pre is not None \
            and self.reflections is None else None
        try:
            out = np.empty((len(xy), self.M, self.N))
            step = 4 * self.block
            bar = progress.start(len(xy), "fingerprint table", "candidate", show=None if len(xy) > step else False)
            for k0 in range(0, len(xy), step):  # out = removed gain first, body - out once the body is known
                out[k0:k0 + step] = self.removed_gain(xy[k0:k0 + step])
                bar.update(len(out[k0:k0 + step]))
            bar.close()
            body = worker.result(0) if worker is not None else lattice()
            self.table_method = "lattice" if body is not None else "direct"
            if body is not None:
                np.subtract(body, out, out=out)
            else:
                for k0 in range(0, len(xy), step):
                    out[k0:k0 + step] = self.body_gain(xy[k0:k0 + step]) - out[k0:k0 + step]
            if self.reflections is not None:
                out += self.reflections.change(xy)
            if pre is not None:
                ct = worker.result(pre_job) if pre_job is not None else self._change_tensor(pre, False)
                self._ct_last = (pre.tobytes(), ct)
        finally:
            if worker is not None:
                worker.stop()
        return out

    # ------------------------------------------------------------------ tables at a power vector
    def _p(self, powers_w) -> np.ndarray:
        p = np.asarray(powers_w, float).reshape(-1)
        if p.shape != (self.M,):
            raise ValueError(f"power vector must have {self.M} entries, got {p.shape}")
        return p

    def features_of(self, D, powers_w) -> np.ndarray:
        """Noise-free features of change tensors ``D (B, M, N)`` at powers p: (B, F), W.

        aggregate: ``|sum_i p_i D[., i, j]|`` (Eq. 8); per-led: ``|p_i D[., i, j]|`` flattened
        as ``i * N + j``.
        """
        p = self._p(powers_w)
        if self.features == "aggregate":
            return np.abs(np.einsum("i,bij->bj", p, D))
        return np.abs(D * p[None, :, None]).reshape(len(D), -1)

    def predicted(self, powers_w) -> np.ndarray:
        """Predicted change table at powers p, (K, F), W (Eq. 8 at every candidate)."""
        return self.features_of(self.D, powers_w)

    def empty_power(self, powers_w) -> np.ndarray:
        """Empty-room received power at every PD ``P_r^(t0) = sum_i p_i sum_k h_ikj`` (Eq. 6), (N,), W."""
        return self._p(powers_w) @ self.empty_gain

    # ------------------------------------------------------------------ noise
    def feature_noise_params(self) -> NoiseParams:
        """Noise constants of one feature: the sensing PD at ``sensing_bandwidth_hz``; for
        per-LED pilots each pilot gets ``1/M`` of that bandwidth."""
        if self.features == "aggregate":
            return self.noise
        from dataclasses import replace

        return replace(self.noise, bandwidth_hz=self.noise.bandwidth_hz / self.M)

    def sample_sigma(self, received_w) -> np.ndarray:
        """Std of one sample's noise, W-equivalent at the PD: ``sqrt(shot + thermal) / R``.

        ``received_w`` (..., N) is the received optical power; returns (..., F).
        """
        npar = self.feature_noise_params()
        var = shot_variance(received_w, npar) + thermal_variance(npar)
        sig = np.sqrt(var) / npar.responsivity_a_per_w
        if self.features == "per-led":
            sig = np.broadcast_to(sig[..., None, :], sig.shape[:-1] + (self.M, self.N)).reshape(
                sig.shape[:-1] + (self.M * self.N,))
        return sig

    def null_sigma(self, powers_w) -> np.ndarray:
        """Std of the measured change in an empty room, (F,), W.

        ``sigma_0 sqrt(1 + 1/n_ref)``: one sample at the empty-room power minus the reference
        averaged over ``reference_samples`` samples.
        """
        n_ref = self.scenario.sensing.reference_samples
        return self.sample_sigma(self.empty_power(powers_w)) * math.sqrt(1.0 + 1.0 / n_ref)

    # ------------------------------------------------------------------ measurement / localiser
    def change_at(self, xy) -> np.ndarray:
        """D at one position (3,) with a small cache (a standing person is computed once)."""
        key = (float(xy[0]), float(xy[1]))
        D = self._d_cache.get(key)
        if D is None:
            D = self.change_tensor(np.array(key))[0]
            self._d_cache[key] = D
            if len(self._d_cache) > 256:
                self._d_cache.popitem(last=False)
        return D

    def measure(self, xy, powers_w, rng):
        """One simulated measured change (F,), W; see :func:`isci.sensing.measure.measure`."""
        from .measure import measure

        return measure(self, xy, powers_w, rng)

    def measure_batch(self, xy, powers_w, rng):
        """Simulated measured changes for positions ``xy`` (B, 2): (B, F), W."""
        from .measure import measure_batch

        return measure_batch(self, xy, powers_w, rng)

    def localizer(self, powers_w, refine: str | None = None):
        """:class:`~isci.sensing.localize.Localizer` of the table at powers p (cached per vector)."""
        from .localize import Localizer

        p = self._p(powers_w)
        refine = refine or self.scenario.sensing.refine
        key = (p.tobytes(), refine)
        loc = self._loc_cache.get(key)
        if loc is None:
            loc = Localizer(self, p, refine=refine)
            self._loc_cache[key] = loc
            if len(self._loc_cache) > 8:
                self._loc_cache.popitem(last=False)
        return loc


class SubsetSensingModel(SensingModel):
    """A :class:`SensingModel` whose table D is built only over a rectangle of its floor elements.

    The floor paths (Eqs. 4, 6) still run over the whole floor of ``system`` (its room); only
    the candidate positions (the rows of D) are restricted to the floor elements with column
    index in ``[ix0, ix1)`` and row index in ``[iy0, iy1)`` (``cells``). Used for tiled tables
    (:mod:`isci.building.tiles`): the room is a window around a tile, the candidates the tile.
    Work and memory scale with the subset: D is K_sub x M x N float64 (the kernels are those of
    :class:`SensingModel`; the body-patch lattice sums run over the subset's lattice only).

    Parameters
    ----------
    system : as for :class:`SensingModel`.
    cells : (ix0, iy0, ix1, iy1)
        Half-open element index ranges of the candidates, ``0 <= ix0 < ix1 <= grid.nx`` (rows alike).
    """

    def __init__(self, system, cells, block: int = _BLOCK):
        self._cells = tuple(int(v) for v in cells)
        super().__init__(system, block)

    @property
    def K(self) -> int:
        return len(self.candidates_xy)

    def _subgrid(self):
        import copy

        ix0, iy0, ix1, iy1 = self._cells
        g = self.grid
        if not (0 <= ix0 < ix1 <= g.nx and 0 <= iy0 < iy1 <= g.ny):
            raise ValueError(f"cells {self._cells} outside the floor grid ({g.nx} x {g.ny})")
        sub = copy.copy(g)
        sub.nx, sub.ny = ix1 - ix0, iy1 - iy0
        sub.xs, sub.ys = g.xs[ix0:ix1], g.ys[iy0:iy1]
        sub.x0, sub.y0 = float(sub.xs[0]), float(sub.ys[0])
        gx, gy = np.meshgrid(sub.xs, sub.ys)
        sub.xy = np.column_stack([gx.ravel(), gy.ravel()])
        return sub

    def _build_table(self) -> np.ndarray:
        """D over the subset: as :meth:`SensingModel._build_table` with the subset's grid for the
        candidates (lattice body sums over the subset) and the whole floor for the removed paths."""
        s, u = self.scenario.sensing, self.scenario.user
        sub = self._subgrid()
        self.candidate_grid = sub
        self.candidates_xy = xy = sub.xy
        body = lattice_body_gain(sub, self.patches, self.led_xyz, self.pd_xyz, self.m, u.reflectivity,
                                 s.area_m2, self.fov_rad, s.refractive_index, s.filter_gain,
                                 luminaire=self.luminaire)
        self.table_method = "lattice" if body is not None else "direct"
        out = np.empty((len(xy), self.M, self.N))
        step = 4 * self.block
        for k0 in range(0, len(xy), step):
            blk = xy[k0:k0 + step]
            rem = self.removed_gain(blk)
            out[k0:k0 + len(blk)] = (body[k0:k0 + len(blk)] if body is not None else self.body_gain(blk)) - rem
        if self.reflections is not None:
            out += self.reflections.change(xy)
        return out
