"""Closed-loop simulation: the controller over a trajectory, energy and quality accounting.

Per step ``k`` (time ``t_k``, step duration ``dt_k``; paper Sec. IV-C):

1. the person is at the true position ``x_k`` (or absent);
2. the sensing PDs measure Delta P (paper Eq. 7, with the sensing noise of
   :mod:`isci.sensing`) under the powers ``p_{k-1}`` currently applied;
3. the controller locates, classifies and returns ``p_k``, applied during
   ``[t_k, t_k + dt_k)`` (decision latency is neglected: the sensing rate is the step rate).

Accounting (all vectorised after the loop):

- **energy** ``E = sum_k dt_k sum_i p_{k,i}`` (J, optical), against the fixed system
  ``E_fixed = sum_k dt_k M P_fixed`` over the same steps; saving ``100 (1 - E / E_fixed)`` %.
  The window is ``"entry_to_exit"`` by default (first to last occupied step, the paper's
  "throughout the entire process, from entry to exit"); ``"all"`` also counts the empty-room
  steps before and after. Both are reported.
- **localisation error** ``|x_hat_k - x_k|`` (m) over occupied steps with a detection;
  missed detections and false alarms are counted separately.
- **true mode**: the mode rule of :mod:`isci.control` applied to the true position; mode
  accuracy and the confusion matrix compare it with the chosen mode over all steps.
- **illumination compliance**: share of occupied steps where the illuminance at the true
  position under ``p_k``, evaluated directly from paper Eq. 3 (not interpolated on the grid),
  lies in the true mode's range (uniformity ``[e_min_u, e_max_u]``, enhanced
  ``[e_min_e, e_max_e]``; no_user has no bound and counts as met).
  ``compliance_bounded_pct`` is the same share over the occupied steps that have a bound.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .controller import MODE_OF_REGION, MODES, Controller, classify_regions, mode_of_region
from ..errors import InputError
from .trajectory import TrajectoryData, generate_trajectory

__all__ = ["simulate", "account", "account_raw", "SimulationResult", "energy_summary", "timeline_json"]

#: batch sizes of the paper loop's decisions (simulate): after a mode switch, and the largest
_FIRST_BATCH, _MAX_BATCH = 8, 256

# relative tolerance on an illuminance bound (floating-point round-off only)
_BOUND_RTOL = 1e-9


@dataclass
class SimulationResult:
    """Output of :func:`simulate`.

    Attributes
    ----------
    timeline : dict of ndarray
        Per-step arrays (length T): ``t_s``, ``dt_s``, ``phase``, ``true_xy`` (T,2) m,
        ``occupied``, ``detected``, ``est_xy`` (T,2) m, ``region`` (of the estimate),
        ``mode``, ``true_region``, ``true_mode``, ``fallback``, ``powers_w`` (T,M) W,
        ``total_power_w`` W, ``error_m`` (NaN where undefined), ``illuminance_lx`` at the
        true position (NaN when absent), ``compliant``.
    summary : dict
        The JSON ``"trajectory"`` section (see :func:`simulate`).
    trajectory : TrajectoryData
    """

    timeline: dict
    summary: dict
    trajectory: TrajectoryData = field(repr=False)


def energy_summary(total_power_w, dt_s, n_leds: int, p_fixed_w: float, window=None) -> dict:
    """Energy used and saving against the fixed system over the steps of ``window``.

    Parameters
    ----------
    total_power_w : array_like (T,)
        Total optical power applied during each step, W.
    dt_s : array_like (T,)
        Duration of each step, s.
    n_leds : int
        M, number of LEDs of the fixed system.
    p_fixed_w : float
        Power of every LED in the fixed system, W.
    window : array_like (T,) bool, optional
        Steps counted (default all).

    Returns
    -------
    dict
        ``energy_j = sum dt P``, ``fixed_energy_j = sum dt M P_fixed`` (J), ``duration_s``,
        ``energy_saving_pct = 100 (1 - energy / fixed)`` (None when fixed is 0).
    """
    p = np.asarray(total_power_w, dtype=float)
    dt = np.asarray(dt_s, dtype=float)
    w = np.ones(p.shape, bool) if window is None else np.asarray(window, bool)
    e = float(np.sum(p[w] * dt[w]))
    ef = float(np.sum(dt[w]) * n_leds * p_fixed_w)
    return {"duration_s": float(np.sum(dt[w])), "energy_j": e, "fixed_energy_j": ef,
            "energy_saving_pct": (100.0 * (1.0 - e / ef)) if ef > 0 else None}


def _stats(x: np.ndarray) -> dict:
    if x.size == 0:
        return {"mean": None, "median": None, "p95": None, "max": None}
    return {"mean": float(x.mean()), "median": float(np.median(x)), "p95": float(np.percentile(x, 95)),
            "max": float(x.max())}


def _premeasure(sensing, xy, occ, mode_powers: dict, rng) -> dict | None:
    """Measurements (T, F) of every step under each mode's powers, or None (no batch API).

    The body's change tensor D (paper Eqs. 5-7) is computed once per distinct position
    (a standing person is one position) and shared by the three power vectors; the noise is
    drawn independently per mode and step.
    """
    try:
        from ..sensing import measure as _meas
    except ImportError:  # pragma: no cover - sensing layer absent (fakes in tests)
        _meas = None
    noisy = getattr(_meas, "noisy_change", None) or getattr(_meas, "_noisy", None)
    change = getattr(sensing, "change_tensor", None)
    if noisy is None or change is None or not hasattr(_meas, "signed_change"):
        batch = getattr(sensing, "measure_batch", None)
        if batch is None:
            return None
        xy_or_nan = np.where(occ[:, None], xy, np.nan)
        return {m: np.asarray(batch(xy_or_nan, p, rng)) for m, p in mode_powers.items()}
    T = len(xy)
    D = np.zeros((T, sensing.M, sensing.N))  # (T, M, N) W/W: 824 x 8 x 8 x 8 B = 0.4 MB
    if occ.any():
        uniq, inv = np.unique(xy[occ], axis=0, return_inverse=True)
        D[occ] = change(uniq)[inv.reshape(-1)]
    return {m: noisy(sensing, _meas.signed_change(sensing, D, p), p, rng) for m, p in mode_powers.items()}


def simulate(system, trajectory: TrajectoryData | None = None, *, rng: np.random.Generator | None = None,
             sensing=None, modes: dict | None = None, energy_window: str = "entry_to_exit",
             faults: list | None = None, policy: str | None = None, control=None,
             fault_rng: np.random.Generator | None = None) -> SimulationResult:
    """Run the adaptive controller over a trajectory.

    Parameters
    ----------
    system : isci.system.System
    trajectory : TrajectoryData, optional
        Default: :func:`isci.control.trajectory.generate_trajectory` from ``scenario.rng("trajectory")``.
    rng : numpy.random.Generator, optional
        Measurement noise; default ``scenario.rng("noise")``.
    sensing : isci.sensing.SensingModel, optional
        Built from ``system`` when omitted (the expensive part; pass it to reuse).
    modes : dict, optional
        ``solve_modes(system)`` result; solved when omitted.
    energy_window : {"entry_to_exit", "all"}
        Steps counted in ``energy_j`` / ``energy_saving_pct`` (both are reported in
        ``energy_all``/``energy_entry_to_exit``).
    faults : list of isci.scenario.Fault, optional
        Faults and disturbances (issue 10); default the scenario's ``[[faults]]``.
    policy : {"paper", "safeguarded"}, optional
        Controller; default ``scenario.control.policy``. Without faults the paper policy
        runs the paper loop below unchanged; otherwise the loop runs on raw PD readings
        (:mod:`isci.control.raw_loop`).
    control : isci.scenario.Control, optional
        Safeguard settings; default ``scenario.control``.
    fault_rng : numpy.random.Generator, optional
        Extra-noise draws of the fault models; default ``scenario.rng("faults")``.

    Returns
    -------
    SimulationResult
        ``summary`` holds ``steps``, ``duration_s``, ``energy_j``, ``fixed_energy_j``,
        ``energy_saving_pct``, ``error_m`` {mean, median, p95, max}, ``mode_accuracy_pct``,
        ``compliance_pct`` (the issue's fields) plus ``kind``, ``dt_s``, ``occupied_steps``,
        ``energy_window``, ``energy_all``, ``energy_entry_to_exit``, ``located_steps``,
        ``missed_detections``, ``false_alarms``, ``confusion`` {true: {chosen: steps}},
        ``mode_time_s``, ``compliance_bounded_pct``, ``fallback_steps``; on the raw-reading
        loop also ``policy``, ``faults`` (one line per fault), ``events`` (flags raised:
        ``{"pd" | "led": index, "class", "t_s"}``), ``false_vacancy_steps`` (occupied steps with
        a bounded true mode at no_user) and ``present_steps``.
    """
    if energy_window not in ("entry_to_exit", "all"):
        raise InputError("energy_window", energy_window, "must be 'entry_to_exit' or 'all'")
    sc = system.scenario
    traj = generate_trajectory(system) if trajectory is None else trajectory
    rng = sc.rng("noise") if rng is None else rng
    if sensing is None:
        from ..sensing import SensingModel

        sensing = SensingModel(system)
    if modes is None:
        from ..optimize import solve_modes

        modes = solve_modes(system)
    faults = list(sc.faults) if faults is None else list(faults)
    policy = sc.control.policy if policy is None else policy
    if policy not in ("paper", "safeguarded"):
        raise InputError("control.policy", policy, "must be 'paper' or 'safeguarded'")
    if faults or policy != "paper":
        return _simulate_raw(system, traj, sensing, modes, faults, policy, rng, control, fault_rng, energy_window)
    ctl = Controller(system, sensing, modes)

    T, M = len(traj), system.n_leds
    occ = traj.occupied
    xy = traj.xy
    detected = np.zeros(T, bool)
    est = np.full((T, 2), np.nan)
    mode_idx = np.zeros(T, np.int8)
    region = np.empty(T, dtype="<U12")
    fallback = np.zeros(T, bool)
    code = {m: i for i, m in enumerate(MODES)}
    # -------------------------------------------------------------- measurements
    # The measurement at step k depends on the powers in force, i.e. on the previous decision,
    # which is one of the three mode vectors. With a batch simulator the measurements of every
    # step under each mode's powers are drawn up front (3 batched calls, (T, F) each) and the
    # loop picks the one of the mode in force; the unused draws are discarded, so each used
    # measurement is still one independent noisy sample under the powers actually applied.
    pre = _premeasure(sensing, xy, occ, {m: ctl.mode_powers(m) for m in MODES}, rng)
    # -------------------------------------------------------------- the closed loop (sequential:
    # each decision sets the powers of the next measurement)
    if pre is not None:
        # The decisions in batches (Controller.decide: row k is what Controller.step returns for
        # pre[mode][k]) under the mode in force: a batch runs from the current step until the
        # first decision that switches the mode; the rest of that batch is discarded and the
        # next batch starts at the following step under the new mode. Batches start at 8 steps
        # after a switch and double while the mode holds (up to 256): few wasted decisions at
        # the switches, few calls while it holds.
        k, cur, n = 0, code[ctl.mode], _FIRST_BATCH
        while k < T:
            e = min(T, k + n)
            det_b, est_b, reg_b = ctl.decide(pre[MODES[cur]][k:e], MODES[cur])
            nxt_b = np.array([code[MODE_OF_REGION[r]] for r in reg_b.tolist()], np.int8)
            sw = np.flatnonzero(nxt_b != cur)
            j = e - k if sw.size == 0 else int(sw[0]) + 1  # steps k .. k + j - 1 decided under cur
            detected[k:k + j], est[k:k + j], region[k:k + j], mode_idx[k:k + j] = \
                det_b[:j], est_b[:j], reg_b[:j], nxt_b[:j]
            k += j
            if sw.size:
                cur, n = int(nxt_b[j - 1]), _FIRST_BATCH
            else:
                n = min(2 * n, _MAX_BATCH)
        ctl.mode = MODES[cur]
        fallback[:] = np.array([ctl._fallback[m] for m in MODES])[mode_idx]
    else:
        for k in range(T):
            meas = sensing.measure(xy[k] if occ[k] else None, ctl.powers_w, rng)
            d = ctl.step(meas)
            detected[k] = d.detected
            est[k] = d.estimate_xy
            mode_idx[k] = code[d.mode]
            region[k] = d.region
            fallback[k] = d.fallback

    mode = np.asarray(MODES)[mode_idx]
    powers = np.stack([ctl.mode_powers(m) for m in MODES])[mode_idx]  # (T, M) W
    summary, timeline = _account(system, traj, detected, est, region, mode, fallback, powers, energy_window)
    return SimulationResult(timeline=timeline, summary=summary, trajectory=traj)


def account(system, traj: TrajectoryData, *, detected, est_xy, mode, region, fallback, powers_w,
            energy_window: str = "entry_to_exit", ambient_lx=None) -> SimulationResult:
    """Energy and quality accounting of a closed-loop run, for any loop that produced the
    decisions (:func:`simulate`, or a run over an MQTT broker, :mod:`isci.live`).

    Parameters
    ----------
    system : isci.system.System
    traj : TrajectoryData
        The true trajectory (T steps).
    detected : (T,) bool
    est_xy : (T, 2) m, NaN where not detected
    mode, region : (T,) str
        Chosen mode and region of the estimate per step.
    fallback : (T,) bool
    powers_w : (T, M) W
        Powers applied during each step (the decision of that step).
    energy_window : {"entry_to_exit", "all"}
    ambient_lx : (T,) lx, optional
        Extra illuminance at the true position (ambient-light faults).
    """
    if energy_window not in ("entry_to_exit", "all"):
        raise InputError("energy_window", energy_window, "must be 'entry_to_exit' or 'all'")
    summary, timeline = _account(system, traj, np.asarray(detected, bool), np.asarray(est_xy, float),
                                 np.asarray(region, dtype=str), np.asarray(mode, dtype=str),
                                 np.asarray(fallback, bool), np.asarray(powers_w, float), energy_window,
                                 ambient_lx)
    return SimulationResult(timeline=timeline, summary=summary, trajectory=traj)


def _account(system, traj, detected, est, region, mode, fallback, powers, energy_window, ambient_lx=None):
    """Energy, error, mode and compliance accounting of a run (module docstring), vectorised.

    ``powers`` (T, M) W are the LEDs' optical outputs during each step; ``ambient_lx`` (T,)
    extra illuminance at the true position (faults), lx.
    """
    sc = system.scenario
    T, M = len(traj), system.n_leds
    occ, xy = traj.occupied, traj.xy
    total = powers.sum(axis=1)
    true_region = classify_regions(system.regions, np.where(occ[:, None], xy, np.nan))
    true_mode = mode_of_region(true_region)
    dt = traj.durations_s

    err = np.full(T, np.nan)
    located = occ & detected
    err[located] = np.hypot(*(est[located] - xy[located]).T)

    illum = np.full(T, np.nan)
    if occ.any():
        rx = np.column_stack([xy[occ], np.full(int(occ.sum()), sc.room.receiver_z_m)])
        e_w = system.illuminance_per_watt_at(rx)  # (T_occ, M) lx/W (Eq. 3 or the luminaire photometry)
        illum[occ] = np.einsum("tm,tm->t", e_w, powers[occ])
    if ambient_lx is not None:
        illum[occ] += ambient_lx[occ]
    mb = sc.modes
    lo = np.select([true_mode == "uniformity", true_mode == "enhanced"], [mb.e_min_u, mb.e_min_e], -np.inf)
    hi = np.select([true_mode == "uniformity", true_mode == "enhanced"], [mb.e_max_u, mb.e_max_e], np.inf)
    with np.errstate(invalid="ignore"):
        compliant = occ & (illum >= lo * (1 - _BOUND_RTOL)) & (illum <= hi * (1 + _BOUND_RTOL))
    bounded = occ & (true_mode != "no_user")

    idx = np.flatnonzero(occ)
    win_e2e = np.zeros(T, bool)
    if idx.size:
        win_e2e[idx[0]: idx[-1] + 1] = True
    else:
        win_e2e[:] = True
    p_fixed = sc.leds.p_fixed_w
    e_all = energy_summary(total, dt, M, p_fixed)
    e_e2e = energy_summary(total, dt, M, p_fixed, win_e2e)
    chosen = e_e2e if energy_window == "entry_to_exit" else e_all

    confusion = {tm: {cm: int(np.count_nonzero((true_mode == tm) & (mode == cm))) for cm in MODES} for tm in MODES}
    n_occ = int(occ.sum())
    summary = {
        "kind": traj.kind,
        "steps": int(T),
        "duration_s": float(dt.sum()),
        "dt_s": float(traj.dt_s),
        "occupied_steps": n_occ,
        "energy_window": energy_window,
        "energy_j": chosen["energy_j"],
        "fixed_energy_j": chosen["fixed_energy_j"],
        "energy_saving_pct": chosen["energy_saving_pct"],
        "energy_all": e_all,
        "energy_entry_to_exit": e_e2e,
        "error_m": _stats(err[located]),
        "located_steps": int(located.sum()),
        "missed_detections": int(np.count_nonzero(occ & ~detected)),
        "false_alarms": int(np.count_nonzero(~occ & detected)),
        "mode_accuracy_pct": float(100.0 * np.mean(mode == true_mode)) if T else None,
        "confusion": confusion,
        "mode_time_s": {m: float(dt[mode == m].sum()) for m in MODES},
        "compliance_pct": float(100.0 * compliant[occ].mean()) if n_occ else None,
        "compliance_bounded_pct": float(100.0 * compliant[bounded].mean()) if bounded.any() else None,
        "fallback_steps": int(fallback.sum()),
    }
    timeline = {
        "t_s": traj.t_s, "dt_s": dt, "phase": traj.phase, "true_xy": xy, "occupied": occ,
        "detected": detected, "est_xy": est, "region": region, "mode": mode,
        "true_region": true_region, "true_mode": true_mode, "fallback": fallback,
        "powers_w": powers, "total_power_w": total, "error_m": err, "illuminance_lx": illum,
        "compliant": compliant,
    }
    return summary, timeline


def _simulate_raw(system, traj, sensing, modes, faults, policy, rng, control, fault_rng, energy_window):
    """The loop on raw PD readings with faults (:mod:`isci.control.raw_loop`) and its accounting."""
    from ..faults import FaultSet
    from .raw_loop import run_raw_loop

    sc = system.scenario
    fs = FaultSet(faults, sensing, traj.t_s, sc.rng("faults") if fault_rng is None else fault_rng)
    out = run_raw_loop(system, traj, sensing, modes, fs, policy, rng, control)
    res = account_raw(system, traj, out, fs, policy, energy_window)
    res.controller = out["controller"]
    return res


def account_raw(system, traj: TrajectoryData, out: dict, fault_set, policy: str,
                energy_window: str = "entry_to_exit") -> SimulationResult:
    """Accounting of a raw-reading loop (``simulate`` with faults or the safeguarded policy),
    for any loop that produced the per-step arrays of :func:`isci.control.raw_loop.run_raw_loop`
    (``detected``, ``present``, ``est_xy``, ``fix_xy``, ``region``, ``mode``, ``fallback``,
    ``commanded_w``, ``powers_w`` = actual LED outputs (T, M) W, ``excluded_pds``,
    ``flagged_leds``, ``events``): the in-process loop, or a run over an MQTT broker
    (:mod:`isci.live`)."""
    from ..faults import fault_label

    if energy_window not in ("entry_to_exit", "all"):
        raise InputError("energy_window", energy_window, "must be 'entry_to_exit' or 'all'")
    fs = fault_set
    faults = fs.faults
    amb = fs.ambient_lx_at(np.where(traj.occupied[:, None], traj.xy, np.nan)) if fs._amb else None
    summary, timeline = _account(system, traj, out["detected"], out["est_xy"], out["region"], out["mode"],
                                 out["fallback"], out["powers_w"], energy_window, amb)
    occ = traj.occupied
    bounded = occ & (timeline["true_mode"] != "no_user")
    summary["policy"] = policy
    summary["faults"] = [" ".join(fault_label(f)) + f" @ {f.start_s:g} s" for f in faults]
    summary["events"] = out["events"]
    summary["false_vacancy_steps"] = int(np.count_nonzero(bounded & (out["mode"] == "no_user")))
    summary["present_steps"] = int(out["present"].sum())
    timeline.update({"present": out["present"], "fix_xy": out["fix_xy"], "commanded_w": out["commanded_w"],
                     "excluded_pds": out["excluded_pds"], "flagged_leds": out["flagged_leds"]})
    return SimulationResult(timeline=timeline, summary=summary, trajectory=traj)


def _col(a) -> list:
    """JSON column: floats rounded to 1e-6, NaN -> None."""
    a = np.asarray(a)
    if a.dtype.kind == "f":
        r = np.round(a, 6)
        return [None if not np.isfinite(v) else float(v) for v in r]
    if a.dtype.kind == "b":
        return [bool(v) for v in a]
    return [str(v) for v in a]


def timeline_json(timeline: dict) -> dict:
    """Column-oriented JSON of the per-step timeline (units in the key names; null = undefined).

    Keys: ``t_s``, ``phase``, ``true_x_m``, ``true_y_m`` (null when nobody is in the room),
    ``detected``, ``est_x_m``, ``est_y_m`` (null when not detected), ``region`` (of the
    estimate), ``mode``, ``true_mode``, ``fallback``, ``total_power_w``, ``error_m``,
    ``illuminance_lx`` (at the true position), ``compliant``.
    """
    tl = timeline
    return {
        "t_s": _col(tl["t_s"]), "phase": _col(tl["phase"]),
        "true_x_m": _col(tl["true_xy"][:, 0]), "true_y_m": _col(tl["true_xy"][:, 1]),
        "detected": _col(tl["detected"]),
        "est_x_m": _col(tl["est_xy"][:, 0]), "est_y_m": _col(tl["est_xy"][:, 1]),
        "region": _col(tl["region"]), "mode": _col(tl["mode"]), "true_mode": _col(tl["true_mode"]),
        "fallback": _col(tl["fallback"]), "total_power_w": _col(tl["total_power_w"]),
        "error_m": _col(tl["error_m"]), "illuminance_lx": _col(tl["illuminance_lx"]),
        "compliant": _col(tl["compliant"]),
    }
