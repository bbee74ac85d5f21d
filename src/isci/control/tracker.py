"""Temporal tracker between the per-step fixes (issue 10): alpha-beta filter with gating.

Constant-velocity model, state ``(x, v)`` (m, m/s), per step of duration dt:

    predict : x- = x + v dt
    gate    : r = z - x-;  |r| > gate_m  -> outlier: the track coasts (x = x-, v kept)
    update  : x = x- + alpha r,  v = v + (beta / dt) r,  |v| clipped to v_max_m_s

(Kalata 1984, "The tracking index"; alpha-beta with alpha = 0.5, beta = 0.05 is a lightly
smoothed position with a slow velocity estimate: a walking person at 0.5 m/s lags by
about ``v dt (1 - alpha) / alpha`` = 5 cm at 0.1 s steps). ``reacquire_steps`` consecutive
outliers that lie within ``gate_m`` of each other re-initialise the track at the newest
(the person really is there, e.g. after an ambiguity of the fingerprints), so a single
multi-metre outlier never moves the lights, and a real jump costs ``reacquire_steps``
steps (``jumped`` is True on the step that re-initialises the track). A missed fix coasts the track with the velocity decayed by half per second.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["AlphaBetaTracker"]


class AlphaBetaTracker:
    """Alpha-beta tracker with gating and re-acquisition (see module docstring)."""

    def __init__(self, alpha: float = 0.5, beta: float = 0.05, gate_m: float = 0.75, reacquire_steps: int = 4,
                 v_max_m_s: float = 2.0):
        self.alpha, self.beta = float(alpha), float(beta)
        self.gate_m = float(gate_m)
        self.reacquire_steps = int(reacquire_steps)
        self.v_max = float(v_max_m_s)
        self.reset()

    def reset(self) -> None:
        self.jumped = False
        self.x = np.full(2, np.nan)
        self.v = np.zeros(2)
        self.outliers: list[list[float]] = []
        self.rejected = 0

    @property
    def active(self) -> bool:
        return bool(np.isfinite(self.x).all())

    def update(self, z, dt: float) -> np.ndarray:
        """One step with fix ``z`` (2,) m (NaN = no fix); returns the tracked position (2,) m.

        Scalar arithmetic on the two coordinates (the same IEEE operations, in the same order,
        as the vector form ``x + v dt``, ...: the same bits, without a dozen NumPy calls on
        2-vectors per step)."""
        zx, zy = float(z[0]), float(z[1])
        z_ok = math.isfinite(zx) and math.isfinite(zy)
        self.jumped = False
        x0, x1 = float(self.x[0]), float(self.x[1])
        if not (math.isfinite(x0) and math.isfinite(x1)):  # no track yet
            if z_ok:
                self.x = np.array([zx, zy])
                self.v[:] = 0.0
            return self.x.copy()
        v0, v1 = float(self.v[0]), float(self.v[1])
        p0, p1 = x0 + v0 * dt, x1 + v1 * dt  # predicted position
        if not z_ok:  # coast, the velocity decayed by half per second
            self.x = np.array([p0, p1])
            f = math.exp(-dt * math.log(2.0))
            self.v[0], self.v[1] = v0 * f, v1 * f
            return self.x.copy()
        r0, r1 = zx - p0, zy - p1
        if math.hypot(r0, r1) > self.gate_m:
            self.rejected += 1
            if self.outliers and math.hypot(zx - self.outliers[-1][0], zy - self.outliers[-1][1]) > self.gate_m:
                self.outliers = []
            self.outliers.append([zx, zy])
            if len(self.outliers) >= self.reacquire_steps:
                self.jumped = True
                self.x = np.array([zx, zy])
                self.v[:] = 0.0
                self.outliers = []
            else:
                self.x = np.array([p0, p1])
            return self.x.copy()
        self.outliers = []
        self.x = np.array([p0 + self.alpha * r0, p1 + self.alpha * r1])
        g = self.beta / max(dt, 1e-12)
        v0, v1 = v0 + g * r0, v1 + g * r1
        sp = math.hypot(v0, v1)
        if sp > self.v_max:
            f = self.v_max / sp
            v0, v1 = v0 * f, v1 * f
        self.v = np.array([v0, v1])
        return self.x.copy()

    def state_dict(self) -> dict:
        return {"x_m": [None if not np.isfinite(v) else float(v) for v in self.x], "v_m_s": self.v.tolist(),
                "outliers_m": [list(o) for o in self.outliers], "rejected": int(self.rejected)}

    def load_state_dict(self, d: dict) -> None:
        self.x = np.array([np.nan if v is None else v for v in d["x_m"]], float)
        self.v = np.asarray(d["v_m_s"], float)
        self.outliers = [list(o) for o in d["outliers_m"]]
        self.rejected = int(d["rejected"])
