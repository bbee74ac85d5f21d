"""Recover a LED layout whose baseline statistics match the paper's (paper Sec. IV-A).

The paper draws its M = 8 LEDs "randomly" and does not publish them. We search seeded
uniform layouts (the scenario's ``layout = "random"`` generator: ``leds.seed``, ``count``,
``wall_margin_m``) for the one whose baseline region statistics (every LED at
``p_fixed_w``) are closest to the paper's:

==========================================  ========
reference plane: SNR > Lambda_avg / < dev   57.85 % / 10.91 %
MEC plane I:     SNR > Lambda_avg / < dev   79.31 % / 0.00 %
MIC area W:      SNR > Lambda_avg / < dev   100 % / 0.00 %
SNR variance on I (dB^2)                    1.99
==========================================  ========

Distance (documented choice)::

    D = sum_j (pct_j - paper_j)^2  +  w_var (var_I - 1.99)^2,      w_var = 100 pp^2 / dB^4,

i.e. the six percentages in percentage points and the variance weighted so that 0.1 dB^2
off costs as much as 1 percentage point off. Both lighting modes (uniformity QP and
enhanced LP) must be feasible for a layout to be accepted.

Speed: every seed is screened on a coarse grid (``screen_spacing_m``, default 0.1 m: the
region statistics are area shares and move by well under a percentage point between 0.1 m
and 0.05 m); the ``top`` best are confirmed at the scenario's own grid spacing (0.05 m) and
checked for feasibility, best first.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..errors import InputError, SolverError
from ..scenario import Scenario, scenario_from_dict

__all__ = ["PAPER_BASELINE", "PAPER_ENHANCED_POWER_W", "VAR_WEIGHT", "baseline_stats", "layout_distance",
           "fit_layout", "FitResult", "leds_toml_lines", "calibrate_efficacy"]

# parameters.md, "What the paper reports" (baseline, paper Sec. IV-A)
PAPER_BASELINE = {
    "ref_above_avg_pct": 57.85, "ref_below_dev_pct": 10.91,
    "mec_above_avg_pct": 79.31, "mec_below_dev_pct": 0.00,
    "mic_above_avg_pct": 100.0, "mic_below_dev_pct": 0.00,
    "mec_var_db2": 1.99,
}
VAR_WEIGHT = 100.0  # pp^2 per (dB^2)^2
PAPER_ENHANCED_POWER_W = 300.06  # paper Sec. IV-B: optimised total power of the enhanced mode


def baseline_stats(system) -> dict:
    """The seven baseline numbers of :data:`PAPER_BASELINE` for one system (%, dB^2)."""
    r = system.region_metrics(system.baseline_powers())
    return {
        "ref_above_avg_pct": r["reference"]["snr_above_avg_pct"], "ref_below_dev_pct": r["reference"]["snr_below_dev_pct"],
        "mec_above_avg_pct": r["receiving"]["snr_above_avg_pct"], "mec_below_dev_pct": r["receiving"]["snr_below_dev_pct"],
        "mic_above_avg_pct": r["activity"]["snr_above_avg_pct"], "mic_below_dev_pct": r["activity"]["snr_below_dev_pct"],
        "mec_var_db2": r["receiving"]["snr_db"]["var_db2"],
    }


def layout_distance(stats: dict) -> float:
    """D = sum of squared percentage-point differences + VAR_WEIGHT (var - 1.99)^2 (see module)."""
    d = 0.0
    for k, target in PAPER_BASELINE.items():
        v = stats[k]
        if v is None:
            return float("inf")
        d += (VAR_WEIGHT if k == "mec_var_db2" else 1.0) * (float(v) - target) ** 2
    return float(d)


@dataclass
class FitResult:
    """Outcome of :func:`fit_layout`: the best accepted seed and its layout and statistics."""

    seed: int
    positions_m: list
    stats: dict
    distance: float
    screened: int
    confirmed: list = field(default_factory=list)  # [{seed, distance, screen_distance, feasible}]
    settings: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"seed": self.seed, "positions_m": self.positions_m, "stats": self.stats, "distance": self.distance,
                "paper": PAPER_BASELINE, "var_weight": VAR_WEIGHT, "screened": self.screened,
                "confirmed": self.confirmed, "settings": self.settings}


def _random_layout_scenario(base: Scenario, seed: int, count: int, margin: float, spacing: float | None) -> Scenario:
    d = base.to_dict()
    leds = d["leds"]
    leds.pop("positions_m", None)
    leds.update(layout="random", count=int(count), seed=int(seed), wall_margin_m=float(margin))
    if spacing is not None:
        d["receiver"]["grid_spacing_m"] = float(spacing)
    return scenario_from_dict(d)


def fit_layout(scenario: Scenario, count: int = 500, seed_start: int = 0, *, n_leds: int | None = None,
               wall_margin_m: float = 0.25, screen_spacing_m: float = 0.1, top: int = 10,
               progress: bool = True) -> FitResult:
    """Search seeds ``seed_start .. seed_start + count - 1`` for the best-matching layout.

    Parameters
    ----------
    scenario : Scenario
        Everything but the layout (room, optics, noise, bounds) is taken from it.
    count : int
        Number of seeded layouts screened.
    n_leds : int, optional
        LEDs per layout (default: as many as the scenario has).
    wall_margin_m : float
        Random layouts keep LEDs this far from the walls, m.
    screen_spacing_m : float
        Grid spacing of the screening pass, m.
    top : int
        Best screened seeds confirmed at the scenario's grid spacing and checked for feasibility.
    """
    from ..system import System

    if count < 1:
        raise InputError("--count", count, "must be >= 1")
    if seed_start < 0:
        raise InputError("--seed-start", seed_start, "must be >= 0")
    if top < 1:
        raise InputError("--top", top, "must be >= 1")
    if n_leds is not None and (isinstance(n_leds, bool) or int(n_leds) != n_leds or n_leds < 3):
        raise InputError("--leds", n_leds, "must be an integer >= 3 (the regions need a hull of three LEDs)")
    M = int(n_leds if n_leds is not None else len(scenario.led_xy()))
    seeds = range(seed_start, seed_start + count)
    from .. import progress as _progress

    screen, last_error = [], None
    for s in _progress.wrap(seeds, desc="screening layouts", unit="layout", show=None if progress else False):
        try:
            sys_c = System(_random_layout_scenario(scenario, s, M, wall_margin_m, screen_spacing_m))
        except InputError as err:  # degenerate layout (collinear hull ...): skip
            last_error = err
            continue
        screen.append((layout_distance(baseline_stats(sys_c)), s))
    if not screen:
        field, value = ("--leds", M) if n_leds is not None else ("--wall-margin", wall_margin_m)
        raise InputError(field, value, f"none of the {count} random layouts is usable with {M} LEDs and a "
                                       f"{wall_margin_m} m wall margin (last problem: {last_error})")
    screen.sort()
    from ..optimize import solve_modes

    confirmed, best = [], None
    for dist_c, s in screen[:top]:
        sc_s = _random_layout_scenario(scenario, s, M, wall_margin_m, None)
        sys_f = System(sc_s)
        st = baseline_stats(sys_f)
        dist = layout_distance(st)
        modes = solve_modes(sys_f)
        feasible = all(modes[m].status == "optimal" for m in ("uniformity", "enhanced"))
        confirmed.append({"seed": s, "screen_distance": dist_c, "distance": dist, "feasible": feasible})
        if feasible and (best is None or dist < best[0]):
            best = (dist, s, sys_f.led_xy, st)
    if best is None:
        raise InputError("--count", count, f"no layout among the {top} best screened has both modes feasible; "
                                           "search more seeds")
    dist, s, xy, st = best
    return FitResult(seed=s, positions_m=[[round(float(x), 4), round(float(y), 4)] for x, y in xy], stats=st,
                     distance=dist, screened=len(screen), confirmed=confirmed,
                     settings={"count": count, "seed_start": seed_start, "n_leds": M, "wall_margin_m": wall_margin_m,
                               "screen_spacing_m": screen_spacing_m, "top": top})


def leds_toml_lines(res: FitResult) -> list[str]:
    """TOML lines for the ``[leds]`` section: the layout as explicit coordinates, with provenance."""
    st = res.settings
    return [
        f"# Layout recovered by `isci fit-layout --count {st['count']} --seed-start {st['seed_start']}`:",
        f"# uniform random layouts (M = {st['n_leds']}, {st['wall_margin_m']} m from the walls, seeds "
        f"{st['seed_start']}..{st['seed_start'] + st['count'] - 1}) screened at {st['screen_spacing_m']} m,",
        f"# the best {st['top']} confirmed at the scenario grid; chosen: seed {res.seed}, distance D = {res.distance:.2f}",
        "# (D = sum of squared differences of the six baseline percentages in pp + 100 (var - 1.99 dB^2)^2,",
        "# both modes feasible; see docs/simulation.md).",
        'layout = "explicit"',
        "positions_m = [" + ", ".join(f"[{x:.4f}, {y:.4f}]" for x, y in res.positions_m) + "]",
    ]


def _enhanced_total_w(scenario: Scenario, eta: float) -> float | None:
    """Enhanced-mode total power (W) with luminous efficacy ``eta``; None if infeasible."""
    from ..optimize import solve_modes
    from ..system import System

    r = solve_modes(System(scenario.with_overrides({"leds.eta_lm_per_w": float(eta)})))["enhanced"]
    return float(r.total_power_w) if r.status == "optimal" else None


def calibrate_efficacy(scenario: Scenario, target_power_w: float = PAPER_ENHANCED_POWER_W, *,
                       lo: float = 20.0, hi: float = 683.0, tol_w: float = 1e-3) -> dict:
    """Luminous efficacy at which the enhanced mode needs ``target_power_w`` in total.

    The paper gives neither eta nor its LED layout, but reports one absolute, trajectory-free
    number that depends on eta: the enhanced-mode optimum of 300.06 W. Illuminance scales with
    ``eta * p`` and the default SNR threshold is the shot-limited SNR of a fixed illuminance,
    so the LP's optimum ``p*`` falls monotonically as eta grows (until the power bounds bind).
    Bisection on eta (lm/W) with the layout held fixed; an infeasible enhanced mode at low eta
    counts as "too much power".

    Returns
    -------
    dict
        ``eta_lm_per_w``, ``enhanced_total_power_w`` at that eta, ``target_power_w``, ``iterations``.
    """
    if scenario.leds.intensity_cd_per_w is not None:
        raise InputError("leds.intensity_cd_per_w", scenario.leds.intensity_cd_per_w,
                         "efficacy calibration needs leds.eta_lm_per_w instead")
    if not (target_power_w > 0 and math.isfinite(target_power_w)):
        raise InputError("--calibrate-eta", target_power_w, "target power must be a finite number > 0 W")
    n = len(scenario.led_xy())
    p_lo, p_hi = n * scenario.leds.p_min_w, n * scenario.leds.p_max_w
    if not p_lo <= target_power_w <= p_hi:
        raise InputError("--calibrate-eta", target_power_w,
                         f"target unreachable: the enhanced-mode total of {n} LEDs lies in [{p_lo:g}, {p_hi:g}] W "
                         f"(leds.p_min_w and leds.p_max_w) whatever the efficacy")
    seen: list[tuple[float, float]] = []  # (eta, total) of every feasible evaluation

    def too_much(eta: float) -> tuple[bool, float | None]:
        try:
            t = _enhanced_total_w(scenario, eta)
        except SolverError:  # at the edge of feasibility the LP may be inconsistent: not usable
            t = None
        if t is not None:
            seen.append((eta, t))
        return (t is None or t > target_power_w), t

    def unreachable(detail: str) -> InputError:
        if seen:
            lo_t, hi_t = min(t for _, t in seen), max(t for _, t in seen)
            etas = [e for e, _ in seen]
            rng = (f"achievable totals found: {lo_t:.2f} .. {hi_t:.2f} W for eta in "
                   f"[{min(etas):.4g}, {max(etas):.4g}] lm/W")
        else:
            rng = "the enhanced mode is infeasible at every eta tried"
        return InputError("--calibrate-eta", target_power_w, f"target unreachable: {detail}; {rng}")

    # Bracket by a geometric scan upwards: at very high eta even p_min exceeds e_max_e and the
    # mode is infeasible again, so the upper end cannot simply be a large number.
    lo_much, t_lo = too_much(lo)
    if not lo_much:
        raise unreachable(f"the enhanced mode needs only {t_lo:.2f} W already at eta = {lo} lm/W")
    it, t, bracket = 0, None, None
    eta = lo
    while eta < hi:
        nxt = min(eta * 1.25, hi)
        much, t_n = too_much(nxt)
        it += 1
        if not much:
            bracket, t = (eta, nxt), t_n
            break
        eta = nxt
    if bracket is None:
        raise unreachable(f"no eta in [{lo}, {hi}] lm/W gives it with this layout and these bounds")
    lo, hi = bracket
    while it < 200:
        it += 1
        mid = 0.5 * (lo + hi)
        much, t_mid = too_much(mid)
        if much:
            lo = mid
        else:
            hi, t = mid, t_mid
        if abs(t - target_power_w) <= tol_w or hi - lo < 1e-9 * hi:
            break
    if t is None or abs(t - target_power_w) > max(10 * tol_w, 1e-4 * target_power_w):
        # the bisection closed in on the edge of feasibility, not on the target
        raise unreachable(f"the enhanced-mode total jumps past {target_power_w:g} W at the edge of feasibility "
                          f"(eta = {hi:.4g} lm/W)")
    return {"eta_lm_per_w": hi, "enhanced_total_power_w": t, "target_power_w": target_power_w, "iterations": it}
