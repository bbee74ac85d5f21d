"""The standard fault matrix (issue 10): every fault class on every PD / LED, before and after.

:func:`fault_study` runs, for each case, the representative trajectory ("walk", person
present) and an empty room ("empty") with the fault starting at ``onset_s``, under the
paper's instantaneous controller (``before``) and the safeguarded one (``after``, the
scenario's ``[control]`` defaults), and returns one CASE per fault (docs/robustness.md):

``{"fault": kind, "target": "pd3" | "led1" | "room", "false_vacancy_pct", "false_alarm_pct",
"detection_delay_s", "flagged", "flag_class", "error_m": {mean, median, p95, max},
"compliance_pct", "energy_j"}``

* ``false_vacancy_pct``: occupied steps whose true mode has an illuminance bound but whose
  applied mode is no_user (lights dropped on an occupant), % of the occupied steps of the
  walk and of the standing-still set (``still`` positions, half in W, ``still_s`` each);
* ``false_alarm_pct``: empty-room steps reported occupied (detected), % of the empty-run
  steps after the fault was flagged (or after the onset when it was never flagged);
* ``detection_delay_s``: first flag of the faulty PD / LED after the onset (null: never);
* ``error_m``: localisation error (of the position that drives the lights) over the walk
  and the standing-still set; ``compliance_pct``, ``energy_j``: of the walk (entry to exit).
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..scenario import Fault
from .simulation import simulate
from .trajectory import TrajectoryData, generate_trajectory

__all__ = ["standard_faults", "fault_study", "CASE_KEYS"]

CASE_KEYS = ("fault", "target", "false_vacancy_pct", "false_alarm_pct", "detection_delay_s", "flagged",
             "error_m", "compliance_pct", "energy_j")


def standard_faults(n_pd: int, n_led: int, onset_s: float = 10.0, pds=None, leds=None) -> list[Fault]:
    """Every single-PD fault on every PD, every LED fault on every LED, and two ambient cases."""
    out = []
    for j in (range(n_pd) if pds is None else pds):
        out += [Fault(kind="pd_dead", target=j, start_s=onset_s),
                Fault(kind="pd_stuck", target=j, start_s=onset_s),
                Fault(kind="pd_gain", target=j, start_s=onset_s, gain_pct=20.0),
                Fault(kind="pd_gain", target=j, start_s=onset_s, gain_pct=-20.0),
                Fault(kind="pd_offset", target=j, start_s=onset_s, offset_w=2e-5),
                Fault(kind="pd_noise", target=j, start_s=onset_s, noise_factor=10.0)]
    for i in (range(n_led) if leds is None else leds):
        out += [Fault(kind="led_dead", target=i, start_s=onset_s),
                Fault(kind="led_stuck", target=i, start_s=onset_s),
                Fault(kind="led_depreciation", target=i, start_s=onset_s, output_pct=70.0, ramp_s=60.0)]
    out += [Fault(kind="ambient_ramp", start_s=onset_s, from_lx=0.0, lx=500.0, ramp_s=600.0, region="x0"),
            Fault(kind="ambient_step", start_s=onset_s, lx=200.0, region="uniform")]
    return out


def _empty(traj: TrajectoryData, seconds: float) -> TrajectoryData:
    n = int(round(seconds / traj.dt_s))
    t = np.arange(n) * traj.dt_s
    return TrajectoryData(t, np.full((n, 2), np.nan), np.full(n, "empty"), "empty", traj.dt_s)


def still_set(system, n: int, seconds: float, dt_s: float, seed: int) -> list[TrajectoryData]:
    """``n`` standing-still trajectories of ``seconds`` each: half in W (MIC), half in the
    non-activity part of I, at seeded random positions (0.1 m clear of the boundaries)."""
    reg = system.regions
    rng = np.random.default_rng(seed)
    out = []
    T = int(round(seconds / dt_s))
    while len(out) < n:
        want_w = len(out) % 2 == 0
        c, r = (reg.mic.center, reg.mic.radius - 0.1) if want_w else (reg.mec.center, reg.mec.radius - 0.1)
        ang, rad = rng.uniform(0, 2 * np.pi), r * np.sqrt(rng.uniform())
        q = c + rad * np.array([np.cos(ang), np.sin(ang)])
        L, W = reg.room
        in_w = np.hypot(*(q - reg.mic.center)) <= reg.mic.radius - 0.1
        ok_room = 0.25 <= q[0] <= L - 0.25 and 0.25 <= q[1] <= W - 0.25
        if not ok_room or in_w != want_w or (not want_w and np.hypot(*(q - reg.mic.center)) < reg.mic.radius + 0.1):
            continue
        out.append(TrajectoryData(np.arange(T) * dt_s, np.tile(q, (T, 1)), np.full(T, "still"), "still", dt_s))
    return out


def _case(system, sensing, modes, walk, empty, fault, policy, seed, still=()) -> dict:
    from ..faults import fault_label

    faults = [] if fault is None else [fault]
    rw = simulate(system, walk, sensing=sensing, modes=modes, faults=faults, policy=policy,
                  rng=np.random.default_rng(seed), fault_rng=np.random.default_rng(seed + 1))
    re = simulate(system, empty, sensing=sensing, modes=modes, faults=faults, policy=policy,
                  rng=np.random.default_rng(seed + 2), fault_rng=np.random.default_rng(seed + 3))
    rs = [simulate(system, tr, sensing=sensing, modes=modes, faults=faults, policy=policy,
                   rng=np.random.default_rng(seed + 4 + 2 * q), fault_rng=np.random.default_rng(seed + 5 + 2 * q))
          for q, tr in enumerate(still)]
    s, tl = rw.summary, rw.timeline
    n_occ, n_fv, errs = 0, 0, []
    for run in [rw] + rs:
        t2, occ = run.timeline, run.trajectory.occupied
        bounded = occ & (t2["true_mode"] != "no_user")
        n_occ += int(occ.sum())
        n_fv += int(np.count_nonzero(bounded & (t2["mode"] == "no_user")))
        e = t2["error_m"]
        errs.append(e[np.isfinite(e)])
    fv = 100.0 * n_fv / max(n_occ, 1)
    err = np.concatenate(errs)
    err_stats = ({"mean": float(err.mean()), "median": float(np.median(err)), "p95": float(np.percentile(err, 95)),
                  "max": float(err.max())} if err.size else s["error_m"])
    kind, target = ("healthy", "-") if fault is None else fault_label(fault)
    delay, flagged, cls = None, False, None
    if fault is not None and kind != "ambient_ramp" and kind != "ambient_step":
        key = "pd" if kind.startswith("pd_") else "led"
        for ev in s.get("events", []) + re.summary.get("events", []) + [e for x in rs for e in x.summary["events"]]:
            if ev.get(key) == fault.target and ev["t_s"] >= fault.start_s - 1e-9:
                d = ev["t_s"] - fault.start_s
                if delay is None or d < delay:
                    delay, cls = d, ev["class"]
                flagged = True
    # false alarms in the empty run: after the flag, or after the onset when never flagged
    t_e = empty.t_s
    t0 = 0.0 if fault is None else fault.start_s
    ev_e = [ev["t_s"] for ev in re.summary.get("events", [])
            if fault is not None and ev.get("pd" if kind.startswith("pd_") else "led") == fault.target]
    if ev_e:
        t0 = max(t0, min(ev_e))
    win = t_e >= t0
    fa = 100.0 * np.count_nonzero(re.timeline["detected"] & win) / max(int(win.sum()), 1)
    return {"fault": kind, "target": target, "false_vacancy_pct": float(fv), "false_alarm_pct": float(fa),
            "detection_delay_s": delay, "flagged": bool(flagged), "flag_class": cls,
            "error_m": err_stats, "compliance_pct": s["compliance_pct"], "energy_j": s["energy_j"],
            "walk_error_m": s["error_m"]}


def fault_study(system, faults=None, *, sensing=None, modes=None, empty_s: float = 30.0, seed: int | None = None,
                policies=("paper", "safeguarded"), progress=None, still: int = 4, still_s: float = 20.0) -> dict:
    """Run the fault matrix (module docstring).

    Parameters
    ----------
    faults : list of Fault, optional
        Default :func:`standard_faults` (every class on every PD / LED, two ambient cases).
    empty_s : float
        Length of the empty-room run, s (>= the onset + 5 s).
    seed : int, optional
        Noise seed (default from ``scenario.rng("faults-study")``).
    still, still_s : int, float
        The standing-still set: ``still`` positions (half in W), ``still_s`` seconds each.

    Returns
    -------
    dict
        ``{"after": {"healthy": CASE, "cases": [...]}, "before": {...}}`` (keys = policies
        "safeguarded" -> "after", "paper" -> "before").
    """
    from ..optimize import solve_modes
    from ..sensing import SensingModel

    sensing = SensingModel(system) if sensing is None else sensing
    modes = solve_modes(system) if modes is None else modes
    faults = standard_faults(sensing.N, sensing.M) if faults is None else list(faults)
    walk = generate_trajectory(system)
    empty = _empty(walk, empty_s)
    t_end = min(walk.t_s[-1], empty.t_s[-1])
    for k, f in enumerate(faults):
        if not 0.0 <= f.start_s <= t_end:
            raise InputError(f"--fault[{k}].start_s", f.start_s, f"must lie inside the runs [0, {t_end:g}] s")
    seed = int(system.scenario.rng("faults-study").integers(2**31)) if seed is None else int(seed)
    stills = still_set(system, still, still_s, walk.dt_s, seed) if still else []
    for k, f in enumerate(faults):
        if stills and f.start_s > stills[0].t_s[-1]:
            raise InputError(f"--fault[{k}].start_s", f.start_s, f"must lie inside the runs [0, {stills[0].t_s[-1]:g}] s")
    out = {}
    for pol in policies:
        name = "after" if pol == "safeguarded" else "before"
        res = {"policy": pol, "healthy": _case(system, sensing, modes, walk, empty, None, pol, seed, stills),
               "cases": []}
        for f in faults:
            res["cases"].append(_case(system, sensing, modes, walk, empty, f, pol, seed, stills))
            if progress is not None:
                progress(name, res["cases"][-1])
        out[name] = res
    return out


#: each safeguard and the [control] overrides that turn it off
SAFEGUARDS = {
    "vacancy hold": {"hold_s": 0.0},
    "hysteresis": {"hysteresis_m": 0.0, "hysteresis_s": 0.0},
    "fades": {"fade_up_s": 0.0, "fade_down_s": 0.0},
    "tracker": {"tracker": "none"},
    "health monitoring": {"health": False, "led_monitor": False},
    "LED output tracking": {"led_gain_tracking": False},
}


def safeguard_costs(system, *, sensing=None, modes=None, tail_s: float = 60.0, seed: int = 0) -> dict:
    """Energy cost of each safeguard on the healthy representative trajectory followed by
    ``tail_s`` seconds of empty room (so the vacancy hold shows).

    Returns ``{"paper": E, "safeguarded": E, "without": {name: E}, "cost_j": {name: E_all_on -
    E_without}}`` with each ``E = {"energy_j", "energy_all_j"}`` (J, optical; entry to exit and
    all steps).
    """
    from ..optimize import solve_modes
    from ..sensing import SensingModel

    sensing = SensingModel(system) if sensing is None else sensing
    modes = solve_modes(system) if modes is None else modes
    walk = generate_trajectory(system)
    n = int(round(tail_s / walk.dt_s))
    t = np.concatenate([walk.t_s, walk.t_s[-1] + walk.dt_s * (1 + np.arange(n))])
    xy = np.vstack([walk.xy, np.full((n, 2), np.nan)])
    tr = TrajectoryData(t, xy, np.concatenate([walk.phase, np.full(n, "empty")]), walk.kind, walk.dt_s)

    def energy(policy, control=None):
        s = simulate(system, tr, sensing=sensing, modes=modes, faults=[], policy=policy, control=control,
                     rng=np.random.default_rng(seed)).summary
        return {"energy_j": s["energy_j"], "energy_all_j": s["energy_all"]["energy_j"]}

    base = system.scenario.control
    out = {"paper": energy("paper"), "safeguarded": energy("safeguarded"), "without": {}, "cost_j": {}}
    for name, ov in SAFEGUARDS.items():
        e = energy("safeguarded", base.model_copy(update=ov))
        out["without"][name] = e
        out["cost_j"][name] = {k: out["safeguarded"][k] - e[k] for k in e}
    return out
