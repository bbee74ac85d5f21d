"""The four lighting strategies of the working-day comparison (issue 13), on an oracle occupancy.

Every strategy returns a :class:`PowerTrace`: piecewise-constant luminaire powers, i.e. the
steps at which the powers change and the power vector from each of them on (S change points,
(S, M) float64; S is small except for the personal zones, which change at every re-solve).
The occupancy input is the schedule itself (*oracle*: perfect positions and presence).

* ``fixed``: every luminaire at the smallest common power that gives ``task_lx`` on every
  desk's task area, all day (a non-dimmed installation designed for the desks).
* ``zone_occupancy``: zones of ``zone_nx x zone_ny`` neighbouring luminaires (grid layout),
  each switched to the fixed power while a presence detector over the zone's floor area (the
  zone's grid cells) sees someone, and off ``hold_s`` (15 min) after it last saw someone.
* ``paper_rule``: the paper's single-user rule with the floor as the paper's room: nobody on
  the floor -> no-user mode (every luminaire at p_min); anyone on the floor -> the uniformity
  mode over the design area (floor minus ``design_wall_band_m``), solved as minimum total power
  with E >= ``modes.e_min_u`` (the paper's uniformity QP minimises the SNR variance instead,
  which costs more power, so this reading favours the rule). The enhanced mode is not applied:
  at floor scale the MIC of a ceiling grid is the whole interior, so it would light the floor
  to ``modes.e_min_e`` (800 lx) for communication, which no office lighting design asks for.
* ``personal_zones``: isci; each occupant gets a task disc at ``task_lx``, a surround band at
  ``surround_lx`` and a background band at ``background_lx`` (EN 12464-1), the rest of the
  floor nothing; minimum total power by :class:`isci.building.lp.FloorLP`, re-solved only when
  the occupancy changes materially: someone arrives or leaves, or someone moved more than
  ``resolve_move_m`` from where they were at the last solve, or someone started or stopped
  walking. A person *walking* (moved faster than ``still_speed_m_s`` since the previous step)
  gets only a disc of task radius + surround width at ``circulation_lx`` (no task area while
  walking); everyone else the full task / surround / background zones.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import InfeasibleError
from .floor import Floor
from .lp import FloorLP, personal_requirement
from .schedule import Schedule

__all__ = ["PowerTrace", "fixed_power_w", "fixed", "zone_occupancy", "zones", "paper_rule", "PersonalZones",
           "personal_zones", "zone_hold", "unchanged_steps"]


@dataclass
class PowerTrace:
    """Piecewise-constant powers: ``powers_w[s]`` applies from step ``steps[s]`` to the next change."""

    steps: np.ndarray  # (S,) int, steps[0] == 0, increasing
    powers_w: np.ndarray  # (S, M)
    info: dict = field(default_factory=dict)

    def total_w(self, T: int) -> np.ndarray:
        """Total power at every step, W, (T,)."""
        lengths = np.diff(np.r_[self.steps, T])
        return np.repeat(self.powers_w.sum(axis=1), lengths)


def fixed_power_w(floor: Floor, task_lx: float) -> float:
    """Smallest common power giving ``task_lx`` on every desk point: task / min_l sum_i e_li, W."""
    per_w = floor.desk_e.sum(axis=1)
    p = float(task_lx / per_w.min())
    if p > floor.p_max_w * (1 + 1e-12):
        floor.check_desks_reachable(task_lx)
    return min(p, floor.p_max_w)


def fixed(floor: Floor, sched: Schedule) -> PowerTrace:
    p = fixed_power_w(floor, floor.scenario.office.task_lx)
    return PowerTrace(np.array([0]), np.full((1, floor.n_leds), p), {"fixed_power_w": p})


def zones(floor: Floor) -> tuple[np.ndarray, np.ndarray]:
    """Zone of every luminaire (M,) and every zone's floor rectangle (Z, 4), m.

    Luminaires are put on the grid of their distinct x and y coordinates; cells of the grid
    are bounded by the midpoints between neighbouring coordinates (and the walls). A zone is a
    block of ``zone_nx x zone_ny`` cells.
    """
    o, room = floor.scenario.office, floor.scenario.room
    ux = np.unique(np.round(floor.led_xy[:, 0], 6))
    uy = np.unique(np.round(floor.led_xy[:, 1], 6))
    ix = np.searchsorted(ux, np.round(floor.led_xy[:, 0], 6))
    iy = np.searchsorted(uy, np.round(floor.led_xy[:, 1], 6))
    bx = np.r_[0.0, (ux[1:] + ux[:-1]) / 2, room.length_m]
    by = np.r_[0.0, (uy[1:] + uy[:-1]) / 2, room.width_m]
    zx, zy = ix // o.zone_nx, iy // o.zone_ny
    nzx = int(zx.max()) + 1
    zone = zy * nzx + zx
    Z = int(zone.max()) + 1
    rect = np.zeros((Z, 4))
    for z in range(Z):
        cx, cy = z % nzx, z // nzx
        rect[z] = [bx[cx * o.zone_nx], by[cy * o.zone_ny], bx[min((cx + 1) * o.zone_nx, len(ux))],
                   by[min((cy + 1) * o.zone_ny, len(uy))]]
    return zone, rect


def zone_hold(seen: np.ndarray, hold_steps: int) -> np.ndarray:
    """On-state of detectors with a vacancy hold: on at step t iff seen within the last ``hold_steps``.

    ``seen`` (T, Z) bool -> (T, Z) bool; on[t] = exists s in [t - hold_steps, t] with seen[s].
    """
    T = seen.shape[0]
    idx = np.where(seen, np.arange(T)[:, None], -10 ** 12)
    last = np.maximum.accumulate(idx, axis=0)
    return (np.arange(T)[:, None] - last) <= hold_steps


def zone_occupancy(floor: Floor, sched: Schedule) -> PowerTrace:
    o = floor.scenario.office
    p_on = fixed_power_w(floor, o.task_lx)
    zone, rect = zones(floor)
    x, y = sched.xy[:, :, 0], sched.xy[:, :, 1]  # (T, N)
    seen = np.zeros((len(sched.t_s), len(rect)), dtype=bool)
    with np.errstate(invalid="ignore"):
        for z, (x0, y0, x1, y1) in enumerate(rect):
            seen[:, z] = np.any((x >= x0) & (x < x1) & (y >= y0) & (y < y1), axis=1)
    on = zone_hold(seen, int(round(o.hold_s / o.step_s)))
    change = np.r_[0, np.flatnonzero(np.any(on[1:] != on[:-1], axis=1)) + 1]
    powers = np.where(on[change][:, zone], p_on, 0.0)
    return PowerTrace(change, powers, {"zones": len(rect), "luminaires_per_zone": o.zone_nx * o.zone_ny,
                                       "on_power_w": p_on})


def paper_rule(floor: Floor, sched: Schedule, lp: FloorLP | None = None) -> PowerTrace:
    sc = floor.scenario
    o, room = sc.office, sc.room
    b = o.design_wall_band_m
    xy = floor.xy
    area = (xy[:, 0] >= b) & (xy[:, 0] <= room.length_m - b) & (xy[:, 1] >= b) & (xy[:, 1] <= room.width_m - b)
    req = np.where(area, sc.modes.e_min_u, 0.0)
    lp = lp or FloorLP(floor.e_sparse, floor.p_min_w, floor.p_max_w)
    res = lp.solve(req, warm=False)
    if res.status != "optimal":
        raise InfeasibleError(f"paper rule: the uniformity mode (E >= {sc.modes.e_min_u:g} lx over the design "
                              f"area) is infeasible at p_max_w = {floor.p_max_w:g} W")
    anyone = sched.present.any(axis=1)
    change = np.r_[0, np.flatnonzero(anyone[1:] != anyone[:-1]) + 1]
    powers = np.where(anyone[change][:, None], res.powers_w[None, :], floor.p_min_w)
    return PowerTrace(change, powers, {"uniformity_power_w": float(res.powers_w.sum())})


class PersonalZones:
    """isci's personal-zone controller (oracle positions in, powers out), one :meth:`step` per time step."""

    def __init__(self, floor: Floor, keep: bool = True):
        o = floor.scenario.office
        self.floor = floor
        self.lp = FloorLP(floor.e_sparse, floor.p_min_w, floor.p_max_w, move_cost=o.move_cost, keep=keep)
        r1 = o.task_radius_m
        self.radii = (r1, r1 + o.surround_width_m, r1 + o.surround_width_m + o.background_width_m)
        self.levels = (o.task_lx, o.surround_lx, o.background_lx)
        self.move = float(o.resolve_move_m)
        self.walk_radii = (r1 + o.surround_width_m,)
        self.walk_levels = (o.circulation_lx,)
        self.still = float(o.still_speed_m_s) * float(o.step_s)
        self._last_xy: np.ndarray | None = None
        self._last_walking: np.ndarray | None = None
        self._prev_xy: np.ndarray | None = None
        self.powers_w = np.full(floor.n_leds, floor.p_min_w)
        self.solves = 0
        self.solve_s: list[float] = []

    def walking(self, xy: np.ndarray) -> np.ndarray:
        """(N,) bool: on the floor now and at the previous step, and moved more than still_speed * dt."""
        prev = self._prev_xy
        if prev is None:
            return np.zeros(len(xy), dtype=bool)
        with np.errstate(invalid="ignore"):
            return ((xy - prev) ** 2).sum(axis=1) > self.still ** 2

    def material_change(self, xy: np.ndarray, walking: np.ndarray | None = None) -> bool:
        """Someone arrived or left, started or stopped walking, or moved more than
        ``resolve_move_m`` since the last solve."""
        last = self._last_xy
        if last is None:
            return True
        if walking is not None and self._last_walking is not None and np.any(walking != self._last_walking):
            return True
        pres, lpres = np.isfinite(xy[:, 0]), np.isfinite(last[:, 0])
        if np.any(pres != lpres):
            return True
        d2 = ((xy[pres] - last[pres]) ** 2).sum(axis=1)
        return bool(np.any(d2 > self.move ** 2))

    def step(self, xy: np.ndarray) -> bool:
        """Positions (N, 2) with NaN for absent people; returns True if the LP was re-solved."""
        walking = self.walking(xy)
        self._prev_xy = xy.copy()
        if not self.material_change(xy, walking):
            return False
        pres = np.isfinite(xy[:, 0])
        occ = xy[pres]
        req = personal_requirement(self.floor.xs, self.floor.ys, xy[pres & ~walking], self.radii, self.levels)
        if np.any(walking):
            np.maximum(req, personal_requirement(self.floor.xs, self.floor.ys, xy[walking], self.walk_radii,
                                                 self.walk_levels), out=req)
        res = self.lp.solve(req)
        if res.status != "optimal":
            raise InfeasibleError(f"personal zones: infeasible for {len(occ)} occupants at p_max_w = "
                                  f"{self.floor.p_max_w:g} W")
        self.powers_w = res.powers_w
        self._last_xy = xy.copy()
        self._last_walking = walking
        self.solves += 1
        self.solve_s.append(res.solve_s)
        return True


def unchanged_steps(xy: np.ndarray, still_m: float) -> np.ndarray:
    """(T,) bool: steps at which :meth:`PersonalZones.step` cannot see a material change.

    Step k >= 1 is unchanged when every position equals the one of step k-1 (NaN for NaN) and
    nobody was walking at step k-1 (moved more than ``still_m`` between k-2 and k-1). Then the
    walking flags of k equal those of k-1 (all False) and the positions equal, so the test of
    step k has the inputs of step k-1, which found no change or solved for exactly them.
    Work: a few (T, N) passes; ``xy`` is (T, N, 2).
    """
    T = xy.shape[0]
    out = np.zeros(T, dtype=bool)
    if T < 2:
        return out
    a, b = xy[1:], xy[:-1]
    same = np.all((a == b) | (np.isnan(a) & np.isnan(b)), axis=(1, 2))  # (T-1,): step k vs k-1
    with np.errstate(invalid="ignore"):
        moved = ((a - b) ** 2).sum(axis=2) > still_m ** 2  # (T-1, N): walking at step k (k >= 1)
    walked_before = np.zeros(T - 1, dtype=bool)
    walked_before[1:] = moved[:-1].any(axis=1)  # someone walking at step k-1
    out[1:] = same & ~walked_before
    return out


def personal_zones(floor: Floor, sched: Schedule, keep: bool = True, skip_unchanged: bool = True) -> PowerTrace:
    """isci's controller over the day; steps that cannot change anything (:func:`unchanged_steps`)
    are not handed to the controller. ``keep=False, skip_unchanged=False`` is the reference
    behaviour (every step handed to the controller, HiGHS called at every re-solve,
    :class:`~isci.building.lp.FloorLP`); skipping is exact, keeping agrees to solver tolerance
    except where the LP has several optima (tests/test_office_day.py)."""
    ctl = PersonalZones(floor, keep=keep)
    skip = unchanged_steps(sched.xy, ctl.still) if skip_unchanged else np.zeros(len(sched.t_s), dtype=bool)
    steps, powers, step_s = [0], [ctl.powers_w.copy()], np.zeros(len(sched.t_s))
    for k in np.flatnonzero(~skip):
        t0 = time.perf_counter()
        if ctl.step(sched.xy[k]):
            if k == 0:
                powers[0] = ctl.powers_w.copy()
            else:
                steps.append(int(k))
                powers.append(ctl.powers_w.copy())
        step_s[k] = time.perf_counter() - t0
    return PowerTrace(np.asarray(steps), np.asarray(powers),
                      {"solves": ctl.solves, "lp_kept": ctl.lp.kept, "lp_runs": ctl.lp.runs,
                       "steps_skipped": int(skip.sum()),
                       "step_median_ms": float(np.median(step_s) * 1e3),
                       "handled_step_median_ms": float(np.median(step_s[~skip]) * 1e3) if (~skip).any() else 0.0,
                       "step_p99_ms": float(np.percentile(step_s, 99) * 1e3),
                       "solve_median_ms": float(np.median(ctl.solve_s) * 1e3) if ctl.solve_s else 0.0,
                       "solve_max_ms": float(np.max(ctl.solve_s) * 1e3) if ctl.solve_s else 0.0})
