"""Uniformity mode with the reported objective: the variance of the SNR **in dB** over I.

The paper's uniformity QP (Eqs. 14-20, :func:`isci.optimize.modes.solve_uniformity`) minimises the
variance of the *linear* shot-limited SNR ``a_l^T p`` over the receiving plane I. That variance
scales with the square of the overall power, so the QP also lowers every power towards the
illuminance floor; the metric the paper reports (and :mod:`isci.metrics` computes), the variance
of ``10 log10 Lambda_l`` in dB^2, is scale-free under the shot-limited model and can get *worse*
(the Komine room: -11.8 %). This module minimises the reported metric itself,

    minimise   f(p) = var_{l in I} [ 10 log10 Lambda_l(p) ]                    (dB^2)
    subject to E_min_u <= (E p)_l <= E_max_u  for every l in I,   P_min <= P_i <= P_max,

with ``Lambda_l(p) = Lambda(h_l^T p)`` the SNR of the scenario's noise model
(:func:`isci.physics.noise.snr`: shot-limited or full). f is not convex, so it is solved by
**sequential convex programming** (Gauss-Newton steps in a trust region; Boyd, "Sequential convex
programming", EE364b lecture notes, Stanford, and Nocedal & Wright, *Numerical Optimization*,
2nd ed., Springer 2006, Sec. 4.1 (trust-region ratio test) and Sec. 10.3 (Gauss-Newton /
Levenberg-Marquardt)):

1. at the iterate p_k, linearise the dB map ``g(p) = 10 log10 Lambda(H p)``:
   ``g(p_k + d) ~ g_k + J_k d`` with ``J_k = (10 / ln 10) diag(dln Lambda / dP_r) H`` (exact);
2. the variance of the linearised map is the convex quadratic
   ``m(d) = f_k + 2 b^T d + d^T Q_J d``, ``Q_J = variance_matrix(J_k)``, ``b = J_c^T (g_k - mean g_k) / L``
   (``J_c`` the column-centred J), plus ``mu |d|^2`` with ``mu = 1e-9 trace(Q_J) / M`` so the QP is
   strictly convex (Q_J is singular along p_k under the shot-limited model, where the dB map is
   scale-free);
3. minimise ``m`` over the illuminance rows of I (the *same* rows as the QP, by constraint
   generation on the full grid, :func:`isci.optimize.constraint_generation.solve_grid`) and the
   power box intersected with the trust region ``|d|_inf <= Delta``;
4. accept the step only if ``f`` decreases; ratio ``rho = (f_k - f(p_k+d)) / (m(0) - m(d))``:
   ``rho < 0.25`` shrinks Delta to a quarter of the step, ``rho > 0.75`` with the step on the
   trust-region boundary doubles it (at most ``p_max - p_min``);
5. stop when the predicted decrease ``m(0) - m(d)`` is below ``ftol * f_k`` (default 1e-9), when
   Delta falls below ``xtol (p_max - p_min)`` (default 1e-9) or after ``max_iter`` (default 100)
   iterations.

It starts from every *feasible* start given (the QP optimum, and the baseline "every LED at
p_fixed" when that meets the bounds) and keeps the best end point. Because every accepted step
decreases f and each start is feasible, the result is never worse on f than any start: never
worse than the QP, and never worse than the baseline when the baseline is feasible (so the
reported improvement over the baseline is then >= 0). Every iterate meets every illuminance row
of the full grid (constraint generation adds every row violated by more than 1e-9 relative),
and the end point is re-checked on the full grid by the caller.

Sizes: per iteration an M x M ``Q_J`` (``L_I M^2`` flops: 0.34 MFlop for the paper's 5,275 x 8,
1.3 GFlop for the 59,124 x 150 office benchmark, 40 GFlop for the 247,000 x 400 floor of
issue 13), accumulated over row chunks of the Jacobian ``J = diag(w) H`` (8,192 x M doubles at a
time; the (L_I, M) Jacobian is never formed), and one product ``H p`` per trial point.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import SolverError
from ..physics.noise import NoiseParams, Q_E, constant_variance, snr
from .constraint_generation import max_violation, solve_grid
from .problems import _CHUNK, GridProblem, RowBlock
from .solvers import AUTO_CHAIN

__all__ = ["UNIFORMITY_OBJECTIVES", "DEFAULT_UNIFORMITY_OBJECTIVE", "snr_db_and_jacobian", "snr_db_variance",
           "DbRefinement", "minimise_snr_db_variance"]

#: ``modes.uniformity_objective``: the reported metric (default) or the paper's QP objective.
UNIFORMITY_OBJECTIVES = ("snr_db_variance", "linear_snr_variance")
DEFAULT_UNIFORMITY_OBJECTIVE = "snr_db_variance"
_DB = 10.0 / np.log(10.0)  # d(10 log10 x) = (10 / ln 10) d ln x


def snr_db_and_jacobian(H: np.ndarray, p: np.ndarray, noise: NoiseParams) -> tuple[np.ndarray, np.ndarray]:
    """SNR in dB at every row of ``H`` and its exact Jacobian with respect to the LED powers.

    Parameters
    ----------
    H : ndarray, shape (L, M)
        LOS gain (W received per W emitted, Eq. 1) at the points.
    p : ndarray, shape (M,)
        LED optical powers, W.
    noise : NoiseParams
        Receiver noise; ``noise.model`` selects the SNR (paper Eq. 11 or its shot-limited form).

    Returns
    -------
    g : ndarray, shape (L,)
        ``10 log10 Lambda(h_l^T p)``, dB (``-inf`` where the received power is 0).
    J : ndarray, shape (L, M)
        ``dg_l / dp_i = (10 / ln 10) (dln Lambda / dP_r)(P_r,l) H_li``, dB/W, with
        ``dln Lambda / dP_r = 1 / P_r`` (shot-limited, ``Lambda = R P_r / 2qB``) or
        ``2 / P_r - a / (a P_r + c0)`` (full, ``Lambda = R^2 P_r^2 / (a P_r + c0)``, ``a = 2 q R B``,
        ``c0`` = :func:`isci.physics.noise.constant_variance`).
    """
    H = np.asarray(H, dtype=float)
    g, w = _db_weights(H @ np.asarray(p, dtype=float), noise)
    return g, w[:, None] * H


def _db_weights(pr: np.ndarray, noise: NoiseParams) -> tuple[np.ndarray, np.ndarray]:
    """``g = 10 log10 Lambda(P_r)`` (dB) and ``w = (10 / ln 10) dln Lambda / dP_r`` (dB/W) at
    received powers ``pr`` (L,): the Jacobian of :func:`snr_db_and_jacobian` is ``w[:, None] H``."""
    with np.errstate(divide="ignore"):
        g = 10.0 * np.log10(snr(pr, noise))
        if noise.model == "shot-limited":
            dlog = 1.0 / pr
        else:
            a = 2.0 * Q_E * noise.responsivity_a_per_w * noise.bandwidth_hz
            dlog = 2.0 / pr - a / (a * pr + constant_variance(noise, "full"))
    return g, _DB * dlog


def _as_block(H) -> RowBlock:
    """An (L, M) gain matrix, or a :class:`RowBlock` (rows of a System matrix times a factor:
    ``kappa E[I]`` without the (L_I, M) copy, issue 13), as a block."""
    if isinstance(H, RowBlock):
        return H
    H = np.asarray(H, dtype=float)
    return RowBlock("snr", H, None, None, np.zeros((0, 2)), "W")


def _block_rows_transpose_matvec(hb: RowBlock, w: np.ndarray) -> np.ndarray:
    """``(factor A[rows])^T w``, (M,), by one transposed product with the whole matrix (zeros
    outside ``rows``: no gathered copy)."""
    if hb.rows is None:
        return hb.factor * (hb.A.T @ w)
    wf = np.zeros(hb.A.shape[0])
    wf[hb.rows] = w
    return hb.factor * (hb.A.T @ wf)


def _gauss_newton_model(hb: RowBlock, w: np.ndarray, gc: np.ndarray, chunk: int = _CHUNK):
    """``Q_J = variance_matrix(J)`` and ``b = J_c^T gc / L`` of ``J = w[:, None] H`` (H the
    block's rows), accumulated over row chunks: ``chunk x M`` doubles of extra memory instead of
    the (L, M) Jacobian and its centred copy (issue 13; the same sums in another order)."""
    L, M = hb.n, hb.A.shape[1]
    mu = _block_rows_transpose_matvec(hb, w) / L  # column means of J
    QJ = np.zeros((M, M))
    bsum = np.zeros(M)
    buf = np.empty((min(chunk, L), M))  # one chunk buffer, reused (no fresh pages per chunk)
    for a in range(0, L, chunk):
        idx = np.arange(a, min(a + chunk, L))
        D = hb.take(idx, out=buf[:idx.size])
        D *= w[idx, None]
        D -= mu
        QJ += D.T @ D
        bsum += D.T @ gc[idx]
    QJ /= L
    return 0.5 * (QJ + QJ.T), bsum / L


def snr_db_variance(H, p: np.ndarray, noise: NoiseParams) -> float:
    """Population variance over the rows of ``H`` of the SNR in dB at powers ``p``, dB^2
    (``inf`` when some point receives no light). ``H``: an (L, M) gain matrix or a
    :class:`RowBlock` of one."""
    pr = _as_block(H).matvec(np.asarray(p, dtype=float))
    if not np.all(pr > 0):
        return float("inf")
    return float(np.var(10.0 * np.log10(snr(pr, noise))))


@dataclass
class DbRefinement:
    """Outcome of :func:`minimise_snr_db_variance`.

    Attributes
    ----------
    p : ndarray, shape (M,)
        Best powers found, W.
    value_db2 : float
        ``f(p)``, the SNR-dB variance over I, dB^2.
    start : str
        Label of the start the best end point came from.
    iterations : int
        SCP iterations of that start (accepted or rejected steps).
    accepted : int
        Accepted (improving) steps of that start.
    converged : bool
        Stopped on ``ftol``/``xtol`` (not on ``max_iter``).
    starts : dict
        ``{label: {"start_db2", "end_db2", "iterations", "accepted", "converged"}}`` of every
        feasible start; infeasible starts are listed with ``"feasible": False``.
    rows : int
        Largest constraint-generation working set of any subproblem.
    backend : str
        Back-end of the last subproblem.
    """

    p: np.ndarray
    value_db2: float
    start: str
    iterations: int
    accepted: int
    converged: bool
    starts: dict = field(default_factory=dict)
    rows: int = 0
    backend: str = ""


def _solve_sub(sub: GridProblem, backend: str, work: dict | None = None):
    chain = AUTO_CHAIN if backend == "auto" else (backend,)
    err: Exception | None = None
    for b in chain:
        try:
            r = solve_grid(sub, b, work=work)
            if r.status == "optimal":
                return r, b
        except SolverError as e:
            err = e
    if err is not None:
        raise err
    return None, chain[-1]


def _scp(problem: GridProblem, H: RowBlock, noise: NoiseParams, p0: np.ndarray, backend: str, ftol: float,
         xtol: float, max_iter: int) -> dict:
    span = float(np.max(problem.p_hi - problem.p_lo))
    p = np.clip(np.asarray(p0, dtype=float), problem.p_lo, problem.p_hi)
    f0 = snr_db_variance(H, p, noise)
    out = {"p": p, "f": f0, "start_db2": f0, "iterations": 0, "accepted": 0, "converged": False, "rows": 0,
           "backend": ""}
    if not np.isfinite(f0) or span <= 0:  # a dark point of I (f = inf), or fixed powers: nothing to do
        out["converged"] = span <= 0
        return out
    f = f0
    work = None
    delta = 0.1 * span
    M = problem.M
    for it in range(1, max_iter + 1):
        out["iterations"] = it
        g, w = _db_weights(H.matvec(p), noise)  # J = w[:, None] H (snr_db_and_jacobian), never formed
        gc = g - g.mean()
        QJ, b = _gauss_newton_model(H, w, gc)
        mu = 1e-9 * float(np.trace(QJ)) / M
        Q = QJ + mu * np.eye(M)
        c = 2.0 * b - 2.0 * (Q @ p)
        sub = replace(problem, p_lo=np.maximum(problem.p_lo, p - delta), p_hi=np.minimum(problem.p_hi, p + delta),
                      c=c, Q=Q)
        # large problems (issue 13): start from the previous subproblem's rows (the same rows bind
        # near p_k; the optimum of the strictly convex subproblem does not depend on the start)
        r, used = _solve_sub(sub, backend, work if problem.meta.get("large") else None)
        out["backend"] = used
        if r is None:  # cannot happen (p is feasible for the subproblem); be conservative
            delta *= 0.25
            if delta < xtol * span:
                out["converged"] = True
                break
            continue
        out["rows"] = max(out["rows"], r.rows)
        work = r.working_set
        d = r.p - p
        pred = -(2.0 * float(b @ d) + float(d @ QJ @ d))
        if pred <= ftol * f:
            out["converged"] = True
            break
        fn = snr_db_variance(H, r.p, noise)
        rho = (f - fn) / pred
        step = float(np.max(np.abs(d)))
        if fn < f:
            p, f = r.p, fn
            out["accepted"] += 1
        if rho < 0.25:
            delta = 0.25 * step
        elif rho > 0.75 and step >= 0.99 * delta:
            delta = min(2.0 * delta, span)
        if delta < xtol * span:
            out["converged"] = True
            break
    out["p"], out["f"] = p, f
    return out


def minimise_snr_db_variance(problem: GridProblem, H: np.ndarray, noise: NoiseParams, starts: dict,
                             backend: str = "auto", ftol: float = 1e-9, xtol: float = 1e-9, max_iter: int = 100,
                             feas_tol: float = 1e-9) -> DbRefinement:
    """Minimise the variance of the SNR in dB over I (dB^2) subject to the uniformity rows.

    Sequential convex programming with Gauss-Newton QP steps in a trust region (module docstring;
    Boyd, EE364b "Sequential convex programming"; Nocedal & Wright 2006, Secs. 4.1 and 10.3).

    Parameters
    ----------
    problem : GridProblem
        The uniformity problem (its illuminance rows over I and power bounds are the constraints;
        its objective is ignored).
    H : ndarray, shape (L_I, M), or RowBlock
        LOS gain at the points of I (the same points, in any order, as the rows of ``problem``);
        a :class:`RowBlock` ``factor A[rows]`` references a System matrix without a copy.
    noise : NoiseParams
        The SNR model of the reported metric.
    starts : dict
        ``{label: powers (M,)}``; starts violating a row by more than ``feas_tol`` (relative) are
        skipped. At least one must be feasible.
    backend : str
        QP back-end of the subproblems (``"auto"``: DAQP, then HiGHS).
    ftol, xtol, max_iter
        Stopping rules (module docstring, step 5).

    Returns
    -------
    DbRefinement
        The best end point over the feasible starts (``value_db2`` <= the value of every feasible start).
    """
    runs, info = {}, {}
    H = _as_block(H)
    for label, p0 in starts.items():
        p0 = np.asarray(p0, dtype=float)
        if max_violation(problem, p0) > feas_tol:
            info[label] = {"feasible": False}
            continue
        t0 = time.perf_counter()
        r = _scp(problem, H, noise, p0, backend, ftol, xtol, max_iter)
        runs[label] = r
        info[label] = {"feasible": True, "start_db2": r["start_db2"], "end_db2": r["f"], "iterations": r["iterations"],
                       "accepted": r["accepted"], "converged": r["converged"], "solve_s": time.perf_counter() - t0}
    if not runs:
        raise ValueError("minimise_snr_db_variance needs at least one feasible start")
    best = min(runs, key=lambda k: runs[k]["f"])
    r = runs[best]
    return DbRefinement(r["p"], float(r["f"]), best, r["iterations"], r["accepted"], r["converged"], info,
                        max(x["rows"] for x in runs.values()), r["backend"])
