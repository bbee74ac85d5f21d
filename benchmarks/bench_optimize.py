"""Benchmark of the lighting-mode solvers (issue 4, item 4).

Problems:

* ``paper``: the embedded paper scenario at 0.05 m (10,000 points; I and W from its layout);
* ``office``: a generated open-plan office, 30 m x 20 m x 3 m, 150 LEDs on a 2 m pitch
  (x = 1, 3, ..., 29 m; y = 1, 3, ..., 19 m), 0.10 m points (60,000), otherwise the paper's
  parameters.

For each mode the time of the complete mode solve (:func:`isci.optimize.solve_problem`:
constraint generation, full-grid verification) is measured for every back-end, median over
repeats (fewer repeats for slow back-ends, see ``_median``). For comparison, a straightforward
full solve with every grid point as a row (``scipy.optimize.linprog`` for the LP, cvxpy +
Clarabel for the QP) runs in a subprocess stopped at 120 s (reported as ``"> 120 s"``).

``run() -> dict`` returns JSON-serialisable medians in seconds and the targets.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

from isci.optimize import enhanced_from_system, solve_grid, solve_problem, system_problems, uniformity_from_system
from isci.optimize.problems import GridProblem, RowBlock
from isci.scenario import default_scenario
from isci.system import System

TARGETS = {"paper_mode_median_s": 0.020, "office_mode_median_s": 1.0, "full_solve_stop_s": 120.0}
# "auto" is the default pipeline (DAQP, HiGHS if DAQP fails); the others are forced back-ends.
QP_BACKENDS = ("auto", "daqp", "highs", "clarabel", "osqp")
LP_BACKENDS = ("auto", "daqp", "highs", "scipy", "clarabel", "osqp")
SKIP_LARGE = {"osqp"}  # OSQP's ADMM hit its iteration limit on LPs (office, and an 8-LED random layout)


def office_scenario():
    """30 m x 20 m open-plan office, 150 LEDs on a 2 m pitch, 0.10 m receiving-plane points."""
    xs = np.arange(1.0, 30.0, 2.0)
    ys = np.arange(1.0, 20.0, 2.0)
    pos = [[float(x), float(y)] for y in ys for x in xs]
    return default_scenario().with_overrides({
        "name": "office",
        "description": "generated open-plan office: 30 x 20 m, 150 LEDs on a 2 m pitch",
        "room.length_m": 30.0,
        "room.width_m": 20.0,
        "leds.layout": "explicit",
        "leds.positions_m": pos,
        "leds.count": None,
        "receiver.grid_spacing_m": 0.10,
    })


def _median(fn, max_repeats: int, budget_s: float) -> tuple[float, int, object]:
    """Median wall time of ``fn()`` over up to ``max_repeats`` runs within ``budget_s`` (>= 1 run)."""
    times, out = [], None
    t_start = time.perf_counter()
    for _ in range(max_repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
        if time.perf_counter() - t_start > budget_s:
            break
    return statistics.median(times), len(times), out


# ----------------------------------------------------------------------------- full solve (child)
def _save(problem: GridProblem, path: str) -> None:
    arrays = {"p_lo": problem.p_lo, "p_hi": problem.p_hi, "c": problem.c,
              "Q": problem.Q if problem.Q is not None else np.zeros((0, 0))}
    meta = []
    for i, b in enumerate(problem.blocks):
        arrays[f"A{i}"] = b.A
        meta.append({"name": b.name, "lo": b.lo, "hi": b.hi, "unit": b.unit})
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez(path, **arrays)


def _load(path: str) -> GridProblem:
    z = np.load(path)
    meta = json.loads(str(z["meta"]))
    blocks = [RowBlock(m["name"], z[f"A{i}"], m["lo"], m["hi"], np.zeros((z[f"A{i}"].shape[0], 2)), m["unit"])
              for i, m in enumerate(meta)]
    Q = z["Q"] if z["Q"].size else None
    return GridProblem(blocks, z["p_lo"], z["p_hi"], z["c"], Q)


def _full_child(path: str, method: str) -> dict:
    """Solve with every row at once; prints JSON ``{"solve_s", "objective", "status"}``."""
    prob = _load(path)
    t0 = time.perf_counter()
    if method == "linprog":
        from isci.optimize import solve_full

        r = solve_full(prob, "scipy")
        status, obj = r.status, r.objective
    else:  # cvxpy QP: variance objective through the M x M matrix Q, every row as a constraint
        import cvxpy as cp

        p = cp.Variable(prob.M)
        cons = [p >= prob.p_lo, p <= prob.p_hi]
        for b in prob.blocks:
            if b.lo is not None:
                cons.append(b.A @ p >= b.lo)
            if b.hi is not None:
                cons.append(b.A @ p <= b.hi)
        qs = float(np.max(np.diag(prob.Q)))
        obj_expr = cp.quad_form(p, cp.psd_wrap(prob.Q / qs))
        pb = cp.Problem(cp.Minimize(obj_expr), cons)
        pb.solve(solver=cp.CLARABEL)
        status = "optimal" if pb.status == "optimal" else pb.status
        obj = float(pb.value) * qs if pb.value is not None else None
    return {"solve_s": time.perf_counter() - t0, "objective": obj, "status": status}


def _full_solve(problem: GridProblem, method: str, stop_s: float) -> dict:
    """Run :func:`_full_child` in a subprocess; stop it after ``stop_s`` of solving."""
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "problem.npz")
        _save(problem, path)
        t0 = time.perf_counter()
        try:
            cp = subprocess.run([sys.executable, os.path.abspath(__file__), "--full", path, method],
                                capture_output=True, text=True, timeout=stop_s + 15.0)
        except subprocess.TimeoutExpired:
            return {"method": method, "solve_s": f"> {stop_s:.0f} s", "status": "stopped"}
        if cp.returncode != 0:
            return {"method": method, "solve_s": None, "status": "error",
                    "stderr": cp.stderr.strip().splitlines()[-1:] if cp.stderr else []}
        out = json.loads(cp.stdout.strip().splitlines()[-1])
        if out["solve_s"] > stop_s:
            out["solve_s"] = f"> {stop_s:.0f} s"
        out["method"] = method
        out["wall_s_incl_load"] = time.perf_counter() - t0
        return out


# ----------------------------------------------------------------------------- one problem set
def _bench_system(system: System, repeats: int, budget_s: float, slow_budget_s: float, large: bool = False) -> dict:
    probs = system_problems(system)
    out: dict = {"points": int(system.n_points), "leds": int(system.n_leds),
                 "points_receiving": int(system.masks["receiving"].sum()),
                 "points_activity": int(system.masks["activity"].sum())}
    default = "auto"
    for mode, backends, method in (("uniformity", QP_BACKENDS, "cvxpy"), ("enhanced", LP_BACKENDS, "linprog")):
        prob = probs[mode]
        per: dict = {}
        objs = {}
        for b in backends:
            if large and mode == "enhanced" and b in SKIP_LARGE:
                per[b] = {"median_s": None, "skipped": "ADMM hits its iteration limit on LPs of this kind"}
                continue
            try:
                solve_problem(prob, mode, b)  # warm-up (imports, HiGHS initialisation)
                med, n, r = _median(lambda: solve_problem(prob, mode, b), repeats,
                                    budget_s if b == default else slow_budget_s)
                per[b] = {"median_s": med, "repeats": n, "status": r.status, "iterations": r.iterations,
                          "rows_used": r.rows, "max_violation": r.max_violation}
                if r.status == "optimal":
                    objs[b] = r.objective
            except Exception as err:  # a back-end failing is a measurement, not a crash
                per[b] = {"median_s": None, "error": f"{type(err).__name__}: {err}"}
        ref = objs.get(default)
        if ref is not None:
            for b, o in objs.items():
                per[b]["objective_rel_diff_vs_default"] = abs(o - ref) / max(abs(ref), 1e-300)
        g = solve_grid(prob, "daqp")
        # cold: problem built from the System (slices, Q, LED clusters) and solved, nothing cached
        build = uniformity_from_system if mode == "uniformity" else enhanced_from_system
        cold, n_cold, _ = _median(lambda: solve_problem(build(system), mode, default), max(3, repeats // 3), budget_s)
        t_build, _, _ = _median(lambda: build(system), 3, budget_s)
        out[mode] = {
            "default_backend": default,
            "median_s": per[default]["median_s"],
            "cold_median_s": cold,
            "cold_repeats": n_cold,
            "build_problem_s": t_build,
            "rows_total": int(sum(bk.A.shape[0] * len(bk.sides()) for bk in prob.blocks)),
            "cg_iterations": g.iterations,
            "cg_rows_used": g.rows,
            "objective": g.objective,
            "backends": per,
            "full_solve": _full_solve(prob, method, TARGETS["full_solve_stop_s"]),
        }
    return out


def run(quick: bool = False) -> dict:
    """Medians of the mode solve times (s) on the paper and office problems, with targets."""
    t0 = time.perf_counter()
    paper = System(default_scenario())
    res = {"targets": TARGETS}
    res["paper"] = _bench_system(paper, repeats=5 if quick else 31, budget_s=5.0, slow_budget_s=3.0)
    t_build = time.perf_counter()
    office = System(office_scenario())
    res["office_build_s"] = time.perf_counter() - t_build
    res["office"] = _bench_system(office, repeats=3 if quick else 7, budget_s=20.0, slow_budget_s=12.0, large=True)
    for name, tgt in (("paper", TARGETS["paper_mode_median_s"]), ("office", TARGETS["office_mode_median_s"])):
        for mode in ("uniformity", "enhanced"):
            m = res[name][mode]["median_s"]
            res[name][mode]["meets_target"] = bool(m is not None and m <= tgt)
    res["machine"] = {"cpus": os.cpu_count(), "python": sys.version.split()[0]}
    res["bench_wall_s"] = time.perf_counter() - t0
    return res


if __name__ == "__main__":
    if len(sys.argv) >= 4 and sys.argv[1] == "--full":
        print(json.dumps(_full_child(sys.argv[2], sys.argv[3])))
    else:
        print(json.dumps(run(quick="--quick" in sys.argv), indent=1))
