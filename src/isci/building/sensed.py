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
  into positions (no count given), a greedy nearest-neighbour tracker (:class:`Tracks`) gives
  them stable identities (slots), and the unchanged :class:`~isci.building.strategies.PersonalZones`
  controller runs on the slots (a slot that empties is a departure, a new one an arrival);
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
time and size, and the estimator's work (pursuits).
"""

from __future__ import annotations

import time

import numpy as np
from scipy.special import chdtri

from ..errors import InfeasibleError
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
#: an element and the estimate's jitter)
GATE_M = 2.0


class Tracks:
    """Stable identities for unordered estimates: ``slots`` positions (S, 2), NaN when free.

    Each step, existing tracks take the nearest estimate within ``gate_m`` (closest pairs first);
    estimates left over start tracks in the lowest free slots; tracks left over end (NaN).
    Estimates beyond the slots are dropped (``dropped`` counts them).
    """

    def __init__(self, slots: int, gate_m: float = GATE_M):
        self.xy = np.full((int(slots), 2), np.nan)
        self.gate = float(gate_m)
        self.dropped = 0

    def assign(self, est: np.ndarray) -> np.ndarray:
        act = np.flatnonzero(np.isfinite(self.xy[:, 0]))
        new = np.full_like(self.xy, np.nan)
        used = np.zeros(len(est), dtype=bool)
        if act.size and len(est):
            d = np.hypot(self.xy[act, None, 0] - est[None, :, 0], self.xy[act, None, 1] - est[None, :, 1])
            for _ in range(min(d.shape)):
                a, b = np.unravel_index(int(np.argmin(d)), d.shape)
                if d[a, b] > self.gate:
                    break
                new[act[a]] = est[b]
                used[b] = True
                d[a, :] = np.inf
                d[:, b] = np.inf
        free = np.flatnonzero(~np.isfinite(self.xy[:, 0]))  # free at the last step too: an ended track's
        # slot is not reused in the same step (the controller would read a jump, not a departure and an arrival)
        rest = np.flatnonzero(~used)
        n = min(len(rest), len(free))
        new[free[:n]] = est[rest[:n]]
        self.dropped += len(rest) - n
        self.xy = new
        return new


class _CappedZones(S.PersonalZones):
    """:class:`~isci.building.strategies.PersonalZones` whose LP requirement is capped at what the floor
    delivers with every luminaire at p_max (cut matrix, 1e-6 below): an estimate at a wall (a person
    entering at the door, a phantom) asks for a task level no luminaire grid reaches there. With
    oracle positions at the desks the cap never binds."""

    def __init__(self, floor: Floor):
        super().__init__(floor)
        cap = floor.e_sparse @ np.full(floor.n_leds, floor.p_max_w) * (1.0 - 1e-6)
        solve = self.lp.solve
        self.capped = 0

        def capped_solve(req, *a, **kw):
            if np.any(req > cap):
                self.capped += 1
            return solve(np.minimum(req, cap), *a, **kw)

        self.lp.solve = capped_solve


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
        ctl = _CappedZones(floor)
        est = LocalEstimator(tt, self.alpha, model_rel=self.sc.office.sensing_model_rel)
        tracks = Tracks(2 * max(sched.xy.shape[1], 1) + 8)
        stats = _Stats(len(sched.t_s))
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
        st, ss = np.asarray(step_s), np.asarray(sense_s)
        rep = stats.report()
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
        thr = float(chdtri(tt.N, self.alpha))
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
                **self.report}
