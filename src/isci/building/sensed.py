"""The working day driven by sensing: estimated occupant positions instead of the oracle (issue 13).

With ``[office] sensing = "estimated"`` the light-sensing strategies see only what the sensing PDs
would report:

* every step, the signed change at every PD is simulated from the people's *true* positions
  (:func:`isci.building.tiles.measure`: each person's change from the cell tables at the floor
  element containing them, people additive), at the powers the strategy set at the previous
  step, plus Gaussian noise of the empty-floor null std (:class:`isci.building.tiles.FloorNoise`;
  shot noise of the whole floor's empty-room power plus thermal noise, reference averaging);
  all draws from ``scenario.rng("sensing-day")``;
* ``personal_zones``: the :class:`~isci.building.tiles.LocalEstimator` turns the measurement
  into positions (no count given); :class:`Tracks` filters them (issue 11's multi-target
  tracker :class:`isci.control.multi.Tracker`: gating, confirmation of births after
  ``track_confirm_steps`` hits, deletion after ``track_delete_steps`` misses; then a deadband
  with persistence on the position the controller sees, and walking read from the shown
  track) and gives them stable identities (slots); the
  :class:`~isci.building.strategies.PersonalZones` controller runs on the slots with its own
  material-change rule (a slot that empties is a departure, a new one an arrival);
* ``paper_rule``: presence only, the paper's detector: the statistic ``sum_j (DeltaP_j /
  sigma_j)^2`` over all PDs against ``chi2.isf(false_alarm_rate, N)`` (Eqs. 9-10);
* ``fixed`` needs no input; ``zone_occupancy`` keeps its presence detectors (PIR, not light
  sensing: the oracle presence in each zone, as before).

Compliance and switching are always measured on the *true* occupancy (desks really occupied,
people really there), so sensing errors show up as lost compliance or extra energy.

What the simulated measurement leaves out (stated): the tables' truncation (luminaires beyond
``led_reach_m``, floor beyond ``table_halo_m``, PDs beyond ``pd_reach_m`` of a person's cell;
measured in docs/building.md), bodies overlapping (additivity) and positions between floor
elements (a person is at their element's centre). Truth and estimator share the tables, so the
day measures the noise, the search and the tracking, not the model error; ``count_study`` with
a full-model truth measures that.

Sensing report (``day.sensing_report`` in the JSON): ``count_accuracy_pct`` (steps at which the
number of estimates equals the number of people on the floor), ``count_within_1_pct`` (off by
at most one), ``count_error_mean`` (mean absolute difference, people), per-person error (each true person matched greedily to an
estimate, closest pairs first; ``error_mean_m``, ``error_median_m``, ``error_p95_m``),
``found_pct`` (person-steps with an estimate within ``found_radius_m`` = 1 m, a choice: half a
desk length), ``phantoms_per_step`` (estimates with no person within 1 m), the tables' build
time and size, and the estimator's work (pursuits); ``tracks``: the same statistics of the
confirmed, filtered tracks the controller sees, with their ``births`` and ``deaths``.
"""

from __future__ import annotations

import time

import numpy as np

from ..control.multi import Tracker
from ..errors import InfeasibleError
from ..physics.noise import chi2_isf
from .floor import Floor
from .lp import FloorLP
from .schedule import Schedule
from . import strategies as S
from .tiles import FloorNoise, LocalEstimator, TiledTables, build_tiles, measure

__all__ = ["Tracks", "SensedDay", "FOUND_RADIUS_M", "SENSED_INPUT"]

#: ``day.occupancy_input`` of an estimated day
SENSED_INPUT = ("estimated (personal_zones: positions from the tiled fingerprint tables and the local "
                "estimator; paper_rule: the chi-square presence detector; zone_occupancy: its PIR detectors, "
                "oracle presence; simulated PD changes with noise)")

#: an estimate within this distance of a person counts as finding them (choice: half a desk length)
FOUND_RADIUS_M = 1.0
#: a track follows an estimate within this distance between two steps (walking 1.2 m/s at 1 s, plus
#: an element and the estimate's jitter; ``office.track_gate_m``)
GATE_M = 2.0
#: the alpha-beta gains of the tracks (issue 11's :class:`isci.control.multi.Tracker` defaults)
ALPHA, BETA = 0.7, 0.3


class Tracks:
    """Filtered tracks with stable slots between the estimator and the controller (issue 13).

    The tracker is :class:`isci.control.multi.Tracker` (issue 11's global-nearest-neighbour
    tracker: Hungarian assignment to constant-velocity alpha-beta predictions within ``gate_m``;
    ``confirm`` consecutive hits confirm a track, ``delete`` consecutive misses end a confirmed
    one, which coasts meanwhile; a tentative track ends at its first miss). On top of it, for a
    controller that re-solves on every material change:

    * slots: a confirmed track keeps one slot (row of ``xy``) for its life; a new one takes the
      lowest slot free now *and* at the last step (an ended track's slot is not reused in the
      same step: the controller would read a jump, not a departure and an arrival); tracks beyond
      the slots are not shown (``dropped`` counts them per step);
    * deadband: the position a slot shows moves to its track's only when the track has been more
      than ``deadband_m`` from it for ``persist`` consecutive steps; jitter inside the deadband and
      one-step outliers move no light. A walker (1.2 m per step) is followed with a lag of
      ``persist - 1`` steps;
    * walking: a slot is ``walking`` when its shown position moved at this step and at the step
      before (the controller's own test, a move faster than ``still_speed_m_s``, would read every
      shown jump of a seated person as a step of walking and take their task light away for it).

    ``births`` / ``deaths`` count the confirmed tracks that got / left a slot.
    """

    def __init__(self, slots: int, gate_m: float = GATE_M, confirm: int = 3, delete: int = 5,
                 deadband_m: float = 0.3, persist: int = 2, dt_s: float = 1.0):
        self.tracker = Tracker(gate_m=float(gate_m), confirm_hits=int(confirm), delete_misses=int(delete),
                               alpha=ALPHA, beta=BETA)
        self.xy = np.full((int(slots), 2), np.nan)
        self.deadband = float(deadband_m)
        self.persist = int(persist)
        self.dt = float(dt_s)
        self.slot_of: dict = {}  # track id -> slot
        self.out = np.zeros(int(slots), dtype=int)  # consecutive steps a slot's track was beyond the deadband
        self.moved = np.zeros(int(slots), dtype=bool)  # the slot's shown position moved at this step
        self.walking = np.zeros(int(slots), dtype=bool)  # ... at this step and at the one before
        self.dropped = self.births = self.deaths = 0

    @classmethod
    def from_office(cls, slots: int, o) -> "Tracks":
        return cls(slots, o.track_gate_m, o.track_confirm_steps, o.track_delete_steps, o.track_deadband_m,
                   o.track_persist_steps, o.step_s)

    def assign(self, est: np.ndarray) -> np.ndarray:
        """Estimates (n, 2) m of one step -> the slots' positions (S, 2), NaN for a free slot."""
        ids, pos = self.tracker.update(est, self.dt)
        new = np.full_like(self.xy, np.nan)
        out = np.zeros_like(self.out)
        alive: dict = {}
        fresh = []
        for tid, q in zip(ids.tolist(), pos):
            s = self.slot_of.get(tid)
            if s is None:
                fresh.append((tid, q))
                continue
            alive[tid] = s
            old = self.xy[s]
            if (q[0] - old[0]) ** 2 + (q[1] - old[1]) ** 2 > self.deadband ** 2:
                out[s] = self.out[s] + 1  # counts on while the track stays away: a walker is followed every step
                new[s] = q if out[s] >= self.persist else old
            else:
                new[s] = old
        self.deaths += len(self.slot_of) - len(alive)
        taken = np.isfinite(self.xy[:, 0]) | np.isfinite(new[:, 0])
        free = iter(np.flatnonzero(~taken).tolist())
        for tid, q in fresh:
            s = next(free, None)
            if s is None:
                self.dropped += 1
                continue
            alive[tid] = s
            new[s] = q
            self.births += 1
        with np.errstate(invalid="ignore"):
            moved = np.any(new != self.xy, axis=1) & np.isfinite(new[:, 0]) & np.isfinite(self.xy[:, 0])
        self.walking = moved & self.moved
        self.slot_of, self.xy, self.out, self.moved = alive, new, out, moved
        return new


class _CappedZones(S.PersonalZones):
    """:class:`~isci.building.strategies.PersonalZones` whose LP requirement is capped at what the floor
    delivers with every luminaire at p_max (cut matrix, 1e-6 below): an estimate at a wall (a person
    entering at the door, a phantom) asks for a task level no luminaire grid reaches there. With
    oracle positions at the desks the cap never binds."""

    def __init__(self, floor: Floor, tracks: "Tracks | None" = None):
        super().__init__(floor)
        self.tracks = tracks
        cap = floor.e_sparse @ np.full(floor.n_leds, floor.p_max_w) * (1.0 - 1e-6)
        solve = self.lp.solve
        self.capped = 0

        def capped_solve(req, *a, **kw):
            if np.any(req > cap):
                self.capped += 1
            return solve(np.minimum(req, cap), *a, **kw)

        self.lp.solve = capped_solve

    def walking(self, xy: np.ndarray) -> np.ndarray:
        """The tracks' walking flags (:class:`Tracks`) when the slots come from them."""
        if self.tracks is not None and len(self.tracks.walking) == len(xy):
            return self.tracks.walking.copy()
        return super().walking(xy)


class _Stats:
    def __init__(self, T: int):
        self.count_ok = 0
        self.count_1 = 0
        self.count_err = 0
        self.steps = 0
        self.errors: list = []
        self.persons = 0
        self.found = 0
        self.phantoms = 0

    def add(self, truth: np.ndarray, est: np.ndarray) -> None:
        self.steps += 1
        self.count_ok += int(len(truth) == len(est))
        self.count_1 += int(abs(len(truth) - len(est)) <= 1)
        self.count_err += abs(len(truth) - len(est))
        self.persons += len(truth)
        if len(truth) == 0 or len(est) == 0:
            self.phantoms += len(est)
            return
        d = np.hypot(truth[:, None, 0] - est[None, :, 0], truth[:, None, 1] - est[None, :, 1])
        self.found += int((d.min(axis=1) <= FOUND_RADIUS_M).sum())
        self.phantoms += int((d.min(axis=0) > FOUND_RADIUS_M).sum())
        dd = d.copy()
        for _ in range(min(d.shape)):
            a, b = np.unravel_index(int(np.argmin(dd)), dd.shape)
            self.errors.append(dd[a, b])
            dd[a, :] = np.inf
            dd[:, b] = np.inf

    def report(self) -> dict:
        e = np.asarray(self.errors) if self.errors else np.zeros(1)
        return {"count_accuracy_pct": 100.0 * self.count_ok / max(self.steps, 1),
                "count_within_1_pct": 100.0 * self.count_1 / max(self.steps, 1),
                "count_error_mean": self.count_err / max(self.steps, 1),
                "error_mean_m": float(e.mean()), "error_median_m": float(np.median(e)),
                "error_p95_m": float(np.percentile(e, 95)),
                "found_pct": 100.0 * self.found / self.persons if self.persons else 100.0,
                "found_radius_m": FOUND_RADIUS_M,
                "phantoms_per_step": self.phantoms / max(self.steps, 1),
                "person_steps": int(self.persons)}


class SensedDay:
    """The estimated-position runs of one day (module docstring): build the tables once, then run
    :meth:`personal_zones` and :meth:`paper_rule` in closed loop with the simulated sensing."""

    names = ("personal_zones", "paper_rule")

    def __init__(self, floor: Floor, sched: Schedule, tables: TiledTables | None = None):
        sc = floor.scenario
        self.floor, self.sched, self.sc = floor, sched, sc
        t0 = time.perf_counter()
        self.tables = tables if tables is not None else build_tiles(sc)
        self.tables_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        self.noise = FloorNoise(sc)
        self.noise_s = time.perf_counter() - t0
        self.alpha = float(sc.sensing.false_alarm_rate)
        self.report: dict = {}

    def run(self, name: str):
        return getattr(self, name)()

    def _truth(self, k: int) -> np.ndarray:
        xy = self.sched.xy[k]
        return xy[np.isfinite(xy[:, 0])]

    def personal_zones(self) -> S.PowerTrace:
        floor, sched, tt = self.floor, self.sched, self.tables
        rng = self.sc.rng("sensing-day")
        est = LocalEstimator(tt, self.alpha, model_rel=self.sc.office.sensing_model_rel,
                             recheck=self.sc.office.sensing_recheck_steps)
        tracks = Tracks.from_office(2 * max(sched.xy.shape[1], 1) + 8, self.sc.office)
        ctl = _CappedZones(floor, tracks)
        stats, tstats = _Stats(len(sched.t_s)), _Stats(len(sched.t_s))
        steps, powers, step_s, sense_s = [0], [ctl.powers_w.copy()], [], []
        last = (None, None, None)
        for k in range(len(sched.t_s)):
            t0 = time.perf_counter()
            p = ctl.powers_w
            truth = self._truth(k)
            key = (truth.tobytes(), p.tobytes())
            if last[0] != key:  # noise-free part: unchanged while nobody moves and the powers stay
                sig = self.noise.sigma(p)
                clean = measure(tt, truth, p, None, None)
                last = (key, clean, sig)
            _, clean, sig = last
            meas = clean + rng.normal(0.0, sig)
            pos = est.positions(est.update(meas, p, sig))
            slots = tracks.assign(pos)
            t1 = time.perf_counter()
            if ctl.step(slots):
                if k == 0:
                    powers[0] = ctl.powers_w.copy()
                else:
                    steps.append(k)
                    powers.append(ctl.powers_w.copy())
            t2 = time.perf_counter()
            sense_s.append(t1 - t0)
            step_s.append(t2 - t0)
            stats.add(truth, pos)
            tstats.add(truth, slots[np.isfinite(slots[:, 0])])
        st, ss = np.asarray(step_s), np.asarray(sense_s)
        rep = stats.report()
        rep["tracks"] = {**tstats.report(), "births": tracks.births, "deaths": tracks.deaths}
        rep.update({"pursuits": est.pursuits, "tracks_dropped": tracks.dropped, "capped_solves": ctl.capped,
                    "sense_median_ms": float(np.median(ss) * 1e3), "sense_p99_ms": float(np.percentile(ss, 99) * 1e3)})
        self.report["personal_zones"] = rep
        return S.PowerTrace(np.asarray(steps), np.asarray(powers),
                            {"solves": ctl.solves, "step_median_ms": float(np.median(st) * 1e3),
                             "step_p99_ms": float(np.percentile(st, 99) * 1e3),
                             "solve_median_ms": float(np.median(ctl.solve_s) * 1e3) if ctl.solve_s else 0.0,
                             "solve_max_ms": float(np.max(ctl.solve_s) * 1e3) if ctl.solve_s else 0.0,
                             "sense_median_ms": rep["sense_median_ms"]})

    def paper_rule(self) -> S.PowerTrace:
        floor, sched, tt, sc = self.floor, self.sched, self.tables, self.sc
        rng = self.sc.rng("sensing-day-paper")
        b = sc.office.design_wall_band_m
        xy = floor.xy
        area = (xy[:, 0] >= b) & (xy[:, 0] <= sc.room.length_m - b) & (xy[:, 1] >= b) & \
               (xy[:, 1] <= sc.room.width_m - b)
        res = FloorLP(floor.e_sparse, floor.p_min_w, floor.p_max_w).solve(np.where(area, sc.modes.e_min_u, 0.0),
                                                                          warm=False)
        if res.status != "optimal":
            raise InfeasibleError(f"paper rule: the uniformity mode (E >= {sc.modes.e_min_u:g} lx over the design "
                                  f"area) is infeasible at p_max_w = {floor.p_max_w:g} W")
        p_on, p_off = res.powers_w, np.full(floor.n_leds, floor.p_min_w)
        sig = {True: self.noise.sigma(p_on), False: self.noise.sigma(p_off)}
        thr = chi2_isf(tt.N, self.alpha)
        on = False
        state = np.zeros(len(sched.t_s), dtype=bool)
        hits = misses = false_on = 0
        last = (None, None)
        for k in range(len(sched.t_s)):
            p = p_on if on else p_off
            truth = self._truth(k)
            key = (truth.tobytes(), on)
            if last[0] != key:
                last = (key, measure(tt, truth, p, None, None))
            z = (last[1] + rng.normal(0.0, sig[on])) / sig[on]
            on = bool(z @ z > thr)
            state[k] = on
            present = len(truth) > 0
            hits += int(on and present)
            misses += int(present and not on)
            false_on += int(on and not present)
        change = np.r_[0, np.flatnonzero(state[1:] != state[:-1]) + 1]
        pw = np.where(state[change][:, None], p_on[None, :], p_off[None, :])
        n_pres = int(sched.present.any(axis=1).sum())
        self.report["paper_rule"] = {"presence_detected_pct": 100.0 * hits / n_pres if n_pres else 100.0,
                                     "missed_steps": misses, "false_on_steps": false_on}
        return S.PowerTrace(change, pw, {"uniformity_power_w": float(res.powers_w.sum())})

    def document(self) -> dict:
        t = self.tables
        return {"tables_build_s": self.tables_s, "tables_bytes": int(t.nbytes), "cells": len(t.cells),
                "table_classes": len(t.classes), "noise_build_s": self.noise_s,
                "floor_element_m": t.element_m, **{k: t.params[k] for k in ("cell_m", "table_halo_m", "led_reach_m",
                                                                             "pd_reach_m")},
                "recheck_steps": int(self.sc.office.sensing_recheck_steps), **self.report}
