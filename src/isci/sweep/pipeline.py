"""The computation of one sweep run, flattened into one row of named, unit-suffixed columns.

:func:`run_one` ``(spec, run_id) -> dict`` is a pure function of its arguments: it derives
the run's seeds (:mod:`isci.sweep.seeds`), builds the run's scenario (base scenario +
parameter combination + ``leds.layout = "random"``, ``leds.seed``, ``seed``), runs the
pipeline named by ``spec.pipeline`` and returns one flat row. It never raises for a
problem of the run itself: a failing run is a row with ``status = "error"`` and a one-line
``reason``; a run with an infeasible mode has ``status = "infeasible"``.

Pipelines (:data:`PIPELINES`):

``"paper"`` (default) -- the paper's per-layout evaluation, three timed stages (a failure in
the trajectory stage gives ``status = "error"`` but keeps the columns of the first two):

1. *tables*: ``System(scenario)`` (LOS gains and illuminance per watt on the receiving
   grid, regions) and ``SensingModel(system)`` (NLOS fingerprint tables, Eq. 4-8), plus the
   baseline region metrics at ``p_fixed_w``;
2. *modes*: ``solve_modes(system)`` and ``modes_section`` (no-user, uniformity QP,
   enhanced LP; Eqs. 11-22); the region metrics of every mode's powers are columns
   ``<mode>_<region>_...`` (e.g. ``uniformity_receiving_snr_db_var_db2``);
3. *trajectory*: ``simulate(system, sensing=..., modes=...)``, one closed-loop run over the
   scenario's trajectory (Sec. IV-C) with noise from ``scenario.rng("noise")``.

``"office-day"`` -- one working day of an ``[office]`` floor, four lighting strategies, with
the run's own schedule seed and luminaire grid / desk order (:mod:`isci.sweep.office`).

``"stand-in"`` -- a cheap deterministic synthetic pipeline (LED layout statistics and one
noise draw) used to test the engines, storage and resume machinery without the physics.

Column naming (:func:`flatten`): nested keys are joined with ``_``; when a parent key ends
in a unit (``_m``, ``_lx``, ``_db``, ``_w``, ``_j``, ``_s``, ``_pct``, ...) and its child
does not, the unit moves to the end: ``error_m.mean`` -> ``error_mean_m``,
``snr_db.min`` -> ``snr_min_db`` but ``snr_db.var_db2`` -> ``snr_db_var_db2``.
Wall-clock times are the columns ``time_<stage>_s`` and are the only non-reproducible ones.
"""

from __future__ import annotations

import functools
import json
import math
import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from ..scenario import Scenario
from .office import office_day_pipeline, office_overrides
from .seeds import run_seeds
from .spec import SweepSpec

__all__ = ["run_one", "run_ident", "run_scenario", "execute_run", "flatten", "PIPELINES", "paper_pipeline", "stand_in_pipeline", "UNIT_SUFFIXES"]

#: Unit suffixes recognised in metric names (the column's unit is its last suffix).
UNIT_SUFFIXES = ("m", "m2", "lx", "db", "db2", "w", "j", "s", "pct", "hz", "deg", "k", "a")

MODE_NAMES = ("no_user", "uniformity", "enhanced")


def _unit_of(key: str) -> str | None:
    if "_" not in key:
        return None
    suffix = key.rsplit("_", 1)[1]
    return suffix if suffix in UNIT_SUFFIXES else None


def _scalar(v: Any) -> Any:
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v)
    if v is None or isinstance(v, str):
        return v
    return _SKIP


_SKIP = object()


def flatten(d: dict, prefix: str = "") -> dict[str, Any]:
    """Flatten nested metric dicts into ``{column: scalar}`` (see module docstring).

    Lists, arrays and other non-scalar values are dropped (rows hold scalars only).
    (:func:`run_one` stores non-finite floats as null.)
    """
    out: dict[str, Any] = {}
    for k, v in d.items():
        k = str(k)
        if isinstance(v, dict):
            unit = _unit_of(k)
            for ck, cv in flatten(v).items():
                if unit and _unit_of(ck) is None:
                    name = f"{k[: -len(unit) - 1]}_{ck}_{unit}"
                else:
                    name = f"{k}_{ck}"
                out[f"{prefix}{name}"] = cv
        else:
            s = _scalar(v)
            if s is not _SKIP:
                out[f"{prefix}{k}"] = s
    return out


# ---------------------------------------------------------------------- pipelines
def paper_pipeline(sc: Scenario) -> dict[str, Any]:
    """Baseline regions, the three modes and one closed-loop trajectory for one layout.

    Returns a flat dict of metrics plus ``status``/``reason`` and ``time_<stage>_s``.
    """
    from ..optimize import modes_section, solve_modes
    from ..sensing import SensingModel
    from ..control.simulation import simulate
    from ..system import System

    row: dict[str, Any] = {}
    t0 = time.perf_counter()
    system = System(sc)
    row.update(flatten(system.region_metrics(system.baseline_powers()), "baseline_"))
    row["baseline_total_power_w"] = float(np.sum(system.baseline_powers()))
    row.update(flatten(_geometry_scalars(system.geometry_dict()), "geometry_"))
    sensing = SensingModel(system)
    t1 = time.perf_counter()
    results = solve_modes(system)
    section = modes_section(system, results)
    problems = []
    for mode in MODE_NAMES:
        r = results.get(mode)
        if r is None:
            continue
        feasible = r.status == "optimal"
        row[f"{mode}_status"] = str(r.status)
        row[f"{mode}_feasible"] = bool(feasible)
        row[f"{mode}_fallback"] = bool(getattr(r, "fallback", False))
        row[f"{mode}_total_power_w"] = _num(getattr(r, "total_power_w", None))
        row[f"{mode}_max_violation"] = _num(getattr(r, "max_violation", None))
        row[f"time_{mode}_solve_s"] = _num(getattr(r, "solve_s", None))
        powers = getattr(r, "powers_w", None)
        if powers is not None:
            row.update(flatten(system.region_metrics(np.asarray(powers, dtype=float)), f"{mode}_"))
        diag = getattr(r, "diagnosis", None)
        if isinstance(diag, dict) and diag.get("failing_families") is not None:
            row[f"{mode}_failing"] = ",".join(str(f) for f in diag["failing_families"])
        if not feasible:
            problems.append(f"{mode} {r.status}{_diagnosis_text(diag)}")
    # headline figures of modes_section (its per-mode "modes" part is covered above)
    row.update(flatten({k: v for k, v in section.items() if k != "modes"}))
    t2 = time.perf_counter()
    row["time_tables_s"] = t1 - t0
    row["time_modes_s"] = t2 - t1
    row["status"] = "infeasible" if problems else "ok"
    row["reason"] = "; ".join(problems)
    try:
        sim = simulate(system, sensing=sensing, modes=results)
    except Exception as err:  # keep the baseline and mode columns of this layout
        row["status"] = "error"
        row["reason"] = "; ".join([f"trajectory: {_one_line(err)}", *problems])
        return row
    row["time_trajectory_s"] = time.perf_counter() - t2
    summary = dict(sim.summary)
    summary.pop("confusion", None)
    row.update(flatten(summary))
    return row


def _num(v: Any) -> float | None:
    if v is None:
        return None
    try:
        return float(v)
    except (TypeError, ValueError):
        return None


def _diagnosis_text(diag: Any) -> str:
    """Short one-line summary of a diagnosis dict (its scalar fields)."""
    if not isinstance(diag, dict) or not diag:
        return ""
    if isinstance(diag.get("message"), str):
        return ": " + " ".join(diag["message"].split())
    parts = []
    for k, v in flatten(diag).items():
        if isinstance(v, float):
            parts.append(f"{k}={v:.4g}")
        elif v is not None and not isinstance(v, str):
            parts.append(f"{k}={v}")
        elif isinstance(v, str) and len(v) < 80:
            parts.append(f"{k}={v}")
        if len(parts) >= 4:
            break
    return f" ({', '.join(parts)})" if parts else ""


def _geometry_scalars(geo: dict) -> dict:
    """Scalars of ``System.geometry_dict()`` (radii, area, centres as x/y)."""
    out: dict[str, Any] = {}
    for k, v in geo.items():
        if isinstance(v, dict):
            out[k] = _geometry_scalars(v)
        elif isinstance(v, (list, tuple)) and len(v) == 2 and all(isinstance(c, (int, float)) for c in v):
            out[f"{k}_x_m" if not k.endswith("_m") else k[:-2] + "_x_m"] = float(v[0])
            out[f"{k}_y_m" if not k.endswith("_m") else k[:-2] + "_y_m"] = float(v[1])
        elif _scalar(v) is not _SKIP:
            out[k] = v
    return out


def stand_in_pipeline(sc: Scenario) -> dict[str, Any]:
    """Synthetic, cheap, deterministic pipeline for testing the sweep machinery.

    Metrics depend on the layout (``leds.seed``), the noise stream (``seed``) and the
    parameter ``sensing.floor_element_m``, so that wrong seeds or parameters change rows.
    Every 7th LED seed (``leds.seed % 7 == 3``) reports ``"infeasible"`` and every 11th
    (``leds.seed % 11 == 5``) raises, to exercise the failure rows.

    Test hook: with ``ISCI_SWEEP_STANDIN_GATE=<path>`` set, runs whose ``leds.seed`` is not
    listed in ``ISCI_SWEEP_STANDIN_FREE`` (comma-separated) wait until ``<path>`` exists --
    used by the kill/resume test to stop a sweep part-way without relying on timing.
    ``ISCI_SWEEP_STANDIN_EXIT=<leds seed>`` makes the worker process of that run exit at once
    (a dead worker, as after an out-of-memory kill). ``ISCI_SWEEP_STANDIN_FAIL=<text>`` makes
    every run raise ``RuntimeError(text)`` (a sweep whose runs all fail).
    """
    if os.environ.get("ISCI_SWEEP_STANDIN_EXIT") == str(sc.leds.seed):
        os._exit(3)
    if os.environ.get("ISCI_SWEEP_STANDIN_FAIL"):
        raise RuntimeError(f"{os.environ['ISCI_SWEEP_STANDIN_FAIL']} (leds.seed={sc.leds.seed})")
    gate = os.environ.get("ISCI_SWEEP_STANDIN_GATE")
    if gate:
        free = {int(s) for s in os.environ.get("ISCI_SWEEP_STANDIN_FREE", "").split(",") if s.strip()}
        if sc.leds.seed not in free:
            while not os.path.exists(gate):
                time.sleep(0.01)
    t0 = time.perf_counter()
    xy = sc.led_xy()
    if sc.leds.seed % 11 == 5:
        raise RuntimeError(f"stand-in failure for leds.seed={sc.leds.seed}")
    d = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))  # (M, M) m
    d[np.diag_indices_from(d)] = np.inf
    noise = sc.rng("noise").normal(size=3)
    row = {
        "mean_nn_distance_m": float(d.min(axis=1).mean()),
        "centroid_x_m": float(xy[:, 0].mean()),
        "centroid_y_m": float(xy[:, 1].mean()),
        "noisy_metric_pct": float(50.0 + 10.0 * noise[0]),
        "scaled_metric_m": float(sc.sensing.floor_element_m * (1.0 + noise[1] ** 2)),
        "flag": bool(noise[2] > 0),
    }
    infeasible = sc.leds.seed % 7 == 3
    row["enhanced_feasible"] = not infeasible
    row["uniformity_feasible"] = True
    row["status"] = "infeasible" if infeasible else "ok"
    row["reason"] = "enhanced infeasible (stand-in)" if infeasible else ""
    row["time_tables_s"] = time.perf_counter() - t0
    return row


#: Run functions by name: ``scenario -> flat metrics`` (see :func:`run_one`).
PIPELINES: dict[str, Callable[[Scenario], dict[str, Any]]] = {
    "paper": paper_pipeline,
    "stand-in": stand_in_pipeline,
    "office-day": office_day_pipeline,
}


# ---------------------------------------------------------------------- one run
def run_ident(spec: SweepSpec, run_id: int) -> dict[str, Any]:
    """Identification columns of run ``run_id``: ids, derived seeds, ``param.<name>`` values."""
    task = spec.task(run_id)
    seeds = run_seeds(spec.seed, task.layout_index)
    ident: dict[str, Any] = {
        "run_id": task.run_id,
        "combo_index": task.combo_index,
        "layout_index": task.layout_index,
        "leds_seed": seeds["leds_seed"],
        "run_seed": seeds["run_seed"],
    }
    for name, value in task.params.items():
        ident[f"param.{name}"] = value if not isinstance(value, list) else json.dumps(value)
    return ident


def run_scenario(spec: SweepSpec, run_id: int) -> tuple[Scenario, dict[str, Any]]:
    """The validated scenario of run ``run_id`` and its identification columns."""
    ident = run_ident(spec, run_id)
    overrides: dict[str, Any] = dict(spec.task(run_id).params)
    if spec.pipeline == "office-day":  # a layout of its own: grid pitch and shift, desk order
        base = spec.base_scenario().with_overrides(overrides) if overrides else spec.base_scenario()
        overrides.update(office_overrides(base, ident["leds_seed"], ident["run_seed"]))
        return spec.base_scenario().with_overrides(overrides), ident
    overrides.update({"leds.layout": "random", "leds.seed": ident["leds_seed"], "seed": ident["run_seed"]})
    positions = spec.scenario.get("leds", {}).get("positions_m")
    if positions is not None:  # explicit base layout: draw as many LEDs at random instead
        overrides["leds.positions_m"] = None
        overrides.setdefault("leds.count", len(positions))
    return spec.base_scenario().with_overrides(overrides), ident


def _one_line(err: BaseException) -> str:
    text = " ".join(str(err).split())
    return f"{type(err).__name__}: {text}"[:500]


def run_one(spec: SweepSpec, run_id: int, pipeline: Callable[[Scenario], dict] | None = None) -> dict[str, Any]:
    """Compute the row of run ``run_id`` of ``spec``.

    Parameters
    ----------
    spec : SweepSpec
    run_id : int
        0 <= run_id < spec.n_runs (``InputError`` otherwise).
    pipeline : callable, optional
        ``scenario -> flat dict``; default ``PIPELINES[spec.pipeline]`` (injection point
        for tests).

    Returns
    -------
    dict
        Identification columns (``run_id``, ``combo_index``, ``layout_index``, ``leds_seed``,
        ``run_seed``, ``param.<name>``), ``status`` ("ok" | "infeasible" | "error"),
        ``reason`` (empty when ok) and the pipeline's metric and ``time_*_s`` columns.
    """
    ident = run_ident(spec, run_id)  # validates run_id before anything else
    fn = pipeline or PIPELINES[spec.pipeline]
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        sc, _ = run_scenario(spec, run_id)
        metrics = fn(sc)
    except Exception as err:  # a failing run is a row, never an aborted sweep
        metrics = {"status": "error", "reason": _one_line(err)}
    row = dict(ident)
    row["status"] = metrics.pop("status", "ok")
    row["reason"] = metrics.pop("reason", "") or ""
    for k, v in metrics.items():
        if isinstance(v, float) and not math.isfinite(v):
            v = None  # non-finite values are stored as null
        row[k] = v
    row["time_total_s"] = time.perf_counter() - t0
    row["time_cpu_s"] = time.process_time() - c0  # CPU time of the worker process (< wall when it waited)
    return row


@functools.lru_cache(maxsize=8)
def _spec_from_json(payload: str) -> SweepSpec:
    return SweepSpec.from_json_dict(json.loads(payload))


def execute_run(payload: str, run_id: int) -> dict[str, Any]:
    """Worker entry point: ``run_one`` of a JSON-serialised spec (cached per worker)."""
    return run_one(_spec_from_json(payload), run_id)
