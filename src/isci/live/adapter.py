"""The one place where the live layer meets "the controller".

:class:`LiveController` wraps one of the two controllers of :mod:`isci.control` behind the
small interface the live loop needs: :meth:`step` (reading -> decision), :attr:`powers_w`,
and :meth:`state_dict` / :meth:`load_state_dict` for the state file:

- ``policy = "safeguarded"``: :class:`isci.control.safeguarded.SafeController` (issue 10):
  consumes the **raw** sensing-PD readings (reading field ``received_w``), keeps its own
  empty-room reference, PD health and LED monitor, alpha-beta tracker, vacancy hold,
  hysteresis and fades; its whole state (references, fault flags, tracker, safeguards) goes
  into the state file, so a restarted ``isci serve`` resumes exactly where it stopped;
- ``policy = "paper"``: :class:`isci.control.controller.Controller`, the paper's
  instantaneous controller on measured changes Delta P (reading field ``delta_p_w``); its
  state is the mode in force.
"""

from __future__ import annotations

import numpy as np

from ..control.controller import MODES, Controller, Decision
from ..control.safeguarded import SafeController
from ..errors import InputError

__all__ = ["LiveController", "POLICIES"]

POLICIES = ("paper", "safeguarded")
_KIND = {"paper": "isci.control.Controller", "safeguarded": "isci.control.SafeController"}


class LiveController:
    """Adapter over the step-wise controllers (see module docstring).

    Parameters
    ----------
    system, sensing, modes
        As for :class:`isci.control.controller.Controller`.
    policy : {"paper", "safeguarded"}, optional
        Default: the scenario's ``[control] policy``.
    control : isci.scenario.Control, optional
        Safeguard settings (default the scenario's ``[control]``).
    dt_s : float, optional
        Nominal sample period, s (default the scenario's ``trajectory.dt_s``); the
        safeguarded controller uses it for its first step and its filters.
    """

    def __init__(self, system, sensing, modes: dict, policy: str | None = None, control=None,
                 dt_s: float | None = None):
        sc = system.scenario
        policy = sc.control.policy if policy is None else policy
        if policy not in POLICIES:
            raise InputError("--policy", policy, f"must be one of {POLICIES}")
        self.policy = policy
        self.n_leds = int(system.n_leds)
        self.n_features = int(sensing.n_features)
        if policy == "safeguarded":
            if getattr(sensing, "features", "aggregate") != "aggregate":
                raise InputError("sensing.features", sensing.features,
                                 "the safeguarded policy needs 'aggregate' features (one per sensing PD); "
                                 "use --policy paper for per-LED pilot features")
            self._ctl = SafeController(system, sensing, modes, control=control, dt_s=dt_s)
            #: the reading field this controller consumes (``isci.reading/1``): raw PD powers
            self.input_field = "received_w"
        else:
            self._ctl = Controller(system, sensing, modes)
            #: measured changes Delta P against the commissioned empty-room reference
            self.input_field = "delta_p_w"

    @property
    def controller(self):
        """The wrapped controller (:class:`SafeController` or :class:`Controller`)."""
        return self._ctl

    @property
    def powers_w(self) -> np.ndarray:
        """(M,) optical powers in force, W."""
        return self._ctl.powers_w

    @property
    def mode(self) -> str:
        return self._ctl.mode

    def step(self, values, t_s: float) -> Decision:
        """One reading (F,) W of :attr:`input_field`, taken under :attr:`powers_w` at time
        ``t_s`` (s) -> the decision to apply (a :class:`SafeDecision` for the safeguarded
        policy; the paper controller does not use the time)."""
        if self.policy == "safeguarded":
            return self._ctl.step(values, t_s)
        return self._ctl.step(values)

    def state_dict(self) -> dict:
        """JSON-serialisable state: ``{"kind", "policy", ...}`` with the mode (paper) or the
        safeguarded controller's :meth:`SafeController.state_dict` under ``"state"``."""
        if self.policy == "safeguarded":
            return {"kind": _KIND["safeguarded"], "policy": "safeguarded", "state": self._ctl.state_dict()}
        return {"kind": _KIND["paper"], "policy": "paper", "mode": self._ctl.mode}

    def load_state_dict(self, d: dict) -> None:
        """Restore :meth:`state_dict` output; a state of the other policy is refused."""
        if not isinstance(d, dict):
            raise InputError("state.controller", type(d).__name__, "must be an object")
        kind = d.get("kind", _KIND["paper"])
        if kind != _KIND[self.policy]:
            other = {v: k for k, v in _KIND.items()}.get(kind, kind)
            raise InputError("state.controller.policy", other, f"the state file was written by the {other!r} "
                             f"policy; this controller runs {self.policy!r} (remove the file to start afresh, "
                             "or pass the same --policy)")
        if self.policy == "safeguarded":
            try:
                self._ctl.load_state_dict(d["state"])
            except (KeyError, TypeError, ValueError, IndexError) as err:
                raise InputError("state.controller.state", type(err).__name__,
                                 f"is not a safeguarded controller state ({err})") from None
            return
        mode = d.get("mode")
        if mode not in MODES:
            raise InputError("state.controller.mode", mode, f"must be one of {MODES}")
        self._ctl.mode = mode
