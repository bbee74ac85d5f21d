"""User trajectories for the closed-loop simulation (paper Sec. IV-C, Fig. 3).

A trajectory is a sequence of time steps ``t_s`` (s) with the true horizontal position of
the person's body centre ``xy`` (m, on the floor plan); a row of NaN means nobody is in
the room. Three generators exist (``scenario.trajectory.kind``):

``representative``
    The paper's Fig. 3 story: the person enters through a door on a wall, walks randomly
    in the non-activity area of the receiving plane I (= MEC intersected with the room),
    walks into the activity area W (the MIC), stays still there (focused work), walks out,
    walks randomly in the non-activity area again and leaves through the door. The
    durations and the walking speed are fields of :class:`isci.scenario.Trajectory`.
``rwp``
    Random waypoint in the whole room (speed uniform in ``[speed_min_m_s, speed_max_m_s]``,
    pause uniform in ``[pause_min_s, pause_max_s]``; EURASIP JWCN 2018, Table 1) with
    ``visits`` entries through the door separated by ``absence_s`` of empty room.
``csv``
    A file of ``t, x, y`` rows (s, m, m); an empty ``x`` or ``y`` cell means nobody in the
    room, so measured tracks can be replayed.

Every random choice comes from an explicit :class:`numpy.random.Generator`
(``scenario.rng("trajectory")`` by default). Positions are kept ``body_margin`` =
half the larger body side away from every wall, so the simulated body never pierces a wall.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import resources
from ..errors import InputError
from ..inputs import read_track_csv

__all__ = ["TrajectoryData", "generate_trajectory", "load_csv_trajectory", "door_point"]


@dataclass(frozen=True)
class TrajectoryData:
    """A sampled trajectory.

    Attributes
    ----------
    t_s : ndarray, shape (T,)
        Sample times, s, strictly increasing.
    xy : ndarray, shape (T, 2)
        True body-centre position, m; rows of NaN = nobody in the room.
    phase : ndarray of str, shape (T,)
        Story label of each step (``"empty"``, ``"enter"``, ``"wander"``, ``"approach"``,
        ``"dwell"``, ``"depart"``, ``"exit"``, ``"walk"``, ``"pause"``, ``"csv"``).
    kind : str
        Generator that produced it.
    dt_s : float
        Nominal time step, s (duration of the last sample).
    """

    t_s: np.ndarray
    xy: np.ndarray
    phase: np.ndarray
    kind: str
    dt_s: float

    def __post_init__(self) -> None:
        t = np.asarray(self.t_s, dtype=float)
        xy = np.asarray(self.xy, dtype=float).reshape(-1, 2)
        if t.ndim != 1 or len(t) != len(xy) or len(self.phase) != len(t):
            raise InputError("trajectory", f"{len(t)} times, {len(xy)} positions", "lengths must agree")
        object.__setattr__(self, "t_s", t)
        object.__setattr__(self, "xy", xy)
        object.__setattr__(self, "phase", np.asarray(self.phase, dtype=str))

    def __len__(self) -> int:
        return len(self.t_s)

    @property
    def occupied(self) -> np.ndarray:
        """(T,) bool: a person is in the room at this step."""
        return np.isfinite(self.xy).all(axis=1)

    @property
    def durations_s(self) -> np.ndarray:
        """(T,) time each step's decision stays applied, s: ``t[k+1] - t[k]``, last = ``dt_s``."""
        return np.diff(self.t_s, append=self.t_s[-1] + self.dt_s) if len(self.t_s) else self.t_s.copy()

    def to_csv(self, path: str | Path) -> None:
        """Write ``t_s,x_m,y_m`` rows (empty x, y = nobody); :func:`load_csv_trajectory` reads it back."""
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["t_s", "x_m", "y_m"])
            for t, (x, y) in zip(self.t_s, self.xy):
                w.writerow([repr(float(t)), "" if not math.isfinite(x) else repr(float(x)),
                            "" if not math.isfinite(y) else repr(float(y))])


# ---------------------------------------------------------------------------- geometry helpers
def _body_margin(sc) -> float:
    """Half the larger horizontal body side, m: closest approach of the body centre to a wall."""
    return 0.5 * max(sc.user.width_m, sc.user.depth_m)


def door_point(sc) -> np.ndarray:
    """Body-centre position (2,) m just inside the door: on ``door_wall`` at ``door_offset_m``,
    ``body_margin`` away from the wall (and from the corners)."""
    t, L, W, m = sc.trajectory, sc.room.length_m, sc.room.width_m, _body_margin(sc)
    along_x = min(max(t.door_offset_m, m), L - m)
    along_y = min(max(t.door_offset_m, m), W - m)
    return np.array({"y0": (along_x, m), "y1": (along_x, W - m),
                     "x0": (m, along_y), "x1": (L - m, along_y)}[t.door_wall], dtype=float)


def _seg_circle_dist(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Distance (m) from point ``c`` (2,) to segments ``a`` -> ``b`` ((K,2) or (2,))."""
    a, b = np.atleast_2d(a), np.atleast_2d(b)
    ab = b - a
    den = np.maximum((ab**2).sum(1), 1e-300)
    u = np.clip(((c - a) * ab).sum(1) / den, 0.0, 1.0)
    return np.hypot(*(a + u[:, None] * ab - c).T)


class _Sampler:
    """Rejection sampler of points in the non-activity area of I, kept ``clearance`` away
    from the MIC and inside the MEC and the room (by the body margin)."""

    def __init__(self, system, rng: np.random.Generator):
        sc = system.scenario
        self.rng = rng
        self.mec, self.mic = system.regions.mec, system.regions.mic
        self.clear = sc.trajectory.region_clearance_m
        m = _body_margin(sc)
        self.lo = np.maximum(np.asarray(self.mec.center) - self.mec.radius, m)
        self.hi = np.minimum(np.asarray(self.mec.center) + self.mec.radius,
                             [sc.room.length_m - m, sc.room.width_m - m])

    def ok(self, p: np.ndarray) -> np.ndarray:
        p = np.atleast_2d(p)
        d_mec = np.hypot(*(p - self.mec.center).T)
        d_mic = np.hypot(*(p - self.mic.center).T)
        return (d_mec <= self.mec.radius - self.clear) & (d_mic >= self.mic.radius + self.clear)

    def next_point(self, start: np.ndarray | None) -> np.ndarray:
        """A random point of the non-activity area whose straight path from ``start`` keeps
        ``clearance`` away from the MIC (so a walk in the non-activity area never enters W)."""
        for _ in range(50):
            p = self.lo + self.rng.random((256, 2)) * (self.hi - self.lo)
            good = self.ok(p)
            if start is not None:
                good &= _seg_circle_dist(np.broadcast_to(start, p.shape), p, self.mic.center) >= (
                    self.mic.radius + self.clear)
            if good.any():
                return p[np.flatnonzero(good)[0]]
        raise InputError("trajectory.region_clearance_m", self.clear,
                         "leaves no reachable non-activity area of the receiving plane for the representative walk")


# ---------------------------------------------------------------------------- knot sequences
class _Path:
    """Piecewise-linear path: knots (time, xy or None = absent) and a phase per segment."""

    def __init__(self) -> None:
        self.t = [0.0]
        self.p: list[np.ndarray | None] = [None]
        self.phase: list[str] = []

    @property
    def now(self) -> float:
        return self.t[-1]

    @property
    def here(self) -> np.ndarray | None:
        return self.p[-1]

    def empty(self, duration: float) -> None:
        self.t.append(self.now + duration)
        self.p.append(None)
        self.phase.append("empty")

    def appear(self, xy: np.ndarray) -> None:
        """Person appears at ``xy`` at the current time (zero-length knot)."""
        self.t.append(self.now)
        self.p.append(np.asarray(xy, float))
        self.phase.append("empty")

    def walk(self, to: np.ndarray, speed: float, phase: str) -> None:
        d = float(np.hypot(*(np.asarray(to) - self.here)))
        self.t.append(self.now + d / speed)
        self.p.append(np.asarray(to, float))
        self.phase.append(phase)

    def stay(self, duration: float, phase: str) -> None:
        self.t.append(self.now + duration)
        self.p.append(self.here)
        self.phase.append(phase)

    def disappear(self) -> None:
        self.t.append(self.now)
        self.p.append(None)
        self.phase.append("exit")

    def sample(self, dt: float, kind: str, end: float | None = None) -> TrajectoryData:
        """Sample at ``t = k dt`` for ``0 <= t < end`` (default: the last knot), vectorised."""
        end = self.now if end is None else end
        t = np.arange(int(math.floor(end / dt + 1e-9))) * dt
        kt = np.asarray(self.t)
        seg = np.clip(np.searchsorted(kt, t, side="right") - 1, 0, len(self.phase) - 1)
        # knots as arrays; absent knots are NaN
        kp = np.array([q if q is not None else (np.nan, np.nan) for q in self.p], dtype=float)
        t0, t1 = kt[seg], kt[seg + 1]
        u = np.where(t1 > t0, (t - t0) / np.where(t1 > t0, t1 - t0, 1.0), 0.0)[:, None]
        a, b = kp[seg], kp[seg + 1]
        xy = a + u * (b - a)
        absent = ~np.isfinite(a).all(1) | ~np.isfinite(b).all(1)
        xy[absent] = np.nan
        phase = np.asarray(self.phase, dtype=object)[seg].astype(str)
        return TrajectoryData(t, xy, phase, kind, dt)


# ---------------------------------------------------------------------------- generators
def representative_trajectory(system, rng: np.random.Generator) -> TrajectoryData:
    """The paper's Fig. 3 story on ``system``'s regions (see module docstring).

    Phases: ``empty`` (``empty_before_s``), ``enter`` (door to the first non-activity
    waypoint), ``wander`` (random waypoints in the non-activity area for ``wander_s``),
    ``approach`` (walk to the MIC centre), ``dwell`` (``dwell_s`` still), ``depart``
    (walk back out to a non-activity waypoint), ``wander`` (``wander_back_s``), ``exit``
    (walk to the door), ``empty`` (``empty_after_s``). Walking speed ``walk_speed_m_s``.
    """
    sc = system.scenario
    tr = sc.trajectory
    v = tr.walk_speed_m_s
    smp = _Sampler(system, rng)
    door = door_point(sc)
    path = _Path()
    path.empty(tr.empty_before_s)
    path.appear(door)
    path.walk(smp.next_point(door), v, "enter")

    def wander(duration: float) -> None:
        t_end = path.now + duration
        while path.now < t_end - 1e-9:
            nxt = smp.next_point(path.here)
            d = float(np.hypot(*(nxt - path.here)))
            left = (t_end - path.now) * v
            if d > left:  # truncate the last leg so the phase lasts exactly `duration`
                nxt = path.here + (nxt - path.here) * (left / d)
            path.walk(nxt, v, "wander")

    wander(tr.wander_s)
    path.walk(np.asarray(system.regions.mic.center, float), v, "approach")
    path.stay(tr.dwell_s, "dwell")
    path.walk(smp.next_point(None), v, "depart")  # leaving W: the path crosses the MIC by design
    wander(tr.wander_back_s)
    path.walk(door, v, "exit")
    path.disappear()
    path.empty(tr.empty_after_s)
    return path.sample(tr.dt_s, "representative")


def rwp_trajectory(system, rng: np.random.Generator) -> TrajectoryData:
    """Random waypoint in the room with ``visits`` entries through the door.

    Each visit: ``absence_s`` of empty room, appear at the door, then legs to uniform
    random waypoints (body margin from the walls) at a speed uniform in
    ``[speed_min_m_s, speed_max_m_s]`` with a pause uniform in ``[pause_min_s, pause_max_s]``
    at each waypoint, and finally a walk back to the door. A visit's in-room time budget is
    ``(duration_s - visits * absence_s) / visits``; a waypoint is only added while the walk
    back to the door still fits in it. The total is exactly ``duration_s`` (padded empty).
    """
    sc = system.scenario
    tr = sc.trajectory
    budget = (tr.duration_s - tr.visits * tr.absence_s) / tr.visits
    if budget <= 0:
        raise InputError("trajectory.duration_s", tr.duration_s,
                         f"must exceed visits * absence_s = {tr.visits * tr.absence_s} s")
    m = _body_margin(sc)
    lo, hi = np.array([m, m]), np.array([sc.room.length_m - m, sc.room.width_m - m])
    door = door_point(sc)
    path = _Path()
    for _ in range(tr.visits):
        path.empty(tr.absence_s)
        path.appear(door)
        t_end = path.now + budget
        while True:
            wp = lo + rng.random(2) * (hi - lo)
            v = rng.uniform(tr.speed_min_m_s, tr.speed_max_m_s)
            pause = rng.uniform(tr.pause_min_s, tr.pause_max_s)
            back = float(np.hypot(*(door - wp))) / tr.speed_min_m_s
            if path.now + float(np.hypot(*(wp - path.here))) / v + pause + back > t_end:
                break
            path.walk(wp, v, "walk")
            path.stay(pause, "pause")
        path.walk(door, tr.speed_min_m_s, "exit")
        path.disappear()
    if path.now < tr.duration_s:
        path.empty(tr.duration_s - path.now)
    return path.sample(tr.dt_s, "rwp", end=tr.duration_s)


def load_csv_trajectory(path: str | Path, room=None, dt_s: float | None = None) -> TrajectoryData:
    """Read a ``t, x, y`` CSV track (s, m, m); an empty x and y cell = nobody in the room.

    Parsing and its rules are :func:`isci.tracks.read_track_csv` (one-line errors naming the
    file, the line and the rule). ``dt_s`` (default: the median time step) is the duration
    of the last sample.
    """
    t_arr, xy_arr = read_track_csv(path, room)
    if dt_s is None:
        dt_s = float(np.median(np.diff(t_arr))) if len(t_arr) > 1 else 1.0
    phase = np.where(np.isfinite(xy_arr).all(1), "csv", "empty")
    return TrajectoryData(t_arr, xy_arr, phase, "csv", float(dt_s))


def generate_trajectory(system, rng: np.random.Generator | None = None, kind: str | None = None) -> TrajectoryData:
    """The trajectory of ``system.scenario.trajectory`` (or of ``kind``).

    Parameters
    ----------
    system : isci.system.System
        Supplies the scenario, the room and the regions (MEC, MIC).
    rng : numpy.random.Generator, optional
        Source of every random choice; default ``scenario.rng("trajectory")``.
    kind : {"representative", "rwp", "csv"}, optional
        Overrides ``scenario.trajectory.kind``.
    """
    sc = system.scenario
    kind = kind or sc.trajectory.kind
    rng = sc.rng("trajectory") if rng is None else rng
    if kind != "csv":  # a track file is bounded by its size (load_csv_trajectory)
        resources.check_trajectory(sc if kind == sc.trajectory.kind else sc.with_overrides({"trajectory.kind": kind}))
    if kind == "representative":
        return representative_trajectory(system, rng)
    if kind == "rwp":
        return rwp_trajectory(system, rng)
    if kind == "csv":
        if not sc.trajectory.csv_path:
            raise InputError("trajectory.csv_path", None, "kind='csv' needs a csv_path")
        return load_csv_trajectory(sc.trajectory.csv_path, sc.room, sc.trajectory.dt_s)
    raise InputError("trajectory.kind", kind, "must be 'representative', 'rwp' or 'csv'")
