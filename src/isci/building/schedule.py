"""A working-day occupancy schedule for the people of an ``[office]`` floor.

Each person j has desk j. The day runs from t = 0 to ``office.duration_s`` at ``office.step_s``.
Every random draw comes from ``scenario.rng("schedule")``; with the same scenario the schedule
is identical. Distributions (every parameter is a field of ``[office]``; all are *choices*,
stated in docs/building.md, not fitted to a survey):

* arrival ~ Normal(arrival_mean_s, arrival_sd_s), clipped to [0, duration);
* stay ~ Normal(stay_mean_s, stay_sd_s), at least 1 h; departure = min(arrival + stay, duration);
* lunch start ~ Normal(lunch_mean_s, lunch_sd_s), length ~ Uniform(lunch_min_s, lunch_max_s);
  off the floor with probability lunch_away_prob, else at the desk;
* short breaks off the floor: a Poisson process of rate break_rate_per_h over the stay,
  lengths ~ Exponential(break_mean_s);
* meetings: ``meetings`` of length meeting_s, start ~ Uniform over [min arrival + 1 h,
  max departure - meeting_s]; attendees ~ Uniform{meeting_min_people..meeting_max_people}
  drawn among the people on site then; each sits at a uniform point of the meeting area;
* priority when activities overlap: meeting > lunch > break > desk;
* every change of place is a straight walk at walk_speed_m_s (from / to the door when a person
  leaves or returns); a walk starts at the change and arrives late by its length.

Memory: positions (T, N, 2) float64 = 36,000 x 30 x 2 x 8 B = 17.3 MB for the 10 h day of 30
people at 1 s (plus one (T, 2) work array per person).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..scenario import Scenario

__all__ = ["Schedule", "make_schedule", "ACTIVITY"]

#: activity codes of :attr:`Schedule.activity`
ACTIVITY = {"absent": 0, "desk": 1, "meeting": 2, "lunch_desk": 3, "walking": 4}


@dataclass
class Schedule:
    """Positions of N people at T steps.

    Attributes
    ----------
    t_s : ndarray (T,)
        Step times, s.
    xy : ndarray (T, N, 2)
        Floor positions, m; NaN when the person is off the floor.
    activity : ndarray (T, N) int8
        Codes of :data:`ACTIVITY`.
    desk : ndarray (N,) int
        Desk of each person.
    """

    t_s: np.ndarray
    xy: np.ndarray
    activity: np.ndarray
    desk: np.ndarray

    @property
    def present(self) -> np.ndarray:
        """(T, N) bool: on the floor."""
        return np.isfinite(self.xy[:, :, 0])

    @property
    def at_desk(self) -> np.ndarray:
        """(T, N) bool: seated at the own desk (desk work or lunch at the desk)."""
        return (self.activity == ACTIVITY["desk"]) | (self.activity == ACTIVITY["lunch_desk"])

    @property
    def nbytes(self) -> int:
        return int(self.xy.nbytes + self.activity.nbytes + self.t_s.nbytes)


def _set(place: np.ndarray, code: np.ndarray, a: int, b: int, xy, c: int) -> None:
    place[a:b] = xy
    code[a:b] = c


def make_schedule(sc: Scenario) -> Schedule:
    """Draw the working day of ``office.occupants`` people (see the module docstring)."""
    o = sc.office
    assert o is not None
    rng = sc.rng("schedule")
    dt = float(o.step_s)
    T = int(round(o.duration_s / dt))
    N = int(o.occupants)
    t = np.arange(T) * dt
    desks = np.asarray(o.desks_m, dtype=float).reshape(-1, 4)
    desk_c = np.column_stack([(desks[:, 0] + desks[:, 2]) / 2, (desks[:, 1] + desks[:, 3]) / 2])
    door = np.asarray(o.door_m, dtype=float)
    ma = np.asarray(o.meeting_area_m, dtype=float)

    def step(ts: float) -> int:
        return int(np.clip(round(ts / dt), 0, T))

    arrive = np.clip(rng.normal(o.arrival_mean_s, o.arrival_sd_s, N), 0, o.duration_s - dt)
    stay = np.maximum(rng.normal(o.stay_mean_s, o.stay_sd_s, N), 3600.0)
    depart = np.minimum(arrive + stay, o.duration_s)
    lunch0 = rng.normal(o.lunch_mean_s, o.lunch_sd_s, N)
    lunch_len = rng.uniform(o.lunch_min_s, o.lunch_max_s, N)
    lunch_away = rng.random(N) < o.lunch_away_prob

    # place (T, 2) per person before walking; NaN = off the floor
    place = np.full((T, N, 2), np.nan)
    code = np.zeros((T, N), dtype=np.int8)
    for j in range(N):
        a, b = step(arrive[j]), step(depart[j])
        _set(place[:, j], code[:, j], a, b, desk_c[j], ACTIVITY["desk"])
        # breaks (lowest priority after desk)
        n_br = rng.poisson(o.break_rate_per_h * max(depart[j] - arrive[j], 0.0) / 3600.0)
        for s0 in np.sort(rng.uniform(arrive[j], depart[j], n_br)):
            ln = rng.exponential(o.break_mean_s)
            _set(place[:, j], code[:, j], step(s0), min(step(s0 + ln), b), np.nan, ACTIVITY["absent"])
        l0, l1 = step(lunch0[j]), step(lunch0[j] + lunch_len[j])
        l0, l1 = max(l0, a), min(l1, b)
        if l1 > l0:
            if lunch_away[j]:
                _set(place[:, j], code[:, j], l0, l1, np.nan, ACTIVITY["absent"])
            else:
                _set(place[:, j], code[:, j], l0, l1, desk_c[j], ACTIVITY["lunch_desk"])
    # meetings (highest priority): attendees among the people on site at the start
    lo = float(arrive.min()) + 3600.0 if N else 0.0
    hi = float(depart.max()) - o.meeting_s if N else 0.0
    for _ in range(o.meetings if N else 0):
        s0 = rng.uniform(lo, hi) if hi > lo else lo
        k0, k1 = step(s0), step(s0 + o.meeting_s)
        on_site = np.flatnonzero((arrive <= s0) & (depart >= s0 + o.meeting_s))
        k = int(rng.integers(o.meeting_min_people, o.meeting_max_people + 1))
        who = rng.choice(on_site, size=min(k, on_site.size), replace=False) if on_site.size else []
        for j in who:
            seat = ma[:2] + rng.random(2) * (ma[2:] - ma[:2])
            _set(place[:, j], code[:, j], k0, k1, seat, ACTIVITY["meeting"])
    xy = np.full((T, N, 2), np.nan)
    v = float(o.walk_speed_m_s)
    for j in range(N):
        xy[:, j] = place[:, j]
        p = place[:, j]
        same = np.all((p[1:] == p[:-1]) | (np.isnan(p[1:]) & np.isnan(p[:-1])), axis=1)
        for k in np.flatnonzero(~same) + 1:  # place changes between step k-1 and k
            frm = p[k - 1] if np.isfinite(p[k - 1, 0]) else door
            to = p[k] if np.isfinite(p[k, 0]) else door
            n = int(np.ceil(np.hypot(*(to - frm)) / (v * dt)))
            if n == 0:
                continue
            kk = np.arange(k, min(k + n, T))
            f = ((kk - k + 1) / n)[:, None]
            xy[kk, j] = frm + f * (to - frm)
            code[kk, j] = ACTIVITY["walking"]  # leaving: on the floor until the door
    return Schedule(t, xy, code, np.arange(N))
