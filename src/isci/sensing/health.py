"""Per-PD health monitoring and detection of LEDs that do not follow their command (issue 10).

**PD health** (:class:`PDHealthMonitor`), from the readings' statistics over a window of
``window`` samples and from the residuals of the fingerprint match (docs/robustness.md):

* ``dead``: the last 3 readings are all below 10 % of the PD's expected empty-room level
  (a healthy PD always sees the floor-reflected light, ~1e-4 W against a noise std of
  ~2e-9 W in the paper room);
* ``stuck``: the std of the consecutive differences of the last ``window`` readings is
  below 5 % of the noise std (a live PD always carries shot noise);
* ``outlier`` -> classified as ``noisy`` or ``drift``: a detection whose best fingerprint
  leaves more than ``residual_share`` of the (whitened, common-mode-free) energy
  unexplained, and stronger than ``threshold^2``, triggers a leave-one-out match; when
  leaving out PD j explains the measurement (loss per degree of freedom below a tenth of
  the full loss and below a quarter of the next-best PD's), PD j's leaky counter grows by 2
  (falls by 1 otherwise); flagged at ``2 confirm``. The controller runs it only while one
  more exclusion leaves >= 4 degrees of freedom. Class from the last 5 residuals: ``noisy``
  when the robust spread of their differences / sqrt(2) exceeds max(6, |median|), else
  ``drift`` (gain or offset: indistinguishable at constant power, both a wrong level);
* step: a sample-to-sample change of the innovation concentrated on one PD, and larger than
  a walking person could make on that PD in one sample (:data:`WALK_MAX_M_S` times the
  fingerprint's position gradient on it at the previous fix), marks it for ``2 confirm``
  samples, during which the leave-one-out test runs on every detection and a confirmation of
  that PD counts 3 (walking under a PD is also a step, so it never flags alone);
* vacant only (the whole window): the robust spread (1.4826 MAD) of the differences of the
  innovation above 6 x sqrt(2) noise std and above 4 x the median over the PDs -> ``noisy``
  (extra noise and bursts while nobody is there; a transient every PD sees is not a PD fault).

A flagged PD stays excluded (latched) until :meth:`reset`, i.e. until maintenance.

**LED monitor** (:class:`LEDMonitor`): the sample-to-sample change ``e`` of the innovation
(whitened; the modelled change of the person's signature at the previous fix removed; summed
over a command change in progress) is regressed on each LED's pattern ``h_i = (G_i +
D[k*, i]) / sigma`` (the change a 1 W output error of LED i causes at the PDs): ``delta_i =
h_i.e / h_i.h_i`` (W), explained energy ``(h_i.e)^2 / h_i.h_i``. When the energy of ``e``
exceeds the floor (:meth:`LEDMonitor.floor`: ``(500 threshold)^2`` and what the walking
person changes in their own signature over the summed time) and the best LED leaves less
than 2 % of it unexplained (and less than the uniform ambient pattern), LED i is flagged
with its estimated actual output ``a_i = a_model_i + delta_i``: ``dead`` if below 5 % of its
command, ``stuck`` when the output moved without a command or did not follow one,
``depreciated`` (output ``f p_i``) when it followed a fraction 0.2-1.5 of a command change.
Slow depreciation is absorbed by the reference tracker at constant power and shows as an
LED error at the next power change.
"""

from __future__ import annotations

import numpy as np

__all__ = ["PDHealthMonitor", "LEDMonitor", "PD_CLASS_OF_FAULT", "LED_CLASS_OF_FAULT", "WALK_MAX_M_S"]

#: health class the monitor should report for each PD fault kind of the scenario schema
PD_CLASS_OF_FAULT = {"pd_dead": "dead", "pd_stuck": "stuck", "pd_gain": "drift", "pd_offset": "drift",
                     "pd_noise": "noisy"}
LED_CLASS_OF_FAULT = {"led_dead": "dead", "led_stuck": "stuck", "led_depreciation": "depreciated"}

#: 1/s: relative rate at which a walking person changes their own (whitened) fingerprint, the
#: signature part of the LED test's energy floor (:meth:`LEDMonitor.floor`): 0.5 m/s over the
#: ~0.5 m scale of the body's shadow on the floor, i.e. 10 % of the signature's amplitude per
#: 0.1 s sample. Not a bound on every walking change (those the LED patterns do not explain
#: are rejected by the pattern test); measured on 30 seeds of the healthy short walk
#: (docs/robustness.md): a walker's whitened sample-to-sample change is a median 5 % (90th
#: percentile 14 %) of the signature's amplitude; the four false LED flags (all during fades,
#: 5-11 samples summed) were 5-7 % per summed sample; the matrix's stuck LEDs flagged in the
#: walk 35-117 % (one sample) and 15 % per sample (LED6, two samples summed)
SIGNATURE_RATE_PER_S = 1.0


#: m/s: the fastest a person walks indoors (brisk walking 1.5-2 m/s), for the PD step test
#: (:meth:`PDHealthMonitor.step_update`): a sample-to-sample change on PD j no larger than
#: ``WALK_MAX_M_S dt |grad F_j|`` (whitened; the fingerprint's position gradient on PD j at the
#: previous fix) can be the person's own walk and does not mark a step. Measured
#: (docs/robustness.md): healthy walkers' steps concentrated on one PD were at most 0.6x that
#: bound (a walk 0.5-0.65 m from PD0 at 0.5 m/s), the fault matrix's onset steps at least 2.0x
WALK_MAX_M_S = 2.0


def _num(x: float):
    """A float for JSON: None for NaN / inf."""
    return float(x) if np.isfinite(x) else None


class PDHealthMonitor:
    """Health of the N sensing PDs.

    Parameters
    ----------
    n_pd : int
    window : int
        Samples of the readings' statistics (``health_window_s / dt``, >= 4).
    threshold : float
        Test threshold in noise standard deviations.
    confirm : int
        Consecutive suspicions before a PD is flagged by the outlier test.
    residual_share : float
        Share of the detection energy left unexplained by the best fingerprint that triggers
        the leave-one-out test.
    unexplained_share : float
        Share above which a detection is not a person (:meth:`unexplained`).
    """

    def __init__(self, n_pd: int, window: int = 10, threshold: float = 8.0, confirm: int = 5,
                 residual_share: float = 0.25, unexplained_share: float = 0.8):
        self.N = int(n_pd)
        self.W = max(4, int(window))
        self.threshold = float(threshold)
        self.confirm = int(confirm)
        self.residual_share = float(residual_share)
        self.unexplained_share = float(unexplained_share)
        self.reset()

    def reset(self) -> None:
        self._rr = np.zeros((self.W, self.N))    # ring buffer: raw readings, W
        self._ee = np.zeros((self.W, self.N))    # ring buffer: whitened residuals (innovation or post-match)
        self._i = self.W - 1                     # index of the newest sample
        self.n = 0
        self._t_last = None
        self.vacant_run = 0
        self.flagged = np.zeros(self.N, bool)
        self.kind = [""] * self.N
        self.since_s = np.full(self.N, np.nan)
        self.suspect = np.zeros(self.N, int)
        self._step = None
        self.events: list[dict] = []

    @property
    def r(self) -> np.ndarray:
        """(window, N) raw readings, oldest first, W."""
        return np.roll(self._rr, -(self._i + 1), axis=0)

    @property
    def e(self) -> np.ndarray:
        """(window, N) whitened residuals, oldest first."""
        return np.roll(self._ee, -(self._i + 1), axis=0)

    @property
    def keep(self) -> np.ndarray:
        return ~self.flagged

    @property
    def pending(self) -> bool:
        """A PD is suspected but not yet flagged (the reference is not updated meanwhile)."""
        return bool(self.suspect.any()) or self._step is not None

    def _flag(self, j: int, kind: str, t_s: float) -> None:
        if self.flagged[j]:
            return
        self.flagged[j] = True
        self.kind[j] = kind
        self.since_s[j] = t_s
        self.suspect[j] = 0
        self.events.append({"pd": int(j), "class": kind, "t_s": float(t_s)})

    def _classify(self, j: int, sigma_j: float, expected_j: float, since_step: int | None = None,
                  step_w: float = 0.0) -> str:
        n = min(self.n, self.W)
        r = self.r[-n:, j]
        if np.all(r[-3:] < 0.1 * expected_j):
            return "dead"
        d = np.diff(r)
        if d.size >= 3 and np.std(d) < 0.05 * sigma_j:
            return "stuck"
        e = self.e[-5:, j]  # the samples since the onset (the outlier test confirms within a few)
        if since_step is not None:
            # a step marked this PD: only the samples after it tell noise from a level shift
            # (the step itself, and a high pre-step mismatch, are not noise)
            if since_step < 3:
                return "drift"
            e = self.e[-min(5, since_step):, j]
        de = np.diff(e)
        spread = 1.4826 * np.median(np.abs(de - np.median(de)))
        # a level shift is not noise: the level is the residual's median or, after a step on
        # this PD (whitened size step_w; a match that jumps to absorb the shift leaves a small,
        # scattered residual on the PD), an eighth of the step
        if spread / np.sqrt(2.0) > max(6.0, abs(np.median(e)), abs(step_w) / 8.0):
            return "noisy"
        return "drift"

    def update(self, t_s: float, reading, sigma, expected, e_w, vacant: bool) -> list[int]:
        """Push one sample; run the statistic tests; return the PDs newly flagged.

        ``reading`` (N,) W raw; ``sigma`` (N,) W noise std; ``expected`` (N,) W modelled
        empty-room level; ``e_w`` (N,) whitened residual (innovation when nobody is
        detected, post-match residual otherwise; NaN on excluded PDs); ``vacant``: the
        room is judged vacant (the vacancy test for noise runs only then).
        """
        if t_s != self._t_last:  # a re-match within one sample replaces it, it does not add one
            self._i = (self._i + 1) % self.W
            self.n += 1
            self.vacant_run = self.vacant_run + 1 if vacant else 0
            self._t_last = t_s
        self._rr[self._i] = reading
        self._ee[self._i] = np.where(np.isfinite(e_w), e_w, 0.0)
        new: list[int] = []
        if self.n < 3:
            return new
        live = ~self.flagged
        floor = 0.1 * np.asarray(expected)
        if (self._rr[self._i] < floor).any():  # a dead PD is dark in this sample first
            last3 = self._rr[[(self._i - 2) % self.W, (self._i - 1) % self.W, self._i]]
            dead = live & np.all(last3 < floor[None, :], axis=0)
            for j in np.flatnonzero(dead):
                self._flag(j, "dead", t_s)
                new.append(int(j))
        # the window tests run every half window (detection within ~1.5 windows)
        if self.n >= self.W and self.n % max(1, self.W // 2) == 0:
            live = ~self.flagged
            stuck = live & (np.std(np.diff(self.r, axis=0), axis=0) < 0.05 * np.asarray(sigma))
            for j in np.flatnonzero(stuck):
                self._flag(j, "stuck", t_s)
                new.append(int(j))
            if vacant and self.vacant_run >= self.W:
                live = ~self.flagged
                # robust spread of the differences (1.4826 MAD): a single step is not noise
                de = np.diff(self.e, axis=0)
                sd = 1.4826 * np.median(np.abs(de - np.median(de, axis=0)), axis=0)
                noisy = live & (sd > 6.0 * np.sqrt(2.0)) & (sd > 4.0 * np.median(sd[live]))
                for j in np.flatnonzero(noisy):
                    self._flag(j, "noisy", t_s)
                    new.append(int(j))
        return new

    def needs_outlier_test(self, stat: float, loss: float) -> bool:
        """Does a detection with statistic ``stat`` and match loss ``loss`` (both whitened) call
        for the leave-one-out test?"""
        return stat > self.threshold ** 2 and loss > self.residual_share * stat

    def unexplained(self, stat: float, loss: float) -> bool:
        """A detection the fingerprints do not explain (loss above ``unexplained_share`` of the
        energy): not a person."""
        return loss > self.unexplained_share * stat

    def outlier_update(self, t_s: float, loo, full_loss_per_dof: float, sigma, expected) -> list[int]:
        """Leave-one-out losses per dof (N,) -> suspicion counters; flag after ``confirm``."""
        loo = np.asarray(loo, float)
        j = int(np.argmin(loo))
        second = np.partition(loo, 1)[1] if loo.size > 1 else np.inf
        stepped = self._step is not None and self._step[0] == j  # a step on this PD just before
        share = 0.2 if stepped else 0.1
        ok = bool(np.isfinite(loo[j]) and loo[j] < share * full_loss_per_dof and loo[j] < 0.25 * second)
        via_base = False
        if not ok and stepped and np.isfinite(loo[j]) and loo[j] < share * full_loss_per_dof:
            # after a step on PD j, leaving j out brings the loss back to its level before the
            # step (the table's own mismatch at this position, which can be far above the noise
            # for a person standing near a PD) while the full loss jumped (> 5x that level) and
            # every other exclusion leaves at least twice as much: PD j is confirmed even when
            # that pre-step level is high
            base = self._step[2]
            ok = via_base = bool(np.isfinite(base) and full_loss_per_dof > 5.0 * base and loo[j] < 2.0 * base + 2.0
                                 and loo[j] < 0.5 * second)
        new: list[int] = []
        if not ok:
            self.suspect = np.maximum(self.suspect - 1, 0)  # leaky: an intermittent fault still builds up
            return new
        self.suspect[np.arange(self.N) != j] = 0
        self.suspect[j] += 3 if stepped else 2
        if self.suspect[j] >= 2 * self.confirm:
            self._flag(j, self._classify(j, float(sigma[j]), float(expected[j]),
                                         self._step[3] + 1 if via_base else None,
                                         self._step[1] if stepped else 0.0), t_s)
            new.append(j)
        return new

    def step_update(self, t_s: float, dr_w, keep, e_w, sigma, expected, base_loss_dof: float = np.nan,
                    motion=None) -> list[int]:
        """Temporal step test: ``dr_w`` (N,) whitened sample-to-sample change of the
        innovation (after the modelled change of the person's signature under a power change;
        NaN on excluded PDs; divided by sqrt(2)), ``e_w`` (N,) whitened innovation. A change
        concentrated on one PD j (97 % of an energy above (5 threshold)^2) and larger than
        ``motion(j)`` marks PD j for ``2 confirm`` samples: :meth:`outlier_update` then runs
        the leave-one-out test on every detection and counts its confirmations of j more
        (a step alone never flags). ``motion``: None (nobody was located at the previous
        sample) or a callable ``j -> float``, the largest whitened change (of ``dr_w * sqrt(2)``)
        the located person's own walk can make on PD j in one sample (the controller:
        :data:`WALK_MAX_M_S` dt times the fingerprint's position gradient on PD j at the
        previous fix): near a PD a walk changes mostly that PD, hundreds of noise std per
        sample, and the table's mismatch is then concentrated on that PD too, so the
        leave-one-out test "confirms" it (the healthy short walks' false PD0 flags,
        docs/robustness.md). ``base_loss_dof`` is the match loss per degree of freedom of the
        sample before (NaN if nobody was detected), kept with the step for
        :meth:`outlier_update`."""
        d = np.where(keep & np.isfinite(dr_w), dr_w, 0.0)
        if self._step is not None:
            j, delta, base, count = self._step
            count += 1
            self._step = None if count > 2 * self.confirm else (j, delta, base, count)
            return []
        E = float(d @ d)
        if E > (5.0 * self.threshold) ** 2:
            j = int(np.argmax(d * d))
            if d[j] * d[j] > 0.97 * E and (motion is None or abs(d[j]) * np.sqrt(2.0) > motion(j)):
                self._step = (j, float(d[j]) * np.sqrt(2.0), float(base_loss_dof), 0)
        return []

    def clear_suspicion(self) -> None:
        self.suspect = np.maximum(self.suspect - 1, 0)

    # ------------------------------------------------------------------ state
    def state_dict(self) -> dict:
        return {"flagged": self.flagged.tolist(), "kind": list(self.kind),
                "since_s": [None if not np.isfinite(x) else float(x) for x in self.since_s],
                "events": list(self.events), "readings_w": self.r.tolist(), "residuals": self.e.tolist(),
                "samples": int(self.n), "suspect": self.suspect.tolist(), "vacant_run": int(self.vacant_run),
                "step": None if self._step is None else [int(self._step[0]), float(self._step[1]),
                                                          _num(self._step[2]), int(self._step[3])]}

    def load_state_dict(self, d: dict) -> None:
        self.flagged = np.asarray(d["flagged"], bool)
        self.kind = list(d["kind"])
        self.since_s = np.array([np.nan if x is None else x for x in d["since_s"]], float)
        self.events = list(d["events"])
        self._rr = np.asarray(d["readings_w"], float).reshape(self.W, self.N)
        self._ee = np.asarray(d["residuals"], float).reshape(self.W, self.N)
        self._i = self.W - 1
        self.n = int(d["samples"])
        self.suspect = np.asarray(d["suspect"], int)
        self.vacant_run = int(d.get("vacant_run", 0))
        st = d.get("step")
        self._step = None if st is None else (int(st[0]), float(st[1]), np.nan if st[2] is None else float(st[2]),
                                               int(st[3]))


class LEDMonitor:
    """Detects LEDs whose output differs from the modelled one (see module docstring).

    Parameters
    ----------
    empty_gain : ndarray (M, N)
        ``G``, W at the PDs per W of each LED.
    threshold : float
        In noise standard deviations (whitened units).
    confirm : int
        Consecutive suspicions before a flag.
    cooldown_s : float
        s, another LED is not blamed this long after an event.
    signature_rate_per_s : float
        1/s, the walker's relative rate of change of their own signature in the energy floor
        (:meth:`floor`, :data:`SIGNATURE_RATE_PER_S`).
    """

    def __init__(self, empty_gain, threshold: float = 8.0, confirm: int = 3, cooldown_s: float = 10.0,
                 signature_rate_per_s: float = SIGNATURE_RATE_PER_S):
        self.G = np.asarray(empty_gain, float)
        self.cooldown_s = float(cooldown_s)
        self.signature_rate_per_s = float(signature_rate_per_s)
        self.M, self.N = self.G.shape
        self.threshold = float(threshold)
        self.confirm = int(confirm)
        self.reset()

    def reset(self) -> None:
        self.flagged = np.zeros(self.M, bool)
        self.kind = [""] * self.M
        self.since_s = np.full(self.M, np.nan)
        self.suspect = np.zeros(self.M, int)
        self.estimates: list[list[tuple[float, float]]] = [[] for _ in range(self.M)]  # (command, actual) W
        self._acc = np.zeros(self.M)
        self.events: list[dict] = []
        self.window_s = 0.0  # s: time the change under test spans (one sample, or a fade so far)

    @property
    def pending(self) -> bool:
        return bool(self.suspect.any())

    @property
    def min_energy(self) -> float:
        """Constant part of the energy floor: the smallest whitened energy of a change the LED
        test considers, ``(500 threshold)^2`` (the caller's cheap pre-check; :meth:`floor`)."""
        return (500.0 * self.threshold) ** 2

    def floor(self, signature_energy: float = 0.0, window_s: float | None = None) -> float:
        """Energy floor of the LED test (whitened units): ``max(min_energy, (min(rate tau, 2))^2 S)``.

        ``S`` is the whitened energy of the person's fingerprint at the previous (trusted) fix
        under the current powers (0 when nobody was located), ``tau`` the time the change under
        test spans (``window_s``, default :attr:`window_s`: one sample, or the whole command
        change so far during a fade, whose per-sample changes are summed) and ``rate``
        (:data:`SIGNATURE_RATE_PER_S`, 1 /s) the relative rate at which a walking person changes
        their own signature. While the person walks, the summed change carries their
        movement over ``tau`` (its amplitude grows with the distance walked, ``rate tau |s|``,
        and cannot exceed twice the signature, hence the cap); near a PD that change is
        concentrated on that PD, as is the pattern of the LED beside it, so the pattern test
        alone cannot tell them apart (docs/robustness.md, the measured false flags).
        """
        tau = self.window_s if window_s is None else float(window_s)
        scale = min(self.signature_rate_per_s * max(tau, 0.0), 2.0)
        return max(self.min_energy, scale * scale * float(signature_energy))

    def clear_suspicion(self) -> None:
        self.suspect[:] = 0
        self._acc[:] = 0.0

    def update(self, t_s: float, dr_w, H_w, C_w, p_cmd, a_model, da_model, dp_cmd=None,
               signature_energy: float = 0.0) -> dict | None:
        """One step of the temporal LED test.

        ``dr_w`` (n,) whitened residual of the sample-to-sample change over the kept PDs
        (the modelled change ``da_model @ (G + D_k*)`` and the matched signature change
        removed), ``H_w`` (M, n) whitened per-LED patterns ``G_i + D[k*, i]``, ``C_w`` (n, r)
        whitened common-mode basis, ``p_cmd``/``a_model``/``da_model`` (M,) W commanded,
        modelled actual output and its modelled change since the previous sample, ``dp_cmd``
        (M,) W the commanded change (default ``da_model``), ``signature_energy`` the whitened
        energy of the person's fingerprint at the previous fix under the current powers (0:
        nobody located).

        LED i is the cause when the change's energy exceeds :meth:`floor` (``(500
        threshold)^2``, and the change a walking person makes to their own signature over
        :attr:`window_s`), its pattern leaves less than 2 % of that energy unexplained and
        less than the uniform (ambient) pattern leaves. Returns the event dict (``led``,
        ``class``: dead / stuck / depreciated, ``actual_w``, ``factor``, ``command_change``,
        ``delta_w``) or None. After an event, another LED is not blamed for ``cooldown_s``
        (10 s): the LED patterns are nearly collinear, and a model error left by the first
        event must not cascade into others.
        """
        E = float(dr_w @ dr_w)
        if E < self.floor(signature_energy):  # noise, or what the walker changes of their own signature
            return None
        hh = np.einsum("mn,mn->m", H_w, H_w)
        proj = H_w @ dr_w
        with np.errstate(divide="ignore", invalid="ignore"):
            expl = np.where(hh > 0, proj * proj / hh, 0.0)
        i = int(np.argmax(expl))
        res_i = E - expl[i]
        if C_w.shape[1]:
            Q, _ = np.linalg.qr(C_w)
            res_c = E - float(np.sum((Q.T @ dr_w) ** 2))
        else:
            res_c = E
        if not (res_i < 0.02 * E and res_i < res_c):
            return None
        if self.events and self.events[-1]["led"] != i and t_s - self.events[-1]["t_s"] < self.cooldown_s:
            return None  # one LED decision at a time: the patterns are nearly collinear
        delta = float(proj[i] / hh[i])  # W: actual change minus modelled change
        cmd, am, dam = float(p_cmd[i]), float(a_model[i]), float(da_model[i])
        dp = dam if dp_cmd is None else float(dp_cmd[i])
        actual = max(0.0, am + delta)
        changed = abs(dp) > 1e-3 * max(abs(cmd), 1e-9)
        factor = None
        if actual < 0.05 * max(cmd, 1e-9):
            kind, actual = "dead", 0.0
        elif not changed:
            kind = "stuck"  # the output moved without a command
        else:
            rho = (dam + delta) / dp  # actual change / commanded change
            if 0.2 <= rho <= 1.5:
                kind, factor = "depreciated", rho
            else:
                kind = "stuck"
        first = not self.flagged[i]
        self.flagged[i] = True
        self.kind[i] = kind
        if first:
            self.since_s[i] = t_s
        self.estimates[i].append((cmd, actual))
        ev = {"led": i, "class": kind, "actual_w": actual, "factor": factor, "t_s": float(t_s),
              "command_change": bool(changed), "delta_w": delta}
        self.events.append(ev)
        return ev

    def state_dict(self) -> dict:
        return {"flagged": self.flagged.tolist(), "kind": list(self.kind),
                "since_s": [None if not np.isfinite(x) else float(x) for x in self.since_s],
                "estimates": [[list(e) for e in es] for es in self.estimates], "events": list(self.events),
                "window_s": float(self.window_s)}

    def load_state_dict(self, d: dict) -> None:
        self.flagged = np.asarray(d["flagged"], bool)
        self.kind = list(d["kind"])
        self.since_s = np.array([np.nan if x is None else x for x in d["since_s"]], float)
        self.estimates = [[tuple(e) for e in es] for es in d["estimates"]]
        self.events = list(d["events"])
        self.window_s = float(d.get("window_s", 0.0))
        self.suspect = np.zeros(self.M, int)
        self._acc = np.zeros(self.M)
