"""A virtual room: the sensing PDs of the closed-loop simulation, one step at a time.

:class:`VirtualRoom` produces the reading of step ``k`` given the LED powers actually
commanded, drawing the noise from the same random streams **in the same order** as
:func:`isci.control.simulation.simulate`, so that a loop that drives a controller with these
readings -- in process, or through an MQTT broker with the powers carried in the decision
messages -- reproduces ``simulate`` bit for bit. Which loop ``simulate`` runs decides how:

- **raw readings** (``policy = "safeguarded"``, or any ``[[faults]]``): the room is the raw
  loop's own per-step core, :class:`isci.control.raw_loop.RawRoom` (receiver noise drawn up
  front from ``rng``, fault models with ``scenario.rng("faults")``), under whatever powers
  are applied, fades included. The safeguarded controller consumes the raw readings
  (``received_w``); the paper controller receives ``|r - P0(p)|`` against its commissioned
  reference for the mode in force, as in :func:`isci.control.raw_loop.run_raw_loop`.
  Per step call :meth:`VirtualRoom.measure` (powers in force) and then
  :meth:`VirtualRoom.output` (powers decided): the fault models keep state in that order.
- **the paper loop** (``policy = "paper"`` without faults): the measurements of every step
  under each mode's power vector are drawn up front by the simulation's own batch routine
  (``_premeasure``: one change tensor per distinct position, then the noise per mode in the
  order of :data:`isci.control.controller.MODES`), and :meth:`VirtualRoom.measure` picks
  the row of the mode whose powers are applied. Powers that are none of the three mode
  vectors (another controller, a manual override) are measured with a fresh draw of
  :meth:`isci.sensing.SensingModel.measure` from the same stream (after the up-front draws):
  the physics is the same, only the equality with ``simulate`` no longer applies.
"""

from __future__ import annotations

import math

import numpy as np

from ..control.controller import MODES
from ..control.raw_loop import RawRoom
from ..control.simulation import _premeasure  # the simulation's batch draw (same RNG order)
from ..errors import InputError
from ..faults import FaultSet

__all__ = ["VirtualRoom"]


class VirtualRoom:
    """Sensing PDs of a scenario under a trajectory, measured step by step.

    Parameters
    ----------
    system : isci.system.System
    trajectory : isci.control.trajectory.TrajectoryData
        True positions (T, 2) m (NaN rows: empty room).
    sensing : isci.sensing.SensingModel
    modes : dict
        ``solve_modes(system)``: the power vector of each mode (``.powers_w`` (M,) W).
    rng : numpy.random.Generator
        The measurement-noise stream; ``scenario.rng("noise")`` to match ``simulate``.
    policy : {"paper", "safeguarded"}, optional
        The controller served (default the scenario's ``[control] policy``).
    faults : list of isci.scenario.Fault, optional
        Default the scenario's ``[[faults]]``.
    fault_rng : numpy.random.Generator, optional
        Default ``scenario.rng("faults")`` (as ``simulate``).
    """

    def __init__(self, system, trajectory, sensing, modes: dict, rng: np.random.Generator,
                 policy: str | None = None, faults=None, fault_rng: np.random.Generator | None = None):
        sc = system.scenario
        self.system = system
        self.trajectory = trajectory
        self.sensing = sensing
        self.rng = rng
        self.policy = sc.control.policy if policy is None else policy
        if self.policy not in ("paper", "safeguarded"):
            raise InputError("--policy", self.policy, "must be 'paper' or 'safeguarded'")
        self.faults = list(sc.faults) if faults is None else list(faults)
        # the same dict simulate passes (Controller.mode_powers, MODES order)
        self.mode_powers = {m: np.asarray(modes[m].powers_w, dtype=float) for m in MODES}
        self._occ = trajectory.occupied
        self.fresh_draws = 0
        #: the reading field produced (``isci.reading/1``)
        self.field = "received_w" if self.policy == "safeguarded" else "delta_p_w"
        self.raw = self.policy == "safeguarded" or bool(self.faults)
        self._pre = None
        self.fault_set = None
        if self.raw:
            self.fault_set = FaultSet(self.faults, sensing, trajectory.t_s,
                                      sc.rng("faults") if fault_rng is None else fault_rng)
            self._room = RawRoom(sensing, trajectory, self.fault_set, rng)
            if self.policy == "paper":  # the commissioned references' error, as run_raw_loop
                r = self._room
                self._zref = rng.standard_normal((len(trajectory), sensing.N))
                n_ref = sc.sensing.reference_samples
                self._sig_ref = {m: np.sqrt(r.c0 + r.c1 * (p @ r.G)) / r.R / math.sqrt(n_ref)
                                 for m, p in self.mode_powers.items()}
        else:
            self._pre = _premeasure(sensing, trajectory.xy, self._occ, self.mode_powers, rng)

    def __len__(self) -> int:
        return len(self.trajectory)

    @property
    def initial_powers_w(self) -> np.ndarray:
        """(M,) powers in force before the first decision (both controllers start in no_user), W."""
        return self.mode_powers["no_user"]

    def mode_of(self, powers_w) -> str | None:
        """The mode whose power vector equals ``powers_w`` exactly, or None."""
        p = np.asarray(powers_w, dtype=float)
        for m in MODES:
            if np.array_equal(p, self.mode_powers[m]):
                return m
        return None

    def measure(self, k: int, powers_w) -> np.ndarray:
        """The reading (F,) W of :attr:`field` at step ``k`` under the commanded ``powers_w``
        (M,) W in force: raw PD powers (safeguarded) or measured changes Delta P (paper)."""
        p = np.asarray(powers_w, dtype=float)
        if self.raw:
            r, _ = self._room.reading(k, p)
            if self.policy == "safeguarded":
                return r
            m = self.mode_of(p)
            if m is None:  # not a mode vector: no commissioned reference error to draw
                self.fresh_draws += 1
                return np.abs(r - p @ self._room.G)
            return np.abs(r - p @ self._room.G - self._sig_ref[m] * self._zref[k])
        m = self.mode_of(p)
        if m is not None and self._pre is not None:
            return self._pre[m][k]
        self.fresh_draws += 1
        xy = self.trajectory.xy[k] if self._occ[k] else None
        return self.sensing.measure(xy, p, self.rng)

    def output(self, k: int, powers_w) -> np.ndarray:
        """Actual LED outputs (M,) W during step ``k`` for the decided ``powers_w`` (M,) W
        (the commanded powers unless an LED fault is active)."""
        if self.raw:
            return self._room.output(k, np.asarray(powers_w, dtype=float))
        return np.asarray(powers_w, dtype=float)
