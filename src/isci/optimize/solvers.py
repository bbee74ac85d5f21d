"""Dense LP/QP back-ends behind one small interface.

Every back-end solves the same dense problem (:class:`DenseProblem`)

    minimise    0.5 x^T P x + c^T x
    subject to  row_lo <= A x <= row_hi          (k rows, bounds may be -inf / +inf)
                x_lo   <= x   <= x_hi            (n variables, finite)

and returns a :class:`SolverOutput`. The lighting problems are small in variables (n = M LEDs,
8 in the paper, 150 in the office benchmark) and, after constraint generation
(:mod:`isci.optimize.constraint_generation`), small in rows (tens to a few hundred), so all
matrices here are dense NumPy arrays of at most k x n doubles.

Back-ends (measured in ``benchmarks/bench_optimize.py``; see ``docs/optimisation.md``):

``"highs"``     highspy (HiGHS dual simplex for LPs, HiGHS active-set QP solver for QPs).
``"scipy"``     ``scipy.optimize.linprog(method="highs")``, LP only.
``"daqp"``      DAQP dense dual active-set (QP; LPs through its proximal-point iteration).
``"clarabel"``  Clarabel interior point (LP and QP). Test/benchmark dependency only.
``"osqp"``      OSQP ADMM with solution polishing (LP and QP). Benchmark only.

The default back-ends of :mod:`isci.optimize.modes` are the ones chosen by measurement
(:data:`DEFAULT_LP_BACKEND`, :data:`DEFAULT_QP_BACKEND`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "DenseProblem",
    "SolverOutput",
    "solve_dense",
    "HighsIncremental",
    "BACKENDS",
    "DEFAULT_LP_BACKEND",
    "DEFAULT_QP_BACKEND",
    "AUTO_CHAIN",
    "DIAGNOSIS_LP_BACKEND",
]

BACKENDS = ("highs", "scipy", "daqp", "clarabel", "osqp")
#: Chosen by measurement (benchmarks/bench_optimize.py, docs/optimisation.md): DAQP is the
#: fastest on both modes and both problem sizes; HiGHS is the fallback back-end when DAQP fails
#: (``"auto"`` in :func:`isci.optimize.modes.solve_problem`) and the back-end of the diagnosis
#: and minimum-violation LPs (simplex: exact vertices, warm-started row addition).
DEFAULT_QP_BACKEND = "auto"
DEFAULT_LP_BACKEND = "auto"
AUTO_CHAIN = ("daqp", "highs")
DIAGNOSIS_LP_BACKEND = "highs"

_INF = np.inf


@dataclass
class DenseProblem:
    """A dense LP (``P is None``) or convex QP with two-sided rows and box bounds.

    Attributes
    ----------
    c : ndarray, shape (n,)
        Linear cost.
    A : ndarray, shape (k, n)
        Row matrix (k may be 0).
    row_lo, row_hi : ndarray, shape (k,)
        Row bounds; ``-inf`` / ``+inf`` for one-sided rows.
    x_lo, x_hi : ndarray, shape (n,)
        Finite variable bounds.
    P : ndarray, shape (n, n), optional
        Symmetric positive semi-definite Hessian; ``None`` for an LP.
    """

    c: np.ndarray
    A: np.ndarray
    row_lo: np.ndarray
    row_hi: np.ndarray
    x_lo: np.ndarray
    x_hi: np.ndarray
    P: np.ndarray | None = None

    @property
    def n(self) -> int:
        return int(self.c.shape[0])

    @property
    def k(self) -> int:
        return int(self.A.shape[0])

    def objective(self, x: np.ndarray) -> float:
        val = float(self.c @ x)
        if self.P is not None:
            val += 0.5 * float(x @ self.P @ x)
        return val


@dataclass
class SolverOutput:
    """What a back-end returns.

    ``status`` is ``"optimal"``, ``"infeasible"`` or ``"error"`` (anything else the solver
    said is kept in ``message``). ``x`` is ``None`` unless the status is optimal.
    """

    status: str
    x: np.ndarray | None
    objective: float | None
    backend: str
    solve_s: float
    iterations: int = 0
    message: str = ""
    extra: dict = field(default_factory=dict)


def _finite(v: np.ndarray, big: float) -> np.ndarray:
    return np.clip(v, -big, big)


# --------------------------------------------------------------------------- highspy
_HIGHS_BANNER_SILENCED = False


def _new_highs():
    """A silent ``highspy.Highs``.

    HiGHS writes a two-line banner to the C-level stdout when the first instance of a
    process is built, before any option can be set; that would corrupt JSON written to
    stdout by the CLI. The first construction therefore runs with file descriptor 1
    pointed at ``os.devnull`` (and the C buffer flushed before it is restored).
    """
    global _HIGHS_BANNER_SILENCED
    import highspy

    if _HIGHS_BANNER_SILENCED:
        h = highspy.Highs()
    else:
        import ctypes
        import os
        import sys

        sys.stdout.flush()
        saved = os.dup(1)
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(devnull, 1)
            h = highspy.Highs()
            try:
                ctypes.CDLL(None).fflush(None)
            except (OSError, AttributeError):  # pragma: no cover - non-POSIX libc
                pass
        finally:
            os.dup2(saved, 1)
            os.close(saved)
            os.close(devnull)
        _HIGHS_BANNER_SILENCED = True
    h.setOptionValue("output_flag", False)
    return h


def _highs_model(prob: DenseProblem):
    import highspy

    h = _new_highs()
    h.setOptionValue("primal_feasibility_tolerance", 1e-9)
    h.setOptionValue("dual_feasibility_tolerance", 1e-9)
    inf = h.inf
    n, k = prob.n, prob.k
    lo = np.where(np.isfinite(prob.row_lo), prob.row_lo, -inf)
    hi = np.where(np.isfinite(prob.row_hi), prob.row_hi, inf)
    # row-wise dense matrix: a_format 2 = row-wise
    start = (np.arange(k, dtype=np.int32) * n).astype(np.int32)
    index = np.tile(np.arange(n, dtype=np.int32), k)
    value = np.ascontiguousarray(prob.A, dtype=float).ravel()
    integ = np.zeros(n, dtype=np.int32)  # all continuous
    if prob.P is None:
        st = h.passModel(n, k, k * n, 2, 1, 0.0, prob.c.astype(float), prob.x_lo.astype(float),
                    prob.x_hi.astype(float), lo.astype(float), hi.astype(float), start, index, value, integ)
    else:
        # lower triangle, column-wise (q_format 1 = triangular)
        P = np.asarray(prob.P, dtype=float)
        qs, qi, qv = [], [], []
        for j in range(n):
            qs.append(len(qi))
            rows = np.arange(j, n)
            qi.extend(rows.tolist())
            qv.extend(P[j:, j].tolist())
        st = h.passModel(n, k, k * n, len(qv), 2, 1, 1, 0.0, prob.c.astype(float), prob.x_lo.astype(float),
                    prob.x_hi.astype(float), lo.astype(float), hi.astype(float), start, index, value,
                    np.asarray(qs, dtype=np.int32), np.asarray(qi, dtype=np.int32),
                    np.asarray(qv, dtype=float), integ)
    if st == highspy.HighsStatus.kError:
        from ..errors import SolverError

        raise SolverError(f"HiGHS rejected the model ({n} variables, {k} rows)")
    return h


def _highs_result(h, t0: float, backend: str = "highs") -> SolverOutput:
    import highspy

    st = h.getModelStatus()
    dt = time.perf_counter() - t0
    info = h.getInfo()
    iters = int(getattr(info, "simplex_iteration_count", 0) or 0) + int(getattr(info, "qp_iteration_count", 0) or 0)
    if st == highspy.HighsModelStatus.kOptimal:
        x = np.asarray(h.getSolution().col_value, dtype=float)
        return SolverOutput("optimal", x, float(info.objective_function_value), backend, dt, iters)
    # every variable is boxed, so "unbounded or infeasible" can only mean infeasible
    if st in (highspy.HighsModelStatus.kInfeasible, highspy.HighsModelStatus.kUnboundedOrInfeasible):
        return SolverOutput("infeasible", None, None, backend, dt, iters, h.modelStatusToString(st))
    return SolverOutput("error", None, None, backend, dt, iters, h.modelStatusToString(st))


def _solve_highs(prob: DenseProblem, **_) -> SolverOutput:
    t0 = time.perf_counter()
    h = _highs_model(prob)
    h.run()
    return _highs_result(h, t0)


class HighsIncremental:
    """A model kept alive in HiGHS so that rows can be added and re-solved warm.

    Used by constraint generation: after :meth:`add_rows` the previous optimal LP basis is
    primal-infeasible but dual-feasible, so the dual simplex restarts from it instead of
    from scratch (for a QP, HiGHS restarts its active-set solver from the last point).
    """

    def __init__(self, prob: DenseProblem):
        self.prob = prob
        self._h = _highs_model(prob)

    def add_rows(self, A: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
        h = self._h
        A = np.ascontiguousarray(A, dtype=float)
        k, n = A.shape
        inf = h.inf
        lo = np.where(np.isfinite(lo), lo, -inf).astype(float)
        hi = np.where(np.isfinite(hi), hi, inf).astype(float)
        start = (np.arange(k, dtype=np.int32) * n).astype(np.int32)
        index = np.tile(np.arange(n, dtype=np.int32), k)
        h.addRows(k, lo, hi, k * n, start, index, A.ravel())

    def solve(self) -> SolverOutput:
        t0 = time.perf_counter()
        self._h.run()
        return _highs_result(self._h, t0)


# --------------------------------------------------------------------------- scipy
def _solve_scipy(prob: DenseProblem, **_) -> SolverOutput:
    from scipy.optimize import linprog

    if prob.P is not None:
        raise ValueError("backend 'scipy' (linprog) solves LPs only")
    t0 = time.perf_counter()
    lo_rows = np.isfinite(prob.row_lo)
    hi_rows = np.isfinite(prob.row_hi)
    A_ub = np.vstack([prob.A[hi_rows], -prob.A[lo_rows]])
    b_ub = np.concatenate([prob.row_hi[hi_rows], -prob.row_lo[lo_rows]])
    res = linprog(prob.c, A_ub=A_ub if A_ub.size else None, b_ub=b_ub if A_ub.size else None,
                  bounds=np.column_stack([prob.x_lo, prob.x_hi]), method="highs",
                  options={"primal_feasibility_tolerance": 1e-9, "dual_feasibility_tolerance": 1e-9})
    dt = time.perf_counter() - t0
    if res.status == 0:
        return SolverOutput("optimal", np.asarray(res.x), float(res.fun), "scipy", dt, int(res.nit))
    if res.status == 2:
        return SolverOutput("infeasible", None, None, "scipy", dt, int(res.nit), res.message)
    return SolverOutput("error", None, None, "scipy", dt, int(res.nit), res.message)


# --------------------------------------------------------------------------- daqp
def _solve_daqp(prob: DenseProblem, x0: np.ndarray | None = None, **_) -> SolverOutput:
    import daqp

    t0 = time.perf_counter()
    n = prob.n
    H = np.zeros((n, n)) if prob.P is None else np.ascontiguousarray(prob.P, dtype=float)
    big = 1e30
    bu = np.concatenate([prob.x_hi, _finite(prob.row_hi, big)]).astype(float)
    bl = np.concatenate([prob.x_lo, _finite(prob.row_lo, big)]).astype(float)
    A = np.ascontiguousarray(prob.A, dtype=float).reshape(-1, n)
    sense = np.zeros(n + A.shape[0], dtype=np.int32)
    kw = dict(primal_tol=1e-9, iter_limit=100000)
    if prob.P is None:
        kw["eps_prox"] = 1e-2  # proximal-point iterations for an LP (H = 0)
    if x0 is not None:
        kw["primal_start"] = np.asarray(x0, dtype=float)
    x, fval, flag, info = daqp.solve(H, np.asarray(prob.c, dtype=float), A, bu, bl, sense, **kw)
    dt = time.perf_counter() - t0
    iters = int(info.get("iterations", 0)) if isinstance(info, dict) else 0
    if flag in (1, 2):  # 1 optimal, 2 soft-optimal
        # extra["lam"]: DAQP's multipliers of [box; rows] (< 0 at a lower bound, > 0 at an upper one)
        lam = info.get("lam") if isinstance(info, dict) else None
        return SolverOutput("optimal", np.asarray(x, dtype=float), prob.objective(np.asarray(x)), "daqp", dt, iters,
                            extra={} if lam is None else {"lam": np.asarray(lam, dtype=float)})
    if flag == -1:
        return SolverOutput("infeasible", None, None, "daqp", dt, iters, "primal infeasible")
    return SolverOutput("error", None, None, "daqp", dt, iters, f"exitflag {flag}")


# --------------------------------------------------------------------------- clarabel
def _one_sided(prob: DenseProblem):
    """Rows as ``G x <= h`` including the variable bounds."""
    n = prob.n
    eye = np.eye(n)
    lo_rows = np.isfinite(prob.row_lo)
    hi_rows = np.isfinite(prob.row_hi)
    G = np.vstack([prob.A[hi_rows], -prob.A[lo_rows], eye, -eye])
    h = np.concatenate([prob.row_hi[hi_rows], -prob.row_lo[lo_rows], prob.x_hi, -prob.x_lo])
    return G, h


def _solve_clarabel(prob: DenseProblem, **_) -> SolverOutput:
    import clarabel
    from scipy import sparse

    t0 = time.perf_counter()
    n = prob.n
    G, h = _one_sided(prob)
    P = sparse.csc_matrix((n, n)) if prob.P is None else sparse.triu(sparse.csc_matrix(prob.P)).tocsc()
    s = clarabel.DefaultSettings()
    s.verbose = False
    s.tol_gap_abs = 1e-10
    s.tol_gap_rel = 1e-10
    s.tol_feas = 1e-10
    solver = clarabel.DefaultSolver(P, np.asarray(prob.c, dtype=float), sparse.csc_matrix(G), h,
                                    [clarabel.NonnegativeConeT(G.shape[0])], s)
    sol = solver.solve()
    dt = time.perf_counter() - t0
    st = str(sol.status)
    if st in ("Solved", "AlmostSolved"):
        x = np.asarray(sol.x, dtype=float)
        return SolverOutput("optimal", x, prob.objective(x), "clarabel", dt, int(sol.iterations), st)
    if "Infeasible" in st and "Dual" not in st:
        return SolverOutput("infeasible", None, None, "clarabel", dt, int(sol.iterations), st)
    return SolverOutput("error", None, None, "clarabel", dt, int(sol.iterations), st)


# --------------------------------------------------------------------------- osqp
def _solve_osqp(prob: DenseProblem, **_) -> SolverOutput:
    import osqp
    from scipy import sparse

    t0 = time.perf_counter()
    n = prob.n
    P = sparse.csc_matrix((n, n)) if prob.P is None else sparse.triu(sparse.csc_matrix(prob.P)).tocsc()
    A = sparse.csc_matrix(np.vstack([prob.A.reshape(-1, n), np.eye(n)]))
    lo = np.concatenate([prob.row_lo, prob.x_lo])
    hi = np.concatenate([prob.row_hi, prob.x_hi])
    m = osqp.OSQP()
    m.setup(P, np.asarray(prob.c, dtype=float), A, lo, hi, verbose=False, eps_abs=1e-9, eps_rel=1e-9,
            max_iter=200000, polishing=True, polish_refine_iter=10)
    res = m.solve(raise_error=False)
    dt = time.perf_counter() - t0
    st = str(res.info.status)
    if st.startswith("solved"):
        x = np.asarray(res.x, dtype=float)
        return SolverOutput("optimal", x, prob.objective(x), "osqp", dt, int(res.info.iter), st)
    if "infeasible" in st and "dual" not in st:
        return SolverOutput("infeasible", None, None, "osqp", dt, int(res.info.iter), st)
    return SolverOutput("error", None, None, "osqp", dt, int(res.info.iter), st)


_DISPATCH = {
    "highs": _solve_highs,
    "scipy": _solve_scipy,
    "daqp": _solve_daqp,
    "clarabel": _solve_clarabel,
    "osqp": _solve_osqp,
}


def solve_dense(prob: DenseProblem, backend: str, x0: np.ndarray | None = None) -> SolverOutput:
    """Solve ``prob`` with one back-end.

    Parameters
    ----------
    prob : DenseProblem
    backend : {"highs", "scipy", "daqp", "clarabel", "osqp"}
    x0 : ndarray, optional
        Primal warm start (used by DAQP only).

    Returns
    -------
    SolverOutput
        Never raises for an infeasible or failed solve; the status says what happened.
    """
    try:
        fn = _DISPATCH[backend]
    except KeyError:
        from ..errors import InputError

        raise InputError("backend", backend, f"must be one of {', '.join(BACKENDS)}") from None
    return fn(prob, x0=x0)
