"""Decisions received from a controller -> the simulation's accounting.

The replay records the decision message of every step (``isci.decision/1``) and summarises
the run with :func:`isci.control.simulation.account`, the very code ``simulate`` uses, so
that a broker round trip and the in-process loop are compared field by field.
"""

from __future__ import annotations

import numpy as np

from ..control.simulation import account

__all__ = ["DecisionLog"]


class DecisionLog:
    """Per-step decisions of a run of ``T`` steps with ``M`` LEDs."""

    def __init__(self, T: int, M: int):
        self.detected = np.zeros(T, bool)
        self.est = np.full((T, 2), np.nan)
        self.mode = np.empty(T, dtype="<U10")
        self.region = np.empty(T, dtype="<U12")
        self.fallback = np.zeros(T, bool)
        self.powers = np.zeros((T, M))
        self.have = np.zeros(T, bool)

    def record(self, k: int, dec: dict) -> np.ndarray:
        """Store the decision of step ``k``; return its powers (M,) W."""
        p = np.asarray(dec["powers_w"], dtype=float)
        self.detected[k] = bool(dec["detected"])
        if dec["detected"]:
            self.est[k] = (dec["estimate_x_m"], dec["estimate_y_m"])
        self.mode[k] = dec["mode"]
        self.region[k] = dec["region"]
        self.fallback[k] = bool(dec["fallback"])
        self.powers[k] = p
        self.have[k] = True
        return p

    def result(self, system, trajectory, energy_window: str = "entry_to_exit"):
        """:class:`isci.control.simulation.SimulationResult` of the recorded run."""
        return account(system, trajectory, detected=self.detected, est_xy=self.est, mode=self.mode,
                       region=self.region, fallback=self.fallback, powers_w=self.powers,
                       energy_window=energy_window)
