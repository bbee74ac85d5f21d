r"""Several occupants (issue 11): walkers, multi-target tracker, multi-occupant closed loop.

Trajectories (``[occupants]``)
------------------------------
``kind = "rwp"``: ``walkers`` people, each with its own generator (``occupants.seeds[k]``
or the scenario stream ``"walker<k>"``). Walker k enters through the door
(:func:`isci.control.trajectory.door_point`) at a time uniform in ``[0, enter_window_s]``,
walks at ``speed_m_s`` to random waypoints (half the body's larger side from the walls);
with probability ``sit_probability`` a waypoint is its desk (walker k: desk ``k mod
len(desks_m)``; default four desks on a ring of 0.85 MIC radii in the activity area) where it sits for a time uniform in ``[sit_min_s,
sit_max_s]`` (seated body: ``sit_*`` sizes), otherwise it pauses standing for up to
``pause_max_s``. After ``stay_min_s`` it walks back to the door and leaves. Bodies may pass
through one another (no collision avoidance; the joint model handles overlapping bodies).
``kind = "csv"``: rows ``t_s, id, x_m, y_m[, posture]``, one per person present at t.

Tracker (global nearest neighbour)
----------------------------------
Constant-velocity alpha-beta tracks. Each step the estimates are assigned to the tracks'
predictions by the Hungarian algorithm on the distance (gate ``gate_m``); an assigned track
is corrected (alpha = 0.7, beta = 0.3), an unassigned estimate starts a tentative track,
``confirm_hits`` consecutive hits confirm it, ``delete_misses`` consecutive misses delete
it (a confirmed track coasts on its prediction meanwhile). Identity is the track id.

Closed loop
-----------
Per step: the joint change tensor of the true bodies (exact, cached per configuration)
is measured under the powers in force; the :class:`isci.sensing.multi.MultiLocalizer`
counts and locates, starting from the previous fix (:meth:`MultiLocalizer.locate_from`,
the short history; every 5th step cold); the tracker updates; the controller sets the powers from the
confirmed tracks: ``union`` (the union of the region constraints,
:mod:`isci.optimize.zones`) or ``personal`` (personal zones). For comparison the same
trajectory is also run with the paper's single-user controller
(:class:`isci.control.controller.Controller` fed with the same physics) and fixed power.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

from ..errors import InputError
from ..physics.channel import los_gain
from ..physics.photometry import illuminance_per_watt
from .controller import Controller
from .trajectory import door_point

__all__ = ["MultiTrajectory", "generate_walkers", "load_csv_occupants", "Tracker", "simulate_occupants",
           "multi_occupant_study"]


# ---------------------------------------------------------------------------- trajectories
@dataclass
class MultiTrajectory:
    """Positions of several people over time.

    Attributes
    ----------
    t_s : (T,) s; xy : (T, P, 2) m, NaN = person p absent; sitting : (T, P) bool; ids : (P,) str.
    """

    t_s: np.ndarray
    xy: np.ndarray
    sitting: np.ndarray
    ids: list
    dt_s: float
    kind: str = "rwp"

    @property
    def present(self) -> np.ndarray:
        return np.isfinite(self.xy).all(axis=2)

    def __len__(self) -> int:
        return len(self.t_s)


def _desks(sc, system) -> np.ndarray:
    o = sc.occupants
    if o.desks_m:
        return np.asarray(o.desks_m, float)
    c = np.asarray(system.regions.mic.center, float)
    r = float(system.regions.mic.radius) * 0.85  # four desks on a ring inside W, ~1.2 r apart
    L, W = sc.room.length_m, sc.room.width_m
    m = 0.5 * max(o.sit_width_m, o.sit_depth_m) + 0.05
    d = c + r * np.array([[1, 0], [0, 1], [-1, 0], [0, -1]], float)
    return np.clip(d, [m, m], [L - m, W - m])


def generate_walkers(system, walkers: int | None = None) -> MultiTrajectory:
    """The ``[occupants]`` random-waypoint walkers (see module docstring)."""
    sc = system.scenario
    o = sc.occupants
    n = o.walkers if walkers is None else int(walkers)
    if n < 1 or n > 16:
        raise InputError("occupants.walkers", n, "must be an integer in [1, 16]")
    dt = o.dt_s
    T = int(math.floor(o.duration_s / dt + 1e-9))
    t = np.arange(T) * dt
    xy = np.full((T, n, 2), np.nan)
    sit = np.zeros((T, n), bool)
    L, W = sc.room.length_m, sc.room.width_m
    mg = 0.5 * max(sc.user.width_m, sc.user.depth_m)
    lo, hi = np.array([mg, mg]), np.array([L - mg, W - mg])
    door = door_point(sc)
    desks = _desks(sc, system)
    for k in range(n):
        rng = np.random.default_rng(o.seeds[k]) if o.seeds is not None else sc.rng(f"walker{k}")
        knots_t, knots_p, knots_s = [], [], []
        now = float(rng.uniform(0.0, o.enter_window_s))
        here = door.copy()
        knots_t.append(now)
        knots_p.append(here)
        knots_s.append(False)
        leave_at = now + o.stay_min_s
        while now < leave_at and now < o.duration_s:
            if rng.random() < o.sit_probability:
                wp = desks[k % len(desks)]  # each walker has its own desk
                dwell = float(rng.uniform(o.sit_min_s, o.sit_max_s))
                seated = True
            else:
                wp = lo + rng.random(2) * (hi - lo)
                dwell = float(rng.uniform(0.0, o.pause_max_s))
                seated = False
            now += float(np.hypot(*(wp - here))) / o.speed_m_s
            knots_t.append(now)
            knots_p.append(wp)
            knots_s.append(False)
            now += dwell
            knots_t.append(now)
            knots_p.append(wp)
            knots_s.append(seated)
            here = wp
        now += float(np.hypot(*(door - here))) / o.speed_m_s
        knots_t.append(now)
        knots_p.append(door)
        knots_s.append(False)
        kt = np.asarray(knots_t)
        kp = np.asarray(knots_p)
        inside = (t >= kt[0]) & (t <= kt[-1])
        xy[inside, k, 0] = np.interp(t[inside], kt, kp[:, 0])
        xy[inside, k, 1] = np.interp(t[inside], kt, kp[:, 1])
        seg = np.clip(np.searchsorted(kt, t, side="right"), 1, len(kt) - 1)
        sit[:, k] = inside & np.asarray(knots_s)[seg]  # the knot ending a dwell carries the posture
    return MultiTrajectory(t, xy, sit, [f"w{k}" for k in range(n)], dt, "rwp")


def load_csv_occupants(path, room=None, dt_s: float | None = None) -> MultiTrajectory:
    """Read ``t_s, id, x_m, y_m[, posture]`` rows (posture ``standing`` | ``sitting``).

    A person is present at the times listed for its id. A duplicated id at one time, a
    non-finite value or a position off the floor plan raises InputError.
    """
    p = Path(path)
    field = "occupants.csv_path"
    if not p.is_file():
        raise InputError(field, str(path), "file not found")
    rows = list(csv.reader(p.read_text().splitlines()))
    recs = []
    for k, row in enumerate(rows):
        if not row or all(not c.strip() for c in row):
            continue
        cells = [c.strip() for c in row]
        try:
            t, pid, x, y = float(cells[0]), cells[1], float(cells[2]), float(cells[3])
        except (ValueError, IndexError):
            if k == 0:
                continue
            raise InputError(f"{field}[row {k + 1}]", ",".join(row), "must be t,id,x,y[,posture]") from None
        posture = cells[4] if len(cells) > 4 and cells[4] else "standing"
        if posture not in ("standing", "sitting"):
            raise InputError(f"{field}[row {k + 1}]", posture, "posture must be 'standing' or 'sitting'")
        if not all(math.isfinite(v) for v in (t, x, y)) or not pid:
            raise InputError(f"{field}[row {k + 1}]", ",".join(row), "t, x, y must be finite and id non-empty")
        if room is not None and not (0 <= x <= room.length_m and 0 <= y <= room.width_m):
            raise InputError(f"{field}[row {k + 1}]", (x, y),
                             f"position must lie inside the room [0, {room.length_m}] x [0, {room.width_m}] m")
        recs.append((t, pid, x, y, posture == "sitting"))
    if not recs:
        raise InputError(field, str(path), "has no t,id,x,y rows")
    times = np.unique([r[0] for r in recs])
    ids = sorted({r[1] for r in recs})
    ti = {v: i for i, v in enumerate(times)}
    pi = {v: i for i, v in enumerate(ids)}
    xy = np.full((len(times), len(ids), 2), np.nan)
    sit = np.zeros((len(times), len(ids)), bool)
    for t, pid, x, y, s in recs:
        a, b = ti[t], pi[pid]
        if np.isfinite(xy[a, b, 0]):
            raise InputError(field, f"id {pid} at t = {t} s", "duplicated id at one time")
        xy[a, b] = (x, y)
        sit[a, b] = s
    if dt_s is None:
        dt_s = float(np.median(np.diff(times))) if len(times) > 1 else 1.0
    return MultiTrajectory(times, xy, sit, ids, float(dt_s), "csv")


# ---------------------------------------------------------------------------- tracker
@dataclass
class _Track:
    id: int
    pos: np.ndarray
    vel: np.ndarray
    hits: int = 1
    misses: int = 0
    confirmed: bool = False


class Tracker:
    """Global-nearest-neighbour multi-target tracker (see module docstring)."""

    def __init__(self, gate_m: float = 1.0, confirm_hits: int = 2, delete_misses: int = 3, alpha: float = 0.7,
                 beta: float = 0.3):
        self.gate = float(gate_m)
        self.confirm = int(confirm_hits)
        self.delete = int(delete_misses)
        self.alpha, self.beta = float(alpha), float(beta)
        self.tracks: list[_Track] = []
        self._next = 0

    def update(self, est_xy, dt: float):
        """Associate estimates (n, 2) m; return (ids (c,), positions (c, 2)) of the confirmed tracks."""
        Z = np.asarray(est_xy, float).reshape(-1, 2)
        pred = np.array([t.pos + t.vel * dt for t in self.tracks]).reshape(-1, 2)
        assigned_t, assigned_z = np.zeros(len(pred), bool), np.zeros(len(Z), bool)
        if len(pred) and len(Z):
            Dm = np.hypot(pred[:, None, 0] - Z[None, :, 0], pred[:, None, 1] - Z[None, :, 1])
            r, c = linear_sum_assignment(np.where(Dm <= self.gate, Dm, 1e6))
            for a, b in zip(r, c):
                if Dm[a, b] <= self.gate:
                    tr = self.tracks[a]
                    res = Z[b] - pred[a]
                    tr.pos = pred[a] + self.alpha * res
                    tr.vel = tr.vel + self.beta * res / max(dt, 1e-9)
                    tr.hits += 1
                    tr.misses = 0
                    if tr.hits >= self.confirm:
                        tr.confirmed = True
                    assigned_t[a] = assigned_z[b] = True
        for a, tr in enumerate(self.tracks):
            if not assigned_t[a]:
                tr.pos = pred[a]
                tr.vel = 0.5 * tr.vel
                tr.misses += 1
                tr.hits = 0 if not tr.confirmed else tr.hits
        self.tracks = [t for t in self.tracks if t.misses < (self.delete if t.confirmed else 1)]
        for b in np.flatnonzero(~assigned_z):
            self.tracks.append(_Track(self._next, Z[b].copy(), np.zeros(2), confirmed=self.confirm <= 1))
            self._next += 1
        conf = [t for t in self.tracks if t.confirmed]
        return np.array([t.id for t in conf], int), np.array([t.pos for t in conf]).reshape(-1, 2)


# ---------------------------------------------------------------------------- closed loop
#: every _RECHECK-th step the estimator starts cold (no history), so a wrong configuration
#: that still explains the measurement cannot persist for more than _RECHECK steps
_RECHECK = 5

def _region_needs(system, xy, margin: float):
    """(someone in I \\ W, someone in W) for estimates (n, 2), widening each edge by ``margin``."""
    reg = system.regions
    L, W = reg.room
    mec, mic = reg.mec, reg.mic
    na = act = False
    for x, y in np.asarray(xy, float).reshape(-1, 2):
        if not (-margin <= x <= L + margin and -margin <= y <= W + margin):
            continue
        dm = math.hypot(x - mec.center[0], y - mec.center[1])
        dw = math.hypot(x - mic.center[0], y - mic.center[1])
        if dw <= mic.radius + margin:
            act = True
        if dm <= mec.radius + margin and dw > mic.radius - margin:
            na = True
    return na, act


def _true_bounds(system, xy, mode: str):
    """Illuminance bounds (lo, hi) lx and SNR flag of occupants at true positions (n, 2)."""
    sc = system.scenario
    md, o = sc.modes, sc.occupants
    reg = system.regions
    n = len(xy)
    lo, hi, snr = np.full(n, -np.inf), np.full(n, np.inf), np.zeros(n, bool)
    if n == 0:
        return lo, hi, snr
    in_i = reg.in_receiving(xy)
    in_w = reg.in_activity(xy) & in_i
    if mode == "personal":
        lo[:] = o.zone_task_lx
        hi[:] = o.zone_max_lx
        snr[:] = o.zone_vlc
        return lo, hi, snr
    lo[in_i] = md.e_min_u
    hi[in_i] = md.e_max_u
    lo[in_w] = md.e_min_e
    hi[in_w] = md.e_max_e
    snr[in_w] = True
    return lo, hi, snr


@dataclass
class OccupantRun:
    """One closed-loop run: per-step arrays and the JSON summary."""

    summary: dict
    est_ids: list = field(repr=False, default_factory=list)
    est_xy: list = field(repr=False, default_factory=list)
    count: np.ndarray = field(repr=False, default=None)
    total_power_w: np.ndarray = field(repr=False, default=None)


def _measure_cache(joint, traj):
    """Joint change tensors D (T, M, N) of the true bodies, one exact evaluation per distinct configuration."""
    m = joint.model
    T = len(traj)
    out = np.zeros((T, m.M, m.N))
    cache: dict = {}
    pres = traj.present
    for k in range(T):
        idx = np.flatnonzero(pres[k])
        if idx.size == 0:
            continue
        X = traj.xy[k, idx]
        post = ["sitting" if s else "standing" for s in traj.sitting[k, idx]]
        key = (np.round(X, 9).tobytes(), tuple(post))
        D = cache.get(key)
        if D is None:
            D = joint.change_tensor(X, post)
            cache[key] = D
        out[k] = D
    return out


def simulate_occupants(system, traj: MultiTrajectory, control: str, model, D=None, rng=None,
                       union=None, zones=None) -> OccupantRun:
    """Run one controller over a multi-occupant trajectory.

    Parameters
    ----------
    control : {"union", "personal", "single", "fixed"}
        ``single``: the paper's single-user controller (:class:`Controller`) on the same
        physics; ``fixed``: every LED at ``p_fixed_w``.
    model : SensingModel; D : (T, M, N) joint change tensors (computed when omitted).
    """
    from ..optimize import solve_modes
    from ..optimize.zones import PersonalZones, union_modes
    from ..sensing.measure import noisy_change, signed_change
    from ..sensing.multi import JointModel, MultiLocalizer, gospa

    sc = system.scenario
    o = sc.occupants
    if control not in ("union", "personal", "single", "fixed"):
        raise InputError("occupants.control", control, "must be 'union', 'personal', 'single' or 'fixed'")
    rng = sc.rng(f"occupants-noise-{control}") if rng is None else rng
    if D is None:
        D = _measure_cache(JointModel(model), traj)
    T = len(traj)
    M = system.n_leds
    powers = np.zeros((T, M))
    count = np.zeros(T, int)
    est_ids, est_xy = [], []
    fallback = np.zeros(T, bool)
    tracker = Tracker(o.gate_m, o.confirm_hits, o.delete_misses)
    locs: dict = {}
    sitting = bool(traj.sitting.any())  # seated fingerprints join the dictionary when anyone sits
    prev_idx = np.zeros(0, int)  # short history: the previous fix seeds the next one

    def localizer(p):
        key = p.tobytes()
        loc = locs.get(key)
        if loc is None:
            loc = MultiLocalizer(model, p, sitting=sitting)
            locs[key] = loc
            if len(locs) > 64:
                locs.pop(next(iter(locs)))
        return loc

    if control == "union":
        union = union or union_modes(system)
        p_cur = union[(False, False)].powers_w
    elif control == "personal":
        zones = zones or PersonalZones(system)
        p_cur = zones.powers(np.zeros((0, 2))).powers_w
    elif control == "single":
        ctl = Controller(system, model, solve_modes(system))
        p_cur = ctl.powers_w
    else:
        p_cur = np.full(M, sc.leds.p_fixed_w)
    for k in range(T):
        if control == "fixed":
            powers[k] = p_cur
            count[k] = -1
            est_ids.append(np.zeros(0, int))
            est_xy.append(np.zeros((0, 2)))
            continue
        meas = noisy_change(model, signed_change(model, D[k][None], p_cur), p_cur, rng)[0]
        if control == "single":
            d = ctl.step(meas)
            p_cur = d.powers_w
            fallback[k] = d.fallback
            est = d.estimate_xy[None] if d.detected else np.zeros((0, 2))
            ids = np.zeros(len(est), int)
            pos = est
        else:
            loc = localizer(p_cur)
            cold = prev_idx.size == 0 or k % _RECHECK == 0
            res = loc.locate(meas) if cold else loc.locate_from(meas, prev_idx)
            prev_idx = res.index[0, : res.count[0]]
            ids, pos = tracker.update(res.positions(0), traj.dt_s)
            if control == "union":
                r = union[_region_needs(system, pos, o.region_margin_m)]
            else:
                r = zones.powers(pos)
            p_cur = r.powers_w
            fallback[k] = r.fallback
        powers[k] = p_cur
        count[k] = len(pos)
        est_ids.append(ids)
        est_xy.append(pos)
    return _account(system, traj, control, powers, count, est_ids, est_xy, fallback)


def _account(system, traj, control, powers, count, est_ids, est_xy, fallback) -> OccupantRun:
    from ..sensing.multi import gospa

    sc = system.scenario
    o = sc.occupants
    T, P = traj.present.shape
    dt = np.diff(traj.t_s, append=traj.t_s[-1] + traj.dt_s)
    total = powers.sum(axis=1)
    pres = traj.present
    n_true = pres.sum(axis=1)
    occ = n_true > 0
    # illuminance and received power at every true position (desk height), under the applied powers
    z = sc.room.receiver_z_m
    met = np.full((T, P), np.nan)
    snr_met = np.full((T, P), np.nan)
    r = sc.receiver
    for p_ in range(P):
        ks = np.flatnonzero(pres[:, p_])
        if ks.size == 0:
            continue
        rx = np.column_stack([traj.xy[ks, p_], np.full(ks.size, z)])
        E = np.einsum("tm,tm->t", illuminance_per_watt(system.led_xyz, rx, sc.leds.m, sc.leds.intensity_per_watt_cd),
                      powers[ks])
        H = los_gain(system.led_xyz, rx, sc.leds.m, r.area_m2, math.radians(r.fov_deg), r.refractive_index,
                     r.filter_gain)
        pr = np.einsum("tm,tm->t", np.asarray(H).reshape(len(ks), -1), powers[ks])
        mode = control if control in ("personal",) else "union"
        lo, hi, need_snr = _true_bounds(system, traj.xy[ks, p_], mode)
        bounded = np.isfinite(lo)
        ok = (E >= lo * (1 - 1e-9)) & (E <= hi * (1 + 1e-9))
        met[ks, p_] = np.where(bounded, ok, np.nan)
        snr_ok = pr >= system.required_received_power_w * (1 - 1e-9)
        snr_met[ks, p_] = np.where(need_snr, snr_ok, np.nan)
    # the union rule's promise: when someone is in W, I \ W is capped at E_max_e, not E_max_u
    strict = met.copy()
    if control != "personal":
        md = sc.modes
        in_w_any = np.zeros(T, bool)
        for p_ in range(P):
            ks = np.flatnonzero(pres[:, p_])
            if ks.size:
                in_w_any[ks] |= system.regions.in_activity(traj.xy[ks, p_]) & system.regions.in_receiving(
                    traj.xy[ks, p_])
        for p_ in range(P):
            ks = np.flatnonzero(pres[:, p_] & in_w_any)
            if ks.size == 0:
                continue
            xy_ = traj.xy[ks, p_]
            na = system.regions.in_receiving(xy_) & ~system.regions.in_activity(xy_)
            ks, xy_ = ks[na], xy_[na]
            if ks.size == 0:
                continue
            rx = np.column_stack([xy_, np.full(ks.size, z)])
            E = np.einsum("tm,tm->t", illuminance_per_watt(system.led_xyz, rx, sc.leds.m,
                                                           sc.leds.intensity_per_watt_cd), powers[ks])
            met[ks, p_] = (E >= md.e_min_u * (1 - 1e-9)) & (E <= md.e_max_e * (1 + 1e-9))
    bounded_steps = np.isfinite(met)
    per_occ = {traj.ids[p_]: (float(100 * np.nanmean(met[:, p_])) if np.isfinite(met[:, p_]).any() else None)
               for p_ in range(P)}
    all_met = np.where(bounded_steps, met, 1.0).min(axis=1) if P else np.ones(T)
    any_bounded = bounded_steps.any(axis=1)
    summary = {
        "control": control,
        "steps": int(T),
        "dt_s": float(traj.dt_s),
        "duration_s": float(dt.sum()),
        "occupied_steps": int(occ.sum()),
        "energy_j": float(np.sum(total * dt)),
        "fixed_energy_j": float(np.sum(dt) * system.n_leds * sc.leds.p_fixed_w),
        "mean_power_w": float(np.mean(total)),
        "illuminance_compliance_pct": float(100 * np.nanmean(met)) if bounded_steps.any() else None,
        "strict_region_compliance_pct": float(100 * np.nanmean(strict)) if bounded_steps.any() else None,
        "all_occupants_compliant_steps_pct": float(100 * np.mean(all_met[any_bounded])) if any_bounded.any() else None,
        "per_occupant_compliance_pct": per_occ,
        "snr_compliance_pct": float(100 * np.nanmean(snr_met)) if np.isfinite(snr_met).any() else None,
        "fallback_steps": int(fallback.sum()),
    }
    summary["energy_saving_vs_fixed_pct"] = 100.0 * (1.0 - summary["energy_j"] / summary["fixed_energy_j"])
    if control != "fixed":
        ok = count == n_true
        conf: dict = {}
        for a in np.unique(n_true):
            sel = n_true == a
            vals, cnts = np.unique(count[sel], return_counts=True)
            conf[str(int(a))] = {str(int(v)): float(c / sel.sum()) for v, c in zip(vals, cnts)}
        g = np.array([gospa(traj.xy[k, pres[k]], est_xy[k], o.gospa_c_m, o.gospa_p)[0] for k in range(T)])
        # identity switches: per true person, the matched track id changes
        last = {}
        switches = 0
        for k in range(T):
            X = traj.xy[k, pres[k]]
            Y = est_xy[k]
            if len(X) and len(Y):
                Dm = np.hypot(X[:, None, 0] - Y[None, :, 0], X[:, None, 1] - Y[None, :, 1])
                rr, cc = linear_sum_assignment(np.minimum(Dm, o.gospa_c_m))
                who = np.flatnonzero(pres[k])
                for a, b in zip(rr, cc):
                    if Dm[a, b] < o.gospa_c_m and control != "single":
                        tid = int(est_ids[k][b])
                        if who[a] in last and last[who[a]] != tid:
                            switches += 1
                        last[who[a]] = tid
        summary.update({
            "count_accuracy_pct": float(100 * ok.mean()),
            "count_confusion": conf,
            "gospa_m": {"mean": float(g.mean()), "p95": float(np.percentile(g, 95)), "c_m": o.gospa_c_m,
                        "p": o.gospa_p, "alpha": 2.0},
            "identity_switches": int(switches) if control != "single" else None,
        })
    return OccupantRun(summary, est_ids, est_xy, count, total)


def multi_occupant_study(system, model=None, traj: MultiTrajectory | None = None,
                         controls=("union", "personal", "single", "fixed")) -> dict:
    """Run every controller on the same multi-occupant trajectory; the JSON ``occupants`` section.

    Returns ``{"walkers", "duration_s", "runs": {control: summary}, "energy_saving_pct":
    {"union_vs_fixed", "union_vs_single", "personal_vs_fixed", "personal_vs_single",
    "personal_vs_union"}}`` plus the per-step data under ``"_runs"`` (not JSON).
    """
    from ..sensing import SensingModel
    from ..sensing.multi import JointModel

    sc = system.scenario
    model = model or SensingModel(system)
    if traj is None:
        if sc.occupants.kind == "csv":
            traj = load_csv_occupants(sc.occupants.csv_path, sc.room, sc.occupants.dt_s)
        else:
            traj = generate_walkers(system)
    D = _measure_cache(JointModel(model), traj)
    runs = {c: simulate_occupants(system, traj, c, model, D=D) for c in controls}
    E = {c: r.summary["energy_j"] for c, r in runs.items()}

    def sav(a, b):
        return 100.0 * (1.0 - E[a] / E[b]) if a in E and b in E and E[b] > 0 else None

    return {
        "walkers": int(traj.xy.shape[1]),
        "ids": list(traj.ids),
        "duration_s": float(len(traj) * traj.dt_s),
        "runs": {c: r.summary for c, r in runs.items()},
        "energy_saving_pct": {"union_vs_fixed": sav("union", "fixed"), "union_vs_single": sav("union", "single"),
                              "personal_vs_fixed": sav("personal", "fixed"),
                              "personal_vs_single": sav("personal", "single"),
                              "personal_vs_union": sav("personal", "union")},
        "_runs": runs,
        "_traj": traj,
    }
