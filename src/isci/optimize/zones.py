r"""Lighting problems for several occupants (issue 11): the union of region constraints, personal zones.

Union of region constraints (the paper's rule generalised)
----------------------------------------------------------
The paper (Sec. III) lights the room in uniformity mode when the user is in the receiving
plane I and in enhanced mode when the user is in the activity area W. With several occupants
the constraints each occupant's region calls for are combined:

* nobody in I: ``no_user`` (every LED at P_min);
* someone in I \\ W only: the uniformity QP (Eqs. 18-20: illuminance in [E_min_u, E_max_u]
  over I, minimum variance of the SNR over I);
* someone in W only: the enhanced LP (Eqs. 21-22 over W);
* both: the rows of each occupant's region: illuminance >= E_min_u over the non-activity
  area I \ W with the enhanced ceiling E_max_e as its upper bound, and the enhanced rows over
  W (illuminance in [E_min_e, E_max_e], SNR threshold); the uniformity objective (variance
  of the SNR over I). With the uniformity ceiling E_max_u on I \ W (or rows over all of I)
  the paper room cannot meet both (5.4 % short: the LEDs that light W to 800 lx put more
  than 1500 lx on neighbouring points of I \ W).

Only four combinations exist, so they are solved once per scenario (constraint generation,
verification and fallback of :func:`isci.optimize.modes.solve_problem`).

Personal zones (beyond the paper)
---------------------------------
Around each occupant at ``x_b``: a task disc ``|x - x_b| <= r`` with illuminance in
``[zone_task_lx, zone_max_lx]`` (and ``H p >= P_r,req``, the SNR threshold, when the
occupants use VLC), a surround band ``r < |x - x_b| <= r + band`` with illuminance >=
``zone_surround_lx`` (EN 12464-1: one step below the task level, 500 -> 300 lx), and
every other receiving-plane point of the room >= ``zone_background_lx``; minimise the total
power (an LP). Rows are grid points of the receiving plane (``system.xy``) at desk height.
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np

from .constraint_generation import _per_cluster_extreme, dominant_led
from .modes import ModeResult, solve_no_user, solve_problem, system_problems
from .problems import GridProblem, RowBlock

__all__ = ["union_problem", "union_modes", "personal_zone_problem", "PersonalZones", "COMBOS"]

#: region combinations of the union rule: (someone in I \ W, someone in W)
COMBOS = ((False, False), (True, False), (False, True), (True, True))


def union_problem(system, non_activity: bool, activity: bool) -> GridProblem | None:
    """The union problem of one combination (None for nobody in I)."""
    probs = system_problems(system)
    if non_activity and not activity:
        return probs["uniformity"]
    if activity and not non_activity:
        return probs["enhanced"]
    if not activity and not non_activity:
        return None
    u, e = probs["uniformity"], probs["enhanced"]
    md = system.scenario.modes
    nw = system.masks["receiving"] & ~system.masks["activity"]  # I \ W: the non-activity occupant's region
    ub = RowBlock("illuminance", system.illum_per_w[nw], md.e_min_u, md.e_max_e, system.xy[nw], "lx")
    return GridProblem([ub] + list(e.blocks), u.p_lo.copy(), u.p_hi.copy(), np.zeros(u.M),
                       None if u.Q is None else u.Q.copy(), {"mode": "union"})


def union_modes(system) -> dict[tuple[bool, bool], ModeResult]:
    """Solved power vectors of the four combinations ``(in I \\ W, in W)``."""
    sc = system.scenario
    out = {}
    for combo in COMBOS:
        prob = union_problem(system, *combo)
        if prob is None:
            out[combo] = solve_no_user(system.n_leds, sc.leds.p_min_w)
        else:
            name = {(True, False): "uniformity", (False, True): "enhanced", (True, True): "union"}[combo]
            out[combo] = solve_problem(prob, name, "auto", noise=system.noise, region="the occupied regions")
    return out


def _dist2(xy, X) -> np.ndarray:
    """Squared distance (L,) m^2 of each row point ``xy`` (L, 2) to the nearest of ``X`` (n, 2); inf if n = 0.

    One in-place pass per occupant (4 x 10,000 rows at 0.05 m; no (L, n) temporaries).
    """
    xs, ys = xy[:, 0], xy[:, 1]
    d2 = np.full(len(xs), np.inf)
    t = np.empty_like(d2)
    u = np.empty_like(d2)
    for x, y in np.asarray(X, float).reshape(-1, 2):
        np.subtract(xs, x, out=t)
        np.multiply(t, t, out=t)
        np.subtract(ys, y, out=u)
        np.multiply(u, u, out=u)
        np.add(t, u, out=t)
        np.minimum(d2, t, out=d2)
    return d2


def personal_zone_problem(system, occupants_xy, vlc: bool | None = None) -> GridProblem:
    """Personal-zone LP for occupants at ``occupants_xy`` (n, 2), m (see module docstring)."""
    sc = system.scenario
    o, led = sc.occupants, sc.leds
    vlc = o.zone_vlc if vlc is None else vlc
    xy = system.xy
    X = np.asarray(occupants_xy, float).reshape(-1, 2)
    M = system.n_leds
    d2 = _dist2(xy, X)  # squared distance to the nearest occupant, m^2
    r2, rb2 = o.zone_radius_m**2, (o.zone_radius_m + o.zone_band_m) ** 2
    task = d2 <= r2
    band = (d2 > r2) & (d2 <= rb2)
    rest = ~(task | band)
    E = system.illum_per_w
    blocks = [RowBlock("illuminance", E[task], o.zone_task_lx, o.zone_max_lx, xy[task], "lx"),
              RowBlock("illuminance", E[band], o.zone_surround_lx, None, xy[band], "lx"),
              RowBlock("illuminance", E[rest], o.zone_background_lx, None, xy[rest], "lx")]
    if vlc:
        blocks.append(RowBlock("snr", system.gain[task], system.required_received_power_w, None, xy[task], "W"))
    blocks = [b for b in blocks if b.A.shape[0]]
    return GridProblem(blocks, np.full(M, float(led.p_min_w)), np.full(M, float(led.p_max_w)), np.ones(M), None,
                       {"mode": "personal"})


class _Rows:
    """The rows of one personal-zone configuration that some power vector of the box can violate.

    ``RL`` (sorted global row indices) with their lower bounds ``lo`` (lx) and matrix ``E``
    (lx/W); ``RH`` (sorted, task-disc rows) with ``EH`` for the upper bound ``zone_max_lx``;
    ``clL``/``clH`` their LED clusters. Every other row holds for every ``p`` in the box (see
    :meth:`PersonalZones._rows`).
    """

    __slots__ = ("RL", "lo", "E", "clL", "RH", "EH", "clH")

    def __init__(self, RL, lo, E, clL, RH, EH, clH):
        self.RL, self.lo, self.E, self.clL = RL, lo, E, clL
        self.RH, self.EH, self.clH = RH, EH, clH


class PersonalZones:
    """Personal-zone powers for occupant positions, solved on demand and cached.

    Positions are snapped to ``snap_m`` (default 0.1 m) before solving (the disc radius
    absorbs the snap), so a standing or sitting occupant costs one solve.

    A new configuration is solved by constraint generation *warm-started* from the previous
    solve (``warm=True``): the working set starts with the rows binding at the previous
    optimum that are rows of the new configuration (the previous powers start DAQP); each
    DAQP solve of the working set is checked against every receiving-plane row that some
    power vector of the box can violate (:meth:`_rows`: the illuminance per LED watt is
    non-negative, so a row whose bound the box's corner ``p_min`` already meets with a 1e-6
    margin, or whose upper bound ``p_max`` cannot reach, holds for every admissible ``p``;
    at 0.05 m about a third of the 10,000 rows remain) and the most violated row of each LED
    cluster plus the 16 most violated rows are added, until no row is violated by more than
    ``1e-9`` (relative). Infeasible zones get the cold path's fallback computed the same way
    (:meth:`_warm`).
    The restricted LP is a relaxation of the full one, so a restricted optimum that meets
    every row is the full optimum (the argument of :mod:`isci.optimize.constraint_generation`).
    A restricted problem reported infeasible, a solver error or no convergence in 30
    iterations hands the configuration to :func:`isci.optimize.modes.solve_problem` (cold
    constraint generation, verification, diagnosis and minimum-violation fallback).
    """

    #: relative margin by which the box corner must meet a row's bound for the row to be dropped
    REDUNDANT_MARGIN = 1e-6

    def __init__(self, system, snap_m: float = 0.1, cache: int = 512, warm: bool = True):
        self.system = system
        self.snap = float(snap_m)
        self._cache: OrderedDict = OrderedDict()
        self.size = int(cache)
        self.solves = 0
        self.hits = 0
        self.warm = bool(warm)
        self.warm_solves = 0
        sc = system.scenario
        o, led = sc.occupants, sc.leds
        self._E = np.ascontiguousarray(system.illum_per_w, dtype=float)  # (L, M) lx per W
        self._xy = system.xy
        self._cl = dominant_led(self._E)
        M = system.n_leds
        self._p_lo = np.full(M, float(led.p_min_w))
        self._p_hi = np.full(M, float(led.p_max_w))
        self._r, self._band = float(o.zone_radius_m), float(o.zone_band_m)
        self._lv = (float(o.zone_task_lx), float(o.zone_surround_lx), float(o.zone_background_lx))
        self._hi_lx = float(o.zone_max_lx)
        self._vlc = bool(o.zone_vlc)
        # illuminance of every row at the box corners p_min / p_max (lx); E >= 0 makes them the
        # row's smallest / largest value over the box
        self._nonneg = bool(np.all(self._E >= 0))
        self._vmin = self._E @ self._p_lo
        self._vmax = self._E @ self._p_hi
        self._hi_rel = self._vmax > self._hi_lx * (1.0 - self.REDUNDANT_MARGIN)  # upper bound reachable
        # lower-bound relevance per zone level (task, surround, background): E_l p_min < level (1 + margin)
        self._rel = [self._vmin < np.full(len(self._vmin), lv) * (1.0 + self.REDUNDANT_MARGIN) for lv in self._lv]
        r2, rb2 = self._r**2, (self._r + self._band) ** 2
        # per row the smallest zone code (0 background, 1 surround, 2 task) at which it is relevant
        # (3: never), for the lower bound (nested levels) and for the task upper bound
        self._rc_lo = None
        if self._lv[0] >= self._lv[1] >= self._lv[2]:  # nested: relevant at a level => at every higher one
            self._rc_lo = np.where(self._rel[2], 0, np.where(self._rel[1], 1, np.where(self._rel[0], 2, 3))).astype(np.int8)
        self._rc_hi = np.where(self._hi_rel, 2, 3).astype(np.int8)
        self._lv_code = np.array([self._lv[2], self._lv[1], self._lv[0]])  # lower bound by zone code, lx
        M = self._E.shape[1]
        self._cl_small = self._cl.astype(np.int16 if M < 2**15 else np.int64)  # 20 KB instead of 80 KB
        # the receiving plane as its grid (xy row-major over ys x xs): zones are computed in windows
        xs, ys = np.asarray(system.xs, float), np.asarray(system.ys, float)
        self._grid = None
        if len(xs) * len(ys) == len(self._xy):
            gx, gy = np.meshgrid(xs, ys)
            if np.array_equal(gx.ravel(), self._xy[:, 0]) and np.array_equal(gy.ravel(), self._xy[:, 1]):
                self._grid = (xs, ys)
                rb = self._r + self._band
                hx_m = xs[1] - xs[0] if len(xs) > 1 else np.inf
                hy_m = ys[1] - ys[0] if len(ys) > 1 else np.inf
                self._win = (min(len(xs), int(np.ceil(2 * rb / hx_m)) + 3), min(len(ys), int(np.ceil(2 * rb / hy_m)) + 3))
        self._prev_p: np.ndarray | None = None
        self._prev_lo = np.zeros(0, dtype=int)  # global row indices binding at the previous optimum
        self._prev_hi = np.zeros(0, dtype=int)
        self._prev_infeasible = False
        self._c_lp = np.ones(M)
        self._c_slack = np.append(np.zeros(M), 1.0)
        self._x_lo_slack = np.append(self._p_lo, 0.0)

    def powers(self, occupants_xy) -> ModeResult:
        """Powers of the personal-zone LP for occupants at ``occupants_xy`` (n, 2), m."""
        X = np.asarray(occupants_xy, float).reshape(-1, 2)
        q = np.round(X / self.snap).astype(int)
        key = tuple(sorted(map(tuple, q.tolist())))
        hit = self._cache.get(key)
        if hit is not None:
            self.hits += 1
            self._cache.move_to_end(key)
            return hit
        self.solves += 1
        if not key:
            res = solve_no_user(self.system.n_leds, self.system.scenario.leds.p_min_w)
            res.mode = "personal"
        else:
            Xs = np.asarray(key, float) * self.snap
            res = self._warm(Xs) if (self.warm and not self._vlc) else None
            if res is None:
                prob = personal_zone_problem(self.system, Xs)
                res = solve_problem(prob, "personal", "auto", noise=self.system.noise, region="the personal zones")
                if res.status == "optimal" and self.warm:
                    self._remember(self._rows(Xs), res.powers_w)
        self._cache[key] = res
        if len(self._cache) > self.size:
            self._cache.popitem(last=False)
        return res

    # -------------------------------------------------------------- warm-started constraint generation
    def _bounds(self, X):
        """Row bounds of the zones around X (n, 2) m: lower bound (L,) lx, task-disc mask (L,).

        The zones of :func:`personal_zone_problem` (same squared distances, :func:`_dist2`).
        """
        d2 = _dist2(self._xy, X)
        task = d2 <= self._r**2
        lo = np.full(len(d2), self._lv[2])
        lo[d2 <= (self._r + self._band) ** 2] = self._lv[1]
        lo[task] = self._lv[0]
        return lo, task

    def _rows(self, X) -> _Rows:
        """The rows of the zones around X that some admissible power vector can violate.

        With ``E >= 0`` (illuminance per LED watt), ``E_l p >= E_l p_min`` for every ``p`` of
        the box: a lower-bound row with ``E_l p_min >= lo_l (1 + 1e-6)`` holds for every
        admissible ``p`` (about 95 % of the 100 lx background rows, half of the 300 lx
        surround rows in the paper room), and so does a task row's upper bound with
        ``E_l p_max <= zone_max (1 - 1e-6)``. Dropping such rows leaves the LP, its optimum
        and every row the constraint generation could add unchanged; the margin (far above
        rounding, and above the 1e-7 of the binding-row test) keeps them out of the warm start too.

        The squared distances are those of :func:`_dist2` (the same float operations per
        point), computed only in each occupant's window of the grid (points within the band's
        outer radius plus one cell); every point outside all windows is background.
        """
        m = self.REDUNDANT_MARGIN
        if self._grid is None or not self._nonneg:
            lo, task = self._bounds(X)
            if self._nonneg:
                RL = np.flatnonzero(self._vmin < lo * (1.0 + m))
                RH = np.flatnonzero(task & self._hi_rel)
            else:  # not expected for illuminance: keep every row
                RL = np.arange(len(lo))
                RH = np.flatnonzero(task)
            lo = lo[RL]
        else:
            xs, ys = self._grid
            nx, ny = len(xs), len(ys)
            rb = self._r + self._band
            X = np.asarray(X, float).reshape(-1, 2)
            kx, ky = self._win
            # fixed-size windows (the band's outer radius plus a cell each side), shifted inside the grid
            i0 = np.clip(np.searchsorted(xs, X[:, 0] - rb) - 1, 0, nx - kx)
            j0 = np.clip(np.searchsorted(ys, X[:, 1] - rb) - 1, 0, ny - ky)
            t = np.take(xs, i0[:, None] + np.arange(kx)) - X[:, :1]
            t *= t
            u = np.take(ys, j0[:, None] + np.arange(ky)) - X[:, 1:]
            u *= u
            w = u[:, :, None] + t[:, None, :]  # (n, ky, kx) m^2: the same float operations as _dist2
            # zone code of each point per occupant (2 task disc, 1 surround band, 0 beyond); the code of
            # the nearest occupant is the largest (its d2 is the smallest): int8, 10 KB for the room
            cw = (w <= rb**2).astype(np.int8)
            cw += w <= self._r**2
            code = np.zeros((ny, nx), np.int8)
            for b in range(len(X)):
                view = code[j0[b]:j0[b] + ky, i0[b]:i0[b] + kx]
                np.maximum(view, cw[b], out=view)
            code = code.ravel()
            if self._rc_lo is not None:
                RL = np.flatnonzero(code >= self._rc_lo)
            else:
                RL = np.flatnonzero(np.choose(code, [self._rel[2], self._rel[1], self._rel[0]]))
            RH = np.flatnonzero(code >= self._rc_hi)
            lo = np.take(self._lv_code, np.take(code, RL))
        cl, E = self._cl_small, self._E  # np.take: a row gather several times faster than E[RL]
        return _Rows(RL, lo, np.take(E, RL, axis=0), np.take(cl, RL), RH, np.take(E, RH, axis=0), np.take(cl, RH))

    def _remember(self, rw: _Rows, p, vL=None, vH=None, loosen: float = 0.0):
        """Keep the rows binding at the optimum p (global indices) as the next warm start.

        ``loosen``: the bounds of the LP p solves (a fallback's loosened bounds); a row is
        binding within 1e-7 of its bound, so the rows violated at an infeasible
        configuration's fallback are not carried over (only the binding ones).
        """
        if vL is None:
            vL, vH = rw.E @ p, rw.EH @ p
        self._prev_p = p
        self._prev_lo = rw.RL[vL <= rw.lo * ((1.0 - loosen) * (1 + 1e-7))]
        self._prev_hi = rw.RH[vH >= self._hi_lx * ((1.0 + loosen) * (1 - 1e-7))]

    def _warm(self, X) -> ModeResult | None:
        """Warm-started solve of the zones around X; None hands the configuration to the cold path.

        Feasible: the minimum-power LP by constraint generation. Infeasible (a restricted LP
        says so, which proves the full one infeasible, or the minimum-violation LP has
        s* > 1e-9): the fallback of :func:`isci.optimize.modes.solve_problem` the same way --
        the minimum-violation LP (smallest largest relative violation s* of any row, power
        bounds hard, on HiGHS as the cold path), then the minimum power with every row bound
        loosened by ``s* (1 + 1e-6) + 1e-9`` times its scale. After an infeasible
        configuration the next one starts with the minimum-violation LP (s* <= 1e-9: feasible,
        solved as such). The family-by-family diagnosis of the cold path is not computed here.
        """
        import time

        t0 = time.perf_counter()
        rw = self._rows(X)
        if not self._prev_infeasible:
            got = self._cg(rw, 0.0, False)
            if got is None:
                return None
            if got[0] == "optimal":
                return self._done(rw, got, t0)
        slack = self._cg(rw, 0.0, True)
        if slack is None or slack[0] != "optimal":
            return None
        s_star, it_s, rows_s = slack[5], slack[2], slack[3]
        if s_star <= 1e-9:  # feasible after all (the previous configuration was not)
            got = self._cg(rw, 0.0, False)
            return None if got is None or got[0] != "optimal" else self._done(rw, got, t0)
        # the loosened minimum-power LP starts from the rows of the minimum-violation optimum
        t_loose = s_star * (1.0 + 1e-6) + 1e-9
        got2 = self._cg_run(rw, t_loose, False, "daqp", slack[6], 1e-9, 30)
        if got2 is None or got2[0] != "optimal":
            return None
        p, it, rows, worst = got2[1:5]
        if worst > s_star + 10 * 1e-6 + 2e-6 * s_star:  # the acceptance check of the cold path
            return None
        self.warm_solves += 1
        self._prev_infeasible = True
        self._remember(rw, p, *got2[8], loosen=t_loose)
        diag = {"fallback": {"kind": "minimum-violation", "max_relative_violation": float(s_star),
                             "description": "power bounds held; the largest relative violation of the illuminance "
                                            "bounds minimised, then the total power over the bounds loosened by "
                                            "that amount (warm-started; no family diagnosis)"}}
        return ModeResult("personal", "infeasible", p, float(p.sum()), worst, time.perf_counter() - t0, diag, True,
                          float(p.sum()), "daqp", it_s + it, max(rows_s, rows))

    def _done(self, rw, got, t0) -> ModeResult:
        import time

        p, it, rows, worst = got[1:5]
        self.warm_solves += 1
        self._prev_infeasible = False
        self._remember(rw, p, *got[8])
        return ModeResult("personal", "optimal", p, float(p.sum()), worst, time.perf_counter() - t0, None,
                          False, float(p.sum()), "daqp", it, rows)

    @staticmethod
    def _pick(score, bad, cl, M, top: int = 16):
        """Rows to add: the most violated row of each LED cluster and the ``top`` most violated overall."""
        if bad.size <= top:
            return bad
        a = _per_cluster_extreme(score, bad, cl, max(M, 8))
        b = bad[np.argpartition(-score[bad], top)[:top]]
        return np.union1d(a, b)

    def _cg(self, rw, loosen: float, slack: bool, add_tol: float = 1e-9, max_iter: int = 30):
        """:meth:`_cg_run`; the minimum-violation LP first on DAQP, then polished on HiGHS from its working set."""
        if not slack:
            return self._cg_run(rw, loosen, False, "daqp", None, add_tol, max_iter)
        first = self._cg_run(rw, loosen, True, "daqp", None, add_tol, max_iter)
        if first is not None and first[0] == "optimal" and first[7] <= 1e-10:
            return first  # DAQP's s certified within 1e-10 of the working set's optimum by its multipliers
        start = None if first is None or first[0] != "optimal" else first[6]
        out = self._cg_run(rw, loosen, True, "highs", start, add_tol, max_iter)
        if out is not None and first is not None and first[0] == "optimal":
            out = out[:2] + (first[2] + out[2],) + out[3:]
        return out

    def _cg_run(self, rw: _Rows, loosen: float, slack: bool, backend: str, start, add_tol: float,
                max_iter: int):
        """Constraint generation over the rows ``E p >= lo (1 - loosen)`` and, on the task rows,
        ``E p <= zone_max (1 + loosen)``; with ``slack`` the minimum-violation LP over (p, s).

        Only the rows of ``rw`` (:meth:`_rows`) are checked; indices in the working sets are
        positions in ``rw.RL`` / ``rw.RH``. Starts from ``start = (p, rows_lo, rows_hi)`` or
        the previous optimum's binding rows; returns ``("optimal", p, iterations, rows,
        largest relative violation of the unloosened rows, s, (p, rows_lo, rows_hi), gap,
        (E p on rw.RL, E p on rw.RH))``, ``("infeasible",)``, or None (solver error / no
        convergence). ``backend`` "daqp" (warm primal start) or "highs" (one model, rows added:
        dual simplex warm start). The minimum-violation LP ends on HiGHS (an exact vertex, as
        the cold path): DAQP's proximal LP iterations can stop ~1e-5 above s*, which moves
        the loosened optimum.

        The DAQP rounds call ``daqp.solve`` directly with the arrays
        :func:`isci.optimize.solvers.solve_dense` would pass it (rows normalised to bound 1,
        lower-bound rows before upper-bound rows, infinite bounds as +-1e30, the same
        settings and primal start), so each round costs the solver plus a few small array
        operations (this loop runs 2-5 times per walking step).
        """
        from .solvers import DenseProblem, HighsIncremental

        EL, lo, EH = rw.E, rw.lo, rw.EH
        M = EL.shape[1]
        hx = self._hi_lx
        if start is not None:
            p, w_lo, w_hi = start
        elif self._prev_p is None:
            p = 0.5 * (self._p_lo + self._p_hi)
            w_lo, w_hi = np.zeros(0, dtype=int), np.zeros(0, dtype=int)
        else:  # the previous binding rows that are rows of this configuration, as positions in RL / RH
            p = self._prev_p
            w_lo = _positions(rw.RL, self._prev_lo)
            w_hi = _positions(rw.RH, self._prev_hi)
        p_lo, p_hi = self._p_lo, self._p_hi
        if slack:
            n = M + 1
            c, x_lo = self._c_slack, self._x_lo_slack
            # s <= 2 cap + 1 keeps the box finite; s* <= max(1, largest relative excess over zone_max at p_min)
            cap = max(1.0, (float(np.take(self._vmin, rw.RH).max()) - hx) / hx) if rw.RH.size else 1.0
            x_hi = np.append(p_hi, 2.0 * cap + 1.0)
        else:
            n = M
            c, x_lo, x_hi = self._c_lp, p_lo, p_hi
        nL, nH = len(lo), len(EH)
        r_lo, r_hi = 1.0 - loosen, 1.0 + loosen  # normalised row bounds: lower rows >= r_lo, upper rows <= r_hi

        def rows(il, ih):
            """Working-set rows (lower rows first) normalised to bound 1, with their bounds (+-inf)."""
            kl, kh = il.size, ih.size
            A = np.empty((kl + kh, n))
            np.divide(np.take(EL, il, axis=0), np.take(lo, il)[:, None], out=A[:kl, :M])
            np.divide(np.take(EH, ih, axis=0), hx, out=A[kl:, :M])
            if slack:
                A[:kl, M] = 1.0
                A[kl:, M] = -1.0
            rl = np.empty(kl + kh)
            rl[:kl] = r_lo
            rl[kl:] = -np.inf
            rh = np.empty(kl + kh)
            rh[:kl] = np.inf
            rh[kl:] = r_hi
            return A, rl, rh

        s = 0.0
        gap = np.inf
        x_prev = None
        inc = None
        new_lo, new_hi = w_lo, w_hi
        w_lo, w_hi = np.zeros(0, dtype=int), np.zeros(0, dtype=int)
        in_lo = np.zeros(nL, bool)  # working-set membership
        in_hi = np.zeros(nH, bool)
        in_lo[new_lo] = True
        in_hi[new_hi] = True
        H = np.zeros((n, n))
        last = None  # (A, row_lo, row_hi, x, lam) of the last DAQP solve: its duality gap on return
        for it in range(0, max_iter + 1):
            if it > 0 or new_lo.size or new_hi.size:
                w_lo = np.concatenate((w_lo, new_lo))
                w_hi = np.concatenate((w_hi, new_hi))
                if backend == "highs":
                    if inc is None:
                        inc = HighsIncremental(DenseProblem(c, *rows(w_lo, w_hi), x_lo, x_hi, None))
                    else:
                        inc.add_rows(*rows(new_lo, new_hi))
                    out = inc.solve()
                    if out.status == "infeasible" and not slack:
                        return ("infeasible",)
                    if out.status != "optimal":
                        return None
                    x = out.x
                    last = None
                else:
                    A, rl, rh = rows(w_lo, w_hi)
                    kl = w_lo.size
                    bu = np.empty(n + A.shape[0])  # [box; rows], infinite bounds as +-1e30 (as solvers._solve_daqp)
                    bu[:n] = x_hi
                    bu[n:n + kl] = _BIG
                    bu[n + kl:] = r_hi
                    bl = np.empty(n + A.shape[0])
                    bl[:n] = x_lo
                    bl[n:n + kl] = r_lo
                    bl[n + kl:] = -_BIG
                    x0 = x_prev if x_prev is not None else (np.append(p, 0.0) if slack else p)
                    x, _, flag, info = _daqp().solve(H, c, A, bu, bl, np.zeros(n + A.shape[0], dtype=np.int32),
                                                     primal_tol=1e-9, iter_limit=100000, eps_prox=1e-2,
                                                     primal_start=x0)
                    if flag == -1 and not slack:
                        return ("infeasible",)
                    if flag not in (1, 2):
                        return None
                    last = (A, rl, rh, x, info.get("lam")) if slack else None
                x_prev = x
                p = np.minimum(np.maximum(x[:M], p_lo), p_hi)
                s = float(x[M]) if slack else 0.0
            vL = EL @ p
            vH = EH @ p
            rel_lo = (lo - vL) / lo
            rel_hi = (vH - hx) / hx
            thr = add_tol + (s if slack else loosen)
            bad_lo = np.flatnonzero(rel_lo > thr)
            bad_hi = np.flatnonzero(rel_hi > thr)
            if it > 0 and bad_lo.size == 0 and bad_hi.size == 0:
                worst = max(float(rel_lo.max()) if nL else 0.0, float(rel_hi.max()) if nH else 0.0, 0.0)
                if last is not None:
                    A, rl, rh, x, lam = last
                    gap = _gap(c, A, rl, rh, x_lo, x_hi, x, None if lam is None else np.asarray(lam, dtype=float))
                else:
                    gap = 0.0
                return ("optimal", p, it, int(w_lo.size + w_hi.size), worst, s, (p, w_lo, w_hi), gap, (vL, vH))
            if bad_lo.size:
                new_lo = _pick(rel_lo, bad_lo[~in_lo[bad_lo]], rw.clL, M)
                in_lo[new_lo] = True
            else:
                new_lo = bad_lo
            if bad_hi.size:
                new_hi = _pick(rel_hi, bad_hi[~in_hi[bad_hi]], rw.clH, M)
                in_hi[new_hi] = True
            else:
                new_hi = bad_hi
        return None


_BIG = 1e30  # the finite stand-in for an infinite row bound that solvers._solve_daqp passes DAQP
_DAQP = []


def _daqp():
    """The ``daqp`` module (imported on first use, as :mod:`isci.optimize.solvers` does)."""
    if not _DAQP:
        import daqp

        _DAQP.append(daqp)
    return _DAQP[0]


def _gap(c, A, rlo, rhi, x_lo, x_hi, x, lam) -> float:
    """Upper bound of ``c.x - min c.x`` of the LP ``rlo <= A x <= rhi, x_lo <= x <= x_hi`` at DAQP's x.

    Weak duality with DAQP's multipliers ``lam`` of ``C = [I; A]`` (lam_i <= 0 at a lower
    bound b_i = lo_i, >= 0 at an upper b_i = hi_i): for every feasible x,
    ``c.x >= -sum_i lam_i b_i + min_box (c + C^T lam).x``; the gap is ``c.x`` minus that bound
    (inf without multipliers, or with a multiplier on an infinite bound).
    """
    if lam is None:
        return np.inf
    n = len(c)
    lo = np.concatenate([x_lo, rlo])
    hi = np.concatenate([x_hi, rhi])
    neg, pos = lam < 0, lam > 0
    if np.any(neg & ~np.isfinite(lo)) or np.any(pos & ~np.isfinite(hi)):
        return np.inf
    r = c + lam[:n] + A.T @ lam[n:]
    bound = -float(np.sum(lam[neg] * lo[neg]) + np.sum(lam[pos] * hi[pos]))
    bound += float(np.sum(np.minimum(r * x_lo, r * x_hi)))
    return max(float(c @ x) - bound, 0.0)


def _pick(score, bad, cl, M, top: int = 16):
    """Rows to add, sorted: the most violated row of each LED cluster and the ``top`` most violated overall.

    ``bad`` (sorted row positions), ``cl`` (cluster of every row, ``0..M-1``). The rows
    :meth:`PersonalZones._pick` returns (the union of :func:`_per_cluster_extreme` over all
    clusters -- at most M <= max(M, 8) of them, so none is cut -- and the ``top``
    argpartition), computed with two ``ufunc.at`` reductions instead of a sort.
    """
    if bad.size <= top:
        return bad
    sc = score[bad]
    c = cl[bad]
    best = np.full(M, -np.inf)
    np.maximum.at(best, c, sc)
    hit = np.flatnonzero(sc == best[c])  # positions reaching their cluster's best
    if hit.size == 0:  # every score nan (not expected)
        return PersonalZones._pick(score, bad, cl, M, top)
    first = np.full(M, bad.size)
    np.minimum.at(first, c[hit], hit)  # the first such position of each cluster
    a = first[first < bad.size]
    b = np.argpartition(-sc, top)[:top]
    return bad[np.union1d(a, b)]  # bad is sorted: positions map monotonically to rows


def _positions(sorted_rows: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Positions in ``sorted_rows`` of those ``rows`` it contains (in the order of ``rows``)."""
    if rows.size == 0 or sorted_rows.size == 0:
        return np.zeros(0, dtype=int)
    k = np.minimum(np.searchsorted(sorted_rows, rows), sorted_rows.size - 1)
    return k[sorted_rows[k] == rows]
