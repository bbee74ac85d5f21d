"""Constraint generation: solve on a few grid points, add the violated ones, repeat.

A lighting problem has M variables but one or two rows per grid point (8,000 points for
the paper at 0.05 m, 60,000 for the office benchmark), and almost all rows are slack at the
optimum. :func:`solve_grid` therefore solves the problem restricted to a working set of rows,
evaluates every row of the full grid at the candidate (one matrix-vector product per block,
L x M flops), adds the most violated rows and re-solves, until no row of the full grid is
violated by more than ``add_tol`` (relative to its bound). Because each restricted problem is
a relaxation of the full one,

* its optimal value is a lower bound of the full optimum, and a restricted optimum that is
  feasible for the full grid is optimal for the full grid;
* an infeasible restricted problem proves that the full problem is infeasible.

The working set starts with the rows most binding at mid power and a coarse sample
(:func:`initial_rows`). All row bounds are normalised to +-1 (rows divided by |bound|), so the
solvers see O(1) numbers and violations are relative.

With ``slack=True`` the same loop solves the *minimum-violation* problem

    minimise s  s.t.  A p / |lo| + s >= lo / |lo|,  A p / |hi| - s <= hi / |hi|,  p_lo <= p <= p_hi,

whose optimum ``s*`` is the smallest achievable largest relative violation (the fallback of an
infeasible mode, see :mod:`isci.optimize.modes`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import SolverError
from .problems import GridProblem
from .solvers import DIAGNOSIS_LP_BACKEND, DenseProblem, HighsIncremental, SolverOutput, solve_dense

__all__ = ["Violation", "violations", "max_violation", "initial_rows", "dominant_led", "solve_grid", "solve_full", "GridResult"]


@dataclass
class Violation:
    """Relative violation of every row of one side of one block at a power vector.

    ``rel[l] = (lo - A_l p) / |lo|`` (lower side) or ``(A_l p - hi) / |hi|`` (upper side);
    positive means violated.
    """

    block: int
    side: str
    family: str
    rel: np.ndarray  # (L_b,)
    values: np.ndarray  # (L_b,) A p in the block's unit


def violations(problem: GridProblem, p: np.ndarray) -> list[Violation]:
    """Relative violation of every grid row at ``p`` (one L x M product per block)."""
    out = []
    for bi, b in enumerate(problem.blocks):
        v = b.matvec(p)
        for side in b.sides():
            bound, sc = b.bound(side), b.scale(side)
            rel = (bound - v) / sc if side == "lo" else (v - bound) / sc
            out.append(Violation(bi, side, b.family(side), rel, v))
    return out


def max_violation(problem: GridProblem, p: np.ndarray, power_scale: float | None = None) -> float:
    """Largest relative violation over all grid rows and the power bounds (0 if none)."""
    worst = 0.0
    for v in violations(problem, p):
        if v.rel.size:
            worst = max(worst, float(v.rel.max()))
    sc = power_scale if power_scale is not None else max(float(np.max(np.abs(problem.p_hi))), 1e-300)
    worst = max(worst, float(np.max(problem.p_lo - p)) / sc, float(np.max(p - problem.p_hi)) / sc)
    return max(worst, 0.0)


def dominant_led(A: np.ndarray) -> np.ndarray:
    """Index of the LED contributing most to each row, shape (L,) (the row's "cluster")."""
    return np.argmax(A, axis=1) if A.shape[0] else np.zeros(0, dtype=int)


def _per_cluster_extreme(score: np.ndarray, idx: np.ndarray, cluster: np.ndarray, k: int) -> np.ndarray:
    """Among rows ``idx``: the highest-``score`` row of each cluster, the ``k`` best clusters first."""
    if idx.size == 0:
        return idx
    # Without sorting all rows (issue 13): the best score of each cluster, the first row in
    # ``idx`` order reaching it, then those rows by decreasing score (ties: ``idx`` order) --
    # the same rows, in the same order, as a stable descending sort followed by "first of each cluster".
    sc = score[idx]
    cl = cluster[idx]
    ncl = int(cl.max()) + 1
    best = np.full(ncl, -np.inf)
    np.maximum.at(best, cl, sc)
    hit = np.flatnonzero(sc == best[cl])  # positions reaching their cluster's best (nan-free scores)
    if hit.size == 0:  # every score nan (not expected): the former sort's order
        order = idx[np.argsort(-sc, kind="stable")]
        _, first = np.unique(cluster[order], return_index=True)
        return order[np.sort(first)][:k]
    _, first = np.unique(cl[hit], return_index=True)
    pos = hit[first]  # one position per cluster: the first in idx order
    pos = pos[np.lexsort((pos, -sc[pos]))]
    return idx[pos[:k]]


def initial_rows(problem: GridProblem, per_side: int | None = None) -> dict[tuple[int, str], np.ndarray]:
    """Starting working set per side of every block.

    Per LED cluster (rows grouped by their dominant LED, :func:`dominant_led`) the row most
    binding at mid power ``(p_lo + p_hi) / 2`` (darkest for a lower bound, brightest for an
    upper bound), plus a coarse sample of about ``per_side`` rows (default
    ``problem.meta["per_side"]`` when set -- 16 for the row-index blocks of a large System,
    issue 13: with 400 LEDs the former 800 coarse rows per side tripled every subproblem for a
    few saved iterations -- else ``max(2 M, 16)``).
    """
    M = problem.M
    if per_side is None:
        per_side = problem.meta.get("per_side")
    k = per_side if per_side is not None else max(2 * M, 16)
    p_mid = 0.5 * (problem.p_lo + problem.p_hi)
    rows: dict[tuple[int, str], np.ndarray] = {}
    for bi, b in enumerate(problem.blocks):
        L = b.n
        if L == 0:
            continue
        v = b.matvec(p_mid)
        cl = _clusters(problem, bi)
        coarse = np.arange(0, L, max(L // k, 1))
        allrows = np.arange(L)
        for side in b.sides():
            score = -v if side == "lo" else v
            ext = _per_cluster_extreme(score, allrows, cl, M)
            rows[(bi, side)] = np.unique(np.concatenate([ext, coarse]))
    return rows


def _clusters(problem: GridProblem, bi: int) -> np.ndarray:
    cache = problem.meta.setdefault("_clusters", {})
    if bi not in cache:
        cache[bi] = problem.blocks[bi].dominant()
    return cache[bi]


@dataclass
class GridResult:
    """Outcome of :func:`solve_grid` / :func:`solve_full`.

    ``p`` are the LED powers (W), ``s`` the slack of the minimum-violation problem (0 otherwise),
    ``max_violation`` the largest relative violation over the full grid (before any slack).
    """

    status: str  # "optimal" | "infeasible"
    p: np.ndarray | None
    s: float
    objective: float | None
    iterations: int
    rows: int
    solve_s: float
    backend: str
    max_violation: float | None
    message: str = ""
    working_set: dict = field(default_factory=dict)


def _soft(problem: GridProblem, bi: int, side: str, slack: bool, soft) -> bool:
    return slack and (soft is None or problem.blocks[bi].family(side) in soft)


def _dense(problem: GridProblem, work: dict, slack: bool, s_max: float, soft=None) -> DenseProblem:
    M = problem.M
    n = M + (1 if slack else 0)
    As, los, his = [], [], []
    for (bi, side), idx in work.items():
        if idx.size == 0:
            continue
        b = problem.blocks[bi]
        sc = b.scale(side)
        R = b.take(idx) / sc
        bnd = b.bound(side) / sc
        if slack:
            coef = (1.0 if side == "lo" else -1.0) if _soft(problem, bi, side, slack, soft) else 0.0
            R = np.hstack([R, np.full((idx.size, 1), coef)])
        As.append(R)
        if side == "lo":
            los.append(np.full(idx.size, bnd))
            his.append(np.full(idx.size, np.inf))
        else:
            los.append(np.full(idx.size, -np.inf))
            his.append(np.full(idx.size, bnd))
    A = np.vstack(As) if As else np.zeros((0, n))
    lo = np.concatenate(los) if los else np.zeros(0)
    hi = np.concatenate(his) if his else np.zeros(0)
    x_lo, x_hi = problem.p_lo.astype(float), problem.p_hi.astype(float)
    if slack:
        c = np.zeros(n)
        c[-1] = 1.0
        return DenseProblem(c, A, lo, hi, np.append(x_lo, 0.0), np.append(x_hi, s_max), None)
    P = None
    if problem.Q is not None:
        qs = float(np.max(np.abs(np.diag(problem.Q)))) or 1.0
        P = 2.0 * problem.Q / qs  # objective scaled to O(1); argmin unchanged
        c = problem.c / qs
    else:
        c = problem.c.astype(float)
    return DenseProblem(c, A, lo, hi, x_lo, x_hi, P)


def _slack_cap(problem: GridProblem) -> float:
    """An upper bound of the largest relative violation at any admissible p (finite box for s)."""
    cap = 1.0
    for b in problem.blocks:
        if b.hi is not None and b.n and b.A.shape[1]:
            cap = max(cap, float(np.max(b.matvec(problem.p_hi)) - b.hi) / b.scale("hi"))
        if b.lo is not None and b.n and b.A.shape[1]:
            cap = max(cap, float(b.lo - np.min(b.matvec(problem.p_lo))) / b.scale("lo"))
    return 2.0 * cap + 1.0


def solve_grid(
    problem: GridProblem,
    backend: str = DIAGNOSIS_LP_BACKEND,
    slack: bool = False,
    add_tol: float = 1e-9,
    batch: int | None = None,
    max_iter: int = 100,
    per_side: int | None = None,
    soft: set[str] | frozenset[str] | None = None,
    work: dict | None = None,
) -> GridResult:
    """Solve a :class:`GridProblem` exactly on its full grid by constraint generation.

    Parameters
    ----------
    problem : GridProblem
    backend : str
        Back-end of :func:`isci.optimize.solvers.solve_dense`; ``"highs"`` keeps one HiGHS
        model alive and adds rows to it (warm start).
    slack : bool
        Solve the minimum-violation problem instead (see module docstring).
    soft : set of str, optional
        With ``slack``: the families (``illuminance_lower``, ...) that receive the slack; the
        others stay hard. Default: every family.
    add_tol : float
        A row is added when its relative violation exceeds this.
    batch : int, optional
        Rows added per side and iteration (default ``max(M, 8)``): the most violated row of
        each LED cluster (rows grouped by dominant LED), the most violated clusters first.
    max_iter : int
        Iteration cap; reaching it raises :class:`isci.errors.SolverError`.
    work : dict, optional
        Starting working set ``{(block, side): row indices}`` (e.g. the final working set of a
        related problem over the same blocks; issue 13); default :func:`initial_rows`. Any start
        gives the same optimum: the loop only stops when no row of the full grid is violated.

    Returns
    -------
    GridResult
        ``status == "infeasible"`` when a restricted problem is infeasible (a proof that the
        full problem is). ``max_violation`` is measured on the full grid.
    """
    t0 = time.perf_counter()
    M = problem.M
    batch = batch if batch is not None else max(M, 8)
    if work is None:
        work = initial_rows(problem, per_side)
    else:
        work = {k: np.unique(np.asarray(v, dtype=int)) for k, v in work.items()}
    s_max = _slack_cap(problem) if slack else 0.0
    inc: HighsIncremental | None = None
    x_prev = None
    out: SolverOutput | None = None
    for it in range(1, max_iter + 1):
        if backend == "highs":
            if inc is None:
                inc = HighsIncremental(_dense(problem, work, slack, s_max, soft))
            out = inc.solve()
        else:
            out = solve_dense(_dense(problem, work, slack, s_max, soft), backend, x0=x_prev)
        if out.status == "infeasible":
            return GridResult("infeasible", None, 0.0, None, it, _count(work), time.perf_counter() - t0,
                              backend, None, out.message, work)
        if out.status != "optimal":
            raise SolverError(f"{backend} failed on a {'minimum-violation' if slack else 'mode'} "
                              f"subproblem ({_count(work)} rows): {out.status} {out.message}".strip())
        x = out.x
        p = np.clip(x[:M], problem.p_lo, problem.p_hi)  # remove solver round-off at the box
        s = float(x[M]) if slack else 0.0
        new: dict[tuple[int, str], np.ndarray] = {}
        worst = 0.0
        for v in violations(problem, p):
            worst = max(worst, float(v.rel.max()) if v.rel.size else 0.0)
            rel = v.rel - s if _soft(problem, v.block, v.side, slack, soft) else v.rel
            bad = np.flatnonzero(rel > add_tol)
            if bad.size == 0:
                continue
            have = work.get((v.block, v.side), np.zeros(0, dtype=int))
            bad = np.setdiff1d(bad, have, assume_unique=False)
            if bad.size == 0:
                continue
            # spread the new rows: the most violated row of each LED cluster, worst clusters first
            new[(v.block, v.side)] = _per_cluster_extreme(rel, bad, _clusters(problem, v.block), batch)
        if not new:
            obj = s if slack else problem.objective(p)
            return GridResult("optimal", p, s, obj, it, _count(work), time.perf_counter() - t0, backend,
                              max(worst, 0.0), out.message, work)
        for key, idx in new.items():
            work[key] = np.concatenate([work.get(key, np.zeros(0, dtype=int)), idx])
        if inc is not None:
            inc.add_rows(*_rows_of(problem, new, slack, soft))
        x_prev = x
    raise SolverError(f"constraint generation did not converge in {max_iter} iterations ({backend})")


def _rows_of(problem: GridProblem, new: dict, slack: bool, soft=None):
    sub = _dense(problem, new, slack, 0.0, soft)
    return sub.A, sub.row_lo, sub.row_hi


def _count(work: dict) -> int:
    return int(sum(int(v.size) for v in work.values()))


def solve_full(problem: GridProblem, backend: str = DIAGNOSIS_LP_BACKEND, slack: bool = False) -> GridResult:
    """Straightforward solve with every grid row handed to the solver at once (comparison)."""
    t0 = time.perf_counter()
    work = {(bi, side): np.arange(b.n) for bi, b in enumerate(problem.blocks) for side in b.sides()}
    s_max = _slack_cap(problem) if slack else 0.0
    out = solve_dense(_dense(problem, work, slack, s_max), backend)
    dt = time.perf_counter() - t0
    if out.status == "infeasible":
        return GridResult("infeasible", None, 0.0, None, 1, _count(work), dt, backend, None, out.message)
    if out.status != "optimal":
        raise SolverError(f"{backend} failed on the full problem: {out.status} {out.message}".strip())
    M = problem.M
    p = np.clip(out.x[:M], problem.p_lo, problem.p_hi)
    s = float(out.x[M]) if slack else 0.0
    obj = s if slack else problem.objective(p)
    return GridResult("optimal", p, s, obj, 1, _count(work), dt, backend, max_violation(problem, p), out.message)
