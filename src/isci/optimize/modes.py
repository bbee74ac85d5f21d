"""The three lighting modes of paper Sec. III, solved, verified and diagnosed.

* ``no_user``: every LED at ``p_min`` (Sec. III-A).
* ``uniformity``: minimise the SNR variance over the receiving plane I (Eqs. 14-20), a QP in
  the M LED powers with ``Q = A^T M A / L`` reduced to M x M before solving.
* ``enhanced``: minimise the total power subject to illuminance and SNR over the activity
  area W (Eqs. 21-22), an LP; the SNR threshold is the received-power lower bound
  ``H p >= P_r,req = required_received_power(Lambda_th)`` for either noise model.

Every solve is followed by a check of every row of the full grid; the result carries the
largest relative violation, and a back-end that reports success with a violation above
``tol`` raises :class:`isci.errors.SolverError`.

Infeasible modes return ``status == "infeasible"``, a diagnosis
(:func:`isci.optimize.diagnosis.diagnose`) and the **fallback** powers (``fallback=True``):

1. ``s* = min_p max_l`` relative violation of the mode's illuminance/SNR rows, with the power
   bounds hard (an LP, by constraint generation), then
2. the mode's own objective (variance or total power) over the rows loosened by ``s*``,

i.e. the powers that miss the bounds by the least possible relative amount, and among those
the ones the mode prefers. The rows they still miss are listed in
``diagnosis["fallback"]["violated"]``.
"""

from __future__ import annotations

import time
import weakref
from dataclasses import dataclass, field

import numpy as np

from ..errors import SolverError
from .constraint_generation import GridResult, max_violation, solve_grid
from .diagnosis import diagnose, violation_report
from .problems import (GridProblem, RowBlock, enhanced_problem, snr_per_watt, uniformity_problem, variance_matrix,
                       variance_matrix_rows)
from .solvers import AUTO_CHAIN, DEFAULT_LP_BACKEND, DEFAULT_QP_BACKEND, DIAGNOSIS_LP_BACKEND
from .uniformity_db import UNIFORMITY_OBJECTIVES, minimise_snr_db_variance

__all__ = [
    "MODES",
    "DEFAULT_TOL",
    "ModeResult",
    "solve_problem",
    "solve_no_user",
    "solve_uniformity",
    "solve_enhanced",
    "system_problems",
    "uniformity_from_system",
    "enhanced_from_system",
    "solve_modes",
    "uniformity_snr_db",
    "infeasibility_line",
]

MODES = ("no_user", "uniformity", "enhanced")
DEFAULT_TOL = 1e-6  #: largest relative violation accepted from a solver that reports success
_OBJ_UNIT = {"no_user": "W", "uniformity": "1 (linear SNR^2)", "enhanced": "W"}


@dataclass
class ModeResult:
    """Outcome of one mode.

    Attributes
    ----------
    mode : str
        ``"no_user"``, ``"uniformity"`` or ``"enhanced"``.
    status : str
        ``"optimal"`` or ``"infeasible"``.
    powers_w : ndarray, shape (M,)
        LED optical powers, W (the fallback powers when infeasible).
    total_power_w : float
        Sum of ``powers_w``, W.
    max_violation : float
        Largest relative violation of any constraint on the full grid at ``powers_w``
        (``(lo - v)/|lo|`` or ``(v - hi)/|hi|``; 0 when all hold).
    solve_s : float
        Wall time of the whole mode (all solves, checks and, if infeasible, the diagnosis), s.
    diagnosis : dict or None
        ``None`` when optimal; see :func:`isci.optimize.diagnosis.diagnose`.
    fallback : bool
        True when ``powers_w`` are the fallback of an infeasible mode.
    objective : float
        The mode's objective at ``powers_w`` (total power W; variance of the shot-limited
        linear SNR over I for the QP; variance of the SNR in dB over I, dB^2, for the
        ``snr_db_variance`` uniformity objective).
    extra : dict
        Further JSON fields of the mode (the ``snr_db_variance`` objective: ``objective_unit``,
        ``uniformity_objective``, ``refinement``); empty for the paper's QP.
    """

    mode: str
    status: str
    powers_w: np.ndarray
    total_power_w: float
    max_violation: float
    solve_s: float
    diagnosis: dict | None = None
    fallback: bool = False
    objective: float | None = None
    backend: str = ""
    iterations: int = 0
    rows: int = 0
    extra: dict = field(default_factory=dict)

    @property
    def feasible(self) -> bool:
        return self.status == "optimal"

    def to_dict(self) -> dict:
        """The MODE JSON of ``isci evaluate`` without ``regions`` (see :func:`isci.optimize.modes_section`)."""
        return {
            "status": self.status,
            "powers_w": [float(x) for x in self.powers_w],
            "total_power_w": float(self.total_power_w),
            "max_violation": float(self.max_violation),
            "solve_s": float(self.solve_s),
            "diagnosis": self.diagnosis,
            "fallback": bool(self.fallback),
            "objective": None if self.objective is None else float(self.objective),
            "objective_unit": self.extra.get("objective_unit", _OBJ_UNIT.get(self.mode, "")),
            "backend": self.backend,
            "iterations": int(self.iterations),
            "rows": int(self.rows),
            **{k: v for k, v in self.extra.items() if k != "objective_unit"},
        }


def _check(problem: GridProblem, p: np.ndarray, allowed: float, tol: float, what: str, backend: str) -> float:
    """Re-check every row of the full grid; raise SolverError above ``allowed + tol``."""
    v = max_violation(problem, p)
    if v > allowed + tol:
        raise SolverError(f"{backend} reported an optimal {what} but it violates the constraints on the full "
                          f"grid by {v:.3g} (relative, tolerance {allowed + tol:.3g})")
    return v


def _solve_chain(problem: GridProblem, backend: str, tol: float, what: str, work: dict | None = None):
    """Constraint generation with ``backend`` ("auto": DAQP, then HiGHS if DAQP fails), verified
    (``work``: the starting working set, see :func:`solve_grid`)."""
    chain = AUTO_CHAIN if backend == "auto" else (backend,)
    err: Exception | None = None
    for k, b in enumerate(chain):
        try:
            r = solve_grid(problem, b, work=work)
            if r.status == "optimal":
                _check(problem, r.p, 0.0, tol, what, b)
            elif k + 1 < len(chain):
                continue  # "auto": an infeasibility claim is confirmed by the next back-end
            return r, b
        except SolverError as e:  # try the next back-end; re-raised if it was the last
            err = e
    raise err  # type: ignore[misc]


def infeasible_alone(problem: GridProblem, tol: float = DEFAULT_TOL) -> bool:
    """True when some row misses its bound by more than ``tol`` (relative) at *every* admissible p.

    Every per-watt matrix is element-wise non-negative (Eqs. 1-3), so ``A_l p`` is
    non-decreasing in each power: a lower row is best at ``p = p_hi``, an upper row at
    ``p = p_lo`` (:mod:`isci.optimize.diagnosis`). One product per side decides it (two with
    the shared, memoised products of :func:`isci.physics.channel.matvec_cached`), instead of a
    restricted solve whose infeasibility a second back-end then confirms. A row missed by more
    than ``tol`` can never pass the full-grid check of a solver's answer either, so the status
    is the one the solvers would give."""
    for b in problem.blocks:
        if b.n == 0 or b.factor < 0 or (b.rows is None and b.A.size and float(np.min(b.A)) < 0):
            continue
        if b.lo is not None and float(np.min(b.matvec(problem.p_hi))) < b.lo - tol * b.scale("lo"):
            return True
        if b.hi is not None and float(np.max(b.matvec(problem.p_lo))) > b.hi + tol * b.scale("hi"):
            return True
    return False


def solve_problem(problem: GridProblem, mode: str, backend: str = "auto", tol: float = DEFAULT_TOL, noise=None,
                  region: str = "", lp_backend: str = DIAGNOSIS_LP_BACKEND, warm: bool | None = None) -> ModeResult:
    """Solve one mode's :class:`GridProblem`, verify it, and diagnose / fall back if infeasible.

    Parameters
    ----------
    problem : GridProblem
    mode : str
        Name recorded in the result.
    backend : str
        Back-end of the mode's own problem (see :mod:`isci.optimize.solvers`); ``"auto"``
        tries DAQP, then HiGHS if DAQP fails or its result fails verification.
    tol : float
        Relative violation accepted on the full grid.
    noise : NoiseParams, optional
        For SNR values in dB in the diagnosis.
    region : str
        Region name for messages.
    lp_backend : str
        Back-end of the diagnosis and minimum-violation LPs.
    warm : bool, optional
        Issue 13 (less work, the same answer): a problem that :func:`infeasible_alone` proves
        infeasible is not handed to the solvers, and the fallback's relaxed problem starts from
        the minimum-violation LP's final working set (the rows that bind there) instead of
        :func:`isci.optimize.constraint_generation.initial_rows`. ``False``: the former path
        (every solve from the initial rows), the reference of ``tests/test_core_speed.py``.
        Default: ``problem.meta["large"]`` (the row-index blocks of a System above
        ``COPY_LIMIT_BYTES``), so that every smaller problem keeps the former path exactly.
    """
    t0 = time.perf_counter()
    if warm is None:
        warm = bool(problem.meta.get("large", False))
    if warm and infeasible_alone(problem, tol):
        r, used = GridResult("infeasible", None, 0.0, None, 0, 0, 0.0, backend, None,
                             "a row misses its bound at the extreme powers"), backend
    else:
        r, used = _solve_chain(problem, backend, tol, f"{mode} solution")  # verified on the full grid
    if r.status == "optimal":
        v = max_violation(problem, r.p)
        return ModeResult(mode, "optimal", r.p, float(r.p.sum()), v, time.perf_counter() - t0, None, False,
                          problem.objective(r.p), used, r.iterations, r.rows)
    diag = diagnose(problem, noise, lp_backend, region)
    s_res = solve_grid(problem, lp_backend, slack=True)
    if s_res.status != "optimal":  # cannot happen: power bounds are validated non-empty
        raise SolverError(f"{lp_backend}: minimum-violation problem of {mode} not solved ({s_res.status})")
    s_star = s_res.s
    if s_star <= 1e-9:
        raise SolverError(f"{used} reported the {mode} problem infeasible, but the minimum-violation LP "
                          f"found powers meeting every row (largest relative violation {s_star:.2g})")
    relaxed = problem.relaxed(s_star * (1.0 + 1e-6) + 1e-9)
    r2, used = _solve_chain(relaxed, backend, tol, f"{mode} fallback", s_res.working_set if warm else None)
    p = r2.p if r2.status == "optimal" else s_res.p
    v = _check(problem, p, s_star, 10 * tol + 2e-6 * s_star, f"{mode} fallback", used)
    diag["fallback"] = {
        "kind": "minimum-violation",
        "description": "power bounds held; the largest relative violation of the illuminance/SNR bounds "
                       "minimised, then the mode's objective over the bounds loosened by that amount",
        "max_relative_violation": float(s_star),
        "violated": violation_report(problem, p, tol),
    }
    return ModeResult(mode, "infeasible", p, float(p.sum()), v, time.perf_counter() - t0, diag, True,
                      problem.objective(p), used, r.iterations + s_res.iterations + r2.iterations,
                      max(r.rows, s_res.rows, r2.rows))


def solve_no_user(M: int, p_min: float) -> ModeResult:
    """No-user mode (paper Sec. III-A): every LED at ``p_min`` W."""
    t0 = time.perf_counter()
    p = np.full(int(M), float(p_min))
    return ModeResult("no_user", "optimal", p, float(p.sum()), 0.0, time.perf_counter() - t0, None, False,
                      float(p.sum()), "closed-form", 0, 0)


def solve_uniformity(E, A, e_min, e_max, p_min, p_max, xy=None, backend: str = DEFAULT_QP_BACKEND,
                     tol: float = DEFAULT_TOL) -> ModeResult:
    """Uniformity QP (Eqs. 18-20) on matrices: ``min var(A p)`` s.t. ``e_min <= E p <= e_max``.

    ``E`` (L, M) lx/W and ``A`` (L, M) (SNR per watt) over the points of I; power bounds in W.
    """
    return solve_problem(uniformity_problem(E, A, e_min, e_max, p_min, p_max, xy), "uniformity", backend, tol,
                         region="the receiving plane")


def solve_enhanced(E, H, pr_min, e_min, e_max, p_min, p_max, xy=None, backend: str = DEFAULT_LP_BACKEND,
                   tol: float = DEFAULT_TOL, noise=None) -> ModeResult:
    """Enhanced LP (Eqs. 21-22) on matrices: ``min sum p`` s.t. ``e_min <= E p <= e_max``, ``H p >= pr_min``.

    ``E`` (L, M) lx/W and ``H`` (L, M) LOS gain over the points of W; ``pr_min`` W.
    """
    return solve_problem(enhanced_problem(E, H, pr_min, e_min, e_max, p_min, p_max, xy), "enhanced", backend, tol,
                         noise=noise, region="the activity area")


_PROBLEM_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


#: issue 13: a region slice larger than this is not copied; its block references the System's
#: matrix by row indices (and the SNR rows ``H = kappa E`` reuse the illuminance matrix)
COPY_LIMIT_BYTES = 64 * 2**20
#: issue 13: the meta of such a large problem -- :func:`solve_problem` takes its ``warm`` path, and
#: constraint generation starts from the per-cluster rows plus a 16-row coarse sample per side
#: (:func:`isci.optimize.constraint_generation.initial_rows`) instead of ``2 M`` rows
LARGE_META = {"large": True, "per_side": 16}


def _gain_rows(system, mask) -> np.ndarray:
    """``system.gain[mask]`` without materialising the System's full gain when it can (issue 13)."""
    f = getattr(system, "gain_rows", None)
    return f(mask) if f is not None else system.gain[mask]


def _gain_block(system, mask):
    """The gain rows of ``mask``: a copy when small (``COPY_LIMIT_BYTES``), else a
    :class:`RowBlock` referencing the System's matrix by row indices (``kappa E`` when the gain
    is proportional to the illuminance), so no (L_I, M) gain copy is formed (issue 13)."""
    if not _large(system, mask):
        return _gain_rows(system, mask)
    rows = np.flatnonzero(mask)
    z = np.zeros((0, 2))
    kappa = getattr(system, "received_w_per_lx", None)
    if kappa is not None:
        return RowBlock("snr", system.illum_per_w, None, None, z, "W", rows=rows, factor=float(kappa))
    return RowBlock("snr", system.gain, None, None, z, "W", rows=rows)


def _large(system, mask) -> bool:
    return int(np.count_nonzero(mask)) * system.n_leds * 8 > COPY_LIMIT_BYTES


def uniformity_from_system(system) -> GridProblem:
    """Uniformity QP of a :class:`isci.system.System` (Eqs. 18-20).

    Rows: illuminance over ``masks["receiving"]`` (I). Objective: variance over I of the
    shot-limited linear SNR ``R H p / (2 q B)`` (either noise model), i.e.
    ``Q = (R / 2qB)^2 variance_matrix(H_I)``. Copies the (L_I, M) illuminance slice when it is at
    most ``COPY_LIMIT_BYTES``; above, the block references the System's matrix by row indices
    and ``H_I = kappa E_I`` (``System.received_w_per_lx``) is never formed. Q costs
    ``L_I M^2`` flops (1.3 GFlop for the office benchmark).
    """
    sc = system.scenario
    led, md = sc.leds, sc.modes
    I = system.masks["receiving"]
    c = float(snr_per_watt(np.ones(1), system.noise)[0])  # R / (2 q B), 1/W
    if not _large(system, I):
        E = system.illum_per_w[I]
        prob = uniformity_problem(E, np.zeros((0, E.shape[1])), md.e_min_u, md.e_max_u, led.p_min_w, led.p_max_w,
                                  system.xy[I])
        prob.Q = c * c * variance_matrix(_gain_rows(system, I))
        return prob
    rows = np.flatnonzero(I)
    E = system.illum_per_w
    prob = uniformity_problem(np.zeros((0, E.shape[1])), np.zeros((0, E.shape[1])), md.e_min_u, md.e_max_u,
                              led.p_min_w, led.p_max_w)
    prob.blocks = [RowBlock("illuminance", E, float(md.e_min_u), float(md.e_max_u), system.xy[I], "lx", rows=rows)]
    prob.meta.update(LARGE_META)
    kappa = getattr(system, "received_w_per_lx", None)
    prob.Q = (variance_matrix_rows(E, rows, c * kappa) if kappa is not None
              else c * c * variance_matrix_rows(system.gain, rows))
    return prob


def enhanced_from_system(system) -> GridProblem:
    """Enhanced LP of a :class:`isci.system.System` (Eqs. 21-22).

    Rows over ``masks["activity"]`` (W): illuminance bounds and ``H p >= required_received_power_w``
    (the SNR threshold under the scenario's noise model). Copies two (L_W, M) slices when they
    are small (``COPY_LIMIT_BYTES``); above, both blocks reference the System's matrices by row
    indices (the SNR block as ``kappa E`` when the gain is proportional to the illuminance).
    """
    sc = system.scenario
    led, md = sc.leds, sc.modes
    W = system.masks["activity"]
    if not _large(system, W):
        return enhanced_problem(system.illum_per_w[W], _gain_rows(system, W), system.required_received_power_w,
                                md.e_min_e, md.e_max_e, led.p_min_w, led.p_max_w, system.xy[W])
    rows = np.flatnonzero(W)
    E = system.illum_per_w
    M = E.shape[1]
    prob = enhanced_problem(np.zeros((0, M)), np.zeros((0, M)), system.required_received_power_w, md.e_min_e,
                            md.e_max_e, led.p_min_w, led.p_max_w)
    xy = system.xy[W]
    kappa = getattr(system, "received_w_per_lx", None)
    snr = (RowBlock("snr", E, float(system.required_received_power_w), None, xy, "W", rows=rows, factor=float(kappa))
           if kappa is not None else
           RowBlock("snr", system.gain, float(system.required_received_power_w), None, xy, "W", rows=rows))
    prob.blocks = [RowBlock("illuminance", E, float(md.e_min_e), float(md.e_max_e), xy, "lx", rows=rows), snr]
    prob.meta.update(LARGE_META)
    return prob


def system_problems(system, cache: bool = True) -> dict[str, GridProblem]:
    """``{"uniformity": GridProblem, "enhanced": GridProblem}`` of a System.

    Built once per System object and reused (a weak-keyed cache; a System is not modified
    after construction); ``cache=False`` rebuilds.
    """
    if cache:
        try:
            return _PROBLEM_CACHE[system]
        except (KeyError, TypeError):
            pass
    probs = {"uniformity": uniformity_from_system(system), "enhanced": enhanced_from_system(system)}
    if cache:
        try:
            _PROBLEM_CACHE[system] = probs
        except TypeError:  # pragma: no cover - object without weak-reference support
            pass
    return probs


def _var_db_on_I(system, p: np.ndarray) -> float:
    """The reported metric: population variance of the SNR in dB over I at ``p`` (dB^2), as
    :func:`isci.metrics.region_stats` computes it from ``System.snr``."""
    s = system.snr(p)[system.masks["receiving"]]
    if not np.all(s > 0):
        return float("inf")
    return float(np.var(10.0 * np.log10(s)))


_TIE_RTOL = 1e-12  #: SNR-dB variances within this relative difference are ties (then: least power)


def _least_power_on_ray(system, problem: GridProblem, p: np.ndarray, f: float) -> np.ndarray | None:
    """``t p`` with the least ``t`` in (0, 1) meeting every row and power bound, if its SNR-dB
    variance is not above ``f (1 + _TIE_RTOL)`` (tie-break: the least power along the scale ray).

    Under the shot-limited model the SNR in dB is ``const + 10 log10(h_l^T p)``, so its variance
    is the same for every ``t p`` (up to ~1e-15 relative round-off of ``np.var``, hence the
    tolerance); the full model's decreases with ``t`` and the comparison rejects the scaling.
    The smallest admissible ``t`` is ``t_min = max(max_i p_min / p_i, max_rows lo / (A p)_l)``
    (every row is non-decreasing in ``t``; upper rows only loosen); ``t_min (1 + 1e-9 k)``,
    k = 0..7, are tried so that round-off at the bound cannot reject it. ``None`` when no
    such ``t < 1`` exists.
    """
    if not np.all(p > 0):
        return None
    t = float(np.max(problem.p_lo / p))
    for b in problem.blocks:
        if b.lo is not None and b.n:
            v = b.matvec(p)
            if np.all(v > 0):
                t = max(t, float(b.lo / v.min()))
    for k in range(8):
        tk = t * (1.0 + 1e-9 * k)
        if not tk < 1.0 - 1e-9:
            return None
        q = np.clip(p * tk, problem.p_lo, problem.p_hi)
        if max_violation(problem, q) <= 1e-12:
            return q if _var_db_on_I(system, q) <= f * (1.0 + _TIE_RTOL) else None
    return None


def uniformity_snr_db(system, qp: ModeResult, problem: GridProblem | None = None, backend: str = DEFAULT_QP_BACKEND,
                      tol: float = DEFAULT_TOL) -> ModeResult:
    """Uniformity mode minimising the variance of the SNR in dB over I (dB^2), from the QP.

    ``modes.uniformity_objective = "snr_db_variance"``: sequential convex programming
    (:func:`isci.optimize.uniformity_db.minimise_snr_db_variance`; Gauss-Newton QP steps in a
    trust region, Boyd EE364b; Nocedal & Wright 2006, Secs. 4.1, 10.3) on the QP's constraints
    (``E_min_u <= E p <= E_max_u`` over I, power bounds), started from the QP optimum ``qp`` and
    from the baseline (every LED at ``p_fixed_w``) when the baseline meets those bounds. Only
    improving steps are accepted, and the end point is compared with the starts on the reported
    metric (``System.snr`` over I in dB), so the result is never worse than the QP nor than a
    feasible baseline (up to a relative 1e-12 tie: among values that close, and along the ray
    ``t p`` on which the shot-limited dB variance is constant, the least total power is kept).
    The powers are re-checked on every row of the full grid.

    An infeasible QP (``qp.status != "optimal"``) is returned unchanged (its fallback).

    Returns
    -------
    ModeResult
        ``objective`` in dB^2; ``extra`` = ``{"objective_unit": "dB^2", "uniformity_objective":
        "snr_db_variance", "refinement": {...}}`` with the QP's powers and both metrics.
    """
    if qp.status != "optimal":
        return qp
    t0 = time.perf_counter()
    problem = system_problems(system)["uniformity"] if problem is None else problem
    I = system.masks["receiving"]
    base = system.baseline_powers()
    ref = minimise_snr_db_variance(problem, _gain_block(system, I), system.noise,
                                   {"qp": qp.powers_w, "baseline": base}, backend)
    # final choice on the reported metric itself (guards against round-off in the comparison)
    cands = {"qp": qp.powers_w, "scp": ref.p}
    if ref.starts.get("baseline", {}).get("feasible"):
        cands["baseline"] = base
    vals = {k: _var_db_on_I(system, p) for k, p in cands.items()}
    fmin = min(vals.values())
    ties = [k for k in cands if vals[k] <= fmin * (1.0 + _TIE_RTOL)]  # round-off ties: least power, QP first
    pick = min(ties, key=lambda k: (float(np.sum(cands[k])), k != "qp"))
    p = np.asarray(cands[pick], dtype=float)
    scaled = _least_power_on_ray(system, problem, p, vals[pick])
    if scaled is not None:
        p, pick = scaled, pick + " scaled down"
        vals[pick] = _var_db_on_I(system, p)
    v = _check(problem, p, 0.0, tol, "uniformity (SNR-dB variance) solution", ref.backend or qp.backend)
    refinement = {
        "method": "sequential convex programming: Gauss-Newton QP steps on the SNR in dB, trust region, "
                  "improving steps only (Boyd EE364b; Nocedal & Wright 2006, Secs. 4.1, 10.3)",
        "chosen": pick.replace("scp", f"scp from {ref.start}"),
        "qp_powers_w": [float(x) for x in qp.powers_w],
        "qp_total_power_w": float(qp.total_power_w),
        "qp_objective_linear_snr2": None if qp.objective is None else float(qp.objective),
        "qp_snr_db_var_db2": vals["qp"],
        "snr_db_var_db2": vals[pick],
        "scp_iterations": int(ref.iterations),
        "scp_accepted_steps": int(ref.accepted),
        "converged": bool(ref.converged),
        "starts": ref.starts,
    }
    return ModeResult("uniformity", "optimal", p, float(p.sum()), v, qp.solve_s + time.perf_counter() - t0, None,
                      False, vals[pick], qp.backend, qp.iterations, max(qp.rows, ref.rows),
                      {"objective_unit": "dB^2", "uniformity_objective": "snr_db_variance",
                       "refinement": refinement})


def solve_modes(system, qp_backend: str = DEFAULT_QP_BACKEND, lp_backend: str = DEFAULT_LP_BACKEND,
                tol: float = DEFAULT_TOL, uniformity_objective: str | None = None,
                warm: bool | None = None) -> dict[str, ModeResult]:
    """Solve the three modes of a :class:`isci.system.System`.

    Parameters
    ----------
    uniformity_objective : str, optional
        ``"snr_db_variance"`` (:func:`uniformity_snr_db`, the default of the scenario field
        ``modes.uniformity_objective``) or ``"linear_snr_variance"`` (the paper's QP alone);
        default: the scenario's field.
    warm : bool, optional
        See :func:`solve_problem` (default: on for large problems only; False: the former path).

    Returns
    -------
    dict
        ``{"no_user": ModeResult, "uniformity": ModeResult, "enhanced": ModeResult}``.
        Never raises for an infeasible mode (see ``status``/``diagnosis``); raises
        :class:`isci.errors.SolverError` if a solver result fails verification.
    """
    obj = system.scenario.modes.uniformity_objective if uniformity_objective is None else uniformity_objective
    if obj not in UNIFORMITY_OBJECTIVES:
        raise ValueError(f"uniformity_objective must be one of {UNIFORMITY_OBJECTIVES}, got {obj!r}")
    probs = system_problems(system)
    uni = solve_problem(probs["uniformity"], "uniformity", qp_backend, tol, system.noise, "the receiving plane",
                        warm=warm)
    if obj == "snr_db_variance":
        uni = uniformity_snr_db(system, uni, probs["uniformity"], qp_backend, tol)
    return {
        "no_user": solve_no_user(system.n_leds, system.scenario.leds.p_min_w),
        "uniformity": uni,
        "enhanced": solve_problem(probs["enhanced"], "enhanced", lp_backend, tol, system.noise,
                                  "the activity area", warm=warm),
    }


def infeasibility_line(result: ModeResult) -> str:
    """One line for the CLI describing an infeasible mode ('' when the mode is optimal)."""
    if result.status == "optimal":
        return ""
    d = result.diagnosis or {}
    fam = ", ".join(d.get("failing_families", [])) or "unknown"
    fb = d.get("fallback", {})
    tail = ""
    if fb:
        tail = (f"; fallback: minimum-violation powers, total {result.total_power_w:.2f} W, "
                f"largest relative violation {fb.get('max_relative_violation', result.max_violation):.3g}")
    return f"mode {result.mode} infeasible [{fam}]: {d.get('message', 'infeasible')}{tail}"
