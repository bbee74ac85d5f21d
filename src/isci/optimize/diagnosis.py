"""Infeasibility diagnosis: which constraint family fails, where, and what is achievable.

A mode is infeasible when no power vector in ``[p_min, p_max]^M`` meets all its rows. Every
per-watt matrix here is element-wise non-negative (illuminance and LOS gain, Eqs. 1-3), so
each response ``A_l p`` is non-decreasing in every LED power. Hence, for one family on its own
(together with the power bounds):

* a lower bound ``A_l p >= lo`` (illuminance minimum, SNR threshold as received power) is
  attainable at all points iff it holds at ``p = p_max 1``; the largest attainable minimum over
  the region, ``max_p min_l A_l p``, equals ``min_l A_l (p_max 1)`` (the LP
  ``max t s.t. A p >= t, p_min <= p <= p_max`` has that solution by monotonicity);
* an upper bound ``A_l p <= hi`` is attainable iff it holds at ``p = p_min 1``; the smallest
  attainable maximum is ``max_l A_l (p_min 1)``.

If every family is attainable alone, the conflict is *joint* (e.g. 1500-2000 lx over an area
too large for the LEDs' spread): then the achievable values are LPs solved by constraint
generation with one family soft and the others hard:

* ``max t  s.t.  A p >= t lo`` (lower family), other rows and power bounds hard, reported as the
  largest attainable minimum ``t* lo``;
* ``min u  s.t.  A p <= u hi`` (upper family), reported as the smallest attainable maximum.

The fallback of an infeasible mode (see :mod:`isci.optimize.modes`) is described by
:func:`violation_report` at its powers.
"""

from __future__ import annotations

import numpy as np

from ..physics.noise import NoiseParams, snr, snr_db
from .constraint_generation import solve_grid, violations
from .problems import FAMILY_SNR, GridProblem
from .solvers import DIAGNOSIS_LP_BACKEND

__all__ = ["diagnose", "violation_report"]

_WORST = 5  # coordinates listed per failing family


def _worst_xy(xy: np.ndarray, score: np.ndarray, idx: np.ndarray, k: int = _WORST) -> list:
    """The ``k`` points of ``idx`` with the highest ``score``; scores that agree to 1e-6 of the
    largest one count as ties, listed in grid order (a fallback leaves many rows at the loosened
    bound, whose order round-off and the solver's 1e-9 row tolerance would otherwise decide)."""
    if idx.size == 0:
        return []
    sc = score[idx]
    top = float(np.max(np.abs(sc)))
    if top > 0 and np.isfinite(top):
        sc = np.round(sc / top, 6)
    order = idx[np.argsort(-sc, kind="stable")[:k]]
    return [[round(float(x), 4), round(float(y), 4)] for x, y in xy[order]]


def _snr_db_of(pr_w: float, noise: NoiseParams | None) -> float | None:
    if noise is None:
        return None
    return float(snr_db(snr(pr_w, noise)))


def diagnose(problem: GridProblem, noise: NoiseParams | None = None, backend: str = DIAGNOSIS_LP_BACKEND,
             region: str = "") -> dict:
    """Explain why ``problem`` is infeasible.

    Parameters
    ----------
    problem : GridProblem
        The mode's problem on the full grid.
    noise : NoiseParams, optional
        Used to express received-power (SNR) values as SNR in dB.
    region : str
        Name of the region the rows belong to (``"receiving"``, ``"activity"``), for messages.

    Returns
    -------
    dict
        ``failing_families`` (list), ``conflict`` (``"alone"``: a family cannot be met even with
        the power bounds alone; ``"joint"``: only the combination fails), ``families``
        ``{family: {bound, unit, feasible_alone, limited_by, points_failing, points_total,
        worst_points_xy_m, achievable, achievable_meaning, [achievable_snr_db]}}``, ``joint``
        (only for a joint conflict) and ``message`` (one line).
    """
    p_lo, p_hi = problem.p_lo, problem.p_hi
    fam: dict[str, dict] = {}
    failing: list[str] = []
    for b in problem.blocks:
        if b.n == 0:
            continue
        if b.factor < 0 or (b.A.size and float(np.min(b.A)) < 0):  # pragma: no cover - physics matrices are non-negative
            raise ValueError("diagnosis assumes non-negative per-watt matrices")
        for side in b.sides():
            f = b.family(side)
            bound = b.bound(side)
            if side == "lo":
                best = b.matvec(p_hi)  # the brightest any point can be
                bad = np.flatnonzero(best < bound * (1 - 1e-9))
                score = (bound - best)
                d = {"bound": bound, "unit": b.unit, "feasible_alone": bool(bad.size == 0),
                     "limited_by": "leds.p_max_w", "points_failing": int(bad.size), "points_total": int(best.size),
                     "worst_points_xy_m": _worst_xy(b.xy, score, bad),
                     "achievable": float(best.min()),
                     "achievable_meaning": f"largest attainable minimum over {region or 'the region'} "
                                           f"({b.unit}), every LED at p_max"}
            else:
                least = b.matvec(p_lo)  # the darkest any point can be
                bad = np.flatnonzero(least > bound * (1 + 1e-9))
                score = least - bound
                d = {"bound": bound, "unit": b.unit, "feasible_alone": bool(bad.size == 0),
                     "limited_by": "leds.p_min_w", "points_failing": int(bad.size), "points_total": int(least.size),
                     "worst_points_xy_m": _worst_xy(b.xy, score, bad),
                     "achievable": float(least.max()),
                     "achievable_meaning": f"smallest attainable maximum over {region or 'the region'} "
                                           f"({b.unit}), every LED at p_min"}
            if f == FAMILY_SNR:
                d["bound_snr_db"] = _snr_db_of(bound, noise)
                d["achievable_snr_db"] = _snr_db_of(d["achievable"], noise)
            fam[f] = d
            if bad.size:
                failing.append(f)
    out: dict = {"conflict": "alone" if failing else "joint", "families": fam}
    if not failing:
        joint: dict[str, dict] = {}
        for b in problem.blocks:
            for side in b.sides():
                f = b.family(side)
                r = solve_grid(problem, backend, slack=True, soft={f})
                if r.status != "optimal":  # the other families together already conflict
                    joint[f] = {"achievable": None, "achievable_meaning": "other families conflict on their own"}
                    continue
                if r.s <= 1e-9:
                    continue  # this family can be met given the others
                failing.append(f)
                val = b.bound(side) - r.s * b.scale(side) if side == "lo" else b.bound(side) + r.s * b.scale(side)
                meaning = ("largest attainable minimum" if side == "lo" else "smallest attainable maximum")
                joint[f] = {"achievable": float(val), "relative_gap": float(r.s),
                            "achievable_meaning": f"{meaning} over {region or 'the region'} ({b.unit}) "
                                                  f"with the other constraints and power bounds met",
                            "powers_w": r.p.tolist()}
                if f == FAMILY_SNR:
                    joint[f]["achievable_snr_db"] = _snr_db_of(float(val), noise)
        out["joint"] = joint
    out["failing_families"] = failing
    out["message"] = _message(out, region)
    return out


def _fmt(v: float, unit: str) -> str:
    if unit == "lx":
        return f"{v:.2f} lx"
    return f"{v:.4g} {unit}"


def _message(d: dict, region: str) -> str:
    where = f" over {region}" if region else ""
    parts = []
    for f in d["failing_families"]:
        fd = d["families"][f]
        if d["conflict"] == "alone":
            if f == FAMILY_SNR and fd.get("achievable_snr_db") is not None:
                parts.append(f"SNR threshold {fd['bound_snr_db']:.2f} dB unreachable at {fd['points_failing']} of "
                             f"{fd['points_total']} points{where} even with every LED at p_max "
                             f"(best attainable minimum {fd['achievable_snr_db']:.2f} dB)")
            elif f.endswith("lower") or f == FAMILY_SNR:
                parts.append(f"{f.replace('_', ' ')} bound {_fmt(fd['bound'], fd['unit'])} unreachable at "
                             f"{fd['points_failing']} of {fd['points_total']} points{where} even with every LED "
                             f"at p_max (largest attainable minimum {_fmt(fd['achievable'], fd['unit'])})")
            else:
                parts.append(f"{f.replace('_', ' ')} bound {_fmt(fd['bound'], fd['unit'])} exceeded at "
                             f"{fd['points_failing']} of {fd['points_total']} points{where} even with every LED "
                             f"at p_min (smallest attainable maximum {_fmt(fd['achievable'], fd['unit'])})")
        else:
            j = d["joint"].get(f, {})
            if j.get("achievable") is None:
                continue
            kind = "largest attainable minimum" if (f.endswith("lower") or f == FAMILY_SNR) else "smallest attainable maximum"
            val = (f"{j['achievable_snr_db']:.2f} dB" if f == FAMILY_SNR and j.get("achievable_snr_db") is not None
                   else _fmt(j["achievable"], fd["unit"]))
            parts.append(f"{f.replace('_', ' ')} bound {_fmt(fd['bound'], fd['unit'])} conflicts with the other "
                         f"constraints{where} ({kind} {val})")
    return "; ".join(parts) if parts else "infeasible"


def violation_report(problem: GridProblem, p: np.ndarray, tol: float = 1e-6) -> dict:
    """Which rows ``p`` misses: per family, count, largest relative violation, worst points.

    Returns
    -------
    dict
        ``{family: {"points": n, "max_relative_violation": v, "worst_points_xy_m": [...],
        "worst_value": value at the worst point (block unit)}}`` for every violated family.
    """
    out: dict[str, dict] = {}
    for v in violations(problem, p):
        bad = np.flatnonzero(v.rel > tol)
        if bad.size == 0:
            continue
        b = problem.blocks[v.block]
        k = bad[np.argmax(v.rel[bad])]
        out[v.family] = {"points": int(bad.size), "points_total": int(v.rel.size),
                         "max_relative_violation": float(v.rel[k]),
                         "worst_value": float(v.values[k]), "bound": b.bound(v.side), "unit": b.unit,
                         "worst_points_xy_m": _worst_xy(b.xy, v.rel, bad)}
    return out
