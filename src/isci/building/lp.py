"""Minimum-power lighting on a floor as one sparse LP, with constraint generation and warm starts.

    minimise    sum_i p_i                     (total optical power, W)
    subject to  (E_cut p)_l >= req_l          for every point l with a requirement req_l > 0, lx
                p_min <= p_i <= p_max

``E_cut`` is the sparse illuminance matrix of :class:`isci.building.floor.Floor` (conservative
cut). The requirement map ``req`` (L,) comes from the occupants' personal zones
(:func:`personal_requirement`). Only a working set of rows is in the LP: each round evaluates
every required row at the candidate (one sparse mat-vec, nnz flops), adds the most violated row
of every luminaire cluster (rows grouped by their dominant luminaire) and re-solves, until no
row is violated by more than ``tol`` (relative). The restricted LP is a relaxation, so a
candidate that satisfies every row is optimal for the full problem.

Warm start between steps: the HiGHS model stays alive; rows are kept (their lower bound is reset
to the new ``req`` of their point, 0 when no longer required) so the dual simplex restarts from
the last basis. The model is rebuilt when it holds more than ``max_rows`` rows.

Keeping the last solution without a solve (``keep=True``, the default). If the new requirement
is nowhere below the last solved one (``req >= req_last`` pointwise) and the last solution p*
already meets it (every required row to ``tol``), p* is optimal for the new problem, and it is
returned without calling HiGHS. Proof: the new feasible set F' is a subset of the last one F
(each row's lower bound only grew) and contains p*. For ``move_cost = 0``, p* minimises sum p
over F, hence over F'. For ``move_cost = c > 0`` the last problem was
min_F sum p + c |p - q|_1 with the previous solution q, and the new one is min_F' sum p + c |p - p*|_1;
for any p in F', sum p + c|p - p*| + c|p* - q| >= sum p + c|p - q| >= sum p* + c|p* - q| (triangle
inequality, then optimality of p*), so sum p + c|p - p*| >= sum p*, the new objective at p*.
On the office day (examples/office.toml) 3,875 of the 5,170 re-solves (75 %) are answered this
way, most of them because the requirement map is identical to the last one (a person walking
through other people's background bands changes nothing); ``kept`` counts them. Where HiGHS would have chosen another optimal vertex (ties),
the kept solution is the other of two equally good answers.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy import sparse

from ..errors import SolverError
from ..optimize.solvers import _new_highs

__all__ = ["FloorLP", "LPResult", "personal_requirement"]


def highspy_error():
    """``highspy.HighsStatus.kError`` (highspy is imported by :func:`_new_highs` already)."""
    import highspy

    return highspy.HighsStatus.kError


def personal_requirement(xs: np.ndarray, ys: np.ndarray, occ_xy: np.ndarray, radii_m, levels_lx) -> np.ndarray:
    """Required illuminance at every grid point from the occupants' personal zones, lx, (L,).

    A point at horizontal distance d from occupant j needs ``levels_lx[k]`` for the first k with
    ``d <= radii_m[k]`` (task disc, surround band, background band; EN 12464-1); the requirement
    of a point is the largest over the occupants. Since the levels do not increase outwards,
    that largest level is the level of the *nearest* occupant, so the map is computed as the
    least squared distance to any occupant (one window of the grid per occupant,
    (2R/dx)^2 points each, about 2,000 at R = 4.4 m, dx = 0.2 m) followed by one pass of the
    levels over the grid. The result is identical, value for value, to taking the largest
    level over the occupants one by one.

    Parameters
    ----------
    xs, ys : ndarray
        Grid coordinates (cell centres, row-major points ``(iy, ix)``), m.
    occ_xy : ndarray (n, 2)
        Positions of the occupants on the floor, m (no NaN).
    radii_m : sequence of float, increasing
    levels_lx : sequence of float, same length, not increasing (``ValueError`` otherwise)
    """
    nx, ny = len(xs), len(ys)
    levels = [float(v) for v in levels_lx]
    radii = [float(r) for r in radii_m]
    if len(levels) != len(radii) or any(b > a for a, b in zip(levels, levels[1:])) \
            or any(b < a for a, b in zip(radii, radii[1:])):
        raise ValueError("personal_requirement: radii must increase and levels must not increase outwards")
    occ = np.asarray(occ_xy, dtype=float).reshape(-1, 2)
    req = np.zeros(ny * nx)
    if occ.shape[0] == 0:
        return req
    R = radii[-1]
    i0s, i1s = np.searchsorted(xs, occ[:, 0] - R), np.searchsorted(xs, occ[:, 0] + R, side="right")
    j0s, j1s = np.searchsorted(ys, occ[:, 1] - R), np.searchsorted(ys, occ[:, 1] + R, side="right")
    d2 = np.full((ny, nx), np.inf)  # least squared distance to an occupant, m^2 (inf: none within R)
    for (x, y), i0, i1, j0, j1 in zip(occ, i0s, i1s, j0s, j1s):
        if i1 <= i0 or j1 <= j0:
            continue
        win = d2[j0:j1, i0:i1]
        np.minimum(win, (xs[i0:i1][None, :] - x) ** 2 + (ys[j0:j1][:, None] - y) ** 2, out=win)
    d2 = d2.ravel()
    for r, v in zip(reversed(radii), reversed(levels)):  # innermost radius last: it wins
        req[d2 <= r * r] = v
    return req


class _NoVerdict(Exception):
    pass


#: Whether HiGHS may run this process's floor LPs on one thread. One thread gives the same
#: iterates (bitwise, measured on the office day) about 15 % faster than the default pool of
#: 2 threads (no parallel work in a small dual simplex, only synchronisation). HiGHS refuses a
#: thread count different from its global scheduler's once that is started (status "Not Set"),
#: so after the first refusal the default is used.
_ONE_THREAD = [True]


@dataclass
class LPResult:
    powers_w: np.ndarray
    status: str
    rounds: int
    rows: int
    solve_s: float
    max_violation: float


class FloorLP:
    """The sparse minimum-power LP of one floor, kept warm between solves.

    Parameters
    ----------
    e_cut : scipy.sparse.csr_matrix (L, M)
        Illuminance per watt after the cut, lx/W.
    p_min, p_max : float
        Power bounds per luminaire, W.
    tol : float
        Relative violation accepted at the end (default 1e-6).
    max_rows : int
        Rebuild the HiGHS model when it holds more rows than this.
    move_cost : float
        Cost per watt of change from the previous solution, W/W (0: plain minimum power).
        With it the LP minimises ``sum p + move_cost * sum |p - p_prev|`` through M extra
        variables ``u >= |p - p_prev|`` (2 M rows), which stops the optimum hopping between
        equivalent vertices when an occupant moves a little.
    keep : bool
        Return the last solution without a solve when it is provably still optimal (module
        docstring); ``False`` calls HiGHS on every warm solve (the reference behaviour).
    """

    def __init__(self, e_cut: sparse.csr_matrix, p_min: float, p_max: float, tol: float = 1e-6,
                 max_rows: int = 4000, move_cost: float = 0.0, keep: bool = True):
        self.E = sparse.csr_matrix(e_cut)
        self.L, self.M = self.E.shape
        self.p_min, self.p_max = float(p_min), float(p_max)
        self.tol = float(tol)
        self.max_rows = int(max_rows)
        self.move_cost = float(move_cost)
        self._prev = np.full(self.M, self.p_min)
        # dominant luminaire of each row (its "cluster")
        self.cluster = np.asarray(self.E.argmax(axis=1)).ravel()
        self._h = None
        self.retries = 0
        self.keep = bool(keep)
        self.kept = 0  # warm solves answered by the last solution (no HiGHS call)
        self.runs = 0  # HiGHS runs
        self._last_req: np.ndarray | None = None  # requirement of the last solution, lx (L,)
        self._last_y: np.ndarray | None = None  # E_cut @ p of the last solution, lx (L,)
        self._row_points = np.zeros(0, dtype=np.int64)
        self._in_model = np.full(self.L, -1, dtype=np.int64)

    # --------------------------------------------------------------- HiGHS model
    def _fresh(self) -> None:
        h = _new_highs()
        self._one_thread = _ONE_THREAD[0]
        if self._one_thread:
            h.setOptionValue("threads", 1)
        h.setOptionValue("primal_feasibility_tolerance", 1e-9)
        h.setOptionValue("dual_feasibility_tolerance", 1e-9)
        M = self.M
        h.addVars(M, np.full(M, self.p_min), np.full(M, self.p_max))
        h.changeColsCost(M, np.arange(M, dtype=np.int32), np.ones(M))
        self._off = 0
        if self.move_cost > 0:
            h.addVars(M, np.zeros(M), np.full(M, self.p_max - self.p_min))
            h.changeColsCost(M, np.arange(M, 2 * M, dtype=np.int32), np.full(M, self.move_cost))
            i = np.arange(M, dtype=np.int32)
            idx = np.column_stack([i, i + M]).ravel().astype(np.int32)
            start = (2 * np.arange(M)).astype(np.int32)
            inf = h.inf
            # p - u <= prev  and  p + u >= prev
            h.addRows(M, np.full(M, -inf), self._prev.copy(), 2 * M, start, idx, np.tile([1.0, -1.0], M))
            h.addRows(M, self._prev.copy(), np.full(M, inf), 2 * M, start, idx, np.tile([1.0, 1.0], M))
            self._off = 2 * M
        self._h = h
        self._row_points = np.zeros(0, dtype=np.int64)
        self._row_scale = np.zeros(0)
        self._in_model[:] = -1

    def _add(self, pts: np.ndarray, req: np.ndarray) -> None:
        sub = self.E[pts]
        # rows normalised by their bound so that the solver sees O(1) numbers
        scale = 1.0 / np.maximum(req[pts], 1e-300)
        sub = sparse.diags(scale) @ sub
        sub = sparse.csr_matrix(sub)
        k = len(pts)
        inf = self._h.inf
        self._h.addRows(k, np.ones(k), np.full(k, inf), int(sub.nnz), sub.indptr[:-1].astype(np.int32),
                        sub.indices.astype(np.int32), sub.data.astype(float))
        self._in_model[pts] = self._off + np.arange(len(self._row_points), len(self._row_points) + k)
        self._row_points = np.concatenate([self._row_points, pts])
        self._row_scale = np.concatenate([self._row_scale, scale])

    def _reset_bounds(self, req: np.ndarray) -> None:
        """Lower bound of every kept row: its new requirement (0 if none), in the row's scale."""
        k = len(self._row_points)
        if k == 0:
            return
        lo = req[self._row_points] * self._row_scale
        self._h.changeRowsBounds(k, self._off + np.arange(k, dtype=np.int32), lo, np.full(k, self._h.inf))

    # --------------------------------------------------------------- solve
    def solve(self, req: np.ndarray, warm: bool = True) -> LPResult:
        """Minimum total power meeting ``req`` (L,) lx; warm-started from the previous solve.

        If HiGHS ends a warm solve without a verdict (status "Unknown", seen rarely after many
        bound changes), the model is rebuilt and solved cold once; ``retries`` counts these.
        """
        req = np.asarray(req, dtype=float)
        if warm and self.keep and self._last_req is not None:
            kept = self._keep_last(req)
            if kept is not None:
                return kept
        self._last_req = self._last_y = None
        try:
            res = self._solve(req, warm)
        except _NoVerdict:
            if not warm:
                raise SolverError("HiGHS: no verdict on the floor LP, cold start") from None
            self.retries += 1
            res = self._solve(req, False)
        if res.status == "optimal":
            self._last_req = req.copy()
        return res

    def _keep_last(self, req: np.ndarray) -> LPResult | None:
        """The last solution if it is provably optimal for ``req`` (module docstring), else None.

        Work: three vectorised passes over the L points (no sparse product: ``E_cut @ p`` of the
        last solution is stored).
        """
        t0 = time.perf_counter()
        if not np.all(req >= self._last_req):
            return None
        need = req > 0
        r = req[need]
        rel = (r - self._last_y[need]) / r
        worst = float(rel.max()) if rel.size else 0.0
        if worst > self.tol:
            return None
        self.kept += 1
        return LPResult(self._prev.copy(), "optimal", 0, len(self._row_points), time.perf_counter() - t0,
                        max(worst, 0.0))

    def _solve(self, req: np.ndarray, warm: bool) -> LPResult:
        t0 = time.perf_counter()
        need = np.flatnonzero(req > 0)
        if need.size == 0:
            self._prev = np.full(self.M, self.p_min)
            self._last_y = self.E @ self._prev
            return LPResult(np.full(self.M, self.p_min), "optimal", 0, 0, time.perf_counter() - t0, 0.0)
        if self._h is None or not warm or len(self._row_points) > self.max_rows:
            self._fresh()
        else:
            self._reset_bounds(req)
        if self.move_cost > 0:
            M, inf = self.M, self._h.inf
            i = np.arange(M, dtype=np.int32)
            self._h.changeRowsBounds(M, i, np.full(M, -inf), self._prev.copy())
            self._h.changeRowsBounds(M, i + M, self._prev.copy(), np.full(M, inf))
        r_need = req[need]
        p = None
        rounds = 0
        worst = np.inf
        while True:
            rounds += 1
            if p is None and len(self._row_points) == 0:
                p = self._prev.copy() if self.move_cost > 0 else np.full(self.M, self.p_min)
            else:
                if self._h.run() == highspy_error() and self._one_thread \
                        and self._h.modelStatusToString(self._h.getModelStatus()) == "Not Set":
                    _ONE_THREAD[0] = False  # the scheduler runs more threads: use them
                    self._one_thread = False
                    self._h.setOptionValue("threads", 0)
                    self._h.run()
                self.runs += 1
                st = self._h.getModelStatus()
                name = self._h.modelStatusToString(st)
                if name != "Optimal":
                    if "nfeasible" in name:
                        return LPResult(np.full(self.M, self.p_max), "infeasible", rounds, len(self._row_points),
                                        time.perf_counter() - t0, float("nan"))
                    raise _NoVerdict(f"HiGHS: {name} on the floor LP ({len(self._row_points)} rows)")
                p = np.clip(np.asarray(self._h.getSolution().col_value, dtype=float)[: self.M], self.p_min, self.p_max)
            y = self.E @ p  # all L rows: one CSR product, cheaper than extracting the required rows
            rel = (r_need - y[need]) / r_need
            viol = rel > self.tol
            worst = float(rel.max())
            if not viol.any():
                break
            cand = need[viol]
            cand = cand[self._in_model[cand] < 0]
            if cand.size == 0:  # violated rows already in the model: solver tolerance
                break
            score = rel[viol][self._in_model[need[viol]] < 0]
            order = cand[np.argsort(-score, kind="stable")]
            _, first = np.unique(self.cluster[order], return_index=True)
            self._add(np.sort(order[np.sort(first)]), req)
            if rounds > 200:
                raise SolverError("floor LP: constraint generation did not converge in 200 rounds")
        self._prev = p.copy()
        self._last_y = y
        return LPResult(p, "optimal", rounds, len(self._row_points), time.perf_counter() - t0, max(worst, 0.0))
