"""The safeguarded controller (issue 10): robust sensing, tracking and a controller occupants accept.

Consumes **raw** sensing-PD readings one sample at a time::

    ctl = SafeController(system, sensing, modes, control=scenario.control)
    d = ctl.step(reading_w, t_s)     # reading (N,) W taken under ctl.powers_w; -> SafeDecision
    ctl.powers_w                     # commanded powers (M,) W now applied (fading)
    s = ctl.state_dict(); ctl2.load_state_dict(s)   # JSON-serialisable, survives restarts

Per step (docs/robustness.md):

1. signed change ``y = r - ref(p)`` against the tracked empty-room reference
   (:class:`isci.sensing.reference.ReferenceTracker`) at the powers in force, whatever they
   are (fades): the fingerprints at actual outputs a are ``D a`` exactly
   (:class:`isci.sensing.robust.RobustMatcher`, common-mode light changes projected out,
   excluded PDs dropped), anchored on the room's common mode last seen with nobody detected
   (the person's common mode must be explained too, unless the room's changed since);
2. PD health (dead / stuck / noisy / drift, :class:`isci.sensing.health.PDHealthMonitor`)
   and LED monitor (an LED not following its command); a new LED flag re-solves the modes
   with that LED's actual output fixed (:func:`isci.optimize.solve_problem` on the mode's
   :class:`GridProblem` with changed power bounds);
3. the reference is re-learned while vacant; while occupied only the LEDs' output factors
   are learned, from the residual the match leaves once the common mode and the person's
   sub-grid offset are projected out, and only while the person moves (a person is never
   absorbed; ``led_gain_tracking``); a detection no fingerprint explains is not a person;
4. alpha-beta tracker with gating (:class:`isci.control.tracker.AlphaBetaTracker`);
5. region with distance hysteresis ``hysteresis_m`` at the MEC and MIC, vacancy hold
   ``hold_s``, time hysteresis ``hysteresis_s`` on changes to a lower-power mode; a track
   that jumps (re-acquisition) into a region needing less light is not followed for
   ``hold_s`` (people walk, fingerprint ambiguities jump);
6. fades: a change of target powers is a linear ramp over ``fade_up_s`` (more total power)
   or ``fade_down_s`` (less), DALI fade times (IEC 62386-102: 0.7, 1.0, 1.4, 2.0, 2.8 s...).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import InputError, SolverError
from ..sensing.health import WALK_MAX_M_S, LEDMonitor, PDHealthMonitor
from ..sensing.reference import ReferenceTracker
from ..sensing.robust import RobustMatcher
from .controller import MODE_OF_REGION, MODES, Decision
from .tracker import AlphaBetaTracker

__all__ = ["SafeController", "SafeDecision", "VACANT_CONFIRM_S", "TAU_OCCUPIED_S"]

VACANT_CONFIRM_S = 1.0   #: nobody detected this long before the reference is re-learned, s
TAU_OCCUPIED_S = 60.0    #: decay time of the reference trend while occupied (nothing is learned then), s
GAIN_MIN_SPEED_M_S = 0.3  #: LED output factors are tracked only while the track moves at least this fast, m/s
GAIN_RATE = 0.01          #: random-walk rate of an LED's output factor, per sqrt(s) (0.3 % per 60 s ramp: 0.005 /s)
GAIN_MISMATCH_VAR = 1e4   #: variance floor of the table's mismatch per whitened dimension for a moving person
GAIN_MISMATCH_REL = 3e-3  #: ... plus this fraction of the detection statistic per degree of freedom (signature energy)
GAIN_P0 = 0.02            #: prior std of the occupied output factors at the start of an occupancy
GAIN_APPLY_STEPS = 10     #: the factors are estimated every this many tracked samples (a batch) ...
GAIN_APPLY_MIN = 2e-3     #: ... and applied once an LED's estimate has moved this much (new fingerprints)


def _indices(mask) -> tuple:
    """Indices of the True entries of a bool array, as a tuple of ints (() if none)."""
    return tuple(np.flatnonzero(mask).tolist()) if mask.any() else ()


@dataclass(frozen=True)
class SafeDecision(Decision):
    """:class:`Decision` plus ``tracked_xy`` (2,) m (the position that drives the lights),
    ``present`` (someone detected within ``hold_s``), ``excluded_pds`` and ``flagged_leds``
    (tuples of indices) and ``events`` (faults flagged at this step)."""

    tracked_xy: np.ndarray = field(default_factory=lambda: np.full(2, np.nan))
    present: bool = False
    excluded_pds: tuple = ()
    flagged_leds: tuple = ()
    events: tuple = ()


_RANK = {"no_user": 0, "uniformity": 1, "enhanced": 2}


class SafeController:
    """Safeguarded controller (module docstring). Parameters as :class:`Controller` plus
    ``control`` (an :class:`isci.scenario.Control`, default the scenario's) and ``dt_s``
    (nominal sample period, default ``trajectory.dt_s``)."""

    def __init__(self, system, sensing, mode_results: dict, control=None, dt_s: float | None = None):
        missing = [m for m in MODES if m not in mode_results]
        if missing:
            raise InputError("mode_results", sorted(mode_results), f"missing modes {missing}")
        sc = system.scenario
        self.cfg = sc.control if control is None else control
        self.system = system
        self.sensing = sensing
        self.regions = system.regions
        self.dt_s = float(sc.trajectory.dt_s if dt_s is None else dt_s)
        self.base_powers = {m: np.asarray(mode_results[m].powers_w, float) for m in MODES}
        self.base_fallback = {m: bool(getattr(mode_results[m], "fallback", False)) for m in MODES}
        c = self.cfg
        self.ref = ReferenceTracker(sensing.empty_gain, c.reference_tau_s, TAU_OCCUPIED_S, self.dt_s)
        self.matcher = RobustMatcher(sensing, c.common_mode, self.ref.extra_var)
        window = max(4, int(round(c.health_window_s / self.dt_s)))
        self.health = PDHealthMonitor(sensing.N, window, c.health_threshold)
        self.led = LEDMonitor(sensing.empty_gain, c.health_threshold)
        self.tracker = AlphaBetaTracker(c.tracker_alpha, c.tracker_beta, c.gate_m, c.reacquire_steps)
        mec, mic = self.regions.mec, self.regions.mic
        self._mec = (float(mec.center[0]), float(mec.center[1]), float(mec.radius))
        self._mic = (float(mic.center[0]), float(mic.center[1]), float(mic.radius))
        self._room = tuple(float(v) for v in self.regions.room)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        self.ref.reset()
        self.health.reset()
        self.led.reset()
        self.tracker.reset()
        self.mode_powers_w = {m: p.copy() for m, p in self.base_powers.items()}
        self.mode_fallback = dict(self.base_fallback)
        self.resolved: dict = {}
        self.mode = "no_user"            # target mode
        self.region = "none"
        self.p = self.mode_powers_w["no_user"].copy()
        self._fade = None                # (p_start, p_target, t_start, duration)
        self._pending = None             # (mode, since_s): a lower-power mode waiting for hysteresis_s
        self.last_detect_s = -math.inf
        self.t_prev = None
        self._prev_res = None
        self._prev_p = self.p.copy()
        self._nstep = 0
        self._acc_p0 = None
        self._acc_dr = None
        self._prev_y = None
        self._prev_k = -1
        self._jump_hold = None
        self.last_match = None
        # the room's common-mode light change relative to the reference, last seen with nobody
        # detected (RobustMatcher.match's anchor: (whitened coordinates, their basis, previous
        # fix); here pattern coefficients): zero for the commissioned reference; shifted with
        # every change of the reference model (_shift_anchor); None from a room change seen
        # while occupied until the room is seen empty again
        self._cm = (np.zeros(self.matcher.patterns_for(self.sensing.N)), None, -1)
        self._gain_batch: list = []  # occupied samples not yet applied to the LED output factors
        self._gain_pending = np.zeros(self.sensing.M)  # factor updates estimated, not yet applied

    @property
    def powers_w(self) -> np.ndarray:
        """(M,) commanded powers now applied, W; the next reading is taken under them."""
        return self.p

    def state_dict(self) -> dict:
        """JSON-serialisable state of every component (reference, health, LED monitor,
        tracker, safeguards); :meth:`load_state_dict` restores it."""
        fade = None
        if self._fade is not None:
            fade = {"p_start_w": self._fade[0].tolist(), "p_target_w": self._fade[1].tolist(),
                    "t_start_s": self._fade[2], "duration_s": self._fade[3]}
        return {
            "version": 1,
            "reference": self.ref.state_dict(), "health": self.health.state_dict(),
            "led_monitor": self.led.state_dict(), "tracker": self.tracker.state_dict(),
            "controller": {
                "mode": self.mode, "region": self.region, "powers_w": self.p.tolist(), "fade": fade,
                "pending": None if self._pending is None else list(self._pending),
                "last_detect_s": None if not math.isfinite(self.last_detect_s) else self.last_detect_s,
                "t_prev_s": self.t_prev, "steps": self._nstep, "prev_powers_w": self._prev_p.tolist(),
                "prev_fix_index": self._prev_k,
                "jump_hold": None if self._jump_hold is None else list(self._jump_hold),
                "prev_change_w": None if self._prev_y is None else [float(v) for v in self._prev_y],
                "prev_residual_w": None if self._prev_res is None else
                [None if not np.isfinite(v) else float(v) for v in self._prev_res],
                "mode_powers_w": {m: p.tolist() for m, p in self.mode_powers_w.items()},
                "mode_fallback": dict(self.mode_fallback), "resolved": self.resolved,
                # the LED test's sums over a command change in progress (a restart mid-fade
                # resumes the same test)
                "led_test_from_w": None if self._acc_p0 is None else self._acc_p0.tolist(),
                "led_test_sum": None if self._acc_dr is None else [float(v) for v in self._acc_dr],
                "led_gain_pending": self._gain_pending.tolist(),
                "common_mode_anchor": None if self._cm is None else
                [float(v) for v in self.matcher.coefficients(self._cm)],
                "led_gain_batch": [{"index": k, "powers_w": pp.tolist(),
                                    "residual_w": [None if not np.isfinite(v) else float(v) for v in res],
                                    "stat_per_dof": sd, "dt_s": dt} for k, pp, res, sd, dt, _ in self._gain_batch],
            },
        }

    def load_state_dict(self, d: dict) -> None:
        self.ref.load_state_dict(d["reference"])
        self.health.load_state_dict(d["health"])
        self.led.load_state_dict(d["led_monitor"])
        self.tracker.load_state_dict(d["tracker"])
        c = d["controller"]
        self.mode, self.region = c["mode"], c["region"]
        self.p = np.asarray(c["powers_w"], float)
        f = c["fade"]
        self._fade = None if f is None else (np.asarray(f["p_start_w"], float), np.asarray(f["p_target_w"], float),
                                             float(f["t_start_s"]), float(f["duration_s"]))
        self._pending = None if c["pending"] is None else (c["pending"][0], float(c["pending"][1]))
        self.last_detect_s = -math.inf if c["last_detect_s"] is None else float(c["last_detect_s"])
        self.t_prev = c["t_prev_s"]
        self._nstep = int(c["steps"])
        self._prev_p = np.asarray(c["prev_powers_w"], float)
        self._prev_k = int(c["prev_fix_index"])
        jh = c.get("jump_hold")
        self._jump_hold = None if jh is None else (jh[0], float(jh[1]))
        self._prev_y = None if c["prev_change_w"] is None else np.asarray(c["prev_change_w"], float)
        a0, ad = c.get("led_test_from_w"), c.get("led_test_sum")
        self._acc_p0 = None if a0 is None else np.asarray(a0, float)
        self._acc_dr = None if ad is None else np.asarray(ad, float)
        self._gain_batch = [(int(b["index"]), np.asarray(b["powers_w"], float),
                             np.array([np.nan if v is None else v for v in b["residual_w"]], float),
                             float(b["stat_per_dof"]), float(b["dt_s"]), None) for b in c.get("led_gain_batch", [])]
        self._gain_pending = np.asarray(c.get("led_gain_pending", np.zeros(self.sensing.M)), float)
        cm = c.get("common_mode_anchor", [0.0] * self.matcher.patterns_for(self.sensing.N))
        self._cm = None if cm is None else (np.asarray(cm, float), None, self._prev_k)
        pr = c["prev_residual_w"]
        self._prev_res = None if pr is None else np.array([np.nan if v is None else v for v in pr], float)
        self.mode_powers_w = {m: np.asarray(p, float) for m, p in c["mode_powers_w"].items()}
        self.mode_fallback = {m: bool(v) for m, v in c["mode_fallback"].items()}
        self.resolved = dict(c["resolved"])

    # ------------------------------------------------------------------ regions with hysteresis
    def region_of(self, x: float, y: float, current: str = "none") -> str:
        """Region of an estimate; with ``current`` the region is left only once the estimate
        is ``hysteresis_m`` outside its circle (entering needs the closed disc, as the paper)."""
        h = self.cfg.hysteresis_m
        L, W = self._room
        cx, cy, r = self._mec
        d_mec = math.hypot(x - cx, y - cy)
        in_room = 0.0 <= x <= L and 0.0 <= y <= W
        mx, my, rw = self._mic
        d_mic = math.hypot(x - mx, y - my)
        keep_i = current in ("activity", "non_activity")
        in_i = (in_room and d_mec <= r) or (keep_i and d_mec <= r + h)
        if not in_i:
            return "outside"
        in_w = d_mic <= rw or (current == "activity" and d_mic <= rw + h)
        return "activity" if in_w else "non_activity"

    # ------------------------------------------------------------------ LED re-solve
    def _resolve_modes(self) -> None:
        """Re-solve uniformity and enhanced with the flagged LEDs' actual output bounds."""
        from ..optimize.modes import solve_problem, system_problems

        sc = self.system.scenario
        M = self.sensing.M
        lo = np.full(M, sc.leds.p_min_w)
        hi = np.full(M, sc.leds.p_max_w)
        fixed = np.isfinite(self.ref.led_fixed)
        f = self.ref.led_factor
        lo = np.where(fixed, self.ref.led_fixed, lo * f)
        hi = np.where(fixed, self.ref.led_fixed, hi * f)

        def command(a):  # actual output -> command
            with np.errstate(divide="ignore", invalid="ignore"):
                return np.where(fixed, a, np.where(f > 0, a / f, sc.leds.p_min_w))

        self.mode_powers_w["no_user"] = command(lo)
        probs = system_problems(self.system)
        lo = np.clip(lo, 0.0, sc.leds.p_max_w)
        hi = np.clip(np.maximum(hi, lo), 0.0, None)
        for m in ("uniformity", "enhanced"):
            try:
                r = solve_problem(replace(probs[m], p_lo=lo.copy(), p_hi=hi.copy()), m, noise=self.system.noise)
            except SolverError as err:  # keep the powers in force and say so
                self.resolved[m] = {"status": "solver_error", "message": str(err)}
                continue
            self.mode_powers_w[m] = command(np.asarray(r.powers_w, float))
            self.mode_fallback[m] = bool(r.fallback)
            self.resolved[m] = {"status": r.status, "total_power_w": float(r.total_power_w),
                                "max_violation": float(r.max_violation),
                                "message": (r.diagnosis or {}).get("message") if r.diagnosis else None}
        self._set_target(self.mode, self.t_prev if self.t_prev is not None else 0.0, force=True)

    # ------------------------------------------------------------------ LED output factors
    def _track_gains(self, m, p, dt: float) -> None:
        """Track the LEDs' output factors from this sample's match ``m`` under powers ``p``.

        The whitened, common-mode-free post-match residual ``e = P (y - F_k*) / sigma`` is
        explained by each LED's change per unit fractional output ``P (p_i (G_i + D_k*i)) /
        sigma`` in a Kalman filter (:meth:`ReferenceTracker.gain_solve`; random walk
        ``GAIN_RATE``, prior ``GAIN_P0``). The match is on a candidate lattice, so the person
        is up to half a pitch off ``k*`` and the residual carries that offset's first-order
        signature ``dF/dx delta``, correlated with the walk and far above the noise near a PD
        (measured: it had moved healthy LEDs' factors by 5-14 % in a short walk). Both ``e``
        and the LED patterns are therefore also projected off the fingerprint's position
        derivatives at ``k*`` (:meth:`RobustMatcher.position_jacobian`, whitened: 2 of the 5
        dimensions left by the planar projection): the sub-grid offset is a nuisance
        marginalised out, not explained by LED gains. What remains of the mismatch
        (second order) grows with the signature's energy, so the measurement variance per
        dimension is ``GAIN_MISMATCH_VAR + GAIN_MISMATCH_REL stat / dof``. Over a walking
        person's fixes the mismatch left averages out while a drifting LED's pattern persists;
        a still person's mismatch would not, hence ``GAIN_MIN_SPEED_M_S``. The factors are
        applied every ``GAIN_APPLY_STEPS`` samples, so the fingerprints ``D a`` are recomputed
        at most that often; the samples of such a batch are only stored here and their
        information is computed at once, vectorised (:meth:`_gain_information`): a tracked
        sample costs a few microseconds, the batch one (S, M, n) computation."""
        self._gain_batch.append((int(m.index), p.copy(), m.residual, float(m.stat / max(m.dof, 1)), float(dt),
                                 m.prepared))
        if len(self._gain_batch) < GAIN_APPLY_STEPS:
            return
        ref = self.ref
        info, vec, dur = self._gain_information(self._gain_batch)
        self._gain_batch = []
        # the estimate not applied yet is in none of the batch's residuals: innovation e - U^T x
        self._gain_pending = self._gain_pending + ref.gain_solve(info, vec - info @ self._gain_pending, dur,
                                                                 GAIN_RATE, GAIN_P0)
        if float(np.abs(self._gain_pending).max()) < GAIN_APPLY_MIN:
            return  # not worth new fingerprints (and the leave-one-out tables at the new outputs)
        before = ref.reference(p)
        ref.add_factors(self._gain_pending)
        self._gain_pending = np.zeros(self.sensing.M)
        # the sample-to-sample tests (LED monitor, PD step test) compare with the previous
        # sample: express it in the new model, so a model update is not a change of the room
        jump = ref.reference(p) - before
        if self._prev_y is not None:
            self._prev_y = self._prev_y - jump
        if self._prev_res is not None:
            self._prev_res = self._prev_res - jump
        self._shift_anchor(jump, self.health.keep)  # the anchor too, relative to the new model

    def _walk_change_w(self, j: int, sigma_j: float, dt: float) -> float:
        """Largest whitened change of PD j's reading that the person located at the previous
        sample can make by walking for ``dt`` s: ``WALK_MAX_M_S dt |grad F_j| / sigma_j``, with
        ``grad F_j`` (W/m) the fingerprint's position gradient on PD j at the previous fix under
        the previous outputs (the lattice's central difference,
        :meth:`RobustMatcher.position_jacobian`, from state that survives a restart)."""
        k = self._prev_k
        hi, lo, inv = self.matcher.stencil()
        a_p = self.ref.actual(self._prev_p)
        D = self.sensing.D  # (K, M, N) W at the PDs per W of each LED
        g = (D[hi[k], :, j] @ a_p - D[lo[k], :, j] @ a_p) * inv[k]  # (2,) W/m
        return WALK_MAX_M_S * dt * math.hypot(float(g[0]), float(g[1])) / sigma_j

    def _shift_anchor(self, jump, keep) -> None:
        """Express the common-mode anchor relative to a reference that changed by ``jump`` (N,) W
        (``c - Q^T (jump w)`` in the anchor's basis; dropped if that basis is not at hand)."""
        cm = self._cm
        if cm is None or not np.any(jump):
            return
        prep = cm[1]
        if prep is not None and len(prep[1]) == int(keep.sum()):
            self._cm = (cm[0] - (jump[keep] * prep[1]) @ prep[9], prep, cm[2])
        else:
            self._cm = None

    def _gain_information(self, batch) -> tuple:
        """Information of a batch of occupied samples on the LED output factors: ``(info (M, M),
        vec (M,), duration_s)`` for :meth:`ReferenceTracker.gain_solve`, vectorised over the
        batch's S samples (one group per power vector in force: one, or a few during a fade).

        Per sample: ``U0 = (G + D_k*) p w`` (M, N) (whitened change per unit fractional output
        of each LED; zero rows for LEDs at a fixed output), ``r = (y - F_k*) w`` (N,), ``J``
        (2, n) the whitened, common-mode-free position derivatives of the fingerprint at k*,
        ``P2 = P - J^T (J J^T)^-1 J`` (n, n) the projector off the common mode and J (J = J0 P
        lies in range(P); a small ridge on ``J J^T`` covers an edge candidate with one
        derivative), and, since ``P2 P2 = P2``: ``U U^T = U0 P2 U0^T``, ``U e = U0 P2 r``."""
        ref, mt = self.ref, self.matcher
        M = self.sensing.M
        info = np.zeros((M, M))
        vec = np.zeros(M)
        groups: dict = {}
        for s_, smp in enumerate(batch):  # the match's table (None after a restart: recomputed)
            groups.setdefault(id(smp[5]) if smp[5] is not None else smp[1].tobytes(), []).append(s_)
        eye2 = np.eye(2)
        for idx in groups.values():
            pp, prep = batch[idx[0]][1], batch[idx[0]][5]
            # every PD is kept while tracking (the caller's condition): no masks, no NaN
            F, w, P, *_ = prep if prep is not None else mt._prepared(ref.actual(pp), self.health.keep)
            ks = np.fromiter((batch[i][0] for i in idx), np.intp, len(idx))
            R = np.stack([batch[i][2] for i in idx]) * w  # (S, n)
            rv = GAIN_MISMATCH_VAR + GAIN_MISMATCH_REL * np.fromiter((batch[i][3] for i in idx), float, len(idx))
            J = (mt.position_jacobian(F, ks) * w) @ P  # (S, 2, n)
            Jt = J.transpose(0, 2, 1)
            g = J @ Jt  # (S, 2, 2)
            g = g + ((g[:, 0, 0] + g[:, 1, 1]) * 1e-9 + 1e-300)[:, None, None] * eye2
            P2 = P - Jt @ np.linalg.solve(g, J)  # (S, n, n)
            U0 = (ref.G + self.sensing.D[ks]) * np.multiply.outer(pp, w)  # (S, M, N)
            if ref._any_fixed:
                U0[:, ref._fixed] = 0.0
            T = (U0 @ P2) / rv[:, None, None]  # (S, M, n)
            info += T.transpose(1, 0, 2).reshape(M, -1) @ U0.transpose(1, 0, 2).reshape(M, -1).T  # sum_s T U0^T
            vec += (T @ R[:, :, None]).sum(0)[:, 0]
        return info, vec, float(sum(smp[4] for smp in batch))

    # ------------------------------------------------------------------ fades
    def _set_target(self, mode: str, t_s: float, force: bool = False) -> None:
        if mode == self.mode and not force:
            return
        self.mode = mode
        # the occupied LED output factors are kept across a command change: they are gains, so
        # the reference stays right at the new powers (folding them into the additive b here,
        # as before, left the whole drift's change of pattern at the new powers unexplained:
        # 10x the reference error after a mode change under a depreciating LED0, and a healthy
        # short walk's lights dropped on the occupant). The LED monitor still judges the
        # response to the change against the untracked model (``dy_led_w`` in :meth:`step`).
        target = self.mode_powers_w[mode]
        up = float(target.sum()) > float(self.p.sum())
        dur = self.cfg.fade_up_s if up else self.cfg.fade_down_s
        self._fade = (self.p.copy(), target.copy(), float(t_s), float(dur))

    def _advance_fade(self, t_s: float, dt: float) -> None:
        if self._fade is None:
            return
        p0, p1, t0, dur = self._fade
        frac = 1.0 if dur <= 0 else min(1.0, (t_s - t0 + dt) / dur)
        self.p = p0 + (p1 - p0) * frac
        if frac >= 1.0:
            self.p = p1.copy()
            self._fade = None

    # ------------------------------------------------------------------ one step
    def step(self, reading, t_s: float) -> SafeDecision:
        """Process one raw reading (N,) W of the sensing PDs, taken at time ``t_s`` (s) under
        :attr:`powers_w`; update every safeguard; return the decision (powers to apply now)."""
        r = np.asarray(reading, float)
        dt = self.dt_s if self.t_prev is None else max(float(t_s) - self.t_prev, 1e-9)
        self.t_prev = float(t_s)
        p = self.p
        ref, health, led = self.ref, self.health, self.led
        ref.predict(dt)
        events = []
        self._nstep += 1
        led_done = False
        for _ in range(4):  # re-match after a new flag
            a = ref.actual(p)
            y = r - ref.reference(p)
            keep = health.keep
            m = self.matcher.match(y, a, keep, self._cm)
            if not self.cfg.health:
                break
            sig = m.sigma
            expected = a @ ref.G + ref.b
            res = m.residual  # signed post-match residual (N,) W, NaN on excluded PDs
            dr_w = None if self._prev_res is None else (res - self._prev_res) / (sig * math.sqrt(2.0))
            if self._prev_y is None:
                led_done = True
            # ---- LED test: the sample-to-sample change has one LED's pattern (incl. its share
            # of the person's signature), not a smooth common-mode one
            if self._prev_y is not None:
                # sample-to-sample change of the innovation, the person's signature at the
                # previous (trusted) fix under the old and new powers removed
                body = self.sensing.D[self._prev_k] if self._prev_k >= 0 else None
                a_p = ref.actual(self._prev_p)
                dy = (y - self._prev_y) if body is None else (y - self._prev_y) - (a - a_p) @ body
                dy_w = dy / sig  # whitened by one sample's std: an LED's delta comes out in W
                # the LED monitor judges a command change against the untracked model
                # (ReferenceTracker.actual_untracked: without the occupied output factors, whose
                # weak per-LED attribution would scale with the change and shift the blame
                # between nearly collinear LED patterns; measured: a stuck LED6 went unflagged):
                # dy_u = dy + (da - da_u) (G + D_k), exactly the change a fold of the factors
                # into b at the previous powers would show
                dy_led_w = dy_w
                moved = bool((p != self._prev_p).any())  # a command change since the previous sample
                if not ref._nominal and moved and (ref.occ_factor != 1.0).any():
                    a_u, a_pu = ref.actual_untracked(p), ref.actual_untracked(self._prev_p)
                    dy_led_w = dy_w + (((a - a_p) - (a_u - a_pu)) @ (ref.G if body is None else ref.G + body)) / sig
            if self.cfg.led_monitor and dr_w is not None and keep.sum() >= 3 and not led_done:
                dr_k = np.where(np.isfinite(dy_led_w[keep]), dy_led_w[keep], 0.0)
                # during a command change (fade) the per-sample changes are summed, so an LED
                # that follows its command only partly shows its whole error
                changing = self._acc_p0 is not None or moved
                if changing:
                    if self._acc_p0 is None:
                        self._acc_p0, self._acc_dr = self._prev_p.copy(), np.zeros(self.sensing.N)
                        led.window_s = 0.0
                    self._acc_dr = self._acc_dr + np.where(np.isfinite(dy_led_w), dy_led_w, 0.0)
                    dr_k = self._acc_dr[keep]
                    p_from = self._acc_p0
                    led.window_s += dt  # the summed change spans the walk since the change began
                else:
                    p_from = self._prev_p
                    led.window_s = dt
                a_prev = ref.actual(p_from)
                ev = None
                if float(dr_k @ dr_k) >= led.min_energy:  # only then the patterns are needed
                    w = 1.0 / sig[keep]
                    H_w = (ref.G if body is None else ref.G + body)[:, keep] * w[None, :]
                    C_w = self.matcher.C[keep, :1] * w[:, None]  # uniform light change only
                    a_u = ref.actual_untracked(p)
                    # the person's whitened fingerprint at the previous fix, current powers: the
                    # LED test's floor grows with what the walker changes of it (LEDMonitor.floor)
                    s_e = 0.0 if body is None else float(np.sum(((a @ body)[keep] * w) ** 2))
                    ev = led.update(t_s, dr_k, H_w, C_w, p, a_u, a_u - ref.actual_untracked(p_from), p - p_from,
                                    signature_energy=s_e)
                if not changing or ev is not None or self._fade is None:
                    self._acc_p0 = None
                if ev is not None:
                    i = ev["led"]
                    self._gain_batch = []  # the LED monitor's model is authoritative now (no more tracking)
                    self._gain_pending = np.zeros(self.sensing.M)
                    if ev["class"] == "depreciated":
                        ref.set_led(i, factor=ev["factor"])  # output / command
                    else:
                        ref.set_led(i, fixed_w=ev["actual_w"])
                    if ev["command_change"]:  # keep the reference at the previous powers unchanged
                        ref.b = ref.b + (a_prev - ref.actual(p_from)) @ ref.G
                    events.append({"led": i, "class": ev["class"], "t_s": float(t_s),
                                   "actual_w": float(ev["actual_w"])})
                    self._resolve_modes()
                    led_done = True
                    # the anchor is kept: the reference model now explains the LED's change, so
                    # the room relative to it is as before (measured: dropping it here left the
                    # seed-2 still person at no_user for 1.3 s after an LED3 death)
                    continue
            new = []
            if self._prev_y is not None:
                # the step test on the innovation itself (a match that jumps to absorb the fault
                # would hide it in the post-match residual)
                lm = self.last_match
                base = lm.loss / max(lm.dof, 1) if lm is not None and lm.detected else math.nan
                # what the located person's own walk can change on a PD in one sample (asked only
                # for a concentrated step): a step no larger is not marked (PDHealthMonitor.step_update)
                motion = None if self._prev_k < 0 else (lambda j: self._walk_change_w(j, sig[j], dt))
                new = health.step_update(t_s, np.where(keep, dy_w / math.sqrt(2.0), np.nan), keep, y / sig, sig,
                                         expected, base, motion)
            # vacant: no person (explained detection) for VACANT_CONFIRM_S; the noise test then
            # looks at the innovation itself
            vacant = (t_s - self.last_detect_s) >= VACANT_CONFIRM_S and (
                not m.detected or health.unexplained(m.stat, m.loss))
            new += health.update(t_s, r, sig, expected, (y / sig) if vacant else (res / sig), vacant)
            # leave-one-out only while one more exclusion leaves >= 4 degrees of freedom with the
            # planar patterns (with fewer, a person's table mismatch is too easily "explained" by
            # dropping a PD): with 8 PDs it flags one PD; others by the readings' statistics
            loo_ok = int(keep.sum()) - 1 - self.matcher.C.shape[1] >= 4
            if not new and m.detected and loo_ok and (health.needs_outlier_test(m.stat, m.loss)
                                                        or health.suspect.any() or health._step is not None):
                loo = self.matcher.loo_losses(y, a, keep)
                new = health.outlier_update(t_s, loo, m.loss / max(m.dof, 1), sig, expected)
            elif not new and not m.detected:
                health.clear_suspicion()
            if new:
                ref.frozen = health.flagged.copy()
                # the occupied LED factors are tracked with every PD kept only: dropped here
                # (their weakly attributed part would be wrong under the new projection)
                jump = -ref.reference(p)
                ref.discard_factors()
                self._gain_batch = []
                self._gain_pending = np.zeros(self.sensing.M)
                jump += ref.reference(p)
                if self._prev_y is not None:
                    self._prev_y = self._prev_y - jump
                if self._prev_res is not None:
                    self._prev_res = self._prev_res - jump
                events += [{"pd": j, "class": health.kind[j], "t_s": float(t_s)} for j in new]
                # the anchor follows the reference's change (the dropped LED factors); the mask's
                # change is converted in the next match
                self._shift_anchor(jump, keep)
                continue
            break
        self._prev_res = m.residual.copy()
        self._prev_y = y.copy()
        self._cm = None if m.common is None else m.anchor
        self._prev_k = int(m.index) if m.detected else -1
        self._prev_p = p.copy()
        self.last_match = m
        suspected = health.pending
        # a detection the fingerprints do not explain (and no PD / LED fault explains it either)
        # is not a person: a stale reference (drift absorbed nowhere yet, a departed person's
        # ghost); it is re-learned like an empty room
        unexplained = bool(m.detected) and health.unexplained(m.stat, m.loss)
        detected = bool(m.detected) and not unexplained
        # ---- reference: re-learned while vacant; while occupied only the common mode is
        # rejected per step (in the matcher), nothing is learned, so a person is never absorbed
        if not suspected:
            if not detected and (t_s - self.last_detect_s) >= VACANT_CONFIRM_S:
                ref.fold_factors(p)  # the occupied LED factors end with the occupancy
                self._gain_batch = []
                self._gain_pending = np.zeros(self.sensing.M)
                ref.update_vacant(r - ref.reference(p), dt)
            elif detected:
                ref.update_occupied(dt)
        # ---- tracking and presence
        if detected:
            self.last_detect_s = float(t_s)
        fix = m.xy if detected else np.full(2, np.nan)
        present = (t_s - self.last_detect_s) < self.cfg.hold_s or detected
        if self.cfg.tracker == "alpha-beta":
            xt = self.tracker.update(fix, dt) if present else None
            if not present:
                self.tracker.reset()
                xt = np.full(2, np.nan)
        else:
            xt = fix
        # ---- region, hold, hysteresis
        if not present:
            region = "none"
        elif np.isfinite(xt).all() and (detected or self.cfg.tracker == "alpha-beta"):
            region = self.region_of(float(xt[0]), float(xt[1]), self.region)
        else:
            region = self.region if self.region != "none" else "outside"
        # a re-acquisition jump of the track to a region needing less light (an ambiguity of
        # the fingerprints, not a walk: people do not jump) is not followed for hold_s, unless
        # the track comes back or nobody is detected any more
        if (self.cfg.tracker == "alpha-beta" and self.tracker.jumped and present
                and _RANK[MODE_OF_REGION[region]] < _RANK[MODE_OF_REGION[self.region]]):
            self._jump_hold = (self.region, float(t_s) + self.cfg.hold_s)
        if self._jump_hold is not None:
            held, until = self._jump_hold
            if not present or t_s >= until or _RANK[MODE_OF_REGION[region]] >= _RANK[MODE_OF_REGION[held]]:
                self._jump_hold = None
            else:
                region = held
        self.region = region
        want = MODE_OF_REGION[region]
        if region == "outside" and present and self.mode != "no_user" and not detected:
            want = self.mode
        if _RANK[want] < _RANK[self.mode] and present:
            if self._pending is None or self._pending[0] != want:
                self._pending = (want, float(t_s))
            if t_s - self._pending[1] + 1e-9 >= self.cfg.hysteresis_s:
                self._set_target(want, t_s)
                self._pending = None
        else:
            self._pending = None
            self._set_target(want, t_s)
        # ---- LED output factors while a moving person is detected (slow LED drift is ~98.5 %
        # common mode, so the projection hides it and nothing else would see it while occupied)
        # Not once the LED monitor has flagged an LED (its model of the outputs is then
        # authoritative; tracking on top of it once led to a healthy PD0 flagged after LED0
        # died). Only with every PD kept: with one excluded the matcher falls back to the uniform
        # pattern, which leaves the LED patterns (and the table's mismatch) 100x more energy,
        # and the weakly attributed estimate then hurts more than the drift (measured: walk
        # errors 0.25-0.4 m with PD4 / PD5 / PD0 excluded, against 0.05 m without tracking).
        # (the cheap scalar tests first; no PD flagged means every PD kept)
        if (detected and not suspected and self.cfg.led_gain_tracking and self.cfg.tracker == "alpha-beta"
                and math.hypot(self.tracker.v[0], self.tracker.v[1]) >= GAIN_MIN_SPEED_M_S and self.tracker.active
                and not health.flagged.any() and self.matcher.patterns_for(self.sensing.N) >= 3
                and not led.flagged.any()):
            self._track_gains(m, p, dt)
        self._advance_fade(t_s, dt)
        return SafeDecision(detected, m.xy if detected else np.full(2, np.nan), region, self.mode, self.p.copy(),
                            self.mode_fallback[self.mode], tracked_xy=np.asarray(xt, float),
                            present=bool(present), excluded_pds=_indices(health.flagged),
                            flagged_leds=_indices(led.flagged), events=tuple(events))
