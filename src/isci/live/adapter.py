"""The one place where the live layer meets "the controller".

:class:`LiveController` wraps :class:`isci.control.controller.Controller` behind the small
interface the live loop needs: :meth:`step` (measurement -> decision), :attr:`powers_w`,
and :meth:`state_dict` / :meth:`load_state_dict` for the state file. A controller with more
state (references, fault flags, tracker) plugs in here only.
"""

from __future__ import annotations

import numpy as np

from ..control.controller import MODES, Controller, Decision
from ..errors import InputError

__all__ = ["LiveController"]


class LiveController:
    """Adapter over the step-wise controller (see module docstring).

    Parameters
    ----------
    system, sensing, modes
        As for :class:`isci.control.controller.Controller`.
    """

    #: the reading field this controller consumes (``isci.reading/1``): measured changes
    #: Delta P against the empty-room reference; a controller that tracks its own references
    #: takes ``"received_w"`` (raw PD powers) instead
    input_field = "delta_p_w"

    def __init__(self, system, sensing, modes: dict):
        self._ctl = Controller(system, sensing, modes)
        self.n_leds = int(system.n_leds)
        self.n_features = int(sensing.n_features)

    @property
    def powers_w(self) -> np.ndarray:
        """(M,) optical powers in force, W."""
        return self._ctl.powers_w

    @property
    def mode(self) -> str:
        return self._ctl.mode

    def step(self, measurement, t_s: float) -> Decision:
        """One measurement (F,) W taken under :attr:`powers_w` at time ``t_s`` (s) -> the
        decision to apply (today's controller does not use the time)."""
        return self._ctl.step(measurement)

    def state_dict(self) -> dict:
        """JSON-serialisable state (today: the mode in force)."""
        return {"kind": "isci.control.Controller", "mode": self._ctl.mode}

    def load_state_dict(self, d: dict) -> None:
        """Restore :meth:`state_dict` output."""
        mode = d.get("mode") if isinstance(d, dict) else None
        if mode not in MODES:
            raise InputError("state.controller.mode", mode, f"must be one of {MODES}")
        self._ctl.mode = mode
