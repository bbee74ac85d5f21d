"""The closed loop on raw PD readings, with faults (issue 10): used by :func:`simulate` when
the scenario has ``[[faults]]`` or ``[control] policy = "safeguarded"``.

Per step k (time t_k), with the commanded powers p in force (paper Eqs. 4-8, 6):

    a    = LED output for the command (fault models, :class:`isci.faults.FaultSet`)
    rx_j = sum_i a_i (G_ij + D_ij(x_k)) + A_j(t_k)      G = empty_gain, D(x) exact at x_k
    r_j  = PD fault model of rx_j + sigma_j(rx_j) z_j   (shot + thermal noise of isci.sensing.measure)

Readings are linear in the powers for a given position, so an arbitrary (fading) power
vector costs one (M,) x (M, N) product per step; D(x) is computed once per distinct
position, as in the paper loop. The paper's controller (``policy = "paper"``) receives
``|r - P0(p)|`` with its commissioned references ``P0(p) = p G`` (one per mode, measured at
t0 from ``reference_samples`` samples, their error drawn per sample as in
:mod:`isci.sensing.measure`) - the paper's fixed reference, which faults make wrong. The
safeguarded controller receives ``r`` itself.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import InputError
from .controller import MODES, Controller

__all__ = ["run_raw_loop", "RawRoom"]


def _noise_consts(sensing):
    from ..physics.noise import Q_E, thermal_variance

    npar = sensing.feature_noise_params()
    R, B = npar.responsivity_a_per_w, npar.bandwidth_hz
    c1 = 2.0 * Q_E * R * B
    c0 = 2.0 * Q_E * npar.background_current_a * npar.i2 * B + thermal_variance(npar)
    return c0, c1, R


class RawRoom:
    """The physics of the raw-reading loop, one step at a time (module docstring).

    Shared by :func:`run_raw_loop` and the live virtual room (:mod:`isci.live.room`), so that
    a loop driven step by step -- in process or through an MQTT broker -- draws the same
    random numbers in the same order as ``simulate``: the receiver noise ``z`` (T, N) is drawn
    from ``rng`` at construction; the fault models draw from their own stream in
    :meth:`reading` (PD noise bursts) and keep state in :meth:`reading` / :meth:`output`
    (stuck values), so per step call :meth:`reading` (powers in force) then :meth:`output`
    (powers decided), as the loop does.

    Parameters
    ----------
    sensing : isci.sensing.SensingModel
        Aggregate features (one per sensing PD).
    traj : TrajectoryData
    fault_set : isci.faults.FaultSet
    rng : numpy.random.Generator
        The measurement-noise stream (``scenario.rng("noise")`` in ``simulate``).
    """

    def __init__(self, sensing, traj, fault_set, rng):
        if getattr(sensing, "features", "aggregate") != "aggregate":
            raise InputError("sensing.features", sensing.features,
                             "faults and the safeguarded controller need 'aggregate' features")
        T, M, N = len(traj), sensing.M, sensing.N
        self.T, self.M, self.N = T, M, N
        occ, xy = traj.occupied, traj.xy
        D = np.zeros((T, M, N))  # (T, M, N) W/W: 36,000 steps x 512 B = 18 MB for a one-hour run
        if occ.any():
            uniq, inv = np.unique(xy[occ], axis=0, return_inverse=True)
            D[occ] = sensing.change_tensor(uniq)[inv.reshape(-1)]
        self.D = D
        self.G = sensing.empty_gain
        self.c0, self.c1, self.R = _noise_consts(sensing)
        self.z = rng.standard_normal((T, N))
        self.fault_set = fault_set
        self.amb = fault_set.ambient_pd_w

    def reading(self, k: int, p_w) -> tuple[np.ndarray, np.ndarray]:
        """Raw readings r (N,) W at step ``k`` under the commanded powers ``p_w`` (M,) W in
        force, and the receiver noise std (N,) W: ``r = PD faults(a (G + D_k) + A_k + sigma z_k)``."""
        a = self.fault_set.led_output(k, p_w)
        rx = a @ (self.G + self.D[k]) + self.amb[k]
        sig = np.sqrt(self.c0 + self.c1 * np.maximum(rx, 0.0)) * (1.0 / self.R)
        return self.fault_set.pd_reading(k, rx + sig * self.z[k], sig), sig

    def output(self, k: int, p_w) -> np.ndarray:
        """Actual LED outputs (M,) W during step ``k`` for the decided powers ``p_w`` (M,) W."""
        return self.fault_set.led_output(k, p_w)


def run_raw_loop(system, traj, sensing, modes, fault_set, policy: str, rng, control=None) -> dict:
    """Run the loop; return per-step arrays (see :func:`isci.control.simulation.simulate`)."""
    room = RawRoom(sensing, traj, fault_set, rng)
    sc = system.scenario
    T, M, N = len(traj), sensing.M, sensing.N
    t = traj.t_s
    G, c0, c1, R = room.G, room.c0, room.c1, room.R
    if policy == "paper":
        ctl = Controller(system, sensing, modes)
        n_ref = sc.sensing.reference_samples
        zref = rng.standard_normal((T, N))
        sig_ref = {m: np.sqrt(c0 + c1 * (ctl.mode_powers(m) @ G)) / R / math.sqrt(n_ref) for m in MODES}
    else:
        from .safeguarded import SafeController

        ctl = SafeController(system, sensing, modes, control=control if control is not None else sc.control,
                             dt_s=traj.dt_s)
    detected = np.zeros(T, bool)
    present = np.zeros(T, bool)
    est = np.full((T, 2), np.nan)
    fix = np.full((T, 2), np.nan)
    region = np.empty(T, dtype="<U12")
    mode = np.empty(T, dtype="<U10")
    fallback = np.zeros(T, bool)
    commanded = np.zeros((T, M))
    actual = np.zeros((T, M))
    excluded = np.zeros((T, N), bool)
    led_flag = np.zeros((T, M), bool)
    events: list[dict] = []
    for k in range(T):
        p = ctl.powers_w
        r, _ = room.reading(k, p)
        if policy == "paper":
            meas = np.abs(r - p @ G - sig_ref[ctl.mode] * zref[k])
            d = ctl.step(meas)
            est[k] = d.estimate_xy
            fix[k] = d.estimate_xy
            present[k] = d.detected
        else:
            d = ctl.step(r, float(t[k]))
            est[k] = d.tracked_xy if d.detected else np.nan
            fix[k] = d.estimate_xy
            present[k] = d.present
            if d.excluded_pds:
                excluded[k, list(d.excluded_pds)] = True
            if d.flagged_leds:
                led_flag[k, list(d.flagged_leds)] = True
            for ev in d.events:
                events.append(dict(ev, step=k))
        detected[k] = d.detected
        region[k] = d.region
        mode[k] = d.mode
        fallback[k] = d.fallback
        commanded[k] = d.powers_w
        actual[k] = room.output(k, d.powers_w)
    return {"detected": detected, "present": present, "est_xy": est, "fix_xy": fix, "region": region,
            "mode": mode, "fallback": fallback, "commanded_w": commanded, "powers_w": actual,
            "excluded_pds": excluded, "flagged_leds": led_flag, "events": events, "controller": ctl}
