"""Tracked empty-room reference (issue 10): the paper's P(t0) (Eq. 7), re-learned while vacant.

Model of the empty-room reading of PD j at commanded LED powers p (W):

    ref_j(p) = sum_i a_i(p) G_ij + b_j          a = the LEDs' modelled actual output

with ``G = SensingModel.empty_gain`` (M, N) (Eq. 6, commissioned) and ``b`` (N,) W the
tracked additive part (ambient light, offsets, and whatever drift has been absorbed at the
powers in force). ``a_i(p)`` is ``p_i`` for a healthy LED, ``f_i p_i`` for a depreciated one
and a constant for a stuck/dead one (set by the LED monitor, :mod:`isci.sensing.health`).

Tracking (an alpha-beta filter on b, so a linear ramp is followed without lag):

* **vacant** (nobody detected for ``vacant_confirm_s``): ``e = r - ref``; ``b += alpha e``,
  ``v += beta e / dt`` with ``alpha = min(1, dt / tau)``, ``beta = alpha^2 / (2 - alpha)``;
  the prediction ``b += v dt`` runs every step;
* **occupied**: ``b`` is not learned; the trend v decays with ``tau_occ_s`` (60 s). Fast
  common-mode changes (ambient light, LED output drift seen alike by every PD) are
  rejected per step by the matcher's projection (:mod:`isci.sensing.robust`); the rest is
  re-learned at the next vacancy. A detection that no fingerprint explains (the ghost of a
  stale reference) is not treated as a person, so vacancy - and re-learning - still comes.
  Because nothing a person causes is ever fed to the tracker, a person standing still is
  never absorbed, however long ("long" has no limit here; the test holds a person still
  for one hour of samples).
* **occupied output factors** (``occ_factor``, :meth:`ReferenceTracker.gain_solve`): the
  only thing learned while occupied - a gain per LED, from the part of the post-match
  residual that neither the common mode nor the person's sub-grid offset explains, and only
  while the person moves (the safeguarded controller's ``led_gain_tracking``, on by
  default). They are kept across command changes (gains stay right at new powers) and
  folded into ``b`` at vacancy.
* PDs flagged by the health monitor are frozen (their b is not updated); while any fault
  is only suspected, nothing is updated.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["ReferenceTracker"]


class ReferenceTracker:
    """Empty-room reference tracker.

    Parameters
    ----------
    empty_gain : ndarray (M, N)
        Commissioned empty-room gain, W per W (``SensingModel.empty_gain``).
    tau_vac_s, tau_occ_s : float
        Time constants of the vacant and occupied tracking, s.
    dt_s : float
        Nominal sample period, s (sets the reference's noise, :attr:`extra_var`).
    """

    def __init__(self, empty_gain, tau_vac_s: float = 5.0, tau_occ_s: float = 60.0, dt_s: float = 0.1):
        self.G = np.asarray(empty_gain, float)
        self.M, self.N = self.G.shape
        self.tau_vac_s = float(tau_vac_s)
        self.tau_occ_s = float(tau_occ_s)
        self.dt_s = float(dt_s)
        self.reset()

    def reset(self) -> None:
        self.b = np.zeros(self.N)
        self.v = np.zeros(self.N)
        self.led_factor = np.ones(self.M)
        self.led_fixed = np.full(self.M, np.nan)  # stuck / dead LEDs: constant output, W
        self.occ_factor = np.ones(self.M)         # output factors tracked while occupied (gain_solve)
        self.gain_cov = None                      # their Kalman covariance (M, M); None = the prior
        self.frozen = np.zeros(self.N, bool)
        self._renominal()

    def _renominal(self) -> None:
        self._fixed = np.isfinite(self.led_fixed)
        self._any_fixed = bool(self._fixed.any())
        self._eff = self.led_factor * self.occ_factor  # (M,) output per command of the free LEDs
        self._nominal = bool(np.all(self._eff == 1.0) and not self._any_fixed)

    @property
    def extra_var(self) -> float:
        """Variance of the tracked reference relative to one sample's: ``alpha / (2 - alpha)``."""
        a = min(1.0, self.dt_s / self.tau_vac_s)
        return a / (2.0 - a)

    # ------------------------------------------------------------------ model
    def actual(self, p) -> np.ndarray:
        """Modelled actual LED output (M,) W for commanded powers p (M,) W."""
        if self._nominal:  # no LED modelled off its command (the common case): a = p
            return np.asarray(p, float)
        a = np.asarray(p, float) * self._eff
        return np.where(self._fixed, self.led_fixed, a) if self._any_fixed else a

    def actual_untracked(self, p) -> np.ndarray:
        """:meth:`actual` without the occupied output factors (the LED monitor's model)."""
        a = np.asarray(p, float) * self.led_factor
        return np.where(np.isfinite(self.led_fixed), self.led_fixed, a)

    def reference(self, p) -> np.ndarray:
        """Empty-room reading ref(p) (N,) W."""
        return self.actual(p) @ self.G + self.b

    # ------------------------------------------------------------------ updates
    def predict(self, dt: float) -> None:
        self.b = self.b + np.where(self.frozen, 0.0, self.v * dt)

    def update_vacant(self, e, dt: float) -> None:
        """Vacant update with the innovation ``e = r - ref`` (N,) W."""
        a = min(1.0, dt / self.tau_vac_s)
        beta = a * a / (2.0 - a)
        e = np.where(self.frozen | ~np.isfinite(e), 0.0, e)
        self.b = self.b + a * e
        self.v = self.v + (beta / max(dt, 1e-12)) * e

    def update_occupied(self, dt: float) -> None:
        """Occupied step: nothing is learned (the trend v decays with ``tau_occ_s``)."""
        self.v = self.v * math.exp(-dt / self.tau_occ_s)

    def gain_solve(self, info, vec, duration_s: float, rate: float, p0: float) -> np.ndarray:
        """Kalman update of the occupied output factors ``x = occ_factor - 1`` (M,) from a
        batch of occupied samples; returns the update ``dx`` (M,) (not applied: see
        :meth:`add_factors`).

        Measurements (one per sample s of the batch, all against the same model: the factors
        are applied only after the batch): ``e_s = U_s^T x + v_s``, ``U_s`` (M, n) the whitened,
        projected change of the readings per unit fractional output change of each LED,
        ``v_s ~ N(0, r_s I)``; the batch's information is ``info = sum U_s U_s^T / r_s``
        (M, M) and ``vec = sum U_s e_s / r_s`` (M,) (built by the safeguarded controller).
        State model: a random walk, ``w ~ N(0, rate^2 dt I)`` (``rate`` per sqrt(s): how fast
        an LED's output may drift; the batch's ``duration_s`` is added once), prior ``N(0,
        p0^2 I)`` at the start of an occupancy (``gain_cov`` None). Information form:
        ``C+ = (I + C info)^-1 C``, ``dx = (I + C info)^-1 C vec``. The projected LED patterns
        are nearly collinear (8 patterns in 3 dimensions per sample, other directions as the
        person moves): the filter learns only the directions observed; the others keep their
        prior (reset at every fold), so the estimate does not wander there."""
        M = self.M
        if self.gain_cov is None:
            self.gain_cov = np.eye(M) * p0 ** 2
        C = self.gain_cov
        C.flat[:: M + 1] += rate ** 2 * float(duration_s)
        S = C @ info
        S.flat[:: M + 1] += 1.0
        X = np.linalg.solve(S, np.column_stack([C, C @ vec]))  # (M, M + 1)
        C = X[:, :M]
        self.gain_cov = 0.5 * (C + C.T)
        return X[:, M].copy()

    def add_factors(self, df, lo: float = 0.2, hi: float = 1.5) -> None:
        """Add ``df`` (M,) to the occupied output factors of the LEDs not modelled at a fixed
        output (clipped to [lo, hi])."""
        free = ~np.isfinite(self.led_fixed)
        self.occ_factor = np.where(free, np.clip(self.occ_factor + np.asarray(df, float), lo, hi), self.occ_factor)
        self._renominal()

    def discard_factors(self) -> None:
        """Reset the occupied factors to 1 (the reference returns to the untracked model)."""
        self.occ_factor = np.ones(self.M)
        self.gain_cov = None
        self._renominal()

    def fold_factors(self, p) -> None:
        """At vacancy: fold the occupied factors into ``b`` at the powers ``p`` in force (the
        reference there is unchanged) and reset them to 1. While vacant at constant power a
        gain is not observable (it is the same wrong level as an additive change), so the
        vacant re-learning takes over; the per-LED attribution of the occupied estimate is
        weak (nearly collinear projected patterns) and is not kept across occupancies."""
        self.gain_cov = None
        if np.all(self.occ_factor == 1.0):
            return
        before = self.actual(p)
        self.occ_factor = np.ones(self.M)
        self._renominal()
        self.b = self.b + (before - self.actual(p)) @ self.G

    def set_led(self, i: int, factor: float | None = None, fixed_w: float | None = None) -> None:
        """Model LED i as depreciated (``factor``) or constant (``fixed_w``, stuck or dead)."""
        if fixed_w is not None:
            self.led_fixed[i] = float(fixed_w)
        else:
            self.led_fixed[i] = np.nan
            self.led_factor[i] = float(factor if factor is not None else 1.0)
        self.occ_factor[i] = 1.0  # the LED monitor's estimate is absolute (output / command)
        self._renominal()

    # ------------------------------------------------------------------ state
    def state_dict(self) -> dict:
        """JSON-serialisable state (lists of floats; NaN stored as None)."""
        return {"b_w": self.b.tolist(), "v_w_per_s": self.v.tolist(), "led_factor": self.led_factor.tolist(),
                "led_fixed_w": [None if not np.isfinite(x) else float(x) for x in self.led_fixed],
                "frozen": self.frozen.tolist(), "occupied_factor": self.occ_factor.tolist(),
                "occupied_factor_cov": None if self.gain_cov is None else self.gain_cov.tolist()}

    def load_state_dict(self, d: dict) -> None:
        self.b = np.asarray(d["b_w"], float)
        self.v = np.asarray(d["v_w_per_s"], float)
        self.led_factor = np.asarray(d["led_factor"], float)
        self.led_fixed = np.array([np.nan if x is None else x for x in d["led_fixed_w"]], float)
        self.frozen = np.asarray(d["frozen"], bool)
        self.occ_factor = np.asarray(d.get("occupied_factor", np.ones(self.M)), float)
        cov = d.get("occupied_factor_cov")
        self.gain_cov = None if cov is None else np.asarray(cov, float)
        self._renominal()
