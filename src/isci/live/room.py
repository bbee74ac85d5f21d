"""A virtual room: the sensing PDs of the closed-loop simulation, one step at a time.

:class:`VirtualRoom` produces the measurement of step ``k`` given the LED powers actually
applied, drawing the noise from the same random stream **in the same order** as
:func:`isci.control.simulation.simulate`: the measurements of every step under each mode's
power vector are drawn up front by the simulation's own batch routine
(``_premeasure``: one change tensor per distinct position, then the noise per mode in the
order of :data:`isci.control.controller.MODES`), and :meth:`VirtualRoom.measure` picks the
row of the mode whose powers are applied. A loop that drives a controller with these
measurements -- in process, or through an MQTT broker with the powers carried in the
decision messages -- therefore reproduces ``simulate`` bit for bit.

Powers that are none of the three mode vectors (another controller, a manual override)
are measured with a fresh draw of :meth:`isci.sensing.SensingModel.measure` from the same
stream (after the up-front draws): the physics is the same, only the equality with
``simulate`` no longer applies.
"""

from __future__ import annotations

import numpy as np

from ..control.controller import MODES
from ..control.simulation import _premeasure  # the simulation's batch draw (same RNG order)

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
    """

    def __init__(self, system, trajectory, sensing, modes: dict, rng: np.random.Generator):
        self.system = system
        self.trajectory = trajectory
        self.sensing = sensing
        self.rng = rng
        # the same dict simulate passes (Controller.mode_powers, MODES order)
        self.mode_powers = {m: np.asarray(modes[m].powers_w, dtype=float) for m in MODES}
        self._occ = trajectory.occupied
        self._pre = _premeasure(sensing, trajectory.xy, self._occ, self.mode_powers, rng)
        self.fresh_draws = 0

    def __len__(self) -> int:
        return len(self.trajectory)

    @property
    def initial_powers_w(self) -> np.ndarray:
        """(M,) powers in force before the first decision (the controller starts in no_user), W."""
        return self.mode_powers["no_user"]

    def mode_of(self, powers_w) -> str | None:
        """The mode whose power vector equals ``powers_w`` exactly, or None."""
        p = np.asarray(powers_w, dtype=float)
        for m in MODES:
            if np.array_equal(p, self.mode_powers[m]):
                return m
        return None

    def measure(self, k: int, powers_w) -> np.ndarray:
        """Measured changes Delta P (F,), W, at step ``k`` under the applied ``powers_w`` (M,) W."""
        m = self.mode_of(powers_w)
        if m is not None and self._pre is not None:
            return self._pre[m][k]
        self.fresh_draws += 1
        xy = self.trajectory.xy[k] if self._occ[k] else None
        return self.sensing.measure(xy, np.asarray(powers_w, dtype=float), self.rng)
