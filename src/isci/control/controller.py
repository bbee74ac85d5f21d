"""The adaptive ISCI controller (paper Sec. III): sense, locate, classify, switch mode.

Each step takes one sensing measurement (the power changes Delta P at the sensing PDs,
paper Eq. 7, measured under the LED powers currently applied), detects presence, locates
the person with the fingerprint table for those powers (Eqs. 8-10), classifies the
estimate and returns the power vector to apply next:

============================  ===============  ===========
estimate                      region           mode
============================  ===============  ===========
nobody detected               ``none``         ``no_user``
detected, outside I           ``outside``      ``no_user``
in I = MEC ∩ room, not in W   ``non_activity`` ``uniformity``
in W = MIC                    ``activity``     ``enhanced``
============================  ===============  ===========

Membership is the closed-disc test of :class:`isci.geometry.Regions` (``|p - c| <= r``;
points exactly on a circle count as inside). The power vector of each mode is solved once
per scenario (:func:`isci.optimize.solve_modes`) and reused; an infeasible mode applies the
fallback of the lighting-modes layer and the decision says so (``fallback=True``).

The controller is usable from a simulation (:func:`isci.control.simulation.simulate`) and from a live
sensor stream: it holds no trajectory, only the powers in force.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError

__all__ = ["Controller", "Decision", "classify_regions", "mode_of_region",
           "REGIONS", "MODES", "MODE_OF_REGION"]

REGIONS = ("none", "outside", "non_activity", "activity")
MODES = ("no_user", "uniformity", "enhanced")
MODE_OF_REGION = {"none": "no_user", "outside": "no_user", "non_activity": "uniformity", "activity": "enhanced"}


def classify_regions(regions, xy) -> np.ndarray:
    """Region label of each point (vectorised).

    Parameters
    ----------
    regions : isci.geometry.Regions
    xy : array_like, shape (T, 2)
        Positions, m; a row containing NaN means nobody (detected / present).

    Returns
    -------
    ndarray of str, shape (T,)
        ``"none"``, ``"outside"``, ``"non_activity"`` or ``"activity"``.
    """
    p = np.asarray(xy, dtype=float).reshape(-1, 2)
    present = np.isfinite(p).all(axis=1)
    q = np.where(present[:, None], p, 0.0)
    in_i = regions.in_receiving(q) & present
    in_w = regions.in_activity(q) & in_i
    out = np.full(len(p), "outside", dtype="<U12")
    out[~present] = "none"
    out[in_i] = "non_activity"
    out[in_w] = "activity"
    return out


def mode_of_region(region) -> np.ndarray:
    """Mode of each region label by the rule of the module docstring (vectorised)."""
    r = np.asarray(region, dtype=str)
    out = np.full(r.shape, "no_user", dtype="<U10")
    out[r == "non_activity"] = "uniformity"
    out[r == "activity"] = "enhanced"
    return out


@dataclass(frozen=True)
class Decision:
    """The controller's output for one step.

    Attributes
    ----------
    detected : bool
        Presence detected in this measurement.
    estimate_xy : ndarray (2,)
        Estimated position, m (NaN when not detected).
    region : str
        Region of the estimate: ``"none" | "outside" | "non_activity" | "activity"``.
    mode : str
        ``"no_user" | "uniformity" | "enhanced"``, by the rule of the module docstring.
    powers_w : ndarray (M,)
        Optical power per LED to apply from now on, W.
    fallback : bool
        True when ``mode`` is infeasible and its fallback powers are applied.
    """

    detected: bool
    estimate_xy: np.ndarray
    region: str
    mode: str
    powers_w: np.ndarray
    fallback: bool

    @property
    def total_power_w(self) -> float:
        """Sum of the applied optical powers, W."""
        return float(self.powers_w.sum())


class Controller:
    """Step-wise adaptive controller.

    Parameters
    ----------
    system : isci.system.System
        Supplies the regions (MEC, MIC) and the room.
    sensing_model : object
        Provides ``localizer(powers_w)`` returning an object with ``locate(meas)`` ->
        ``LocateResult(detected (B,), xy (B, 2), ...)`` (:class:`isci.sensing.SensingModel`).
    mode_results : dict
        ``{"no_user" | "uniformity" | "enhanced": ModeResult}`` with ``.powers_w (M,)`` W and
        ``.fallback`` bool (:func:`isci.optimize.solve_modes`), solved once per scenario.
    initial_mode : str
        Mode applied before the first measurement (default ``"no_user"``: all LEDs at P_min).

    Notes
    -----
    The per-step path is one localisation (vectorised over the K candidates inside the
    localiser) and a scalar point-in-circle test; the localisers of the three mode power
    vectors are built once here, so no fingerprint table is rebuilt while stepping.
    """

    def __init__(self, system, sensing_model, mode_results: dict, initial_mode: str = "no_user"):
        missing = [m for m in MODES if m not in mode_results]
        if missing:
            raise InputError("mode_results", sorted(mode_results), f"missing modes {missing}")
        if initial_mode not in MODES:
            raise InputError("initial_mode", initial_mode, f"must be one of {MODES}")
        self.system = system
        self.sensing_model = sensing_model
        self.regions = system.regions
        self._powers = {m: np.asarray(mode_results[m].powers_w, dtype=float) for m in MODES}
        self._fallback = {m: bool(getattr(mode_results[m], "fallback", False)) for m in MODES}
        self._loc = {m: sensing_model.localizer(self._powers[m]) for m in MODES}
        mec, mic = self.regions.mec, self.regions.mic
        self._mec = (float(mec.center[0]), float(mec.center[1]), float(mec.radius) ** 2)
        self._mic = (float(mic.center[0]), float(mic.center[1]), float(mic.radius) ** 2)
        self._room = tuple(float(v) for v in self.regions.room)
        self.initial_mode = initial_mode
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Back to ``initial_mode`` (as before the first measurement)."""
        self.mode = self.initial_mode

    @property
    def powers_w(self) -> np.ndarray:
        """(M,) optical powers currently applied, W; the next measurement is taken under them."""
        return self._powers[self.mode]

    def mode_powers(self, mode: str) -> np.ndarray:
        """(M,) powers the controller applies in ``mode``, W."""
        return self._powers[mode]

    # ------------------------------------------------------------------ one step
    def region_of(self, x: float, y: float) -> str:
        """Region label of one estimate (scalar fast path of :func:`classify_regions`)."""
        L, W = self._room
        cx, cy, r2 = self._mec
        if not (0.0 <= x <= L and 0.0 <= y <= W and (x - cx) ** 2 + (y - cy) ** 2 <= r2):
            return "outside"
        cx, cy, r2 = self._mic
        return "activity" if (x - cx) ** 2 + (y - cy) ** 2 <= r2 else "non_activity"

    def decide(self, measurements, mode: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The decisions of :meth:`step` for a batch of measurements all taken under the powers of
        ``mode``, without reading or changing the controller's state.

        Row b is what :meth:`step` returns for ``measurements[b]`` when the controller is in
        ``mode``: one batched localisation (the same exact argmin, first candidate on ties, as
        the one-measurement path) and the same scalar region test per detected row. A closed
        loop then only has to follow the modes (:func:`isci.control.simulation.simulate`).

        Parameters
        ----------
        measurements : array_like, shape (B, F)
            Measured power changes Delta P, W, under ``mode_powers(mode)``.
        mode : str

        Returns
        -------
        detected : ndarray (B,) bool
        estimate_xy : ndarray (B, 2), m (NaN where not detected)
        region : ndarray (B,) of str
        """
        loc = self._loc[mode]
        m = np.asarray(measurements, dtype=float)
        nf = getattr(loc, "n_features", None)  # a duck-typed localiser may not say
        m = m.reshape(-1, nf) if nf is not None else m.reshape(len(m), -1) if m.ndim else m.reshape(1, 1)
        res = loc.locate(m)
        detected = np.asarray(res.detected, bool)
        est = np.where(detected[:, None], np.asarray(res.xy, dtype=float), np.nan)
        region = np.full(len(m), "none", dtype="<U12")
        for b in np.flatnonzero(detected).tolist():
            region[b] = self.region_of(float(est[b, 0]), float(est[b, 1]))
        return detected, est, region

    def step(self, measurement) -> Decision:
        """Process one measurement taken under :attr:`powers_w`; switch mode; return the decision.

        Parameters
        ----------
        measurement : array_like, shape (F,)
            Measured power changes Delta P (W) at the sensing features, under the powers
            in force (:attr:`powers_w`).
        """
        res = self._loc[self.mode].locate(np.asarray(measurement, dtype=float)[None, :])
        detected = bool(res.detected[0])
        if detected:
            est = np.asarray(res.xy[0], dtype=float)
            region = self.region_of(float(est[0]), float(est[1]))
        else:
            est = np.full(2, np.nan)
            region = "none"
        mode = MODE_OF_REGION[region]
        self.mode = mode
        return Decision(detected, est, region, mode, self._powers[mode], self._fallback[mode])
