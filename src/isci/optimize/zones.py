r"""Lighting problems for several occupants (issue 11): the union of region constraints, personal zones.

Union of region constraints (the paper's rule generalised)
----------------------------------------------------------
The paper (Sec. III) lights the room in uniformity mode when the user is in the receiving
plane I and in enhanced mode when the user is in the activity area W. With several occupants
the constraints each occupant's region calls for are combined:

* nobody in I: ``no_user`` (every LED at P_min);
* someone in I \\ W only: the uniformity QP (Eqs. 18-20: illuminance in [E_min_u, E_max_u]
  over I, minimum variance of the SNR over I);
* someone in W only: the enhanced LP (Eqs. 21-22 over W);
* both: the rows of each occupant's region: illuminance >= E_min_u over the non-activity
  area I \ W with the enhanced ceiling E_max_e as its upper bound, and the enhanced rows over
  W (illuminance in [E_min_e, E_max_e], SNR threshold); the uniformity objective (variance
  of the SNR over I). With the uniformity ceiling E_max_u on I \ W (or rows over all of I)
  the paper room cannot meet both (5.4 % short: the LEDs that light W to 800 lx put more
  than 1500 lx on neighbouring points of I \ W).

Only four combinations exist, so they are solved once per scenario (constraint generation,
verification and fallback of :func:`isci.optimize.modes.solve_problem`).

Personal zones (beyond the paper)
---------------------------------
Around each occupant at ``x_b``: a task disc ``|x - x_b| <= r`` with illuminance in
``[zone_task_lx, zone_max_lx]`` (and ``H p >= P_r,req``, the SNR threshold, when the
occupants use VLC), a surround band ``r < |x - x_b| <= r + band`` with illuminance >=
``zone_surround_lx`` (EN 12464-1: one step below the task level, 500 -> 300 lx), and
every other receiving-plane point of the room >= ``zone_background_lx``; minimise the total
power (an LP). Rows are grid points of the receiving plane (``system.xy``) at desk height.
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np

from .modes import ModeResult, solve_no_user, solve_problem, system_problems
from .problems import GridProblem, RowBlock

__all__ = ["union_problem", "union_modes", "personal_zone_problem", "PersonalZones", "COMBOS"]

#: region combinations of the union rule: (someone in I \ W, someone in W)
COMBOS = ((False, False), (True, False), (False, True), (True, True))


def union_problem(system, non_activity: bool, activity: bool) -> GridProblem | None:
    """The union problem of one combination (None for nobody in I)."""
    probs = system_problems(system)
    if non_activity and not activity:
        return probs["uniformity"]
    if activity and not non_activity:
        return probs["enhanced"]
    if not activity and not non_activity:
        return None
    u, e = probs["uniformity"], probs["enhanced"]
    md = system.scenario.modes
    nw = system.masks["receiving"] & ~system.masks["activity"]  # I \ W: the non-activity occupant's region
    ub = RowBlock("illuminance", system.illum_per_w[nw], md.e_min_u, md.e_max_e, system.xy[nw], "lx")
    return GridProblem([ub] + list(e.blocks), u.p_lo.copy(), u.p_hi.copy(), np.zeros(u.M),
                       None if u.Q is None else u.Q.copy(), {"mode": "union"})


def union_modes(system) -> dict[tuple[bool, bool], ModeResult]:
    """Solved power vectors of the four combinations ``(in I \\ W, in W)``."""
    sc = system.scenario
    out = {}
    for combo in COMBOS:
        prob = union_problem(system, *combo)
        if prob is None:
            out[combo] = solve_no_user(system.n_leds, sc.leds.p_min_w)
        else:
            name = {(True, False): "uniformity", (False, True): "enhanced", (True, True): "union"}[combo]
            out[combo] = solve_problem(prob, name, "auto", noise=system.noise, region="the occupied regions")
    return out


def personal_zone_problem(system, occupants_xy, vlc: bool | None = None) -> GridProblem:
    """Personal-zone LP for occupants at ``occupants_xy`` (n, 2), m (see module docstring)."""
    sc = system.scenario
    o, led = sc.occupants, sc.leds
    vlc = o.zone_vlc if vlc is None else vlc
    xy = system.xy
    X = np.asarray(occupants_xy, float).reshape(-1, 2)
    M = system.n_leds
    if len(X):
        d = np.min(np.hypot(xy[:, None, 0] - X[None, :, 0], xy[:, None, 1] - X[None, :, 1]), axis=1)
    else:
        d = np.full(len(xy), np.inf)
    task = d <= o.zone_radius_m
    band = (d > o.zone_radius_m) & (d <= o.zone_radius_m + o.zone_band_m)
    rest = ~(task | band)
    E = system.illum_per_w
    blocks = [RowBlock("illuminance", E[task], o.zone_task_lx, o.zone_max_lx, xy[task], "lx"),
              RowBlock("illuminance", E[band], o.zone_surround_lx, None, xy[band], "lx"),
              RowBlock("illuminance", E[rest], o.zone_background_lx, None, xy[rest], "lx")]
    if vlc:
        blocks.append(RowBlock("snr", system.gain[task], system.required_received_power_w, None, xy[task], "W"))
    blocks = [b for b in blocks if b.A.shape[0]]
    return GridProblem(blocks, np.full(M, float(led.p_min_w)), np.full(M, float(led.p_max_w)), np.ones(M), None,
                       {"mode": "personal"})


class PersonalZones:
    """Personal-zone powers for occupant positions, solved on demand and cached.

    Positions are snapped to ``snap_m`` (default 0.1 m) before solving (the disc radius
    absorbs the snap), so a standing or sitting occupant costs one solve.
    """

    def __init__(self, system, snap_m: float = 0.1, cache: int = 512):
        self.system = system
        self.snap = float(snap_m)
        self._cache: OrderedDict = OrderedDict()
        self.size = int(cache)
        self.solves = 0
        self.hits = 0

    def powers(self, occupants_xy) -> ModeResult:
        X = np.asarray(occupants_xy, float).reshape(-1, 2)
        q = np.round(X / self.snap).astype(int)
        key = tuple(sorted(map(tuple, q.tolist())))
        hit = self._cache.get(key)
        if hit is not None:
            self.hits += 1
            self._cache.move_to_end(key)
            return hit
        self.solves += 1
        if not key:
            res = solve_no_user(self.system.n_leds, self.system.scenario.leds.p_min_w)
            res.mode = "personal"
        else:
            prob = personal_zone_problem(self.system, np.asarray(key, float) * self.snap)
            res = solve_problem(prob, "personal", "auto", noise=self.system.noise, region="the personal zones")
        self._cache[key] = res
        if len(self._cache) > self.size:
            self._cache.popitem(last=False)
        return res
