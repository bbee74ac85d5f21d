"""Decisions received from a controller -> the simulation's accounting.

The replay records the decision message of every step (``isci.decision/1``) and summarises
the run with the very code ``simulate`` uses -- :func:`isci.control.simulation.account` for
the paper loop, :func:`isci.control.simulation.account_raw` for the raw-reading loop
(safeguarded policy, or faults) -- so that a broker round trip and the in-process loop are
compared field by field.
"""

from __future__ import annotations

import numpy as np

from ..control.simulation import account, account_raw

__all__ = ["DecisionLog"]


class DecisionLog:
    """Per-step decisions of a run of ``T`` steps with ``M`` LEDs and ``N`` sensing PDs."""

    def __init__(self, T: int, M: int, N: int | None = None):
        self.detected = np.zeros(T, bool)
        self.est = np.full((T, 2), np.nan)       # the estimate that drives the lights (tracked when there is one)
        self.fix = np.full((T, 2), np.nan)       # the localisation fix of the step
        self.present = np.zeros(T, bool)
        self.mode = np.empty(T, dtype="<U10")
        self.region = np.empty(T, dtype="<U12")
        self.fallback = np.zeros(T, bool)
        self.powers = np.zeros((T, M))           # commanded, W
        self.actual = np.zeros((T, M))           # LED outputs, W (commanded unless an LED fault)
        self.excluded = np.zeros((T, N or 0), bool)
        self.flagged = np.zeros((T, M), bool)
        self.events: list[dict] = []
        self.have = np.zeros(T, bool)

    def record(self, k: int, dec: dict, actual_w=None) -> np.ndarray:
        """Store the decision of step ``k`` (and the LEDs' actual outputs ``actual_w`` (M,) W
        during it, default the commanded powers); return the commanded powers (M,) W."""
        p = np.asarray(dec["powers_w"], dtype=float)
        self.detected[k] = bool(dec["detected"])
        if dec["detected"]:
            self.fix[k] = (dec["estimate_x_m"], dec["estimate_y_m"])
            if "tracked_x_m" in dec:  # safeguarded: the track drives the lights (as run_raw_loop)
                tx, ty = dec["tracked_x_m"], dec["tracked_y_m"]
                self.est[k] = (np.nan if tx is None else tx, np.nan if ty is None else ty)
            else:
                self.est[k] = self.fix[k]
        self.present[k] = bool(dec.get("present", dec["detected"]))
        self.mode[k] = dec["mode"]
        self.region[k] = dec["region"]
        self.fallback[k] = bool(dec["fallback"])
        self.powers[k] = p
        self.actual[k] = p if actual_w is None else np.asarray(actual_w, dtype=float)
        if self.excluded.shape[1]:
            self.excluded[k, dec.get("excluded_pds", [])] = True
        self.flagged[k, dec.get("flagged_leds", [])] = True
        for ev in dec.get("events", []):
            self.events.append(dict(ev, step=k))
        self.have[k] = True
        return p

    def result(self, system, trajectory, energy_window: str = "entry_to_exit", *, fault_set=None,
               policy: str | None = None):
        """:class:`isci.control.simulation.SimulationResult` of the recorded run; with a
        ``fault_set`` (the virtual room's raw-reading loop) the accounting of ``simulate``'s
        raw loop, with ``policy`` in the summary."""
        if fault_set is not None:
            out = {"detected": self.detected, "present": self.present, "est_xy": self.est, "fix_xy": self.fix,
                   "region": self.region, "mode": self.mode, "fallback": self.fallback,
                   "commanded_w": self.powers, "powers_w": self.actual, "excluded_pds": self.excluded,
                   "flagged_leds": self.flagged, "events": self.events}
            return account_raw(system, trajectory, out, fault_set, policy or "safeguarded", energy_window)
        return account(system, trajectory, detected=self.detected, est_xy=self.est, mode=self.mode,
                       region=self.region, fallback=self.fallback, powers_w=self.powers,
                       energy_window=energy_window)
